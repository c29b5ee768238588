"""The multi-start over several axis sequences in two processes (schedopt.design.parallel):
the same design as in one process, bit for bit, a child that dies changes nothing but the
time, and an error in the child is the error of the design."""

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
TIMING = {"wall_s", "build_s", "parallel_screening"}


def _without_timing(d):
    if isinstance(d, dict):
        return {k: _without_timing(v) for k, v in d.items() if k not in TIMING}
    if isinstance(d, list):
        return [_without_timing(v) for v in d]
    return d


def _design(monkeypatch, enabled, **kw):
    monkeypatch.setattr(parallel, "ENABLED", enabled)
    res = design(load_problem(DUAL), positions=kw.pop("positions", 2), objective=kw.pop("objective"),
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
    monkeypatch.setattr(parallel, "_child", lambda *args: os._exit(3))
    two, text_two = _design(monkeypatch, True, objective="drift_estimation")
    assert two.solver.details["parallel_screening"][0]["fallback"]
    assert text_two == text_one


def test_an_error_in_the_child_is_the_design_error(monkeypatch):
    from schedopt.design import designer
    here, real = os.getpid(), designer._screen

    def screen(nlp, start_list, runs, bar):
        if os.getpid() != here:
            raise SpecError("axes_sequences", "raised in the child")
        return real(nlp, start_list, runs, bar)
    monkeypatch.setattr(designer, "_screen", screen)
    with pytest.raises(SpecError, match="raised in the child") as err:
        _design(monkeypatch, True, objective="drift_estimation")
    assert err.value.key == "axes_sequences"


def test_the_work_is_split_by_starts_and_the_first_sequence_stays_here():
    plan = [(("z", "z", "z"), [0] * 13), (("z", "z", "x"), [0] * 9), (("z", "x", "z"), [0] * 9),
            (("z", "x", "x"), [0] * 9)]
    assert parallel.split(plan) == ([0, 3], [1, 2])
    assert parallel.split(plan[:1]) == ([0], [])
