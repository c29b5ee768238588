"""Validity warnings: where the linear model cannot be trusted."""

from types import SimpleNamespace

from numpy.testing import assert_allclose

from schedopt import units, validity
from schedopt.problem import load_problem, reference_schedule, schedule_from_args

from conftest import PROBLEMS, make_problem


def _codes(problem, schedule=None):
    return [w["code"] for w in validity.check(problem, schedule)]


def test_coarse_heading_sigma_is_the_gyrocompass_limit():
    # Drift only: eps_E / (W cos L); 0.005 deg/h at 34.25 deg N is 83 arcsec (reference digest).
    p = make_problem(lat=34.25, gyro_bias=0.005, accel_bias=0.0, arw=0.0)
    assert_allclose(validity.coarse_heading_sigma(p) / units.ARCSEC, 82.95, rtol=0, atol=0.05)
    # Accelerometer term nabla_E tan L / g: 30 ug at 34 deg is about 4 arcsec.
    q = make_problem(lat=34.0, gyro_bias=0.0, accel_bias=30.0, arw=0.0)
    assert_allclose(validity.coarse_heading_sigma(q) / units.ARCSEC, 4.17, rtol=0, atol=0.02)


def test_paper_problems_are_inside_the_linear_domain():
    for name in ("paper_two_position", "paper_single_position", "three_position_single_axis"):
        p = load_problem(PROBLEMS / f"{name}.toml")
        assert validity.check(p, reference_schedule(p)) == []


def test_each_check_fires():
    mems = load_problem(PROBLEMS / "mems.toml")
    codes = _codes(mems)
    # Coarse alignment would leave ~47 deg: the heading-free stage starts the fine alignment.
    assert "heading_free_stage" in codes and "coarse_heading" not in codes
    forced = mems.replace(alignment=mems.alignment.replace(first_stage="coarse"))
    assert {"small_angle_prior", "coarse_heading"} <= set(_codes(forced))
    # The shipped MEMS problem carries Gauss-Markov and scale-factor states: nothing unmodelled;
    # without them the same IMU is flagged.
    assert "unmodelled_truth" not in codes
    plain = mems.replace(alignment=mems.alignment.replace(markov_states=False, states="basic"))
    assert "unmodelled_truth" in _codes(plain)
    assert _codes(make_problem(lat=85.0)) == ["latitude"]
    assert "unmodelled_truth" in _codes(make_problem(gyro_sf=50.0))
    assert "unmodelled_truth" not in _codes(make_problem(gyro_sf=50.0, states="scale_factor"))
    big_bias = _codes(make_problem(gyro_bias=5.0))
    assert big_bias == ["heading_free_stage"]
    assert _codes(make_problem(gyro_bias=1.0)) == ["coarse_heading"]   # 4.7 deg: above the 1 deg prior
    p = make_problem()
    short = schedule_from_args(p, None, [0.0], [27.0])
    w = validity.check(p, short)
    assert [x["code"] for x in w] == ["schedule_shorter"] and "27 s of the 240 s" in w[0]["message"]
    assert validity.check(p, schedule_from_args(p, None, [0.0], [240.0])) == []


def test_consistency_names_the_refuted_group():
    ok = {"mean": 12.1, "lower": 11.0, "upper": 13.0, "dof": 12, "consistent": True}
    bad = {"mean": 74.0, "lower": 2.6, "upper": 3.5, "dof": 3, "consistent": False}
    res = SimpleNamespace(nees=dict(ok, groups={"attitude": ok, "drift": bad}))
    w = validity.consistency(res)
    assert len(w) == 1 and w[0]["code"] == "nees_inconsistent" and "drift" in w[0]["message"]
    assert "larger" in w[0]["message"]
    assert validity.consistency(SimpleNamespace(nees=ok)) == []
