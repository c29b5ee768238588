import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import expm

from schedopt import covariance, equivalent as eq, errormodel as em, symbolic as sy, units
from schedopt.design import convex
from schedopt.problem import load_problem, reference_schedule
from schedopt.rotation import mat_from_euler
from schedopt.schedule import Schedule
from schedopt.spec import Mechanism

from conftest import PROBLEMS, make_problem

REAL = Mechanism(axes=("z", "x"), max_rate=20 * units.DPS, max_accel=15 * units.DPS2)
IDEAL = REAL.replace(ideal=True)


def _function(axes, mech, outputs, eps=sy.SMOOTH_ABS_EPS, max_change=4 * np.pi):
    """CasADi Function (angles, dwells) -> outputs(ss) for a symbolic schedule."""
    n = len(axes)
    a = ca.SX.sym("a", n)
    t = ca.SX.sym("t", n)
    ss = sy.SymbolicSchedule([a[i] for i in range(n)], [t[i] for i in range(n)], axes, mech,
                             max_change=max_change, eps=eps)
    fn = ca.Function("f", [a, t], outputs(ss))
    return lambda ang, dw: [np.array(v) for v in fn.call([ang, dw])]


def test_smooth_duration_matches_trapezoid_and_is_c1():
    d = ca.SX.sym("d")
    fn = ca.Function("dur", [d], [sy.rotation_duration(d, REAL, eps=1e-12)])
    dfn = ca.Function("ddur", [d], [ca.jacobian(sy.rotation_duration(d, REAL, eps=1e-12), d)])
    for x in [-4 * np.pi, -np.pi, -0.3, 0.01, 0.2, np.pi / 2, 3.0, 7.0]:
        assert_allclose(float(fn(x)), REAL.rotation_time(x), rtol=1e-12)
    # C1 at the switch |d| = w^2 / a between the triangular and trapezoidal profiles.
    sw = REAL.max_rate ** 2 / REAL.max_accel
    assert_allclose(float(dfn(sw * (1 - 1e-9))), float(dfn(sw * (1 + 1e-9))), rtol=1e-6)
    assert_allclose(float(dfn(sw * (1 + 1e-9))), 1.0 / REAL.max_rate, rtol=1e-6)
    # The default smoothing costs eps^2 / (2 |d| w) on a real turn.
    g = ca.Function("dur", [d], [sy.rotation_duration(d, REAL)])
    for x in [0.5, np.pi]:
        err = float(g(x)) - REAL.rotation_time(x)
        assert 0 < err <= sy.SMOOTH_ABS_EPS ** 2 / (2 * x * REAL.max_rate) * 1.01
    assert float(ca.Function("i", [d], [sy.rotation_duration(d, IDEAL)])(1.0)) == 0.0


@pytest.mark.parametrize("mech", [REAL, IDEAL], ids=["real", "ideal"])
def test_drift_matrix_matches_exact_quadrature(mech):
    rng = np.random.default_rng(7)
    mat_nb = mat_from_euler(0.3, -0.2, 1.0)
    axes = ["z", "z", "x", "z", "x"]
    f = _function(axes, mech, lambda ss: [sy.drift_matrix(ss, mat_nb), ss.total], eps=1e-12)
    for _ in range(6):
        ang = rng.uniform(-2 * np.pi, 2 * np.pi, len(axes))
        dw = rng.uniform(5, 100, len(axes))
        s = Schedule.from_angles(ang, dw, mech, axes)
        m, tot = f(ang, dw)
        assert_allclose(m, eq.drift_integral_matrix(s, mat_nb), atol=1e-9 * s.total, rtol=0)
        assert_allclose(tot.item(), s.total, rtol=1e-13)


def test_largest_turn_allowed_by_the_bounds_is_integrated_exactly():
    mat_nb = mat_from_euler(0.1, 0.2, 0.3)
    f = _function(["z", "z"], REAL, lambda ss: [sy.drift_matrix(ss, mat_nb)], eps=1e-12)
    for d in [4 * np.pi, -4 * np.pi, 0.05]:
        s = Schedule.from_angles([0.0, d], [10.0, 10.0], REAL)
        assert_allclose(f([0.0, d], [10.0, 10.0])[0], eq.drift_integral_matrix(s, mat_nb),
                        atol=1e-9 * s.total, rtol=0)


def test_scale_factor_coupling_matches_equivalent_errors():
    p = make_problem(gyro_sf=50.0, accel_sf=100.0, pitch=4.0, roll=-3.0, heading=20.0)
    site = p.site
    mat_nb = p.attitude.mat_nb
    axes = ["z", "z", "z"]
    mech = p.mechanism
    f = _function(axes, mech, lambda ss: list(sy.sensor_coupling(ss, mat_nb, site.rate_n, -site.gravity_n)),
                  eps=1e-12)
    ang, dw = [0.0, 3.5, -1.0], [50.0, 60.0, 70.0]
    s = Schedule.from_angles(ang, dw, mech, axes)
    kg, ka = f(ang, dw)
    for i in range(3):
        e = np.eye(3)[i]
        assert_allclose(kg[:, i], eq.integrated_gyro_drift(s, mat_nb, site.rate_n, np.zeros(3), e),
                        rtol=1e-9, atol=1e-12)
        assert_allclose(ka[:, i], eq.integrated_accel_bias(s, mat_nb, site.gravity_n, np.zeros(3), e),
                        rtol=1e-9, atol=1e-9)


def test_drift_terms_match_the_numpy_residuals():
    p = make_problem(gyro_sf=50.0, accel_sf=100.0, pitch=4.0, roll=-3.0, heading=20.0, positions=3)
    axes = ["z", "z", "z"]
    f = _function(axes, p.mechanism, lambda ss: [sy.drift_objective_terms(ss, p)["r2"],
                                                 sy.drift_objective_terms(ss, p)["r2_general"]], eps=1e-12)
    ang, dw = [0.0, 2.0, 4.3], [60.0, 80.0, 70.0]
    s = Schedule.from_angles(ang, dw, p.mechanism, axes)
    r2, rg2 = (v.item() for v in f(ang, dw))
    m = eq.drift_integral_matrix(s, p.attitude.mat_nb)
    assert_allclose(r2, eq.horizontal_drift_residual(m, s.total) ** 2, rtol=1e-10)
    rows = convex._drift_rows(p, convex.schedule_mats(s)) @ s.dwells + convex._rotation_drift_rows(p, s)
    assert_allclose(rg2, np.sum(rows ** 2) / (2 * s.total ** 2), rtol=1e-9)
    assert rg2 > r2  # the scale factors add drift during the rotations


def test_drift_lower_bound_is_the_rotation_axis_column():
    p = load_problem(PROBLEMS / "three_position_single_axis.toml")
    lb = sy.drift_lower_bound(p, ("z",))
    q = p.attitude.mat_nb[:, 2]
    assert_allclose(lb, np.hypot(q[0], q[1]) / np.sqrt(2), rtol=1e-14)
    # attained by equal spacing with equal dwells, never beaten by random schedules
    mech = p.mechanism.replace(ideal=True)
    s = Schedule.from_angles([0, 2 * np.pi / 3, 4 * np.pi / 3], [80.0, 80.0, 80.0], mech)
    assert_allclose(eq.horizontal_drift_residual(eq.drift_integral_matrix(s, p.attitude.mat_nb), 240.0), lb,
                    rtol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = Schedule.from_angles(rng.uniform(-6, 6, 4), rng.uniform(10, 60, 4), p.mechanism)
        r = eq.horizontal_drift_residual(eq.drift_integral_matrix(s, p.attitude.mat_nb), s.total)
        assert r >= lb * (1 - 1e-12)
    assert sy.drift_lower_bound(p, ("z", "x")) == 0.0


def test_transition_series_matches_van_loan():
    p = load_problem(PROBLEMS / "tactical_fog.toml")
    model = sy.RiccatiModel(p)
    c = model.constants
    f0 = em.system_matrix(c, np.eye(3))
    q0 = em.noise_matrix(c, np.eye(3))
    for h in [0.05, 3.0, 60.0, p.alignment.fine_time]:
        phi_ex, qd_ex = em.discretize_exact(f0[:6, :6], q0[:6, :6], h)
        phi, gam, qd = model.series(h)
        assert_allclose(phi, phi_ex, rtol=1e-11, atol=1e-12)
        assert_allclose(qd, qd_ex, rtol=1e-9, atol=1e-12 * np.abs(qd_ex).max())
        # Gamma(h) = int_0^h exp(A s) ds, the block of exp([[A, I], [0, 0]] h)
        big = np.zeros((12, 12))
        big[:6, :6] = f0[:6, :6]
        big[:6, 6:] = np.eye(6)
        assert_allclose(gam, expm(big * h)[:6, 6:], rtol=1e-10, atol=1e-12 * h)


def test_doubling_equals_repeated_steps():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    model = sy.RiccatiModel(p)
    b = np.array(model.coupling(ca.DM(p.attitude.mat_nb)))
    h = 3.0
    steps = 2 ** 4
    t = model.triple(h, ca.DM(b))
    one = {k: np.array(ca.evalf(v)) for k, v in t.items()}
    comp = t
    for _ in range(4):
        comp = sy._compose(comp, comp)
    comp = {k: np.array(ca.evalf(v)) for k, v in comp.items()}
    n = model.n

    def step(pm, tr):
        a = np.zeros((n, n))
        a[:6, :6], a[:6, 6:], a[6:, 6:] = tr["ayy"], tr["ayb"], np.eye(n - 6)
        hh = np.zeros((n, n))
        hh[:6, :6] = tr["hyy"]
        return hh + a @ np.linalg.inv(np.linalg.inv(pm) + tr["g"]) @ a.T

    p_seq = model.p0.copy()
    for _ in range(steps):
        p_seq = step(p_seq, one)
    p_dbl = step(model.p0, comp)
    assert_allclose(p_dbl, p_seq, rtol=1e-9, atol=1e-12)


def _heading_fn(problem, axes, mech, doublings=sy.DOUBLINGS):
    n = len(axes)
    model = sy.RiccatiModel(problem)
    return _function(axes, mech, lambda ss: [ca.sqrt(ca.vertcat(*sy.attitude_variance(
        sy.riccati(ss, problem, doublings=doublings, model=model), problem.attitude.mat_nb)))], eps=1e-12,
        max_change=problem.family.angle_max - problem.family.angle_min) if n else None


def test_riccati_with_one_step_per_measurement_is_the_discrete_filter():
    # K = 2^5 + 1 = 33 steps of 1 s per 33 s dwell at 1 Hz: the designer's recursion
    # is then exactly the filter of schedopt.covariance (ideal rotations).
    p = load_problem(PROBLEMS / "three_position_single_axis.toml")
    mech = p.mechanism.replace(ideal=True)
    f = _heading_fn(p, ["z", "z", "z"], mech, doublings=5)
    ang, dw = [0.0, 2.1, 4.2], [33.0, 33.0, 33.0]
    s = Schedule.from_angles(ang, dw, mech)
    truth = covariance.predict(p, s).attitude_sigma[-1]
    assert_allclose(f(ang, dw)[0].ravel(), truth, rtol=1e-7)  # rounding of two Riccati loops


@pytest.mark.parametrize("name", ["paper_two_position", "three_position_single_axis", "tactical_fog"])
def test_riccati_model_agrees_with_the_analysis_core(name):
    p = load_problem(PROBLEMS / f"{name}.toml")
    s = reference_schedule(p)
    f = _heading_fn(p, list(s.axes), p.mechanism)
    val = f(s.angles, s.dwells)[0].ravel()
    truth = covariance.predict(p, s).attitude_sigma[-1]
    # K = 33 steps per dwell and phase-averaged rotation sub-steps: 0.3 % class.
    assert_allclose(val[2], truth[2], rtol=4e-3)


def test_quasi_static_information_observability_of_one_and_two_positions():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    one = convex.information_matrices(p, np.eye(3)[None])[0]
    ev = np.linalg.eigvalsh(one)
    # One position: 6 sensor outputs for 9 unknowns; the level tilts are not
    # separable from the horizontal accelerometer biases nor phi_U from the east
    # gyro drift: three null directions (paper, section 3.2).
    assert np.sum(ev < 1e-10 * ev.max()) == 3
    two = convex.information_matrices(p, np.stack([np.eye(3), np.diag([-1.0, -1.0, 1.0])])).sum(0)
    ev2 = np.linalg.eigvalsh(two)
    assert ev2.min() > 1e-8 * ev2.max()
    # The CasADi criterion equals the NumPy one.
    f = _function(["z", "z"], p.mechanism.replace(ideal=True), lambda ss: [sy.observability_criterion(
        sy.quasi_static_information(ss, p))])
    s = Schedule.from_angles([0.0, np.pi], [120.0, 120.0], p.mechanism.replace(ideal=True))
    info = np.eye(9) + 120.0 * convex.information_matrices(p, convex.schedule_mats(s)).sum(0)
    assert_allclose(f([0.0, np.pi], [120.0, 120.0])[0].item(), convex.criterion_value(info), rtol=1e-9)
