"""Schedules: IMU positions, dwells and the trapezoidal rotations between them.

A schedule covers the fine alignment. Its time line is
``dwell_1, rotation_1, dwell_2, ..., rotation_{N-1}, dwell_N``. Position ``k`` sets
the gimbal ``axis_k`` to ``angle_k``; the other gimbals keep their angles. A
rotation turns by the signed difference ``angle_k - angle`` of that gimbal before
it (no wrapping: 0 -> 180 deg turns +180 deg, 180 -> 0 deg turns back -180 deg),
rest to rest, with a trapezoidal rate profile (triangular when the rate limit is
not reached).
"""

import json
from dataclasses import dataclass

import numpy as np

from . import _xp, units
from .spec import GIMBAL_AXES, Mechanism, SpecError

_AXIS_INDEX = {a: i for i, a in enumerate(GIMBAL_AXES)}


@dataclass(frozen=True)
class Position:
    """One IMU position: gimbal ``axis`` at ``angle`` [rad] for ``dwell`` [s].

    Parameters
    ----------
    axis : str
        Gimbal the position sets, one of :data:`schedopt.spec.GIMBAL_AXES`.
    angle : float
        Angle of that gimbal [rad]; the other gimbals keep theirs.
    dwell : float
        Time held at the position [s], >= 0.
    """

    axis: str
    angle: float
    dwell: float


@dataclass(frozen=True)
class Phase:
    """A piece of the schedule's time line on which the gimbal acceleration is constant.

    Parameters
    ----------
    kind : str
        ``"dwell"`` or one of the rotation phases ``"accel"``, ``"cruise"``, ``"decel"``.
    index : int
        Position index of a dwell, transition index of a rotation phase.
    start, end : float
        Time span from the start of the schedule [s].
    axis : str
        Gimbal of the position (dwell) or the one that turns (rotation).
    gimbal : ndarray (3,)
        Gimbal angles (z, x, y) at ``start`` [rad].
    rate : float
        Signed rate of the turning gimbal at ``start`` [rad/s] (0 for a dwell).
    accel : float
        Signed acceleration of the turning gimbal [rad/s^2] (0 for a dwell and a cruise).
    """

    kind: str
    index: int
    start: float
    end: float
    axis: str
    gimbal: np.ndarray
    rate: float
    accel: float

    @property
    def duration(self):
        """``end - start`` [s]."""
        return self.end - self.start

    @property
    def rotation(self):
        """True for the phases of a rotation."""
        return self.kind != "dwell"

    @property
    def sweep(self):
        """Absolute angle the gimbal turns through on this phase [rad]."""
        d = self.duration
        # The rate keeps its sign within a phase (rest-to-rest turns), so the sweep is
        # the magnitude of the signed angle change.
        return abs(self.rate * d + 0.5 * self.accel * d * d)

    def gimbal_at(self, t):
        """Gimbal angles (z, x, y) [rad] at times ``t`` [s] of the phase, shape (..., 3).

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s], within ``[start, end]``.

        Returns
        -------
        ndarray, shape t.shape + (3,)
            Gimbal angles (z, x, y) [rad]; the constant-acceleration law of the phase
            (not clipped to ``[start, end]``).
        """
        tau = np.asarray(t, dtype=float) - self.start
        out = np.broadcast_to(self.gimbal, tau.shape + (3,)).copy()
        out[..., _AXIS_INDEX[self.axis]] += self.rate * tau + 0.5 * self.accel * tau * tau
        return out

    def gimbal_rate_at(self, t):
        """Gimbal rates (z, x, y) [rad/s] at times ``t`` [s] of the phase, shape (..., 3).

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s], within ``[start, end]``.

        Returns
        -------
        ndarray, shape t.shape + (3,)
            Gimbal rates (z, x, y) [rad/s]; only the component of ``axis`` is non-zero.
        """
        tau = np.asarray(t, dtype=float) - self.start
        out = np.zeros(tau.shape + (3,))
        out[..., _AXIS_INDEX[self.axis]] = self.rate + self.accel * tau
        return out


@dataclass(frozen=True)
class Transition:
    """A rest-to-rest rotation of one gimbal.

    Parameters
    ----------
    axis : str
        Gimbal that turns.
    start_angle, end_angle : float
        Gimbal angle before and after [rad].
    accel_time : float
        Duration of the acceleration (and of the deceleration) phase [s].
    cruise_time : float
        Duration of the constant-rate phase [s].
    peak_rate : float
        Largest rate reached, positive [rad/s].
    accel : float
        Acceleration magnitude [rad/s^2].
    """

    axis: str
    start_angle: float
    end_angle: float
    accel_time: float
    cruise_time: float
    peak_rate: float
    accel: float

    @property
    def duration(self):
        """Total duration [s]."""
        return 2.0 * self.accel_time + self.cruise_time

    @property
    def direction(self):
        """+1 counter-clockwise, -1 clockwise, 0 no motion."""
        return int(np.sign(self.end_angle - self.start_angle))

    def phases(self):
        """The phases as ``(duration [s], start rate [rad/s], acceleration [rad/s^2])``
        with signs applied, in time order.

        Returns
        -------
        list of tuple of float
            Three ``(duration [s], start rate [rad/s], acceleration [rad/s^2])``:
            acceleration, cruise, deceleration; zero-duration phases included.
        """
        s = self.direction
        return [(self.accel_time, 0.0, s * self.accel),
                (self.cruise_time, s * self.peak_rate, 0.0),
                (self.accel_time, s * self.peak_rate, -s * self.accel)]

    def angle(self, tau):
        """Gimbal angle [rad] at time ``tau`` [s] after the start (array).

        Parameters
        ----------
        tau : array_like
            Time from the start of the rotation [s]; clipped to ``[0, duration]``.

        Returns
        -------
        ndarray, shape of ``tau``
            Gimbal angle [rad]: ``start_angle`` before, ``end_angle`` after the rotation.
        """
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, self.duration)
        s = self.direction
        ta, tc, w, a = self.accel_time, self.cruise_time, self.peak_rate, self.accel
        t1 = np.minimum(tau, ta)
        t2 = np.clip(tau - ta, 0.0, tc)
        t3 = np.clip(tau - ta - tc, 0.0, ta)
        d = 0.5 * a * t1**2 + w * t2 + w * t3 - 0.5 * a * t3**2
        return self.start_angle + s * d

    def rate(self, tau):
        """Gimbal rate [rad/s] at ``tau`` [s] after the start (array).

        Parameters
        ----------
        tau : array_like
            Time from the start of the rotation [s].

        Returns
        -------
        ndarray, shape of ``tau``
            Signed gimbal rate [rad/s]; 0 outside ``[0, duration]``.
        """
        tau = np.asarray(tau, dtype=float)
        s = self.direction
        ta, tc, w, a = self.accel_time, self.cruise_time, self.peak_rate, self.accel
        r = np.where(tau < ta, a * tau, np.where(tau < ta + tc, w, w - a * (tau - ta - tc)))
        r = np.where((tau < 0) | (tau > self.duration), 0.0, r)
        return s * np.maximum(r, 0.0)


def make_transition(axis, start_angle, end_angle, mechanism):
    """Trapezoidal rest-to-rest rotation obeying the mechanism's limits.

    Parameters
    ----------
    axis : str
        Gimbal axis.
    start_angle, end_angle : float
        Angles [rad].
    mechanism : Mechanism
        Rate [rad/s] and acceleration [rad/s^2] limits; ``ideal`` gives zero duration.

    Returns
    -------
    Transition
        The fastest profile: trapezoidal at the rate limit when ``|end - start| >=
        max_rate^2 / max_accel``, triangular otherwise; zero durations for an ideal
        mechanism or no angle change.
    """
    d = abs(end_angle - start_angle)
    w, a = mechanism.max_rate, mechanism.max_accel
    if mechanism.ideal or d == 0.0:
        return Transition(axis, float(start_angle), float(end_angle), 0.0, 0.0, 0.0, a)
    start_angle, end_angle = float(start_angle), float(end_angle)
    if d >= w * w / a:
        return Transition(axis, start_angle, end_angle, w / a, float(d / w - w / a), w, a)
    ta = float(np.sqrt(d / a))
    return Transition(axis, start_angle, end_angle, ta, 0.0, a * ta, a)


#: Ramp time of a timed rotation whose cruise rate is too low for its duration, as a
#: fraction of the duration [-].
_STEEP_RAMP = 0.02


def timed_transition(axis, start_angle, end_angle, duration, peak_rate=None):
    """Rest-to-rest trapezoidal rotation of a given duration (a turn as a turntable ran it).

    The profile sweeps ``end - start`` in ``duration`` seconds; with a ``peak_rate`` it
    cruises at that rate (the acceleration phases take what the sweep leaves). A rate
    too low to sweep the angle in time cruises at the lowest rate that does, behind ramps
    of 2 % of the duration; without a rate, or with one so high that the ramps would take
    more than the duration, the profile is triangular (accelerating for half the time).

    Parameters
    ----------
    axis : str
        Gimbal axis.
    start_angle, end_angle : float
        Angles [rad].
    duration : float
        Duration [s], > 0.
    peak_rate : float, optional
        Cruise rate [rad/s]; None (or <= 0) gives the triangular profile.

    Returns
    -------
    Transition
        Profile of total duration ``duration`` [s] that sweeps ``end_angle - start_angle``.

    Raises
    ------
    SpecError
        If ``duration`` is not finite and > 0.
    """
    d = abs(end_angle - start_angle)
    duration = float(duration)
    if not np.isfinite(duration) or duration <= 0:
        raise SpecError("duration_s", "a timed rotation needs a duration > 0")
    start_angle, end_angle = float(start_angle), float(end_angle)
    if d == 0.0:
        return Transition(axis, start_angle, end_angle, 0.5 * duration, 0.0, 0.0, 0.0)
    if peak_rate is not None and peak_rate > 0:
        ta = duration - d / peak_rate
        if ta <= 0.0:
            # The cruise rate cannot sweep the angle in time (a turn measured a little
            # short, or a nearly constant-rate turn): cruise as slowly as the duration
            # allows behind steep ramps.
            ta = _STEEP_RAMP * duration
            w = d / (duration - ta)
            return Transition(axis, start_angle, end_angle, ta, duration - 2 * ta, w, w / ta)
        if ta <= 0.5 * duration:
            return Transition(axis, start_angle, end_angle, ta, duration - 2 * ta, float(peak_rate),
                              float(peak_rate / ta))
    ta = 0.5 * duration
    w = d / ta
    return Transition(axis, start_angle, end_angle, ta, 0.0, w, w / ta)


class Schedule:
    """A sequence of IMU positions with the rotations between them.

    Parameters
    ----------
    positions : sequence of Position
        The positions in time order.
    mechanism : Mechanism
        Limits used for the rotations.
    initial_gimbal : array_like, shape (3,)
        Gimbal angles (z, x, y) before position 1 [rad]; position 1 then sets its axis.
    timing : sequence of (float, float or None), optional
        ``(duration [s], cruise rate [rad/s])`` of every rotation as it was run (a
        recorded turntable, :func:`timed_transition`) instead of the mechanism's fastest
        rest-to-rest profile.

    Attributes
    ----------
    initial_gimbal : tuple of float
        Gimbal angles (z, x, y) before position 1 [rad], as given.
    transitions : tuple of Transition
        The N - 1 rotations, in time order.
    gimbal_angles : ndarray, shape (N, 3)
        Gimbal angles (z, x, y) at every position [rad].
    dwell_starts : ndarray, shape (N,)
        Start time of every dwell from the start of the schedule [s].
    total : float
        Schedule duration, dwells and rotations [s].
    """

    def __init__(self, positions, mechanism, initial_gimbal=(0.0, 0.0, 0.0), timing=None):
        positions = tuple(positions)
        if not positions:
            raise SpecError("positions", "a schedule needs at least one position")
        for p in positions:
            if p.axis not in mechanism.axes:
                raise SpecError("axis", f"axis {p.axis!r} is not on the mechanism (allowed: {list(mechanism.axes)})")
            if not np.isfinite(p.angle):
                raise SpecError("angle_deg", "must be finite")
            if not np.isfinite(p.dwell) or p.dwell < 0:
                raise SpecError("dwell_s", "must be >= 0")
        self.positions = positions
        self.mechanism = mechanism
        self.timing = None if timing is None else tuple((float(d), None if w is None else float(w))
                                                         for d, w in timing)
        if self.timing is not None and len(self.timing) != len(positions) - 1:
            raise SpecError("timing", f"needs {len(positions) - 1} rotations, got {len(self.timing)}")
        g = np.array(initial_gimbal, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise SpecError("initial_gimbal", "must be three finite angles (z, x, y) [rad]")
        self.initial_gimbal = tuple(float(v) for v in g)
        gimbals = []
        transitions = []
        for k, p in enumerate(positions):
            i = _AXIS_INDEX[p.axis]
            if k == 0:
                g[i] = p.angle
            else:
                if timing is not None:
                    duration, peak = timing[k - 1]
                    transitions.append(timed_transition(p.axis, g[i], p.angle, duration, peak))
                else:
                    transitions.append(make_transition(p.axis, g[i], p.angle, mechanism))
                g[i] = p.angle
            gimbals.append(g.copy())
        self.transitions = tuple(transitions)
        self.gimbal_angles = np.array(gimbals)  # (N, 3) z, x, y [rad]
        starts = []
        t = 0.0
        for k, p in enumerate(positions):
            starts.append(t)
            t += p.dwell
            if k < len(transitions):
                t += transitions[k].duration
        self.dwell_starts = np.array(starts)
        self.total = t

    # -- construction -----------------------------------------------------------
    @classmethod
    def from_angles(cls, angles, dwells, mechanism, axes=None):
        """Build from angles [rad], dwells [s] and axes (default: all ``"z"``).

        Parameters
        ----------
        angles : sequence of float, length N
            Gimbal angle of every position [rad].
        dwells : sequence of float, length N
            Dwell of every position [s].
        mechanism : Mechanism
            Rotation limits.
        axes : sequence of str, length N, optional
            Gimbal set by every position; None: ``"z"`` for all.

        Returns
        -------
        Schedule
            With zero initial gimbal angles and the mechanism's fastest rotations.
        """
        angles = list(angles)
        dwells = list(dwells)
        if len(angles) != len(dwells):
            raise SpecError("dwells", f"got {len(dwells)} dwells for {len(angles)} angles")
        if axes is None:
            axes = ["z"] * len(angles)
        axes = list(axes)
        if len(axes) != len(angles):
            raise SpecError("axes", f"got {len(axes)} axes for {len(angles)} angles")
        return cls([Position(a, float(x), float(d)) for a, x, d in zip(axes, angles, dwells)], mechanism)

    @property
    def n_positions(self):
        """Number of positions N [-]."""
        return len(self.positions)

    @property
    def angles(self):
        """Index angles [rad], shape (N,)."""
        return np.array([p.angle for p in self.positions])

    @property
    def dwells(self):
        """Dwells [s], shape (N,)."""
        return np.array([p.dwell for p in self.positions])

    @property
    def axes(self):
        """Gimbal set by every position, tuple of str of length N."""
        return tuple(p.axis for p in self.positions)

    @property
    def rotation_time(self):
        """Time spent rotating [s]."""
        return float(sum(t.duration for t in self.transitions))

    def with_mechanism(self, mechanism):
        """Same positions and dwells with other rotation limits (and the fastest profiles).

        Parameters
        ----------
        mechanism : Mechanism
            The new rotation limits.

        Returns
        -------
        Schedule
            A new schedule with the same initial gimbal angles; recorded ``timing``
            is dropped.
        """
        return Schedule(self.positions, mechanism, initial_gimbal=self.initial_gimbal)

    # -- time line --------------------------------------------------------------
    def segments(self):
        """Time line as a list of ``(kind, index, t_start [s], t_end [s])``,
        ``kind`` being ``"dwell"`` or ``"rotation"``.

        Returns
        -------
        list of tuple
            ``(kind, index, t_start [s], t_end [s])`` in time order, 2N - 1 entries;
            ``index`` is the position index of a dwell, the transition index of a
            rotation (rotation ``k`` leads from position ``k`` to ``k + 1``, 0-based).
        """
        out = []
        for k, p in enumerate(self.positions):
            t0 = self.dwell_starts[k]
            out.append(("dwell", k, t0, t0 + p.dwell))
            if k < len(self.transitions):
                out.append(("rotation", k, t0 + p.dwell, t0 + p.dwell + self.transitions[k].duration))
        return out

    def phases(self, empty=False):
        """The time line cut wherever the gimbal acceleration changes.

        Every dwell is one phase; every rotation is its acceleration, cruise and
        deceleration phases. This is the one walk over the time line: integrals,
        discretisations and the truth generator cut the schedule here.

        Parameters
        ----------
        empty : bool
            Keep phases of zero duration (a zero dwell, the cruise of a triangular
            turn, every phase of an ideal rotation).

        Returns
        -------
        list of Phase
            In time order, covering ``[0, total]``.
        """
        out = []
        names = ("accel", "cruise", "decel")
        for kind, k, t0, t1 in self.segments():
            if kind == "dwell":
                if empty or t1 > t0:
                    out.append(Phase("dwell", k, t0, t1, self.positions[k].axis, self.gimbal_angles[k].copy(),
                                     0.0, 0.0))
                continue
            tr = self.transitions[k]
            i = _AXIS_INDEX[tr.axis]
            g = self.gimbal_angles[k].copy()
            t = t0
            for name, (dur, rate0, acc) in zip(names, tr.phases()):
                if empty or dur > 0:
                    out.append(Phase(name, k, t, t + dur, tr.axis, g.copy(), rate0, acc))
                g[i] += rate0 * dur + 0.5 * acc * dur * dur
                t += dur
        return out

    def gimbal(self, t):
        """Gimbal angles (z, x, y) [rad] at times ``t`` [s], shape (..., 3).

        Times before 0 or after the end hold the first or last position.

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s].

        Returns
        -------
        ndarray, shape t.shape + (3,)
            Gimbal angles (z, x, y) [rad].
        """
        t = np.asarray(t, dtype=float)
        out = np.broadcast_to(self.gimbal_angles[0], t.shape + (3,)).copy()
        for k, tr in enumerate(self.transitions):
            t0 = self.dwell_starts[k] + self.positions[k].dwell
            after = t >= t0
            i = _AXIS_INDEX[tr.axis]
            out[after] = self.gimbal_angles[k + 1]
            during = after & (t < t0 + tr.duration)
            out[during, i] = tr.angle(t[during] - t0)
        return out

    def gimbal_rate(self, t):
        """Gimbal rates (z, x, y) [rad/s] at times ``t`` [s], shape (..., 3).

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s].

        Returns
        -------
        ndarray, shape t.shape + (3,)
            Gimbal rates (z, x, y) [rad/s]; 0 on dwells and outside ``[0, total]``.
        """
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (3,))
        for k, tr in enumerate(self.transitions):
            t0 = self.dwell_starts[k] + self.positions[k].dwell
            during = (t >= t0) & (t < t0 + tr.duration)
            out[during, _AXIS_INDEX[tr.axis]] = tr.rate(t[during] - t0)
        return out

    def mat_bs(self, t):
        """IMU orientation ``C_s^b`` at times ``t`` [s], shape (..., 3, 3).

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s].

        Returns
        -------
        ndarray, shape t.shape + (3, 3)
            ``mat_bs`` (:func:`mat_bs_from_gimbal` of :meth:`gimbal`) [-].
        """
        return mat_bs_from_gimbal(self.gimbal(t))

    def rate_bs_s(self, t):
        """Angular rate of s relative to b, resolved in s [rad/s], shape (..., 3).

        Parameters
        ----------
        t : array_like
            Times from the start of the schedule [s].

        Returns
        -------
        ndarray, shape t.shape + (3,)
            ``w_bs^s`` [rad/s] (:func:`rate_bs_s_from_gimbal`).
        """
        return rate_bs_s_from_gimbal(self.gimbal(t), self.gimbal_rate(t))

    # -- serialisation ----------------------------------------------------------
    def to_dict(self):
        """JSON-ready dictionary (engineering units plus exact SI copies).

        Returns
        -------
        dict
            ``positions`` (``axis``, ``angle_deg``, ``dwell_s``, ``angle_rad``),
            ``transitions`` (``axis``, ``from_deg``, ``to_deg``, ``direction``,
            ``duration_s``; ``timed`` and ``cruise_rate_rad_s`` for a timed schedule),
            ``total_s``, ``rotation_s`` and ``mechanism`` (``axes``, ``ideal``,
            ``max_rate_dps``, ``max_accel_dps2``, ``max_rate_rad_s``, ``max_accel_rad_s2``);
            ``initial_gimbal_rad`` (z, x, y) when any initial gimbal angle is not zero.
        """
        m = self.mechanism
        extra = {"initial_gimbal_rad": list(self.initial_gimbal)} if any(self.initial_gimbal) else {}
        return {
            "positions": [{"axis": p.axis, "angle_deg": p.angle / units.DEG, "dwell_s": p.dwell,
                           "angle_rad": p.angle} for p in self.positions],
            "transitions": [dict({"axis": t.axis, "from_deg": t.start_angle / units.DEG,
                                  "to_deg": t.end_angle / units.DEG, "direction": t.direction,
                                  "duration_s": t.duration},
                                 **({} if self.timing is None else
                                    {"timed": True, "cruise_rate_rad_s": self.timing[k][1]}))
                            for k, t in enumerate(self.transitions)],
            "total_s": self.total,
            "rotation_s": self.rotation_time,
            "mechanism": {"axes": list(m.axes), "ideal": m.ideal,
                          "max_rate_dps": m.max_rate / units.DPS,
                          "max_accel_dps2": m.max_accel / units.DPS2,
                          "max_rate_rad_s": m.max_rate, "max_accel_rad_s2": m.max_accel},
            **extra,
        }

    def to_json(self, indent=2):
        """The schedule as JSON text (see :meth:`to_dict`).

        Parameters
        ----------
        indent : int or None
            Indentation passed to :func:`json.dumps`; None: one line.

        Returns
        -------
        str
            JSON text of :meth:`to_dict`.
        """
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, data, mechanism=None, source="schedule", default_mechanism=None):
        """Rebuild from :meth:`to_dict` output.

        ``mechanism`` overrides the one stored in ``data``; ``default_mechanism`` is
        used when ``data`` stores none. Bad content raises :class:`SpecError` naming
        ``source`` and the key.

        Parameters
        ----------
        data : dict
            Output of :meth:`to_dict` (or JSON with the same keys); angles are read
            from ``angle_rad`` or else ``angle_deg``, axis defaults to ``"z"``.
        mechanism : Mechanism, optional
            Rotation limits to use; None: the ones stored in ``data``.
        source : str
            Name of the data in error messages (a file name).
        default_mechanism : Mechanism, optional
            Used when neither ``mechanism`` nor ``data`` gives one.

        Returns
        -------
        Schedule
            With the stored timing when every transition is marked ``timed``.

        Raises
        ------
        SpecError
            On missing, unknown or malformed keys.
        """
        try:
            if not isinstance(data, dict) or "positions" not in data:
                raise SpecError("positions", "a schedule object needs a 'positions' list")
            if mechanism is None:
                md = data.get("mechanism")
                if md is None and default_mechanism is not None:
                    mechanism = default_mechanism
                elif md is None:
                    raise SpecError("mechanism", "missing; give the mechanism or store it in the file")
            if mechanism is None:
                if not isinstance(md, dict):
                    raise SpecError("mechanism", "must be an object")
                mechanism = Mechanism(
                    axes=tuple(md.get("axes", ["z"])), ideal=bool(md.get("ideal", False)),
                    max_rate=float(md.get("max_rate_rad_s", md.get("max_rate_dps", 10.0) * units.DPS)),
                    max_accel=float(md.get("max_accel_rad_s2", md.get("max_accel_dps2", 10.0) * units.DPS2)))
            pos = []
            for i, p in enumerate(data["positions"]):
                if not isinstance(p, dict):
                    raise SpecError(f"positions[{i}]", "must be an object with axis, angle_deg, dwell_s")
                unknown = set(p) - {"axis", "angle_deg", "angle_rad", "dwell_s"}
                if unknown:
                    raise SpecError(f"positions[{i}].{sorted(unknown)[0]}",
                                    "unknown key; allowed: axis, angle_deg, angle_rad, dwell_s")
                if "angle_rad" in p:
                    ang = float(p["angle_rad"])
                elif "angle_deg" in p:
                    ang = float(p["angle_deg"]) * units.DEG
                else:
                    raise SpecError(f"positions[{i}].angle_deg", "missing")
                if "dwell_s" not in p:
                    raise SpecError(f"positions[{i}].dwell_s", "missing")
                pos.append(Position(str(p.get("axis", "z")), ang, float(p["dwell_s"])))
            tr = data.get("transitions") or []
            timing = None
            if tr and all(isinstance(t, dict) and t.get("timed") for t in tr):
                # Turns as a turntable ran them (a recorded schedule): keep their timing.
                timing = [(float(t["duration_s"]), t.get("cruise_rate_rad_s")) for t in tr]
            initial = data.get("initial_gimbal_rad", (0.0, 0.0, 0.0))
            if not isinstance(initial, (list, tuple)) or len(initial) != 3:
                raise SpecError("initial_gimbal_rad", "must be a list of three angles (z, x, y) [rad]")
            return cls(pos, mechanism, initial_gimbal=[float(v) for v in initial], timing=timing)
        except SpecError as e:
            raise SpecError(f"{source}: {e.key}", e.message) from None
        except (TypeError, ValueError) as e:
            raise SpecError(f"{source}", f"malformed schedule ({e})") from None

    @classmethod
    def load(cls, path, mechanism=None, default_mechanism=None):
        """Read a schedule JSON file (as written by :meth:`save` or ``schedopt design``).

        A file holding a design result (with a ``schedule`` key) is accepted too.
        ``mechanism`` overrides the stored rotation mechanism; ``default_mechanism``
        serves files that store none.

        Parameters
        ----------
        path : str or path-like
            JSON file.
        mechanism : Mechanism, optional
            Rotation limits to use; None: the ones stored in the file.
        default_mechanism : Mechanism, optional
            Used when neither ``mechanism`` nor the file gives one.

        Returns
        -------
        Schedule
            As :meth:`from_dict` builds it.

        Raises
        ------
        SpecError
            If the file cannot be read, is not JSON or holds no valid schedule.
        """
        try:
            with open(path) as f:
                data = json.load(f)
        except OSError as e:
            raise SpecError(str(path), f"cannot read ({e.strerror})") from None
        except json.JSONDecodeError as e:
            raise SpecError(str(path), f"not valid JSON ({e})") from None
        if isinstance(data, dict) and "schedule" in data and "positions" not in data:
            data = data["schedule"]
        return cls.from_dict(data, mechanism, source=str(path), default_mechanism=default_mechanism)

    def save(self, path):
        """Write JSON atomically (temporary file, then rename).

        Parameters
        ----------
        path : str or path-like
            Destination file; the text is :meth:`to_json`.
        """
        from ._io import atomic_write_text
        atomic_write_text(path, self.to_json())

    def __eq__(self, other):
        return isinstance(other, Schedule) and self.positions == other.positions \
            and self.mechanism == other.mechanism and self.timing == other.timing \
            and self.initial_gimbal == other.initial_gimbal

    __hash__ = None

    def __repr__(self):
        ps = ", ".join(f"{p.axis}{p.angle / units.DEG:g}deg/{p.dwell:g}s" for p in self.positions)
        return f"Schedule([{ps}], total={self.total:g} s)"


def mat_bs_from_gimbal(gimbal):
    """``C_s^b = Rz(a_z) Rx(a_x) Ry(a_y)`` for gimbal angles (..., 3) [rad], shape (..., 3, 3).

    Parameters
    ----------
    gimbal : array_like, shape (..., 3)
        Gimbal angles ``(a_z, a_x, a_y)`` [rad].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        IMU orientation ``mat_bs`` [-].
    """
    g = np.asarray(gimbal, dtype=float)
    return _xp.mat_bs((g[..., 0], g[..., 1], g[..., 2]))


def rate_bs_s_from_gimbal(gimbal, gimbal_rate):
    """Rate of s relative to b resolved in s [rad/s] from gimbal angles and rates (..., 3).

    See :func:`schedopt._xp.rate_bs_s` (the same expression serves the CasADi designer).

    Parameters
    ----------
    gimbal : array_like, shape (..., 3)
        Gimbal angles ``(a_z, a_x, a_y)`` [rad].
    gimbal_rate : array_like, shape (..., 3)
        Gimbal rates ``(dz, dx, dy)`` [rad/s].

    Returns
    -------
    ndarray, shape (..., 3)
        ``w_bs^s`` [rad/s].
    """
    g = np.asarray(gimbal, dtype=float)
    r = np.asarray(gimbal_rate, dtype=float)
    w = _xp.rate_bs_s((g[..., 0], g[..., 1], g[..., 2]), (r[..., 0], r[..., 1], r[..., 2]))
    return w[..., 0]
