"""Fine-alignment filter of the simulator: measurement plan, shared covariance, NEES."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import make_problem
from schedopt import covariance
from schedopt.problem import reference_schedule
from schedopt.rotation import rot_z
from schedopt.schedule import Schedule
from schedopt.sim import kalman


def test_measurement_plan_on_whole_samples():
    p = kalman.measurement_plan(24000, 100.0, 1.0)
    assert p.n_intervals == 240 and p.update.all()
    assert_allclose(p.times[[0, 1, -1]], [0.0, 1.0, 240.0], rtol=0, atol=1e-12)
    # A trailing partial interval is propagated without an update.
    p = kalman.measurement_plan(24050, 100.0, 1.0)
    assert p.n_intervals == 241 and not p.update[-1] and p.update[:-1].all()
    assert p.bounds[-1] == 24050
    # 3 Hz at 100 Hz: updates on the nearest samples.
    p = kalman.measurement_plan(100, 100.0, 3.0)
    assert p.bounds.tolist() == [0, 33, 67, 100]
    assert p.update.tolist() == [True, True, True]


def test_filter_sub_steps_cover_the_alignment_and_split_rotations_per_sample(paper_problem):
    sched = reference_schedule(paper_problem)
    plan = kalman.measurement_plan(24000, 100.0, 1.0)
    filt = kalman.PerRunFilter(paper_problem, sched, plan, 1)
    g = filt.grid
    assert g.sub_length.sum() == pytest.approx(240.0, abs=1e-9)
    rot = g.sub_rotation
    # The 7 s flip in sub-steps of at most one IMU sample.
    assert g.sub_length[rot].sum() == pytest.approx(sched.rotation_time, abs=1e-9)
    assert rot.sum() == 700 and np.all(g.sub_length[rot] <= 0.01 + 1e-12)
    # No sub-step straddles a measurement time.
    ends = g.sub_start + g.sub_length
    assert np.all(ends <= plan.times[g.sub_interval + 1] + 1e-9)
    assert np.all(g.sub_start >= plan.times[g.sub_interval] - 1e-9)


@pytest.mark.parametrize("name", ["two", "single", "ideal"])
def test_shared_covariance_matches_the_covariance_module(name, paper_problem, single_problem):
    # The filter's loop (Joseph update, IMU-sample rotation sub-steps) against the
    # analysis core's (symmetric update, 0.05 s sub-steps) on the same discretisation code.
    p = single_problem if name == "single" else paper_problem
    sched = reference_schedule(p, ideal=True if name == "ideal" else None)
    plan = kalman.measurement_plan(int(round(sched.total * 100)), 100.0, 1.0)
    filt = kalman.NominalFilter(p, sched, plan)
    ref = covariance.predict(p, sched)
    assert_allclose(plan.times, ref.times, rtol=0, atol=1e-9)
    # Inside the flip the two differ by the midpoint rule of their sub-steps (0.05 s there,
    # one IMU sample here); once at rest again they agree closely.
    assert_allclose(np.sqrt(np.diagonal(filt.covariances, axis1=1, axis2=2)), ref.sigma, rtol=1e-4, atol=1e-15)
    assert_allclose(np.sqrt(np.diagonal(filt.covariances[-1])), ref.sigma[-1], rtol=1e-5, atol=1e-15)
    assert filt.gains.shape == (plan.n_intervals, 12, 3)
    assert plan.n_intervals == (233 if name == "ideal" else 240)


def test_extended_model_covariance_matches_the_covariance_module():
    p = make_problem(states="scale_factor", gyro_sf=20.0, accel_sf=30.0, fine=120.0)
    sched = Schedule.from_angles(np.radians([0.0, 180.0, 90.0]), [40.0, 40.0, 30.0], p.mechanism)
    plan = kalman.measurement_plan(int(round(sched.total * 100)), 100.0, 1.0)
    filt = kalman.NominalFilter(p, sched, plan)
    ref = covariance.predict(p, sched)
    assert filt.covariances.shape[1:] == (18, 18)
    assert_allclose(np.sqrt(np.diagonal(filt.covariances[-1])), ref.sigma[-1], rtol=2e-4, atol=1e-15)


def test_per_run_model_at_the_true_attitude_is_the_nominal_one(paper_problem):
    p = paper_problem
    sched = Schedule.from_angles(np.radians([0.0, 180.0]), [10.0, 10.0], p.mechanism)
    plan = kalman.measurement_plan(int(round(sched.total * 100)), 100.0, 1.0)
    nominal = kalman.NominalFilter(p, sched, plan)
    runs = 2
    per_run = kalman.PerRunFilter(p, sched, plan, runs)
    mat_nb = np.broadcast_to(p.attitude.mat_nb, (runs, 3, 3))
    # A second filter whose first run's attitude is off by 1 mrad about the vertical.
    tilted = kalman.PerRunFilter(p, sched, plan, runs)
    off = mat_nb.copy()
    off[0] = rot_z(1e-3) @ off[0]
    for j in range(plan.n_intervals):
        k = per_run.gain(j, mat_nb)
        assert_allclose(k, np.broadcast_to(nominal.gain(j)[..., None], k.shape), rtol=1e-12, atol=1e-14)
        k_off = tilted.gain(j, off)
        assert_allclose(k_off[..., 1], k[..., 1], rtol=0, atol=0)
    last = plan.n_intervals - 1
    assert_allclose(per_run.covariance(last)[1], nominal.covariance(last), rtol=1e-12, atol=1e-22)
    # The covariance follows the attitude: the drift states move by about the misalignment.
    d = np.sqrt(np.diag(nominal.covariance(last)))
    change = np.abs(tilted.covariance(last)[0] - nominal.covariance(last)) / np.outer(d, d)
    assert 1e-6 < change.max() < 1e-2
    with pytest.raises(ValueError, match="consecutive"):
        per_run.gain(0, mat_nb)


def test_filters_keep_zero_prior_states_exactly_known():
    """Scale factors the problem declares absent stay at zero variance and zero gain in both
    filters (no division by their zero prior anywhere)."""
    p = make_problem(states="scale_factor", gyro_sf=0.0, accel_sf=30.0, heading=20.0, fine=30.0)
    sched = Schedule.from_angles(np.radians([0.0, 180.0]), [10.0, 10.0], p.mechanism)
    plan = kalman.measurement_plan(int(round(sched.total * 100)), 100.0, 1.0)
    known = np.array([12, 13, 14])
    with np.errstate(all="raise"):
        nominal = kalman.NominalFilter(p, sched, plan)
        per_run = kalman.PerRunFilter(p, sched, plan, 2)
        gains = [per_run.gain(j, np.broadcast_to(p.attitude.mat_nb, (2, 3, 3))) for j in range(plan.n_intervals)]
    assert np.all(nominal.covariances[:, known] == 0.0) and np.all(nominal.covariances[:, :, known] == 0.0)
    assert np.all(nominal.gains[:, known] == 0.0)
    assert np.all(np.diagonal(nominal.covariances[-1])[15:] > 0.0)
    last = per_run.covariance(plan.n_intervals - 1)
    assert np.all(last[:, known] == 0.0) and np.all(last[:, :, known] == 0.0)
    assert all(np.all(g[known] == 0.0) for g in gains)


def test_nees_of_a_whitened_error_is_its_squared_norm():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(5, 5))
    cov = a @ a.T + 0.1 * np.eye(5)
    chol = np.linalg.cholesky(cov)
    z = rng.normal(size=(5, 7))
    values, dof = kalman.nees(chol @ z, cov)
    assert dof == 5
    assert_allclose(values, np.sum(z * z, axis=0), rtol=1e-10)
    # The same with one covariance per run.
    values_r, _ = kalman.nees(chol @ z, np.broadcast_to(cov, (7, 5, 5)))
    assert_allclose(values_r, values, rtol=1e-12)
    # A state of zero variance (an error source the problem leaves out) is skipped.
    big = np.zeros((6, 6))
    big[:5, :5] = cov
    v6, dof6 = kalman.nees(np.vstack([chol @ z, np.zeros((1, 7))]), big)
    assert dof6 == 5
    assert_allclose(v6, values, rtol=1e-12)


def test_nees_bounds_are_chi_square_quantiles_of_the_mean():
    lo, hi = kalman.nees_bounds(3, 1)
    assert (lo, hi) == (pytest.approx(0.2157953, abs=1e-6), pytest.approx(9.3484036, abs=1e-6))

    def wilson_hilferty(p_z, k):
        return k * (1.0 - 2.0 / (9.0 * k) + p_z * np.sqrt(2.0 / (9.0 * k))) ** 3

    lo, hi = kalman.nees_bounds(12, 100)
    assert lo == pytest.approx(wilson_hilferty(-1.959964, 1200) / 100, rel=1e-4)
    assert hi == pytest.approx(wilson_hilferty(1.959964, 1200) / 100, rel=1e-4)
