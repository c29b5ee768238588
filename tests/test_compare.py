"""Plans and the comparison table (schedopt.compare, schedopt compare)."""

import importlib
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import PROBLEMS, make_problem
from scipy import stats as sps

from schedopt import compare as C
from schedopt import stats, units
from schedopt.cli import main
from schedopt.metrics import evaluate
from schedopt.problem import ProblemError, load_problem, reference_schedule
from schedopt.schedule import Schedule

def _have(module, name):
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return False
    return hasattr(mod, name)


SIM = _have("schedopt.sim", "simulate")
DESIGN = _have("schedopt.design", "design")


@pytest.fixture(scope="module")
def level():
    """Level, 120 s fine alignment, 30 deg/s and 30 deg/s^2 (a 180 deg turn takes 7 s)."""
    return make_problem(fine=120.0)


def _by_name(plans):
    return {p.name: p for p in plans}


# -- plans ---------------------------------------------------------------------------
def test_standard_plans_fill_the_fine_alignment_with_equal_dwells(level):
    ps = C.standard_plans(level)
    plans = _by_name(ps.plans)
    assert list(plans) == ["0/180", "0/120/240", "0/180/0", "0/90/180/270"]
    # Trapezoid with w = 30 deg/s, a = 30 deg/s^2: d >= w^2/a = 30 deg gives d/w + w/a.
    expected_rot = {"0/180": 7.0, "0/120/240": 2 * 5.0, "0/180/0": 2 * 7.0, "0/90/180/270": 3 * 4.0}
    for name, p in plans.items():
        s = p.schedule
        assert_allclose(s.rotation_time, expected_rot[name], rtol=0, atol=1e-12)
        assert_allclose(s.total, 120.0, rtol=0, atol=1e-9)
        assert_allclose(s.dwells, (120.0 - expected_rot[name]) / s.n_positions, rtol=0, atol=1e-12)
        assert_allclose(s.angles / units.DEG, C.STANDARD_ANGLES_DEG[name], rtol=0, atol=1e-12)
        assert p.source == "standard" and p.problem is level
    assert ps.skipped == [{"name": "z0/z180/x90", "source": "standard",
                           "reason": "the mechanism has no x gimbal (mechanism.axes = ['z'])"}]


def test_standard_plans_with_ideal_rotations_split_the_time_evenly(level):
    for p in C.standard_plans(level, ideal_rotations=True).plans:
        assert p.schedule.rotation_time == 0.0
        assert_allclose(p.schedule.dwells, 120.0 / p.schedule.n_positions, rtol=1e-15, atol=0)


def test_dual_axis_plan_only_with_an_x_gimbal():
    prob = make_problem(axes='["z", "x"]', fine=120.0)
    plans = _by_name(C.standard_plans(prob).plans)
    s = plans["z0/z180/x90"].schedule
    assert s.axes == ("z", "z", "x")
    # z 0 -> 180 deg: 7 s; x 0 -> 90 deg: 90/30 + 1 = 4 s.
    assert_allclose(s.rotation_time, 11.0, rtol=0, atol=1e-12)
    assert_allclose(s.dwells, (120.0 - 11.0) / 3, rtol=0, atol=1e-12)
    assert_allclose(s.gimbal_angles[-1] / units.DEG, [180.0, 90.0, 0.0], rtol=0, atol=1e-12)


def test_plans_outside_the_angle_bounds_or_without_time_are_skipped():
    prob = make_problem(fine=120.0)
    narrow = prob.replace(family=prob.family.replace(angle_min=-10 * units.DEG, angle_max=200 * units.DEG))
    ps = C.standard_plans(narrow)
    assert [p.name for p in ps.plans] == ["0/180", "0/180/0"]
    assert {s["name"] for s in ps.skipped} == {"0/120/240", "0/90/180/270", "z0/z180/x90"}
    # 13 s of fine alignment: 0/180/0 needs 14 s of rotations.
    short = make_problem(fine=13.0)
    reasons = {s["name"]: s["reason"] for s in C.standard_plans(short).skipped}
    assert "no time is left to dwell" in reasons["0/180/0"]


def test_collect_plans_drops_a_standard_plan_equal_to_the_reference(paper_problem):
    ps = C.collect_plans(paper_problem, design_positions=())
    names = [p.name for p in ps.plans]
    assert names == ["paper 0/180", "0/120/240", "0/180/0", "0/90/180/270"]
    assert ps.plans[0].source == "reference"
    assert ps.plans[0].schedule == reference_schedule(paper_problem)
    dup = [s for s in ps.skipped if s["name"] == "0/180"]
    assert dup and "reference plan 'paper 0/180'" in dup[0]["reason"]


def test_reference_name_falls_back_when_the_file_gives_none(level):
    assert C.reference_name(level) == "reference"
    assert C.reference_name(load_problem(PROBLEMS / "paper_single_position.toml")) == "single position"


def test_a_problem_file_contributes_its_reference_under_its_own_problem(paper_problem):
    ps = C.plans_from_file(paper_problem, PROBLEMS / "paper_single_position.toml")
    (p,) = ps.plans
    assert p.name == "paper_single_position: single position"
    assert p.source == "problem" and p.problem.name == "paper_single_position"
    # Its own attitude (heading 270.905873 deg), not the main problem's.
    assert_allclose(p.problem.attitude.heading / units.DEG, 270.905873, rtol=0, atol=1e-9)


def test_a_schedule_file_is_evaluated_under_the_main_problem(tmp_path, level):
    other = make_problem(rate=5.0, accel=5.0, fine=120.0)
    Schedule.from_angles([0.0, np.pi], [40.0, 40.0], other.mechanism).save(tmp_path / "flip.json")
    (p,) = C.plans_from_file(level, tmp_path / "flip.json").plans
    assert p.name == "flip" and p.source == "schedule" and p.problem is level
    # The file keeps the mechanism it was written for: 180/5 + 5/5 = 37 s of rotation.
    assert_allclose(p.schedule.rotation_time, 37.0, rtol=0, atol=1e-12)
    # With that mechanism 50 + 50 s of dwell no longer fit the 120 s alignment.
    Schedule.from_angles([0.0, np.pi], [50.0, 50.0], other.mechanism).save(tmp_path / "long.json")
    with pytest.raises(ProblemError, match="needs 137 s"):
        C.plans_from_file(level, tmp_path / "long.json")


def test_a_schedule_longer_than_the_fine_alignment_is_refused(tmp_path, level):
    Schedule.from_angles([0.0, np.pi], [60.0, 60.0], level.mechanism).save(tmp_path / "long.json")
    with pytest.raises(ProblemError, match="needs 127 s"):
        C.plans_from_file(level, tmp_path / "long.json")
    # With instantaneous rotations it fits exactly.
    (p,) = C.plans_from_file(level, tmp_path / "long.json", ideal_rotations=True).plans
    assert_allclose(p.schedule.total, 120.0, rtol=0, atol=1e-12)


def test_a_problem_file_without_reference_is_refused(tmp_path, level):
    text = (PROBLEMS / "paper_single_position.toml").read_text()
    path = tmp_path / "noref.toml"
    path.write_text(text[:text.index("[reference]")])
    with pytest.raises(ProblemError, match="no \\[reference\\] plan"):
        C.plans_from_file(level, path)


def test_repeated_names_are_made_unique(level):
    s = reference_schedule(load_problem(PROBLEMS / "paper_two_position.toml"))
    plans = [C.Plan("a", s, level, "schedule"), C.Plan("a", s, level, "standard"), C.Plan("a", s, level, "schedule")]
    C._unique_names(plans)
    assert [p.name for p in plans] == ["a", "a (standard)", "a (schedule)"]


# -- rows ------------------------------------------------------------------------------
def test_rows_carry_the_metrics_in_engineering_units(level):
    ps = C.standard_plans(level, ideal_rotations=True)
    single = C.Plan("single", Schedule.from_angles([0.0], [120.0], level.mechanism), level, "schedule")
    comp = C.compare(level, [single] + ps.plans)
    rows = {r["name"]: r for r in comp.rows}
    # Level attitude, instantaneous rotations: symmetric plans cancel the horizontal drift
    # exactly, one position leaves it whole (r = 1).
    assert_allclose(rows["single"]["horizontal_drift_residual"], 1.0, rtol=0, atol=1e-12)
    for name in ("0/180", "0/120/240", "0/90/180/270"):
        assert_allclose(rows[name]["horizontal_drift_residual"], 0.0, rtol=0, atol=1e-12)
    # 0/180/0 with equal thirds: the 180 deg third is left over, |M_EN| = T/3 * sqrt 2 -> r = 1/3.
    assert_allclose(rows["0/180/0"]["horizontal_drift_residual"], 1.0 / 3.0, rtol=0, atol=1e-12)
    for r, res in zip(comp.rows, comp.results):
        m = evaluate(res.plan.problem, res.plan.schedule)
        assert r["predicted_sigma_arcsec"] == m["predicted_sigma_arcsec"]
        assert r["observability_rank"] == m["observability_rank"] and r["n_states"] == 12
        assert r["min_observability_degree"] == m["min_observability_degree"]
        assert r["positions"] == len(r["angles_deg"]) == len(r["dwells_s"]) == len(r["axes"])
        assert r["rotation_s"] == 0.0 and r["total_s"] == pytest.approx(120.0, abs=1e-9)
    # One static position leaves the east drift and the horizontal biases unobservable.
    assert rows["single"]["observability_rank"] < 12 <= rows["0/180"]["observability_rank"]
    json.dumps(comp.to_dict(), allow_nan=False)


def test_sort_by_any_numeric_column():
    real = [{"name": "a", "rotation_s": 2.0, "predicted_sigma_arcsec": {"heading": 3.0}},
            {"name": "b", "rotation_s": 1.0, "predicted_sigma_arcsec": {"heading": 1.0}},
            {"name": "c", "rotation_s": None, "predicted_sigma_arcsec": {"heading": 2.0}},
            {"name": "d", "rotation_s": 1.0, "predicted_sigma_arcsec": {"heading": 5.0}}]
    order = [r["name"] for r in C.sort_rows(real, "rotation_s")]
    assert order == ["b", "d", "a", "c"]      # ties keep their order, missing values last
    order = [r["name"] for r in C.sort_rows(real, "rotation_s", descending=True)]
    assert order == ["a", "b", "d", "c"]
    order = [r["name"] for r in C.sort_rows(real, "predicted_sigma_arcsec.heading", descending=True)]
    assert order == ["d", "a", "c", "b"]
    with pytest.raises(ProblemError, match="cannot rank by 'name'.*allowed: rotation_s"):
        C.sort_rows(real, "name")
    with pytest.raises(ProblemError, match="cannot rank by 'mc_heading_rms_arcsec'"):
        C.sort_rows(real, "mc_heading_rms_arcsec")


def test_text_table_lists_every_plan(paper_problem):
    comp = C.compare(paper_problem, C.collect_plans(paper_problem, design_positions=()),
                     sort="predicted_sigma_arcsec.heading")
    text = C.format_table(comp.rows)
    lines = text.splitlines()
    assert len(lines) == 2 + len(comp.rows)
    assert "sigma heading [arcsec]" in lines[0] and "MC" not in lines[0]
    heads = [r["predicted_sigma_arcsec"]["heading"] for r in comp.rows]
    assert heads == sorted(heads)
    for line, row in zip(lines[2:], comp.rows):
        assert line.startswith(row["name"]) and f"{row['predicted_sigma_arcsec']['heading']:.2f}" in line


# -- command line ----------------------------------------------------------------------
def test_cli_json_is_one_object_with_a_list_of_rows(capsys):
    code = main(["compare", str(PROBLEMS / "paper_two_position.toml"), str(PROBLEMS / "paper_single_position.toml"),
                 "--no-design", "--sort", "horizontal_drift_residual", "--descending", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"problem", "sort", "rows", "skipped", "warnings", "assumed"}
    assert out["problem"] == "paper_two_position"
    assert out["sort"] == {"column": "horizontal_drift_residual", "descending": True}
    assert isinstance(out["rows"], list) and len(out["rows"]) == 5
    r = [row["horizontal_drift_residual"] for row in out["rows"]]
    assert r == sorted(r, reverse=True)
    first = out["rows"][0]
    assert first["name"] == "paper_single_position: single position"
    assert_allclose(first["horizontal_drift_residual"], 1.0, rtol=0, atol=1e-12)
    for key in ("name", "source", "positions", "angles_deg", "axes", "dwells_s", "rotation_s", "total_s",
                "horizontal_drift_residual", "observability_rank", "n_states", "min_observability_degree",
                "predicted_sigma_arcsec"):
        assert all(key in row for row in out["rows"]), key
    assert set(first["predicted_sigma_arcsec"]) == {"heading", "pitch", "roll"}


def test_cli_text_and_errors(capsys, tmp_path):
    prob = str(PROBLEMS / "three_position_dual_axis.toml")
    assert main(["compare", prob, "--no-design", "--ideal-rotations"]) == 0
    out = capsys.readouterr().out
    assert "z0/z180/x90 (standard)" in out and "0/90/180/270" in out
    assert main(["compare", prob, "--no-design", "--sort", "bogus"]) == 2
    assert "cannot rank by 'bogus'" in capsys.readouterr().err
    assert main(["compare", prob, "--no-design", "--sort", "mc_heading_rms_arcsec"]) == 2
    assert "needs the Monte Carlo simulation" in capsys.readouterr().err
    assert main(["compare", prob, "--design", "two"]) == 2
    assert "--design" in capsys.readouterr().err
    assert main(["compare", prob, "--no-design", "--no-standard", "--no-reference"]) == 2
    assert "no plan to compare" in capsys.readouterr().err
    assert main(["compare", prob, str(tmp_path / "missing.json"), "--no-design"]) == 2
    assert "missing.json" in capsys.readouterr().err


# -- Monte Carlo and designer ------------------------------------------------------------
@pytest.mark.skipif(not SIM, reason="schedopt.sim.simulate is not available yet")
def test_simulated_rows_quote_the_monte_carlo_statistics(level):
    short = make_problem(fine=60.0)
    plans = C.standard_plans(short, ideal_rotations=True).plans[:1]
    comp = C.compare(short, plans, simulate=True, runs=4, seed=3)
    (res,) = comp.results
    e = np.asarray(res.simulation.errors)[:, 2] / units.ARCSEC
    row = res.row
    assert row["mc_runs"] == 4 == len(e)
    assert_allclose(row["mc_heading_rms_arcsec"], np.sqrt(np.mean(e**2)), rtol=1e-9, atol=0)
    assert_allclose(row["mc_heading_mean_arcsec"], np.mean(e), rtol=1e-9, atol=1e-12)
    assert "mc_heading_one_sigma_arcsec" in C.numeric_columns(comp.rows)
    # 95 % intervals of the same errors; the 1-sigma and RMS share the chi-square(n) interval.
    assert_allclose(row["mc_heading_mean_ci95_arcsec"], stats.mean_interval(e), rtol=1e-9, atol=1e-9)
    assert_allclose(row["mc_heading_rms_ci95_arcsec"], stats.rms_interval(e), rtol=1e-9, atol=0)
    assert row["mc_heading_one_sigma_ci95_arcsec"] == row["mc_heading_rms_ci95_arcsec"]
    lo, hi = row["mc_heading_one_sigma_ci95_arcsec"]
    assert lo < row["mc_heading_rms_arcsec"] < row["mc_heading_one_sigma_arcsec"] < hi
    # A single plan is its own best.
    assert row["mc_heading_best_plan"] == row["name"] and row["mc_heading_f_test_p"] == 1.0
    assert row["mc_heading_not_distinguishable_from_best"] is True
    json.dumps(comp.to_dict(), allow_nan=False)
    text = C.format_table(comp.rows)
    assert "1-sigma 95% CI [arcsec]" in text.splitlines()[0] and "vs best" in text.splitlines()[0]
    assert f"[{lo:.1f}, {hi:.1f}]" in text.splitlines()[2] and text.splitlines()[2].endswith("best")
    assert "F test" in text.splitlines()[-1]


def test_one_run_has_no_mean_or_one_sigma_interval():
    row = {"name": "a", "axes": ["z"], "angles_deg": [0.0], "mc_runs": 1, "mc_heading_rms_arcsec": 3.0}
    row.update(C.mc_intervals([3.0]))
    assert row["mc_heading_mean_ci95_arcsec"] is None and row["mc_heading_one_sigma_ci95_arcsec"] is None
    assert_allclose(row["mc_heading_rms_ci95_arcsec"], [3.0 / np.sqrt(sps.chi2.ppf(0.975, 1)),
                                                         3.0 / np.sqrt(sps.chi2.ppf(0.025, 1))], rtol=1e-12, atol=0)


def _mc_row(name, rms, runs=50):
    return {"name": name, "mc_runs": runs, "mc_heading_rms_arcsec": rms}


def test_marks_against_the_best_follow_the_f_test():
    """Constructed rows on either side of the critical ratio of F(50, 50) and F(20, 50)."""
    crit = sps.f.ppf(0.975, 50, 50)
    crit_20 = sps.f.ppf(0.975, 20, 50)
    best = 30.0
    rows = [_mc_row("inside", best * np.sqrt(crit) * (1 - 1e-6)),
            _mc_row("best", best),
            {"name": "no simulation", "predicted_sigma_arcsec": {"heading": 1.0}},
            _mc_row("outside", best * np.sqrt(crit) * (1 + 1e-6)),
            _mc_row("second tie", best),
            _mc_row("fewer runs, inside", best * np.sqrt(crit_20) * (1 - 1e-6), runs=20),
            _mc_row("fewer runs, outside", best * np.sqrt(crit_20) * (1 + 1e-6), runs=20)]
    C.mark_best(rows)
    by = {r["name"]: r for r in rows}
    assert all(r["mc_heading_best_plan"] == "best" for r in rows if "mc_runs" in r)
    assert "mc_heading_best_plan" not in by["no simulation"]
    flags = {r["name"]: r["mc_heading_not_distinguishable_from_best"] for r in rows if "mc_runs" in r}
    assert flags == {"inside": True, "best": True, "outside": False, "second tie": True,
                     "fewer runs, inside": True, "fewer runs, outside": False}
    assert_allclose(by["inside"]["mc_heading_f_test_p"], 0.05, rtol=1e-4, atol=0)
    assert_allclose(by["second tie"]["mc_heading_f_test_p"], 1.0, rtol=0, atol=1e-12)
    assert [C.vs_best(r) for r in rows] == ["tie", "best", None, "worse", "tie", "tie", "worse"]
    # The marks do not depend on the row order; ranking keeps them.
    again = [dict(_mc_row(r["name"], r["mc_heading_rms_arcsec"], r["mc_runs"])) for r in reversed(rows)
             if "mc_runs" in r]
    C.mark_best(again)
    assert {r["name"]: r["mc_heading_not_distinguishable_from_best"] for r in again} == flags
    assert [r["name"] for r in C.sort_rows(rows, "mc_heading_rms_arcsec")][:2] == ["best", "second tie"]
    # Without any Monte Carlo row nothing is added.
    plain = [{"name": "x"}]
    assert C.mark_best(plain) == [{"name": "x"}]


@pytest.mark.skipif(not DESIGN, reason="schedopt.design.design is not available yet")
def test_designed_plan_is_a_row_with_its_solver_result(paper_problem):
    ps = C.designed_plans(paper_problem, positions=(2,), ideal_rotations=True)
    assert len(ps.plans) + len(ps.skipped) == 1
    for p in ps.plans:
        assert p.source == "designed" and p.design is not None and p.schedule.n_positions == 2
        row = C.compare(paper_problem, [p]).rows[0]
        # The optimal two-position plan of the paper: 180 deg apart, equal dwells.
        assert_allclose(abs(row["angles_deg"][1] - row["angles_deg"][0]), 180.0, rtol=0, atol=1.0)
    for s in ps.skipped:
        assert s["reason"].startswith("design failed")


# -- robustness -----------------------------------------------------------------------
BOX = """
[uncertainty]
sampling = "vertices"
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""


def _box(target_arcsec=None):
    from schedopt.problem import loads_problem
    text = (PROBLEMS / "paper_two_position.toml").read_text()
    if target_arcsec is not None:
        text = text.replace('kind = "drift"', f'kind = "drift"\nheading_target_arcsec = {target_arcsec}')
    return loads_problem(text + BOX, "paper_box.toml")


def test_robustness_section_is_there_only_with_an_uncertainty_set():
    from schedopt.covariance import predict
    from schedopt.uncertainty import scenarios
    plain = load_problem(PROBLEMS / "paper_two_position.toml")
    comp = C.compare(plain, C.collect_plans(plain, design_positions=()))
    assert comp.robustness is None and "robustness" not in comp.to_dict()
    assert not any(k in r for r in comp.rows for k in C.ROBUST_KEYS)
    assert "worst sigma" not in C.format_table(comp.rows)

    p = _box(target_arcsec=150)
    comp = C.compare(p, C.collect_plans(p, design_positions=()), sort="worst_regret")
    rob = comp.robustness
    assert rob["rule"] == "worst" and len(rob["scenarios"]) == 8 and rob["left_out"] == []
    assert {x["name"] for x in rob["plans"]} == {r["name"] for r in comp.rows}
    sc = scenarios(p)
    for r in comp.rows:
        plan = next(x.plan for x in comp.results if x.plan.name == r["name"])
        sig = np.array([predict(s.problem, plan.schedule).attitude_sigma[-1, 2] for s in sc]) / units.ARCSEC
        assert_allclose(r["worst_heading_arcsec"], sig.max(), rtol=1e-12)
        assert_allclose(r["mean_heading_arcsec"], sig.mean(), rtol=1e-12)
        # minimum time of the pattern: every scenario meets the target there
        mt = rob["min_time"]["plans"][r["name"]]
        assert r["min_time_s"] == mt["min_time_s"]
        if mt["feasible"]:
            from schedopt.robust import scaled_schedule
            s = scaled_schedule(plan.schedule, mt["min_time_s"])
            assert max(predict(q.problem, s).attitude_sigma[-1, 2] for q in sc) <= 150 * units.ARCSEC
    regrets = [r["worst_regret"] for r in comp.rows]
    assert regrets == sorted(regrets) and comp.sort["column"] == "worst_regret"
    # the sensitivities of the most robust plan, its derivatives checked against the core
    sens = rob["sensitivities"]
    assert sens["plan"] == min(rob["plans"], key=lambda x: x["worst_arcsec"])["name"]
    assert all(i["fd_agrees"] for i in sens["items"])
    text = C.format_table(comp.rows)
    assert "worst sigma heading [arcsec]" in text and "min time [s]" in text
    text = C.format_robustness(rob)
    assert "in 8 scenarios" in text and "minimum time for 150 arcsec" in text and "sensitivities of 0/180/0" in text
    assert text.count("vertex ") == 8 and "DIFFERS" not in text


def test_cli_compare_json_carries_the_robustness_section(tmp_path, capsys):
    path = tmp_path / "box.toml"
    path.write_text((PROBLEMS / "paper_two_position.toml").read_text() + BOX)
    code = main(["compare", str(path), "--no-design", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and len(out["robustness"]["scenarios"]) == 8
    assert all("worst_regret" in r for r in out["rows"])
