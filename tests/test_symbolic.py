import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import expm

from schedopt import covariance, equivalent as eq, errormodel as em, quasistatic as qs, symbolic as sy, units
from schedopt._xp import NP, casadi_namespace
from schedopt.problem import load_problem, reference_schedule
from schedopt.rotation import mat_from_euler
from schedopt.schedule import Schedule
from schedopt.spec import Mechanism

from conftest import PROBLEMS, make_problem

REAL = Mechanism(axes=("z", "x"), max_rate=20 * units.DPS, max_accel=15 * units.DPS2)
IDEAL = REAL.replace(ideal=True)


def _function(axes, mech, outputs, eps=sy.SMOOTH_ABS_EPS, max_change=4 * np.pi, cruise_substeps=sy.CRUISE_SUBSTEPS):
    """CasADi Function (angles, dwells) -> outputs(ss) for a symbolic schedule."""
    n = len(axes)
    a = ca.SX.sym("a", n)
    t = ca.SX.sym("t", n)
    ss = sy.SymbolicSchedule([a[i] for i in range(n)], [t[i] for i in range(n)], axes, mech,
                             max_change=max_change, eps=eps, cruise_substeps=cruise_substeps)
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


@pytest.mark.parametrize("sweep", [0.05, 1.0, np.pi, 4 * np.pi])
def test_gauss_nodes_integrate_linear_and_quadratic_phases(sweep):
    n = sy.gauss_nodes_for_sweep(sweep)
    x, w = np.polynomial.legendre.leggauss(n)
    for c in (0.0, 0.7, 2.0):
        # int_{-1}^{1} cos(c + S (u + 1) / 2) du in closed form
        exact = 2.0 / sweep * (np.sin(c + sweep) - np.sin(c))
        assert_allclose(w @ np.cos(c + 0.5 * sweep * (x + 1.0)), exact, rtol=0, atol=1e-13)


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


def test_symbolic_drift_vector_is_the_core_generalised_drift_vector():
    # One expression (schedopt.equivalent.generalised_drift_rate) integrated twice: by
    # the CasADi schedule's nodes and by the analysis core's quadrature.
    p = make_problem(gyro_sf=50.0, accel_sf=100.0, pitch=4.0, roll=-3.0, heading=20.0, positions=3)
    axes = ["z", "z", "z"]
    f = _function(axes, p.mechanism, lambda ss: [sy.drift_vector(ss, p), sy.drift_objective_terms(ss, p)["r2"],
                                                 sy.drift_objective_terms(ss, p)["r2_general"]], eps=1e-12)
    ang, dw = [0.0, 2.0, 4.3], [60.0, 80.0, 70.0]
    s = Schedule.from_angles(ang, dw, p.mechanism, axes)
    v, r2, rg2 = f(ang, dw)
    ref = eq.generalised_drift_vector(p, s)
    assert_allclose(v.ravel(), ref, rtol=1e-10, atol=1e-9 * np.abs(ref).max())
    m = eq.drift_integral_matrix(s, p.attitude.mat_nb)
    assert_allclose(r2.item(), eq.horizontal_drift_residual(m, s.total) ** 2, rtol=1e-10)
    assert_allclose(np.sqrt(rg2.item()), eq.generalised_drift_residual(p, s), rtol=1e-10)
    assert rg2.item() > r2.item()  # the scale factors add drift during the rotations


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


def test_quasi_static_information_on_symbols_is_the_core_model():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    mech = p.mechanism
    f = _function(["z", "z", "z"], mech, lambda ss: [sy.observability_criterion(sy.quasi_static_information(ss, p)),
                                                     sy.quasi_static_information(ss, p)], eps=1e-12)
    ang, dw = [0.0, 2.5, -1.0], [70.0, 80.0, 60.0]
    s = Schedule.from_angles(ang, dw, mech)
    crit, info = f(ang, dw)
    ref = qs.information(p, s)
    assert_allclose(info, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    assert_allclose(crit.item(), qs.criterion(ref), rtol=1e-10)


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


def _step(p, t):
    """Reference map: P -> H + A (P^-1 + G)^-1 A^T through explicit inverses."""
    a, g, h = t
    return h + a @ np.linalg.inv(np.linalg.inv(p) + g) @ a.T


def test_composed_maps_equal_the_maps_in_sequence():
    rng = np.random.default_rng(4)
    n = 8
    maps = []
    for _ in range(3):
        a = np.eye(n) + 0.3 * rng.standard_normal((n, n))
        g = rng.standard_normal((n, n))
        h = rng.standard_normal((n, n))
        maps.append((a, g @ g.T, h @ h.T))
    p0 = rng.standard_normal((n, n))
    p0 = p0 @ p0.T + np.eye(n)
    seq = p0
    comp = maps[0]
    for t in maps:
        seq = _step(seq, t)
    for t in maps[1:]:
        comp = sy.compose(comp, t)
    assert_allclose(sy.apply(comp, p0), seq, rtol=1e-10, atol=1e-10 * np.abs(seq).max())


def test_dwell_table_is_exact_at_whole_steps_and_c1_between():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    model = sy.RiccatiModel(p)
    tab = model.table
    step = model._dwell_step()
    t = step
    for m in range(1, 6):
        assert_allclose(tab.evaluate(float(m)), tab._pack(t), rtol=1e-12, atol=1e-12 * np.abs(tab.values).max())
        t = sy.compose(t, step)
    fn = tab.function()
    # continuous value and slope across a whole step (cubic Hermite through the maps)
    eps = 1e-7
    v = [np.concatenate([np.array(o).ravel() for o in fn(u)]) for u in (10 - eps, 10 + eps, 10 - 2 * eps,
                                                                         10 + 2 * eps)]
    scale = np.abs(v[0]).max()
    assert_allclose(v[0], v[1], rtol=0, atol=1e-6 * scale)
    slope_left, slope_right = (v[0] - v[2]) / eps, (v[3] - v[1]) / eps
    assert_allclose(slope_left, slope_right, rtol=0, atol=1e-4 * np.abs(slope_left).max())


def _riccati_sigma(problem, axes, mech, cruise_substeps=sy.CRUISE_SUBSTEPS):
    """CasADi Function (angles, dwells) -> final (pitch, roll, heading) sigma [rad] of the model."""
    n = len(axes)
    a = ca.SX.sym("a", n)
    t = ca.SX.sym("t", n)
    ss = sy.SymbolicSchedule([a[i] for i in range(n)], [t[i] for i in range(n)], axes, mech,
                             max_change=problem.family.angle_max - problem.family.angle_min, eps=1e-12,
                             cruise_substeps=cruise_substeps)
    model = sy.RiccatiModel(problem)
    p0, segs, c_last = sy.riccati_segments(ss, problem, model)
    flat = [p0, c_last]
    for seg in segs:
        flat += list(seg[1:5] if seg[0] == "substep" else seg[1:])
    seg_fn = ca.Function("segments", [a, t], flat)
    am, tm = ca.MX.sym("a", n), ca.MX.sym("t", n)
    vals = seg_fn(am, tm)
    i = 2
    segs_mx = []
    for seg in segs:
        k = 4 if seg[0] == "substep" else len(seg) - 1
        segs_mx.append((seg[0],) + tuple(vals[i:i + k]) + ((seg[5],) if seg[0] == "substep" else ()))
        i += k
    pf = sy.riccati_from_segments(model, vals[0], segs_mx)
    var = sy.attitude_variance(pf, model, problem.attitude.mat_nb)
    drift = sy.drift_criterion(pf, model, vals[1]) if model.use_gyro else ca.MX(0)
    fn = ca.Function("sigma", [am, tm], [ca.sqrt(ca.vertcat(*var)), drift])
    return lambda ang, dw: [np.array(v).ravel() for v in fn(ang, dw)]


@pytest.mark.parametrize("name", ["paper_two_position", "three_position_dual_axis", "tactical_fog"])
def test_riccati_model_on_the_measurement_grid_is_the_discrete_filter(name):
    # Ideal rotations and dwells of whole measurement intervals: every dwell is u = f tau
    # whole filter steps (exact table entries) and the orientation jumps between two
    # updates, so the designer's model *is* the filter of schedopt.covariance.
    p = load_problem(PROBLEMS / f"{name}.toml")
    mech = p.mechanism.replace(ideal=True)
    s = reference_schedule(p)
    n = s.n_positions
    dw = np.full(n, np.floor(p.alignment.fine_time / n))
    dw[-1] = p.alignment.fine_time - dw[:-1].sum()
    sch = Schedule.from_angles(s.angles, dw, mech, s.axes)
    f = _riccati_sigma(p, list(s.axes), mech)
    sig, _ = f(sch.angles, sch.dwells)
    truth = covariance.predict(p, sch).attitude_sigma[-1]
    assert_allclose(sig, truth, rtol=1e-7)


@pytest.mark.parametrize("name", ["paper_two_position", "three_position_dual_axis", "mems_north_finder"])
def test_riccati_model_sx_and_mx_forms_agree(name):
    # Two forms of one model: the designer's MX graph of matrix operations (a QR solve
    # in every dwell) and the scalar SX code an SX caller gets (sy.riccati).
    from schedopt.design.nlp import riccati_graph

    p = load_problem(PROBLEMS / f"{name}.toml")
    s = reference_schedule(p)
    n = s.n_positions
    t = p.alignment.fine_time
    x = ca.SX.sym("x", 2 * n)
    ss = sy.SymbolicSchedule([x[i] for i in range(n)], [t * x[n + i] for i in range(n)], s.axes, p.mechanism,
                             max_change=p.family.angle_max - p.family.angle_min)
    model = sy.RiccatiModel(p)
    p_sx, _, _ = sy.riccati(ss, p, model=model)
    xv = ca.MX.sym("x", 2 * n)
    p_mx, _ = riccati_graph(x, ss, p, model, xv)
    assert isinstance(p_sx, ca.SX) and isinstance(p_mx, ca.MX)
    x0 = np.concatenate([s.angles, np.full(n, (t - s.rotation_time) / (n * t))])
    v_sx = np.array(ca.Function("sx", [x], [p_sx])(x0))
    v_mx = np.array(ca.Function("mx", [xv], [p_mx])(x0))
    assert np.all(np.isfinite(v_sx))
    assert_allclose(v_mx, v_sx, rtol=1e-9, atol=1e-12 * np.abs(v_sx).max())


@pytest.mark.parametrize("name", ["paper_two_position", "three_position_single_axis", "tactical_fog"])
def test_riccati_model_agrees_with_the_analysis_core(name):
    p = load_problem(PROBLEMS / f"{name}.toml")
    s = reference_schedule(p)
    s0 = Schedule.from_angles(s.angles, np.zeros(s.n_positions), p.mechanism, s.axes)
    sch = Schedule.from_angles(s.angles, np.full(s.n_positions, (p.alignment.fine_time - s0.rotation_time)
                                                 / s.n_positions), p.mechanism, s.axes)
    truth = covariance.predict(p, sch).attitude_sigma[-1]
    # Rotations carry their measurements in f h lumps at the ends of their sub-steps
    # (the filter has one per 1/f): the model converges to the filter as the cruise is
    # cut finer, 0.1 % class with the default two pieces.
    errs = []
    for cs in (1, 2, 4):
        sig, _ = _riccati_sigma(p, list(s.axes), p.mechanism, cs)(sch.angles, sch.dwells)
        errs.append(abs(sig[2] / truth[2] - 1))
    assert errs[1] <= 2e-3
    assert errs[2] < errs[0]


def test_riccati_drift_criterion_is_the_filters():
    p = load_problem(PROBLEMS / "three_position_dual_axis.toml")
    mech = p.mechanism.replace(ideal=True)
    ang = np.radians([0.0, 90.0, 180.0, 0.0])
    axes = ["z", "x", "z", "x"]
    sch = Schedule.from_angles(ang, [60.0, 60.0, 60.0, 60.0], mech, axes)
    _, crit = _riccati_sigma(p, axes, mech)(sch.angles, sch.dwells)
    hist = covariance.predict(p, sch)
    d0 = np.sqrt(np.diag(em.initial_covariance(p))[6:9])
    cov = hist.final[6:9, 6:9] / np.outer(d0, d0)
    assert_allclose(crit.item(), np.linalg.slogdet(cov)[1] / 3, rtol=1e-7)


def test_navigation_frame_coordinates_are_consistent():
    # M(C) maps the error states to the model's sensor coordinates; the coupling of a
    # dwell at C_ref seen from orientation C, the change between two dwells and the
    # inverse map all follow from B(C) and M(C) (scale-factor and misalignment states
    # included).
    p = make_problem(gyro_sf=50.0, accel_sf=80.0, states="misalignment", pitch=3.0, roll=-2.0, heading=40.0)
    p = p.replace(imu=p.imu.replace(gyro=p.imu.gyro.replace(misalignment=np.full(6, 1e-4)),
                                    accel=p.imu.accel.replace(misalignment=np.full(6, 2e-4))))
    model = sy.RiccatiModel(p)
    c = model.constants
    src = model.source
    c1 = p.attitude.mat_nb @ mat_from_euler(0.3, 0.1, 0.7)
    c2 = p.attitude.mat_nb @ mat_from_euler(-0.2, 0.4, 2.0)
    rate = np.array([0.1, -0.3, 0.5])
    m1, m2 = model.sensor_transform(c1), model.sensor_transform(c2)
    b_true = em.system_matrix(c, c2, rate)[:6][:, src]
    # coupling: B(C2, rate) x = B'(C2; C1) M(C1) x
    assert_allclose(model.coupling(c2, rate, c1, NP) @ m1, b_true, rtol=1e-12, atol=1e-14)
    # at rest in its own dwell the coupling is the orientation-independent B0
    b0 = model.coupling(c1, np.zeros(3), c1, NP)
    assert_allclose(b0 @ m1, em.system_matrix(c, c1)[:6][:, src], rtol=1e-12, atol=1e-14)
    # (rounding of the g-sized specific force in the scale-factor columns: 1e-14)
    assert_allclose(b0, model.coupling(c2, np.zeros(3), c2, NP), rtol=0, atol=1e-13)
    # change of coordinates between dwells
    assert_allclose(model.transform(c1, c2, NP) @ m1, m2, rtol=1e-12, atol=1e-14)
    # eps from the model coordinates
    jac = model.drift_jacobian(c1, NP) @ np.diag(1.0 / model.scale)
    full = np.zeros((len(src), c.n_states - 6))
    full[np.arange(len(src)), src - 6] = 1.0
    assert_allclose(jac[:, 6:] @ m1, full[:3], rtol=1e-12, atol=1e-14)


def test_zero_prior_states_leave_the_model_exactly():
    base = make_problem(gyro_bias=0.005, states="scale_factor", gyro_sf=30.0)
    zero = base.replace(imu=base.imu.replace(gyro=base.imu.gyro.replace(bias=[0.005 * units.DPH, 0.005 * units.DPH,
                                                                             0.0])))
    m = sy.RiccatiModel(zero)
    # eps_z stays as the coordinate of z_g (kg_z is estimated), with zero prior variance
    assert 8 in m.source and m.use_gyro
    assert_allclose(m._p0_sensor[list(m.source).index(8), list(m.source).index(8)], 0.0, atol=0)
    none = make_problem(states="basic")
    none = none.replace(imu=none.imu.replace(accel=none.imu.accel.replace(bias=[0.0, 0.0, 0.0])))
    m2 = sy.RiccatiModel(none)
    assert not m2.use_accel and m2.n == 9
    mech = none.mechanism.replace(ideal=True)
    sch = Schedule.from_angles([0.0, np.pi], [120.0, 120.0], mech)
    sig, _ = _riccati_sigma(none, ["z", "z"], mech)(sch.angles, sch.dwells)
    assert_allclose(sig, covariance.predict(none, sch).attitude_sigma[-1], rtol=1e-7)


def test_attitude_variance_of_the_prior():
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    model = sy.RiccatiModel(p)
    var = sy.attitude_variance(ca.DM(model.initial(p.attitude.mat_nb, NP)), model, p.attitude.mat_nb)
    jac = em.euler_error_jacobian(p.attitude.mat_nb)
    ref = jac @ em.initial_covariance(p)[3:6, 3:6] @ jac.T
    assert_allclose([float(v) for v in var], np.diag(ref), rtol=1e-12)
    assert casadi_namespace().name == "casadi"


def test_static_heading_variance_is_the_filter_of_one_position():
    for name in ("paper_two_position", "tactical_fog"):
        p = load_problem(PROBLEMS / f"{name}.toml")
        model = sy.RiccatiModel(p)
        s = Schedule.from_angles([0.4], [p.alignment.fine_time], p.mechanism)
        c = p.attitude.mat_nb @ s.mat_bs(0.0)
        steps = round(p.alignment.fine_time * p.alignment.measurement_rate)
        assert_allclose(model.static_heading_variance(c, steps), covariance.predict(p, s).attitude_sigma[-1][2] ** 2,
                        rtol=1e-8)


def test_dwell_table_in_strides_for_long_alignments(monkeypatch):
    # Entries every s steps: exact at multiples of s, interpolated between.
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    full = sy.RiccatiModel(p).table
    monkeypatch.setattr(sy, "TABLE_MAX", 60)
    model = sy.RiccatiModel(p.replace(alignment=p.alignment.replace(fine_time=239.0)))
    tab = model.table
    assert tab.stride == 5 and tab.count * tab.stride >= 239
    for m in (3, 17, 40):
        assert_allclose(tab.evaluate(float(m)), full.values[5 * m], rtol=1e-10, atol=1e-10 * np.abs(full.values).max())
    s = Schedule.from_angles([0.0], [175.0], p.mechanism)
    assert_allclose(model.static_heading_variance(p.attitude.mat_nb, 175),
                    covariance.predict(p, s).attitude_sigma[-1][2] ** 2, rtol=1e-8)


def test_the_designers_update_is_the_kernels_information_form():
    # The sub-step update (the information of f h measurements) is schedopt.kalman.update on
    # symbols; numerically it equals (P^-1 + w H^T R^-1 H)^-1, and w whole updates in a row.
    from schedopt import kalman
    rng = np.random.default_rng(8)
    n = 12
    a = rng.normal(size=(n, n))
    p = a @ a.T + n * np.eye(n)
    r = np.diag(rng.uniform(0.5, 2.0, 3))
    q = ca.SX.sym("q", n, n)
    w = ca.SX.sym("w")
    fn = ca.Function("update", [q, w], [sy._update(q, w, r)])
    h = np.hstack([np.eye(3), np.zeros((3, n - 3))])
    for weight in (0.0, 0.37, 1.0, 3.0):
        want = np.linalg.inv(np.linalg.inv(p) + weight * h.T @ np.linalg.inv(r) @ h)
        assert_allclose(np.array(fn(p, weight)), want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    three = p
    for _ in range(3):
        three = kalman.update(three, h, r)
    assert_allclose(np.array(fn(p, 3.0)), three, rtol=1e-10, atol=1e-12 * np.abs(three).max())


def test_warm_rotations_builds_what_a_symbolic_schedule_uses():
    # A sequence warmed here builds nothing new when its schedule is built (the
    # designer's child process then finds every rotation Function cached).
    mech = Mechanism(axes=("z", "y"), max_rate=13 * units.DPS, max_accel=7 * units.DPS2)
    axes = ("z", "y", "z")
    sy.warm_rotations(axes, mech, 3 * np.pi)
    before = sy._rotation_function.cache_info()
    a = ca.SX.sym("a", 3)
    sy.SymbolicSchedule([a[0], a[1], a[2]], [1.0, 2.0, 3.0], axes, mech, max_change=3 * np.pi)
    after = sy._rotation_function.cache_info()
    assert after.misses == before.misses
    assert after.hits == before.hits + 2 * (len(axes) - 1)
    # An ideal mechanism has no rotations to build.
    sy.warm_rotations(axes, mech.replace(ideal=True), 3 * np.pi)
    assert sy._rotation_function.cache_info().misses == after.misses
