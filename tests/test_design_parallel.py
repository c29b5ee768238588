"""The multi-start in two processes (schedopt.design.parallel), split by axis sequences or,
with one sequence, by starts: the same design as in one process, bit for bit, a child that
dies changes nothing but the time, and an error in the child is the error of the design."""

import json
import os

import pytest
from conftest import PROBLEMS

from schedopt.design import design, parallel
from schedopt.problem import load_problem
from schedopt.spec import SpecError

pytestmark = pytest.mark.skipif(not parallel.available(2), reason="forking needs Linux, 2 CPUs and a single thread")

DUAL = PROBLEMS / "three_position_dual_axis.toml"
#: Keys of a design's dictionary that are timings (or say how the work was shared).
TIMING = {"wall_s", "build_s", "parallel_screening", "parallel"}


def _without_timing(d):
    if isinstance(d, dict):
        return {k: _without_timing(v) for k, v in d.items() if k not in TIMING}
    if isinstance(d, list):
        return [_without_timing(v) for v in d]
    return d


def _design(monkeypatch, enabled, problem=DUAL, **kw):
    monkeypatch.setattr(parallel, "ENABLED", enabled)
    res = design(load_problem(problem), positions=kw.pop("positions", 2), objective=kw.pop("objective"),
                 progress=False, **kw)
    return res, json.dumps(_without_timing(res.to_dict()), sort_keys=True, default=str)


@pytest.mark.parametrize("objective", ["drift_estimation", "drift"])
def test_two_processes_give_the_design_of_one_bit_for_bit(monkeypatch, objective):
    one, text_one = _design(monkeypatch, False, objective=objective)
    two, text_two = _design(monkeypatch, True, objective=objective)
    assert "parallel_screening" not in one.solver.details
    shared = two.solver.details["parallel_screening"]
    assert shared[0]["child_sequences"] == [["z", "x"]] and not shared[0]["fallback"]
    assert len(two.solver.runs) == len(one.solver.runs) > 10
    assert text_two == text_one


def test_a_child_that_dies_leaves_its_part_to_the_parent(monkeypatch):
    _, text_one = _design(monkeypatch, False, objective="drift_estimation")
    monkeypatch.setattr(parallel, "_live", lambda *args: os._exit(3))
    two, text_two = _design(monkeypatch, True, objective="drift_estimation")
    assert two.solver.details["parallel_screening"][0]["fallback"]
    assert text_two == text_one


def test_an_error_in_the_child_is_the_design_error(monkeypatch):
    from schedopt.design import designer
    here, real = os.getpid(), designer._screen

    def screen(nlp, start_list, runs, bar, part=None, known=None):
        if os.getpid() != here:
            raise SpecError("axes_sequences", "raised in the child")
        return real(nlp, start_list, runs, bar, part, known)
    monkeypatch.setattr(designer, "_screen", screen)
    with pytest.raises(SpecError, match="raised in the child") as err:
        _design(monkeypatch, True, objective="drift_estimation")
    assert err.value.key == "axes_sequences"


@pytest.mark.parametrize("name, positions, objective, child_refines", [
    ("paper_two_position", 2, "heading", False),          # limited memory, screening converges
    ("three_position_single_axis", 3, "heading", True),   # limited memory, points to refine
    ("three_position_single_axis", 3, "drift", False),    # exact Hessian, every start to the end
])
def test_one_sequence_shares_its_starts_bit_for_bit(monkeypatch, name, positions, objective, child_refines):
    problem = PROBLEMS / f"{name}.toml"
    one, text_one = _design(monkeypatch, False, problem, positions=positions, objective=objective)
    two, text_two = _design(monkeypatch, True, problem, positions=positions, objective=objective)
    shared = two.solver.details["parallel_screening"][0]
    assert shared["split"] == "starts" and not shared["fallback"]
    starts = shared["child_starts"]
    assert starts and starts == list(range(starts[0], starts[0] + len(starts))) and starts[0] >= parallel.HEAD
    assert bool(shared["child_refined"]) == child_refines
    if objective == "drift":                 # a family of optima: the tie-break's chains shared too
        assert two.solver.details["tie_break"]["parallel"]["fallback"] is False
        assert "parallel" not in one.solver.details["tie_break"]
    assert text_two == text_one


def test_a_child_whose_half_must_see_this_halfs_solutions_is_ended(monkeypatch):
    """No start screened before the fork: the first half converges (the equal-spacing
    starts), so the child's half, screened without those solutions, cannot stand."""
    problem = PROBLEMS / "paper_two_position.toml"
    _, text_one = _design(monkeypatch, False, problem, objective="heading")
    monkeypatch.setattr(parallel, "HEAD", 0)
    two, text_two = _design(monkeypatch, True, problem, objective="heading")
    shared = two.solver.details["parallel_screening"][0]
    assert shared["split"] == "starts" and shared["fallback"] and shared["child_starts"] == []
    assert text_two == text_one


def test_a_child_that_dies_leaves_its_starts_to_the_parent(monkeypatch):
    problem = PROBLEMS / "three_position_single_axis.toml"
    _, text_one = _design(monkeypatch, False, problem, positions=3, objective="heading")
    monkeypatch.setattr(parallel, "_live", lambda *args: os._exit(3))
    two, text_two = _design(monkeypatch, True, problem, positions=3, objective="heading")
    assert two.solver.details["parallel_screening"][0]["fallback"]
    assert text_two == text_one


def test_both_runs_the_second_piece_here_when_the_child_dies(monkeypatch):
    calls = []
    mine, theirs, info = parallel.both(lambda: calls.append("here") or 1, lambda: calls.append("there") or 2)
    assert (mine, theirs, info["fallback"]) == (1, 2, False) and calls == ["here"]   # "there" ran in the child
    monkeypatch.setattr(parallel, "_live", lambda *args: os._exit(3))
    mine, theirs, info = parallel.both(lambda: calls.append("here") or 1, lambda: calls.append("there") or 2)
    assert (mine, theirs, info["fallback"]) == (1, 2, True) and calls == ["here", "here", "there"]
    monkeypatch.setattr(parallel, "ENABLED", False)
    assert parallel.both(lambda: 1, lambda: 2) == (1, 2, None)


def test_a_fork_that_fails_leaves_the_work_to_this_process(monkeypatch):
    _, text_one = _design(monkeypatch, False, objective="drift_estimation")

    def no_fork():
        raise BlockingIOError("Resource temporarily unavailable")
    monkeypatch.setattr(parallel.os, "fork", no_fork)
    two, text_two = _design(monkeypatch, True, objective="drift_estimation")
    assert two.solver.details["parallel_screening"][0]["fallback"]
    assert text_two == text_one


def test_the_work_is_split_by_starts_and_the_first_sequence_stays_here():
    plan = [(("z", "z", "z"), [0] * 13), (("z", "z", "x"), [0] * 9), (("z", "x", "z"), [0] * 9),
            (("z", "x", "x"), [0] * 9)]
    assert parallel.split(plan) == ([0, 3], [1, 2])
    assert parallel.split(plan[:1]) == ([0], [])


@pytest.mark.slow
def test_a_signal_ends_the_child_with_the_design(tmp_path):
    """SIGTERM while both processes search: the command ends (143) and leaves no process."""
    import signal
    import subprocess
    import sys
    import time
    argv = [sys.executable, "-m", "schedopt", "design", str(DUAL), "--positions", "4", "--starts", "200",
            "--objective", "heading", "--out", str(tmp_path / "design")]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not _children(proc.pid):
            time.sleep(0.1)
        assert _children(proc.pid), "the design never forked its child"
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, err[-2000:]
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)                    # nothing is left of the process group


def _children(pid):
    """Process ids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d))
    return out


PAPER = PROBLEMS / "paper_two_position.toml"


def test_the_prefetched_core_evaluations_are_those_the_ranking_asks_for(monkeypatch):
    # Every structured start evaluated before the ranking (as a waiting process would):
    # the ranking finds each in the memo, so the design, its count of core evaluations
    # included, is that of a search that prefetched nothing.
    _, plain = _design(monkeypatch, False, problem=PAPER, objective="heading")
    real, done = parallel.multistart, []

    def multistart(*args, idle=None, **kw):
        out = real(*args, idle=idle, **kw)
        done.append(idle.run(lambda: False))
        return out

    monkeypatch.setattr(parallel, "multistart", multistart)
    res, prefetched = _design(monkeypatch, False, problem=PAPER, objective="heading")
    # Equal spacing either way round (back and forth is one of them at two positions).
    assert done[0] == 2
    assert res.solver.details["refinement"]["core_evaluations"] >= done[0]
    assert prefetched == plain


@pytest.mark.parametrize("problem,objective", [(PAPER, "heading"), (DUAL, "drift_estimation")])
@pytest.mark.parametrize("where", ["child", "here"])
def test_core_evaluations_made_while_waiting_change_nothing(monkeypatch, problem, objective, where):
    # The waiting process evaluates every prefetch point whether or not the other one is
    # ready (the child's sent back and merged): the design of one process, bit for bit.
    _, text_one = _design(monkeypatch, False, problem=problem, objective=objective)
    if where == "child":             # and none here, which would leave the child's nothing new
        monkeypatch.setattr(parallel, "_child_idle", lambda idle, ready: idle.run(lambda: False, reverse=True))
        monkeypatch.setattr(parallel, "_wait", lambda child, idle, info: None)
    else:
        monkeypatch.setattr(parallel, "_wait", lambda child, idle, info: info.__setitem__(
            "idle_core_evaluations", info["idle_core_evaluations"] + idle.run(lambda: False)))
    two, text_two = _design(monkeypatch, True, problem=problem, objective=objective)
    shared = two.solver.details["parallel_screening"][0]
    key = "child_core_evaluations" if where == "child" else "idle_core_evaluations"
    assert shared[key] >= 1 and not shared["fallback"]
    assert text_two == text_one


def test_ahead_takes_the_childs_piece_only_where_it_is_wanted(monkeypatch):
    calls = []

    def here():
        calls.append("here")
        return 1

    def there():
        calls.append("there")
        return 2
    mine, theirs, info = parallel.ahead(here, there, lambda m: m == 1)
    assert (mine, theirs, info["wanted"], info["fallback"]) == (1, 2, True, False)
    assert calls == ["here"]                         # "there" ran in the child
    mine, theirs, info = parallel.ahead(here, there, lambda m: False)
    assert (mine, theirs, info["wanted"]) == (1, None, False) and calls == ["here", "here"]
    monkeypatch.setattr(parallel, "_live", lambda *args: os._exit(3))
    mine, theirs, info = parallel.ahead(here, there, lambda m: True)
    assert (mine, theirs, info["fallback"]) == (1, 2, True) and calls[-2:] == ["here", "there"]
    monkeypatch.setattr(parallel, "ENABLED", False)
    calls.clear()
    assert parallel.ahead(here, there, lambda m: False) == (1, None, None) and calls == ["here"]
    assert parallel.ahead(here, there, lambda m: True) == (1, 2, None) and calls == ["here", "here", "there"]


@pytest.mark.parametrize("name, objective, second", [
    ("mems_north_finder", "heading", True),          # both candidates refined
    ("mems", "drift_estimation", False),             # the second is not wanted: the child is ended
])
def test_the_second_refinement_run_ahead_gives_the_design_of_one_process(monkeypatch, name, objective, second):
    problem = PROBLEMS / f"{name}.toml"
    one, text_one = _design(monkeypatch, False, problem, objective=objective)
    two, text_two = _design(monkeypatch, True, problem, objective=objective)
    ran = two.solver.details["refinement"]
    assert ran["parallel"]["wanted"] is second and not ran["parallel"]["fallback"]
    assert one.solver.details["refinement"]["parallel"] is None
    assert len(ran["refined"]) == (2 if second else 1)
    assert text_two == text_one


def test_a_finished_or_unwanted_child_is_reaped_later_and_none_is_left():
    # Neither waits for the child's exit on the design's path; every child is reaped at
    # the next fork or at exit (here: on demand), so none is left as a zombie.
    assert parallel.both(lambda: 1, lambda: 2)[:2] == (1, 2)
    assert parallel.ahead(lambda: 1, lambda: 2, lambda mine: False)[:2] == (1, None)   # killed
    parallel._reap(block=True)
    assert parallel._ENDING == []
    assert _children(os.getpid()) == []


def test_an_interrupt_while_the_second_refinement_runs_ahead_ends_the_child(tmp_path):
    # The child refining the second candidate takes long; a SIGTERM to the design while
    # it does ends the design as interrupted, and the child with it (killed and waited for).
    import subprocess
    import sys
    flag = tmp_path / "child.pid"
    code = f"""
import os, signal, sys, time
from schedopt import _interrupt
from schedopt.design import design, designer, evaluation
from schedopt.problem import load_problem
real, parent, flag = evaluation.refine, os.getpid(), {str(flag)!r}
def refine(*args, **kw):
    if os.getpid() != parent:
        with open(flag, "w") as f:
            f.write(str(os.getpid()))
        time.sleep(120)
    else:
        deadline = time.monotonic() + 60
        while not os.path.exists(flag) and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(parent, signal.SIGTERM)
        time.sleep(5)
    return real(*args, **kw)
designer.evaluation.refine = refine
try:
    with _interrupt.handling():
        design(load_problem({str(PROBLEMS / "mems_north_finder.toml")!r}), positions=2, objective="heading",
               progress=False)
except _interrupt.Interrupted as e:
    sys.exit(e.exit_status)
sys.exit(0)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 143, proc.stderr[-2000:]
    child = int(flag.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)                         # killed and reaped with the design
