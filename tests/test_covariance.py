"""Riccati prediction: bias- and noise-limited closed forms, the exact
unobservable-subspace limit, a fine-step integration of the continuous Riccati
equation, the structured discretisation against the full Van Loan form, and
exactly known (zero-prior) states."""

import numpy as np
import pytest
from conftest import PROBLEMS, make_problem
from numpy.testing import assert_allclose

from schedopt import covariance as cov
from schedopt import earth, kalman, units
from schedopt import errormodel as em
from schedopt._xp import skew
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
    between the discrete velocity updates, with steps cut at every phase boundary
    (the rate profile's kinks)."""
    c = em.constants(problem)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c)
    r = em.measurement_noise(problem)
    dt = 1.0 / problem.alignment.measurement_rate
    bounds = np.array([ph.end for ph in schedule.phases()])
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


def test_predict_equals_the_kernel_step_loop_and_partial_interval():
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
        pp = kalman.propagate(pp, steps.phi[k], steps.qd[k])
        if steps.update[k]:
            pp = kalman.update(pp, hm, r)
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


def _full_van_loan(c, mat_nb, grid, which):
    """Transitions of intervals ``which`` by composing the full-F ``expm`` Van Loan form of
    every sub-step."""
    n = c.n_states
    from schedopt.schedule import mat_bs_from_gimbal, rate_bs_s_from_gimbal
    phis, qds = [], []
    for k in which:
        phi, qd = np.eye(n), np.zeros((n, n))
        for s in np.flatnonzero(grid.sub_interval == k):
            c_ns = mat_nb @ mat_bs_from_gimbal(grid.gimbal[s])
            f = em.system_matrix(c, c_ns, rate_bs_s_from_gimbal(grid.gimbal[s], grid.gimbal_rate[s]))
            p_s, q_s = em.discretize_exact(f, em.noise_matrix(c, c_ns), grid.sub_length[s])
            phi, qd = p_s @ phi, p_s @ qd @ p_s.T + q_s
        phis.append(phi)
        qds.append(qd)
    return np.array(phis), np.array(qds)


@pytest.mark.parametrize("states", ["scale_factor", "misalignment"])
def test_structured_discretisation_equals_the_full_van_loan_form(states):
    """The block form [[E(L), sum E(tau) Gamma(h) B], [0, I]] against expm of the whole
    (2n, 2n) Van Loan matrix on every sub-step, composed; phase boundaries fall inside
    measurement intervals and both gimbals turn."""
    from schedopt.spec import Mechanism
    p = make_problem(states=states, gyro_sf=20.0, accel_sf=30.0, arw=0.001, vrw=20.0, pitch=3.0, roll=-2.0,
                     heading=70.0, fine=40.0)
    mech = Mechanism(axes=("z", "x"), max_rate=0.4, max_accel=0.3)
    sched = Schedule.from_angles([0.0, 2.0, 0.5], [5.3, 4.6, 6.15], mech, axes=["z", "z", "x"])
    c = em.constants(p)
    times = np.append(np.arange(1.0, np.floor(sched.total) + 1), sched.total)
    grid = cov.Grid(c, sched, times, rotation_step=0.1)
    phi, qd = grid.transitions(p.attitude.mat_nb)
    # A dwell; dwell into the z turn; its accel into cruise; cruise; decel into dwell; dwell
    # into the x turn; its accel into decel; decel into dwell; the final partial interval.
    which = [2, 5, 6, 8, 11, 16, 17, 18, 24]
    ref_phi, ref_qd = _full_van_loan(c, p.attitude.mat_nb, grid, which)
    phi, qd = phi[which], qd[which]
    assert_allclose(phi, ref_phi, rtol=0, atol=1e-12 * np.max(np.abs(ref_phi)))
    d = np.sqrt(np.einsum("kii->ki", ref_qd))
    norm = np.where(d > 0, d, 1.0)
    norm = norm[:, :, None] * norm[:, None, :]
    assert_allclose(qd / norm, ref_qd / norm, rtol=0, atol=1e-12)
    assert np.all(qd[:, 6:, :] == 0.0) and np.all(qd[:, :, 6:] == 0.0)
    # Runs with their own attitudes get their own transitions; the noise does not change.
    tilt = np.stack([p.attitude.mat_nb, np.eye(3)])
    phi_r, qd_r = grid.transitions(tilt, 6)
    assert_allclose(phi_r[0, 0], phi[2], rtol=0, atol=1e-15 * np.max(np.abs(phi[2])))
    assert_allclose(phi_r[1, 0], _full_van_loan(c, np.eye(3), grid, [6])[0][0], rtol=0,
                    atol=1e-12 * np.max(np.abs(phi[2])))
    assert_allclose(qd_r[0], qd[2], rtol=0, atol=0)


def test_grid_cuts_at_measurements_and_phases():
    p = make_problem()
    sched = Schedule.from_angles([0.0, np.pi, 0.2], [10.25, 10.6, 3.0], p.mechanism)
    times = np.arange(1.0, 41.0)
    grid = cov.Grid(em.constants(p), sched, times, rotation_step=0.05)
    start, end = grid.sub_start, grid.sub_start + grid.sub_length
    # Sub-steps tile [0, 40] in time order, the last position holding past the schedule's end.
    assert_allclose(start[1:], end[:-1], rtol=0, atol=1e-12)
    assert start[0] == 0.0 and end[-1] == pytest.approx(40.0, abs=1e-12)
    assert sched.total < 40.0
    assert_allclose(grid.gimbal[-1], sched.gimbal_angles[-1], rtol=0, atol=0)
    # None straddles a measurement time or a phase boundary.
    for b in list(times) + [ph.end for ph in sched.phases()]:
        assert not np.any((start < b - 1e-9) & (end > b + 1e-9))
    ends = np.concatenate([[0.0], times])
    assert np.all(start >= ends[grid.sub_interval] - 1e-12) and np.all(end <= times[grid.sub_interval] + 1e-12)
    # One sub-step per dwell piece; rotation sub-steps of at most 0.05 s with F at their midpoints.
    assert np.all(grid.sub_length[grid.sub_rotation] <= 0.05 + 1e-12)
    rot = grid.sub_rotation
    assert_allclose(grid.gimbal[rot], sched.gimbal(start[rot] + 0.5 * grid.sub_length[rot]), rtol=0, atol=1e-12)
    assert_allclose(grid.gimbal_rate[rot], sched.gimbal_rate(start[rot] + 0.5 * grid.sub_length[rot]),
                    rtol=0, atol=1e-12)
    # Dwells 0-10.25, 17.25-27.85, 34.47-37.47 s, then the hold: 11 + 11 + 4 + 3 pieces, one
    # sub-step each; the hold starts inside the interval ending at 38 s.
    assert (~rot).sum() == 29
    assert np.sum(grid.sub_interval[~rot] == 37) == 2
    with pytest.raises(ValueError, match="strictly increasing"):
        cov.Grid(em.constants(p), sched, [1.0, 1.0, 2.0])


def test_zero_prior_states_keep_zero_variance():
    """Scale factors declared absent (0 ppm) are known: their rows and columns stay exactly
    zero, and the normalised covariance reports them as 0 rather than 0/0."""
    p = make_problem(states="scale_factor", gyro_sf=0.0, accel_sf=40.0, pitch=1.0, heading=30.0, fine=60.0)
    sched = Schedule.from_angles([0.0, np.pi], [25.0, 28.0], p.mechanism)
    c = em.constants(p)
    known = ~em.estimated(em.initial_covariance(p, c))
    assert [s for s, k in zip(c.states, known) if k] == ["kg_x", "kg_y", "kg_z"]
    with np.errstate(all="raise"):
        h = cov.predict(p, sched)
        pn = h.normalized()
    assert np.all(h.covariance[:, known] == 0.0) and np.all(h.covariance[:, :, known] == 0.0)
    assert np.all(h.sigma[:, known] == 0.0) and np.all(h.sigma[-1, ~known] > 0.0)
    assert np.all(np.isfinite(pn)) and np.all(pn[:, known] == 0.0)
    assert_allclose(np.diagonal(pn[0])[~known], 1.0, rtol=1e-14, atol=0)
    # The estimated states are those of the model without the absent ones.
    ref = cov.predict(make_problem(states="basic", accel_sf=40.0, pitch=1.0, heading=30.0, fine=60.0), sched)
    assert_allclose(h.attitude_sigma[-1], ref.attitude_sigma[-1], rtol=0.2, atol=0)


def test_general_discretisation_equals_the_structured_one(monkeypatch):
    # The full Van Loan path (used by models with Gauss-Markov states) on a model that also has
    # the block structure: both must give the same transitions and the same prediction.
    from schedopt.problem import schedule_from_args
    p = make_problem(states="scale_factor", gyro_sf=30.0, accel_sf=50.0, heading=40.0, pitch=2.0)
    s = schedule_from_args(p, None, [0.0, 170.0, 20.0], [60.0, 70.0, 80.0])
    c = em.constants(p)
    times = np.arange(1.0, np.floor(s.total) + 1.0)
    g = cov.Grid(c, s, times)
    phi_a, qd_a = g.transitions(p.attitude.mat_nb)
    g._general = True
    phi_b, qd_b = g.transitions(p.attitude.mat_nb)
    assert_allclose(phi_b, phi_a, rtol=0, atol=1e-12 * np.abs(phi_a).max())
    assert_allclose(qd_b, qd_a, rtol=0, atol=1e-12 * np.abs(qd_a).max())
    one_a = g.transitions(p.attitude.mat_nb[None], interval=100)
    g._general = False
    one_b = g.transitions(p.attitude.mat_nb[None], interval=100)
    assert_allclose(one_a[0], one_b[0], rtol=0, atol=1e-12 * np.abs(one_b[0]).max())


def test_general_transitions_of_a_batch_are_those_of_each_attitude():
    # Runs with different attitudes share the sub-step grid; each run's transitions are those
    # it gets alone (the noise is that of the first attitude, as documented).
    from schedopt.problem import schedule_from_args
    from schedopt.rotation import mat_from_euler
    p = make_problem(states="scale_factor", gyro_sf=30.0, accel_sf=50.0, heading=40.0, pitch=2.0)
    s = schedule_from_args(p, None, [0.0, 170.0, 20.0], [60.0, 70.0, 80.0])
    g = cov.Grid(em.constants(p), s, np.arange(1.0, np.floor(s.total) + 1.0))
    g._general = True
    other = mat_from_euler(*np.radians([1.0, -2.0, 75.0]))
    both = np.stack([p.attitude.mat_nb, other])
    phi, qd = g.transitions(both)
    for r, m in enumerate(both):
        phi_r, qd_r = g.transitions(m)
        assert np.array_equal(phi[r], phi_r)
    assert np.array_equal(qd, g.transitions(both[0])[1])


@pytest.mark.parametrize("name", sorted(p.stem for p in PROBLEMS.glob("*.toml")))
def test_the_core_taylor_order_is_exact_at_its_longest_step(name):
    """At the longest Taylor step of the core (1/16 s), the series of order
    cov.TAYLOR_ORDER equals expm of the Van Loan matrix to rounding for the models of
    every shipped problem: every state model it supports, tilted and turning about all
    three axes at up to twice its mechanism's rate."""
    from schedopt.problem import load_problem
    from schedopt.schedule import mat_bs_from_gimbal
    p = load_problem(PROBLEMS / f"{name}.toml")
    h = 1.0 / 16.0
    assert cov.taylor_squarings(h) == 0 and cov.taylor_squarings(h * 1.01) == 1
    rng = np.random.default_rng(7)
    checked = 0
    for states in ("basic", "scale_factor", "misalignment"):
        try:
            c = em.constants(p, states)
            em.system_matrix(c, np.eye(3), (0.0, 0.0, 0.0))
        except ValueError:
            continue  # a state model this problem's sensors do not support
        for _ in range(4):
            c_ns = p.attitude.mat_nb @ mat_bs_from_gimbal(rng.uniform(-np.pi, np.pi, 3))
            w = rng.uniform(-2.0, 2.0, 3) * p.mechanism.max_rate
            f, q = em.system_matrix(c, c_ns, tuple(w)), em.noise_matrix(c, c_ns)
            phi_x, qd_x = em.discretize_exact(f, q, h)
            phi, qd = em.discretize(f, q, h, order=cov.TAYLOR_ORDER, squarings=0)
            assert_allclose(phi, phi_x, rtol=0, atol=2e-15 * np.max(np.abs(phi_x)))
            assert_allclose(qd, qd_x, rtol=0, atol=2e-15 * np.max(np.abs(qd_x)))
            checked += 1
    assert checked >= 4


def test_gauss_markov_general_path_takes_the_triangular_series(monkeypatch):
    """The general path of a Gauss-Markov model runs the block series
    (errormodel.discretize_triangular); its prediction equals that of the whole series
    to rounding."""
    from schedopt.problem import load_problem, reference_schedule
    p = load_problem(PROBLEMS / "mems_north_finder.toml")
    s = reference_schedule(p)
    taken = []
    real = em.discretize_triangular

    def counted(*a, **k):
        taken.append(True)
        return real(*a, **k)
    monkeypatch.setattr(em, "discretize_triangular", counted)
    blocks = cov.predict(p, s, final_only=True)
    assert taken
    monkeypatch.setattr(em, "triangular", lambda *a: False)
    whole = cov.predict(p, s, final_only=True)
    # Entry by entry against its own scale (the states span many units and decades).
    scale = np.sqrt(np.outer(np.diag(whole.final), np.diag(whole.final)))
    keep = scale > 0
    assert_allclose(blocks.final[keep] / scale[keep], whole.final[keep] / scale[keep], rtol=0, atol=1e-12)
    assert_allclose(blocks.attitude_sigma[-1], whole.attitude_sigma[-1], rtol=1e-12)
