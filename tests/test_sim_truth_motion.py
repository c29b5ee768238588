"""Truth generator with a moving base: angular sway and linear vibration (schedopt.sim.truth)."""

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal, assert_array_less
from scipy.integrate import quad

from conftest import make_problem
from schedopt import rotation
from schedopt.problem import reference_schedule
from schedopt.schedule import Schedule
from schedopt.spec import Oscillation, Site
from schedopt.sim import strapdown, truth


@dataclass(frozen=True, eq=False)
class _NoEarthRate(Site):
    """A site on a non-rotating Earth (isolates the sway in the gyro output)."""

    @property
    def rate_n(self):
        return np.zeros(3)


def _moving(problem, sway=None, vibration=None):
    return problem.replace(truth=problem.world.replace(sway=sway, vibration=vibration))


def _short(problem, coarse=2.0):
    return problem.replace(alignment=problem.alignment.replace(coarse_time=coarse))


def _flip(problem, dwells=(2.0, 2.0)):
    return Schedule.from_angles(np.radians([0.0, 180.0]), list(dwells), problem.mechanism)


def _oscillation(osc, t):
    """Displacement and velocity of an oscillation at times t (K,), each (K, 3), from its
    definition ``A sin(2 pi t / T + p)``."""
    phi = 2.0 * np.pi * np.asarray(t)[:, None] / osc.period + osc.phase
    return osc.amplitude * np.sin(phi), osc.amplitude * 2.0 * np.pi / osc.period * np.cos(phi)


_SWAY = Oscillation(amplitude=np.radians([2.0, 1.5, 1.0]), period=[3.0, 2.0, 5.0], phase=[0.5, -1.0, 2.0])


def test_zero_amplitude_is_the_static_base_bit_for_bit(paper_problem):
    sched = reference_schedule(paper_problem)
    static = truth.ideal_increments(paper_problem, sched)
    still = Oscillation(amplitude=np.zeros(3), period=[0.02, 1.0, 3.0], phase=[1.0, 2.0, 3.0])
    for p in (_moving(paper_problem, sway=still, vibration=still), _moving(paper_problem)):
        got = truth.ideal_increments(p, sched)
        for name in ("dtheta", "dvel", "mat_ns_fine", "mat_bs_fine", "mat_nb_fine", "velocity_fine"):
            assert_array_equal(getattr(got, name), getattr(static, name), err_msg=name)
    # On a static base the new fields are the problem's attitude and a zero velocity.
    assert_array_equal(static.mat_nb_fine, np.broadcast_to(paper_problem.attitude.mat_nb, (24001, 3, 3)))
    assert_array_equal(static.velocity_fine, np.zeros((24001, 3)))
    assert truth.quadrature_rule(paper_problem) == (1, 4)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("period", [0.02, 3.0])
def test_sway_about_one_axis_without_earth_rate_sums_to_its_angle_change(axis, period):
    base = _short(make_problem(pitch=2.0, roll=-1.0, heading=30.0, rate=90.0, accel=180.0), coarse=1.0)
    base = base.replace(site=_NoEarthRate(latitude=base.site.latitude))
    amp = np.zeros(3)
    amp[axis] = np.radians(3.0)
    sway = Oscillation(amplitude=amp, period=np.full(3, period), phase=np.full(3, 0.4))
    p = _moving(base, sway=sway)
    sched = _flip(p)
    ideal = truth.ideal_increments(p, sched)
    tl = ideal.timeline
    t = tl.times()
    # The definition, with the phase from the exact fmod (2 pi t / T itself rounds by 1e-15 rad here).
    theta = amp * np.sin(2.0 * np.pi * np.fmod(t[:, None], period) / period + 0.4)
    # Coarse period and first dwell: s = b, and about one axis w_nb^b = dtheta/dt exactly.
    n_rest = tl.n_coarse + 200
    turned = np.concatenate([np.zeros((1, 3)), np.cumsum(ideal.dtheta[:n_rest], axis=0)])
    # Rounding: ~1e-16 rad per 20 ms-period sample (nodes of up to 0.03 rad), ~5e-15 over
    # these 300; a rule short of exact would miss by orders more (one 4-point rule per
    # sample: 1e-2).
    assert_allclose(turned, theta[:n_rest + 1] - theta[0], rtol=0, atol=1e-14)
    # Second dwell (180 deg about z): the same angle change seen from the turned IMU.
    k0 = tl.n_coarse + tl.n_fine - 200
    c_sb = sched.mat_bs(tl.fine_time).T
    assert_allclose(ideal.dtheta[k0:].sum(0), c_sb @ (theta[-1] - theta[k0]), rtol=0, atol=1e-14)
    assert np.ptp(ideal.dtheta[:tl.n_coarse, axis]) > 1e-3          # the coarse samples differ now


def test_multi_axis_sway_differs_from_the_exact_rotation_vectors_by_its_coning():
    p = _moving(_short(make_problem(pitch=0.3, roll=-0.2, heading=40.0)), sway=_SWAY)
    sched = _flip(p, dwells=(5.0, 5.0))
    resid = {}
    for fs in (100.0, 200.0):
        ideal = truth.ideal_increments(p, sched, fs)
        tl = ideal.timeline
        rv = truth.rotation_vector_increments(p, sched, tl.fine_times(), start=tl.coarse_time)
        fine = ideal.dtheta[tl.n_coarse:]
        coning = rv - fine
        # Two-sample estimate of the coning, valid where the rate is smooth over both samples:
        # leave out the samples next to a phase bound (the gimbal acceleration jumps there).
        estimate = np.cross(ideal.dtheta[tl.n_coarse - 1:-1], fine) / 12.0
        smooth = np.ones(tl.n_fine, bool)
        for b in truth._breakpoints(sched) * fs:
            smooth[max(0, int(np.floor(b - 1e-6)) - 1):int(np.ceil(b + 1e-6)) + 1] = False
        assert 0.2 * tl.n_fine < smooth.sum() < tl.n_fine
        size = np.abs(coning[smooth]).max()
        resid[fs] = np.abs(coning - estimate)[smooth].max()
        if fs == 100.0:
            assert 1e-9 < size < 2e-8                                    # the coning is resolved
        # The estimate leaves O(dt^4): a few per cent of the coning at 100 Hz.
        assert resid[fs] < 0.03 * size
    assert resid[100.0] / resid[200.0] > 12.0                            # 16 for dt^4


def test_error_free_strapdown_reproduces_the_moving_truth(paper_problem):
    vib = Oscillation(amplitude=[0.03, 0.02, 0.01], period=[1.3, 2.1, 0.9], phase=[0.3, 0.0, 1.0])
    p = _moving(paper_problem, sway=_SWAY, vibration=vib)
    sched = reference_schedule(p)
    # At 200 Hz: at 100 Hz the mechanisation's own sculling error under this sway reaches
    # 1.7e-6 m/s (third order in dt: 2.5e-7 m/s at 200 Hz).
    ideal = truth.ideal_increments(p, sched, 200.0)
    tl = ideal.timeline
    t = tl.times()
    # The truth fields follow the base motion at the fine instants.
    motion = truth.base_motion(p, t[tl.n_coarse:])
    assert_allclose(ideal.mat_nb_fine, motion.mat_nb, rtol=0, atol=0)
    assert_allclose(ideal.mat_ns_fine, motion.mat_nb @ ideal.mat_bs_fine, rtol=0, atol=0)
    _, vel = _oscillation(vib, t[tl.n_coarse:])
    # The plain 2 pi t / T of the check rounds by ulp(2100 rad) = 5e-13 rad at 300 s: 5e-14 m/s.
    assert_allclose(ideal.velocity_fine, vel, rtol=0, atol=2e-13)
    # Free inertial navigation from the true state at the coarse start, checked every second.
    start = truth.base_motion(p, 0.0)
    q = rotation.quat_from_mat(start.mat_nb @ sched.mat_bs(0.0))[:, None]
    v = start.velocity[:, None]
    prev = None
    att, speed = [], []
    n = int(tl.sample_rate)
    for k0 in range(0, tl.n_total, n):
        th = ideal.dtheta[k0:k0 + n].T[:, :, None]
        dv = ideal.dvel[k0:k0 + n].T[:, :, None]
        q, v = strapdown.integrate(q, v, th, dv, tl.dt, p.site.rate_n, p.site.gravity_n, prev=prev)
        prev = (th[:, -1], dv[:, -1])
        k = k0 + n - tl.n_coarse
        if k >= 0:
            att.append(rotation.small_angle_from_mat(ideal.mat_ns_fine[k], rotation.mat_from_quat(q[:, 0])))
            speed.append(v[:, 0] - ideal.velocity_fine[k])
    assert len(att) == 241
    # What is left is the mechanisation's own error (third order in dt for the sway, first
    # order for its Coriolis step): about 1e-9 rad and 2.5e-7 m/s at 200 Hz.
    assert_allclose(np.array(att), 0.0, rtol=0, atol=1e-8)
    assert_allclose(np.array(speed), 0.0, rtol=0, atol=1e-6)
    # Without the Coriolis term of the truth the velocity would be off by 2 w_ie x p: more.
    assert np.max(np.abs(2.0 * np.cross(p.site.rate_n, vib.amplitude))) > 2e-6


def test_vibration_increments_sum_to_the_static_ones_plus_the_coriolis_integral():
    base = _short(make_problem(pitch=1.0, roll=2.0, heading=10.0), coarse=4.0)
    vib = Oscillation(amplitude=[0.01, 0.02, 0.015], period=[0.5, 1.0, 2.0], phase=[0.3, 1.0, -2.0])
    p = _moving(base, vibration=vib)
    sched = _flip(base, dwells=(4.0, 4.0))
    moving = truth.ideal_increments(p, sched)
    static = truth.ideal_increments(base, sched)
    tl = moving.timeline
    t = tl.times()
    # Vibration does not turn the IMU: the gyro output is the static one (to the rounding of
    # its different quadrature: an ulp of the 1e-3 rad samples of the flip).
    assert_allclose(moving.dtheta, static.dtheta, rtol=0, atol=5e-19)
    # While the IMU rests (coarse and first dwell, C_s^n constant) the accelerometers add
    # int C_n^s (dv/dt + 2 w_ie x v) dt = C_n^s (v(t1) - v(t0) + 2 w_ie x (p(t1) - p(t0))).
    c_sn = static.mat_ns_fine[0].T
    w = base.site.rate_n
    windows = [(0, 200), (150, 350), (37, 261), (113, 700), (0, 797)]
    coriolis = []
    for j0, j1 in windows:
        (p0, v0), (p1, v1) = [(x[0], y[0]) for x, y in (_oscillation(vib, [t[j]]) for j in (j0, j1))]
        extra = moving.dvel[j0:j1].sum(0) - static.dvel[j0:j1].sum(0)
        # ~1e-14 m/s: rounding of sums of ~0.1 m/s samples.
        assert_allclose(extra, c_sn @ (v1 - v0 + 2.0 * np.cross(w, p1 - p0)), rtol=0, atol=1e-12)
        coriolis.append(np.abs(2.0 * np.cross(w, p1 - p0)).max())
    # Over whole periods of every axis (2 s) nothing is left; elsewhere the Coriolis part is
    # a million times the tolerance.
    assert coriolis[0] < 1e-20 and coriolis[1] < 1e-20
    assert min(coriolis[2:]) > 1e-7


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")  # quad at its rounding limit
@pytest.mark.parametrize("rate", [100.0, 10000.0])
def test_short_periods_are_integrated_exactly(rate, monkeypatch):
    base = _short(make_problem(pitch=2.0, roll=-3.0, heading=50.0, rate=90.0, accel=180.0), coarse=0.5)
    sway = Oscillation(amplitude=np.radians([10.0, 7.0, 5.0]), period=[0.02, 0.03, 0.05], phase=[0.3, 1.1, -0.7])
    vib = Oscillation(amplitude=[0.01, 0.005, 0.002], period=[0.02, 0.025, 0.04], phase=[0.2, -1.0, 2.0])
    p = _moving(base, sway=sway, vibration=vib)
    sched = _flip(p, dwells=(0.5, 0.5))
    ideal = truth.ideal_increments(p, sched, rate)
    tl = ideal.timeline
    t = tl.times()
    tr = sched.transitions[0]
    t_turn = sched.positions[0].dwell
    # Samples: in the coarse period, holding the start of the flip, the end of its
    # acceleration, the start of its deceleration, the middle of the cruise and the last one.
    bounds = [t_turn, t_turn + tr.accel_time, t_turn + tr.accel_time + tr.cruise_time]
    fine = [int(np.floor(b * rate + 1e-6)) for b in bounds] + [int(0.5 * (bounds[1] + bounds[2]) * rate),
                                                            tl.n_fine - 1]
    mat_nb0 = p.attitude.mat_nb
    w_n = p.site.rate_n
    samples = [7] + [tl.n_coarse + k for k in fine]
    # Size of the largest terms of the integrands [rad/s], [m/s^2]: the rounding of their
    # phases (~1e-15 rad) sets how exact a sample can be.
    w_v = 2.0 * np.pi / vib.period
    terms = np.array([np.sum(sway.amplitude * 2.0 * np.pi / sway.period) + p.mechanism.max_rate] * 3
                     + [np.sum(vib.amplitude * w_v ** 2) + p.site.gravity] * 3)
    refs, lengths = [], []
    for j in samples:
        # Each part spans the sample between the instants its truth is given at: the base
        # motion from t[j] to t[j + 1] (coarse-start time), the gimbals between fine-time
        # instants; the two lengths differ by an ulp of the time, 1e-16 s.
        t_k = t[j]
        tau_k = (j - tl.n_coarse) / rate
        length = t[j + 1] - t[j]

        def state(u):
            # The definition, its phase taken from the exact fmod of the sample start.
            phase = lambda osc: 2.0 * np.pi * (np.fmod(t_k, osc.period) + u) / osc.period + osc.phase
            theta = sway.amplitude * np.sin(phase(sway))
            theta_dot = sway.amplitude * 2.0 * np.pi / sway.period * np.cos(phase(sway))
            w_v = 2.0 * np.pi / vib.period
            vel = vib.amplitude * w_v * np.cos(phase(vib))
            acc = -vib.amplitude * w_v ** 2 * np.sin(phase(vib))
            c_bs = sched.mat_bs(tau_k + u)
            c_ns = mat_nb0 @ rotation.mat_from_rotvec(theta) @ c_bs
            w_nb = truth._right_jacobian_times(theta, theta_dot)
            gyro = c_ns.T @ w_n + c_bs.T @ w_nb
            accel = c_ns.T @ (acc + 2.0 * np.cross(w_n, vel) - p.site.gravity_n)
            return np.concatenate([gyro, accel])

        inner = [b - tau_k for b in bounds if 1e-12 < b - tau_k < length - 1e-12] or None
        ref = np.array([quad(lambda u: state(u)[i], 0.0, length, points=inner, epsabs=1e-30,
                             epsrel=1e-15, limit=200)[0] for i in range(6)])
        if j >= tl.n_coarse:
            k = j - tl.n_coarse
            gimbal = [quad(lambda u: sched.rate_bs_s(tau_k + u)[i], 0.0, (k + 1) / rate - tau_k,
                           points=inner, epsabs=1e-30, epsrel=1e-15)[0] for i in range(3)]
            ref[:3] += gimbal
        refs.append(ref)
        lengths.append(length)
    got = np.concatenate([ideal.dtheta, ideal.dvel], axis=1)[samples]
    # Exact to rounding: within 1e-14 of the largest terms times the sample length (found
    # ~1e-16), plus for the gyros the rounding of the turn, a difference of ~3 rad angles.
    tol = 1e-14 * terms * np.array(lengths)[:, None] + np.array([1e-15] * 3 + [0.0] * 3)
    assert_array_less(np.abs(got - np.array(refs)), tol)
    if rate == 100.0:
        # One 4-point rule per sample (what a static base uses) would miss by far more.
        monkeypatch.setattr(truth, "quadrature_rule", lambda *args: (1, 4))
        crude = truth.ideal_increments(p, sched, rate)
        miss = np.abs(np.concatenate([crude.dtheta, crude.dvel], axis=1)[samples] - refs)
        assert np.max(miss / tol) > 1e6


def test_chunking_does_not_change_the_increments(monkeypatch):
    p = _moving(_short(make_problem(rate=90.0, accel=180.0)), sway=_SWAY,
                vibration=Oscillation(amplitude=np.full(3, 0.01), period=[0.3, 0.5, 0.7]))
    sched = _flip(p)
    whole = truth.ideal_increments(p, sched)
    monkeypatch.setattr(truth, "_NODE_CHUNK", 97)
    cut = truth.ideal_increments(p, sched)
    assert_allclose(cut.dtheta, whole.dtheta, rtol=0, atol=1e-18)
    assert_allclose(cut.dvel, whole.dvel, rtol=0, atol=1e-17)


def test_body_rate_is_the_right_jacobian_of_the_sway():
    p = _moving(make_problem(pitch=5.0, roll=-4.0, heading=70.0),
                sway=Oscillation(amplitude=np.radians([8.0, 6.0, 9.0]), period=[3.0, 2.0, 5.0], phase=[0.5, -1.0, 2.0]))
    t = np.array([0.3, 1.7, 12.9, 100.05])
    h = 1e-4

    def central(step):
        m0 = truth.base_motion(p, t - step).mat_nb
        m1 = truth.base_motion(p, t + step).mat_nb
        return rotation.rotvec_from_mat(np.swapaxes(m0, -1, -2) @ m1) / (2.0 * step)

    # Richardson extrapolation of the central difference: error O(h^4) ~ 1e-16 rad/s.
    numeric = (4.0 * central(h) - central(2.0 * h)) / 3.0
    rate = truth.base_motion(p, t).rate_nb_b
    assert_allclose(rate, numeric, rtol=0, atol=1e-10)
    # Not just dtheta/dt: the coning terms of J_r are resolved.
    theta_dot = truth._oscillate(p.world.sway, t)[1]
    assert np.abs(rate - theta_dot).max() > 1e-4


def test_instantaneous_rotation_on_a_swaying_base_is_one_sample_step():
    p = _moving(_short(make_problem(ideal=True)), sway=_SWAY,
                vibration=Oscillation(amplitude=np.full(3, 0.01), period=[1.3, 2.1, 0.9]))
    flip = Schedule.from_angles(np.radians([0.0, 180.0]), [10.0, 10.0], p.mechanism)
    stay = Schedule.from_angles(np.radians([0.0]), [20.0], p.mechanism)
    a = truth.ideal_increments(p, flip)
    b = truth.ideal_increments(p, stay)
    tl = a.timeline
    k = tl.n_coarse + 999                    # the step at 10 s closes sample [9.99, 10.00]
    # Up to the step the IMU senses the same base motion; the step adds pi about z at once.
    assert_allclose(a.dtheta[:k], b.dtheta[:k], rtol=0, atol=1e-19)
    assert_allclose(a.dvel[:k + 1], b.dvel[:k + 1], rtol=0, atol=1e-17)
    assert_allclose(a.dtheta[k] - b.dtheta[k], [0.0, 0.0, np.pi], rtol=0, atol=1e-15)
    # After it, the same motion seen from the turned IMU: Rz(pi) flips x and y (sin(pi) =
    # 1.2e-16 mixes them by that much). A strapdown algorithm errs here by about
    # |step| |w_nb| dt / 2 (see the module docstring); the truth does not.
    assert_allclose(a.dtheta[k + 1:], b.dtheta[k + 1:] * [-1.0, -1.0, 1.0], rtol=0, atol=1e-17)
    assert_allclose(a.dvel[k + 1:], b.dvel[k + 1:] * [-1.0, -1.0, 1.0], rtol=0, atol=1e-16)
