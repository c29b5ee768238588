"""Sensitivities of the heading 1-sigma: a CasADi copy of the core's recursion, checked against it."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import covariance, units
from schedopt import errormodel as em
from schedopt import sensitivity as sn
from schedopt.problem import load_problem, loads_problem, with_values
from schedopt.schedule import Schedule

from conftest import FULL, PROBLEMS

PAPER = PROBLEMS / "paper_two_position.toml"
#: The issue's plausible values for the paper's laser INS.
RANGES = """
[uncertainty]
sampling = "vertices"
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""


def _schedule(problem, angles_deg, shares=None):
    n = len(angles_deg)
    s = Schedule.from_angles(np.radians(angles_deg), np.zeros(n), problem.mechanism)
    w = np.full(n, 1.0 / n) if shares is None else np.asarray(shares) / np.sum(shares)
    return Schedule.from_angles(s.angles, w * (problem.alignment.fine_time - s.rotation_time), problem.mechanism)


def _core(problem, schedule):
    return covariance.predict(problem, schedule).attitude_sigma[-1, 2]


@pytest.mark.parametrize("name, angles", [("paper_two_position", [0.0, 181.9]),
                                          ("tactical_fog", [0.0, 90.0, 180.0, 270.0]),
                                          ("three_position_dual_axis", None)])
def test_casadi_recursion_is_the_analysis_core(name, angles):
    # The same grid, model and kernel on symbols: equal to covariance.predict at the
    # nominal values (the core's Euler Jacobian is a central difference, 1e-10).
    p = load_problem(PROBLEMS / f"{name}.toml")
    if angles is None:
        s = Schedule.from_angles(np.radians([0.0, 180.0, 90.0]), np.zeros(3), p.mechanism, ["z", "z", "x"])
        s = Schedule.from_angles(s.angles, np.full(3, (p.alignment.fine_time - s.rotation_time) / 3), p.mechanism,
                                 s.axes)
    else:
        s = _schedule(p, angles, shares=np.arange(1, len(angles) + 1))
    fn = sn.heading_variance_function(p, s, sn.SENSITIVITY_KEYS)
    assert_allclose(np.sqrt(float(fn(np.zeros(len(sn.SENSITIVITY_KEYS))))), _core(p, s), rtol=1e-9)
    # ... and at shifted values: the problem with the keys changed, through the parser.
    shift = {"imu.gyro.arw_dpsh": 0.0003, "site.latitude_deg": 5.0, "attitude.roll_deg": 2.0,
             "filter.velocity_noise_mps": 2e-4, "imu.gyro.bias_dph": 0.002}
    theta = np.array([shift.get(k, 0.0) for k in sn.SENSITIVITY_KEYS])
    q = p
    for k, d in shift.items():
        q = sn._shifted(q, k, d)
    assert_allclose(np.sqrt(float(fn(theta))), _core(q, s), rtol=1e-9)


def test_euler_jacobian_matches_the_core():
    rng = np.random.default_rng(4)
    for _ in range(5):
        from schedopt.rotation import mat_from_euler
        m = mat_from_euler(*rng.uniform([-0.5, -1.0, 0.0], [0.5, 1.0, 2 * np.pi]))
        assert_allclose(np.array(sn._euler_jacobian(m)), em.euler_error_jacobian(m), rtol=1e-8, atol=1e-9)


def test_sensitivities_agree_with_finite_differences_of_the_core():
    # The ranges on the paper problem, plus the bias and the site: CasADi's
    # derivatives equal the core's central differences to 1e-4 relative.
    p = loads_problem(PAPER.read_text() + RANGES + '"imu.gyro.bias_dph" = {min = 0.003, max = 0.01}\n'
                      '"site.latitude_deg" = {min = 30, max = 40}\n"attitude.pitch_deg" = {min = -1, max = 1}\n',
                      "box.toml")
    s = _schedule(p, [0.0, 181.9])
    res = sn.heading_sensitivities(p, s)
    assert_allclose(res.casadi_sigma_arcsec, res.sigma_arcsec, rtol=1e-9)
    assert_allclose(res.sigma_arcsec, _core(p.replace(uncertainty=None), s) / units.ARCSEC, rtol=1e-15)
    by = {i.key: i for i in res.items}
    assert set(by) == set(p.uncertainty.keys)
    for key, item in by.items():
        assert item.in_filter and item.fd_agrees, item
        assert_allclose(item.derivative, item.fd_derivative, rtol=1e-4, err_msg=key)
        # the tornado's ends are the core with this key alone at its range ends
        lo, hi = dict((k, (a, b)) for k, a, b in p.uncertainty.ranges)[key]
        base = p.replace(uncertainty=None)
        assert_allclose(item.sigma_high, _core(with_values(base, {key: hi}), s) / units.ARCSEC, rtol=1e-12)
        assert_allclose(item.sigma_low, _core(with_values(base, {key: lo}), s) / units.ARCSEC, rtol=1e-12)
    # every noise density raises the heading sigma; the gyro's ARW moves it most over its range
    assert all(by[k].derivative > 0 for k in ("imu.gyro.arw_dpsh", "imu.accel.vrw_ugpshz",
                                               "filter.velocity_noise_mps", "imu.gyro.bias_dph"))
    assert res.items[0].key == "imu.gyro.arw_dpsh"
    assert [i.swing for i in res.items] == sorted((i.swing for i in res.items), key=lambda v: -abs(v))
    d = res.to_dict()
    assert {x["key"] for x in d["items"]} == set(by) and d["items"][0]["derivative_unit"] == "arcsec/deg/sqrt(h)"


def test_a_parameter_the_filter_does_not_carry_has_no_effect():
    p = load_problem(PAPER)
    s = _schedule(p, [0.0, 180.0])
    res = sn.heading_sensitivities(p, s, ["imu.gyro.scale_factor_ppm", "imu.gyro.arw_dpsh"], swings=False)
    sf = next(i for i in res.items if i.key == "imu.gyro.scale_factor_ppm")
    assert not sf.in_filter and sf.derivative == 0.0
    assert abs(sf.fd_derivative) <= 3 * sf.fd_uncertainty + 1e-12
    with pytest.raises(KeyError):
        sn.heading_variance_function(p, s, ["imu.gyro.colour"])
    with pytest.raises(ValueError, match="no uncertain key"):
        sn.heading_sensitivities(p, s)


@pytest.mark.slow
def test_gauss_markov_model_is_differentiated_through_its_full_discretisation():
    # The MEMS north finder carries Gauss-Markov states: no block structure, every sub-step
    # discretised in full (the core's general path).
    p = load_problem(PROBLEMS / "mems_north_finder.toml")
    if not FULL:
        p = p.replace(alignment=p.alignment.replace(fine_time=120.0))
    s = _schedule(p, [0.0, 90.0, 180.0, 270.0])
    keys = ["imu.gyro.arw_dpsh", "imu.gyro.bias_instability_dph", "filter.velocity_noise_mps"]
    res = sn.heading_sensitivities(p, s, keys, swings=False)
    assert_allclose(res.casadi_sigma_arcsec, res.sigma_arcsec, rtol=1e-9)
    for item in res.items:
        assert item.fd_agrees, item
        assert_allclose(item.derivative, item.fd_derivative, rtol=1e-4, err_msg=item.key)
