import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from schedopt import equivalent as eq
from schedopt import units
from schedopt.rotation import mat_from_euler
from schedopt.schedule import Schedule
from schedopt.spec import Mechanism

IDEAL = Mechanism(axes=("z", "x"), ideal=True)
REAL = Mechanism(axes=("z", "x"), max_rate=20 * units.DPS, max_accel=15 * units.DPS2)


def _attitudes(n=6, seed=5):
    rng = np.random.default_rng(seed)
    return [mat_from_euler(rng.uniform(-1.2, 1.2), rng.uniform(-3, 3), rng.uniform(0, 6.28)) for _ in range(n)]


@pytest.mark.parametrize("mat_nb", _attitudes())
def test_paper_eq13_two_positions_any_attitude(mat_nb):
    # 0 / 180 deg with equal dwells t_s: sum = [2 C13 t_s, 2 C23 t_s, 2 C33 t_s] eps_z (eq. 13).
    ts = 120.0
    s = Schedule.from_angles([0.0, np.pi], [ts, ts], IDEAL)
    m = eq.drift_integral_matrix(s, mat_nb)
    assert_allclose(m[:, :2], 0.0, atol=1e-9 * s.total)
    assert_allclose(m[:, 2], 2 * ts * mat_nb[:, 2], rtol=1e-12)
    # The horizontal residual is the unmodulated eps_z projection alone.
    assert_allclose(eq.horizontal_drift_residual(m, s.total),
                    np.linalg.norm(mat_nb[:2, 2]) / np.sqrt(2), rtol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7])
def test_equally_spaced_positions_cancel(n):
    for mat_nb in _attitudes(3, seed=n):
        s = Schedule.from_angles(2 * np.pi * np.arange(n) / n, [40.0] * n, IDEAL)
        m = eq.drift_integral_matrix(s, mat_nb)
        assert_allclose(m[:, :2], 0.0, atol=1e-9 * s.total)


def test_single_position_residual_is_one_for_any_attitude():
    for mat_nb in _attitudes():
        s = Schedule.from_angles([0.7], [240.0], IDEAL)
        m = eq.drift_integral_matrix(s, mat_nb)
        assert_allclose(m, 240.0 * mat_nb @ s.mat_bs(0.0), rtol=1e-14)
        assert_allclose(eq.horizontal_drift_residual(m, s.total), 1.0, rtol=1e-14)


def test_quarter_turn_residual():
    # 0 / 90 deg, level, equal dwells: the E,N rows of the x,y columns are
    # (T/2) [[1 + 0, 0 - 1], [0 + 1, 1 + 0]] -> r = sqrt(4 (T/2)^2) / (T sqrt 2) = 1/sqrt 2.
    s = Schedule.from_angles([0.0, np.pi / 2], [120.0, 120.0], IDEAL)
    m = eq.drift_integral_matrix(s, np.eye(3))
    assert_allclose(eq.horizontal_drift_residual(m, s.total), 1 / np.sqrt(2), rtol=1e-14)


def _pieces(s):
    """Segment and rotation-phase boundaries: quad needs the kinks of the rate profile."""
    for kind, k, a, b in s.segments():
        if b <= a:
            continue
        if kind == "dwell":
            yield a, b
            continue
        t = a
        for dur, _, _ in s.transitions[k].phases():
            if dur > 0:
                yield t, t + dur
                t += dur


def _quad_matrix(s, mat_nb):
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            def f(t):
                return (mat_nb @ s.mat_bs(np.array(t)))[i, j]
            out[i, j] = sum(quad(f, a, b, epsabs=1e-12, epsrel=1e-12, limit=400)[0] for a, b in _pieces(s))
    return out


def test_rotation_integrals_match_quadrature():
    mat_nb = _attitudes(1, seed=9)[0]
    # Trapezoidal and triangular profiles, both gimbals, a long multi-turn rotation.
    s = Schedule.from_angles([0.0, np.pi, 0.3, 1.0, -4 * np.pi], [20.0, 15.0, 10.0, 12.0, 9.0], REAL,
                             axes=["z", "z", "z", "x", "z"])
    m = eq.drift_integral_matrix(s, mat_nb)
    ref = _quad_matrix(s, mat_nb)
    assert_allclose(m, ref, rtol=0, atol=1e-9 * s.total)
    t, w = eq.time_nodes(s)
    assert_allclose(w.sum(), s.total, rtol=1e-14)


def test_rotation_drift_integral_closed_form():
    # During one z rotation by d at a level attitude: int Rz(theta) dt has closed forms
    # on the cruise phase; check the whole transition against the direct 1D quadrature of cos.
    s = Schedule.from_angles([0.0, 2.5], [0.0, 0.0], REAL)
    m = eq.drift_integral_matrix(s, np.eye(3))
    tr = s.transitions[0]
    ci = quad(lambda t: np.cos(tr.angle(t)), 0, tr.duration, epsabs=1e-14, limit=200)[0]
    si = quad(lambda t: np.sin(tr.angle(t)), 0, tr.duration, epsabs=1e-14, limit=200)[0]
    assert_allclose(m[:2, :2], [[ci, -si], [si, ci]], atol=1e-12)
    assert_allclose(m[2, 2], tr.duration, rtol=1e-14)


def test_equivalent_drift_at_dwell_is_projected_bias():
    mat_nb = _attitudes(1, seed=2)[0]
    s = Schedule.from_angles([0.0, 2.0], [10.0, 10.0], REAL)
    eps = np.array([1e-7, -2e-7, 3e-7])
    t = np.array([5.0, s.dwell_starts[1] + 5.0])
    d = eq.equivalent_gyro_drift(s, mat_nb, np.zeros(3), t, eps)
    assert_allclose(d, np.einsum("kij,j->ki", mat_nb @ s.mat_bs(t), eps), rtol=1e-14)


def test_scale_factor_rotation_coupling_closed_form():
    # Gyro scale factor kg_z on a pure z rotation by d (no Earth rate): the extra
    # equivalent drift integrates to C_b^n e_z kg_z d, whatever the rate profile.
    mat_nb = _attitudes(1, seed=4)[0]
    d = 3.0
    s = Schedule.from_angles([0.0, d], [5.0, 5.0], REAL)
    kg = np.array([0.0, 0.0, 1e-4])
    total = eq.integrated_gyro_drift(s, mat_nb, np.zeros(3), np.zeros(3), kg)
    assert_allclose(total, mat_nb[:, 2] * kg[2] * d, rtol=1e-12)


def test_accel_scale_factor_static_closed_form():
    # Static specific force f^s = C_n^s [0,0,g]: with dKa = diag(k), df^n = C_s^n diag(k) C_n^s [0,0,g].
    mat_nb = _attitudes(1, seed=8)[0]
    g_n = np.array([0.0, 0.0, -9.8])
    k = np.array([1e-4, 2e-4, -3e-4])
    s = Schedule.from_angles([0.4], [100.0], REAL)
    c = mat_nb @ s.mat_bs(0.0)
    want = 100.0 * c @ (k * (c.T @ [0, 0, 9.8]))
    assert_allclose(eq.integrated_accel_bias(s, mat_nb, g_n, np.zeros(3), k), want, rtol=1e-13)


def test_integrated_drift_with_misalignment_matches_quadrature():
    mat_nb = _attitudes(1, seed=1)[0]
    s = Schedule.from_angles([0.0, 1.7], [3.0, 3.0], REAL)
    w = np.array([0.0, 6e-5, 4e-5])
    eps = np.array([1e-6, 2e-6, -1e-6])
    kg = np.array([1e-4, -2e-4, 3e-4])
    mis = np.array([[0, 1e-4, -2e-4], [3e-4, 0, 1e-4], [-1e-4, 2e-4, 0]])
    got = eq.integrated_gyro_drift(s, mat_nb, w, eps, kg, mis)
    ref = np.array([sum(quad(lambda t: eq.equivalent_gyro_drift(s, mat_nb, w, np.array([t]), eps, kg, mis)[0, i],
                             a, b, epsabs=1e-16, epsrel=1e-13, limit=200)[0] for a, b in _pieces(s))
                    for i in range(3)])
    assert_allclose(got, ref, rtol=1e-11, atol=1e-16)


def _sf_problem():
    from conftest import make_problem
    return make_problem(gyro_sf=50.0, accel_sf=100.0, pitch=4.0, roll=-3.0, heading=20.0, positions=3)


def test_generalised_drift_vector_is_the_integrated_equivalent_errors():
    # The stacked vector is the horizontal integrated drift and bias of unit constant
    # errors (M's E, N rows) and of the 1-sigma scale factors, the latter in units of
    # the rms bias: each block against integrated_gyro_drift / integrated_accel_bias.
    p = _sf_problem()
    s = Schedule.from_angles([0.0, 3.5, -1.0], [50.0, 60.0, 70.0], p.mechanism)
    v = eq.generalised_drift_vector(p, s)
    mat_nb = p.attitude.mat_nb
    assert_allclose(v[:6], eq.drift_integral_matrix(s, mat_nb)[:2].ravel(), rtol=1e-12, atol=1e-12)
    bg, ba = eq.bias_normalisers(p)
    g, a = p.imu.gyro, p.imu.accel
    kg = np.array([eq.integrated_gyro_drift(s, mat_nb, p.site.rate_n, np.zeros(3), np.eye(3)[i] * g.scale_factor[i])
                   for i in range(3)]).T
    ka = np.array([eq.integrated_accel_bias(s, mat_nb, p.site.gravity_n, np.zeros(3), np.eye(3)[i] * a.scale_factor[i])
                   for i in range(3)]).T
    assert_allclose(v[6:12], kg[:2].ravel() / bg, rtol=1e-10, atol=1e-14)
    assert_allclose(v[12:18], ka[:2].ravel() / ba, rtol=1e-10, atol=1e-14)
    assert eq.drift_rows(p) == 18


def test_generalised_drift_splits_into_dwells_and_rotations():
    p = _sf_problem()
    s = Schedule.from_angles([0.0, 2.0, 4.3], [60.0, 80.0, 70.0], p.mechanism)
    rot = eq.generalised_drift_vector(p, s, rotations_only=True)
    static = eq.generalised_drift_rate(p, p.attitude.mat_nb @ s.mat_bs(s.dwell_starts + 1.0))
    assert_allclose(s.dwells @ static + rot, eq.generalised_drift_vector(p, s), rtol=1e-12, atol=1e-12)
    # one level position for the whole time: r_g = 1 without scale factors
    from conftest import make_problem
    q = make_problem()
    one = Schedule.from_angles([0.7], [240.0], q.mechanism)
    assert_allclose(eq.generalised_drift_residual(q, one), 1.0, rtol=1e-12)
    assert eq.drift_rows(q) == 6


def test_bias_normalisers_fall_back_to_scale_factors():
    from conftest import make_problem
    p = make_problem(gyro_bias=0.0, accel_bias=0.0, gyro_sf=40.0, accel_sf=90.0)
    bg, ba = eq.bias_normalisers(p)
    assert_allclose(bg, 40e-6 * np.linalg.norm(p.site.rate_n), rtol=1e-12)
    assert_allclose(ba, 90e-6 * p.site.gravity, rtol=1e-12)
