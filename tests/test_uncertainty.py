"""Uncertainty sets: vertices, Latin hypercube, given scenarios; each a validated problem."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.problem import ProblemError, loads_problem, with_values
from schedopt.uncertainty import MAX_SCENARIOS, nominal, scenarios

from conftest import PROBLEMS

PAPER = (PROBLEMS / "paper_two_position.toml").read_text()
RANGES = """
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = [0.0001, 0.0003, 0.001]
"""


def test_vertices_are_every_corner():
    p = loads_problem(PAPER + '[uncertainty]\nsampling = "vertices"\n' + RANGES)
    sc = scenarios(p)
    assert len(sc) == 2 * 2 * 3
    combos = {(s.values["imu.gyro.arw_dpsh"], s.values["imu.accel.vrw_ugpshz"], s.values["filter.velocity_noise_mps"])
              for s in sc}
    assert len(combos) == 12
    s = sc[-1]
    assert_allclose(s.problem.imu.gyro.noise, 0.002 * units.DPSH, rtol=1e-15)
    assert_allclose(s.problem.imu.accel.noise, 10 * units.UGPSHZ, rtol=1e-15)
    assert_allclose(s.problem.alignment.velocity_noise, 0.001, rtol=1e-15)
    assert s.problem.uncertainty is None and s.problem.site == p.site
    assert nominal(p).problem.imu.gyro.noise == p.imu.gyro.noise


def test_latin_hypercube_is_stratified_and_seeded():
    text = PAPER + '[uncertainty]\nsampling = "latin_hypercube"\nsamples = 20\nseed = 4\n' + RANGES
    a, b = scenarios(loads_problem(text)), scenarios(loads_problem(text))
    assert [s.values for s in a] == [s.values for s in b]
    arw = np.array([s.values["imu.gyro.arw_dpsh"] for s in a])
    assert np.all((arw >= 0.0005) & (arw <= 0.002))
    # One sample in each of the 20 equal strata of every range.
    strata = np.floor((arw - 0.0005) / (0.0015 / 20)).astype(int)
    assert sorted(strata) == list(range(20))
    assert {s.values["filter.velocity_noise_mps"] for s in a} <= {0.0001, 0.0003, 0.001}
    c = scenarios(loads_problem(text.replace("seed = 4", "seed = 5")))
    assert [s.values for s in c] != [s.values for s in a]


def test_given_scenarios_and_errors():
    text = PAPER + ('[uncertainty]\nsampling = "scenarios"\n[[uncertainty.scenarios]]\nname = "quiet"\n'
                    '"imu.gyro.arw_dpsh" = 0.0005\n[[uncertainty.scenarios]]\n"site.latitude_deg" = 60\n')
    sc = scenarios(loads_problem(text))
    assert [s.name for s in sc] == ["quiet", "scenario 2"]
    assert_allclose(sc[1].problem.site.latitude, 60 * units.DEG, rtol=1e-15)
    with pytest.raises(ProblemError, match="no \\[uncertainty\\]"):
        scenarios(loads_problem(PAPER))
    many = "".join(f'"{k}" = {{min = {lo}, max = {hi}}}\n' for k, lo, hi in [
        ("imu.gyro.bias_dph", 0.001, 0.01), ("imu.gyro.arw_dpsh", 1e-4, 1e-3), ("imu.gyro.bias_instability_dph", 0, 1),
        ("imu.gyro.scale_factor_ppm", 0, 10), ("imu.accel.bias_ug", 1, 10), ("imu.accel.vrw_ugpshz", 1, 10),
        ("imu.accel.bias_instability_ug", 0, 1), ("imu.accel.scale_factor_ppm", 0, 10),
        ("filter.velocity_noise_mps", 1e-4, 1e-3), ("site.latitude_deg", 10, 20), ("attitude.pitch_deg", 0, 1),
        ("attitude.roll_deg", 0, 1), ("attitude.heading_deg", 0, 1)])
    assert 2 ** 13 > MAX_SCENARIOS
    with pytest.raises(ProblemError, match="8192 vertices"):
        scenarios(loads_problem(PAPER + "[uncertainty.ranges]\n" + many))


def test_with_values_checks_like_the_parser():
    p = loads_problem(PAPER)
    q = with_values(p, {"imu.gyro.bias_dph": 0.01, "attitude.heading_deg": 10.0})
    assert_allclose(q.imu.gyro.bias, 0.01 * units.DPH, rtol=1e-15)
    assert_allclose(q.attitude.heading, 10 * units.DEG, rtol=1e-15)
    assert q.site == p.site and p.imu.gyro.bias[0] == 0.005 * units.DPH
    with pytest.raises(ProblemError, match="imu.gyro.arw_dpsh.*physical range"):
        with_values(p, {"imu.gyro.arw_dpsh": 1e6})
    with pytest.raises(ProblemError, match="not a problem key"):
        with_values(p, {"imu.gyro.colour": 1})
