"""The 30-state "misalignment" error model: F against the equivalent errors, NumPy vs
CasADi, observability ranks, and the simulator's closed-loop feedback."""

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import FULL, make_problem
from schedopt import equivalent, units
from schedopt import errormodel as em
from schedopt import observability as ob
from schedopt._xp import casadi_namespace, mat_bs
from schedopt.figures import _colour, _label
from schedopt.metrics import state_unit
from schedopt.problem import ProblemError
from schedopt.schedule import Schedule
from schedopt.sim import simulate
from schedopt.spec import STATE_MODELS, SpecError

ARCSEC = units.ARCSEC


def _with_misalignment(p, arcsec):
    g = p.imu.gyro.replace(misalignment=np.full(6, arcsec * ARCSEC))
    a = p.imu.accel.replace(misalignment=np.full(6, arcsec * ARCSEC))
    return p.replace(imu=p.imu.replace(gyro=g, accel=a))


def _matrix(pair, value=1.0):
    m = np.zeros((3, 3))
    m[pair] = value
    return m


def test_state_names_slices_units_and_prior():
    p = _with_misalignment(make_problem(states="misalignment", gyro_sf=5.0), 20.0)
    c = em.constants(p)
    assert "misalignment" in STATE_MODELS
    assert c.n_states == 30 and c.extended and c.misalignment
    assert c.states[em.IDX_MG] == ("mg_xy", "mg_xz", "mg_yx", "mg_yz", "mg_zx", "mg_zy")
    assert c.states[em.IDX_MA] == ("ma_xy", "ma_xz", "ma_yx", "ma_yz", "ma_zx", "ma_zy")
    assert c.states[:18] == em.constants(p, "scale_factor").states
    assert state_unit("mg_zy") == (ARCSEC, "arcsec") and state_unit("ma_xz") == (ARCSEC, "arcsec")
    assert _label("mg_xy") == "$m_{gxy}$" and _colour("ma_zx") != _colour("mg_zx")
    sd = np.sqrt(np.diag(em.initial_covariance(p, c)))
    assert_allclose(sd[18:], 20.0 * ARCSEC, rtol=1e-12, atol=0)
    # No declared misalignment: known to be zero, so not estimated (zero prior).
    q = make_problem(states="misalignment")
    assert np.all(np.diag(em.initial_covariance(q))[18:] == 0)
    assert not np.any(em.estimated(em.initial_covariance(q))[18:])
    with pytest.raises(SpecError, match="misalignment"):
        em.constants(p, "misalignments")


def test_problem_file_accepts_the_model_and_lists_it_when_rejecting():
    assert make_problem(states="misalignment").alignment.states == "misalignment"
    with pytest.raises(ProblemError, match="filter.states.*misalignment"):
        make_problem(states="full")


def test_misalignment_columns_are_the_derivative_of_the_equivalent_errors():
    """Finite differences of schedopt.equivalent (an independent implementation of
    C_s^n (dK + dM) w_is^s) w.r.t. each misalignment element equal minus the phi rows
    and plus the dV rows of F, on dwells and inside rotations."""
    p = make_problem(states="misalignment", pitch=2.0, roll=1.0, heading=30.0, lat=40.0)
    c = em.constants(p)
    sched = Schedule.from_angles([0.0, np.pi], [10.0, 10.0], p.mechanism)
    t = np.array([3.0, 10.5, 12.0, 14.0, 25.0])
    assert np.any(np.abs(sched.rate_bs_s(t)) > 0.1)
    mat_nb = p.attitude.mat_nb
    f = em.system_matrix(c, mat_nb @ sched.mat_bs(t), sched.rate_bs_s(t).T)
    zero = np.zeros(3)
    h = 1e-6
    for k, pair in enumerate(em.MISALIGNMENT_PAIRS):
        up, dn = _matrix(pair, h), _matrix(pair, -h)
        dw = (equivalent.equivalent_gyro_drift(sched, mat_nb, p.site.rate_n, t, zero, zero, up)
              - equivalent.equivalent_gyro_drift(sched, mat_nb, p.site.rate_n, t, zero, zero, dn)) / (2 * h)
        df = (equivalent.equivalent_accel_bias(sched, mat_nb, p.site.gravity_n, t, zero, zero, up)
              - equivalent.equivalent_accel_bias(sched, mat_nb, p.site.gravity_n, t, zero, zero, dn)) / (2 * h)
        col_g, col_a = em.IDX_MG.start + k, em.IDX_MA.start + k
        assert_allclose(-f[:, 3:6, col_g], dw, rtol=1e-9, atol=1e-9 * np.max(np.abs(dw)))
        assert_allclose(f[:, 0:3, col_a], df, rtol=1e-9, atol=1e-9 * np.max(np.abs(df)))
        # Gyro misalignment drives only phi, accelerometer misalignment only dV.
        assert np.all(f[:, 0:3, col_g] == 0) and np.all(f[:, 3:6, col_a] == 0)
    # The misalignment rows are random constants.
    assert np.all(f[:, 18:, :] == 0)
    # The first 18 x 18 block is the scale-factor model.
    f18 = em.system_matrix(em.constants(p, "scale_factor"), mat_nb @ sched.mat_bs(t), sched.rate_bs_s(t).T)
    assert_allclose(f[:, :18, :18], f18, rtol=0, atol=0)


def test_numpy_and_casadi_agree():
    p = make_problem(states="misalignment", pitch=3.0, roll=-2.0, heading=75.0)
    c = em.constants(p)
    xp = casadi_namespace()
    sym_c = ca.SX.sym("c", 3, 3)
    sym_w = ca.SX.sym("w", 3)
    fn = ca.Function("f", [sym_c, sym_w], [em.system_matrix(c, sym_c, [sym_w[0], sym_w[1], sym_w[2]], xp=xp)])
    rng = np.random.default_rng(11)
    for _ in range(3):
        c_ns = p.attitude.mat_nb @ mat_bs(rng.uniform(-np.pi, np.pi, 3))
        w = rng.normal(size=3) * 0.5
        f_np = em.system_matrix(c, c_ns, w)
        f_ca = np.array(fn(c_ns, w))
        assert_allclose(f_ca, f_np, rtol=1e-9, atol=1e-9 * np.max(np.abs(f_np)))
        assert np.max(np.abs(f_np[0:6, 18:30])) > 0


def test_rotation_about_z_raises_the_rank_and_leaves_the_predicted_null_space():
    """Measured ranks of 30 on a tilted base: 9 at one position (every sensor error is a
    constant equivalent drift and bias), 24 after rotations about z, whether 0/180 or
    0/90/180/270 deg. Rotations about z cannot separate what the z axis sees the same
    way in every position: nabla_x with g ma_xz, nabla_y with g ma_yz, nabla_z with
    g ka_z (checked below as exact null vectors), plus the common horizontal
    accelerometer scale factor and the antisymmetric gyro and accelerometer
    misalignments (constant in n, absorbed by the tilt / heading errors)."""
    p = _with_misalignment(make_problem(states="misalignment", gyro_sf=10.0, accel_sf=10.0,
                                        pitch=2.0, roll=-3.0, heading=33.0), 10.0)
    ranks = {}
    for angles, dwells in (([0.0], [240.0]), ([0.0, 180.0], [116.5, 116.5]),
                           ([0.0, 90.0, 180.0, 270.0], [56.0] * 4)):
        sched = Schedule.from_angles(np.radians(angles), dwells, p.mechanism)
        r = ob.analyze(p, sched, covariance=False)
        assert r.n_states == 30
        assert r.fisher.gramian_rank == r.rank
        ranks[len(angles)] = r.rank
    assert ranks == {1: 9, 2: 24, 4: 24}
    sched = Schedule.from_angles(np.radians([0.0, 90.0, 180.0, 270.0]), [56.0] * 4, p.mechanism)
    tom, _, scale = ob.observability_matrices(p, sched)
    f_z = (p.attitude.mat_nb.T @ (-p.site.gravity_n))[2]
    idx = {s: i for i, s in enumerate(em.constants(p).states)}

    def residual(entries):
        x = np.zeros(30)
        for k, v in entries.items():
            x[idx[k]] = v
        y = x / scale
        return np.linalg.norm(tom @ y) / (np.linalg.norm(tom, 2) * np.linalg.norm(y))

    assert residual({"ma_xz": 1.0, "nabla_x": -f_z}) < 1e-12
    assert residual({"ma_yz": 1.0, "nabla_y": -f_z}) < 1e-12
    assert residual({"ka_z": 1.0, "nabla_z": -f_z}) < 1e-12
    # Controls: a misalignment alone, or a rotation-excited one, is seen.
    assert residual({"ma_xz": 1.0}) > 1e-6
    assert residual({"mg_xz": 1.0}) > 1e-6


def _sim_problem(states):
    p = make_problem(fine=60.0, vel_noise=1e-4, vrw=2.0, states=states, gyro_sf=30.0, accel_sf=50.0)
    p = p.replace(alignment=p.alignment.replace(initial_heading_sigma=0.1 * units.DEG))
    return _with_misalignment(p, 20.0)


def test_simulator_feeds_back_misalignment_consistently_and_beats_the_scale_factor_filter():
    """Truth: 20 arcsec gyro and accelerometer misalignment (1-sigma, every element),
    30/50 ppm scale factors, 0/180/90 deg schedule, 60 s fine alignment, 80 runs.
    Measured: matched 30-state filter NEES mean 30.3 in [28.3, 31.7], level RMS
    12.7 / 13.8 arcsec (predicted 14.1 / 14.1); the 18-state filter, blind to the
    misalignment, leaves 20.5 / 19.0 arcsec."""
    runs = 400 if FULL else 80
    sched = None
    out = {}
    for states in ("misalignment", "scale_factor"):
        p = _sim_problem(states)
        sched = sched or Schedule.from_angles(np.radians([0.0, 180.0, 90.0]), [15.0, 15.0, 15.0], p.mechanism)
        out[states] = simulate(p, sched, runs=runs, seed=6, initial="sampled")
    m = out["misalignment"]
    assert m.nees["dof"] == 30 and len(m.states) == 30
    assert m.nees["lower"] <= m.nees["mean"] <= m.nees["upper"]
    rms = {k: np.sqrt(np.mean(r.errors[:, :2] ** 2, axis=0)) for k, r in out.items()}
    assert_allclose(rms["misalignment"], m.predicted_sigma[:2], rtol=3.0 / np.sqrt(2 * runs), atol=0)
    assert np.all(rms["misalignment"] < 0.8 * rms["scale_factor"])
    # Truth and estimates are reported per element, in the state order.
    assert m.truth["gyro_misalignment"].shape == (runs, 6) == m.estimates["accel_misalignment"].shape
    assert np.std(m.truth["accel_misalignment"]) == pytest.approx(20.0 * ARCSEC, rel=0.2)
