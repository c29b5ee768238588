import casadi as ca
import numpy as np
from numpy.testing import assert_allclose

from schedopt import errormodel as em, quasistatic as qs
from schedopt._xp import casadi_namespace, skew
from schedopt.problem import load_problem
from schedopt.schedule import Schedule

from conftest import PROBLEMS


def test_information_of_one_and_two_positions():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    c = p.attitude.mat_nb
    one = qs.information_rate(p, c)
    ev = np.linalg.eigvalsh(one)
    # One position: 6 sensor outputs for 9 unknowns; the level tilts are not
    # separable from the horizontal accelerometer biases nor phi_U from the east
    # gyro drift: three null directions (paper, section 3.2).
    assert np.sum(ev < 1e-10 * ev.max()) == 3
    two = qs.information_rate(p, np.stack([c, c @ np.diag([-1.0, -1.0, 1.0])])).sum(0)
    ev2 = np.linalg.eigvalsh(two)
    assert ev2.min() > 1e-8 * ev2.max()


def test_information_rate_closed_form_and_symbols():
    p = load_problem(PROBLEMS / "tactical_fog.toml")
    c = p.attitude.mat_nb
    d = qs.prior_scale(p)
    assert_allclose(d, np.sqrt(np.diag(em.initial_covariance(p, em.constants(p, "basic")))[3:12]), rtol=1e-15)
    fx, wx = skew(-p.site.gravity_n), skew(p.site.rate_n)
    a = np.hstack([fx, np.zeros((3, 3)), c])
    b = np.hstack([wx, c, np.zeros((3, 3))])
    ref = np.diag(d) @ (a.T @ a / p.imu.accel.noise ** 2 + b.T @ b / p.imu.gyro.noise ** 2) @ np.diag(d)
    tol = 1e-13 * np.abs(ref).max()
    assert_allclose(qs.information_rate(p, c), ref, rtol=1e-13, atol=tol)
    cs = ca.SX.sym("c", 3, 3)
    fn = ca.Function("f", [cs], [qs.information_rate(p, cs, casadi_namespace())])
    assert_allclose(np.array(fn(c)), ref, rtol=1e-13, atol=tol)


def test_information_of_a_schedule_is_prior_plus_dwells_plus_rotations():
    p = load_problem(PROBLEMS / "three_position_single_axis.toml")
    s = Schedule.from_angles([0.0, 2.0, -1.5], [70.0, 60.0, 80.0], p.mechanism)
    full = qs.information(p, s)
    rot = qs.information(p, s, rotations_only=True)
    dwell = sum(tau * qs.information_rate(p, p.attitude.mat_nb @ s.mat_bs(t0 + 0.5 * tau))
                for tau, t0 in zip(s.dwells, s.dwell_starts))
    assert_allclose(full, np.eye(9) + dwell + rot, rtol=1e-12, atol=1e-12 * np.abs(full).max())
    # the rotations take 2 x 7 s of the 240 s: their information is that much of it
    ideal = Schedule.from_angles(s.angles, s.dwells, p.mechanism.replace(ideal=True))
    assert_allclose(qs.information(p, ideal, rotations_only=True), 0.0, atol=1e-9 * np.abs(full).max())
    assert np.trace(rot) > 0


def test_criterion_identity_and_symbols():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((9, 9))
    info = a @ a.T + 9 * np.eye(9)
    for states in (qs.ATTITUDE, qs.DRIFTS, (2,)):
        cov = np.linalg.inv(info)[np.ix_(states, states)]
        assert_allclose(qs.criterion(info, states), np.linalg.slogdet(cov)[1] / len(states), rtol=1e-12)
        m = ca.SX.sym("m", 9, 9)
        fn = ca.Function("c", [m], [qs.criterion(m, states, casadi_namespace())])
        assert_allclose(float(fn(info)), qs.criterion(info, states), rtol=1e-12)
    assert qs.criterion(np.eye(9)) == 0.0
    assert qs.criterion(np.zeros((9, 9))) == float("inf")


def test_information_depends_on_the_schedule_only_through_its_drift_matrix():
    # The rate is affine in C_s^n (C^T C = I): quadrature of the rate along the
    # schedule and the closed form from M = int C dt agree, for several gimbals.
    from schedopt import equivalent as eq
    from schedopt.spec import Mechanism
    p = load_problem(PROBLEMS / "three_position_dual_axis.toml")
    mech = Mechanism(axes=("z", "x", "y"), max_rate=0.3, max_accel=0.2)
    rng = np.random.default_rng(11)
    for _ in range(3):
        s = Schedule.from_angles(rng.uniform(-6, 6, 4), rng.uniform(10, 80, 4), mech, ["z", "x", "y", "z"])
        ref = qs.information(p, s)
        m = eq.drift_integral_matrix(s, p.attitude.mat_nb)
        assert_allclose(qs.information_from_drift_matrix(p, m, s.total), ref, rtol=1e-12,
                        atol=1e-12 * np.abs(ref).max())
    ms = ca.SX.sym("m", 3, 3)
    fn = ca.Function("i", [ms], [qs.information_from_drift_matrix(p, ms, s.total, casadi_namespace())])
    assert_allclose(np.array(fn(m)), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
