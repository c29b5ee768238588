"""Analytic coarse alignment against exact data and the classical error formulas."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import make_problem
from schedopt import earth, rotation, units
from schedopt.problem import reference_schedule
from schedopt.sim import coarse, truth


def test_exact_data_give_the_exact_attitude_for_any_attitude_and_latitude():
    rng = np.random.default_rng(1)
    for _ in range(20):
        lat = rng.uniform(-1.4, 1.4)
        c_ns = rotation.mat_from_rotvec(rng.normal(size=3))
        f_n = -earth.gravity_n(lat)
        w_n = earth.rate_n(lat)
        got = coarse.analytic(c_ns.T @ f_n, c_ns.T @ w_n, f_n, w_n)
        assert_allclose(got, c_ns, rtol=0, atol=1e-13)
        assert_allclose(got @ got.T, np.eye(3), rtol=0, atol=1e-14)


def test_batched_input_gives_one_attitude_per_row():
    rng = np.random.default_rng(2)
    c_ns = rotation.mat_from_rotvec(rng.normal(size=(6, 3)))
    f_n, w_n = -earth.gravity_n(0.5), earth.rate_n(0.5)
    got = coarse.analytic(np.einsum("kji,j->ki", c_ns, f_n), np.einsum("kji,j->ki", c_ns, w_n), f_n, w_n)
    assert got.shape == (6, 3, 3)
    assert_allclose(got, c_ns, rtol=0, atol=1e-13)


def test_error_free_simulated_coarse_period_is_exact(paper_problem):
    sched = reference_schedule(paper_problem)
    ideal = truth.ideal_increments(paper_problem, sched)
    tl = ideal.timeline
    got = coarse.align(paper_problem, ideal.dtheta[:tl.n_coarse].sum(0), ideal.dvel[:tl.n_coarse].sum(0),
                       tl.coarse_time)
    phi = rotation.small_angle_from_mat(ideal.mat_ns_fine[0], got)
    assert np.max(np.abs(phi)) < 1e-12                      # rad: exact to rounding


@pytest.mark.parametrize("heading", [0.0, 37.0, 270.7])
def test_sensor_biases_give_the_classical_coarse_errors(heading):
    # phi_E = -nabla_N / g, phi_N = nabla_E / g, phi_U = nabla_E tan L / g - eps_E / (W cos L)
    p = make_problem(heading=heading, pitch=0.5, roll=-0.3)
    lat = p.site.latitude
    c_ns = p.attitude.mat_nb
    f_n, w_n = -p.site.gravity_n, p.site.rate_n
    eps_s = np.array([0.004, -0.003, 0.006]) * units.DPH
    nab_s = np.array([25.0, -40.0, 10.0]) * units.UG
    got = coarse.analytic(c_ns.T @ f_n + nab_s, c_ns.T @ w_n + eps_s, f_n, w_n)
    phi = rotation.small_angle_from_mat(c_ns, got)
    eps_n, nab_n = c_ns @ eps_s, c_ns @ nab_s
    g = p.site.gravity
    expect = [-nab_n[1] / g, nab_n[0] / g,
              nab_n[0] * np.tan(lat) / g - eps_n[0] / (earth.RATE * np.cos(lat))]
    assert_allclose(phi, expect, rtol=2e-3, atol=1e-9)
    # The heading error of 0.005 deg/h class drifts is tens of arcsec.
    assert 1.0 < abs(phi[2]) / units.ARCSEC < 300.0
