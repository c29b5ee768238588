"""Riccati prediction: bias- and noise-limited closed forms, the exact
unobservable-subspace limit, a fine-step integration of the continuous Riccati
equation, and the namespace-generic Riccati step."""

import casadi as ca
import numpy as np
import pytest
from conftest import make_problem
from numpy.testing import assert_allclose

from schedopt import covariance as cov
from schedopt import earth, units
from schedopt import errormodel as em
from schedopt._xp import NP, casadi_namespace, skew
from schedopt.problem import schedule_from_args
from schedopt.schedule import Schedule


def _single(problem, t):
    return schedule_from_args(problem, None, [0.0], [t])


def test_single_position_heading_tends_to_drift_limit():
    """No ARW/VRW, long dwell: heading sigma -> eps_E / (W cos L) (83 arcsec for
    0.005 deg/h at 34.25 deg N); the accelerometer adds nabla_E tan L / g."""
    lat = 34.25 * units.DEG
    eps_term = 0.005 * units.DPH / (earth.RATE * np.cos(lat))
    assert_allclose(eps_term / units.ARCSEC, 82.95, rtol=0, atol=0.01)
    p = make_problem(lat=34.25, arw=0.0, vrw=0.0, fine=3000.0, accel_bias=1e-3)
    h = cov.predict(p, _single(p, 3000.0))
    # The finite 1 deg heading prior removes (83/3600)^2 / 2 of the limit: 0.03 %.
    assert_allclose(h.attitude_sigma[-1, 2], eps_term, rtol=5e-4, atol=0)
    p = make_problem(lat=34.25, arw=0.0, vrw=0.0, fine=3000.0, accel_bias=30.0)
    h = cov.predict(p, _single(p, 3000.0))
    nab_term = 30 * units.UG * np.tan(lat) / p.site.gravity
    assert_allclose(h.attitude_sigma[-1, 2], np.hypot(eps_term, nab_term), rtol=5e-4, atol=0)
    # Levelling error nabla / g.
    assert_allclose(h.attitude_sigma[-1, :2], 30 * units.UG / p.site.gravity, rtol=1e-2, atol=0)


@pytest.mark.parametrize("heading", [0.0, 270.7, 30.0])
def test_single_position_exact_unobservable_limit(heading):
    """Noise-free, long dwell: the covariance tends to the prior conditioned on
    the observable subspace, P_inf = N (N' P0^-1 N)^-1 N', with the analytic null
    space N = [0; I; -C_n^s [w x]; -C_n^s [f x]] (phi free, drift and bias cancel it)."""
    p = make_problem(lat=34.25, arw=0.0, vrw=0.0, fine=3000.0, heading=heading, pitch=1.0, roll=-2.0)
    sched = _single(p, 3000.0)
    h = cov.predict(p, sched)
    c = em.constants(p)
    p0 = em.initial_covariance(p, c)
    c_sn = (p.attitude.mat_nb @ sched.mat_bs(0.0)).T
    null = np.vstack([np.zeros((3, 3)), np.eye(3), -c_sn @ skew(c.rate_ie_n), -c_sn @ skew(c.force_n)])
    p_inf = null @ np.linalg.solve(null.T @ np.linalg.solve(p0, null), null.T)
    jac = em.euler_error_jacobian(p.attitude.mat_nb)
    expect = np.sqrt(np.diag(jac @ p_inf[3:6, 3:6] @ jac.T))
    assert_allclose(h.attitude_sigma[-1], expect, rtol=1e-5, atol=0)


def test_arw_limited_heading():
    """Heading from the Earth rate through a random-walking tilt: about
    N / (W cos L sqrt(T)) (0.001 deg/sqrt(h), 34 deg, 300 s: 57 arcsec)."""
    lat = 34.0 * units.DEG
    for t, rtol in ((300.0, 0.05), (1000.0, 0.02)):
        p = make_problem(lat=34.0, arw=0.001, vrw=0.0, gyro_bias=1e-6, accel_bias=1e-3, fine=t, vel_noise=1e-4)
        h = cov.predict(p, _single(p, t))
        expect = 0.001 * units.DPSH / (earth.RATE * np.cos(lat) * np.sqrt(t))
        assert_allclose(h.attitude_sigma[-1, 2], expect, rtol=rtol, atol=0)
        assert h.attitude_sigma[-1, 2] > expect  # the closed form is the perfect-tilt bound


def _continuous_reference(problem, schedule, h_max):
    """Continuous Riccati dP/dt = F P + P F' + Q by RK4 (F(t) exact at every stage)
    between the discrete velocity updates."""
    c = em.constants(problem)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c)
    r = em.measurement_noise(problem)
    dt = 1.0 / problem.alignment.measurement_rate
    bounds = np.array([s[3] for s in schedule.segments()])
    out = [p]
    t0 = 0.0
    for k in range(1, int(np.floor(schedule.total / dt + 1e-9)) + 1):
        t1 = k * dt
        cuts = np.unique(np.concatenate([[t0, t1], bounds[(bounds > t0) & (bounds < t1)]]))
        for a, b in zip(cuts[:-1], cuts[1:]):
            m = int(np.ceil((b - a) / h_max - 1e-9))
            h = (b - a) / m
            ts = a + h * np.arange(m)
            st = np.clip(np.concatenate([ts, ts + h / 2, ts + h]), a + 1e-12, b - 1e-12)
            c_ns = mat_nb @ schedule.mat_bs(st)
            f = em.system_matrix(c, c_ns, schedule.rate_bs_s(st).T)
            q = em.noise_matrix(c, c_ns)

            def rhs(j, pp):
                return f[j] @ pp + pp @ f[j].T + q[j]
            for i in range(m):
                k1 = rhs(i, p)
                k2 = rhs(m + i, p + 0.5 * h * k1)
                k3 = rhs(m + i, p + 0.5 * h * k2)
                k4 = rhs(2 * m + i, p + h * k3)
                p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        p = p - p[:, :3] @ np.linalg.solve(p[:3, :3] + r, p[:3, :])
        p = 0.5 * (p + p.T)
        out.append(p)
        t0 = t1
    return np.array(out)


@pytest.mark.parametrize("states", ["basic", "scale_factor"])
def test_discrete_riccati_matches_continuous_integration(states):
    p = make_problem(states=states, gyro_sf=20.0, accel_sf=20.0, arw=0.001, vrw=20.0,
                     pitch=3.0, roll=-2.0, heading=30.0, fine=50.0)
    sched = Schedule.from_angles([0.0, np.pi], [20.0, 20.0], p.mechanism)
    assert sched.rotation_time == pytest.approx(7.0, abs=1e-12)
    ref = _continuous_reference(p, sched, 0.01)
    s_ref = np.sqrt(np.diagonal(ref, axis1=1, axis2=2))
    errs = {}
    for step in (0.1, 0.05, 0.01):
        h = cov.predict(p, sched, rotation_step=step)
        assert_allclose(h.times, np.arange(48.0), rtol=0, atol=1e-12)
        errs[step] = np.max(np.abs(h.sigma - s_ref) / s_ref)
    assert errs[0.01] < 1e-6
    assert errs[0.05] < 3e-5
    # Midpoint sub-steps are second order: halving the step divides the error by ~4.
    assert 3.0 < errs[0.1] / errs[0.05] < 5.0
    # Over dwells the propagation is exact: the first dwell agrees to rounding.
    assert np.max(np.abs(h.sigma[:21] - s_ref[:21]) / s_ref[:21]) < 1e-9


def _joseph(p, phi, qd, h, r):
    p = phi @ p @ phi.T + qd
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    ikh = np.eye(len(p)) - k @ h
    return ikh @ p @ ikh.T + k @ r @ k.T


def _random_case(rng, states="basic"):
    p = make_problem(states=states, heading=40.0, pitch=2.0, arw=0.001, vrw=20.0, gyro_sf=20.0, accel_sf=50.0)
    c = em.constants(p)
    c_ns = p.attitude.mat_nb
    phi, qd = em.discretize_exact(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), 1.0)
    d = np.sqrt(np.diag(em.initial_covariance(p, c)))
    a = rng.normal(size=(c.n_states, c.n_states))
    pm = np.outer(d, d) * (a @ a.T / c.n_states + np.eye(c.n_states))
    return pm, phi, qd, em.measurement_matrix(c), em.measurement_noise(p)


def test_riccati_step_matches_joseph_form():
    rng = np.random.default_rng(11)
    for states in ("basic", "scale_factor"):
        pm, phi, qd, h, r = _random_case(rng, states)
        out = cov.riccati_step(pm, phi, qd, h, r)
        ref = _joseph(pm, phi, qd, h, r)
        d = np.sqrt(np.diag(ref))
        assert_allclose(out / np.outer(d, d), ref / np.outer(d, d), rtol=0, atol=1e-10)
        assert_allclose(out, out.T, rtol=0, atol=1e-14 * np.max(np.abs(out)))
        assert_allclose(cov.riccati_step(pm, phi, qd, None, r), phi @ pm @ phi.T + qd, rtol=1e-14, atol=0)


def test_riccati_step_numpy_and_casadi_agree():
    rng = np.random.default_rng(5)
    pm, phi, qd, h, r = _random_case(rng)
    n = len(pm)
    sym_p = ca.SX.sym("P", n, n)
    sym_phi = ca.SX.sym("Phi", n, n)
    fun = ca.Function("step", [sym_p, sym_phi], [cov.riccati_step(sym_p, sym_phi, qd, h, r, casadi_namespace())])
    out = np.array(fun(pm, phi))
    ref = cov.riccati_step(pm, phi, qd, h, r, NP)
    d = np.sqrt(np.diag(ref))
    assert_allclose(out / np.outer(d, d), ref / np.outer(d, d), rtol=0, atol=1e-9)


def test_predict_equals_riccati_step_loop_and_partial_interval():
    p = make_problem(pitch=1.0, heading=20.0)
    sched = Schedule.from_angles([0.0, np.pi], [10.25, 10.0], p.mechanism)  # total 27.25 s
    h = cov.predict(p, sched)
    assert h.times[-1] == pytest.approx(27.25, abs=1e-12)
    assert_allclose(h.times[:-1], np.arange(28.0), rtol=0, atol=1e-9)
    c = em.constants(p)
    steps = cov.intervals(c, sched, p.attitude.mat_nb, 1.0)
    assert steps.update.sum() == 27 and not steps.update[-1]
    pp = em.initial_covariance(p, c)
    hm, r = em.measurement_matrix(c), em.measurement_noise(p)
    for k in range(len(steps.times)):
        pp = cov.riccati_step(pp, steps.phi[k], steps.qd[k], hm if steps.update[k] else None, r)
        d = np.sqrt(np.diag(pp))
        assert_allclose(h.covariance[k + 1] / np.outer(d, d), pp / np.outer(d, d), rtol=0, atol=1e-9)
    # Attitude sigma through the Euler Jacobian; heading = phi_U at level attitude.
    lvl = make_problem()
    hl = cov.predict(lvl, _single(lvl, 30.0))
    assert_allclose(hl.heading_sigma, hl.sigma[:, 5], rtol=1e-8, atol=0)
    assert_allclose(cov.predicted_attitude_sigma(lvl, _single(lvl, 30.0)), hl.attitude_sigma[-1], rtol=1e-12, atol=0)


def test_interval_transitions_compose_to_segment_transition():
    """The product of the interval transitions equals exp(F t) over the dwells and a
    fine midpoint product over the rotation (0.01 s sub-steps: second-order error
    below 1e-6 relative)."""
    p = make_problem(states="scale_factor", gyro_sf=10.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.0, 1.0], [3.0, 3.0], p.mechanism)
    steps = cov.intervals(c, sched, p.attitude.mat_nb, 0.5, rotation_step=0.01)
    total = np.eye(c.n_states)
    for phi in steps.phi:
        total = phi @ total
    t_rot = sched.transitions[0].duration
    from scipy.linalg import expm
    f0 = em.system_matrix(c, p.attitude.mat_nb @ sched.mat_bs(0.0))
    f1 = em.system_matrix(c, p.attitude.mat_nb @ sched.mat_bs(sched.total))
    m = 4000
    mids = 3.0 + (np.arange(m) + 0.5) * t_rot / m
    fr = em.system_matrix(c, p.attitude.mat_nb @ sched.mat_bs(mids), sched.rate_bs_s(mids).T)
    rot = np.eye(c.n_states)
    for f in fr:
        rot = expm(f * t_rot / m) @ rot
    expect = expm(f1 * 3.0) @ rot @ expm(f0 * 3.0)
    assert_allclose(total, expect, rtol=0, atol=1e-6 * np.max(np.abs(expect)))


def test_normalized_covariance():
    p = make_problem()
    h = cov.predict(p, _single(p, 20.0))
    pn = h.normalized()
    assert_allclose(np.diagonal(pn[0]), 1.0, rtol=1e-14, atol=0)
    assert np.all(np.diagonal(pn[-1])[:6] < 1.0)


@pytest.mark.parametrize("dt", [0.01, 1.0, 10.0, 30.0])
def test_dwell_intervals_match_expm(dt):
    """Dwell intervals use the scaled Taylor Van Loan form; it equals expm to rounding
    for every measurement interval length."""
    p = make_problem(states="scale_factor", arw=0.001, vrw=20.0, pitch=3.0, heading=70.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.5], [3 * dt], p.mechanism)
    steps = cov.intervals(c, sched, p.attitude.mat_nb, dt)
    c_ns = p.attitude.mat_nb @ sched.mat_bs(0.0)
    phi, qd = em.discretize_exact(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), dt)
    assert len(steps.times) == 3 and steps.update.all()
    for k in range(3):
        assert_allclose(steps.phi[k], phi, rtol=0, atol=1e-13 * np.max(np.abs(phi)))
        assert_allclose(steps.qd[k], qd, rtol=0, atol=1e-12 * np.max(np.abs(qd)))
