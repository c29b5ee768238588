import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import fsolve

from schedopt import covariance, equivalent as eq, metrics, quasistatic as qs, symbolic as sy, units
from schedopt.cli import main
from schedopt.design import DesignResult, axis_sequences, design, design_pareto
from schedopt.design import convex
from schedopt.design.evaluation import exact_schedule
from schedopt.problem import load_problem, reference_schedule
from schedopt.schedule import Schedule
from schedopt.spec import SpecError

from conftest import FULL, PROBLEMS, make_problem

PAPER = PROBLEMS / "paper_two_position.toml"
THREE = PROBLEMS / "three_position_single_axis.toml"


def _tilted(seed):
    rng = np.random.default_rng(seed)
    return dict(pitch=float(rng.uniform(-20, 20)), roll=float(rng.uniform(-25, 25)),
                heading=float(rng.uniform(0, 360)))


def _sep_deg(a, b):
    """|a - b| folded to [0, 180] [deg]."""
    d = abs((np.degrees(a - b) + 180.0) % 360.0 - 180.0)
    return d


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_position_ideal_drift_is_half_turn_with_equal_dwells(seed):
    p = make_problem(positions=2, **_tilted(seed))
    res = design(p, ideal_rotations=True, starts=4, seed=seed)
    assert res.status == "optimal"
    s = res.schedule
    assert abs(_sep_deg(s.angles[1], s.angles[0]) - 180.0) <= 0.1
    assert_allclose(s.dwells[0], s.dwells[1], rtol=5e-3)
    assert_allclose(s.total, p.alignment.fine_time, rtol=1e-12)
    # the residual is the floor of the unmodulated eps_z column, r = |C_b^n[E,N rows, z]| / sqrt 2
    q = p.attitude.mat_nb[:, 2]
    assert_allclose(res.metrics["horizontal_drift_residual"], np.hypot(q[0], q[1]) / np.sqrt(2), rtol=1e-9)


def test_two_position_real_rotations_overshoot_the_half_turn():
    # With a 7 s rotation the turn itself integrates C_s^n along 0..180 deg: its mean
    # points to 90 deg. The designer overshoots to 180 + delta so that the two equal
    # dwells leave exactly the opposite residual; the x, y columns of M still cancel.
    p = load_problem(PAPER)
    res = design(p)
    assert res.status == "optimal"
    s = res.schedule
    m = eq.drift_integral_matrix(s, p.attitude.mat_nb)
    assert_allclose(m[:, :2], 0.0, atol=1e-7 * s.total)
    assert_allclose(s.total, 240.0, rtol=1e-12)
    assert_allclose(s.dwells.sum() + s.rotation_time, 240.0, rtol=1e-12)
    assert_allclose(s.dwells[0], s.dwells[1], rtol=1e-6)  # the turn's integral is symmetric
    delta = abs(s.angles[1]) - np.pi
    assert 0.5 * units.DEG < delta < 5 * units.DEG

    # Independent check: solve t (1 + e^{i alpha}) + int e^{i theta} = 0 with the exact
    # quadrature of schedopt.equivalent for (alpha, t).
    def cancel(v):
        alpha, t1 = v
        rot = p.mechanism.rotation_time(alpha)
        sch = Schedule.from_angles([0.0, alpha], [t1, 240.0 - rot - t1], p.mechanism)
        a = eq.drift_integral_matrix(sch, np.eye(3))
        return [a[0, 0], a[1, 0]]

    alpha, t1 = fsolve(cancel, [np.pi + 0.03, 116.0], xtol=1e-13)
    assert_allclose(abs(s.angles[1]), alpha, rtol=1e-7)
    assert_allclose(s.dwells[0], t1, rtol=1e-6)


@pytest.mark.parametrize("ideal", [True, False], ids=["ideal", "real"])
def test_three_position_drift_cancels_the_modulated_columns_and_breaks_the_tie(ideal):
    p = load_problem(THREE)
    res = design(p, objective="drift", ideal_rotations=ideal, starts=6)
    assert res.status == "optimal"
    s = res.schedule
    mat_nb = p.attitude.mat_nb
    m = eq.drift_integral_matrix(s, mat_nb)
    # x, y columns cancel exactly; the z column is T C_b^n e_z whatever the schedule
    assert_allclose(m[:, :2], 0.0, atol=1e-7 * s.total)
    assert_allclose(m[:, 2], s.total * mat_nb[:, 2], rtol=1e-12)
    assert_allclose(res.metrics["horizontal_drift_residual"], sy.drift_lower_bound(p, ("z",)), rtol=1e-7)
    # The optimum is a two-parameter family (4 free variables, 2 cancellation
    # equations); the tie is broken by the predicted heading.
    tb = res.solver["tie_break"]
    assert tb["flat_directions"] == 2 and tb["applied"]
    h = res.metrics["predicted_sigma_arcsec"]["heading"]
    assert_allclose(h, tb["heading_arcsec"], rtol=1e-12)
    assert h <= tb["heading_range_arcsec"][1]
    # equal spacing 0/120/240 with equal dwells is a member of the family; the chosen
    # member predicts a heading at least as good
    eqs, _ = exact_schedule(res.problem, ("z",) * 3, [0.0, 2 * np.pi / 3, 4 * np.pi / 3],
                            [80.0, 80.0, 80.0])
    eqs = Schedule.from_angles(eqs.angles, np.full(3, (240.0 - eqs.rotation_time) / 3), res.problem.mechanism)
    assert eq.horizontal_drift_residual(eq.drift_integral_matrix(eqs, mat_nb), 240.0) >= \
        res.metrics["horizontal_drift_residual"] * (1 - 1e-9)
    assert h <= covariance.predict(res.problem, eqs).attitude_sigma[-1][2] / units.ARCSEC


def _brute_force(problem, angle_step, dwell_step):
    fam = problem.family
    t = problem.alignment.fine_time
    best = (np.inf, None)
    for a in np.arange(fam.angle_min, fam.angle_max + 1e-9, angle_step):
        rot = problem.mechanism.rotation_time(a)
        for t1 in np.arange(fam.min_dwell, t - fam.min_dwell - rot + 1e-9, dwell_step):
            s = Schedule.from_angles([0.0, a], [t1, t - rot - t1], problem.mechanism)
            h = covariance.predict(problem, s).attitude_sigma[-1][2]
            if h < best[0]:
                best = (h, s)
    return best


def test_heading_design_beats_a_dense_brute_force_grid():
    p = make_problem(fine=120.0, positions=2, pitch=2.0, roll=-1.0, heading=30.0, vrw=2.0, vel_noise=1e-4)
    p = p.replace(objective=p.objective.replace(kind="heading"))
    res = design(p, starts=4)
    assert res.status == "locally_optimal"
    s = res.schedule
    reported = res.metrics["predicted_sigma_arcsec"]["heading"]
    core = covariance.predict(res.problem, s).attitude_sigma[-1][2] / units.ARCSEC
    assert_allclose(reported, core, rtol=1e-12)
    assert_allclose(res.objective["value"], core, rtol=1e-12)
    assert_allclose(s.total, 120.0, rtol=1e-12)
    step_a, step_d = (5 * units.DEG, 2.0) if FULL else (15 * units.DEG, 5.0)
    grid_best, grid_sched = _brute_force(res.problem, step_a, step_d)
    assert reported <= grid_best / units.ARCSEC * (1 + 1e-9), (s, grid_sched)


def test_infeasible_time_budget_is_reported_not_optimal():
    p = make_problem(fine=19.0, positions=2)
    res = design(p)
    assert res.status == "infeasible" and res.schedule is None
    assert "20 s" in res.message and "19 s" in res.message
    # The rotations needed to cancel the drift do not fit: r <= 0.05 needs about a
    # half turn (6 s at 30 deg/s) but only 4 s are left beside the two 10 s dwells.
    p = make_problem(fine=24.0, positions=2)
    p = p.replace(objective=p.objective.replace(drift_residual_max=0.05))
    res = design(p, starts=3)
    assert res.status == "infeasible" and res.schedule is None
    assert "drift_residual_max" in res.message and "Infeasible" in res.message
    d = res.to_dict()
    assert d["status"] == "infeasible" and d["schedule"] is None


def test_dual_axis_lowers_the_floor_of_a_single_axis():
    p = load_problem(PROBLEMS / "three_position_dual_axis.toml")
    res = design(p, starts=2)
    assert res.success
    assert len(res.solver["sequences"]) == 4 == len(axis_sequences(p.family))
    single = sy.drift_lower_bound(p, ("z",))
    assert res.metrics["horizontal_drift_residual"] < 0.6 * single
    assert "x" in res.schedule.axes
    # the designer never does worse than the problem's own dual-axis reference plan
    ref = reference_schedule(p)
    ref = Schedule.from_angles(ref.angles, ref.dwells + (240.0 - ref.total) / 3, p.mechanism, ref.axes)
    assert res.metrics["horizontal_drift_residual"] <= metrics.evaluate(p, ref)["horizontal_drift_residual"]


def test_observability_design_attains_the_moment_bound():
    p = load_problem(THREE)
    res = design(p, objective="observability", starts=3)
    assert res.status == "optimal"
    bound = convex.observability_bound(p, "z")["value"]
    assert_allclose(res.objective["value"], bound, rtol=1e-6)
    # the bound holds for every single-axis schedule, rotations included
    rng = np.random.default_rng(5)
    for _ in range(10):
        s = Schedule.from_angles(np.concatenate([[0.0], rng.uniform(-6, 6, 3)]), rng.uniform(10, 55, 4),
                                 p.mechanism)
        s = Schedule.from_angles(s.angles, s.dwells * (240.0 - s.rotation_time) / s.dwells.sum(), p.mechanism)
        assert qs.criterion(qs.information(p, s)) >= bound - 1e-6 * abs(bound)
    chk = res.solver["dwell_check"]
    assert chk["status"] in ("optimal", "optimal_inaccurate")
    assert chk["schedule_value"] <= chk["value"] + 1e-6
    assert res.objective["value"] <= qs.criterion(qs.information(p, reference_schedule(p)))
    # equally optimal schedules are told apart by the predicted heading
    assert res.solver["tie_break"]["applied"]
    h = res.solver["tie_break"]["heading_range_arcsec"]
    assert_allclose(res.metrics["predicted_sigma_arcsec"]["heading"], h[0], rtol=1e-12)


def test_weighted_objective_is_the_weighted_sum_of_core_terms():
    p = make_problem(fine=120.0, positions=2, pitch=2.0, roll=-1.0, heading=30.0, vrw=2.0, vel_noise=1e-4)
    p = p.replace(objective=p.objective.replace(kind="weighted", weights=(("drift", 2.0), ("heading", 1.0))))
    res = design(p, starts=2)
    assert res.success
    o = res.objective
    ref = o["heading_reference_arcsec"]
    r = o["terms"]["generalised_drift_residual"]
    h = o["terms"]["heading_sigma_arcsec"]
    assert_allclose(o["value"], 2.0 * r ** 2 + (h / ref) ** 2, rtol=1e-12)
    assert_allclose(h, res.metrics["predicted_sigma_arcsec"]["heading"], rtol=1e-12)


def test_result_serialises_and_loads_as_a_schedule(tmp_path):
    p = load_problem(PAPER)
    res = design(p, ideal_rotations=True, starts=2)
    assert isinstance(res, DesignResult)
    d = json.loads(res.to_json())
    for k in ("status", "schedule", "metrics", "solver"):
        assert k in d
    assert set(d["schedule"]) >= {"positions", "transitions", "total_s"}
    assert set(d["schedule"]["positions"][0]) >= {"axis", "angle_deg", "dwell_s"}
    assert "duration_s" in d["schedule"]["transitions"][0]
    assert set(d["metrics"]) >= {"horizontal_drift_residual", "predicted_sigma_arcsec", "observability_rank",
                                 "min_observability_degree"}
    assert set(d["metrics"]["predicted_sigma_arcsec"]) == {"heading", "pitch", "roll"}
    assert set(d["solver"]) >= {"starts", "iterations", "wall_s"}
    assert d["solver"]["starts"] == len([r for r in d["solver"]["runs"]])
    path = res.save(tmp_path / "out")
    assert path.name == "design.json"
    back = Schedule.load(path)
    assert back == res.schedule
    assert_allclose(back.total, 240.0, rtol=1e-12)
    # the result itself round-trips losslessly through its dictionary and the file
    again = DesignResult.from_dict(d, problem=res.problem)
    assert again.to_dict() == d
    assert again.schedule == res.schedule and again.success
    loaded = DesignResult.from_dict(json.loads(path.read_text()))
    assert loaded.to_dict() == d and loaded.problem == d["problem"]
    # the solver record reads like the JSON dictionary
    assert res.solver["starts"] == d["solver"]["starts"] and "certificate" in res.solver
    assert dict(res.solver) == d["solver"]


def test_seeded_design_is_reproducible_and_bad_input_is_rejected():
    p = load_problem(THREE)
    a = design(p, objective="observability", starts=3, seed=11)
    b = design(p, objective="observability", starts=3, seed=11)
    assert a.schedule == b.schedule
    assert [r["x0"] if "x0" in r else r["angles_deg"] for r in a.solver["runs"]] == \
        [r["x0"] if "x0" in r else r["angles_deg"] for r in b.solver["runs"]]
    with pytest.raises(SpecError):
        design(p, objective="speed")
    with pytest.raises(SpecError):
        design(p, positions=0)
    with pytest.raises(SpecError):
        design(p, axes_sequences=[("z", "z")])
    with pytest.raises(SpecError):
        design(p, axes_sequences=[("z", "x", "z")])


def test_cli_design_json_out_and_exit_codes(tmp_path, capsys):
    code = main(["design", str(PAPER), "--ideal-rotations", "--starts", "2", "--json", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    d = json.loads(out)  # exactly one JSON object
    assert d["status"] == "optimal"
    assert abs(abs(d["schedule"]["positions"][1]["angle_deg"]) - 180.0) <= 0.1
    assert (tmp_path / "design.json").exists()
    code = main(["drift", str(PAPER), "--schedule", str(tmp_path / "design.json"), "--ideal-rotations", "--json"])
    drift = json.loads(capsys.readouterr().out)
    assert code == 0
    assert_allclose(drift["horizontal_drift_residual"], d["metrics"]["horizontal_drift_residual"], rtol=1e-12)

    bad = tmp_path / "short.toml"
    text = PAPER.read_text().replace("fine_s = 240.0", "fine_s = 15.0")
    text = text[:text.index("[reference]")] + text[text.index("[objective]"):]  # the plan would not fit
    bad.write_text(text)
    code = main(["design", str(bad), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 1 and d["status"] == "infeasible"
    code = main(["design", str(PAPER), "--positions", "0"])
    assert code == 2
    assert "positions" in capsys.readouterr().err


def test_pareto_front_trades_drift_for_heading():
    p = make_problem(fine=120.0, positions=2, pitch=2.0, roll=-1.0, heading=30.0, vrw=2.0, vel_noise=1e-4)
    front = design_pareto(p, 3, starts=2)
    assert len(front) == 3 and all(r.success for r in front)
    r = [f.metrics["horizontal_drift_residual"] for f in front]
    h = [f.metrics["predicted_sigma_arcsec"]["heading"] for f in front]
    # drift end first; every point meets its epsilon constraint; heading improves along the front
    assert r[0] <= r[1] * (1 + 1e-9) and r[1] <= r[2] * (1 + 1e-6)
    assert front[1].problem.objective.drift_residual_max is not None
    assert r[1] <= front[1].problem.objective.drift_residual_max * (1 + 1e-9)
    assert h[2] <= h[1] * (1 + 1e-6) and h[1] <= h[0] * (1 + 1e-6)


def test_heading_epsilon_constraint_holds_in_the_analysis_core():
    # Drift-optimal sigma 70.415", heading-optimal 70.371": a limit in between is met
    # by the core's sigma (the model limit is calibrated against it), at the price of
    # a drift residual above its floor.
    p = make_problem(fine=120.0, positions=2, pitch=2.0, roll=-1.0, heading=30.0, vrw=2.0, vel_noise=1e-4)
    limit = 70.39 * units.ARCSEC
    p = p.replace(objective=p.objective.replace(kind="drift", heading_sigma_max=limit))
    res = design(p, starts=2)
    assert res.success
    h = covariance.predict(res.problem, res.schedule).attitude_sigma[-1][2]
    assert h <= limit * (1 + 1e-9)
    assert res.metrics["horizontal_drift_residual"] > sy.drift_lower_bound(p, ("z",)) * 1.01


def test_duplicate_positions_are_reported_as_distinct_orientations():
    # Three positions for the heading of the paper problem: the optimum turns over and
    # comes back, its third position is physically its first.
    p = load_problem(PAPER)
    res = design(p, positions=3, objective="heading", starts=2)
    groups = res.distinct_orientations
    assert len(groups) == 2
    assert groups[0]["positions"] == [1, 3] and groups[1]["positions"] == [2]
    assert_allclose(groups[0]["dwell_s"], res.schedule.dwells[0] + res.schedule.dwells[2], rtol=1e-12)
    assert "2 distinct orientations" in res.message and "1 and 3" in res.message
    assert res.to_dict()["distinct_orientations"] == groups
    # the two-position optimum needs both of its orientations
    two = design(p, ideal_rotations=True, starts=1)
    assert len(two.distinct_orientations) == 2 and "distinct orientation" not in two.message


def test_distinct_orientations_compare_imu_attitudes_not_angles():
    from schedopt.design.orientations import ORIENTATION_TOLERANCE, distinct_orientations, rotation_angle
    mech = load_problem(PAPER).mechanism.replace(axes=("z", "x"), ideal=True)
    s = Schedule.from_angles(np.radians([0.0, 180.0, 360.0, 181.0, 90.0]), [10, 20, 30, 40, 50], mech,
                             ["z", "z", "z", "z", "x"])
    g = distinct_orientations(s)
    assert [x["positions"] for x in g] == [[1, 3], [2, 4], [5]]
    assert_allclose([x["dwell_s"] for x in g], [40.0, 60.0, 50.0], rtol=1e-15)
    assert_allclose(g[1]["spread_deg"], 1.0, rtol=1e-9)
    # z 180 then x 90 differs from z 180 by 90 deg (the x gimbal tilts the IMU)
    assert_allclose(rotation_angle(np.eye(3), np.diag([-1.0, -1.0, 1.0])), np.pi, rtol=1e-15)
    near = Schedule.from_angles([0.0, 0.999 * ORIENTATION_TOLERANCE], [10, 10], mech)
    far = Schedule.from_angles([0.0, 1.001 * ORIENTATION_TOLERANCE], [10, 10], mech)
    assert len(distinct_orientations(near)) == 1 and len(distinct_orientations(far)) == 2


def test_interrupt_during_the_search_raises_and_returns_no_status(monkeypatch):
    # CasADi turns Ctrl-C during a solve into a status and carries on; the designer
    # checks for a recorded signal after every IPOPT run.
    import signal

    from schedopt import _interrupt
    from schedopt.design import nlp as nlp_mod

    p = load_problem(PAPER)
    calls = []
    solve = nlp_mod.FamilyNLP.solve

    def interrupted_solve(self, *a, **k):
        calls.append(1)
        out = solve(self, *a, **k)
        monkeypatch.setattr(_interrupt, "_received", signal.SIGINT)
        return out

    monkeypatch.setattr(nlp_mod.FamilyNLP, "solve", interrupted_solve)
    with pytest.raises(_interrupt.Interrupted) as err:
        design(p, starts=3)
    assert err.value.signum == signal.SIGINT and len(calls) == 1


def test_progress_counts_one_step_per_start(capsys):
    p = load_problem(PAPER)
    res = design(p, ideal_rotations=True, starts=2, progress=True)
    err = capsys.readouterr().err
    n = res.solver["starts"]
    assert f"design: {n}/{n} start" in err
    design(p, ideal_rotations=True, starts=2, progress=False)
    assert capsys.readouterr().err == ""


def test_zero_bias_is_known_and_designs_like_a_tiny_bias():
    # A bias declared 0 is not estimated (its state leaves the filter); the design
    # must predict what a bias too small to matter predicts.
    kw = dict(fine=120.0, positions=2, pitch=2.0, roll=-1.0, heading=30.0, vrw=2.0, vel_noise=1e-4)
    zero = make_problem(accel_bias=0.0, **kw)
    tiny = make_problem(accel_bias=1e-6, **kw)
    zero = zero.replace(objective=zero.objective.replace(kind="heading"))
    tiny = tiny.replace(objective=tiny.objective.replace(kind="heading"))
    a, b = design(zero, starts=2), design(tiny, starts=2)
    assert a.success and b.success
    ha, hb = (r.metrics["predicted_sigma_arcsec"]["heading"] for r in (a, b))
    assert_allclose(ha, hb, rtol=1e-6)
    # the zero biases left the designer's model (the tiny ones are carried)
    assert not sy.RiccatiModel(zero).use_accel and sy.RiccatiModel(tiny).use_accel


def test_drift_estimation_objective_modulates_the_rotation_axis_drift():
    # Single-axis plans leave eps_z at its prior; the dual-axis problem's drift design
    # does too (98 %). The D-optimal drift criterion of the Riccati model tilts the
    # IMU about x and brings eps_z well below its prior, at least as low as the
    # hand-made z0/x90/z180/x0 plan.
    p = load_problem(PROBLEMS / "three_position_dual_axis.toml")
    i = covariance.predict(p, reference_schedule(p)).states.index("eps_z")
    prior = p.imu.gyro.bias[2]
    hand = Schedule.from_angles(np.radians([0.0, 90.0, 180.0, 0.0]), np.zeros(4), p.mechanism, ["z", "x", "z", "x"])
    hand = Schedule.from_angles(hand.angles, np.full(4, (240.0 - hand.rotation_time) / 4), p.mechanism, hand.axes)
    hand_sigma = covariance.predict(p, hand).sigma[-1][i]
    res = design(p, objective="drift_estimation", starts=2)
    assert res.success and "x" in res.schedule.axes
    sigma = covariance.predict(res.problem, res.schedule).sigma[-1][i]
    assert sigma <= 0.6 * prior
    assert sigma <= hand_sigma
    ratio = res.objective["terms"]["drift_sigma_ratio"]
    assert_allclose(ratio[2], sigma / prior, rtol=1e-9)
    drift = design(p, objective="drift", starts=2)
    assert covariance.predict(drift.problem, drift.schedule).sigma[-1][i] > 0.9 * prior


def test_cli_prints_the_distinct_orientations(capsys):
    code = main(["design", str(PAPER), "--positions", "3", "--objective", "heading", "--starts", "1"])
    out = capsys.readouterr().out
    assert code == 0
    assert "distinct orientations: 2 of 3 positions" in out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mems_north_finder", "tactical_fog_indexing"])
def test_north_finding_problems_design_four_position_indexing(name, tmp_path):
    # The designer works for MEMS and tactical north-finding (Gauss-Markov and scale-factor
    # states, the heading-free stage for MEMS), and its 4-position plan is no worse on the
    # analysis core than the standard 0/90/180/270 indexing.
    from schedopt import compare as C
    from schedopt.covariance import predict
    from schedopt.report import build_report
    p = load_problem(PROBLEMS / f"{name}.toml")
    res = design(p, positions=4, starts=4 if not FULL else None)
    assert res.success and res.schedule.n_positions == 4
    std = C.standard_plans(p)
    quad = next(q for q in std.plans if q.name == "0/90/180/270")
    ref = predict(p, quad.schedule).attitude_sigma[-1, 2]
    got = predict(p, res.schedule).attitude_sigma[-1, 2]
    assert got <= ref * (1 + 1e-9), (got, ref)
    assert res.metrics["predicted_sigma_arcsec"]["heading"] == pytest.approx(got / units.ARCSEC, rel=1e-9)
    plans = C.PlanSet([quad, C.Plan("designed 4-position", res.schedule, p, "designed", "design", res)])
    rep = build_report(p, tmp_path / "r", plans, simulate=True, runs=6, seed=1)
    assert rep.html.exists() and len(rep.comparison.rows) == 2


def test_convex_starts_do_not_depend_on_what_was_solved_before():
    # convex keeps one parametrised cvxpy problem per structure. Warm-started from the
    # last solve (cvxpy's default), it returned another of the equally optimal dwell
    # allocations of the drift residual (here paper_single_position's), so a design's
    # starts, and through them its result, depended on the designs run before it.
    from schedopt.design import starts
    from schedopt.design.designer import prepare

    def run(name):
        p = prepare(load_problem(PROBLEMS / f"{name}.toml"), 3, "drift", False, None, None, None, None)
        return starts.convex_starts(p, ("z",) * 3, {"drift": 1.0})[0]

    convex._COMPILED.clear()
    fresh = run("paper_two_position")
    convex._COMPILED.clear()
    run("paper_single_position")
    after = run("paper_two_position")
    assert len(fresh) == len(after) > 0
    for (a0, d0, _), (a1, d1, _) in zip(fresh, after):
        assert np.array_equal(a0, a1) and np.array_equal(d0, d1)


def test_tunable_programme_runs_as_the_plain_and_as_the_projection_programme():
    # One tunable programme serves the observability multi-start (scale 1, no proximal
    # term) and the tie-break's projection (proximal weight): the same runs as the two
    # programmes it replaces, bit for bit.
    from schedopt.design.nlp import FamilyNLP
    from schedopt.design.tiebreak import PROJECTION_WEIGHT

    p = load_problem(PROBLEMS / "three_position_single_axis.toml")
    axes = ("z",) * 3
    plain = FamilyNLP(p, axes, {"observability": 1.0})
    proj = FamilyNLP(p, axes, {"observability": 1.0}, proximal=PROJECTION_WEIGHT)
    tun = FamilyNLP(p, axes, {"observability": 1.0}, tunable=True)
    s = reference_schedule(p)
    x0 = plain.x_of(s.angles + 0.3, s.dwells * 0.9)
    pairs = [(plain.solve(x0, "a"), tun.solve(x0, "a")),
             (proj.solve(x0, "b", anchor=x0), tun.solve(x0, "b", anchor=x0, proximal=PROJECTION_WEIGHT))]
    for u, v in pairs:
        assert u.success and v.success
        assert u.iterations == v.iterations
        assert np.array_equal(u.angles, v.angles) and np.array_equal(u.dwells, v.dwells)
        assert u.objective == v.objective
    assert pairs[0][0].objective != pairs[1][0].objective
    with pytest.raises(ValueError, match="tunable"):
        plain.solve(x0, "c", scale=2.0)


def test_the_core_evaluator_answers_a_point_again_from_its_first_evaluation():
    """A point asked for twice is evaluated once; the answer is the core's at that point,
    and a point one ulp away is a new evaluation."""
    from schedopt.design.evaluation import CoreEvaluator, core_terms
    prob = load_problem(PROBLEMS / "paper_two_position.toml")
    ev = CoreEvaluator(prob, {"heading": 1.0}, 1.0)
    angles, dwells = np.array([0.0, np.pi]), np.array([100.0, 100.0])
    first = ev(("z", "z"), angles, dwells)
    assert ev(("z", "z"), angles.copy(), dwells.copy()) is first and ev.evaluations == 1
    sch, _ = exact_schedule(prob, ("z", "z"), angles, dwells)
    assert first[2]["heading_sigma"] == core_terms(prob, sch, heading=True, observability=False)["heading_sigma"]
    ev(("z", "z"), angles, np.nextafter(dwells, np.inf))
    assert ev.evaluations == 2
