"""A long Monte Carlo simulation stops within seconds of SIGINT or SIGTERM, in one process
and with worker processes, and leaves no worker behind."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import sys
from schedopt import _interrupt
from schedopt.problem import load_problem, reference_schedule
from schedopt.sim import simulate
p = load_problem({problem!r})
s = reference_schedule(p)
simulate(p, s, runs=4, workers={workers}, progress=False)     # imports, kernel, pool start-up
print("ready", flush=True)
try:
    with _interrupt.handling():
        simulate(p, s, runs=40000, workers={workers}, chunk_size=20000, progress=False)
except KeyboardInterrupt as e:
    print("stopped", type(e).__name__, flush=True)
    sys.exit(getattr(e, "exit_status", 1))
print("finished", flush=True)
"""


def _children(pid):
    """Process ids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir() or os.name != "posix", reason="needs POSIX signals and /proc")
@pytest.mark.parametrize("signum,workers,group", [(signal.SIGINT, 1, False), (signal.SIGTERM, 1, False),
                                                  (signal.SIGINT, 2, True), (signal.SIGTERM, 2, False)],
                         ids=["sigint-1", "sigterm-1", "ctrl-c-group-2-workers", "sigterm-2-workers"])
def test_simulate_stops_soon_after_a_signal(signum, workers, group):
    code = _CHILD.format(problem=str(ROOT / "problems" / "paper_two_position.toml"), workers=workers)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)
    try:
        line = proc.stdout.readline()           # waits for imports and a first compile at most
        assert line.strip() == "ready", proc.stderr.read()
        time.sleep(2.0)
        busy = _children(proc.pid) if workers > 1 else []
        assert proc.poll() is None, "the long simulation ended before the signal"
        if group:
            os.killpg(proc.pid, signum)         # Ctrl-C on a terminal reaches the whole group
        else:
            os.kill(proc.pid, signum)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert "stopped Interrupted" in out, (out, err)
    assert proc.returncode == 128 + signum
    # "Within about two seconds": generous here for a loaded machine, and far below the
    # tens of seconds the simulation would still have taken.
    assert took < 10.0, took
    if workers > 1:
        assert len(busy) >= workers, "the worker processes were not running"
        deadline = time.monotonic() + 3.0
        while _alive(busy) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(busy), "worker processes outlived the interrupted simulation"


def _alive(pids):
    out = []
    for pid in pids:
        try:
            state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state not in ("Z", "X"):
            out.append(pid)
    return out


_LIST_CHILD = """
import os, signal, sys, threading, time
from schedopt import _interrupt
from schedopt.problem import load_problem, reference_schedule
from schedopt.sim import _compiled, truth
p = load_problem({problem!r})
s = reference_schedule(p)
ideal = truth.ideal_increments(p, s)
runs = 30000
gens = truth.run_streams(0, 0)       # one run's generators for every run: the list is what matters
errs = truth.draw_errors(p, [gens[0]] * runs)
src = truth.ImuSource(p, ideal, errs, [gens[1]] * runs, [gens[2]] * runs)
_compiled.warm()

def fire():
    time.sleep({delay})
    os.kill(os.getpid(), signal.SIGINT)

try:
    with _interrupt.handling():
        threading.Thread(target=fire).start()
        t0 = time.monotonic()
        arrays = _compiled.ImuArrays(src, ideal)          # one jitted call per generator
        print("built in", time.monotonic() - t0, flush=True)
        time.sleep(5)
except KeyboardInterrupt as e:
    print("stopped", type(e).__name__, flush=True)
    sys.exit(e.exit_status)
"""


@pytest.mark.skipif(os.name != "posix", reason="needs POSIX signals")
@pytest.mark.parametrize("delay", [0.02, 0.1])
def test_a_signal_while_numba_builds_its_generator_list_does_not_crash(delay):
    # Raised inside numba's typed-list construction, the interrupt used to crash the
    # process (segmentation fault); the compiled module holds it until the list is built.
    code = _LIST_CHILD.format(problem=str(ROOT / "problems" / "paper_two_position.toml"), delay=delay)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 130, (out.returncode, out.stdout, out.stderr[-2000:])
    assert "stopped Interrupted" in out.stdout


_CALLBACK_CHILD = """
import ctypes, os, signal, sys
from schedopt import _interrupt

@ctypes.CFUNCTYPE(ctypes.c_int)
def callback():                        # Python called from C, as llvmlite does while numba compiles
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):              # the handler runs here and raises inside the callback
        pass
    return 0

try:
    with _interrupt.handling():
        callback()                     # through the C thunk: its exception cannot propagate
        print("after the callback", flush=True)
        _interrupt.check()
        print("not stopped", flush=True)
except KeyboardInterrupt as e:
    print("stopped", type(e).__name__, flush=True)
    sys.exit(e.exit_status)
"""


def test_an_interrupt_inside_a_c_callback_is_quiet_and_still_stops():
    """A signal handled inside a callback from C cannot propagate: it must not print a traceback,
    and the next check() must still stop the command."""
    proc = subprocess.run([sys.executable, "-c", _CALLBACK_CHILD], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 130, (proc.stdout, proc.stderr)
    assert "after the callback" in proc.stdout and "stopped Interrupted" in proc.stdout, proc.stdout
    assert "not stopped" not in proc.stdout
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
