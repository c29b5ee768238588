"""Physical checks: good data passes, wrong units and intervals, a moving base and a short lead-in fail clearly."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.problem import ProblemError
from schedopt.recording import (MIN_LEAD_IN_S, Recording, RecordingError, check_recording, description_from_dict,
                                read, write)
from schedopt.spec import Site
from test_recording_factories import synthetic


@pytest.fixture(scope="module")
def good():
    rec, _, _ = synthetic(angles_deg=(0.0, 180.0), dwells=(40.0, 40.0))
    return rec


@pytest.mark.parametrize("seed", range(4))
def test_good_data_passes_with_and_without_site(seed):
    rec, _, _ = synthetic(angles_deg=(0.0, 90.0, 180.0), dwells=(30.0, 30.0, 30.0), seed=seed)
    t = rec.metadata["truth"]
    report = check_recording(rec, lead_in_s=60.0, gyro_noise=t["arw"], accel_noise=t["vrw"])
    assert report.passed
    assert {r.position for r in report.results} == {None, 1, 2, 3}
    # No site: the gravity band of the whole Earth, the magnitude of the Earth rate.
    bare = Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval)
    report = check_recording(bare, lead_in_s=60.0)
    assert report.passed
    assert "earth_rate_vertical" not in {r.name for r in report.results}


def test_whole_recording_medians(good):
    report = check_recording(good, raise_on_failure=False)
    whole = {r.name: r for r in report.results if r.position is None}
    bias = np.linalg.norm(good.metadata["truth"]["accel_bias"])
    assert_allclose(whole["gravity"].value, good.site.gravity, rtol=0, atol=bias + 1e-5)
    assert_allclose(whole["earth_rate"].value, 15.041 * units.DPH, rtol=0, atol=0.1 * units.DPH)


def _written(rec, tmp_path, **keys):
    d = description_from_dict({"format": "csv", "kind": "rates", "gyro_unit": "deg/s", "accel_unit": "g", **keys},
                              "test")
    path = tmp_path / "rates.csv"
    write(rec, path, d)
    return path, d


@pytest.mark.parametrize("written, change, pattern", [
    ({}, {"accel_unit": "m/s^2"}, r"check gravity \(whole recording\).*times gravity: g read as m/s\^2"),
    ({"accel_unit": "m/s^2"}, {"accel_unit": "g"}, r"check gravity.*times gravity: m/s\^2 read as g"),
    ({"gyro_unit": "rad/s", "accel_unit": "m/s^2"}, {"kind": "increments", "gyro_unit": "rad", "accel_unit": "m/s"},
     r"check gravity.*rates or specific forces read as increments"),
    ({}, {"gyro_unit": "rad/s"}, r"check earth_rate.*times the Earth rate: degrees read as radians"),
    ({}, {"gyro_unit": "deg/h"}, r"check earth_rate.*deg/s read as deg/h"),
])
def test_unit_mistakes_named(good, tmp_path, written, change, pattern):
    path, d = _written(good, tmp_path, **written)
    wrong = d.replace(**change)
    with pytest.raises(RecordingError, match=pattern):
        check_recording(read(path, wrong), lead_in_s=60.0)
    check_recording(read(path, d), lead_in_s=60.0)     # the right description passes


def test_wrong_sample_interval_named(good, tmp_path):
    d = description_from_dict({"format": "npz", "time_column": "none", "sample_interval_s": 0.01,
                               "gyro_columns": "dtheta", "accel_columns": "dvel"}, "t")
    write(good, tmp_path / "x.npz", d)
    with pytest.raises(ProblemError, match="data.sample_interval_s: 0.02 s but the recording's samples are 0.01 s"):
        write(good, tmp_path / "y.npz", d.replace(sample_interval=0.02))
    wrong = d.replace(sample_interval=0.02)
    with pytest.raises(RecordingError, match=r"check gravity.*a sample interval of 0.01 s instead of 0.02 s"):
        check_recording(read(tmp_path / "x.npz", wrong))
    check_recording(read(tmp_path / "x.npz", d), lead_in_s=60.0)


def _swaying(rec, amplitude, period, after):
    """Add a tilt oscillation about IMU x (angle amplitude [rad], period [s]) from time ``after``."""
    t = rec.times
    dt = rec.sample_interval
    w = 2 * np.pi / period
    on = t > after
    # Exact increments of the tilt a sin(w t): angle change and the specific force it tips in.
    angle = amplitude * np.sin(w * t) * on
    dth = rec.dtheta.copy()
    dth[:, 0] += np.diff(angle, prepend=0.0)
    dv = rec.dvel.copy()
    dv[:, 1] += rec.site.gravity * angle * dt
    return Recording(rec.times, dth, dv, dt, "swaying", "memory", None, rec.metadata)


def test_moving_base_is_not_static(good):
    t = good.metadata["truth"]
    # 0.02 deg at 0.2 Hz: 0.025 deg/s peak rate, below the turn threshold; 340 ug of tipped gravity.
    sway = _swaying(good, 0.02 * units.DEG, 5.0, 0.0)
    with pytest.raises(RecordingError, match=r"check static_.*far above what IMU noise explains; the base is not "
                                             r"static"):
        check_recording(sway, lead_in_s=60.0, gyro_noise=t["arw"], accel_noise=t["vrw"])
    # Without the noise densities the Allan slope test still sees it.
    report = check_recording(sway, lead_in_s=60.0, raise_on_failure=False)
    assert {r.name for r in report.failures} >= {"static_accel"}
    assert all(r.position is not None for r in report.failures)
    # Sway on the last dwell only: the first dwell passes, the second fails.
    late = _swaying(good, 0.02 * units.DEG, 5.0, 120.0)
    report = check_recording(late, lead_in_s=60.0, raise_on_failure=False)
    assert {r.position for r in report.failures} == {2}


def test_short_lead_in(good):
    rec, _, _ = synthetic(angles_deg=(0.0, 90.0), dwells=(20.0, 20.0))
    short = rec.slice(int(round(75.0 / rec.sample_interval)), len(rec))   # static for 5 s before the turn
    with pytest.raises(RecordingError, match=r"check lead_in \(position 1\): static for 5.* s before the first turn; "
                                             r"the coarse alignment needs at least 10 s"):
        check_recording(short)
    assert MIN_LEAD_IN_S == 10.0
    with pytest.raises(RecordingError, match=r"needs at least 90 s"):
        check_recording(rec, lead_in_s=90.0)
    report = check_recording(rec, lead_in_s=60.0)
    assert_allclose(report.results[2].value, 80.0, rtol=0, atol=0.1)


def test_mems_tolerances(tmp_path):
    rec, _, _ = synthetic(angles_deg=(0.0, 90.0), dwells=(30.0, 30.0), arw_dpsh=0.3, gyro_bias_dph=200.0,
                          vrw_ugpshz=100.0, accel_bias_ug=5000.0, seed=3)
    with pytest.raises(RecordingError, match="earth_rate"):
        check_recording(rec, lead_in_s=60.0)
    report = check_recording(rec, lead_in_s=60.0, gyro_bias_tolerance=None)
    assert "earth_rate" not in {r.name for r in report.results}
    site = Site(latitude=rec.site.latitude)
    with pytest.raises(RecordingError, match="gravity"):
        check_recording(rec, site=site, lead_in_s=60.0, gravity_tolerance=0.01, gyro_bias_tolerance=None)


def test_report_serialises(good):
    d = check_recording(good, lead_in_s=60.0).to_dict()
    assert d["passed"] is True
    assert {r["name"] for r in d["results"]} >= {"gravity", "earth_rate", "lead_in", "static_gyro"}
