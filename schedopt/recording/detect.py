"""Schedule detection: the dwells and turns a turntable actually ran, from the gyros.

Method
    1. Rates ``w_k = dtheta_k / dt_k`` are smoothed by a centred moving average of
       ``smooth_s``. The per-sample gyro noise ``sigma`` is estimated per axis from the
       first differences (``1.4826 MAD / sqrt 2``, insensitive to the turns).
    2. A sample *moves* when the smoothed rate magnitude exceeds
       ``max(min_rate, W_ie + gyro_bias_tolerance + 7 sigma_smoothed)``: a static
       IMU senses only the Earth rate, its bias and noise. Moving runs separated by
       less than ``min_dwell_s`` are one turn.
    3. Each turn's rotation vector is the sum of its increments minus the static rate
       (Earth rate plus bias, the mean of the neighbouring dwells) times its duration;
       its direction is the turn axis in the IMU frame. For a turn about an axis fixed
       in the IMU frame the sum is the exact rotation vector, and the component of the
       Earth rate along that axis stays constant while it turns, so removing the static
       rate's projection leaves the gimbal angle alone.
    4. A turn spans the samples where the rate about its axis exceeds ``edge_fraction``
       (5 %) of its peak (or four noise sigmas). A trapezoidal turn's edges are then off
       by 5 % of its acceleration time; a smoothed ramp (PSINS's ``attrottt``) loses its
       soft tails below 5 % of the peak rate to the dwells. The angle is summed over the
       turn plus ``settle_s`` of the dwells on each side, so those tails still count.
    5. Turns of less than ``min_angle`` are not position changes (the PSINS
       generator ends a plan with a 0.01 s turn of 0 deg; a table may jog and return):
       they are listed as ignored and their dwells joined.
    6. The gimbal of each turn is the one whose axis, at the gimbal angles reached so
       far (``C_s^b = Rz Rx Ry``, all zero at position 1), lies along the turn axis;
       the turn changes that gimbal's angle by the rotation vector's component along it.
       Index angles are relative to position 1.

The static time before the first turn holds the lead-in (the coarse alignment) and the
dwell of position 1; ``lead_in_s`` (the problem's ``alignment.coarse_s``) splits them.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from .. import earth, units
from ..schedule import Position, Schedule, rate_bs_s_from_gimbal
from ..spec import GIMBAL_AXES, Mechanism
from .recording import RecordingError

_MAD = 1.4826


@dataclass(frozen=True, eq=False)
class DetectedTransition:
    """One detected turn.

    Parameters
    ----------
    axis : str
        Gimbal that turned (``"z"``, ``"x"``, ``"y"``); empty for an ignored motion
        (not attributed to a gimbal).
    imu_axis : str
        Nearest IMU-frame axis of the rotation, with sign (``"+z"``, ``"-x"``, ...).
    axis_vector : ndarray, shape (3,)
        Unit rotation axis in the IMU frame at the start of the turn [-].
    start, end : float
        Time span [s] in the recording's time.
    angle : float
        Signed change of the gimbal angle [rad]; for an ignored motion the magnitude of
        its rotation vector.
    peak_rate : float
        Largest smoothed rate about the axis [rad/s].
    first, stop : int
        Sample index range ``first:stop`` of the turn.
    """

    axis: str
    imu_axis: str
    axis_vector: np.ndarray
    start: float
    end: float
    angle: float
    peak_rate: float
    first: int
    stop: int

    @property
    def duration(self):
        """``end - start`` [s]."""
        return self.end - self.start

    def to_dict(self):
        """Engineering units.

        Returns
        -------
        dict
            ``axis``, ``imu_axis``, ``start_s``, ``end_s``, ``duration_s`` [s],
            ``angle_deg`` [deg], ``peak_rate_dps`` [deg/s], and ``timed`` (True) with
            ``cruise_rate_rad_s`` [rad/s] as :meth:`schedopt.schedule.Schedule.from_dict`
            reads a rotation with its own timing.
        """
        return {"axis": self.axis, "imu_axis": self.imu_axis, "start_s": self.start, "end_s": self.end,
                "duration_s": self.duration, "angle_deg": self.angle / units.DEG,
                "peak_rate_dps": self.peak_rate / units.DPS,
                # As Schedule.from_dict reads a rotation run with its own timing.
                "timed": True, "cruise_rate_rad_s": self.peak_rate}


@dataclass(frozen=True)
class DetectedPosition:
    """One detected position (a static stretch between turns).

    Parameters
    ----------
    axis : str
        Gimbal of the position (that of the turn leading to it; position 1 takes the
        first turn's gimbal, or ``"z"``).
    angle : float
        Gimbal angle relative to position 1 [rad].
    dwell : float
        Dwell [s]; for position 1 without the lead-in.
    start, end : float
        Static time span [s] (position 1 from the start of the recording).
    first, stop : int
        Sample index range of the static span.
    logged_angle : float or None
        The turntable log's angle over the dwell (median) relative to position 1 [rad],
        when the recording has a log: an independent check of ``angle``.
    """

    axis: str
    angle: float
    dwell: float
    start: float
    end: float
    first: int
    stop: int
    logged_angle: float = None


@dataclass(frozen=True, eq=False)
class DetectedSchedule:
    """Schedule found in a recording (see :func:`detect_schedule`).

    Parameters
    ----------
    positions : tuple of DetectedPosition
        The positions in time order, position 1 first.
    transitions : tuple of DetectedTransition
        The turns between them (one fewer than the positions).
    ignored : tuple of DetectedTransition
        Motions of less than ``min_angle`` (not position changes).
    first_static : float
        Static time before the first turn [s] (the whole recording without turns).
    lead_in : float or None
        Time reserved at position 1 for the coarse alignment [s], as given.
    gyro_noise : ndarray, shape (3,)
        Estimated white gyro noise of one sample [rad/s], per IMU axis.
    threshold : float
        Rate above which a sample counted as moving [rad/s].
    source : str
        File (or other origin) of the recording.
    """

    positions: tuple
    transitions: tuple
    ignored: tuple
    first_static: float
    lead_in: float
    gyro_noise: np.ndarray
    threshold: float
    source: str

    @property
    def angles(self):
        """Index angles [rad], shape (P,)."""
        return np.array([p.angle for p in self.positions])

    @property
    def dwells(self):
        """Dwells [s], shape (P,)."""
        return np.array([p.dwell for p in self.positions])

    @property
    def axes(self):
        """Gimbal of each position."""
        return tuple(p.axis for p in self.positions)

    def mechanism(self):
        """A :class:`schedopt.spec.Mechanism` reproducing the detected turn durations.

        The rate limit is the largest peak rate; the acceleration solves the
        trapezoid's duration ``T = d / w + w / a`` for each turn (median over turns).
        Without turns: 10 deg/s and 10 deg/s^2.

        Returns
        -------
        schedopt.spec.Mechanism
            The gimbals of the positions (``("z",)`` without any), ``max_rate`` [rad/s]
            and ``max_accel`` [rad/s^2].
        """
        axes = tuple(a for a in GIMBAL_AXES if a in set(self.axes)) or ("z",)
        if not self.transitions:
            return Mechanism(axes=axes, max_rate=10 * units.DPS, max_accel=10 * units.DPS2)
        w = max(t.peak_rate for t in self.transitions)
        acc = []
        for t in self.transitions:
            d = abs(t.angle)
            extra = t.duration - d / w
            acc.append(w / extra if extra > 1e-6 else np.inf)
        a = float(np.median(acc))
        if not np.isfinite(a):
            a = w / max(t.duration for t in self.transitions)
        return Mechanism(axes=axes, max_rate=float(w), max_accel=float(a))

    def to_schedule(self, mechanism=None, timed=True):
        """A :class:`schedopt.schedule.Schedule` of the detected positions.

        Parameters
        ----------
        mechanism : Mechanism, optional
            Rotation limits (default :meth:`mechanism`, estimated from the turns).
        timed : bool
            Give every rotation its detected duration and peak rate (a trapezoid that
            takes as long as the turn did, :func:`schedopt.schedule.timed_transition`),
            so that the schedule's time line is the recording's; False: the mechanism's
            fastest profile.

        Returns
        -------
        schedopt.schedule.Schedule
            One position per detected position (gimbal, angle [rad], dwell [s]); the
            mechanism gains any gimbal of a position it lacks.
        """
        mechanism = self.mechanism() if mechanism is None else mechanism
        axes = tuple(a for a in self.axes if a not in mechanism.axes)
        if axes:
            mechanism = mechanism.replace(axes=tuple(mechanism.axes) + tuple(dict.fromkeys(axes)))
        timing = [(t.duration, t.peak_rate) for t in self.transitions] if timed else None
        return Schedule([Position(a, float(x), float(d)) for a, x, d in zip(self.axes, self.angles, self.dwells)],
                        mechanism, timing=timing)

    def to_dict(self):
        """Engineering units (with exact SI copies); ``positions`` and ``mechanism`` as
        :meth:`schedopt.schedule.Schedule.from_dict` reads them, so the dictionary is a
        schedule file's content.

        Returns
        -------
        dict
            ``positions``, ``transitions``, ``dwell_spans``, ``ignored``, ``lead_in_s``,
            ``first_static_s``, ``mechanism``, ``gyro_noise_dps`` and ``threshold_dps``.
        """
        m = self.mechanism()
        return {
            "positions": [{"axis": p.axis, "angle_deg": p.angle / units.DEG, "dwell_s": p.dwell, "angle_rad": p.angle}
                          for p in self.positions],
            "transitions": [t.to_dict() for t in self.transitions],
            "dwell_spans": [dict({"start_s": p.start, "end_s": p.end},
                                 **({} if p.logged_angle is None else {"logged_angle_deg": p.logged_angle / units.DEG}))
                            for p in self.positions],
            "ignored": [t.to_dict() for t in self.ignored],
            "lead_in_s": self.lead_in,
            "first_static_s": self.first_static,
            "mechanism": {"axes": list(m.axes), "ideal": False, "max_rate_dps": m.max_rate / units.DPS,
                          "max_accel_dps2": m.max_accel / units.DPS2, "max_rate_rad_s": m.max_rate,
                          "max_accel_rad_s2": m.max_accel},
            "gyro_noise_dps": (self.gyro_noise / units.DPS).tolist(),
            "threshold_dps": self.threshold / units.DPS,
        }


def _runs(mask):
    """``(first, stop)`` index pairs of the True runs of a boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _label(u):
    i = int(np.argmax(np.abs(u)))
    return ("+" if u[i] >= 0 else "-") + "xyz"[i]


def _static_mean(rate, first, stop, settle):
    """Mean rate over a static span without ``settle`` samples at each end (when long enough)."""
    n = stop - first
    cut = min(settle, max(0, (n - 1) // 4))
    return rate[first + cut:stop - cut].mean(axis=0) if n > 0 else np.zeros(3)


def detect_schedule(recording, lead_in_s=None, smooth_s=0.05, min_rate=0.1 * units.DPS,
                    gyro_bias_tolerance=5.0 * units.DPH, edge_fraction=0.05, min_dwell_s=1.0,
                    min_angle=1.0 * units.DEG, axis_tolerance=10.0 * units.DEG, settle_s=2.0, gimbals=GIMBAL_AXES):
    """Find the static dwells and the turns of a recording (see the module docstring).

    Parameters
    ----------
    recording : Recording
        The data; only the gyros (and the turntable log, when present) are used.
    lead_in_s : float, optional
        Static time at position 1 reserved for the coarse alignment [s] (the problem's
        ``alignment.coarse_s``); subtracted from position 1's dwell. Default: none.
    smooth_s : float
        Moving-average window of the rates [s].
    min_rate : float
        Smallest rate that counts as motion [rad/s] (default 0.1 deg/s).
    gyro_bias_tolerance : float
        Gyro bias allowed on top of the Earth rate on a static base [rad/s] (default 5 deg/h).
    edge_fraction : float
        Turn edges lie where the rate about the axis drops below this fraction of the peak [-].
    min_dwell_s : float
        Shorter static stretches between motions belong to one turn [s].
    min_angle : float
        Smaller net turns are ignored (not position changes) [rad] (default 1 deg).
    axis_tolerance : float
        Largest angle between a turn axis and the gimbal axis it is attributed to [rad]
        (default 10 deg).
    settle_s : float
        Samples this close to a turn are left out of the static rate estimates [s].
    gimbals : sequence of str
        Gimbals a turn may be attributed to (default all, ``("z", "x", "y")``; give the
        mechanism's ``axes``). When two gimbal axes coincide (gimbal lock) the outer one
        in this order wins.

    Returns
    -------
    DetectedSchedule
        Positions, turns and ignored motions, with the noise and threshold estimates.

    Raises
    ------
    RecordingError
        A turn about no gimbal axis, or a first turn before the lead-in ends.
    ValueError
        ``gimbals`` is empty or names an unknown gimbal.
    """
    unknown = [g for g in gimbals if g not in GIMBAL_AXES]
    if unknown or not gimbals:
        raise ValueError(f"gimbals must be taken from {GIMBAL_AXES}, got {tuple(gimbals)}")
    rec = recording
    src = rec.source
    n = len(rec)
    dt = rec.sample_interval
    step = rec.intervals()
    rate = rec.dtheta / step[:, None]
    win = max(1, int(round(smooth_s / dt)))
    smooth = uniform_filter1d(rate, size=win, axis=0, mode="nearest") if win > 1 else rate
    if n >= 3:
        sigma = _MAD * np.median(np.abs(np.diff(rate, axis=0)), axis=0) / np.sqrt(2.0)
    else:
        sigma = np.zeros(3)
    sigma_s = sigma / np.sqrt(win)
    threshold = max(min_rate, earth.RATE + gyro_bias_tolerance + 7.0 * float(np.linalg.norm(sigma_s)))
    moving = np.linalg.norm(smooth, axis=1) > threshold
    firsts, stops = _runs(moving)
    gap = max(1, int(round(min_dwell_s / dt)))
    if firsts.size > 1:
        keep = np.concatenate([[True], firsts[1:] - stops[:-1] >= gap])
        firsts = firsts[keep]
        stops = np.concatenate([stops[:-1][keep[1:]], stops[-1:]])
    settle = max(1, int(round(settle_s / dt)))
    low_noise = 4.0 * float(np.linalg.norm(sigma_s))

    turns, ignored = [], []
    bounds = list(zip(firsts.tolist(), stops.tolist()))
    for k, (i0, i1) in enumerate(bounds):
        prev_stop = max([0] + [t.stop for t in turns + ignored])
        next_first = bounds[k + 1][0] if k + 1 < len(bounds) else n
        means = [_static_mean(rate, a, b, settle) for a, b in ((prev_stop, i0), (i1, next_first)) if b > a]
        w_static = np.mean(means, axis=0) if means else np.zeros(3)
        s = rec.dtheta[i0:i1].sum(axis=0) - w_static * step[i0:i1].sum()
        norm = float(np.linalg.norm(s))
        u = s / norm if norm > 0 else np.array([0.0, 0.0, 1.0])
        # Rate about the turn axis over the turn and the dwells around it (index offset prev_stop).
        q = (smooth[prev_stop:next_first] - w_static) @ u
        r0, r1 = i0 - prev_stop, i1 - prev_stop
        peak = float(q[r0:r1].max())
        low = max(edge_fraction * peak, low_noise)
        # Walk out from the first and last samples above the edge level to where the rate
        # drops below it; noise spikes further out in the dwells stay outside.
        hi = r0 + np.flatnonzero(q[r0:r1] > low)
        if hi.size:
            below = np.flatnonzero(q[:hi[0]] <= low)
            i0 = prev_stop + (int(below[-1]) + 1 if below.size else 0)
            below = np.flatnonzero(q[hi[-1]:] <= low)
            i1 = prev_stop + int(hi[-1]) + (int(below[0]) if below.size else q.shape[0] - int(hi[-1]))
        # The angle sums over the turn plus settle margins of the dwells around it, so
        # the soft start and stop below the edge threshold count too; the static rate
        # removed over the margins is all they hold.
        a0, a1 = max(prev_stop, i0 - settle), min(next_first, i1 + settle)
        s = rec.dtheta[a0:a1].sum(axis=0) - w_static * step[a0:a1].sum()
        norm = float(np.linalg.norm(s))
        u = s / norm if norm > 0 else u
        t0 = float(rec.times[i0] - step[i0])
        t1 = float(rec.times[i1 - 1])
        tr = DetectedTransition("", _label(u), u, t0, t1, norm, peak, i0, i1)
        (ignored if norm < min_angle else turns).append(tr)

    # Gimbal bookkeeping: which gimbal's axis lies along each turn axis.
    gimbal = np.zeros(3)
    unit = np.eye(3)
    attributed = []
    for k, tr in enumerate(turns):
        axes_s = np.array([rate_bs_s_from_gimbal(gimbal, unit[i]) for i in range(3)])   # (3 gimbals, 3)
        cos = np.abs(axes_s @ tr.axis_vector)
        allowed = [GIMBAL_AXES.index(a) for a in gimbals]
        best = max(cos[allowed])
        i = next(j for j in allowed if cos[j] >= best - 1e-9)
        off = float(np.arccos(min(1.0, abs(float(cos[i])))))
        if off > axis_tolerance:
            raise RecordingError(src, f"turn {k + 1}", f"the turn from t = {tr.start:.6g} s to {tr.end:.6g} s is "
                                 f"about IMU axis {np.round(tr.axis_vector, 3).tolist()}, {off / units.DEG:.3g} deg "
                                 f"from the nearest gimbal axis", f"one gimbal turning at a time (within "
                                 f"{axis_tolerance / units.DEG:g} deg)")
        delta = float(tr.angle * tr.axis_vector @ axes_s[i])
        gimbal[i] += delta
        attributed.append((GIMBAL_AXES[i], gimbal[i], DetectedTransition(
            GIMBAL_AXES[i], tr.imu_axis, tr.axis_vector, tr.start, tr.end, delta, tr.peak_rate, tr.first, tr.stop)))

    start_time = rec.start_time
    first_axis = attributed[0][0] if attributed else "z"
    edges = [(0, start_time)] + [(t.stop, t.end) for _, _, t in attributed]
    ends = [(t.first, t.start) for _, _, t in attributed] + [(n, float(rec.times[-1]))]
    positions = []
    for k, ((a0, ta), (a1, tb)) in enumerate(zip(edges, ends)):
        axis, angle = (first_axis, 0.0) if k == 0 else attributed[k - 1][:2]
        positions.append([axis, float(angle), tb - ta, ta, tb, a0, a1])
    if rec.gimbal is not None:
        logged = [float(np.median(rec.gimbal[a0:a1])) if a1 > a0 else np.nan for *_, a0, a1 in positions]
        for p, g in zip(positions, logged):
            p.append(g - logged[0])
    first_static = positions[0][2]
    if lead_in_s is not None:
        if lead_in_s > first_static + 0.5 * dt:
            raise RecordingError(src, "lead-in", f"the IMU is static for {first_static:.6g} s before its first turn, "
                                 f"shorter than the lead-in of {lead_in_s:.6g} s", f"a lead-in <= {first_static:.6g} s")
        positions[0][2] = max(0.0, first_static - lead_in_s)
    return DetectedSchedule(
        positions=tuple(DetectedPosition(*p) for p in positions),
        transitions=tuple(t for _, _, t in attributed),
        ignored=tuple(ignored),
        first_static=float(first_static),
        lead_in=None if lead_in_s is None else float(lead_in_s),
        gyro_noise=sigma,
        threshold=float(threshold),
        source=src)
