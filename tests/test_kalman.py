"""Kalman kernel: closed forms (scalar steady state, a noise-free two-state case, the
information form), Joseph against standard form, batched against looped, compiled
against interpreted, NumPy against CasADi, and exactly known (zero-prior) states."""

import functools

import casadi as ca
import numpy as np
import pytest
from conftest import make_problem
from numpy.testing import assert_allclose

from schedopt import covariance as cov
from schedopt import errormodel as em
from schedopt import kalman
from schedopt._xp import NP, casadi_namespace
from schedopt.schedule import Schedule


def _spd(rng, n, scale=None):
    a = rng.normal(size=(n, n))
    p = a @ a.T / n + np.eye(n)
    if scale is not None:
        p = p * np.outer(scale, scale)
    return p


def _normalised(p, ref):
    d = np.sqrt(np.diagonal(ref, axis1=-2, axis2=-1))
    d = np.where(d > 0, d, 1.0)
    return p / (d[..., :, None] * d[..., None, :])


def _alignment_case(rng, states="basic", k=6):
    """A realistic interval sequence: the error model at one attitude, 1 s intervals."""
    p = make_problem(states=states, heading=40.0, pitch=2.0, arw=0.001, vrw=20.0, gyro_sf=20.0, accel_sf=50.0)
    c = em.constants(p)
    c_ns = p.attitude.mat_nb
    phi, qd = em.discretize_exact(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), 1.0)
    d = np.sqrt(np.diag(em.initial_covariance(p, c)))
    p0 = _spd(rng, c.n_states, d)
    return (p0, np.broadcast_to(phi, (k,) + phi.shape).copy(), np.broadcast_to(qd, (k,) + qd.shape).copy(),
            em.measurement_matrix(c), em.measurement_noise(p))


@pytest.mark.parametrize("a", [1.0, 0.7, 1.3])
def test_scalar_riccati_tends_to_the_steady_state(a):
    """x' = a x + w (var q), z = x + v (var r): the prior variance tends to the positive
    root of P^2 + (r - a^2 r - q) P - q r = 0, the posterior to P r / (P + r)."""
    q, r, k = 0.01, 0.1, 400
    phi = np.full((k, 1, 1), a)
    qd = np.full((k, 1, 1), q)
    covs, gains = kalman.riccati(np.array([[1.0]]), phi, qd, np.array([[1.0]]), np.array([[r]]))
    b = r - a * a * r - q
    prior = 0.5 * (-b + np.sqrt(b * b + 4.0 * q * r))
    assert_allclose(covs[-1, 0, 0], prior * r / (prior + r), rtol=1e-12, atol=0)
    assert_allclose(gains[-1, 0, 0], prior / (prior + r), rtol=1e-12, atol=0)
    # The fixed point of one step of the recursion itself.
    p = kalman.update(kalman.propagate(covs[-1], phi[0], qd[0]), np.array([[1.0]]), np.array([[r]]))
    assert_allclose(p, covs[-1], rtol=1e-14, atol=0)


@pytest.mark.parametrize("joseph", [False, True])
def test_two_state_noise_free_closed_form(joseph):
    """Constant velocity, position measured every T: with no process noise the information
    about x(0) after k updates is P0^-1 + (1/r) [[k, T S1], [T S1, T^2 S2]] with
    S1 = k(k+1)/2, S2 = k(k+1)(2k+1)/6, and P_k = Phi^k I^-1 Phi^k'."""
    t, r, k = 0.5, 0.04, 30
    p0 = np.diag([4.0, 0.25])
    phi = np.broadcast_to(np.array([[1.0, t], [0.0, 1.0]]), (k, 2, 2))
    covs, _ = kalman.riccati(p0, phi, np.zeros((k, 2, 2)), np.array([[1.0, 0.0]]), np.array([[r]]),
                             joseph=joseph)
    for j in (1, 2, 7, k):
        s1, s2 = j * (j + 1) / 2.0, j * (j + 1) * (2 * j + 1) / 6.0
        i11, i12, i22 = 1 / 4.0 + j / r, t * s1 / r, 1 / 0.25 + t * t * s2 / r
        det = i11 * i22 - i12 * i12
        inv = np.array([[i22, -i12], [-i12, i11]]) / det
        pk = np.array([[1.0, j * t], [0.0, 1.0]])
        assert_allclose(covs[j], pk @ inv @ pk.T, rtol=1e-12, atol=0)


def test_standard_and_joseph_updates_agree_for_the_optimal_gain():
    rng = np.random.default_rng(11)
    for states in ("basic", "scale_factor"):
        p0, phi, qd, h, r = _alignment_case(rng, states)
        pm = kalman.propagate(p0, phi[0], qd[0])
        k = kalman.gain(pm, h, r)
        # The gain from its definition.
        assert_allclose(k, pm @ h.T @ np.linalg.inv(h @ pm @ h.T + r), rtol=1e-10, atol=0)
        std = kalman.update(pm, h, r)
        jos = kalman.update_joseph(pm, k, h, r)
        assert_allclose(_normalised(std, jos), _normalised(jos, jos), rtol=0, atol=1e-10)
        assert_allclose(std, std.T, rtol=0, atol=0)
        assert_allclose(jos, jos.T, rtol=0, atol=0)
        covs_s, _ = kalman.riccati(p0, phi, qd, h, r)
        covs_j, _ = kalman.riccati(p0, phi, qd, h, r, joseph=True)
        assert_allclose(_normalised(covs_s, covs_j), _normalised(covs_j, covs_j), rtol=0, atol=1e-9)


def test_joseph_form_keeps_a_suboptimal_gain_consistent():
    """For any gain K the Joseph form is the covariance of (I - K H) x + K v."""
    rng = np.random.default_rng(2)
    n, m = 5, 2
    p = _spd(rng, n)
    h = rng.normal(size=(m, n))
    r = _spd(rng, m)
    k = rng.normal(size=(n, m))
    a = np.hstack([np.eye(n) - k @ h, k])
    joint = np.block([[p, np.zeros((n, m))], [np.zeros((m, n)), r]])
    assert_allclose(kalman.update_joseph(p, k, h, r), a @ joint @ a.T, rtol=1e-13, atol=1e-15)


def test_weighted_update_is_the_information_of_w_measurements():
    rng = np.random.default_rng(3)
    n, m = 6, 3
    p = _spd(rng, n)
    h = rng.normal(size=(m, n))
    r = _spd(rng, m)
    info = np.linalg.inv(p) + 2.5 * h.T @ np.linalg.solve(r, h)
    assert_allclose(kalman.update(p, h, r, 2.5), np.linalg.inv(info), rtol=1e-12, atol=1e-14)
    three = kalman.update(kalman.update(kalman.update(p, h, r), h, r), h, r)
    assert_allclose(kalman.update(p, h, r, 3.0), three, rtol=1e-12, atol=1e-14)
    assert_allclose(kalman.update(p, h, r, 0.0), p, rtol=0, atol=0)
    # One weight per batch member.
    w = np.array([0.5, 1.0, 4.0])
    batch = kalman.update(np.broadcast_to(p, (3, n, n)), h, r, w)
    for i in range(3):
        assert_allclose(batch[i], kalman.update(p, h, r, w[i]), rtol=1e-14, atol=0)


def test_batched_riccati_equals_one_run_at_a_time():
    rng = np.random.default_rng(4)
    p0, phi, qd, h, r = _alignment_case(rng, k=5)
    runs = 3
    p0s = np.stack([_spd(rng, len(p0), np.sqrt(np.diag(p0))) for _ in range(runs)])
    # Per-run transitions: the same model turned about a per-run perturbation.
    phis = phi[None] * (1.0 + 1e-3 * rng.normal(size=(runs, 1, 1, 1)))
    measured = np.array([True, True, False, True, True])
    covs, gains = kalman.riccati(p0s, phis, qd, h, r, measured)
    assert covs.shape == (runs, 6) + p0.shape and gains.shape == (runs, 5, len(p0), 3)
    for i in range(runs):
        ci, gi = kalman.riccati(p0s[i], phis[i], qd, h, r, measured)
        assert_allclose(covs[i], ci, rtol=1e-14, atol=0)
        assert_allclose(gains[i], gi, rtol=1e-14, atol=0)
    assert np.all(gains[:, 2] == 0.0)
    # Shared transitions broadcast against a batch of priors.
    covs_shared, _ = kalman.riccati(p0s, phi, qd, h, r, measured)
    assert_allclose(covs_shared[1], kalman.riccati(p0s[1], phi, qd, h, r, measured)[0], rtol=1e-14, atol=0)
    # The elementary functions batch the same way.
    pm = kalman.propagate(p0s, phis[:, 0], qd[0])
    k = kalman.gain(pm, h, r)
    for i in range(runs):
        assert_allclose(pm[i], kalman.propagate(p0s[i], phis[i, 0], qd[0]), rtol=1e-14, atol=0)
        assert_allclose(k[i], kalman.gain(pm[i], h, r), rtol=1e-14, atol=0)
        assert_allclose(kalman.update_joseph(pm, k, h, r)[i], kalman.update_joseph(pm[i], k[i], h, r),
                        rtol=1e-14, atol=0)


def test_riccati_run_is_the_composition_of_the_kernel_steps():
    """The compiled run against the NumPy functions applied step by step, and against the
    same loop body interpreted."""
    rng = np.random.default_rng(5)
    p0, phi, qd, h, r = _alignment_case(rng, "scale_factor", k=8)
    measured = np.array([True] * 7 + [False])
    for joseph in (False, True):
        covs, gains = kalman.riccati(p0, phi, qd, h, r, measured, joseph=joseph)
        p = p0
        for j in range(8):
            p = kalman.propagate(p, phi[j], qd[j])
            if measured[j]:
                k = kalman.gain(p, h, r)
                p = kalman.update_joseph(p, k, h, r) if joseph else kalman.update(p, h, r)
                assert_allclose(gains[j], k, rtol=1e-10, atol=0)
            assert_allclose(_normalised(covs[j + 1], p), _normalised(p, p), rtol=0, atol=1e-12)
        c2 = np.empty((1,) + covs.shape)
        g2 = np.zeros((1,) + gains.shape)
        kalman._riccati_loop(p0[None], phi[None], qd[None], h, r, measured, joseph, c2, g2)
        assert_allclose(_normalised(c2[0], covs), _normalised(covs, covs), rtol=0, atol=1e-13)


def test_numpy_and_casadi_agree():
    rng = np.random.default_rng(6)
    p0, phi, qd, h, r = _alignment_case(rng)
    n = len(p0)
    xp = casadi_namespace()
    sp, sphi, sw = ca.SX.sym("P", n, n), ca.SX.sym("Phi", n, n), ca.SX.sym("w")
    prop = kalman.propagate(sp, sphi, qd[0], xp)
    fun = ca.Function("step", [sp, sphi, sw], [prop, kalman.update(prop, h, r, sw, xp)])
    pm_ca, pu_ca = (np.array(x) for x in fun(p0, phi[0], 2.0))
    pm = kalman.propagate(p0, phi[0], qd[0], NP)
    pu = kalman.update(pm, h, r, 2.0, NP)
    assert_allclose(_normalised(pm_ca, pm), _normalised(pm, pm), rtol=0, atol=1e-12)
    assert_allclose(_normalised(pu_ca, pu), _normalised(pu, pu), rtol=0, atol=1e-9)
    jac = em.euler_error_jacobian(make_problem(heading=40.0, pitch=2.0).attitude.mat_nb)
    var = ca.Function("var", [sp], [kalman.attitude_variance(sp, jac, xp)])
    assert_allclose(np.array(var(pu)).ravel(), kalman.attitude_variance(pu, jac), rtol=1e-12, atol=0)


def test_zero_prior_states_stay_exactly_known():
    """States with zero prior variance (absent error sources) keep zero rows, columns and
    gains in every form, with no division by zero anywhere: their rows of Phi are unit
    rows (random constants) and of Qd zero, as the analysis core builds them."""
    p = make_problem(states="scale_factor", gyro_sf=0.0, accel_sf=30.0, pitch=2.0, heading=40.0, fine=30.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.0, np.pi], [10.0, 10.0], p.mechanism)
    steps = cov.intervals(c, sched, p.attitude.mat_nb, 1.0)
    p0 = em.initial_covariance(p, c)
    known = ~em.estimated(p0)
    assert known.sum() == 3                                   # kg_x, kg_y, kg_z
    h, r = em.measurement_matrix(c), em.measurement_noise(p)
    with np.errstate(all="raise"):
        for joseph in (False, True):
            covs, gains = kalman.riccati(p0, steps.phi, steps.qd, h, r, steps.update, joseph=joseph)
            assert np.all(np.isfinite(covs))
            assert np.all(covs[:, known, :] == 0.0) and np.all(covs[:, :, known] == 0.0)
            assert np.all(gains[:, known, :] == 0.0)
            assert np.all(np.diagonal(covs[-1])[~known] > 0.0)
        pm = kalman.propagate(p0, steps.phi[10], steps.qd[10])
        k = kalman.gain(pm, h, r)
        for pu in (kalman.update(pm, h, r), kalman.update(pm, h, r, 7.5), kalman.update_joseph(pm, k, h, r)):
            assert np.all(pu[known, :] == 0.0) and np.all(pu[:, known] == 0.0)
        assert np.all(k[known] == 0.0)


def test_attitude_sigma_and_transition_products():
    rng = np.random.default_rng(8)
    p = np.stack([_spd(rng, 12) for _ in range(4)])
    jac = em.euler_error_jacobian(make_problem(heading=30.0, pitch=3.0, roll=-2.0).attitude.mat_nb)
    expect = np.sqrt(np.diagonal(jac @ p[:, 3:6, 3:6] @ jac.T, axis1=1, axis2=2))
    assert_allclose(kalman.attitude_sigma(p, jac), expect, rtol=1e-14, atol=0)
    # At a level attitude the heading error is +phi_U (package convention).
    level = em.euler_error_jacobian(np.eye(3))
    assert_allclose(kalman.attitude_sigma(p, level)[:, 2], np.sqrt(p[:, 5, 5]), rtol=1e-8, atol=0)
    phi = rng.normal(size=(4, 5, 5))
    prods = kalman.transition_products(phi)
    assert_allclose(prods[0], phi[0], rtol=0, atol=0)
    assert_allclose(prods[3], phi[3] @ phi[2] @ phi[1] @ phi[0], rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", ["psins_matched", "mems_north_finder"])
def test_transition_products_of_a_schedule_equal_the_product_loop(name):
    # The compiled loop (and its interpreted form) against one product per interval, on
    # the intervals of a 50 Hz and of a Gauss-Markov (24-state) reference plan.
    from conftest import PROBLEMS

    from schedopt.problem import load_problem, reference_schedule
    prob = load_problem(PROBLEMS / f"{name}.toml")
    phi = cov.measurement_intervals(prob, reference_schedule(prob)).phi
    carry, expect = np.eye(phi.shape[-1]), np.empty_like(phi)
    for k, f in enumerate(phi):
        carry = f @ carry
        expect[k] = carry
    scale = np.abs(expect).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(kalman.transition_products(phi) - expect) <= 1e-13 * scale)
    plain = np.empty_like(phi)
    kalman._products_loop(phi, plain)
    assert np.all(np.abs(plain - expect) <= 1e-13 * scale)
    # A strided view is taken as its values; no interval, no product.
    every_other = kalman.transition_products(phi[::2])
    assert_allclose(every_other[1], phi[2] @ phi[0], rtol=1e-13, atol=1e-13 * np.abs(phi[2] @ phi[0]).max())
    assert kalman.transition_products(np.zeros((0, 3, 3))).shape == (0, 3, 3)


def test_riccati_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="same 3 intervals"):
        kalman.riccati(np.eye(2), np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), np.eye(2), np.eye(2), [True, False])


def test_riccati_rejects_an_innovation_covariance_that_is_not_positive_definite():
    """A measurement of a state known exactly, without noise, has S = H P H^T + R = 0: the
    gain does not exist, and the compiled and the interpreted loop both say so."""
    p0, phi, qd = np.diag([0.0, 1.0]), np.eye(2)[None], np.zeros((1, 2, 2))
    h, r = np.array([[1.0, 0.0]]), np.zeros((1, 1))
    with pytest.raises(ValueError, match="not positive definite"):
        kalman.riccati(p0, phi, qd, h, r)
    with pytest.raises(ValueError, match="not positive definite"):
        kalman._riccati_loop(p0[None], phi[None], qd[None], h, r, np.ones(1, dtype=bool), False,
                             np.empty((1, 2, 2, 2)), np.zeros((1, 1, 2, 1)))
    covs, _ = kalman.riccati(p0, phi, qd, h, r + 1e-6)
    assert covs[-1, 0, 0] == 0.0 and covs[-1, 1, 1] == 1.0


def _assert_same_covariance(got, want, tol):
    """Entries agree to ``tol`` of ``sqrt(P_ii P_jj)`` (the scale of a correlation)."""
    d = np.sqrt(np.diag(want))
    scale = np.outer(d, d)
    assert np.max(np.abs(got - want) / np.where(scale > 0, scale, 1.0)) <= tol


def _random_system(rng, n=6, m=2):
    # A slowly decaying rotation: stable over thousands of intervals without a measurement.
    a = 0.999 * np.linalg.qr(np.eye(n) + 0.05 * rng.normal(size=(n, n)))[0]
    g = rng.normal(size=(n, n))
    q = 1e-3 * g @ g.T
    h = rng.normal(size=(m, n))
    r = np.diag(rng.uniform(0.1, 1.0, m))
    p0 = np.eye(n)
    return a, q, h, r, p0


def test_interval_maps_compose_like_the_maps_applied_in_turn():
    """(A, G, Q) of two Kalman maps composed equals applying one after the other."""
    rng = np.random.default_rng(11)
    n = 5
    m1 = (rng.normal(size=(n, n)), *(x @ x.T for x in rng.normal(size=(2, n, n))))
    m2 = (rng.normal(size=(n, n)), *(x @ x.T for x in rng.normal(size=(2, n, n))))
    p = np.eye(n) + 0.1 * np.ones((n, n))
    both = kalman._lft_apply(kalman._lft_compose(m1, m2), p)
    assert_allclose(both, kalman._lft_apply(m2, kalman._lft_apply(m1, p)), rtol=1e-12, atol=1e-12 * np.abs(both).max())
    assert_allclose(kalman._lft_apply(kalman._lft_power(m1, 5), p),
                    functools.reduce(lambda x, _: kalman._lft_apply(m1, x), range(5), p), rtol=1e-10)


@pytest.mark.parametrize("lengths", [(300,), (5, 700, 3, 260, 40), (1000, 1, 1000)])
def test_final_covariance_by_doubling_is_the_recursions_last(lengths):
    """Runs of identical intervals (some without a measurement) composed by doubling give
    the last covariance of the step-by-step recursion."""
    rng = np.random.default_rng(len(lengths))
    a, q, h, r, p0 = _random_system(rng)
    phis, qds, meas = [], [], []
    for i, count in enumerate(lengths):
        ai = a if i % 2 == 0 else a @ np.linalg.qr(np.eye(len(a)) + 0.01 * rng.normal(size=a.shape))[0]
        phis += [ai] * count
        qds += [q * (1 + i)] * count
        meas += [i != 1] * count
    phi, qd, meas = np.array(phis), np.array(qds), np.array(meas)
    want = kalman.riccati(p0, phi, qd, h, r, meas)[0][-1]
    got = kalman.riccati_final(p0, phi, qd, h, r, meas)
    _assert_same_covariance(got, want, 1e-9)


def test_fast_measurements_predict_the_same_final_covariance_either_way():
    """psins_matched: 50 Hz updates over 240 s, its dwells of 5550 intervals by doubling."""
    from conftest import PROBLEMS

    from schedopt import covariance
    from schedopt.problem import load_problem, reference_schedule
    prob = load_problem(PROBLEMS / "psins_matched.toml")
    sch = reference_schedule(prob)
    full = covariance.predict(prob, sch)
    end = covariance.predict(prob, sch, final_only=True)
    assert end.times[-1] == full.times[-1] and len(end.times) == 2
    _assert_same_covariance(end.final, full.final, 1e-9)
    assert_allclose(end.attitude_sigma[-1], full.attitude_sigma[-1], rtol=1e-10)


def test_a_repeated_interval_is_the_interval_written_out():
    rng = np.random.default_rng(5)
    a, q, h, r, p0 = _random_system(rng)
    phi = np.array([a, a @ a, a])
    qd = np.array([q, 2 * q, q])
    meas = np.array([True, False, True])
    counts = np.array([1, 300, 2])
    want = kalman.riccati(p0, np.repeat(phi, counts, axis=0), np.repeat(qd, counts, axis=0), h, r,
                          np.repeat(meas, counts))[0][-1]
    _assert_same_covariance(kalman.riccati_final(p0, phi, qd, h, r, meas, repeat=counts), want, 1e-9)
    with pytest.raises(ValueError, match="at least 1"):
        kalman.riccati_final(p0, phi, qd, h, r, meas, repeat=[1, 0, 1])


def test_final_covariance_names_what_does_not_fit():
    with pytest.raises(ValueError, match="same 3 intervals"):
        kalman.riccati_final(np.eye(2), np.ones((3, 2, 2)), np.ones((2, 2, 2)), np.ones((1, 2)), np.ones((1, 1)))


@pytest.mark.parametrize("name", ["psins_matched", "mems"])
def test_the_grid_knows_the_runs_that_comparing_the_matrices_finds(name):
    """The runs of identical intervals from the schedule's structure (one dwell, one
    sub-step, equal lengths) are those found by comparing every matrix."""
    from conftest import PROBLEMS

    from schedopt.problem import load_problem, reference_schedule
    prob = load_problem(PROBLEMS / f"{name}.toml")
    sch = reference_schedule(prob)
    c = em.constants(prob)
    steps = cov.intervals(c, sch, prob.attitude.mat_nb, 1.0 / prob.alignment.measurement_rate)
    grid = cov.Grid(c, sch, steps.times)
    by_structure = grid.alike_runs(steps.update, kalman.DOUBLING_RUN)
    assert by_structure and by_structure == kalman._long_runs(steps.phi, steps.qd, steps.update)
    # A subset of the intervals: the matrices of the whole grid at those intervals.
    some = np.array([0, 3, 4, by_structure[0][0] + 7, len(steps.times) - 1])
    phi, qd = grid.transitions(prob.attitude.mat_nb, interval=some)
    np.testing.assert_array_equal(phi, steps.phi[some])
    np.testing.assert_array_equal(qd, steps.qd[some])


def test_an_absent_error_source_keeps_an_exact_zero_through_the_doubling():
    """mems declares three error sources absent (no prior, no noise, nothing drives them):
    their rows and columns of the final covariance stay exactly zero, as in the prediction
    at every measurement, where the doubling's solves would leave rounding (2.6e-23 on
    the reference plan). A state without prior that its noise drives keeps its variance."""
    from conftest import PROBLEMS

    from schedopt import covariance, errormodel
    from schedopt.problem import load_problem, reference_schedule
    prob = load_problem(PROBLEMS / "mems.toml")
    sch = reference_schedule(prob)
    absent = np.diag(errormodel.initial_covariance(prob, errormodel.constants(prob))) == 0.0
    assert absent.sum() == 3
    end = covariance.predict(prob, sch, final_only=True).final
    full = covariance.predict(prob, sch).final
    assert np.all(end[absent] == 0.0) and np.all(end[:, absent] == 0.0) and np.all(full[absent] == 0.0)
    _assert_same_covariance(end[np.ix_(~absent, ~absent)], full[np.ix_(~absent, ~absent)], 1e-9)

    rng = np.random.default_rng(7)
    a, q, h, r, p0 = _random_system(rng, n=6)
    phi = np.eye(7)
    phi[:6, :6] = a
    phi[:6, 6] = 0.01 * rng.normal(size=6)
    qd = np.zeros((7, 7))
    qd[:6, :6] = q
    qd[6, 6] = 1e-4
    p7 = np.zeros((7, 7))
    p7[:6, :6] = p0
    h7 = np.hstack([h, np.zeros((h.shape[0], 1))])
    counts = np.array([1, 700])
    phis, qds, meas = np.array([phi, phi]), np.array([qd, qd]), np.array([True, True])
    got = kalman.riccati_final(p7, phis, qds, h7, r, meas, repeat=counts)
    want = kalman.riccati(p7, np.repeat(phis, counts, axis=0), np.repeat(qds, counts, axis=0), h7, r,
                          np.repeat(meas, counts))[0][-1]
    assert got[6, 6] > 0.0
    _assert_same_covariance(got, want, 1e-9)
