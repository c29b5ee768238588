"""Strapdown mechanisation of the simulator against exact motions."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import make_problem
from schedopt import rotation, units
from schedopt.problem import reference_schedule
from schedopt.schedule import Schedule
from schedopt.sim import strapdown, truth

_GL_X, _GL_W = np.polynomial.legendre.leggauss(30)


def test_component_first_kernels_match_the_rotation_module():
    rng = np.random.default_rng(0)
    # Large, small and tiny angles (the series branch of quat_from_rotvec).
    rv = rng.normal(size=(5, 7, 3)) * np.array([1.0, 1e-3, 1e-7, 1e-5, 0.3])[:, None, None]
    q = rotation.quat_from_rotvec(rv)
    assert_allclose(np.moveaxis(strapdown.quat_from_rotvec_c(np.moveaxis(rv, -1, 0)), 0, -1), q,
                    rtol=0, atol=1e-15)
    p = rotation.quat_from_rotvec(rng.normal(size=(5, 7, 3)))
    prod = strapdown.quat_multiply_c(np.moveaxis(p, -1, 0), np.moveaxis(q, -1, 0))
    assert_allclose(np.moveaxis(prod, 0, -1), rotation.quat_multiply(p, q), rtol=0, atol=1e-15)
    m = strapdown.mat_from_quat_c(np.moveaxis(q, -1, 0))
    assert_allclose(np.moveaxis(m, (0, 1), (-2, -1)), rotation.mat_from_quat(q), rtol=0, atol=1e-15)
    a, b = rng.normal(size=(2, 3, 4, 5))
    assert_allclose(strapdown.cross(a, b), np.cross(a, b, axisa=0, axisb=0, axisc=0), rtol=0, atol=1e-15)
    # p * q = M(q) p
    right = strapdown._right_matrix(np.moveaxis(q, -1, 0))            # (4, 4, 5, 7)
    via_matrix = np.einsum("ijab,jab->iab", right, np.moveaxis(p, -1, 0))
    assert_allclose(np.moveaxis(via_matrix, 0, -1), rotation.quat_multiply(p, q), rtol=0, atol=1e-15)


def _error_free_run(problem, schedule):
    ideal = truth.ideal_increments(problem, schedule)
    tl = ideal.timeline
    q0 = rotation.quat_from_mat(ideal.mat_ns_fine[0])[:, None]
    q, v = strapdown.integrate(q0, np.zeros((3, 1)), ideal.dtheta.T[:, :, None], ideal.dvel.T[:, :, None],
                               tl.dt, problem.site.rate_n, problem.site.gravity_n)
    phi = rotation.small_angle_from_mat(ideal.mat_ns_fine[-1], rotation.mat_from_quat(q[:, 0]))
    return phi, v[:, 0]


def test_error_free_five_minutes_with_rotations_reproduce_the_truth(paper_problem):
    # 1 min static plus the paper's 0/180 deg schedule with its 7 s trapezoidal flip: checks
    # the truth generator and the mechanisation together.
    phi, v = _error_free_run(paper_problem, reference_schedule(paper_problem))
    assert np.max(np.abs(phi)) / units.ARCSEC < 1e-4          # "well under 0.1 arcsec"
    assert np.max(np.abs(v)) < 1e-7                           # m/s after 5 min


def test_error_free_multi_axis_schedule_reproduces_the_truth():
    p = make_problem(axes='["z", "x", "y"]', positions=4, pitch=3.0, roll=-5.0, heading=123.0, rate=20.0, accel=20.0)
    s = Schedule.from_angles(np.radians([0.0, 90.0, -90.0, 45.0]), [30.0, 30.0, 30.0, 30.0], p.mechanism,
                             ["z", "x", "y", "z"])
    phi, v = _error_free_run(p, s)
    assert np.max(np.abs(phi)) / units.ARCSEC < 1e-3
    assert np.max(np.abs(v)) < 1e-6


def test_tilt_error_drives_velocity_as_the_error_model_says(paper_problem):
    # dV' = [f^n x] phi: an east misalignment phi_E makes dV_N grow as g phi_E t.
    sched = Schedule.from_angles([0.0], [10.0], paper_problem.mechanism)
    ideal = truth.ideal_increments(paper_problem, sched)
    tl = ideal.timeline
    phi0 = np.array([1e-4, -2e-4, 0.0])
    c0 = rotation.mat_from_rotvec(-phi0) @ ideal.mat_ns_fine[0]
    k = tl.n_coarse + tl.n_fine
    _, v = strapdown.integrate(rotation.quat_from_mat(c0)[:, None], np.zeros((3, 1)),
                               ideal.dtheta[tl.n_coarse:k].T[:, :, None], ideal.dvel[tl.n_coarse:k].T[:, :, None],
                               tl.dt, paper_problem.site.rate_n, paper_problem.site.gravity_n)
    g = paper_problem.site.gravity
    expect = np.cross([0.0, 0.0, g], phi0) * tl.fine_time
    assert_allclose(v[:2, 0], expect[:2], rtol=2e-3, atol=0)


def _coning_increments(a, omega, dt, n):
    t = np.arange(n + 1) * dt
    s, c = np.sin(omega * t), np.cos(omega * t)
    dth = np.stack([np.sin(a) * np.diff(c), np.sin(a) * np.diff(s), np.full(n, omega * (np.cos(a) - 1.0) * dt)])
    return t, dth


def _mat_coning(a, omega, t):
    return rotation.rot_z(omega * t) @ rotation.rot_x(a) @ rotation.rot_z(-omega * t)


def test_coning_correction_removes_the_coning_drift():
    # Classical coning C(t) = Rz(W t) Rx(a) Rz(-W t): w^s = W (C^T e_z - e_z), integrated exactly.
    a, omega, dt, n = np.radians(1.0), 2 * np.pi * 2.0, 0.01, 1000
    t, dth = _coning_increments(a, omega, dt, n)
    q0 = rotation.quat_from_mat(_mat_coning(a, omega, 0.0))[:, None]
    q, _ = strapdown.integrate(q0, np.zeros((3, 1)), dth[:, :, None], np.zeros((3, n, 1)), dt,
                               [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], prev=(_prev_coning(a, omega, dt), np.zeros((3, 1))))
    exact = _mat_coning(a, omega, t[-1])
    err = np.linalg.norm(rotation.small_angle_from_mat(exact, rotation.mat_from_quat(q[:, 0])))
    # Plain rotation-vector chain (no correction) for comparison.
    c = _mat_coning(a, omega, 0.0)
    for k in range(n):
        c = c @ rotation.mat_from_rotvec(dth[:, k])
    err_plain = np.linalg.norm(rotation.small_angle_from_mat(exact, c))
    assert err_plain > 1e-6                                 # the coning drift is real here
    assert err < 1e-2 * err_plain


def _prev_coning(a, omega, dt):
    """Increment of the sample before t = 0."""
    t = np.array([-dt, 0.0])
    return np.array([[np.sin(a) * np.diff(np.cos(omega * t))[0]], [np.sin(a) * np.diff(np.sin(omega * t))[0]],
                     [omega * (np.cos(a) - 1.0) * dt]])


def _sculling_data(a, omega, amp, dt, n):
    """Increments of C_s^n = Rx(a sin W t) with f^n = [0, A sin W t, 0] (in phase: sculling),
    including the sample before t = 0."""
    t = np.arange(-1, n + 1) * dt
    dth = np.zeros((3, n + 1))
    dth[0] = a * np.diff(np.sin(omega * t))
    u = t[:-1, None] + 0.5 * dt * (_GL_X[None, :] + 1.0)
    ang = a * np.sin(omega * u)
    fy = amp * np.sin(omega * u)
    w = 0.5 * dt * _GL_W
    dv = np.stack([np.zeros(n + 1), (fy * np.cos(ang)) @ w, (-fy * np.sin(ang)) @ w])
    return dth, dv


def test_sculling_and_rotation_compensation_track_an_oscillating_imu():
    # The body sees a rectified specific force along z (-A a sin^2 W t on average) that is
    # pure rotation of the in-phase y force: the navigation-frame velocity along z stays zero.
    a, omega, amp = np.radians(2.0), 2 * np.pi * 4.0, 2.0
    q0 = np.array([[1.0], [0.0], [0.0], [0.0]])
    errors = []
    for dt, n in ((0.01, 1000), (0.005, 2000)):
        dth, dv = _sculling_data(a, omega, amp, dt, n)
        _, v = strapdown.integrate(q0, np.zeros((3, 1)), dth[:, 1:, None], dv[:, 1:, None], dt,
                                   [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], prev=(dth[:, :1], dv[:, :1]))
        exact = np.array([0.0, amp * (1.0 - np.cos(omega * n * dt)) / omega, 0.0])
        errors.append(np.abs(v[:, 0] - exact).max())
    # First-order rotation compensation alone (no sculling) keeps the rectified error.
    rot_only = sum(rotation.rot_x(a * np.sin(omega * k * dt)) @ (dv[:, k + 1] + 0.5 * np.cross(dth[:, k + 1], dv[:, k + 1]))
                   for k in range(n))
    err_rot_only = np.abs(rot_only - exact).max()
    assert err_rot_only > 5e-4
    assert errors[1] < 1e-2 * err_rot_only
    # The algorithm's own error is of fourth order in W dt: halving dt divides it by ~16.
    assert errors[0] / errors[1] > 10.0


def test_segmenting_does_not_change_the_result(paper_problem):
    sched = reference_schedule(paper_problem)
    ideal = truth.ideal_increments(paper_problem, sched)
    tl = ideal.timeline
    rng = np.random.default_rng(5)
    k0, k1 = tl.n_coarse + 11600, tl.n_coarse + 12500      # across the flip
    dth = ideal.dtheta[k0:k1].T[:, :, None] + rng.normal(scale=1e-7, size=(3, k1 - k0, 3))
    dv = ideal.dvel[k0:k1].T[:, :, None] + rng.normal(scale=1e-5, size=(3, k1 - k0, 3))
    q0 = np.repeat(rotation.quat_from_mat(ideal.mat_ns_fine[11600])[:, None], 3, 1)
    args = (q0, np.zeros((3, 3)), dth, dv, tl.dt, paper_problem.site.rate_n, paper_problem.site.gravity_n)
    qa, va = strapdown.integrate(*args, segment=100)
    qb, vb = strapdown.integrate(*args, segment=37)
    assert_allclose(qa, qb, rtol=0, atol=1e-14)
    assert_allclose(va, vb, rtol=0, atol=1e-12)
    # The runs are independent: one run alone gives the same numbers.
    q1, v1 = strapdown.integrate(q0[:, 1:2], np.zeros((3, 1)), dth[:, :, 1:2], dv[:, :, 1:2], tl.dt,
                                 paper_problem.site.rate_n, paper_problem.site.gravity_n, segment=100)
    assert_allclose(q1[:, 0], qa[:, 1], rtol=0, atol=0)
    assert_allclose(v1[:, 0], va[:, 1], rtol=0, atol=0)


def test_segment_frame_is_cached_and_consistent():
    f1 = strapdown.segment_frame(50, 0.01, [0.0, 6e-5, 4e-5], [0.0, 0.0, -9.8])
    f2 = strapdown.segment_frame(50, 0.01, np.array([0.0, 6e-5, 4e-5]), (0.0, 0.0, -9.8))
    assert f1 is f2
    # Earth rate along gravity: Coriolis turns nothing, gravity adds up to g b dt; the
    # navigation frame turns by -w b dt over the segment.
    f3 = strapdown.segment_frame(50, 0.01, [0.0, 0.0, 7e-5], [0.0, 0.0, -9.8])
    assert_allclose(f3.vel_gravity, [0.0, 0.0, -9.8 * 0.5], rtol=1e-15, atol=1e-18)
    assert_allclose(f3.q_frame, rotation.quat_from_rotvec([0.0, 0.0, -7e-5 * 0.5]), rtol=0, atol=1e-18)
    f0 = strapdown.segment_frame(20, 0.01, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert_allclose(f0.vel_matrices, np.broadcast_to(np.eye(3)[..., None], (3, 3, 20)), rtol=0, atol=0)


def test_rotation_compensation_coefficients_match_their_series():
    # (1 - cos a) / a^2 = sum (-1)^k a^2k / (2k+2)!, (1 - sin a / a) / a^2 = sum (-1)^k a^2k / (2k+3)!
    from decimal import Decimal, getcontext
    from math import factorial
    getcontext().prec = 40
    a = np.array([0.0, 1e-6, 1e-3, 0.0199, 0.0201, 0.1, 1.0, 3.0])
    c1, c2 = strapdown._rotation_coefficients(a * a)
    for x, g1, g2 in zip(a, c1, c2):
        d = Decimal(float(x))
        powers = [Decimal(1)] + [d ** (2 * k) for k in range(1, 30)]
        r1 = float(sum((-1) ** k * powers[k] / Decimal(factorial(2 * k + 2)) for k in range(30)))
        r2 = float(sum((-1) ** k * powers[k] / Decimal(factorial(2 * k + 3)) for k in range(30)))
        assert g1 == pytest.approx(r1, rel=1e-12)
        assert g2 == pytest.approx(r2, rel=1e-12)
