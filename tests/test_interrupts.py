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


def _run_and_signal(argv, signum, cwd, wait_s=4.0):
    """Start ``schedopt argv``, signal it after ``wait_s`` seconds; return (code, seconds to stop, stderr)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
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
