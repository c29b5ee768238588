"""File columns to schedopt's terms and back (units, axes, time stamps, rates to increments).

The readers hand raw blocks in the file's units and axes to :class:`Converter`, which
checks and converts them chunk by chunk, carrying what the next chunk needs (the last
time stamp, the last rate sample for the trapezoid rule, the sample count).
"""

import numpy as np

from .recording import Chunk, RecordingError, check_finite, check_increasing, check_steps


class Converter:
    """Convert consecutive raw blocks of one file.

    Parameters
    ----------
    description : Description
    source : str
        File named in errors.
    labels : dict
        Column labels of the file for messages: ``gyro`` and ``accel`` (3 each),
        ``time`` and ``gimbal`` (one each or None).
    """

    def __init__(self, description, source, labels):
        self.d = description
        self.source = source
        self.labels = labels
        self.dt = description.sample_interval
        self.raw_count = 0          # raw samples seen
        self.count = 0              # samples emitted
        self.prev_raw_time = None   # last raw time [s] (before the stamp shift)
        self.prev_end = None        # end time of the last emitted or dropped sample [s]
        self.prev_rate = None       # last rate samples (trapezoid), file axes, SI
        m = description.axes_matrix                   # v_s = m @ v_file, a signed permutation
        self.perm = np.argmax(np.abs(m), axis=1)      # file axis feeding each schedopt axis
        self.sign = m[np.arange(3), self.perm]
        self.identity_axes = description.axes == "rfu"

    def _interval(self, t, n):
        """Sample interval: given, or the median step of the first block."""
        if t is None or self.raw_count > 0:
            return self.dt
        if n < 2:
            if self.dt is None:
                raise RecordingError(self.source, "data.sample_interval_s",
                                     "a single sample does not tell the sample interval", "give sample_interval_s")
            return self.dt
        steps = np.diff(t)
        median = float(np.median(steps))
        if not median > 0:
            check_increasing(t, self.source)
        if self.dt is None:
            # The mean of the regular steps: a time column accumulated in floating point
            # has steps that scatter by rounding about the true interval.
            regular = steps[np.abs(steps / median - 1.0) <= self.d.time_tolerance]
            dt = float(regular.mean()) if regular.size else np.nan
            if not (np.isfinite(dt) and dt > 0):
                raise RecordingError(self.source, "data.time_column", f"cannot tell the sample interval from "
                                     f"time steps like {median!r} s", "finite, increasing times")
            return dt
        if abs(median / self.dt - 1.0) > self.d.time_tolerance:
            raise RecordingError(self.source, "data.sample_interval_s",
                                 f"given as {self.dt:.6g} s but the time column advances by {median:.6g} s "
                                 f"per sample", "the time column's step, or omit sample_interval_s")
        return self.dt

    def convert(self, time, gyro, accel, gimbal=None):
        """Check and convert one raw block.

        Parameters
        ----------
        time : ndarray, shape (n,) or None
            Time stamps in the file's unit.
        gyro, accel : ndarray, shape (n, 3)
            Sensor columns in the file's units and axes.
        gimbal : ndarray, shape (n,), optional
            Turntable angle in the file's unit.

        Returns
        -------
        Chunk or None
            None when the block yields no sample (the first sample of the trapezoid rule).
        """
        d, src = self.d, self.source
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        n = gyro.shape[0]
        if n == 0:
            return None
        start = self.raw_count
        t = None
        if time is not None:
            t = np.asarray(time, dtype=float) * d.time_factor
            check_finite(t[:, None], src, (self.labels["time"],), start)
        check_finite(gyro, src, self.labels["gyro"], start, t)
        check_finite(accel, src, self.labels["accel"], start, t)
        if gimbal is not None:
            gimbal = np.asarray(gimbal, dtype=float)
            check_finite(gimbal[:, None], src, (self.labels["gimbal"],), start, t)
        self.dt = dt = self._interval(t, n)
        if t is None:
            t = d.start_time + (start + 1 + np.arange(n)) * dt
        elif d.time_stamp == "start":
            t = t + dt
        elif d.time_stamp == "mid":
            t = t + 0.5 * dt
        check_steps(t, dt, d.time_tolerance, src, start, self.prev_end)
        self.raw_count += n
        prev_end = self.prev_end
        self.prev_end = float(t[-1])

        # Unit factors of 1 and schedopt's own axes are the common case of large files:
        # skip those passes over the data rather than multiply by one.
        g = gyro * d.gyro_factor if d.gyro_factor != 1.0 else gyro.copy() if d.kind == "rates" else gyro
        a = accel * d.accel_factor if d.accel_factor != 1.0 else accel.copy() if d.kind == "rates" else accel
        if d.kind == "rates" and d.integration == "rectangle":
            step = np.diff(t, prepend=t[0] - dt if prev_end is None else prev_end)
            g *= step[:, None]
            a *= step[:, None]
        elif d.kind == "rates":
            prev = self.prev_rate
            self.prev_rate = (g[-1:].copy(), a[-1:].copy())
            if prev is not None:
                g = np.concatenate([prev[0], g])
                a = np.concatenate([prev[1], a])
                edges = np.concatenate([[prev_end], t])
            else:
                edges = t
                t = t[1:]
                if gimbal is not None:
                    gimbal = gimbal[1:]
            step = np.diff(edges)[:, None]
            g = 0.5 * (g[:-1] + g[1:]) * step
            a = 0.5 * (a[:-1] + a[1:]) * step
            if t.shape[0] == 0:
                return None
        if self.identity_axes:
            dtheta, dvel = g, a
        else:
            # The axes matrix is a signed permutation: a column gather and a sign are
            # exact and much faster than a (n, 3) @ (3, 3) product.
            dtheta, dvel = g[:, self.perm] * self.sign, a[:, self.perm] * self.sign
        if gimbal is not None:
            gimbal = gimbal * d.gimbal_factor
        chunk = Chunk(self.count, t, dtheta, dvel, gimbal, dt)
        self.count += t.shape[0]
        return chunk


def to_file_columns(recording, description):
    """The inverse of :class:`Converter`: file columns of a recording in a description's layout.

    Parameters
    ----------
    recording : Recording
    description : Description
        ``integration`` must be ``"rectangle"`` (rates are written as interval means).

    Returns
    -------
    dict
        ``time`` (N,) or None, ``gyro`` (N, 3), ``accel`` (N, 3), ``gimbal`` (N,) or None,
        in the file's units and axes.
    """
    d = description
    a = d.axes_matrix
    g = recording.dtheta @ a
    f = recording.dvel @ a
    if d.kind == "rates":
        step = recording.intervals()[:, None]
        g = g / step
        f = f / step
    g = g / d.gyro_factor
    f = f / d.accel_factor
    t = None
    if d.time_column is not None:
        shift = {"end": 0.0, "start": 1.0, "mid": 0.5}[d.time_stamp] * recording.sample_interval
        t = (recording.times - shift) / d.time_factor
    gimbal = None
    if d.gimbal_column is not None:
        if recording.gimbal is None:
            raise RecordingError(recording.source, "data.gimbal_column", "the recording has no turntable log",
                                 "omit gimbal_column")
        gimbal = recording.gimbal / d.gimbal_factor
    return {"time": t, "gyro": g, "accel": f, "gimbal": gimbal}
