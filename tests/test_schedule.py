import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.schedule import Position, Schedule, make_transition, rate_bs_s_from_gimbal
from schedopt.spec import Mechanism, SpecError

MECH = Mechanism(axes=("z", "x"), max_rate=30 * units.DPS, max_accel=20 * units.DPS2)


def test_trapezoid_and_triangle_durations():
    # 180 deg at 30 deg/s and 20 deg/s^2: 1.5 s ramps, cruise 180/30 - 1.5 = 4.5 s, total 7.5 s.
    tr = make_transition("z", 0.0, np.pi, MECH)
    assert_allclose([tr.accel_time, tr.cruise_time, tr.duration], [1.5, 4.5, 7.5], rtol=1e-12)
    assert_allclose(tr.duration, MECH.rotation_time(np.pi), rtol=1e-15)
    # 20 deg < w^2/a = 45 deg: triangular, 2 sqrt(20/20) = 2 s, peak 20 deg/s.
    tr = make_transition("z", 0.0, -20 * units.DEG, MECH)
    assert_allclose([tr.duration, tr.cruise_time, tr.peak_rate], [2.0, 0.0, 20 * units.DPS], rtol=1e-12)
    assert tr.direction == -1
    # Ideal mechanism: instantaneous.
    assert make_transition("z", 0.0, np.pi, MECH.replace(ideal=True)).duration == 0.0


def test_duration_is_continuous_at_the_profile_switch():
    d = (30 * units.DPS) ** 2 / (20 * units.DPS2)
    assert_allclose(MECH.rotation_time(d * (1 - 1e-12)), MECH.rotation_time(d * (1 + 1e-12)), rtol=1e-9)


def test_angle_profile_ends_and_rate_limits():
    tr = make_transition("z", 0.3, 0.3 + 2.0, MECH)
    tau = np.linspace(0, tr.duration, 2001)
    ang = tr.angle(tau)
    rate = tr.rate(tau)
    assert_allclose(ang[0], 0.3, atol=0)
    assert_allclose(ang[-1], 2.3, rtol=1e-14)
    assert np.all(np.diff(ang) >= -1e-15)
    assert rate.max() <= MECH.max_rate * (1 + 1e-12)
    # The rate integrates to the angle change (trapezoid rule on a piecewise-linear rate).
    assert_allclose(np.trapezoid(rate, tau), 2.0, rtol=1e-6)
    assert np.all(np.abs(np.diff(rate) / np.diff(tau)) <= MECH.max_accel * (1 + 1e-9))


def test_timeline_and_mat_bs():
    s = Schedule.from_angles([0.0, np.pi, np.pi / 2], [50.0, 60.0, 70.0], MECH, axes=["z", "z", "x"])
    t_rot = [MECH.rotation_time(np.pi), MECH.rotation_time(np.pi / 2)]
    assert_allclose(s.total, 180.0 + sum(t_rot), rtol=1e-14)
    assert_allclose(s.rotation_time, sum(t_rot), rtol=1e-14)
    kinds = [k for k, *_ in s.segments()]
    assert kinds == ["dwell", "rotation", "dwell", "rotation", "dwell"]
    # Middle of dwell 2: Rz(180); middle of dwell 3: Rz(180) Rx(90).
    from schedopt.rotation import rot_x, rot_z
    assert_allclose(s.mat_bs(s.dwell_starts[1] + 30.0), rot_z(np.pi), atol=1e-15)
    assert_allclose(s.mat_bs(s.dwell_starts[2] + 1.0), rot_z(np.pi) @ rot_x(np.pi / 2), atol=1e-15)
    m = s.mat_bs(np.linspace(0, s.total, 777))
    assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-14)


def test_gimbal_rate_matches_numerical_derivative_of_mat_bs():
    s = Schedule.from_angles([0.0, 2.0, 1.0], [5.0, 5.0, 5.0], MECH, axes=["z", "x", "z"])
    for t in np.linspace(5.2, s.total - 5.2, 23):
        h = 1e-6
        dm = (s.mat_bs(t + h) - s.mat_bs(t - h)) / (2 * h)
        w_skew = s.mat_bs(t).T @ dm  # [w_bs^s x]
        w = np.array([w_skew[2, 1], w_skew[0, 2], w_skew[1, 0]])
        assert_allclose(w, s.rate_bs_s(t), atol=1e-6)


def test_json_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    s = Schedule.from_angles(rng.uniform(-6, 6, 4), rng.uniform(1, 100, 4), MECH, axes=["z", "x", "x", "z"])
    back = Schedule.from_dict(json.loads(s.to_json()))
    assert back == s
    assert back.total == s.total
    f = tmp_path / "sched.json"
    s.save(f)
    assert Schedule.load(f) == s
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
    # A design-result file (with a "schedule" key) is accepted as well.
    f2 = tmp_path / "design.json"
    f2.write_text(json.dumps({"status": "optimal", "schedule": s.to_dict()}))
    assert Schedule.load(f2) == s


def test_initial_gimbal_angles_survive_json_and_a_new_mechanism():
    """A dual-axis schedule that starts with its x gimbal at 90 deg and turns only z keeps that tilt
    through to_dict/from_dict and with_mechanism."""
    s = Schedule.from_angles([0.0, np.pi], [10.0, 10.0], MECH, axes=["z", "z"])
    tilted = Schedule(s.positions, MECH, initial_gimbal=(0.0, np.pi / 2, 0.0))
    assert_allclose(tilted.gimbal_angles[:, 1], np.pi / 2, rtol=0, atol=0)
    assert tilted != s
    back = Schedule.from_dict(json.loads(tilted.to_json()))
    assert back == tilted
    assert_allclose(back.mat_bs(0.0), tilted.mat_bs(0.0), rtol=0, atol=0)
    assert tilted.with_mechanism(MECH).initial_gimbal == tilted.initial_gimbal
    assert "initial_gimbal_rad" not in s.to_dict()            # the usual zero start writes nothing new
    with pytest.raises(SpecError, match="initial_gimbal_rad"):
        Schedule.from_dict(dict(s.to_dict(), initial_gimbal_rad=[0.0, 1.0]))


@pytest.mark.parametrize("data,key", [
    ({}, "positions"),
    ({"positions": [{"axis": "z", "dwell_s": 1}]}, "angle_deg"),
    ({"positions": [{"axis": "z", "angle_deg": 0}]}, "dwell_s"),
    ({"positions": [{"axis": "q", "angle_deg": 0, "dwell_s": 1}]}, "axis"),
    ({"positions": [{"axis": "z", "angle_deg": 0, "dwell_s": -1}]}, "dwell_s"),
    ({"positions": [{"axis": "z", "angle_deg": 0, "dwell_s": 1, "speed": 3}]}, "speed"),
    ({"positions": ["z"]}, "positions[0]"),
])
def test_bad_schedule_data(data, key):
    with pytest.raises(SpecError) as e:
        Schedule.from_dict(data, MECH, source="s.json")
    assert "s.json" in str(e.value) and key in str(e.value)


def test_bad_schedule_file(tmp_path):
    f = tmp_path / "x.json"
    f.write_text("{not json")
    with pytest.raises(SpecError, match="not valid JSON"):
        Schedule.load(f, MECH)


def test_rate_formula_single_axis_is_z():
    g = np.array([[0.7, 0.0, 0.0]])
    assert_allclose(rate_bs_s_from_gimbal(g, [[0.2, 0, 0]]), [[0, 0, 0.2]], atol=1e-16)
    assert Position("z", 0.0, 1.0).axis == "z"


def test_phases_walk_the_time_line_with_constant_acceleration():
    mech = Mechanism(axes=("z", "x"), max_rate=30 * units.DPS, max_accel=30 * units.DPS2)
    s = Schedule.from_angles(np.radians([0.0, 180.0, 10.0]), [50.0, 40.0, 30.0], mech, ["z", "z", "x"])
    ph = s.phases()
    # Phases tile [0, total] without gaps or overlaps.
    assert ph[0].start == 0.0 and abs(ph[-1].end - s.total) < 1e-12
    for a, b in zip(ph[:-1], ph[1:]):
        assert abs(a.end - b.start) < 1e-12
    kinds = [p.kind for p in ph]
    # 180 deg at 30 deg/s, 30 deg/s^2 is trapezoidal; 10 deg is triangular (no cruise).
    assert kinds == ["dwell", "accel", "cruise", "decel", "dwell", "accel", "decel", "dwell"]
    for p in ph:
        # The gimbal angles at a phase start are the schedule's own.
        np.testing.assert_allclose(p.gimbal, s.gimbal(p.start + 1e-12), rtol=0, atol=1e-9)
        # Angle change over the phase from its constant acceleration.
        i = "zxy".index(p.axis)
        end = s.gimbal(p.end - 1e-12)[i] if p.end < s.total else s.gimbal_angles[-1][i]
        assert abs(abs(end - p.gimbal[i]) - p.sweep) < 1e-9
    sweeps = sum(p.sweep for p in ph if p.rotation)
    assert abs(sweeps - np.radians(180.0 + 10.0)) < 1e-12
    assert len(s.phases(empty=True)) == 3 + 2 * 3  # 3 dwells, 3 phases per rotation


def test_phase_kinematics_match_the_schedule():
    """A phase's own constant-acceleration angles and rates equal the schedule's."""
    mech = Mechanism(axes=("z", "x"), max_rate=30 * units.DPS, max_accel=30 * units.DPS2)
    s = Schedule.from_angles(np.radians([0.0, -170.0, 25.0]), [5.0, 4.0, 3.0], mech, ["z", "z", "x"])
    for ph in s.phases():
        t = np.linspace(ph.start, ph.end, 9)[1:-1]
        assert_allclose(ph.gimbal_at(t), s.gimbal(t), rtol=0, atol=1e-12)
        assert_allclose(ph.gimbal_rate_at(t), s.gimbal_rate(t), rtol=0, atol=1e-12)
        # The rate is the derivative of the angle (central difference of the quadratic: exact).
        dt = 1e-3
        i = "zxy".index(ph.axis)
        mid = 0.5 * (ph.start + ph.end)
        num = (ph.gimbal_at(mid + dt)[i] - ph.gimbal_at(mid - dt)[i]) / (2 * dt)
        assert_allclose(ph.gimbal_rate_at(mid)[i], num, rtol=0, atol=1e-9)
    assert ph.gimbal_at(np.zeros((2, 5))).shape == (2, 5, 3)


def test_timed_rotations_keep_their_recorded_durations(tmp_path):
    from schedopt.schedule import timed_transition
    mech = Mechanism(axes=("z",), max_rate=30 * units.DPS, max_accel=30 * units.DPS2)
    # The PSINS turn: 180 deg in 18 s at 10.1137 deg/s cruise (50 deg/s^2 ramps).
    tr = timed_transition("z", 0.0, np.pi, 18.0, 10.1137 * units.DPS)
    assert_allclose(tr.duration, 18.0, rtol=1e-15)
    assert_allclose(tr.angle(tr.duration), np.pi, rtol=1e-12)
    assert_allclose(tr.accel, 10.1137 / (18.0 - 180.0 / 10.1137) * units.DPS2, rtol=1e-12)
    # Without a rate (or one that cannot fit): triangular, still the whole sweep in the time.
    tri = timed_transition("z", 0.0, -np.pi / 2, 4.0)
    assert tri.cruise_time == 0.0
    assert_allclose(tri.angle(4.0), -np.pi / 2, rtol=1e-12, atol=0)
    s = Schedule([Position("z", 0.0, 110.0), Position("z", np.pi, 112.0)], mech,
                 timing=[(18.0, 10.1137 * units.DPS)])
    assert_allclose(s.total, 240.0, rtol=1e-15)
    assert s.rotation_time == 18.0
    # The JSON round trip keeps the timing (a recorded schedule stays the recorded one).
    f = tmp_path / "rec.json"
    s.save(f)
    back = Schedule.load(f)
    assert back == s and back.total == s.total
    assert Schedule.load(f).timing == s.timing
