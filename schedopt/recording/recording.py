"""A recorded IMU data set in schedopt's terms, and the structural checks of its samples.

A :class:`Recording` holds, for ``N`` samples, the time at the end of each sample
interval, the angle increments ``int w_is^s dt`` [rad] and the velocity increments
``int f^s dt`` [m/s] over it, in schedopt's IMU frame (x right, y forward, z up) —
exactly what :mod:`schedopt.sim.truth` produces and the strapdown mechanisation and
the Kalman filter consume.
"""

from dataclasses import dataclass, field

import numpy as np

from ..problem import ProblemError
from ..rotation import mat_from_euler
from ..spec import Site, SpecError

#: Components named in error messages, by array.
COMPONENTS = {"dtheta": ("dtheta_x", "dtheta_y", "dtheta_z"), "dvel": ("dvel_x", "dvel_y", "dvel_z")}


class RecordingError(ProblemError):
    """Bad recorded data: unreadable, truncated or inconsistent file, non-finite samples,
    irregular time, or data that fails a physical check.

    ``key`` names the place (``data.<key>`` of the description, ``sample 123``, a column,
    a check); the CLI turns it into exit status 2 like every :class:`ProblemError`.

    Parameters
    ----------
    source : str
        File (or other origin) of the bad data.
    key : str
        Place of the error: ``data.<key>``, ``sample 123``, a column or a check name.
    message : str
        What is wrong.
    allowed : str, optional
        What the place accepts; empty (the default) leaves it out of the message.
    sample : int or None, optional
        0-based index of the offending sample; None when the error is not tied to one.

    Attributes
    ----------
    sample : int or None
        0-based index of the offending sample, when there is one.
    """

    def __init__(self, source, key, message, allowed="", sample=None):
        super().__init__(source, key, message, allowed)
        self.sample = sample


@dataclass(frozen=True, eq=False)
class Chunk:
    """A block of consecutive samples (SI, schedopt IMU frame), as the chunk iterator yields it.

    The arrays may be read-only views of the block just read; copy them to change them.

    Parameters
    ----------
    start : int
        Index of the first sample in the whole recording.
    times : ndarray, shape (n,)
        End of each sample interval [s].
    dtheta : ndarray, shape (n, 3)
        Angle increments [rad].
    dvel : ndarray, shape (n, 3)
        Velocity increments [m/s].
    gimbal : ndarray, shape (n,) or None
        Turntable angle at ``times`` [rad], when the file logs it.
    sample_interval : float
        Nominal sample interval [s].
    """

    start: int
    times: np.ndarray
    dtheta: np.ndarray
    dvel: np.ndarray
    gimbal: np.ndarray
    sample_interval: float

    def __len__(self):
        return int(self.times.shape[0])


@dataclass(frozen=True, eq=False)
class Recording:
    """Recorded IMU data in SI, schedopt's IMU frame.

    Parameters
    ----------
    times : array_like, shape (N,)
        End of each sample interval [s], strictly increasing.
    dtheta : array_like, shape (N, 3)
        Angle increments over each interval [rad].
    dvel : array_like, shape (N, 3)
        Velocity increments over each interval [m/s].
    sample_interval : float
        Nominal sample interval [s].
    source : str
        File (or other origin) of the data.
    format : str
        Format it was read from (``psins-mat``, ``csv``, ``npz``, ``hdf5``, or ``memory``).
    gimbal : array_like, shape (N,), optional
        Turntable log: angle of gimbal ``metadata["gimbal_axis"]`` at ``times`` [rad].
    metadata : dict
        Everything else the file tells, in SI and schedopt's conventions. Keys used by
        the readers: ``site`` (``latitude`` [rad], ``longitude`` [rad], ``height`` [m]);
        ``truth`` (``initial_attitude`` / ``final_attitude``: ``{pitch, roll, heading}``
        [rad], heading clockwise from north; ``mat_nb`` (3, 3): the IMU attitude at the
        start, i.e. the body attitude with all gimbals at zero; ``index_angles`` [rad],
        ``dwells`` [s], ``turn_time`` [s], ``lead_in`` [s]; the injected ``gyro_bias``
        [rad/s] and ``accel_bias`` [m/s^2] (3,), ``arw`` [rad/sqrt(s)], ``vrw``
        [m/s/sqrt(s)]); ``attitude`` (the true IMU attitude against time: ``times``
        (M,) [s] and ``euler`` (M, 3) pitch, roll, heading [rad]);
        ``reference_result`` (another tool's alignment of the same data:
        ``final_attitude``, ``error`` (3,) small-angle ``phi`` [rad] E, N, U with
        schedopt's sign, ``sigma`` (3,) [rad]); ``gimbal_axis``.
    """

    times: np.ndarray
    dtheta: np.ndarray
    dvel: np.ndarray
    sample_interval: float
    source: str = "memory"
    format: str = "memory"
    gimbal: np.ndarray = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        src = self.source
        t = np.asarray(self.times, dtype=float)
        dth = np.asarray(self.dtheta, dtype=float)
        dv = np.asarray(self.dvel, dtype=float)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or n < 1:
            raise RecordingError(src, "times", f"expected shape (N,) with N >= 1, got {t.shape}")
        for name, a in (("dtheta", dth), ("dvel", dv)):
            if a.shape != (n, 3):
                raise RecordingError(src, name, f"expected shape ({n}, 3), got {a.shape}")
            check_finite(a, src, COMPONENTS[name])
        check_finite(t[:, None], src, ("time",))
        dt = self.sample_interval
        if not (isinstance(dt, (int, float, np.floating)) and np.isfinite(dt) and dt > 0):
            raise RecordingError(src, "sample_interval", f"must be a number > 0, got {dt!r}")
        check_increasing(t, src)
        g = None
        if self.gimbal is not None:
            g = np.asarray(self.gimbal, dtype=float)
            if g.shape != (n,):
                raise RecordingError(src, "gimbal", f"expected shape ({n},), got {g.shape}")
            check_finite(g[:, None], src, ("gimbal",))
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "dtheta", dth)
        object.__setattr__(self, "dvel", dv)
        object.__setattr__(self, "gimbal", g)
        object.__setattr__(self, "sample_interval", float(dt))

    # -- sizes ------------------------------------------------------------------
    def __len__(self):
        return int(self.times.shape[0])

    @property
    def n_samples(self):
        """Number of samples ``N``."""
        return len(self)

    @property
    def start_time(self):
        """Start of the first interval [s]: ``times[0] - sample_interval``."""
        return float(self.times[0] - self.sample_interval)

    @property
    def duration(self):
        """Covered time ``times[-1] - start_time`` [s]."""
        return float(self.times[-1] - self.start_time)

    def intervals(self):
        """Length of each sample interval [s], shape (N,); the first is the nominal one.

        Returns
        -------
        ndarray, shape (N,)
            ``diff(times)`` with ``times[0] - start_time`` (the nominal interval) first [s].
        """
        return np.diff(self.times, prepend=self.start_time)

    def rates(self):
        """Mean angular rate over each interval [rad/s], shape (N, 3).

        Returns
        -------
        ndarray, shape (N, 3)
            ``dtheta`` divided by :meth:`intervals`, IMU frame [rad/s].
        """
        return self.dtheta / self.intervals()[:, None]

    def specific_force(self):
        """Mean specific force over each interval [m/s^2], shape (N, 3).

        Returns
        -------
        ndarray, shape (N, 3)
            ``dvel`` divided by :meth:`intervals`, IMU frame [m/s^2].
        """
        return self.dvel / self.intervals()[:, None]

    def index(self, t):
        """Index of the sample whose interval holds time ``t`` [s] (clipped to [0, N-1]).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        int
            First ``i`` with ``times[i] >= t``, clipped to ``0 .. N-1``.
        """
        return int(np.clip(np.searchsorted(self.times, t, side="left"), 0, len(self) - 1))

    def slice(self, start, stop):
        """Samples ``start:stop`` as a new Recording (same source, metadata shared).

        Parameters
        ----------
        start, stop : int or None
            Python slice bounds on the sample index (negative counts from the end).

        Returns
        -------
        Recording
            The selected samples; the metadata dict is the same object, not a copy.
        """
        g = None if self.gimbal is None else self.gimbal[start:stop]
        return Recording(self.times[start:stop], self.dtheta[start:stop], self.dvel[start:stop],
                         self.sample_interval, self.source, self.format, g, self.metadata)

    def chunks(self, size):
        """Consecutive :class:`Chunk` views of ``size`` samples (the last may be shorter).

        Parameters
        ----------
        size : int
            Samples per chunk, > 0.

        Yields
        ------
        Chunk
            Views of the recording's arrays, ``start`` the index of their first sample.
        """
        for i in range(0, len(self), size):
            g = None if self.gimbal is None else self.gimbal[i:i + size]
            yield Chunk(i, self.times[i:i + size], self.dtheta[i:i + size], self.dvel[i:i + size], g,
                        self.sample_interval)

    # -- metadata helpers ---------------------------------------------------------
    @property
    def site(self):
        """:class:`schedopt.spec.Site` of the file's ``site`` metadata, or None."""
        s = self.metadata.get("site")
        if not s:
            return None
        try:
            return Site(latitude=float(s["latitude"]), height=float(s.get("height", 0.0)))
        except (SpecError, KeyError, TypeError, ValueError) as e:
            raise RecordingError(self.source, "site", f"the file's site is not usable ({e})",
                                 "latitude [rad] with |latitude| < 90 deg, height [m]") from None

    def true_mat_ns(self):
        """True IMU attitude ``C_s^n`` against time from the ``attitude`` metadata.

        Returns
        -------
        times : ndarray, shape (M,)
            Times of the attitude samples [s].
        mat_ns : ndarray, shape (M, 3, 3)
            ``C_s^n`` at each time, from the pitch, roll, heading in ``metadata["attitude"]`` [-].

        Raises
        ------
        RecordingError
            When the metadata holds no ``attitude``.
        """
        a = self.metadata.get("attitude")
        if not a:
            raise RecordingError(self.source, "attitude", "the file holds no attitude truth")
        e = np.asarray(a["euler"], dtype=float)
        return np.asarray(a["times"], dtype=float), mat_from_euler(e[:, 0], e[:, 1], e[:, 2])

    def __repr__(self):
        return (f"Recording({self.source!r}, format={self.format!r}, {len(self)} samples of "
                f"{self.sample_interval:g} s, {self.duration:g} s)")


def check_finite(values, source, names, start=0, times=None):
    """Raise :class:`RecordingError` at the first non-finite value.

    Parameters
    ----------
    values : ndarray, shape (n, k)
        Samples, one column per component [any unit; only finiteness is checked].
    source : str
        File (or other origin) of the data, for the message.
    names : sequence of str
        Name of each of the ``k`` columns.
    start : int
        Index of row 0 in the whole recording.
    times : ndarray, shape (n,), optional
        Sample times [s] for the message.
    """
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        when = f" (t = {times[i]:.6g} s)" if times is not None and np.isfinite(times[i]) else ""
        raise RecordingError(source, f"sample {start + i}", f"column {names[j]!r} is {float(values[i, j])!r}"
                             f"{when}", "a finite number", sample=start + int(i))


def check_increasing(times, source, start=0, previous=None):
    """Raise :class:`RecordingError` where the time does not increase.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Sample times [s].
    source : str
        File (or other origin) of the data, for the message.
    start : int
        Index of ``times[0]`` in the whole recording.
    previous : float, optional
        Time of the sample before ``times[0]`` [s].
    """
    t = times if previous is None else np.concatenate([[previous], times])
    off = start if previous is None else start - 1
    step = np.diff(t)
    bad = np.flatnonzero(~(step > 0))
    if bad.size:
        i = int(bad[0]) + 1
        raise RecordingError(source, f"sample {off + i}",
                             f"time does not increase: {t[i - 1]!r} s then {t[i]!r} s",
                             "strictly increasing times", sample=off + i)


def check_steps(times, sample_interval, tolerance, source, start=0, previous=None):
    """Raise :class:`RecordingError` at the first time step off the sample interval.

    A step longer than ``(1 + tolerance) * dt`` is a gap (samples missing), a shorter
    one than ``(1 - tolerance) * dt`` a jump; both break the increments' time base.

    Parameters
    ----------
    times : ndarray, shape (n,)
        End times [s].
    sample_interval : float
        Nominal interval ``dt`` [s].
    tolerance : float
        Accepted relative deviation [-].
    source : str
        File (or other origin) of the data, for the message.
    start : int
        Index of ``times[0]`` in the whole recording.
    previous : float, optional
        Time of the sample before ``times[0]`` [s].
    """
    check_increasing(times, source, start, previous)
    t = times if previous is None else np.concatenate([[previous], times])
    off = start if previous is None else start - 1
    rel = np.diff(t) / sample_interval - 1.0
    bad = np.flatnonzero(~(np.abs(rel) <= tolerance))
    if bad.size:
        i = int(bad[0]) + 1
        step = t[i] - t[i - 1]
        if rel[i - 1] > 0:
            missing = step / sample_interval - 1.0
            what = f"time gap of {step:.6g} s after t = {t[i - 1]:.6g} s (about {missing:.3g} samples missing)"
        else:
            what = f"time jumps by {step:.6g} s after t = {t[i - 1]:.6g} s"
        raise RecordingError(source, f"sample {off + i}", f"{what}; the sample interval is {sample_interval:.6g} s",
                             f"steps within {tolerance:g} of the interval", sample=off + i)
