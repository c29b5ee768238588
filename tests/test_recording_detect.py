"""Schedule detection against schedules whose exact increments the simulator's truth generator made."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.recording import Recording, RecordingError, detect_schedule
from schedopt.rotation import rot_x
from schedopt.schedule import Schedule
from test_recording_factories import synthetic


def _edges_tol(sched):
    # Edges sit where the rate passes 5 % of the peak: a dwell between two turns is longer
    # by 5 % of the acceleration time at each end, plus a sample.
    return 2 * 0.05 * max(t.accel_time for t in sched.transitions) + 0.02


def test_two_position_trapezoid():
    rec, sched, problem = synthetic(angles_deg=(0.0, 180.0), dwells=(60.0, 60.0))
    det = detect_schedule(rec, lead_in_s=problem.alignment.coarse_time)
    assert det.axes == ("z", "z")
    assert_allclose(det.angles, sched.angles, rtol=0, atol=0.01 * units.DEG)
    tol = _edges_tol(sched)
    assert_allclose(det.dwells, sched.dwells, rtol=0, atol=tol)
    (tr,) = det.transitions
    assert tr.imu_axis == "+z"
    assert_allclose(tr.duration, sched.transitions[0].duration, rtol=0, atol=2 * tol)
    assert_allclose(tr.start, problem.alignment.coarse_time + 60.0, rtol=0, atol=tol)
    assert_allclose(tr.peak_rate, problem.mechanism.max_rate, rtol=1e-3, atol=0)
    mech = det.mechanism()
    assert_allclose(mech.max_rate, problem.mechanism.max_rate, rtol=1e-3, atol=0)
    assert_allclose(mech.max_accel, problem.mechanism.max_accel, rtol=0.15, atol=0)
    rebuilt = det.to_schedule()
    assert_allclose(rebuilt.total, sched.total, rtol=0, atol=4 * tol)
    d = det.to_dict()
    # The dictionary is a schedule file's content: Schedule.from_dict rebuilds the same schedule.
    assert Schedule.from_dict(d, source="detected") == rebuilt
    assert [p["axis"] for p in d["positions"]] == ["z", "z"]
    assert_allclose([p["angle_deg"] for p in d["positions"]], [0.0, 180.0], rtol=0, atol=0.01)
    assert d["lead_in_s"] == problem.alignment.coarse_time


def test_four_positions_both_directions_on_a_tilted_base():
    angles = (0.0, 90.0, 270.0, -45.0)
    rec, sched, problem = synthetic(angles_deg=angles, dwells=(30.0, 20.0, 20.0, 25.0), pitch=4.0, roll=-3.0,
                                    heading=200.0, seed=4)
    det = detect_schedule(rec, lead_in_s=60.0)
    assert_allclose(det.angles, np.radians(angles), rtol=0, atol=0.01 * units.DEG)
    assert_allclose(det.dwells, sched.dwells, rtol=0, atol=_edges_tol(sched))
    assert [t.imu_axis for t in det.transitions] == ["+z", "+z", "-z"]
    assert_allclose([t.angle for t in det.transitions], np.radians([90.0, 180.0, -315.0]), rtol=0,
                    atol=0.01 * units.DEG)


def test_dual_axis_gimbal_bookkeeping():
    """z 0, z 180, x 90, then z back to 0: with the x gimbal at 90 deg the z gimbal turns
    about the IMU's y axis (as the y gimbal would: gimbal lock), and the bookkeeping calls
    it z, the outer gimbal, or the mechanism's gimbal when given."""
    rec, sched, _ = synthetic(angles_deg=(0.0, 180.0, 90.0, 0.0), dwells=(30.0, 20.0, 20.0, 20.0),
                              axes=("z", "z", "x", "z"), mech_axes='["z", "x"]', seed=2)
    det = detect_schedule(rec, lead_in_s=60.0)
    assert det.axes == ("z", "z", "x", "z")
    assert_allclose(det.angles, sched.angles, rtol=0, atol=0.01 * units.DEG)
    assert [t.imu_axis[1] for t in det.transitions] == ["z", "x", "y"]
    assert_allclose(det.dwells, sched.dwells, rtol=0, atol=_edges_tol(sched))
    assert det.to_schedule().axes == ("z", "z", "x", "z")
    # With the y gimbal listed first it wins the tie, as it should for a z-less mechanism.
    det = detect_schedule(rec, lead_in_s=60.0, gimbals=("y", "z", "x"))
    assert det.axes == ("z", "z", "x", "y")
    with pytest.raises(RecordingError, match="turn 1: .*from the nearest gimbal axis"):
        detect_schedule(rec, lead_in_s=60.0, gimbals=("x",))


def test_spurious_turns_are_ignored():
    # A 0.4 deg jog and back within 0.3 s, and a lone 0.5 deg creep: no position changes.
    rec, _, _ = synthetic(angles_deg=(0.0, 0.4, 0.0, 0.5), dwells=(40.0, 0.3, 40.0, 40.0), seed=6)
    det = detect_schedule(rec, lead_in_s=60.0)
    assert len(det.positions) == 1
    assert len(det.ignored) == 2
    assert_allclose(det.ignored[1].angle, 0.5 * units.DEG, rtol=0, atol=0.01 * units.DEG)
    assert_allclose(det.dwells[0], rec.duration - 60.0, rtol=0, atol=1e-9)
    # With a smaller threshold the 0.5 deg creep is a position of its own.
    det = detect_schedule(rec, lead_in_s=60.0, min_angle=0.2 * units.DEG)
    assert_allclose(det.angles, [0.0, 0.5 * units.DEG], rtol=0, atol=0.01 * units.DEG)


def test_noisy_mems_gyro_still_detected():
    # Long dwells: 4-sigma noise spikes far from the turn must not stretch it.
    rec, sched, _ = synthetic(angles_deg=(0.0, 90.0), dwells=(300.0, 300.0), arw_dpsh=0.3, gyro_bias_dph=10.0,
                              vrw_ugpshz=100.0, max_rate_dps=10.0, seed=8)
    det = detect_schedule(rec, lead_in_s=60.0, gyro_bias_tolerance=50 * units.DPH)
    # ARW 0.3 deg/sqrt(h) over ~10 s of turn and margins: a few thousandths of a degree.
    assert_allclose(det.angles, sched.angles, rtol=0, atol=0.05 * units.DEG)
    assert_allclose(det.dwells, sched.dwells, rtol=0, atol=_edges_tol(sched) + 0.1)
    assert_allclose(det.gyro_noise, 0.3 * units.DPSH / np.sqrt(rec.sample_interval), rtol=0.1, atol=0)


def _tilted(rec, tilt):
    """The same motion seen by an IMU mounted ``tilt`` [rad] off the turntable axis."""
    m = rot_x(tilt).T
    return Recording(rec.times, rec.dtheta @ m.T, rec.dvel @ m.T, rec.sample_interval, rec.source)


def test_turn_axis_must_be_a_gimbal_axis():
    rec, sched, _ = synthetic(angles_deg=(0.0, 120.0), dwells=(20.0, 20.0))
    det = detect_schedule(_tilted(rec, 5 * units.DEG), lead_in_s=60.0)
    # The rotation vector's magnitude does not depend on the mounting.
    assert_allclose(det.angles, sched.angles, rtol=0, atol=0.01 * units.DEG * 120)
    with pytest.raises(RecordingError, match=r"turn 1: .*20 deg from the nearest gimbal axis"):
        detect_schedule(_tilted(rec, 20 * units.DEG), lead_in_s=60.0)


def test_lead_in_longer_than_first_static():
    rec, _, _ = synthetic(angles_deg=(0.0, 90.0), dwells=(10.0, 10.0))
    with pytest.raises(RecordingError, match=r"lead-in: the IMU is static for 70.* s before its first turn, "
                                             r"shorter than the lead-in of 80 s"):
        detect_schedule(rec, lead_in_s=80.0)
    det = detect_schedule(rec)
    assert det.lead_in is None
    assert_allclose(det.dwells[0], det.first_static, rtol=0, atol=0)


def test_turntable_log_confirms_the_gyro_angles():
    rec, sched, problem = synthetic(angles_deg=(0.0, 135.0, -90.0), dwells=(20.0, 20.0, 20.0), seed=9)
    coarse = problem.alignment.coarse_time
    logged = sched.gimbal(rec.times - coarse)[:, 0]
    logged = logged + np.radians(17.0)          # a table whose zero is elsewhere: angles are relative
    rec = Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval, rec.source, rec.format, logged,
                    dict(rec.metadata, gimbal_axis="z"))
    det = detect_schedule(rec, lead_in_s=coarse)
    assert_allclose([p.logged_angle for p in det.positions], sched.angles, rtol=0, atol=1e-9)
    assert_allclose(det.angles, [p.logged_angle for p in det.positions], rtol=0, atol=0.01 * units.DEG)
    spans = det.to_dict()["dwell_spans"]
    assert_allclose([s["logged_angle_deg"] for s in spans], [0.0, 135.0, -90.0], rtol=0, atol=1e-7)
