"""Error model: closed-form blocks, Van Loan identities, agreement with the
equivalent-error module and between the NumPy and CasADi evaluations."""

import casadi as ca
import numpy as np
import pytest
from conftest import make_problem
from numpy.testing import assert_allclose

from schedopt import earth, equivalent, units
from schedopt import errormodel as em
from schedopt._xp import NP, casadi_namespace, mat_bs
from schedopt.rotation import mat_from_euler
from schedopt.schedule import Schedule


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b))


def test_level_system_matrix_closed_form():
    p = make_problem(lat=34.25)
    c = em.constants(p)
    f = em.system_matrix(c, np.eye(3))
    lat = 34.25 * units.DEG
    g = p.site.gravity
    w = earth.RATE
    # dV_E' = -g phi_N + nabla_E, dV_N' = g phi_E + nabla_N (f^n = [0, 0, g]).
    assert_allclose(f[0, 4], -g, rtol=1e-12, atol=0)
    assert_allclose(f[1, 3], g, rtol=1e-12, atol=0)
    assert_allclose(f[0:3, 9:12], np.eye(3), rtol=0, atol=1e-15)
    # phi_E' = W sinL phi_N - W cosL phi_U - eps_E; phi_U' = W cosL phi_E - eps_U.
    assert_allclose(f[3, 4], w * np.sin(lat), rtol=1e-12, atol=0)
    assert_allclose(f[3, 5], -w * np.cos(lat), rtol=1e-12, atol=0)
    assert_allclose(f[5, 3], w * np.cos(lat), rtol=1e-12, atol=0)
    assert_allclose(f[3:6, 6:9], -np.eye(3), rtol=0, atol=1e-15)
    # Coriolis -2 [w x] dV and the velocity-induced rate dw_in.
    assert_allclose(f[0, 1], 2 * w * np.sin(lat), rtol=1e-12, atol=0)
    rm, rn = earth.principal_radii(lat)
    assert_allclose(f[3, 1], -1 / rm, rtol=1e-12, atol=0)
    assert_allclose(f[5, 0], np.tan(lat) / rn, rtol=1e-12, atol=0)
    assert np.all(f[6:] == 0)


def test_noise_matrix_is_rotation_invariant():
    p = make_problem(arw=0.001, vrw=20.0)
    c = em.constants(p)
    q = em.noise_matrix(c, mat_from_euler(0.1, -0.2, 1.3))
    qa, qg = (20 * units.UGPSHZ) ** 2, (0.001 * units.DPSH) ** 2
    assert_allclose(q[:3, :3], np.eye(3) * qa, rtol=1e-12, atol=1e-14 * qa)
    assert_allclose(q[3:6, 3:6], np.eye(3) * qg, rtol=1e-12, atol=1e-14 * qg)
    assert np.all(q[6:] == 0) and np.all(q[:, 6:] == 0)


def test_initial_covariance_and_measurement():
    p = make_problem(gyro_bias=0.01, accel_bias=50.0, states="scale_factor", gyro_sf=5.0)
    c = em.constants(p)
    d = np.sqrt(np.diag(em.initial_covariance(p, c)))
    assert_allclose(d[3:5], 60 * units.ARCSEC, rtol=1e-12, atol=0)
    assert_allclose(d[5], 1 * units.DEG, rtol=1e-12, atol=0)
    assert_allclose(d[6:9], 0.01 * units.DPH, rtol=1e-12, atol=0)
    assert_allclose(d[9:12], 50 * units.UG, rtol=1e-12, atol=0)
    assert_allclose(d[12:15], 5e-6, rtol=1e-12, atol=0)
    # A declared zero is known exactly: zero prior, the state is not estimated.
    assert np.all(d[15:18] == 0)
    assert list(em.estimated(em.initial_covariance(p, c))) == [True] * 15 + [False] * 3
    h = em.measurement_matrix(c)
    assert h.shape == (3, 18) and np.all(h[:, :3] == np.eye(3)) and np.all(h[:, 3:] == 0)
    assert_allclose(em.measurement_noise(p), np.eye(3) * 1e-6, rtol=1e-12, atol=0)


@pytest.mark.parametrize("states", ["basic", "scale_factor"])
def test_van_loan_identities(states):
    """exp(F dt) semigroup and the Lyapunov identity F Qd + Qd F' + Q = Phi Q Phi'."""
    p = make_problem(states=states, pitch=3.0, roll=-2.0, heading=45.0, arw=0.001, vrw=20.0)
    c = em.constants(p)
    c_ns = p.attitude.mat_nb @ mat_bs([0.7, 0.0, 0.0])
    f = em.system_matrix(c, c_ns, (0.0, 0.0, 0.3))
    q = em.noise_matrix(c, c_ns)
    for dt in (0.05, 1.0, 20.0):
        phi, qd = em.discretize_exact(f, q, dt)
        resid = f @ qd + qd @ f.T + q - phi @ q @ phi.T
        assert np.max(np.abs(resid)) < 1e-12 * np.max(np.abs(q))
        phi2, qd2 = em.discretize_exact(f, q, 2 * dt)
        assert_allclose(phi2, phi @ phi, rtol=0, atol=1e-12 * np.max(np.abs(phi2)))
        assert_allclose(qd2, phi @ qd @ phi.T + qd, rtol=0, atol=1e-12 * np.max(np.abs(qd2)))
        # The Taylor form used in the namespaces agrees with expm.
        phi_t, qd_t = em.discretize(f, q, dt, squarings=max(4, int(np.ceil(np.log2(dt * 16)))))
        assert _rel(phi_t, phi) < 1e-13 and _rel(qd_t, qd) < 1e-12


def test_block_series_matches_the_whole_van_loan_exponential_batched():
    """The block-wise series equals expm of the whole 2n x 2n Van Loan matrix, batch by batch,
    for a Gauss-Markov model (sensor states with dynamics and noise), a noise intensity shared
    by the batch and the squarings the core uses; a run with every entry doubled differs."""
    p = make_problem(states="scale_factor", pitch=2.0, roll=-1.0, heading=20.0, arw=0.003, vrw=30.0)
    c = em.constants(p)
    rng = np.random.default_rng(11)
    c_ns = p.attitude.mat_nb @ mat_bs(rng.uniform(-3.0, 3.0, (3, 4)))       # (4, 3, 3)
    f = em.system_matrix(c, c_ns, rng.uniform(-0.5, 0.5, (3, 4)))
    f[:, 6:, 6:] = -np.diag(rng.uniform(1e-3, 1e-2, f.shape[-1] - 6))      # first-order Markov sensors
    q = em.noise_matrix(c, c_ns[0])
    q[6:, 6:] = np.diag(rng.uniform(1e-14, 1e-12, f.shape[-1] - 6))
    for h in (0.03, 0.05, 1.0, 7.5):
        sq = max(0, int(np.ceil(np.log2(h * 16.0))))
        phi, qd = em.discretize(f, q, np.full((4, 1, 1), h), squarings=sq)
        assert phi.shape == qd.shape == f.shape
        for k in range(4):
            phi_x, qd_x = em.discretize_exact(f[k], q, h)
            assert _rel(phi[k], phi_x) < 1e-13 and _rel(qd[k], qd_x) < 1e-12
        other, _ = em.discretize_exact(2.0 * f[0], q, h)
        assert _rel(phi[0], other) > 1e-3

def test_scale_factor_columns_match_equivalent_errors():
    """F's drift, bias and scale-factor columns equal the equivalent errors of
    schedopt.equivalent (an independent implementation), rotation rate included."""
    p = make_problem(states="scale_factor", pitch=2.0, roll=1.0, heading=30.0, lat=40.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.0, np.pi], [10.0, 10.0], p.mechanism)
    t = np.array([3.0, 10.5, 12.0, 14.0, 25.0])  # dwell, rotation phases, dwell
    mat_nb = p.attitude.mat_nb
    f = em.system_matrix(c, mat_nb @ sched.mat_bs(t), sched.rate_bs_s(t).T)
    rng = np.random.default_rng(7)
    eps, nab = rng.normal(size=3) * 1e-7, rng.normal(size=3) * 1e-4
    kg, ka = rng.normal(size=3) * 1e-5, rng.normal(size=3) * 1e-5
    x = np.concatenate([np.zeros(6), eps, nab, kg, ka])
    xd = f @ x
    dw = equivalent.equivalent_gyro_drift(sched, mat_nb, p.site.rate_n, t, eps, kg)
    df = equivalent.equivalent_accel_bias(sched, mat_nb, p.site.gravity_n, t, nab, ka)
    assert np.any(np.abs(sched.rate_bs_s(t)) > 0.1)
    assert_allclose(xd[:, 3:6], -dw, rtol=1e-12, atol=1e-22)
    assert_allclose(xd[:, 0:3], df, rtol=1e-12, atol=1e-18)


def test_euler_error_jacobian_level_closed_form():
    for psi in (0.0, 0.4, 2.0, 270.7 * units.DEG):
        jac = em.euler_error_jacobian(mat_from_euler(0.0, 0.0, psi))
        c, s = np.cos(psi), np.sin(psi)
        expect = np.array([[-c, s, 0.0], [-s, -c, 0.0], [0.0, 0.0, 1.0]])
        assert_allclose(jac, expect, rtol=0, atol=1e-9)


@pytest.mark.parametrize("states", ["basic", "scale_factor"])
def test_numpy_and_casadi_agree(states):
    p = make_problem(states=states, pitch=3.0, roll=-2.0, heading=45.0, arw=0.001, vrw=20.0)
    c = em.constants(p)
    xp = casadi_namespace()
    g = ca.SX.sym("g", 3)
    w = ca.SX.sym("w", 3)
    dt = ca.SX.sym("dt")
    c_ns = p.attitude.mat_nb @ mat_bs(g, xp)
    f = em.system_matrix(c, c_ns, [w[0], w[1], w[2]], xp=xp)
    q = em.noise_matrix(c, c_ns, xp=xp)
    phi, qd = em.discretize(f, q, dt, xp=xp)
    fun = ca.Function("model", [g, w, dt], [f, q, phi, qd])
    rng = np.random.default_rng(3)
    for _ in range(3):
        gv, wv, h = rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(0.01, 2.0)
        out = [np.array(v) for v in fun(gv, wv, h)]
        c_np = p.attitude.mat_nb @ mat_bs(gv, NP)
        f_np = em.system_matrix(c, c_np, wv)
        q_np = em.noise_matrix(c, c_np)
        ref = [f_np, q_np, *em.discretize(f_np, q_np, h)]
        for a, b in zip(out, ref):
            assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))


def test_batched_system_matrix_matches_loop():
    p = make_problem(states="scale_factor", heading=10.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.0, 2.0], [5.0, 5.0], p.mechanism)
    t = np.linspace(0.0, sched.total, 7)
    c_ns = p.attitude.mat_nb @ sched.mat_bs(t)
    rates = sched.rate_bs_s(t)
    batch = em.system_matrix(c, c_ns, rates.T)
    for k in range(len(t)):
        assert_allclose(batch[k], em.system_matrix(c, c_ns[k], rates[k]), rtol=0, atol=1e-15)


def _markov_problem(tau=300.0, markov=True):
    from schedopt.problem import loads_problem
    text = f"""
[site]
latitude_deg = 30.0
[imu.gyro]
bias_dph = 0.5
arw_dpsh = 0.02
bias_instability_dph = [0.2, 0.3, 0.4]
bias_instability_tau_s = {tau}
[imu.accel]
bias_ug = 100
vrw_ugpshz = 30
bias_instability_ug = 50
bias_instability_tau_s = {tau / 2}
[filter]
markov_states = {'true' if markov else 'false'}
[reference]
angles_deg = [0, 180]
dwells_s = [110, 110]
"""
    return loads_problem(text, "gm.toml")


def test_gauss_markov_states_couple_like_the_constant_biases():
    p = _markov_problem()
    c = em.constants(p)
    assert c.markov and c.states[-6:] == em.MARKOV_STATES and c.n_states == 18 and not c.extended
    c_ns = mat_from_euler(0.1, -0.2, 1.3)
    f = em.system_matrix(c, c_ns)
    # A Gauss-Markov bias enters the velocity and attitude exactly as the constant one does.
    assert_allclose(f[:6, 12:15], f[:6, 6:9], rtol=0, atol=0)
    assert_allclose(f[:6, 15:18], f[:6, 9:12], rtol=0, atol=0)
    assert_allclose(np.diag(f)[12:], -1.0 / np.array([300.0] * 3 + [150.0] * 3), rtol=1e-15, atol=0)
    q = em.noise_matrix(c, c_ns)
    sig = np.concatenate([np.array([0.2, 0.3, 0.4]) * units.DPH, np.full(3, 50 * units.UG)])
    assert_allclose(np.diag(q)[12:], 2 * sig**2 / np.array([300.0] * 3 + [150.0] * 3), rtol=1e-14, atol=0)
    p0 = np.diag(em.initial_covariance(p, c))
    assert_allclose(p0[6:9], (0.5 * units.DPH) ** 2, rtol=1e-14, atol=0)   # constant part alone
    assert_allclose(p0[12:], sig**2, rtol=1e-14, atol=0)                   # stationary Gauss-Markov prior
    # The same model in CasADi.
    from schedopt._xp import casadi_namespace
    import casadi as ca
    fc = np.array(ca.evalf(em.system_matrix(c, ca.DM(c_ns), xp=casadi_namespace())))
    assert_allclose(fc, f, rtol=0, atol=1e-16)


def test_gauss_markov_discretisation_is_the_closed_form():
    p = _markov_problem()
    c = em.constants(p)
    c_ns = p.attitude.mat_nb
    h = 7.0
    phi, qd = em.discretize_exact(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), h)
    tau = np.array([300.0] * 3 + [150.0] * 3)
    sig2 = np.diag(em.initial_covariance(p, c))[12:]
    assert_allclose(np.diag(phi)[12:], np.exp(-h / tau), rtol=1e-13, atol=0)
    assert_allclose(np.diag(qd)[12:], sig2 * (1 - np.exp(-2 * h / tau)), rtol=1e-12, atol=0)


def test_slow_gauss_markov_bias_is_a_constant_bias():
    # tau much longer than the alignment: the instability acts as a second constant bias,
    # so the prediction equals that of the model that folds it into the constant prior.
    from schedopt import covariance as cov
    from schedopt.problem import reference_schedule
    s = reference_schedule(_markov_problem())

    def gap(tau):
        a = cov.predict(_markov_problem(tau=tau), s).attitude_sigma[-1]
        b = cov.predict(_markov_problem(tau=tau, markov=False), s).attitude_sigma[-1]
        return np.abs(a / b - 1).max()

    # The models differ by O(T / tau): ten times the correlation time, a tenth of the gap.
    g5, g6 = gap(1e5), gap(1e6)
    assert g6 < 2e-3 and 0.07 < g6 / g5 < 0.13
    assert gap(30.0) > 2e-2


def test_numpy_block_is_numpys_block_with_batches_broadcast():
    """The namespace's block matrix equals np.block of the broadcast blocks; rows that do
    not fit are an error that says which row."""
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(4, 1, 2, 3)), rng.normal(size=(5, 2, 2))
    z, c = np.zeros((3, 3)), rng.normal(size=(3, 2))
    got = NP.block([[a, b], [z, c]])
    want = np.block([[np.broadcast_to(a, (4, 5, 2, 3)), np.broadcast_to(b, (4, 5, 2, 2))],
                     [np.broadcast_to(z, (4, 5, 3, 3)), np.broadcast_to(c, (4, 5, 3, 2))]])
    assert got.shape == (4, 5, 5, 5)
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="block row 1"):
        NP.block([[a, b], [z, np.zeros((3, 3))]])


def test_triangular_series_is_the_whole_series_on_blocks():
    """discretize_triangular runs the series of discretize on the blocks of a model with
    decoupled diagonal sensor dynamics: equal to it (and to expm) to rounding, batched
    over runs and sub-steps, with and without squarings; a coupled model is not taken."""
    p = make_problem(states="scale_factor", pitch=2.0, roll=-1.0, heading=20.0, arw=0.003, vrw=30.0)
    c = em.constants(p)
    rng = np.random.default_rng(5)
    c_ns = p.attitude.mat_nb @ mat_bs(rng.uniform(-3.0, 3.0, (3, 5)))       # (5, 3, 3)
    rate = rng.uniform(-0.5, 0.5, (3, 5))
    f = np.stack([em.system_matrix(c, c_ns, rate), em.system_matrix(c, c_ns[::-1], rate)])   # (2 runs, 5, n, n)
    m = f.shape[-1] - 6
    f[..., 6:, 6:] = -np.diag(rng.uniform(1e-3, 1e-1, m))               # first-order Markov sensors
    q = em.noise_matrix(c, c_ns)
    q[:, 6:, 6:] = np.diag(rng.uniform(1e-14, 1e-12, m))
    assert em.triangular(f, q, 6)
    for h, sq in ((0.05, 0), (1.0, 4), (7.5, 7)):
        step = np.full((5, 1, 1), h)
        phi, qd = em.discretize(f, q, step, order=8, squarings=sq)
        phi_t, qd_t = em.discretize_triangular(f, q, step, 6, order=8, squarings=sq)
        assert phi_t.shape == qd_t.shape == (2, 5) + f.shape[-2:]
        assert _rel(phi_t, phi) < 1e-15 and _rel(qd_t, qd) < 1e-15
        phi_x, qd_x = em.discretize_exact(f[1, 3], q[3], h)
        assert _rel(phi_t[1, 3], phi_x) < 1e-13 and _rel(qd_t[1, 3], qd_x) < 1e-12
    # A sensor state driven by a navigation state, coupled sensor dynamics, correlated
    # noise: each breaks the form.
    for i, j, mat in ((8, 1, f), (8, 9, f), (2, 8, q)):
        broken = mat.copy()
        broken[..., i, j] = 1e-6
        assert not em.triangular(*((broken, q) if mat is f else (f, broken)), 6)
