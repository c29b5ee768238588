"""Compiled kernels of the simulator (numba): IMU error model and strapdown mechanisation
fused per run and sample.

Why compiled
    The NumPy reference (:class:`schedopt.sim.truth.ImuSource` and
    :func:`schedopt.sim.strapdown.navigate`) evaluates a few hundred flops per sample
    and run as some sixty whole-array passes over ``(3, b, R)`` temporaries, and
    :class:`numpy.random.Generator` draws its normals through a generic C loop. Here
    one loop per run walks its samples with every quantity in registers, and the noise
    is drawn inside that loop from the run's own generator.

Same model, same numbers to rounding
    The arithmetic is that of the NumPy reference, written per sample in the same
    order: the IMU output ``(I + dK + dG) x + (b + b_GM) dt + noise`` with optional
    quantisation, the compensation with the filter's estimates, the coning correction,
    the exact rotation compensation and the sculling term, and the segment factorisation
    ``q(k) = q_n^k Q(k)`` of :mod:`schedopt.sim.strapdown` with its precomputed
    velocity matrices. Differences to the reference are rounding only: sums over
    samples run in sample order rather than in blocks, the quantiser carries its
    remainder sample by sample, and ``sin``/``cos`` come from the C library rather
    than NumPy's vector routines.
Noise
    numba's support of :class:`numpy.random.Generator` draws the very numbers NumPy
    draws from the same bit generator (it advances the same state), so every run keeps
    its streams of :func:`schedopt.sim.truth.run_streams` and its white-noise and
    Gauss-Markov normals are NumPy's, in the same order (six per sample, gyro x, y, z
    then accelerometer x, y, z).
Runs are independent
    Each run is one loop over its own samples (no arithmetic across runs, no fast-math
    reassociation), so a run's numbers never depend on which runs share a call, a
    chunk or a process.

Compilation happens on the first call in a fresh environment and is cached on disk
(``cache=True``, next to this module); see :data:`COMPILE_NOTE`. Under a command's
interrupt handlers a cold cache is filled by a child process (``schedopt._jit``), so
that a signal never waits for the compiler.
"""

import os
import signal
import threading
from contextlib import contextmanager

import numpy as np
from numba import njit, typed

from .. import _jit

#: What a first call costs (measured on a 2-core Xeon VM under load: 4.5 s compile, 0.7 s cache load).
COMPILE_NOTE = ("the kernel compiles on the first simulation in a fresh environment "
                "(about 5 s, once) and loads from numba's on-disk cache afterwards (under 1 s)")

#: Runs times samples handled by one kernel call at most, so that a call returns to Python
#: (interrupt checks, progress) every few tens of milliseconds (at 30-150 ns per sample
#: and run). Calls are cut by runs, at segment boundaries and, in the coarse period, by
#: samples; only a single mechanisation segment longer than this is not cut.
CALL_SAMPLES = 1 << 18

# Per-run constants ``const`` (24, R): gyro drift (3) [rad/s], accelerometer bias (3)
# [m/s^2], gyro and accelerometer matrices dK + dG (9 each, row by row) [-].
# Common parameters ``params`` (21,) and flags ``flags`` (4,), at these offsets:
_P_DT, _P_NOISE, _P_PHI, _P_DRIVE, _P_QUANT = 0, 1, 7, 13, 19      # [s], noise, GM phi, GM drive, quanta
_F_WHITE, _F_MARKOV, _F_GYRO_MAT, _F_ACCEL_MAT = 0, 1, 2, 3


_HELD = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _signals_held():
    """Handle SIGINT and SIGTERM when the block ends instead of inside it.

    A Python signal handler that raises (KeyboardInterrupt, or
    :class:`schedopt._interrupt.Interrupted`) while numba runs Python code on its way
    into compiled code (building a typed list, boxing an argument) leaves numba's state
    broken and can crash the process. Inside the block a signal is only recorded; the
    handler in force is then called as the block ends, in plain Python. The block is
    short: a list of generators, or one kernel call (:data:`CALL_SAMPLES`).
    """
    if threading.current_thread() is not threading.main_thread() \
            or any(signal.getsignal(s) is None for s in _HELD):    # a handler Python cannot restore
        yield
        return
    pending = []
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in _HELD}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if pending:
            s = pending[0]
            h = old[s]
            if callable(h):
                h(s, None)
            elif h == signal.SIG_DFL:
                os.kill(os.getpid(), s)          # what the signal would have done


def _call(*args):
    _jit.prepare("simulator")          # compile (or load) with signals free: it may take seconds
    with _signals_held():
        _kernel(*args)


class ImuArrays:
    """The state of an :class:`~schedopt.sim.truth.ImuSource` in the kernels' layout.

    The compiled path advances the source's Gauss-Markov state and quantiser remainders
    in place (``src.markov``, ``src.residual``) and draws from its generators, so the
    source must not also be read with :meth:`~schedopt.sim.truth.ImuSource.next`.

    Parameters
    ----------
    src : ImuSource
        Source of a chunk of ``R`` runs.
    ideal : IdealIncrements
        Its ideal increments.
    """

    def __init__(self, src, ideal):
        e = src.e
        r = src.runs
        self.src = src
        self.runs = r
        self.ideal_dtheta = np.ascontiguousarray(ideal.dtheta, dtype=float)    # (N, 3)
        self.ideal_dvel = np.ascontiguousarray(ideal.dvel, dtype=float)
        self.const = np.ascontiguousarray(np.concatenate(
            [e.gyro_bias, e.accel_bias, e.gyro_matrix.reshape(9, r), e.accel_matrix.reshape(9, r)]))
        drive = src.markov_sd * np.sqrt(1.0 - src.markov_phi ** 2)
        self.params = np.concatenate([[src.dt], src.noise_sd, src.markov_phi, drive, src.quantum])
        self.flags = np.array([src.use_white, src.use_markov, src.use_gyro_matrix, src.use_accel_matrix],
                              dtype=np.int64)
        src.markov = np.ascontiguousarray(src.markov, dtype=float)
        src.residual = np.ascontiguousarray(src.residual, dtype=float)
        with _signals_held():
            self.white = typed.List(src.white_rngs)
            self.drive = typed.List(src.markov_rngs)

    def _claim(self, n):
        src = self.src
        if src._white[0] is not None or src._drive[0] is not None:
            raise RuntimeError("an ImuSource read with next() cannot also feed the compiled kernels")
        k0 = src.pos
        if k0 + n > self.ideal_dtheta.shape[0]:
            raise ValueError("the IMU source ran past the end of the alignment")
        src.pos = k0 + n
        return k0

    @property
    def args(self):
        """The IMU-model arguments of the kernel."""
        s = self.src
        return (self.ideal_dtheta, self.ideal_dvel, self.params, self.flags, self.const, s.markov, s.residual,
                self.white, self.drive)


def run_ranges(runs, samples):
    """Run ranges ``[(r0, r1), ...]`` whose calls over ``samples`` samples each stay
    within :data:`CALL_SAMPLES` (at least one run per call)."""
    per = max(1, CALL_SAMPLES // max(1, int(samples)))
    return [(a, min(runs, a + per)) for a in range(0, runs, per)]



def imu_output(arrays, n, check=None):
    """The next ``n`` IMU samples of every run, as :meth:`ImuSource.next` gives them.

    Parameters
    ----------
    arrays : ImuArrays
    n : int
        Samples [-].
    check : callable, optional
        Called between kernel calls (interrupt check).

    Returns
    -------
    dtheta, dvel : ndarray, shape (3, n, R)
        [rad], [m/s]
    """
    k0 = arrays._claim(n)
    out = np.empty((3, n, arrays.runs)), np.empty((3, n, arrays.runs))
    nav = _Idle(arrays.runs, n)
    for r0, r1 in run_ranges(arrays.runs, n):
        _call(_SOURCE_MODEL, _SINK_OUTPUT, r0, r1, k0, *arrays.args, *_NO_INPUT, *_NO_COMPENSATION,
              *nav.args, *out)
        if check is not None:
            check()
    return out


def imu_sums(arrays, n, check=None):
    """Sums of the next ``n`` IMU samples of every run, and the last sample.

    Parameters
    ----------
    arrays : ImuArrays
    n : int
        Samples [-].
    check : callable, optional
        Called between kernel calls (interrupt check).

    Returns
    -------
    sum_dtheta, sum_dvel, last_dtheta, last_dvel : ndarray, shape (3, R)
        [rad], [m/s]; sums in sample order.
    """
    k0 = arrays._claim(n)
    r = arrays.runs
    sums = np.zeros((3, 1, r)), np.zeros((3, 1, r))
    prev = np.zeros((3, r)), np.zeros((3, r))
    # The kernel adds to the sums it is given: a long period goes in pieces of samples.
    for a in range(0, n, CALL_SAMPLES):
        b = min(n, a + CALL_SAMPLES)
        nav = _Idle(r, b - a, prev)
        for r0, r1 in run_ranges(r, b - a):
            _call(_SOURCE_MODEL, _SINK_SUMS, r0, r1, k0 + a, *arrays.args, *_NO_INPUT, *_NO_COMPENSATION,
                  *nav.args, *sums)
            if check is not None:
                check()
    return sums[0][:, 0], sums[1][:, 0], prev[0], prev[1]


class Compensation:
    """Filter estimates that compensate the raw IMU output before navigation.

    Parameters
    ----------
    gyro_bias, accel_bias : ndarray (3, R)
        Estimated drift [rad/s] and bias [m/s^2] (subtracted times ``dt``).
    gyro_scale, accel_scale : ndarray (3, R), optional
        Estimated scale factors [-] (the output is divided by ``1 + k``).
    gyro_inverse, accel_inverse : ndarray (R, 3, 3), optional
        ``(I + dK + dM)^-1`` of the estimated sensor matrices [-]; take precedence over
        the scale factors.
    """

    def __init__(self, gyro_bias, accel_bias, gyro_scale=None, accel_scale=None, gyro_inverse=None,
                 accel_inverse=None):
        mode = 2 if gyro_inverse is not None else (1 if gyro_scale is not None else 0)
        f = np.ascontiguousarray
        self.args = (mode, f(gyro_bias, dtype=float), f(accel_bias, dtype=float),
                     _NO_SCALE if gyro_scale is None else f(gyro_scale, dtype=float),
                     _NO_SCALE if accel_scale is None else f(accel_scale, dtype=float),
                     _NO_MATRIX if gyro_inverse is None else f(gyro_inverse, dtype=float),
                     _NO_MATRIX if accel_inverse is None else f(accel_inverse, dtype=float))


class _Idle:
    """Navigation arguments of a call that does not navigate: one segment of ``n``
    samples, and the last sample's increments in ``prev`` (two arrays (3, runs))."""

    def __init__(self, runs, n, prev=None):
        self.prev_th, self.prev_dv = prev if prev is not None else (np.zeros((3, runs)), np.zeros((3, runs)))
        frames = (np.array([0, n], dtype=np.int64), np.zeros((1, 4)), np.zeros((1, 3, 3)), np.zeros((1, 3)),
                  np.zeros((1, 3, 3)))
        self.args = frames + (np.zeros((4, 1)), np.zeros((3, 1)), self.prev_th, self.prev_dv)


def navigate_imu(arrays, frames, comp, q, v, prev_th, prev_dv, check=None):
    """Draw, compensate and navigate the next samples of every run, in place.

    Parameters
    ----------
    arrays : ImuArrays
    frames : IntervalFrames
        Segments of the samples to run (:func:`schedopt.sim.strapdown.interval_frames`).
    comp : Compensation
    q : ndarray (4, R)
        ``q_ns``, replaced by its value at the end.
    v : ndarray (3, R)
        Velocity [m/s], replaced likewise.
    prev_th, prev_dv : ndarray (3, R)
        Compensated increments of the sample before [rad], [m/s], replaced by the last ones.
    check : callable, optional
        Called between kernel calls (interrupt check).
    """
    k0 = arrays._claim(frames.n)
    for a in (q, v, prev_th, prev_dv):
        if not (a.flags.c_contiguous and a.dtype == np.float64):
            raise ValueError("navigation state arrays must be C-contiguous float64 (updated in place)")
    # A segment starts from the state the one before stored, so groups of segments (a
    # long filter interval) and ranges of runs can go to separate calls.
    for seg_args, first in _segment_groups(frames):
        for r0, r1 in run_ranges(arrays.runs, seg_args[0][-1]):
            _call(_SOURCE_MODEL, _SINK_NAVIGATE, r0, r1, k0 + first, *arrays.args, *_NO_INPUT, *comp.args,
                  *seg_args, q, v, prev_th, prev_dv, *_NO_OUTPUT)
            if check is not None:
                check()


def _segment_groups(frames):
    """``(frame arrays, first sample)`` of consecutive groups of whole segments, each of
    at most :data:`CALL_SAMPLES` samples (or a single segment)."""
    ends, qf, vt, vg, vm = frames.args
    out = []
    s0 = 0
    n_seg = len(ends) - 1
    while s0 < n_seg:
        s1 = s0 + 1
        while s1 < n_seg and ends[s1 + 1] - ends[s0] <= CALL_SAMPLES:
            s1 += 1
        a, b = ends[s0], ends[s1]
        out.append(((ends[s0:s1 + 1] - a, qf[s0:s1], vt[s0:s1], vg[s0:s1], vm[a:b]), int(a)))
        s0 = s1
    return out


def navigate_increments(q, v, dtheta, dvel, prev_th, prev_dv, frames):
    """Compiled counterpart of :func:`schedopt.sim.strapdown.navigate` over given increments.

    Parameters
    ----------
    q : ndarray (4, R)
        ``q_ns`` at the start.
    v : ndarray (3, R)
        Velocity at the start [m/s].
    dtheta, dvel : ndarray (3, n, R)
        Compensated angle [rad] and velocity [m/s] increments.
    prev_th, prev_dv : ndarray (3, R)
        Increments of the sample before [rad], [m/s].
    frames : IntervalFrames
        From :func:`schedopt.sim.strapdown.interval_frames` (several segments allowed).

    Returns
    -------
    q, v : ndarray (4, R), (3, R)
        Normalised ``q_ns`` and velocity [m/s] at the end.
    """
    q = np.array(q, dtype=float, order="C")
    v = np.array(v, dtype=float, order="C")
    pt = np.array(prev_th, dtype=float, order="C")
    pv = np.array(prev_dv, dtype=float, order="C")
    given = np.ascontiguousarray(dtheta, dtype=float), np.ascontiguousarray(dvel, dtype=float)
    runs = q.shape[1]
    comp = Compensation(np.zeros((3, runs)), np.zeros((3, runs)))
    _call(_SOURCE_GIVEN, _SINK_NAVIGATE, 0, runs, 0, *_no_model(), *given, *comp.args, *frames.args,
          q, v, pt, pv, *_NO_OUTPUT)
    return q, v


def _given_model(dt):
    """IMU-model arguments of a call on given increments: only the sample interval ``dt``
    [s] is used (the compensation removes ``bias * dt``)."""
    key = float(dt)
    args = _GIVEN_MODELS.get(key)
    if args is None:
        base = _no_model()
        params = base[2].copy()
        params[_P_DT] = key
        args = _GIVEN_MODELS[key] = base[:2] + (params,) + base[3:]
    return args


_GIVEN_MODELS = {}


def given_sums(dtheta, dvel, sum_dtheta, sum_dvel, last_dtheta, last_dvel):
    """Add given increments to running sums in sample order (the order of :func:`imu_sums`).

    Parameters
    ----------
    dtheta, dvel : ndarray (3, n, R)
        Increments [rad], [m/s].
    sum_dtheta, sum_dvel : ndarray (3, R)
        Running sums, added to in place (C-contiguous float64).
    last_dtheta, last_dvel : ndarray (3, R)
        Replaced by the last sample's increments.
    """
    n, runs = dtheta.shape[1], dtheta.shape[2]
    for a in (sum_dtheta, sum_dvel, last_dtheta, last_dvel):
        if not (a.flags.c_contiguous and a.dtype == np.float64):
            raise ValueError("sum arrays must be C-contiguous float64 (updated in place)")
    given = np.ascontiguousarray(dtheta, dtype=float), np.ascontiguousarray(dvel, dtype=float)
    nav = _Idle(runs, n, (last_dtheta, last_dvel))
    sums = sum_dtheta.reshape(3, 1, runs), sum_dvel.reshape(3, 1, runs)
    _call(_SOURCE_GIVEN, _SINK_SUMS, 0, runs, 0, *_given_model(1.0), *given, *_NO_COMPENSATION, *nav.args, *sums)


def navigate_given(dtheta, dvel, dt, frames, comp, q, v, prev_th, prev_dv):
    """Compensate and navigate given increments in place (recorded data): the arithmetic
    of :func:`navigate_imu` with the IMU model's output replaced by ``dtheta, dvel``.

    Parameters
    ----------
    dtheta, dvel : ndarray (3, n, R)
        Raw increments [rad], [m/s].
    dt : float
        Sample interval [s].
    frames : IntervalFrames
        Segments of the ``n`` samples.
    comp : Compensation
    q, v, prev_th, prev_dv : ndarray
        As for :func:`navigate_imu`, replaced by their values at the end.
    """
    for a in (q, v, prev_th, prev_dv):
        if not (a.flags.c_contiguous and a.dtype == np.float64):
            raise ValueError("navigation state arrays must be C-contiguous float64 (updated in place)")
    th = np.ascontiguousarray(dtheta, dtype=float)
    dv = np.ascontiguousarray(dvel, dtype=float)
    runs = q.shape[1]
    model = _given_model(dt)
    for seg_args, first in _segment_groups(frames):
        n = seg_args[0][-1]
        part = (th, dv) if n == th.shape[1] else (np.ascontiguousarray(th[:, first:first + n]),
                                                   np.ascontiguousarray(dv[:, first:first + n]))
        _call(_SOURCE_GIVEN, _SINK_NAVIGATE, 0, runs, 0, *model, *part, *comp.args, *seg_args, q, v, prev_th,
              prev_dv, *_NO_OUTPUT)


_SOURCE_MODEL, _SOURCE_GIVEN = 0, 1
_SINK_OUTPUT, _SINK_SUMS, _SINK_NAVIGATE = 0, 1, 2
_NO_INPUT = (np.zeros((3, 1, 1)), np.zeros((3, 1, 1)))
_NO_OUTPUT = (np.zeros((3, 1, 1)), np.zeros((3, 1, 1)))
_NO_SCALE = np.zeros((3, 1))
_NO_MATRIX = np.zeros((1, 3, 3))
_NO_COMPENSATION = (0, _NO_SCALE, _NO_SCALE, _NO_SCALE, _NO_SCALE, _NO_MATRIX, _NO_MATRIX)


def _no_model():
    """IMU-model arguments of a call that does not use the model."""
    with _signals_held():
        gens = typed.List([np.random.default_rng(0)])
    return (np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(21), np.zeros(4, dtype=np.int64), np.zeros((24, 1)),
            np.zeros((6, 1)), np.zeros((6, 1)), gens, gens)


def dispatcher():
    """The numba dispatcher of the kernel (for :mod:`schedopt._jit`).

    Returns
    -------
    numba dispatcher
    """
    return _kernel


def warm():
    """Compile the kernel (or load it from the cache) with the argument types that
    :func:`schedopt.sim.simulate` passes, on one dummy sample."""
    _kernel(_SOURCE_MODEL, _SINK_SUMS, 0, 1, 0, *_no_model(), *_NO_INPUT, *_NO_COMPENSATION, *_Idle(1, 1).args,
            np.zeros((3, 1, 1)), np.zeros((3, 1, 1)))


# -- kernel -----------------------------------------------------------------------------
# One driver holds every per-sample loop: arrays and generators handed to a helper cost
# an atomic reference-count pair per call (several per sample), so the helpers below take
# and return scalars only.

@njit(cache=True, inline="always")
def _quantise(s0, s1, s2, quantum):
    """Whole quanta of the running sums ``s`` and what is left of them."""
    o0 = quantum * np.rint(s0 / quantum)
    o1 = quantum * np.rint(s1 / quantum)
    o2 = quantum * np.rint(s2 / quantum)
    return o0, o1, o2, s0 - o0, s1 - o1, s2 - o2


@njit(cache=True, inline="always")
def _rotation_coefficients(a2):
    """``(1 - cos a) / a^2`` and ``(1 - sin a / a) / a^2`` (series below 0.02 rad, as in strapdown)."""
    if a2 < 4e-4:
        c1 = 0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0 - a2 / 40320.0))
        c2 = 1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0 - a2 / 362880.0))
        return c1, c2
    a = np.sqrt(a2)
    return (1.0 - np.cos(a)) / (a * a), (1.0 - np.sin(a) / a) / (a * a)


@njit(cache=True, inline="always")
def _step(t0, t1, t2, d0, d1, d2, pt0, pt1, pt2, pv0, pv1, pv2, w, x, y, z):
    """One sample of the segment recursion of :func:`schedopt.sim.strapdown.navigate`.

    Returns ``Q(k+1) = Q(k) * q_b(phi_k)`` and ``C(Q(k)) u_k`` (the compensated velocity
    increment, rotated)."""
    # Coning: phi = dtheta + dtheta_prev x dtheta / 12.
    f0 = t0 + (pt1 * t2 - pt2 * t1) / 12.0
    f1 = t1 + (pt2 * t0 - pt0 * t2) / 12.0
    f2 = t2 + (pt0 * t1 - pt1 * t0) / 12.0
    c1, c2 = _rotation_coefficients(t0 * t0 + t1 * t1 + t2 * t2)
    x0 = t1 * d2 - t2 * d1                                   # dtheta x dv
    x1 = t2 * d0 - t0 * d2
    x2 = t0 * d1 - t1 * d0
    y0 = t1 * x2 - t2 * x1                                   # dtheta x (dtheta x dv)
    y1 = t2 * x0 - t0 * x2
    y2 = t0 * x1 - t1 * x0
    # Sculling: (dtheta_prev x dv + dv_prev x dtheta) / 12.
    s0 = (pt1 * d2 - pt2 * d1) + (pv1 * t2 - pv2 * t1)
    s1 = (pt2 * d0 - pt0 * d2) + (pv2 * t0 - pv0 * t2)
    s2 = (pt0 * d1 - pt1 * d0) + (pv0 * t1 - pv1 * t0)
    u0 = d0 + c1 * x0 + c2 * y0 + s0 / 12.0
    u1 = d1 + c1 * x1 + c2 * y1 + s1 / 12.0
    u2 = d2 + c1 * x2 + c2 * y2 + s2 / 12.0
    r0 = (1 - 2 * (y * y + z * z)) * u0 + 2 * (x * y - w * z) * u1 + 2 * (x * z + w * y) * u2
    r1 = 2 * (x * y + w * z) * u0 + (1 - 2 * (x * x + z * z)) * u1 + 2 * (y * z - w * x) * u2
    r2 = 2 * (x * z - w * y) * u0 + 2 * (y * z + w * x) * u1 + (1 - 2 * (x * x + y * y)) * u2
    # q_b(phi), with the series of sin(a/2)/a below 1e-4 rad.
    a2 = f0 * f0 + f1 * f1 + f2 * f2
    a = np.sqrt(a2)
    if a < 1e-4:
        kk = 0.5 - a2 / 48.0
    else:
        kk = np.sin(0.5 * a) / a
    b0, b1, b2, b3 = np.cos(0.5 * a), kk * f0, kk * f1, kk * f2
    return (b0 * w - b1 * x - b2 * y - b3 * z,
            b1 * w + b0 * x + b3 * y - b2 * z,
            b2 * w - b3 * x + b0 * y + b1 * z,
            b3 * w + b2 * x - b1 * y + b0 * z,
            r0, r1, r2)


@njit(cache=True, inline="always")
def _frame_times(p0, p1, p2, p3, w, x, y, z):
    """``q_n^b * Q(b)``, normalised."""
    e0 = p0 * w - p1 * x - p2 * y - p3 * z
    e1 = p0 * x + p1 * w + p2 * z - p3 * y
    e2 = p0 * y - p1 * z + p2 * w + p3 * x
    e3 = p0 * z + p1 * y - p2 * x + p3 * w
    nrm = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
    return e0 / nrm, e1 / nrm, e2 / nrm, e3 / nrm


@njit(cache=True)
def _kernel(source, sink, r0, r1, k0,
            ith, idv, p, fl, const, markov, residual, white, drive,
            dth_in, dv_in,
            mode, eps_hat, nab_hat, kg_hat, ka_hat, gyro_inv, accel_inv,
            seg_ends, q_frames, vel_trans, vel_grav, vel_mats, q, v, prev_th, prev_dv,
            out_th, out_dv):
    """Samples ``k0 + [0, seg_ends[-1])`` of runs ``[r0, r1)``.

    ``source``: the IMU model of the ideal increments (0) or given increments (1).
    ``sink``: write the output to ``out_*`` (0), add it to ``out_*[:, 0]`` (1, with the
    last sample in ``prev_*``), or compensate and navigate (2).
    """
    dt = p[_P_DT]
    use_white = fl[_F_WHITE] != 0
    use_markov = fl[_F_MARKOV] != 0
    use_gm = fl[_F_GYRO_MAT] != 0
    use_am = fl[_F_ACCEL_MAT] != 0
    qg, qa = p[_P_QUANT], p[_P_QUANT + 1]
    sd = p[_P_NOISE:_P_NOISE + 6]
    phi = p[_P_PHI:_P_PHI + 6]
    dc = p[_P_DRIVE:_P_DRIVE + 6]
    c = np.zeros(24)
    mk = np.zeros(6)
    rs = np.zeros(6)
    gi = np.zeros((3, 3))
    ai = np.zeros((3, 3))
    for r in range(r0, r1):
        if source == 0:
            for i in range(24):
                c[i] = const[i, r]
            for i in range(6):
                mk[i] = markov[i, r]
                rs[i] = residual[i, r]
            gw = white[r]
            gd = drive[r]
        e0 = e1 = e2 = n0 = n1 = n2 = 0.0
        kg0 = kg1 = kg2 = ka0 = ka1 = ka2 = 1.0
        if sink == 2:
            e0, e1, e2 = eps_hat[0, r] * dt, eps_hat[1, r] * dt, eps_hat[2, r] * dt
            n0, n1, n2 = nab_hat[0, r] * dt, nab_hat[1, r] * dt, nab_hat[2, r] * dt
            if mode == 1:
                kg0, kg1, kg2 = 1.0 + kg_hat[0, r], 1.0 + kg_hat[1, r], 1.0 + kg_hat[2, r]
                ka0, ka1, ka2 = 1.0 + ka_hat[0, r], 1.0 + ka_hat[1, r], 1.0 + ka_hat[2, r]
            elif mode == 2:
                for i in range(3):
                    for m in range(3):
                        gi[i, m] = gyro_inv[r, i, m]
                        ai[i, m] = accel_inv[r, i, m]
            w, x, y, z = q[0, r], q[1, r], q[2, r], q[3, r]
            va0, va1, va2 = v[0, r], v[1, r], v[2, r]
        else:
            w, x, y, z = 1.0, 0.0, 0.0, 0.0
            va0 = va1 = va2 = 0.0
        pt0, pt1, pt2 = prev_th[0, r], prev_th[1, r], prev_th[2, r]
        pv0, pv1, pv2 = prev_dv[0, r], prev_dv[1, r], prev_dv[2, r]
        if sink == 1:
            a0, a1, a2 = out_th[0, 0, r], out_th[1, 0, r], out_th[2, 0, r]
            b0, b1, b2 = out_dv[0, 0, r], out_dv[1, 0, r], out_dv[2, 0, r]
        else:
            a0 = a1 = a2 = b0 = b1 = b2 = 0.0
        for s in range(len(seg_ends) - 1):
            acc0 = acc1 = acc2 = 0.0
            for j in range(seg_ends[s], seg_ends[s + 1]):
                # -- IMU output of the sample (the error model of truth.ImuSource) --
                if source == 1:
                    t0, t1, t2 = dth_in[0, j, r], dth_in[1, j, r], dth_in[2, j, r]
                    d0, d1, d2 = dv_in[0, j, r], dv_in[1, j, r], dv_in[2, j, r]
                else:
                    k = k0 + j
                    i0, i1, i2 = ith[k, 0], ith[k, 1], ith[k, 2]
                    j0, j1, j2 = idv[k, 0], idv[k, 1], idv[k, 2]
                    t0, t1, t2 = i0 + c[0] * dt, i1 + c[1] * dt, i2 + c[2] * dt
                    d0, d1, d2 = j0 + c[3] * dt, j1 + c[4] * dt, j2 + c[5] * dt
                    if use_gm:
                        t0 = t0 + (c[6] * i0 + c[7] * i1 + c[8] * i2)
                        t1 = t1 + (c[9] * i0 + c[10] * i1 + c[11] * i2)
                        t2 = t2 + (c[12] * i0 + c[13] * i1 + c[14] * i2)
                    if use_am:
                        d0 = d0 + (c[15] * j0 + c[16] * j1 + c[17] * j2)
                        d1 = d1 + (c[18] * j0 + c[19] * j1 + c[20] * j2)
                        d2 = d2 + (c[21] * j0 + c[22] * j1 + c[23] * j2)
                    if use_white:
                        t0 = t0 + sd[0] * gw.standard_normal()
                        t1 = t1 + sd[1] * gw.standard_normal()
                        t2 = t2 + sd[2] * gw.standard_normal()
                        d0 = d0 + sd[3] * gw.standard_normal()
                        d1 = d1 + sd[4] * gw.standard_normal()
                        d2 = d2 + sd[5] * gw.standard_normal()
                    if use_markov:
                        for i in range(6):
                            # b_k = phi b_(k-1) + c w_k, held over the sample.
                            mk[i] = dc[i] * gd.standard_normal() + phi[i] * mk[i]
                        t0, t1, t2 = t0 + mk[0] * dt, t1 + mk[1] * dt, t2 + mk[2] * dt
                        d0, d1, d2 = d0 + mk[3] * dt, d1 + mk[4] * dt, d2 + mk[5] * dt
                    if qg > 0.0:
                        # The counter outputs whole quanta and keeps what it has not yet output.
                        t0, t1, t2, rs[0], rs[1], rs[2] = _quantise(rs[0] + t0, rs[1] + t1, rs[2] + t2, qg)
                    if qa > 0.0:
                        d0, d1, d2, rs[3], rs[4], rs[5] = _quantise(rs[3] + d0, rs[4] + d1, rs[5] + d2, qa)
                # -- what the call does with it --
                if sink == 0:
                    out_th[0, j, r], out_th[1, j, r], out_th[2, j, r] = t0, t1, t2
                    out_dv[0, j, r], out_dv[1, j, r], out_dv[2, j, r] = d0, d1, d2
                elif sink == 1:
                    a0 += t0
                    a1 += t1
                    a2 += t2
                    b0 += d0
                    b1 += d1
                    b2 += d2
                else:
                    t0, t1, t2 = t0 - e0, t1 - e1, t2 - e2
                    d0, d1, d2 = d0 - n0, d1 - n1, d2 - n2
                    if mode == 2:
                        t0, t1, t2 = (gi[0, 0] * t0 + gi[0, 1] * t1 + gi[0, 2] * t2,
                                      gi[1, 0] * t0 + gi[1, 1] * t1 + gi[1, 2] * t2,
                                      gi[2, 0] * t0 + gi[2, 1] * t1 + gi[2, 2] * t2)
                        d0, d1, d2 = (ai[0, 0] * d0 + ai[0, 1] * d1 + ai[0, 2] * d2,
                                      ai[1, 0] * d0 + ai[1, 1] * d1 + ai[1, 2] * d2,
                                      ai[2, 0] * d0 + ai[2, 1] * d1 + ai[2, 2] * d2)
                    elif mode == 1:
                        t0, t1, t2 = t0 / kg0, t1 / kg1, t2 / kg2
                        d0, d1, d2 = d0 / ka0, d1 / ka1, d2 / ka2
                    w, x, y, z, u0, u1, u2 = _step(t0, t1, t2, d0, d1, d2, pt0, pt1, pt2, pv0, pv1, pv2,
                                                   w, x, y, z)
                    # Running sum of A^(b-1-j) C_half C(q_n^j) C(Q(j)) u_j (sample order).
                    acc0 += vel_mats[j, 0, 0] * u0 + vel_mats[j, 0, 1] * u1 + vel_mats[j, 0, 2] * u2
                    acc1 += vel_mats[j, 1, 0] * u0 + vel_mats[j, 1, 1] * u1 + vel_mats[j, 1, 2] * u2
                    acc2 += vel_mats[j, 2, 0] * u0 + vel_mats[j, 2, 1] * u1 + vel_mats[j, 2, 2] * u2
                pt0, pt1, pt2, pv0, pv1, pv2 = t0, t1, t2, d0, d1, d2
            if sink == 2:
                m = vel_trans
                va0, va1, va2 = (m[s, 0, 0] * va0 + m[s, 0, 1] * va1 + m[s, 0, 2] * va2 + vel_grav[s, 0] + acc0,
                                 m[s, 1, 0] * va0 + m[s, 1, 1] * va1 + m[s, 1, 2] * va2 + vel_grav[s, 1] + acc1,
                                 m[s, 2, 0] * va0 + m[s, 2, 1] * va1 + m[s, 2, 2] * va2 + vel_grav[s, 2] + acc2)
                w, x, y, z = _frame_times(q_frames[s, 0], q_frames[s, 1], q_frames[s, 2], q_frames[s, 3],
                                          w, x, y, z)
        if sink == 2:
            q[0, r], q[1, r], q[2, r], q[3, r] = w, x, y, z
            v[0, r], v[1, r], v[2, r] = va0, va1, va2
        elif sink == 1:
            out_th[0, 0, r], out_th[1, 0, r], out_th[2, 0, r] = a0, a1, a2
            out_dv[0, 0, r], out_dv[1, 0, r], out_dv[2, 0, r] = b0, b1, b2
        prev_th[0, r], prev_th[1, r], prev_th[2, r] = pt0, pt1, pt2
        prev_dv[0, r], prev_dv[1, r], prev_dv[2, r] = pv0, pv1, pv2
        if source == 0:
            for i in range(6):
                markov[i, r] = mk[i]
                residual[i, r] = rs[i]
