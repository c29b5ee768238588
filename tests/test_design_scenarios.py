"""Designs over a scenario set (worst case, mean) and minimum-time designs, checked on the core."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import covariance, units
from schedopt.cli import main
from schedopt.compare import standard_plans
from schedopt.design import DesignResult, design
from schedopt.problem import ProblemError, loads_problem
from schedopt.schedule import Schedule
from schedopt.uncertainty import scenarios

from conftest import FULL, PROBLEMS

_TEXT = (PROBLEMS / "paper_two_position.toml").read_text()
#: The paper problem without its reference plan (a swept or shortened time would not hold it).
PAPER = _TEXT[:_TEXT.index("[reference]")] + _TEXT[_TEXT.index("[objective]"):]
#: The issue's plausible values for the paper's laser INS.
BOX = """
[uncertainty]
sampling = "vertices"
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""
#: Two scenarios that want different plans: a noisy gyro, and a moving base with a noisy
#: accelerometer.
TRADE_OFF = """
[uncertainty]
sampling = "scenarios"
[[uncertainty.scenarios]]
name = "gyro noise"
"imu.gyro.arw_dpsh" = 0.001
[[uncertainty.scenarios]]
name = "base motion"
"imu.accel.vrw_ugpshz" = 10
"filter.velocity_noise_mps" = 0.003
"""


def _sigma(problem, schedule):
    return covariance.predict(problem, schedule).attitude_sigma[-1, 2]


def _sigmas(problem, schedule):
    """The core's heading sigma of a schedule in every scenario, one predict each [rad]."""
    return np.array([_sigma(s.problem, schedule) for s in scenarios(problem)])


@pytest.fixture(scope="module")
def box():
    return loads_problem(PAPER + BOX, "paper_box.toml")


@pytest.fixture(scope="module")
def robust_three(box):
    return design(box, positions=3, objective="robust_heading", progress=False)


def test_robust_design_is_no_worse_in_the_worst_case_than_the_nominal_design_or_any_standard_plan(box,
                                                                                                  robust_three):
    res = robust_three
    assert res.status == "locally_optimal" and "certificate" in res.message
    worst = _sigmas(box, res.schedule).max()
    assert_allclose(res.objective["value"], worst / units.ARCSEC, rtol=1e-12)
    assert_allclose(res.schedule.total, 240.0, rtol=1e-12)
    nominal = design(box.replace(uncertainty=None), positions=3, objective="heading", progress=False)
    others = {"nominal design": nominal.schedule, **{p.name: p.schedule for p in standard_plans(box).plans}}
    assert len(others) == 5
    worst_of = {}
    for name, sch in others.items():
        sig = _sigmas(box, sch)
        worst_of[name] = sig.max()
        # every noise density raises the sigma: the noisiest vertex is the worst of every plan
        assert int(np.argmax(sig)) == 7, name
        assert worst <= sig.max() * (1 + 1e-9), name
    # Independent method: with the worst case at one vertex for every plan, the min-max value
    # is the heading optimum of that vertex, found by the nominal designer on its problem.
    vertex8 = scenarios(box)[7].problem
    alone = design(vertex8, positions=3, objective="heading", progress=False)
    assert_allclose(worst, _sigma(vertex8, alone.schedule), rtol=1e-6)
    # the reported table: sigma per scenario and regret of the designed, nominal and standard plans
    rob = res.robustness
    assert [p["name"] for p in rob["plans"]] == ["designed", *others]
    table = {p["name"]: p for p in rob["plans"]}
    assert_allclose(table["designed"]["heading_sigma_arcsec"], _sigmas(box, res.schedule) / units.ARCSEC,
                    rtol=1e-12)
    for name, w in worst_of.items():
        assert_allclose(table[name]["worst_arcsec"], w / units.ARCSEC, rtol=1e-12)
    assert rob["epigraph_scenarios"] == ["vertex 8"] and rob["matched_filter"]
    reg = np.array([p["regret"] for p in rob["plans"]])
    assert_allclose(reg.min(axis=0), 1.0, rtol=0, atol=1e-15)
    # the sensitivities of the designed plan to the three noise densities
    sens = {i["key"]: i for i in rob["sensitivities"]["items"]}
    assert set(sens) == set(box.uncertainty.keys) and all(i["fd_agrees"] for i in sens.values())


def test_epigraph_holds_every_scenario_that_is_worst():
    # The two scenarios want different plans: constraint generation adds the second, and at
    # the min-max point both are worst (the epigraph is tight on both).
    p = loads_problem(PAPER + TRADE_OFF, "trade_off.toml")
    res = design(p, positions=2, objective="robust_heading", progress=False)
    assert res.success
    rounds = res.solver["constraint_generation"]
    assert len(rounds) >= 2 and rounds[-1]["members"] == res.robustness["epigraph_scenarios"]
    assert sorted(res.robustness["epigraph_scenarios"]) == ["base motion", "gyro noise"]
    sig = _sigmas(p, res.schedule)
    assert_allclose(sig[0], sig[1], rtol=1e-5)
    # Every scenario's own optimum is worse in the worst case, and so is the nominal design.
    for s in scenarios(p):
        own = design(s.problem, positions=2, objective="heading", progress=False)
        assert sig.max() <= _sigmas(p, own.schedule).max() * (1 + 1e-9), s.name
    table = {q["name"]: q for q in res.robustness["plans"]}
    assert sig.max() / units.ARCSEC <= table["nominal design"]["worst_arcsec"] * (1 + 1e-9)
    assert sig.max() / units.ARCSEC <= table["0/180"]["worst_arcsec"] * (1 + 1e-9)
    # A grid over the whole two-position family finds no plan with a smaller worst case.
    step_a, step_d = (5.0, 4.0) if FULL else (20.0, 20.0)
    best = np.inf
    for a in np.arange(-360.0, 360.0 + 1e-9, step_a):
        rot = p.mechanism.rotation_time(np.radians(a))
        for t1 in np.arange(10.0, 240.0 - rot - 10.0 + 1e-9, step_d):
            sch = Schedule.from_angles([0.0, np.radians(a)], [t1, 240.0 - rot - t1], p.mechanism)
            best = min(best, _sigmas(p, sch).max())
    assert sig.max() <= best * (1 + 1e-9)


def test_a_single_scenario_gives_the_nominal_design():
    one = '[uncertainty]\nsampling = "scenarios"\n[[uncertainty.scenarios]]\nname = "as given"\n' \
          '"imu.gyro.arw_dpsh" = 0.0005\n'
    p = loads_problem(PAPER + one, "one.toml")
    nominal = design(p.replace(uncertainty=None), objective="heading", progress=False)
    h = nominal.metrics["predicted_sigma_arcsec"]["heading"]
    for kind in ("robust_heading", "expected_heading"):
        res = design(p, objective=kind, progress=False)
        assert_allclose(res.objective["value"], h, rtol=1e-6)
        # the epigraph (or mean) programme's own refined solution reaches the nominal optimum
        assert_allclose(res.solver["constraint_generation"][0]["merit_arcsec"], h, rtol=1e-6)
        assert_allclose(np.degrees(res.schedule.angles), np.degrees(nominal.schedule.angles), atol=0.05)
        assert_allclose(res.schedule.dwells, nominal.schedule.dwells, atol=0.05)


def test_expected_design_minimises_the_mean_over_the_scenarios(box):
    res = design(box, positions=2, objective="expected_heading", progress=False)
    sig = _sigmas(box, res.schedule)
    assert_allclose(res.objective["value"], sig.mean() / units.ARCSEC, rtol=1e-12)
    table = {p["name"]: p for p in res.robustness["plans"]}
    for name in ("nominal design", "0/180"):
        assert sig.mean() / units.ARCSEC <= table[name]["mean_arcsec"] * (1 + 1e-9), name
    assert res.solver["constraint_generation"][0]["members"] == [s.name for s in scenarios(box)]


@pytest.fixture(scope="module")
def long_paper():
    return loads_problem(PAPER.replace("fine_s = 240.0", "fine_s = 600.0"), "paper_600.toml")


def test_minimum_time_meets_its_target_and_no_plan_meets_it_much_sooner(long_paper):
    target = 30.0 * units.ARCSEC
    res = design(long_paper, objective="heading", min_time=True, heading_target=target, progress=False)
    assert res.status == "locally_optimal"
    s = res.schedule
    t_star = s.total
    assert_allclose(res.objective["value"], t_star, rtol=1e-12)
    assert res.objective["unit"] == "s" and res.objective["time_bound_s"] == 600.0
    assert_allclose(res.problem.alignment.fine_time, t_star, rtol=1e-12)
    assert _sigma(long_paper, s) <= target
    assert t_star < 600.0 and s.dwells.min() >= 10.0
    # A grid over the family's angles and dwells at 0.95 T*: no plan meets the target.
    t = 0.95 * t_star
    step_a, step_d = (3.0, 2.0) if FULL else (12.0, 12.0)
    best = np.inf
    for a in np.arange(-360.0, 360.0 + 1e-9, step_a):
        rot = long_paper.mechanism.rotation_time(np.radians(a))
        for t1 in np.arange(10.0, t - rot - 10.0 + 1e-9, step_d):
            sch = Schedule.from_angles([0.0, np.radians(a)], [t1, t - rot - t1], long_paper.mechanism)
            best = min(best, _sigma(long_paper, sch))
    assert best > target, best / units.ARCSEC
    # the standard plans' own minimum times are reported beside it
    mt = res.robustness["min_time"]
    assert mt["designed_s"] == t_star and set(mt["plans"]) >= {"nominal design", "0/180"}
    assert t_star <= mt["plans"]["0/180"]["min_time_s"]


def test_robust_minimum_time_meets_the_target_in_every_scenario():
    p = loads_problem(PAPER.replace("fine_s = 240.0", "fine_s = 600.0") + TRADE_OFF, "trade_off_600.toml")
    target = 90.0 * units.ARCSEC
    res = design(p, objective="robust_heading", min_time=True, heading_target=target, progress=False)
    assert res.success
    sig = _sigmas(p, res.schedule)
    assert np.all(sig <= target)
    assert_allclose(res.objective["heading_sigma_arcsec"], sig.max() / units.ARCSEC, rtol=1e-12)
    assert res.schedule.total < 600.0
    nominal_pattern = res.robustness["min_time"]["plans"]["nominal design"]
    assert not nominal_pattern["feasible"] or res.schedule.total <= nominal_pattern["min_time_s"]


def test_unreachable_target_is_infeasible_with_the_best_sigma(long_paper):
    res = design(long_paper.replace(alignment=long_paper.alignment.replace(fine_time=300.0)), objective="heading",
                 min_time=True, heading_target=15.0 * units.ARCSEC, progress=False)
    assert res.status == "infeasible" and res.schedule is None
    best = res.objective["best_at_bound_arcsec"]
    assert best > 15.0 and f"{best:.6g}" in res.message and "300 s" in res.message
    d = json.loads(res.to_json())
    assert d["status"] == "infeasible" and d["objective"]["best_at_bound_arcsec"] == best


def test_scenario_objectives_need_an_uncertainty_section_and_no_epsilon_constraints(box):
    with pytest.raises(ProblemError, match="uncertainty"):
        design(box.replace(uncertainty=None), objective="robust_heading")
    from schedopt.spec import SpecError
    with pytest.raises(SpecError, match="heading target"):
        design(box, min_time=True)
    with pytest.raises(SpecError, match="heading_sigma_max"):
        design(box, objective=box.objective.replace(kind="robust_heading", heading_sigma_max=1e-4))


def test_result_with_robustness_round_trips(robust_three):
    d = json.loads(robust_three.to_json())
    assert "robustness" in d and d["robustness"]["rule"] == "worst"
    back = DesignResult.from_dict(d)
    assert back.to_dict() == d
    plain = design(loads_problem(PAPER, "p.toml"), ideal_rotations=True, starts=1, progress=False)
    assert "robustness" not in plain.to_dict()


def _strict(text):
    def bad(v):
        raise ValueError(f"non-finite number {v} in the JSON")
    return json.loads(text, parse_constant=bad)


def test_cli_robust_and_minimum_time(tmp_path, capsys):
    box_file = tmp_path / "box.toml"
    box_file.write_text(PAPER + BOX)
    code = main(["design", str(box_file), "--objective", "robust_heading", "--json"])
    out = _strict(capsys.readouterr().out)
    assert code == 0 and out["status"] == "locally_optimal" and out["objective"]["kind"] == "robust_heading"
    assert len(out["robustness"]["scenarios"]) == 8
    code = main(["design", str(box_file), "--objective", "robust_heading"])
    text = capsys.readouterr().out
    assert code == 0 and "over 8 scenarios" in text and "worst regret" in text
    long_file = tmp_path / "long.toml"
    long_file.write_text(PAPER.replace("fine_s = 240.0", "fine_s = 600.0"))
    code = main(["design", str(long_file), "--objective", "heading", "--min-time", "--heading-target", "30",
                 "--json"])
    out = _strict(capsys.readouterr().out)
    assert code == 0 and out["objective"]["unit"] == "s" and out["schedule"]["total_s"] == out["objective"]["value"]
    code = main(["design", str(long_file), "--min-time", "--heading-target", "5", "--json"])
    out = _strict(capsys.readouterr().out)
    assert code == 1 and out["status"] == "infeasible"
    code = main(["design", str(long_file), "--min-time", "--json"])
    err = _strict(capsys.readouterr().out)["error"]
    assert code == 2 and err["key"] == "--heading-target" and err["allowed"]
    code = main(["design", str(long_file), "--objective", "robust_heading"])
    captured = capsys.readouterr()
    assert code == 2 and "objective.kind" in captured.err and "[uncertainty]" in captured.err
    code = main(["design", str(long_file), "--min-time", "--heading-target", "-3"])
    assert code == 2 and "--heading-target" in capsys.readouterr().err
    code = main(["design", str(long_file), "--heading-target", "30"])       # a target without --min-time
    err = capsys.readouterr().err
    assert code == 2 and "--heading-target" in err and "--min-time" in err
