"""The heading-free first stage: exact for any heading, its covariance against closed forms."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import errormodel as em
from schedopt import headingfree as hf
from schedopt import units
from schedopt.problem import loads_problem, schedule_from_args
from schedopt.rotation import mat_from_euler, small_angle_from_mat

BASE = """
[site]
latitude_deg = 30.0
[imu]
sample_rate_hz = 100.0
[imu.gyro]
bias_dph = {bias}
arw_dpsh = {arw}
[imu.accel]
bias_ug = 100.0
vrw_ugpshz = 20.0
[attitude]
pitch_deg = 1.0
roll_deg = -2.0
heading_deg = {heading}
[alignment]
coarse_s = 60.0
fine_s = 400.0
[filter]
first_stage = "heading_free"
[mechanism]
max_rate_dps = 60.0
max_accel_dps2 = 120.0
"""


def _problem(heading=40.0, bias=5.0, arw=0.1):
    return loads_problem(BASE.format(heading=heading, bias=bias, arw=arw), "hf.toml")


@pytest.mark.parametrize("heading", [-179.9, -90.0, 0.0, 37.0, 179.9])
def test_attitude_from_body_vectors_is_exact_for_any_heading(heading):
    p = _problem(heading)
    u, a = hf.body_vectors(p)
    mat = hf.attitude(p, u, a)
    assert_allclose(mat, p.attitude.mat_nb, rtol=0, atol=1e-12)
    # The Jacobian against a direct perturbation: a horizontal Earth-rate error across the
    # north direction turns the heading by du / (W cos L).
    jac = hf.attitude_jacobian(p)
    du = np.array([1e-11, -2e-11, 0.5e-11])
    da = np.array([2e-8, -1e-8, 3e-8])
    phi = small_angle_from_mat(p.attitude.mat_nb, hf.attitude(p, u + du, a + da))
    assert_allclose(phi, jac @ np.concatenate([du, da]), rtol=1e-5, atol=1e-14)


def _grid(p, s, step=1.0):
    fs = p.imu.sample_rate
    n_c = int(round(p.alignment.coarse_time * fs))
    n_f = int(round(s.total * fs))
    k = int(round(step * fs))
    return np.concatenate([np.arange(0, n_c + 1, k), n_c + np.arange(k, n_f + 1, k)]), n_c


def test_two_position_gyrocompass_closed_form():
    # No biases, level: 0 and 180 deg for T/2 each plus the coarse time at position 1. The
    # horizontal Earth rate is the mean rate, so its variance is ARW^2 / (total static time).
    p = loads_problem(BASE.format(heading=0.0, bias=0.0, arw=0.1).replace("bias_ug = 100.0", "bias_ug = 0.0")
                      .replace("pitch_deg = 1.0", "pitch_deg = 0.0").replace("roll_deg = -2.0", "roll_deg = 0.0"))
    s = schedule_from_args(p, None, [0.0, 180.0], [198.0, 198.0])
    bounds, n_c = _grid(p, s)
    st = hf.build(p, s, bounds, p.imu.sample_rate, n_c)
    static = np.sum(np.diff(bounds)[st.measured]) / p.imu.sample_rate
    w_h = np.linalg.norm(p.site.rate_n[:2])
    arw = p.imu.gyro.noise
    # The heading is the direction of the measured horizontal rate; its prior is a direction
    # uniform on the circle, (W cos L)^2 / 2 per horizontal axis.
    prior = 0.5 * w_h**2
    var_u = 1.0 / (1.0 / prior + static / arw**2)
    assert_allclose(st.heading_sigma[-1], np.sqrt(var_u) / w_h, rtol=1e-6)
    # Coarse 60 s, the first dwell's 198 whole seconds, and the whole seconds of the second
    # dwell after the 3.5 s turn (201.5 s to 399.5 s): intervals that hold a turn carry nothing.
    assert abs(static - (60.0 + 198.0 + 197.0)) < 1e-9


def test_stage_estimates_match_their_covariance():
    # Monte Carlo of the stage on synthetic dwell means: errors consistent with the covariance,
    # for headings spread over the whole circle.
    rng = np.random.default_rng(5)
    p = _problem(bias=2.0, arw=0.2)
    s = schedule_from_args(p, None, [0.0, 90.0, 180.0, 270.0], [95.0, 95.0, 95.0, 95.0])
    bounds, n_c = _grid(p, s, step=2.0)
    st = hf.build(p, s, bounds, p.imu.sample_rate, n_c)
    runs = 400
    heads = rng.uniform(-np.pi, np.pi, runs)
    mats = mat_from_euler(np.full(runs, p.attitude.pitch), np.full(runs, p.attitude.roll), heads)
    u = np.einsum("rji,j->ir", mats, p.site.rate_n)
    a = np.einsum("rji,j->ir", mats, -p.site.gravity_n)
    eps = p.imu.gyro.bias[:, None] * rng.standard_normal((3, runs))
    nab = p.imu.accel.bias[:, None] * rng.standard_normal((3, runs))
    x = np.repeat(hf.initial_estimate(p), runs, axis=1)
    truth = np.concatenate([u, a, eps, nab])
    r = st.r
    for j in range(len(bounds) - 1):
        noise = np.sqrt(np.diagonal(r[j]))[:, None] * rng.standard_normal((6, runs))
        y = st.h[j] @ truth + noise
        x = hf.estimate(st, x, j, y)
    e = truth - x
    # NEES of the sensor states and the attitude: the stage is linear, so exactly chi-square.
    p_end = st.covariances[-1]
    d2 = np.einsum("ir,ij,jr->r", e[6:], np.linalg.inv(p_end[6:, 6:]), e[6:])
    assert 5.4 < d2.mean() < 6.6                          # dof 6, 400 runs: about +-0.35 at 3 sigma
    # Pitch, roll and heading errors do not depend on the heading (the body-frame vectors fix
    # them), so the prediction at the nominal heading holds for every run.
    from schedopt.rotation import euler_from_mat
    mat_hat = hf.attitude(p, x[0:3].T, x[3:6].T)
    err = np.stack(euler_from_mat(mat_hat), -1) - np.stack(euler_from_mat(mats), -1)
    err = (err + np.pi) % (2 * np.pi) - np.pi
    jac = em.euler_error_jacobian(p.attitude.mat_nb)
    sig = np.sqrt(np.diag(jac @ st.attitude_covariance(p_end) @ jac.T))
    # 400 runs: the sample 1-sigma is within about +-11 % (3 sigma) of the true one.
    assert_allclose(np.sqrt(np.mean(err**2, axis=0)) / sig, 1.0, rtol=0, atol=0.11)


def test_handover_prior_maps_the_stage_errors():
    p = _problem(bias=5.0, arw=0.05)
    s = schedule_from_args(p, None, [0.0, 180.0], [196.5, 196.5])
    bounds, n_c = _grid(p, s)
    st = hf.build(p, s, bounds, p.imu.sample_rate, n_c)
    assert st.converged and st.heading_sigma[st.handover + 1] <= hf.HANDOVER_SIGMA
    assert st.heading_sigma[st.handover] > hf.HANDOVER_SIGMA or st.handover + 1 == n_c // 100
    c = em.constants(p)
    pb = st.linear_prior(p, c)
    assert np.all(np.linalg.eigvalsh(pb) > -1e-18 * np.abs(pb).max())
    pa = st.covariances[st.handover + 1]
    # Drift and bias carry over unchanged; the attitude covariance is J P J^T.
    assert_allclose(pb[6:12, 6:12], pa[6:12, 6:12], rtol=1e-12, atol=0)
    assert_allclose(pb[3:6, 3:6], st.attitude_covariance(pa), rtol=1e-12, atol=1e-30)
    assert_allclose(pb[:3, :3], np.eye(3) * p.alignment.initial_velocity_sigma**2, rtol=1e-15, atol=0)
