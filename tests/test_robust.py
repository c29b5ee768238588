"""Plans over a scenario set on the analysis core: sigma per scenario, regret, minimum time."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import covariance, robust as rb, units
from schedopt.problem import loads_problem
from schedopt.schedule import Schedule
from schedopt.uncertainty import scenarios

from conftest import PROBLEMS

PAPER = (PROBLEMS / "paper_two_position.toml").read_text()
#: The issue's plausible values for the paper's laser INS.
RANGES = """
[uncertainty]
sampling = "vertices"
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""


def _predict(problem, schedule):
    return covariance.predict(problem, schedule).attitude_sigma[-1, 2]


@pytest.fixture(scope="module")
def paper_box():
    return loads_problem(PAPER + RANGES, "paper_box.toml")


def _equal_dwells(problem, angles_deg):
    s = Schedule.from_angles(np.radians(angles_deg), np.zeros(len(angles_deg)), problem.mechanism)
    d = (problem.alignment.fine_time - s.rotation_time) / len(angles_deg)
    return Schedule.from_angles(s.angles, np.full(len(angles_deg), d), problem.mechanism)


def test_scenario_sigmas_are_the_core_in_every_scenario():
    # Scenarios that share the transition matrices (noise only) and scenarios that do not
    # (latitude, attitude, biases) both equal covariance.predict scenario by scenario.
    text = PAPER + RANGES.replace('sampling = "vertices"', 'sampling = "latin_hypercube"\nsamples = 7\nseed = 2') \
        + '"site.latitude_deg" = [30, 34.2]\n"imu.gyro.bias_dph" = {min = 0.003, max = 0.01}\n'
    p = loads_problem(text, "mixed.toml")
    probs = [s.problem for s in scenarios(p)]
    s = _equal_dwells(p, [0.0, 180.0, 0.0])
    got = rb.scenario_sigmas(probs, s)
    want = np.array([_predict(q, s) for q in probs])
    assert_allclose(got, want, rtol=1e-12)
    # the published span of the 0/180 plan over the box: 38.4 to 168.6 arcsec
    box = loads_problem(PAPER + RANGES, "box.toml")
    sig = rb.scenario_sigmas([s.problem for s in scenarios(box)], _equal_dwells(box, [0.0, 180.0])) / units.ARCSEC
    assert_allclose([sig.min(), sig.max()], [38.39, 168.62], atol=0.01)


def test_regret_is_one_for_the_best_plan_of_each_scenario(paper_box):
    sc = scenarios(paper_box)
    plans = [(name, "standard", _equal_dwells(paper_box, a))
             for name, a in (("0/180", [0, 180]), ("0/120/240", [0, 120, 240]), ("0/180/0", [0, 180, 0]))]
    t = rb.regret_table(sc, plans)
    sig = np.array([p["heading_sigma_arcsec"] for p in t["plans"]])
    reg = np.array([p["regret"] for p in t["plans"]])
    assert_allclose(reg, sig / sig.min(axis=0), rtol=1e-15)
    assert np.all(reg >= 1.0)
    assert_allclose(reg.min(axis=0), 1.0, rtol=0, atol=1e-15)
    assert_allclose(t["best_arcsec"], sig.min(axis=0), rtol=1e-15)
    assert [t["plans"][int(i)]["name"] for i in sig.argmin(axis=0)] == t["best_plan"]
    for p, s in zip(t["plans"], sig):
        assert_allclose(p["worst_arcsec"], s.max(), rtol=1e-15)
        assert_allclose(p["mean_arcsec"], s.mean(), rtol=1e-15)
        assert p["worst_scenario"] == sc[int(np.argmax(s))].name
    # the sigmas are the core's, scenario by scenario
    assert_allclose(sig[0], [_predict(s.problem, plans[0][2]) / units.ARCSEC for s in sc], rtol=1e-12)


def test_minimum_time_of_a_plan_meets_the_target_one_interval_later_than_it_fails(paper_box):
    p = paper_box.replace(uncertainty=None, alignment=paper_box.alignment.replace(fine_time=600.0))
    s = _equal_dwells(p, [0.0, 180.0, 0.0])
    target = 40.0 * units.ARCSEC
    res = rb.plan_min_time([p], s, target, "nominal", 600.0, p.family.min_dwell, 1.0)
    assert res["feasible"]
    t = res["min_time_s"]
    assert t == round(t)
    # Independently: the same pattern at T* meets the target, one measurement earlier it does not.
    at = rb.scaled_schedule(s, t)
    before = rb.scaled_schedule(s, t - 1.0)
    assert_allclose(at.total, t, rtol=1e-12)
    assert_allclose(at.dwells / at.dwells.sum(), s.dwells / s.dwells.sum(), rtol=1e-12)
    assert _predict(p, at) <= target
    assert _predict(p, before) > target
    assert_allclose(res["heading_sigma_arcsec"], _predict(p, at) / units.ARCSEC, rtol=1e-12)
    # Robust: every scenario must meet the target, which takes longer.
    probs = [x.problem.replace(alignment=x.problem.alignment.replace(fine_time=600.0)) for x in scenarios(paper_box)]
    worst = rb.plan_min_time(probs, s, 100.0 * units.ARCSEC, "worst", 600.0, p.family.min_dwell, 1.0)
    assert worst["feasible"]
    assert max(_predict(q, rb.scaled_schedule(s, worst["min_time_s"])) for q in probs) <= 100.0 * units.ARCSEC
    assert max(_predict(q, rb.scaled_schedule(s, worst["min_time_s"] - 1)) for q in probs) > 100.0 * units.ARCSEC
    # Out of reach within the bound: infeasible, with the sigma at the bound.
    miss = rb.plan_min_time([p], s, 10.0 * units.ARCSEC, "nominal", 600.0, p.family.min_dwell, 1.0)
    assert not miss["feasible"] and miss["min_time_s"] is None
    assert_allclose(miss["bound_heading_sigma_arcsec"], _predict(p, rb.scaled_schedule(s, 600.0)) / units.ARCSEC,
                    rtol=1e-12)
    assert "bound" in miss["reason"]


def test_rules_reduce_as_named():
    s = np.array([1.0, 3.0, 2.0])
    assert rb.reduce(s, "worst") == 3.0 and rb.reduce(s, "mean") == 2.0 and rb.reduce([4.0], "nominal") == 4.0
    with pytest.raises(ValueError):
        rb.reduce(s, "nominal")
    with pytest.raises(ValueError):
        rb.reduce(s, "median")
    assert (rb.rule_of("robust_heading"), rb.rule_of("expected_heading"), rb.rule_of("drift")) == \
        ("worst", "mean", "nominal")
