"""Strapdown mechanisation on the static base, vectorised over runs.

Attitude
    The quaternion ``q_ns`` (``C_s^n``) is updated at the IMU rate::

        q(k+1) = q_n(-w_in^n dt) * q(k) * q_b(phi_k),
        phi_k  = dtheta_k + dtheta_{k-1} x dtheta_k / 12        (coning correction)

    with ``w_in^n = w_ie^n``: the position is known and fixed, so the transport rate is
    zero. The navigation-frame factor is the same for every sample, so within a segment of
    ``b`` samples ``q(k) = q_n^k * Q(k)`` where only ``Q(k+1) = Q(k) * q_b(phi_k)`` is a
    recursion (one 4x4 product per sample, done for all runs at once); ``q_n^k`` is
    applied in closed form.
Velocity
    ``v(k+1) = A v(k) + C_{n(k)}^{n(k+1/2)} C_s^n(k) (dv_k + rot_k + scul_k) + g^n dt`` with
    the rotation compensation in its exact form
    ``rot = (1 - cos a)/a^2 dtheta x dv + (1 - sin a / a)/a^2 dtheta x (dtheta x dv)``
    (``a = |dtheta|``; the second term, ``dtheta x (dtheta x dv) / 6`` to leading order,
    removes the error of ``dtheta x dv / 2`` alone in a steady rotation, about 1e-6 m/s
    over a 180 deg flip), the sculling term ``(dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12``
    and ``A = exp(-2 [w_ie^n x] dt)`` (Coriolis). The recursion is linear, so the velocity
    at the end of a segment is a sum over its samples with precomputed matrices.

Layout: component first, run axis last, e.g. increments ``(3, b, R)``, quaternions
``(4, R)`` (scalar first, Hamilton product, as :mod:`schedopt.rotation`).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..rotation import mat_from_rotvec, quat_from_rotvec


def cross(a, b):
    """Cross product of component-first arrays ``(3, ...)``.

    Parameters
    ----------
    a, b : ndarray (3, ...)
        Vectors, components on the first axis (the other axes broadcast) [any unit].

    Returns
    -------
    ndarray (3, ...)
        ``a x b`` [unit of ``a`` times unit of ``b``].
    """
    return np.stack([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def quat_from_rotvec_c(rv):
    """Quaternion ``(4, ...)`` of component-first rotation vectors ``(3, ...)`` [rad].

    Parameters
    ----------
    rv : ndarray (3, ...)
        Rotation vectors [rad].

    Returns
    -------
    ndarray (4, ...)
        Unit quaternions, scalar first [-].
    """
    a2 = rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]
    a = np.sqrt(a2)
    small = a < 1e-4
    # Series below 1e-4 rad: sin(a/2)/a loses digits there.
    k = np.where(small, 0.5 - a2 / 48.0, np.sin(0.5 * a) / np.where(small, 1.0, a))
    return np.stack([np.cos(0.5 * a), k * rv[0], k * rv[1], k * rv[2]])


def quat_multiply_c(p, q):
    """Hamilton product ``p * q`` of component-first quaternions ``(4, ...)``.

    Parameters
    ----------
    p, q : ndarray (4, ...)
        Quaternions, scalar first (the other axes broadcast) [-].

    Returns
    -------
    ndarray (4, ...)
        ``p * q``, scalar first [-].
    """
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return np.stack([p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
                     p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
                     p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
                     p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0])


def quat_normalise_c(q):
    """Unit quaternions ``(4, ...)`` (removes the slow norm drift of long products).

    Parameters
    ----------
    q : ndarray (4, ...)
        Quaternions, scalar first [-].

    Returns
    -------
    ndarray (4, ...)
        ``q / |q|`` [-].
    """
    return q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def mat_from_quat_c(q):
    """DCM ``(3, 3, ...)`` of a unit quaternion ``(4, ...)``.

    Parameters
    ----------
    q : ndarray (4, ...)
        Unit quaternions, scalar first (``q_ab``) [-].

    Returns
    -------
    ndarray (3, 3, ...)
        Direction cosine matrices ``mat_ab`` [-], matrix axes first.
    """
    w, x, y, z = q
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])])


def _rotation_coefficients(a2):
    """``(1 - cos a) / a^2`` and ``(1 - sin a / a) / a^2`` of the squared angle ``a2``."""
    # Series to a^6 below 0.02 rad (truncation < 1e-20; the closed forms cancel digits there).
    c1 = 0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0 - a2 / 40320.0))
    c2 = 1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0 - a2 / 362880.0))
    if a2.max(initial=0.0) < 4e-4:
        return c1, c2
    a = np.sqrt(a2)
    small = a < 0.02
    safe = np.where(small, 1.0, a)
    c1 = np.where(small, c1, (1.0 - np.cos(safe)) / (safe * safe))
    c2 = np.where(small, c2, (1.0 - np.sin(safe) / safe) / (safe * safe))
    return c1, c2


def _right_matrix(b):
    """``M(b)`` (4, 4, ...) with ``p * b = M(b) p`` for quaternions ``(4, ...)``."""
    b0, b1, b2, b3 = b
    return np.stack([np.stack([b0, -b1, -b2, -b3]),
                     np.stack([b1, b0, b3, -b2]),
                     np.stack([b2, -b3, b0, b1]),
                     np.stack([b3, b2, -b1, b0])])


@dataclass(frozen=True)
class SegmentFrame:
    """Navigation-frame constants of a segment of ``b`` samples (common to all runs).

    Parameters
    ----------
    q_frame : ndarray (4,)
        ``q_n^b``: turn of the navigation frame over the segment [-].
    vel_matrices : ndarray (3, 3, b)
        ``A^(b-1-j) C_{n(j)}^{n(j+1/2)} C(q_n^j)``: maps the rotated increment of sample
        ``j`` to the velocity at the segment end [-] (rotations).
    vel_transition : ndarray (3, 3)
        ``A^b`` [-] (a rotation).
    vel_gravity : ndarray (3,)
        ``sum_j A^(b-1-j) g^n dt`` [m/s].
    """

    q_frame: np.ndarray
    vel_matrices: np.ndarray
    vel_transition: np.ndarray
    vel_gravity: np.ndarray


@lru_cache(maxsize=64)
def _frame_cached(b, dt, rate, gravity):
    w = np.array(rate)
    g = np.array(gravity)
    j = np.arange(b)
    c_n = mat_from_rotvec(-w[None, :] * (j[:, None] * dt))                 # C_{n(0)}^{n(j)}
    half = mat_from_rotvec(-0.5 * w * dt)                                   # C_{n(j)}^{n(j+1/2)}
    a_pow = mat_from_rotvec(-2.0 * w[None, :] * ((b - 1 - j)[:, None] * dt))   # A^(b-1-j)
    vm = a_pow @ half @ c_n
    return SegmentFrame(q_frame=quat_from_rotvec(-w * b * dt),
                        vel_matrices=np.ascontiguousarray(np.moveaxis(vm, 0, -1)),
                        vel_transition=mat_from_rotvec(-2.0 * w * b * dt),
                        vel_gravity=(a_pow @ g).sum(0) * dt)


def segment_frame(b, dt, rate_n, gravity_n):
    """:class:`SegmentFrame` for ``b`` samples of ``dt`` [s] with Earth rate ``rate_n``
    [rad/s] and gravity ``gravity_n`` [m/s^2] (cached).

    Parameters
    ----------
    b : int
        Samples in the segment [-].
    dt : float
        Sample interval [s].
    rate_n : array_like (3,)
        Earth rate ``w_ie^n`` [rad/s].
    gravity_n : array_like (3,)
        Gravity ``g^n`` [m/s^2] (``[0, 0, -g]``).

    Returns
    -------
    SegmentFrame
        The segment's constants (one cached object per distinct argument set; do not
        modify its arrays).
    """
    return _frame_cached(int(b), float(dt), tuple(float(x) for x in rate_n),
                         tuple(float(x) for x in gravity_n))


@dataclass(frozen=True)
class IntervalFrames:
    """:class:`SegmentFrame` data of consecutive segments, stacked for the compiled kernels.

    Parameters
    ----------
    n : int
        Samples covered.
    seg_ends : ndarray (S + 1,) of int
        Segment bounds [samples] from the first, ``seg_ends[0] == 0``.
    q_frames : ndarray (S, 4)
        ``q_frame`` of every segment [-].
    vel_transitions : ndarray (S, 3, 3)
        ``vel_transition`` of every segment [-].
    vel_gravity : ndarray (S, 3)
        ``vel_gravity`` of every segment [m/s].
    vel_matrices : ndarray (n, 3, 3)
        ``vel_matrices`` of the segments, sample by sample (sample ``j`` of a segment
        uses its own segment's matrix ``j``) [-].
    """

    n: int
    seg_ends: np.ndarray
    q_frames: np.ndarray
    vel_transitions: np.ndarray
    vel_gravity: np.ndarray
    vel_matrices: np.ndarray

    @property
    def args(self):
        """The arrays in the order the kernels take them."""
        return (self.seg_ends, self.q_frames, self.vel_transitions, self.vel_gravity, self.vel_matrices)


@lru_cache(maxsize=64)
def _interval_cached(n, segment, dt, rate, gravity):
    lengths = [min(segment, n - k) for k in range(0, n, segment)]
    frames = [_frame_cached(b, dt, rate, gravity) for b in lengths]
    c = np.ascontiguousarray
    return IntervalFrames(
        n=n, seg_ends=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        q_frames=c(np.stack([f.q_frame for f in frames])),
        vel_transitions=c(np.stack([f.vel_transition for f in frames])),
        vel_gravity=c(np.stack([f.vel_gravity for f in frames])),
        vel_matrices=c(np.concatenate([np.moveaxis(f.vel_matrices, -1, 0) for f in frames])))


def interval_frames(n, segment, dt, rate_n, gravity_n):
    """:class:`IntervalFrames` of ``n`` samples cut into segments of ``segment`` samples
    (the last one shorter), as :func:`integrate` cuts them (cached).

    Parameters
    ----------
    n, segment : int
        Samples [-].
    dt : float
        Sample interval [s].
    rate_n, gravity_n : array_like (3,)
        Earth rate [rad/s] and gravity [m/s^2] in n.

    Returns
    -------
    IntervalFrames
        The stacked segment constants (cached; do not modify its arrays).
    """
    return _interval_cached(int(n), int(segment), float(dt), tuple(float(x) for x in rate_n),
                            tuple(float(x) for x in gravity_n))


def navigate(q, v, dtheta, dvel, prev_dtheta, prev_dvel, frame):
    """Run the mechanisation over one segment for all runs.

    Parameters
    ----------
    q : ndarray (4, R)
        ``q_ns`` at the segment start [-].
    v : ndarray (3, R)
        Velocity in n at the segment start [m/s].
    dtheta, dvel : ndarray (3, b, R)
        Compensated angle [rad] and velocity [m/s] increments of the segment.
    prev_dtheta, prev_dvel : ndarray (3, R)
        Increments [rad], [m/s] of the sample before the segment (for coning and sculling).
    frame : SegmentFrame
        From :func:`segment_frame` with the same ``b``.

    Returns
    -------
    q_end : ndarray (4, R)
        Normalised ``q_ns`` at the segment end [-].
    v_end : ndarray (3, R)
        Velocity at the segment end [m/s].
    """
    b = dtheta.shape[1]
    th_prev = np.concatenate([prev_dtheta[:, None, :], dtheta[:, :-1]], axis=1)
    dv_prev = np.concatenate([prev_dvel[:, None, :], dvel[:, :-1]], axis=1)
    phi = dtheta + cross(th_prev, dtheta) / 12.0
    a2 = dtheta[0] * dtheta[0] + dtheta[1] * dtheta[1] + dtheta[2] * dtheta[2]
    c1, c2 = _rotation_coefficients(a2)
    th_dv = cross(dtheta, dvel)
    u = dvel + c1 * th_dv + c2 * cross(dtheta, th_dv) + (cross(th_prev, dvel) + cross(dv_prev, dtheta)) / 12.0
    right = _right_matrix(quat_from_rotvec_c(phi))                             # (4, 4, b, R)
    chain = np.empty((4, b + 1) + q.shape[1:])
    chain[:, 0] = q
    tmp = np.empty_like(q)
    for k in range(b):
        # Q(k+1) = M(q_b(phi_k)) Q(k): the only sequential step, one 4x4 product for all runs.
        m = right[:, :, k]
        out = chain[:, k + 1]
        qk = chain[:, k]
        np.multiply(m[:, 0], qk[0], out=out)
        for c in (1, 2, 3):
            np.multiply(m[:, c], qk[c], out=tmp)
            out += tmp
    c_body = mat_from_quat_c(chain[:, :b])                                     # (3, 3, b, R)
    r = np.stack([c_body[i, 0] * u[0] + c_body[i, 1] * u[1] + c_body[i, 2] * u[2] for i in range(3)])
    vm = frame.vel_matrices[..., None]                                         # (3, 3, b, 1)
    # Sums over samples are running sums (sequential order): the same arithmetic for every
    # run whatever the number of runs, so chunking never changes a run's numbers.
    v_end = np.stack([
        frame.vel_transition[i, 0] * v[0] + frame.vel_transition[i, 1] * v[1]
        + frame.vel_transition[i, 2] * v[2] + frame.vel_gravity[i]
        + np.cumsum(vm[i, 0] * r[0] + vm[i, 1] * r[1] + vm[i, 2] * r[2], axis=0)[-1]
        for i in range(3)])
    q_end = quat_multiply_c(frame.q_frame.reshape((4,) + (1,) * (q.ndim - 1)), chain[:, b])
    return quat_normalise_c(q_end), v_end


def integrate(q0, v0, dtheta, dvel, dt, rate_n, gravity_n, segment=100, prev=None):
    """Free-inertial mechanisation over many samples (no filter).

    Parameters
    ----------
    q0 : ndarray (4, R)
        Initial ``q_ns`` [-].
    v0 : ndarray (3, R)
        Initial velocity [m/s].
    dtheta, dvel : ndarray (3, K, R)
        Angle [rad] and velocity [m/s] increments.
    dt : float
        Sample interval [s].
    rate_n, gravity_n : array_like (3,)
        Earth rate [rad/s] and gravity [m/s^2] in n.
    segment : int
        Samples per vectorised segment.
    prev : tuple of ndarray (3, R), optional
        Angle [rad] and velocity [m/s] increments of the sample before the first one
        (default zero).

    Returns
    -------
    q, v : ndarray (4, R), (3, R)
        Final attitude quaternion ``q_ns`` [-] and velocity in n [m/s].
    """
    q = np.array(q0, dtype=float)
    v = np.array(v0, dtype=float)
    k_total = dtheta.shape[1]
    if prev is None:
        p_th, p_dv = np.zeros_like(v), np.zeros_like(v)
    else:
        p_th, p_dv = prev
    for k0 in range(0, k_total, segment):
        k1 = min(k_total, k0 + segment)
        frame = segment_frame(k1 - k0, dt, rate_n, gravity_n)
        q, v = navigate(q, v, dtheta[:, k0:k1], dvel[:, k0:k1], p_th, p_dv, frame)
        p_th, p_dv = dtheta[:, k1 - 1], dvel[:, k1 - 1]
    return q, v
