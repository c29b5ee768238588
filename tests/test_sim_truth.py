"""Truth generator of the simulator: exact ideal increments and the IMU error model."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from conftest import make_problem
from schedopt import units
from schedopt.problem import reference_schedule
from schedopt.schedule import Schedule
from schedopt.sim import truth


def _schedule(problem, angles=(0.0, 180.0), dwells=(20.0, 20.0), axes=None):
    return Schedule.from_angles(np.radians(angles), dwells, problem.mechanism, axes)


def test_timeline_counts_whole_samples(paper_problem):
    sched = reference_schedule(paper_problem)
    tl = truth.timeline(paper_problem, sched)
    assert (tl.n_coarse, tl.n_fine) == (6000, 24000)
    assert tl.fine_time == pytest.approx(240.0, abs=1e-12)
    assert_allclose(tl.fine_times()[[0, -1]], [0.0, 240.0], rtol=0, atol=1e-12)
    # Alignment instants count from the coarse start; the fine ones follow the coarse period.
    assert_allclose(tl.times()[tl.n_coarse:], tl.coarse_time + tl.fine_times(), rtol=0, atol=1e-13)
    assert tl.times().shape == (tl.n_total + 1,) and tl.times()[0] == 0.0


def test_angle_increments_agree_with_rotation_vectors_of_the_exact_attitude(paper_problem):
    # Independent route: rotation vector of C_s^i(t_k)^T C_s^i(t_k+1). It equals the
    # integrated rate exactly at rest and up to the (tiny) coning of the sensed rate when turning.
    p = paper_problem.replace(attitude=paper_problem.attitude.replace(pitch=0.3, roll=-0.2))
    sched = reference_schedule(p)
    ideal = truth.ideal_increments(p, sched)
    tl = ideal.timeline
    rv = truth.rotation_vector_increments(p, sched, tl.fine_times())
    fine = ideal.dtheta[tl.n_coarse:]
    moving = np.linalg.norm(np.diff(sched.gimbal(tl.fine_times()), axis=0), axis=1) > 0
    assert moving.sum() == 700                     # the 7 s flip at 100 Hz
    # 1e-16 rad: the rounding of a rotation vector read off a near-identity DCM.
    assert_allclose(fine[~moving], rv[~moving], rtol=0, atol=1e-16)
    assert_allclose(fine[moving], rv[moving], rtol=0, atol=1e-11)
    # The flip turns the IMU by +pi about its z axis (plus the Earth rate).
    c_sn = np.swapaxes(ideal.mat_ns_fine, 1, 2)
    earth = 0.5 * (c_sn[:-1] + c_sn[1:]) @ p.site.rate_n * tl.dt        # trapezoidal, error ~1e-9 rad
    turn = (fine[moving] - earth[moving]).sum(0)
    assert_allclose(turn, [0.0, 0.0, np.pi], rtol=0, atol=1e-8)


def test_velocity_increments_match_adaptive_quadrature_across_phase_boundaries():
    p = make_problem(pitch=1.0, roll=-2.0, heading=30.0, rate=25.0, accel=40.0)
    sched = _schedule(p, dwells=(3.0, 3.0))
    ideal = truth.ideal_increments(p, sched)
    tl = ideal.timeline
    f_n = -p.site.gravity_n
    w_n = p.site.rate_n
    mat_nb = p.attitude.mat_nb
    tr = sched.transitions[0]
    t0 = sched.dwell_starts[0] + sched.positions[0].dwell
    # Samples holding the start of the rotation, the end of the acceleration (0.625 s in,
    # between samples), the start of the deceleration and the end.
    pts = [t0, t0 + tr.accel_time, t0 + tr.accel_time + tr.cruise_time, t0 + tr.duration]
    for t in pts:
        k = int(np.floor(t * tl.sample_rate + 1e-9))
        if abs(t * tl.sample_rate - round(t * tl.sample_rate)) < 1e-9:
            k -= 1                                  # a boundary on an edge: the sample it closes
        t_k = k / tl.sample_rate
        # Local time u in [0, dt]: absolute-time bounds would cost 1e-13 of the sample length.
        inner = [t - t_k for t in pts if 1e-12 < t - t_k < tl.dt - 1e-12] or None
        for i in range(3):
            ref_v = quad(lambda u: (mat_nb @ sched.mat_bs(t_k + u)).T[i] @ f_n, 0.0, tl.dt, points=inner,
                         epsabs=1e-17, epsrel=1e-13)[0]
            ref_w = quad(lambda u: (mat_nb @ sched.mat_bs(t_k + u)).T[i] @ w_n + sched.rate_bs_s(t_k + u)[i],
                         0.0, tl.dt, points=inner, epsabs=1e-19, epsrel=1e-13)[0]
            assert ideal.dvel[tl.n_coarse + k, i] == pytest.approx(ref_v, abs=1e-16)
            # Gimbal angles at absolute times t ~ 4 s carry ulp(t) * rate ~ 2e-16 rad.
            assert ideal.dtheta[tl.n_coarse + k, i] == pytest.approx(ref_w, abs=1e-15)


def test_static_samples_are_the_projected_earth_rate_and_gravity(paper_problem):
    sched = reference_schedule(paper_problem)
    ideal = truth.ideal_increments(paper_problem, sched)
    tl = ideal.timeline
    c_sn = ideal.mat_ns_fine[0].T
    g = paper_problem.site.gravity
    assert_allclose(ideal.dvel[0], c_sn @ [0.0, 0.0, g] * tl.dt, rtol=0, atol=1e-16)
    assert_allclose(ideal.dtheta[0], c_sn @ paper_problem.site.rate_n * tl.dt, rtol=0, atol=1e-20)
    # Second dwell (position 180 deg): the exact static values again.
    k = tl.n_fine - 1
    c_sn2 = ideal.mat_ns_fine[k].T
    assert_allclose(ideal.dvel[tl.n_coarse + k], c_sn2 @ [0.0, 0.0, g] * tl.dt, rtol=0, atol=1e-16)
    assert_allclose(sched.mat_bs(239.0), ideal.mat_bs_fine[k], rtol=0, atol=1e-15)


def test_instantaneous_rotation_is_one_sample_turn():
    p = make_problem(ideal=True)
    sched = _schedule(p, dwells=(10.0, 10.0))
    ideal = truth.ideal_increments(p, sched)
    tl = ideal.timeline
    fine = ideal.dtheta[tl.n_coarse:]
    big = np.flatnonzero(np.linalg.norm(fine, axis=1) > 1.0)
    assert big.tolist() == [999]           # the step at 10 s closes sample [9.99, 10.00]
    # The step plus the Earth rate sensed before it (up = IMU z on a level base).
    assert fine[999, 2] == pytest.approx(np.pi + p.site.rate_n[2] * tl.dt, abs=1e-12)


def test_multi_axis_turns_use_the_moving_gimbal_axis():
    p = make_problem(axes='["z", "x", "y"]', positions=3)
    sched = Schedule.from_angles(np.radians([90.0, 90.0, 45.0]), [2.0, 2.0, 2.0], p.mechanism, ["z", "x", "y"])
    ideal = truth.ideal_increments(p, sched)
    tl = ideal.timeline
    rv = truth.rotation_vector_increments(p, sched, tl.fine_times())
    assert_allclose(ideal.dtheta[tl.n_coarse:], rv, rtol=0, atol=1e-10)


def _source(problem, runs=4, seed=3, first=0, enabled=True, ideal=None):
    sched = _schedule(problem, dwells=(5.0, 5.0))
    ideal = ideal or truth.ideal_increments(problem, sched)
    streams = [truth.run_streams(seed, i) for i in range(first, first + runs)]
    errs = truth.draw_errors(problem, [s[0] for s in streams], enabled)
    src = truth.ImuSource(problem, ideal, errs, [s[1] for s in streams], [s[2] for s in streams], enabled)
    return ideal, errs, src


def test_constant_errors_enter_as_modelled():
    p = make_problem(arw=0.0, vrw=0.0, gyro_sf=100.0, accel_sf=50.0)
    ideal, errs, src = _source(p)
    th, dv = src.next(700)
    dt = ideal.timeline.dt
    ith = ideal.dtheta[:700].T[:, :, None]
    idv = ideal.dvel[:700].T[:, :, None]
    expect_th = ith * (1.0 + errs.gyro_scale[:, None, :]) + errs.gyro_bias[:, None, :] * dt
    expect_dv = idv * (1.0 + errs.accel_scale[:, None, :]) + errs.accel_bias[:, None, :] * dt
    assert_allclose(th, expect_th, rtol=1e-15, atol=1e-21)
    assert_allclose(dv, expect_dv, rtol=1e-15, atol=1e-18)
    assert np.all(errs.gyro_bias != 0) and np.all(errs.accel_scale != 0)


def test_misalignment_couples_axes():
    base = make_problem(arw=0.0, vrw=0.0, gyro_bias=0.0, accel_bias=0.0)
    p = base.replace(imu=base.imu.replace(accel=base.imu.accel.replace(misalignment=np.full(6, 100 * units.ARCSEC))))
    ideal, errs, src = _source(p, runs=2)
    _, dv = src.next(10)
    expect = ideal.dvel[:10].T[:, :, None] + np.einsum("ijr,jk->ikr", errs.accel_matrix, ideal.dvel[:10].T)[:, :, :]
    assert_allclose(dv, expect, rtol=1e-15, atol=1e-18)
    assert np.all(np.diagonal(errs.accel_matrix, axis1=0, axis2=1) == 0)


def test_white_noise_has_the_root_psd():
    p = make_problem(gyro_bias=0.0, accel_bias=0.0, arw=0.01, vrw=50.0)
    ideal, _, src = _source(p, runs=50)
    th, dv = src.next(2000)
    dt = ideal.timeline.dt
    n_th = th - ideal.dtheta[:2000].T[:, :, None]
    n_dv = dv - ideal.dvel[:2000].T[:, :, None]
    # 300k samples per axis: the sample std is within 0.5 % (about 4 standard errors).
    assert_allclose(n_th.std(axis=(1, 2)), 0.01 * units.DPSH * np.sqrt(dt), rtol=5e-3)
    assert_allclose(n_dv.std(axis=(1, 2)), 50.0 * units.UGPSHZ * np.sqrt(dt), rtol=5e-3)
    assert abs(np.corrcoef(n_th[0].ravel()[:-1], n_th[0].ravel()[1:])[0, 1]) < 0.01


def test_gauss_markov_bias_is_stationary_with_its_correlation_time():
    base = make_problem(gyro_bias=0.0, accel_bias=0.0, arw=0.0, vrw=0.0)
    tau = 2.0
    g = base.imu.gyro.replace(bias_instability=np.full(3, 0.1 * units.DPH), bias_instability_tau=tau)
    p = base.replace(imu=base.imu.replace(gyro=g))
    ideal, errs, src = _source(p, runs=400)
    dt = ideal.timeline.dt
    th, _ = src.next(400)
    b = (th - ideal.dtheta[:400].T[:, :, None]) / dt            # the bias held over each sample
    sd = 0.1 * units.DPH
    assert_allclose(b[:, 0].std(), sd, rtol=0.06)                 # stationary start
    assert_allclose(b[:, -1].std(), sd, rtol=0.06)                # stays stationary
    lag = 100                                                      # 1 s: correlation exp(-0.5)
    r = np.mean(b[:, :-lag] * b[:, lag:]) / np.mean(b * b)
    assert r == pytest.approx(np.exp(-lag * dt / tau), abs=0.03)
    assert_allclose(src.markov_now[:3], b[:, -1], rtol=1e-6, atol=0)   # b lost digits in the subtraction


def _take(src, sizes):
    """Concatenated output of successive ``src.next(n)`` calls: (dtheta, dvel), each (3, K, R)."""
    parts = [src.next(n) for n in sizes]
    return np.concatenate([p[0] for p in parts], axis=1), np.concatenate([p[1] for p in parts], axis=1)


def test_quantised_output_keeps_the_running_sum():
    base = make_problem(arw=0.001)
    q = 0.5 * units.ARCSEC
    p = base.replace(imu=base.imu.replace(gyro=base.imu.gyro.replace(quantization=q),
                                          accel=base.imu.accel.replace(quantization=1e-3)))
    ideal, _, src = _source(p, runs=3)
    _, _, raw = _source(base, runs=3, ideal=ideal)
    th_q, dv_q = _take(src, (300, 700))
    th_r, dv_r = _take(raw, (300, 700))
    assert_allclose(th_q / q, np.round(th_q / q), rtol=0, atol=1e-6)
    assert_allclose(dv_q / 1e-3, np.round(dv_q / 1e-3), rtol=0, atol=1e-6)
    # The counter never loses a quantum: running sums differ by at most half a quantum.
    assert np.max(np.abs(np.cumsum(th_q - th_r, axis=1))) <= 0.5 * q * (1 + 1e-9)
    assert np.max(np.abs(np.cumsum(dv_q - dv_r, axis=1))) <= 0.5e-3 * (1 + 1e-9)


def test_draws_depend_on_seed_and_run_index_only():
    p = make_problem(gyro_sf=10.0)
    ideal, e_all, s_all = _source(p, runs=6, seed=11)
    _, e_part, s_part = _source(p, runs=2, seed=11, first=4, ideal=ideal)
    assert_allclose(e_part.gyro_bias, e_all.gyro_bias[:, 4:], rtol=0, atol=0)
    assert_allclose(e_part.gyro_matrix, e_all.gyro_matrix[..., 4:], rtol=0, atol=0)
    # Same noise whatever the request sizes (blocks are drawn in a fixed size).
    a = _take(s_all, (1500,))
    b = _take(s_part, (250, 1250))
    assert_allclose(a[0][..., 4:], b[0], rtol=0, atol=0)
    assert_allclose(a[1][..., 4:], b[1], rtol=0, atol=0)
    _, e_other, _ = _source(p, runs=6, seed=12, ideal=ideal)
    assert not np.allclose(e_other.gyro_bias, e_all.gyro_bias, rtol=0, atol=0)


def test_error_free_source_returns_the_ideal_increments():
    p = make_problem(gyro_sf=100.0, arw=0.01)
    ideal, errs, src = _source(p, enabled=False)
    th, dv = src.next(1234)
    assert_allclose(th, np.broadcast_to(ideal.dtheta[:1234].T[:, :, None], th.shape), rtol=0, atol=0)
    assert_allclose(dv, np.broadcast_to(ideal.dvel[:1234].T[:, :, None], dv.shape), rtol=0, atol=0)
    assert np.all(errs.gyro_bias == 0)
    with pytest.raises(ValueError, match="past the end"):
        src.next(ideal.timeline.n_total)
