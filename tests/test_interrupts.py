"""SIGINT and SIGTERM stop every long command within seconds, with exit status 130 / 143, and
leave nothing half-written (issue: 'Ctrl-C is swallowed')."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import PROBLEMS, ROOT

pytestmark = pytest.mark.skipif(os.name != "posix", reason="needs POSIX signals")

PAPER = str(PROBLEMS / "paper_two_position.toml")
DUAL = str(PROBLEMS / "three_position_dual_axis.toml")


def _run_and_signal(argv, signum, cwd, wait_s=4.0, env=None):
    """Start ``schedopt argv``, signal it after ``wait_s`` seconds; return (code, seconds to stop, stderr)."""
    env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "schedopt", *argv], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(wait_s)
        assert proc.poll() is None, f"the command ended before the signal: {proc.communicate()}"
        os.kill(proc.pid, signum)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, took, err


CASES = {
    "design": lambda d: ["design", DUAL, "--positions", "4", "--starts", "200", "--objective", "heading",
                         "--out", str(d / "design")],
    "simulate": lambda d: ["simulate", PAPER, "--runs", "40000", "--out", str(d / "sim.json")],
    "report": lambda d: ["report", PAPER, "--runs", "4000", "--out", str(d / "report")],
    "study": lambda d: ["study", str(ROOT / "studies" / "alignment_time_positions.toml"), "--workers", "1",
                        "--out", str(d / "study")],
}


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
@pytest.mark.parametrize("command", list(CASES))
def test_signal_stops_the_command_and_writes_nothing_half(tmp_path, command, signum):
    code, took, err = _run_and_signal(CASES[command](tmp_path), signum, tmp_path)
    assert code == 128 + signum, (code, err[-2000:])
    assert "interrupted" in err and "Traceback" not in err, err[-2000:]
    # "Within about two seconds"; generous for a loaded 2-core machine.
    assert took < 8.0, took
    names = sorted(p.name for p in tmp_path.iterdir())
    if command == "design":
        assert not (tmp_path / "design" / "design.json").exists()
    if command == "simulate":
        assert "sim.json" not in names
    if command == "report":
        assert names == [], names                        # no report and no temporary folder
    if command == "study":
        # The journal holds whole points only (an interrupted point is not recorded).
        journal = tmp_path / "study" / "points.jsonl"
        if journal.exists():
            for line in journal.read_text().splitlines():
                json.loads(line)
        assert not (tmp_path / "study" / "results.csv").exists()
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp") or ".report-tmp-" in p.name]
    assert leftovers == []


def _cold_env(tmp_path):
    """An environment whose numba cache is empty: the kernels compile on first use."""
    return dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))


def test_a_cold_kernel_compiles_in_a_child_process(tmp_path):
    # Under the interrupt handlers the first compilation runs in a child, which writes the
    # cache; this process only loads the kernel (a cache hit, no miss).
    code = ("from schedopt import _interrupt, _jit\n"
            "from schedopt.sim import _compiled\n"
            "with _interrupt.handling():\n"
            "    _jit.prepare('simulator')\n"
            "s = _compiled.dispatcher().stats\n"
            "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n")
    out = subprocess.run([sys.executable, "-c", code], env=_cold_env(tmp_path), capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1", "0"], out.stdout


def test_a_signal_during_the_first_compilation_stops_at_once(tmp_path):
    # With an empty cache, simulate spends its first seconds compiling the covariance
    # kernel; the signal must not wait for the compiler.
    argv = ["simulate", PAPER, "--runs", "40000", "--out", str(tmp_path / "sim.json")]
    code, took, err = _run_and_signal(argv, signal.SIGTERM, tmp_path, wait_s=3.0, env=_cold_env(tmp_path))
    assert code == 143, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err and "Exception ignored" not in err, err[-2000:]
    assert took < 4.0, took             # the compilation alone takes about 10 s
    assert not (tmp_path / "sim.json").exists()


def test_a_library_error_raised_by_an_interrupt_is_the_interrupt(monkeypatch, capsys):
    # CasADi turns an Interrupted raised inside a Callback's construction into a
    # RuntimeError; the command still ends as interrupted (143 for SIGTERM), and a
    # RuntimeError without a signal stays an error.
    from schedopt import cli

    def swallowed(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)             # the handler raises here
        except KeyboardInterrupt as e:
            raise RuntimeError(f"Error calling CallbackInternal::init: {type(e).__name__}") from None
        return 0

    parser = cli.build_parser()
    args = parser.parse_args(["check", str(PAPER)])
    monkeypatch.setattr(cli, "build_parser", lambda: type("P", (), {"parse_args": lambda self, a: args})())
    monkeypatch.setattr(args, "func", swallowed)
    assert cli.main(["check", str(PAPER)]) == 143
    assert "interrupted by SIGTERM" in capsys.readouterr().err

    def failing(args):
        raise RuntimeError("a real error")
    monkeypatch.setattr(args, "func", failing)
    with pytest.raises(RuntimeError, match="a real error"):
        cli.main(["check", str(PAPER)])
