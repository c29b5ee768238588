"""Monte Carlo simulator: truth check, known error budgets, consistency, reproducibility, CLI."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.stats import chi2

from conftest import FULL, PROBLEMS, make_problem
from schedopt import earth, units
from schedopt.cli import main
from schedopt.problem import load_problem, reference_schedule
from schedopt.schedule import Schedule
from schedopt.sim import SimulationResult, one_sigma, simulate
from schedopt.spec import SpecError

ARCSEC = units.ARCSEC


def _short_problem(fine=60.0, heading_sigma_deg=0.1, **kw):
    """Paper-like IMU with a short fine alignment; modest initial heading uncertainty keeps
    the sampled initial errors inside the small-angle model."""
    p = make_problem(fine=fine, vel_noise=1e-4, vrw=2.0, **kw)
    return p.replace(alignment=p.alignment.replace(initial_heading_sigma=heading_sigma_deg * units.DEG))


def _flip(problem, dwell):
    return Schedule.from_angles(np.radians([0.0, 180.0]), [dwell, dwell], problem.mechanism)


def test_error_free_data_give_the_true_attitude_after_five_minutes(paper_problem):
    # Coarse alignment, 0/180 deg schedule with its trapezoidal flip and the filter fed with
    # noise-free zero-velocity measurements: whatever is left is the mechanisation's own error.
    res = simulate(paper_problem, reference_schedule(paper_problem), runs=2, seed=0,
                   imu_errors=False, measurement_noise=False)
    assert np.max(np.abs(res.errors)) / ARCSEC < 1e-3             # measured: 3e-5 arcsec
    assert_allclose(res.errors[0], res.errors[1], rtol=0, atol=0)  # no randomness left


def test_single_position_constant_drift_gives_the_gyrocompass_limit():
    # Only a constant drift of 0.005 deg/h (1-sigma per axis): the heading error of each run
    # is -eps_E / (W cos L), so the RMS over runs tends to 0.005 deg/h / (W cos L) = 82.9 arcsec.
    p = make_problem(arw=0.0, vrw=0.0, accel_bias=0.0, vel_noise=1e-4, positions=1)
    sched = Schedule.from_angles([0.0], [240.0], p.mechanism)
    runs = 400 if FULL else 120
    res = simulate(p, sched, runs=runs, seed=3)
    w_cos = earth.RATE * np.cos(p.site.latitude)
    eps_e = (res.truth["gyro_bias"] @ p.attitude.mat_nb.T)[:, 0]    # C_s^n = C_b^n at 0 deg
    assert_allclose(res.errors[:, 2] / ARCSEC, -eps_e / w_cos / ARCSEC, rtol=0, atol=5.0)
    limit = 0.005 * units.DPH / w_cos
    rms = np.sqrt(np.mean(res.errors[:, 2] ** 2))
    # Sampling spread of an RMS of n normals: about 1/sqrt(2n); allow three of them.
    assert rms == pytest.approx(limit, rel=3.0 / np.sqrt(2 * runs))
    assert res.predicted_sigma[2] == pytest.approx(limit, rel=2e-3)
    assert limit / ARCSEC == pytest.approx(82.9, abs=0.1)


@pytest.mark.slow
def test_matched_models_give_consistent_errors():
    # Truth and filter match (constant biases, white noise, initial errors drawn from P0):
    # NEES inside its 95 % chi-square bounds, and the spread of each angle as predicted.
    fine = 240.0 if FULL else 60.0
    runs = 1000 if FULL else 200
    p = _short_problem(fine=fine)
    res = simulate(p, _flip(p, fine / 2 - 3.5), runs=runs, seed=5, initial="sampled")
    assert res.nees["lower"] <= res.nees["mean"] <= res.nees["upper"]
    att = res.nees["attitude"]
    assert att["lower"] <= att["mean"] <= att["upper"]
    assert res.nees["consistent"] and att["consistent"]
    # Every state group on its own: mean NEES of runs x dof ~ chi2(runs dof) / runs (99.9 %).
    assert set(res.nees["groups"]) == {"velocity", "attitude", "drift", "bias"}
    for name, g in res.nees["groups"].items():
        k = g["dof"] * runs
        assert chi2.ppf(0.0005, k) / runs < g["mean"] < chi2.ppf(0.9995, k) / runs, (name, g["mean"])
    # sum e^2 / sigma^2 ~ chi2(runs) per angle; 99.9 % two-sided bounds.
    ratio = np.sum(res.errors ** 2, axis=0) / res.predicted_sigma ** 2
    lo, hi = chi2.ppf(0.0005, runs), chi2.ppf(0.9995, runs)
    assert np.all((ratio > lo) & (ratio < hi)), ratio / runs


def test_coarse_start_is_conservative_for_the_paper_prior(paper_problem):
    # P0 of the paper problem (60 arcsec level, 1 deg heading) is far wider than what coarse
    # alignment leaves, so the attitude NEES sits below its dof.
    p = paper_problem.replace(alignment=paper_problem.alignment.replace(fine_time=60.0))
    res = simulate(p, _flip(p, 26.5), runs=60, seed=2)
    assert res.nees["attitude"]["mean"] < 3.0


def test_two_positions_beat_a_single_position_for_the_paper_imu(paper_problem, single_problem):
    runs = 100 if FULL else 30
    two = simulate(paper_problem, reference_schedule(paper_problem), runs=runs, seed=7)
    one = simulate(single_problem, reference_schedule(single_problem), runs=runs, seed=7)
    h2 = two.statistics()["heading"]["one_sigma"]
    h1 = one.statistics()["heading"]["one_sigma"]
    assert h2 < 0.6 * h1, (h2 / ARCSEC, h1 / ARCSEC)
    assert two.predicted_sigma[2] < 0.5 * one.predicted_sigma[2]


@pytest.mark.parametrize("kernel", ["compiled", "numpy"])
def test_same_seed_same_numbers_whatever_the_chunking_and_workers(kernel):
    p = _short_problem(fine=30.0)
    sched = _flip(p, 11.5)
    a = simulate(p, sched, runs=5, seed=9, kernel=kernel)
    b = simulate(p, sched, runs=5, seed=9, kernel=kernel)
    c = simulate(p, sched, runs=5, seed=9, chunk_size=2, kernel=kernel)
    d = simulate(p, sched, runs=5, seed=9, workers=2, kernel=kernel)
    e = simulate(p, sched, runs=2, seed=9, kernel=kernel)
    for other in (b, c, d):
        assert_allclose(other.errors, a.errors, rtol=0, atol=0)
        assert_allclose(other.nees["per_run"], a.nees["per_run"], rtol=0, atol=0)
        for g, v in a.nees["groups"].items():
            assert_allclose(other.nees["groups"][g]["per_run"], v["per_run"], rtol=0, atol=0)
    assert_allclose(e.errors, a.errors[:2], rtol=0, atol=0)
    f = simulate(p, sched, runs=5, seed=10, kernel=kernel)
    assert np.all(f.errors != a.errors)


def test_workers_from_the_fork_server_give_the_same_numbers():
    # With another thread alive, forking is unsafe and the workers come from the fork
    # server: fresh processes that load the compiled kernel themselves.
    import threading
    p = _short_problem(fine=20.0)
    sched = _flip(p, 6.5)
    a = simulate(p, sched, runs=4, seed=11)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    try:
        b = simulate(p, sched, runs=4, seed=11, workers=2, chunk_size=2)
    finally:
        stop.set()
        t.join()
    assert_allclose(b.errors, a.errors, rtol=0, atol=0)
    assert_allclose(b.nees["per_run"], a.nees["per_run"], rtol=0, atol=0)


def _every_error_source(p):
    g = p.imu.gyro.replace(misalignment=np.full(6, 6 * ARCSEC), bias_instability=np.full(3, 0.002 * units.DPH),
                           bias_instability_tau=40.0, quantization=0.01 * ARCSEC)
    a = p.imu.accel.replace(misalignment=np.full(6, 10 * ARCSEC), bias_instability=np.full(3, 3 * units.UG),
                            bias_instability_tau=60.0, quantization=1e-6)
    return p.replace(imu=p.imu.replace(gyro=g, accel=a))


@pytest.mark.parametrize("states", ["basic", "scale_factor", "misalignment"])
def test_compiled_kernel_and_numpy_reference_agree_to_rounding(states):
    # Every error source and every compensation the filter feeds back (drift and bias;
    # scale factors; the full sensor matrices): the two paths differ only in the order of
    # a few roundings, which the closed loop keeps far below a micro-arcsecond.
    p = _every_error_source(_short_problem(fine=30.0, states=states, gyro_sf=30.0, accel_sf=40.0))
    sched = Schedule.from_angles(np.radians([0.0, 180.0, 90.0]), [8.0, 8.0, 8.0], p.mechanism)
    a = simulate(p, sched, runs=3, seed=12, record=True)
    b = simulate(p, sched, runs=3, seed=12, record=True, kernel="numpy")
    assert a.options["kernel"] == "compiled" and b.options["kernel"] == "numpy"
    assert_allclose(a.errors / ARCSEC, b.errors / ARCSEC, rtol=0, atol=1e-6)
    assert_allclose(a.history["errors"] / ARCSEC, b.history["errors"] / ARCSEC, rtol=0, atol=1e-6)
    assert_allclose(a.nees["per_run"], b.nees["per_run"], rtol=1e-7, atol=0)
    for k in a.estimates:
        scale = np.max(np.abs(a.truth[k])) + 1e-30
        assert_allclose(a.estimates[k] / scale, b.estimates[k] / scale, rtol=0, atol=1e-6)
    # Not a trivial agreement: the runs differ from each other by far more.
    assert np.min(np.ptp(a.errors, axis=0)) / ARCSEC > 1e-3


def test_compiled_and_numpy_paths_agree_with_the_per_run_filter():
    p = _short_problem(fine=20.0)
    sched = _flip(p, 6.5)
    a = simulate(p, sched, runs=2, seed=4, initial="sampled", filter_model="per_run")
    b = simulate(p, sched, runs=2, seed=4, initial="sampled", filter_model="per_run", kernel="numpy")
    assert_allclose(a.errors / ARCSEC, b.errors / ARCSEC, rtol=0, atol=1e-6)
    assert_allclose(a.predicted_sigma, b.predicted_sigma, rtol=1e-9, atol=0)


def test_compiled_and_numpy_paths_agree_on_the_paper_alignment(paper_problem):
    sched = reference_schedule(paper_problem)
    a = simulate(paper_problem, sched, runs=3, seed=1)
    b = simulate(paper_problem, sched, runs=3, seed=1, kernel="numpy")
    assert_allclose(a.errors / ARCSEC, b.errors / ARCSEC, rtol=0, atol=1e-8)
    assert_allclose(a.nees["per_run"], b.nees["per_run"], rtol=1e-9, atol=0)


def test_nees_is_reported_per_state_group():
    p = _short_problem(fine=30.0, states="scale_factor", gyro_sf=30.0)
    res = simulate(p, _flip(p, 11.5), runs=6, seed=3, initial="sampled")
    groups = res.nees["groups"]
    # Only the gyro scale factors are declared: the accelerometer ones are known (zero
    # prior), so "extras" holds three estimated states.
    assert list(groups) == ["velocity", "attitude", "drift", "bias", "extras"]
    assert [groups[g]["dof"] for g in groups] == [3, 3, 3, 3, 3]
    assert res.nees["dof"] == 15
    # The attitude group is the attitude NEES; every group uses the chi-square bounds of its dof.
    assert_allclose(groups["attitude"]["per_run"], res.nees["attitude"]["per_run"], rtol=0, atol=0)
    lo, hi = chi2.ppf(0.025, 3 * 6) / 6, chi2.ppf(0.975, 3 * 6) / 6
    for g in groups.values():
        assert (g["lower"], g["upper"]) == pytest.approx((lo, hi), rel=1e-12)
        assert g["mean"] == pytest.approx(np.mean(g["per_run"]), rel=1e-12)
        assert g["consistent"] == (lo <= g["mean"] <= hi)
    # A group's NEES is e^T P^-1 e over its own block of the covariance.
    i = res.states.index("kg_x")
    e = res.truth["gyro_scale"] - res.estimates["gyro_scale"]
    block = res.covariance[i:i + 3, i:i + 3]
    assert_allclose(groups["extras"]["per_run"], np.einsum("ri,ij,rj->r", e, np.linalg.inv(block), e), rtol=1e-9)
    # JSON: the summary of every group, and the per-run values with per_run=True.
    d = json.loads(json.dumps(res.to_dict(per_run=True)))
    assert set(d["nees"]["groups"]) == set(groups)
    assert set(d["nees"]["groups"]["drift"]) == {"mean", "lower", "upper", "dof", "consistent"}
    back = SimulationResult.from_dict(d)
    assert_allclose(back.nees["groups"]["bias"]["per_run"], groups["bias"]["per_run"], rtol=1e-15, atol=0)
    assert back.to_dict()["nees"]["groups"] == res.to_dict()["nees"]["groups"]


def test_a_group_without_estimated_states_is_left_out():
    # No accelerometer bias and the basic model: the bias group has nothing to test.
    p = _short_problem(fine=20.0, accel_bias=0.0)
    res = simulate(p, _flip(p, 6.5), runs=3, seed=1)
    assert list(res.nees["groups"]) == ["velocity", "attitude", "drift"]
    assert "bias" not in res.to_dict()["nees"]["groups"]


def test_per_run_filter_model_agrees_with_the_shared_one(paper_problem):
    # The shared covariance and gains use the nominal C_s^n; a filter on each run's own
    # navigated attitude differs by terms of the order of the misalignment (0.05 deg here),
    # a few per cent of sigma.
    p = paper_problem.replace(alignment=paper_problem.alignment.replace(initial_heading_sigma=0.05 * units.DEG))
    sched = reference_schedule(p)
    a = simulate(p, sched, runs=3, seed=4, initial="sampled")
    b = simulate(p, sched, runs=3, seed=4, initial="sampled", filter_model="per_run")
    assert np.all(np.abs(b.errors - a.errors) < 0.05 * a.predicted_sigma)
    assert_allclose(b.predicted_sigma, a.predicted_sigma, rtol=1e-3)
    assert_allclose(b.covariance, a.covariance, rtol=1e-2, atol=1e-3 * np.sqrt(np.outer(np.diag(a.covariance),
                                                                                       np.diag(a.covariance))).max())
    assert "each run" in b.assumptions[3]


def test_extended_model_with_scale_factor_errors_is_consistent():
    runs = 400 if FULL else 80
    p = _short_problem(fine=60.0, states="scale_factor", gyro_sf=30.0, accel_sf=50.0)
    res = simulate(p, Schedule.from_angles(np.radians([0.0, 180.0, 90.0]), [15.0, 15.0, 15.0], p.mechanism),
                   runs=runs, seed=6, initial="sampled")
    assert res.nees["dof"] == 18 and len(res.states) == 18
    assert res.nees["lower"] <= res.nees["mean"] <= res.nees["upper"]
    # The vertical accelerometer senses g: its scale factor is estimated, to the predicted sigma.
    i = res.states.index("ka_z")
    predicted = np.sqrt(res.covariance[i, i])
    err = res.truth["accel_scale"][:, 2] - res.estimates["accel_scale"][:, 2]
    assert predicted < 0.6 * 50e-6
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(predicted, rel=3.0 / np.sqrt(2 * runs))


def test_unmodelled_errors(paper_problem):
    base = _short_problem(fine=60.0)
    sched = _flip(base, 26.5)
    ref = simulate(base, sched, runs=20, seed=8)
    # Small bias instability and quantisation: close to the prediction of the constant-bias model.
    g = base.imu.gyro.replace(bias_instability=np.full(3, 0.002 * units.DPH), bias_instability_tau=60.0,
                              quantization=0.05 * ARCSEC)
    p = base.replace(imu=base.imu.replace(gyro=g, accel=base.imu.accel.replace(quantization=1e-5)))
    res = simulate(p, sched, runs=20, seed=8)
    assert np.all(np.sqrt(np.mean(res.errors ** 2, axis=0)) < 2.0 * res.predicted_sigma)
    # Gyro misalignment (5 arcsec, not in the filter) turns part of the 180 deg flip into
    # tilt, up to 5 arcsec * pi per axis: the level errors grow far beyond the prediction.
    g = base.imu.gyro.replace(misalignment=np.full(6, 5 * ARCSEC))
    mis = simulate(base.replace(imu=base.imu.replace(gyro=g)), sched, runs=20, seed=8)
    level = np.sqrt(np.mean(mis.errors[:, :2] ** 2, axis=0))
    assert np.all(level > 5.0 * np.sqrt(np.mean(ref.errors[:, :2] ** 2, axis=0)))
    assert np.all(level < np.sqrt(2.0) * np.pi * 5 * ARCSEC)


def test_record_keeps_time_histories(paper_problem):
    p = _short_problem(fine=60.0)
    res = simulate(p, _flip(p, 26.5), runs=4, seed=1, record=True)
    h = res.history
    assert h["times"].shape == (61,) and h["times"][-1] == pytest.approx(60.0)
    assert h["errors"].shape == (4, 61, 3)
    assert_allclose(h["errors"][:, -1], res.errors, rtol=0, atol=0)
    assert_allclose(h["error_mean"][-1], res.errors.mean(0), rtol=1e-12, atol=0)
    assert_allclose(h["predicted_sigma"][-1], res.predicted_sigma, rtol=1e-12, atol=0)
    # The heading uncertainty shrinks from P0 (0.1 deg) as the filter gyrocompasses.
    assert h["predicted_sigma"][0, 2] == pytest.approx(0.1 * units.DEG, rel=1e-3)
    assert h["predicted_sigma"][-1, 2] < 0.5 * h["predicted_sigma"][0, 2]
    assert res.nees["per_time"].shape == (61,)


def test_result_summary_and_round_trip():
    p = _short_problem(fine=30.0)
    res = simulate(p, _flip(p, 11.5), runs=6, seed=2, record=True)
    d = res.to_dict(per_run=True)
    text = json.dumps(d, allow_nan=False)
    d = json.loads(text)
    for k in ("runs", "seed", "heading_error_arcsec", "pitch_error_arcsec", "roll_error_arcsec",
              "predicted_sigma_arcsec", "nees", "wall_s"):
        assert k in d
    h = res.errors[:, 2] / ARCSEC
    s = d["heading_error_arcsec"]
    assert s["one_sigma"] == pytest.approx(np.sqrt(np.sum(h ** 2) / 5), rel=1e-12)
    assert s["rms"] == pytest.approx(np.sqrt(np.mean(h ** 2)), rel=1e-12)
    assert s["mean"] == pytest.approx(h.mean(), rel=1e-12)
    assert s["std"] == pytest.approx(h.std(ddof=1), rel=1e-12)
    assert set(d["predicted_sigma_arcsec"]) == {"heading", "pitch", "roll"}
    assert set(d["nees"]) >= {"mean", "lower", "upper", "dof", "consistent", "attitude"}
    back = SimulationResult.from_dict(d)
    assert_allclose(back.errors, res.errors, rtol=1e-15, atol=0)
    assert back.to_dict()["heading_error_arcsec"] == pytest.approx(res.to_dict()["heading_error_arcsec"], rel=1e-12)
    with pytest.raises(SpecError, match="per_run"):
        SimulationResult.from_dict(res.to_dict())
    one = simulate(p, _flip(p, 11.5), runs=1, seed=2).to_dict()
    assert one["heading_error_arcsec"]["one_sigma"] is None
    json.dumps(one, allow_nan=False)


def test_heading_errors_are_wrapped_near_north():
    p = _short_problem(fine=30.0, heading=0.0)
    res = simulate(p, _flip(p, 11.5), runs=20, seed=3, initial="sampled")
    # Runs either side of north give small signed errors, never ~2 pi.
    assert np.max(np.abs(res.errors[:, 2])) < 0.01
    assert np.any(res.errors[:, 2] < 0) and np.any(res.errors[:, 2] > 0)


def test_one_sigma_is_the_paper_statistic():
    assert one_sigma([3.0, -4.0]) == pytest.approx(5.0, rel=1e-15)
    assert_allclose(one_sigma(np.array([[1.0, 2.0], [-1.0, 2.0], [1.0, -2.0]])), [np.sqrt(1.5), np.sqrt(6.0)],
                    rtol=1e-15)
    with pytest.raises(ValueError, match="two"):
        one_sigma([1.0])


def test_bad_options_are_rejected(paper_problem):
    sched = reference_schedule(paper_problem)
    with pytest.raises(SpecError, match="unknown option"):
        simulate(paper_problem, sched, runs=1, sample_rate=10.0)
    with pytest.raises(SpecError, match="initial"):
        simulate(paper_problem, sched, runs=1, initial="exact")
    with pytest.raises(SpecError, match="runs"):
        simulate(paper_problem, sched, runs=0)
    with pytest.raises(SpecError, match="seed"):
        simulate(paper_problem, sched, runs=1, seed=-1)
    with pytest.raises(SpecError, match="workers"):
        simulate(paper_problem, sched, runs=1, workers=1.5)
    with pytest.raises(SpecError, match="imu_errors"):
        simulate(paper_problem, sched, runs=1, imu_errors="no")
    with pytest.raises(SpecError, match="kernel.*compiled"):
        simulate(paper_problem, sched, runs=1, kernel="fortran")


def test_progress_goes_to_stderr_under_the_common_policy(capsys):
    p = _short_problem(fine=10.0)
    sched = Schedule.from_angles([0.0], [10.0], p.mechanism)
    simulate(p, sched, runs=2, progress=True)
    out, err = capsys.readouterr()
    # Off a terminal: plain lines, the first at once with progress=True, and a last one.
    assert out == ""
    assert err.splitlines()[-1].startswith("simulate: 10/10 interval")
    simulate(p, sched, runs=2, progress=False)
    simulate(p, sched, runs=2)                 # automatic: nothing for work this short
    assert capsys.readouterr() == ("", "")
    simulate(p, sched, runs=4, progress=True, workers=2, chunk_size=2)
    assert capsys.readouterr().err.splitlines()[-1].startswith("simulate: 2/2 chunk")


def test_cost_estimate_is_of_the_right_size():
    import time
    import tracemalloc
    from schedopt.sim.montecarlo import estimate
    p = _short_problem(fine=30.0)
    sched = _flip(p, 11.5)
    simulate(p, sched, runs=2, seed=0)                       # compile or load the kernel first
    for kw in ({}, {"record": True}, {"kernel": "numpy"}, {"filter_model": "per_run"}):
        runs = 4 if kw.get("filter_model") == "per_run" else 60
        est = estimate(p, sched, runs, **kw)
        t0 = time.perf_counter()
        simulate(p, sched, runs=runs, seed=0, **kw)
        seconds = time.perf_counter() - t0
        tracemalloc.start()
        simulate(p, sched, runs=runs, seed=0, **kw)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        # A model of the job size, not a timing assertion: within a factor of 5 either way.
        assert 0.2 < est["seconds"] / seconds < 5.0, (kw, est, seconds)
        assert 0.2 < est["bytes"] / peak < 5.0, (kw, est, peak)
    # More runs and workers: the estimate scales the way the work does.
    one = estimate(p, sched, 10000)
    assert estimate(p, sched, 20000)["seconds"] > 1.8 * one["seconds"]
    assert estimate(p, sched, 10000, workers=2)["seconds"] < 0.7 * one["seconds"]
    assert estimate(p, sched, 10000, workers=2)["bytes"] > one["bytes"]
    assert set(one) == {"seconds", "bytes"} and isinstance(one["bytes"], int)
    with pytest.raises(SpecError, match="kernel"):
        estimate(p, sched, 10, kernel="fortran")


def test_cli_json(capsys):
    rc = main(["simulate", str(PROBLEMS / "paper_two_position.toml"), "--runs", "3", "--seed", "4", "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["runs"] == 3 and d["seed"] == 4
    problem = load_problem(PROBLEMS / "paper_two_position.toml")
    ref = simulate(problem, reference_schedule(problem), runs=3, seed=4)
    assert d["predicted_sigma_arcsec"]["heading"] == pytest.approx(ref.predicted_sigma[2] / ARCSEC, rel=1e-12)
    assert d["heading_error_arcsec"]["one_sigma"] == pytest.approx(
        ref.statistics()["heading"]["one_sigma"] / ARCSEC, rel=1e-12)


def test_cli_table_angles_and_output_file(tmp_path, capsys):
    out = tmp_path / "sim.json"
    rc = main(["simulate", str(PROBLEMS / "paper_single_position.toml"), "--angles", "0,180", "--dwells", "60,60",
               "--runs", "2", "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    vrw = load_problem(PROBLEMS / "paper_single_position.toml").imu.accel.noise / units.UGPSHZ
    assert "heading" in text and "NEES" in text and f"VRW {vrw:g} ug/sqrt(Hz)" in text
    d = json.loads(out.read_text())
    assert [p["angle_deg"] for p in d["schedule"]["positions"]] == [0.0, 180.0]


def test_cli_bad_input_exits_2(capsys):
    assert main(["simulate", str(PROBLEMS / "paper_two_position.toml"), "--runs", "0"]) == 2
    assert "--runs" in capsys.readouterr().err
    assert main(["simulate", str(PROBLEMS / "paper_two_position.toml"), "--angles", "0,180"]) == 2
