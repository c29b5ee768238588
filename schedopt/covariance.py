"""Kalman covariance (Riccati) prediction along a schedule.

The filter measures the velocity at ``alignment.measurement_rate``. Between two
measurements the covariance is propagated exactly over dwells and to second order
in the sub-step over rotations:

* over a dwell ``F`` is constant, and one Van Loan discretisation per dwell and
  interval length is reused for every interval of that dwell (the scaled Taylor
  form :func:`schedopt.errormodel.discretize`, equal to the ``expm`` form
  :func:`schedopt.errormodel.discretize_exact` to rounding and some ten times faster);
* during a rotation ``F(t)`` varies; the interval is cut into equal sub-steps of at
  most ``rotation_step`` seconds, each discretised with ``F`` and ``G Q G^T`` at its
  midpoint (local error third order in the sub-step), and the sub-steps are
  composed by a batched pairwise reduction.

An interval that straddles a dwell/rotation boundary is the product of its pieces.
The measurement update is the symmetric form ``P+ = P- - (H P-)^T S^-1 (H P-)``
(:func:`riccati_step`), symmetric by construction. Ideal (instantaneous)
rotations have no sub-steps: the IMU orientation jumps between two intervals.
"""

from dataclasses import dataclass

import numpy as np

from . import errormodel as em
from ._xp import NP
from .spec import SpecError

#: Largest sub-step inside rotations [s].
ROTATION_STEP = 0.05


@dataclass
class CovarianceHistory:
    """Predicted filter covariance over the fine alignment.

    Attributes
    ----------
    times : ndarray (K,)
        Times after the start of the fine alignment [s]; ``times[0] == 0``.
    covariance : ndarray (K, n, n)
        Covariance after the update at each time (SI^2).
    states : tuple of str
    attitude_sigma : ndarray (K, 3)
        1-sigma of pitch, roll, heading errors [rad].
    """

    times: np.ndarray
    covariance: np.ndarray
    states: tuple
    attitude_sigma: np.ndarray

    @property
    def final(self):
        return self.covariance[-1]

    @property
    def sigma(self):
        """1-sigma of every state over time (K, n) [SI]."""
        return np.sqrt(np.maximum(np.diagonal(self.covariance, axis1=1, axis2=2), 0.0))

    @property
    def heading_sigma(self):
        """1-sigma of the heading error over time (K,) [rad]."""
        return self.attitude_sigma[:, 2]

    def normalized(self, p0=None):
        """Normalised covariance ``P0^-1/2 P P0^-1/2`` over time (K, n, n) [-] (Ham & Brown).

        ``p0`` defaults to ``covariance[0]``; only its diagonal is used.
        """
        d = np.sqrt(np.diag(self.covariance[0] if p0 is None else p0))
        return self.covariance / np.outer(d, d)


@dataclass
class Intervals:
    """Discretised measurement intervals of a schedule.

    Attributes
    ----------
    times : ndarray (K,)
        End time of every interval [s] (the start of the first is 0).
    phi : ndarray (K, n, n)
        Transition matrix over each interval.
    qd : ndarray (K, n, n)
        Discrete process-noise covariance of each interval (SI^2).
    update : ndarray (K,) of bool
        True where a measurement is taken at the end of the interval (false only for
        a final partial interval).
    """

    times: np.ndarray
    phi: np.ndarray
    qd: np.ndarray
    update: np.ndarray


def _compose(phi_a, qd_a, phi_b, qd_b):
    """``a`` then ``b``; works batched."""
    phi = phi_b @ phi_a
    qd = phi_b @ qd_a @ np.swapaxes(phi_b, -1, -2) + qd_b
    return phi, qd


def _reduce(phi, qd):
    """Compose (P, m, n, n) sub-steps in time order along axis 1 by pairwise halving."""
    while phi.shape[1] > 1:
        if phi.shape[1] % 2:
            n = phi.shape[-1]
            pad = np.broadcast_to(np.eye(n), phi.shape[:1] + (1, n, n))
            phi = np.concatenate([phi, pad], 1)
            qd = np.concatenate([qd, np.zeros_like(pad)], 1)
        phi, qd = _compose(phi[:, 0::2], qd[:, 0::2], phi[:, 1::2], qd[:, 1::2])
    return phi[:, 0], qd[:, 0]


def _squarings(h):
    """Squarings that keep the Taylor step of :func:`errormodel.discretize` at most 1/16 s.

    The model's large entries (``g`` from tilt into velocity) form a nilpotent
    chain, its oscillatory part is at the Schuler rate; at 1/16 s per Taylor step
    the 10th-order series is exact to rounding (checked against
    :func:`errormodel.discretize_exact` in the tests).
    """
    return max(0, int(np.ceil(np.log2(max(h, 1e-300) * 16.0))))


def intervals(c, schedule, mat_nb, dt, rotation_step=ROTATION_STEP, times=None, update=None):
    """Discretise a schedule into measurement intervals.

    Parameters
    ----------
    c : ModelConstants
    schedule : Schedule
    mat_nb : ndarray (3, 3)
        Attitude ``C_b^n``.
    dt : float
        Measurement interval [s]: intervals end at ``dt, 2 dt, ...`` and at the end of
        the schedule. Ignored when ``times`` is given.
    rotation_step : float
        Largest sub-step inside rotations [s].
    times : array_like (K,), optional
        Explicit increasing interval end times [s] (e.g. measurements on the IMU
        sample grid); past the schedule's end the last position holds.
    update : array_like (K,) of bool, optional
        Whether each explicit interval ends with a measurement (default all).

    Returns
    -------
    Intervals
    """
    n = c.n_states
    if times is None:
        total = schedule.total
        n_meas = int(np.floor(total / dt + 1e-9))
        times = dt * np.arange(1, n_meas + 1)
        if total - (times[-1] if n_meas else 0.0) > 1e-9:
            times = np.append(times, total)
        update = np.abs(times / dt - np.round(times / dt)) < 1e-9
    else:
        times = np.asarray(times, dtype=float)
        update = np.ones(len(times), dtype=bool) if update is None else np.asarray(update, dtype=bool)
        total = float(times[-1])
    segs = [s for s in schedule.segments() if s[3] > s[2]]
    if not segs:
        raise SpecError("dwells", "the schedule has zero duration; give at least one dwell > 0 s")
    # Pieces: the time line cut at every measurement time and segment boundary.
    inner = [s[3] for s in segs[:-1] if s[3] < total - 1e-9]
    cuts = np.unique(np.concatenate([[0.0], times, inner]))
    keep = np.concatenate([[True], np.diff(cuts) > 1e-9])
    cuts = cuts[keep]
    cuts[-1] = total
    starts, ends = cuts[:-1], cuts[1:]
    seg_ends = np.array([s[3] for s in segs])
    seg_of = np.minimum(np.searchsorted(seg_ends, 0.5 * (starts + ends)), len(segs) - 1)
    n_p = len(starts)
    phis = np.empty((n_p, n, n))
    qds = np.empty((n_p, n, n))
    cache = {}
    rot = []
    for i in range(n_p):
        kind, k, s0, s1 = segs[seg_of[i]]
        if kind == "rotation":
            rot.append(i)
            continue
        h = ends[i] - starts[i]
        key = (k, round(h, 9))
        if key not in cache:
            c_ns = mat_nb @ schedule.mat_bs(0.5 * (s0 + s1))
            cache[key] = em.discretize(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), h,
                                       squarings=_squarings(h))
        phis[i], qds[i] = cache[key]
    if rot:
        rot = np.array(rot)
        h = ends[rot] - starts[rot]
        m = np.maximum(1, np.ceil(h / rotation_step - 1e-9)).astype(int)
        m_max = int(m.max())
        j = np.arange(m_max)
        valid = j[None, :] < m[:, None]
        mids = starts[rot, None] + (j[None, :] + 0.5) * (h / m)[:, None]
        tv = mids[valid]
        c_ns = mat_nb @ schedule.mat_bs(tv)
        f = em.system_matrix(c, c_ns, schedule.rate_bs_s(tv).T)
        q = em.noise_matrix(c, c_ns)
        hs = np.broadcast_to((h / m)[:, None], valid.shape)[valid]
        # Sub-steps are short (<= rotation_step): a 6th-order Taylor series without
        # squaring is exact to rounding there and runs batched over all sub-steps.
        p_v, q_v = em.discretize(f, q, hs[:, None, None], order=6, squarings=0)
        sub_phi = np.broadcast_to(np.eye(n), valid.shape + (n, n)).copy()
        sub_qd = np.zeros(valid.shape + (n, n))
        sub_phi[valid], sub_qd[valid] = p_v, q_v
        phis[rot], qds[rot] = _reduce(sub_phi, sub_qd)
    # Compose pieces into measurement intervals (most intervals are one piece).
    owner = np.searchsorted(times, ends - 1e-9)
    out_phi = np.empty((len(times), n, n))
    out_qd = np.empty((len(times), n, n))
    first = np.ones(len(times), dtype=bool)
    for i in range(n_p):
        o = owner[i]
        if first[o]:
            out_phi[o], out_qd[o] = phis[i], qds[i]
            first[o] = False
        else:
            out_phi[o], out_qd[o] = _compose(out_phi[o], out_qd[o], phis[i], qds[i])
    out_qd = 0.5 * (out_qd + np.swapaxes(out_qd, -1, -2))
    return Intervals(times, out_phi, out_qd, update)


def riccati_step(P, Phi, Qd, H, R, xp=NP):
    """One Kalman covariance step: propagate, then update with one measurement.

    Parameters
    ----------
    P : (n, n)
        Covariance after the previous update (SI^2).
    Phi : (n, n)
        Transition matrix over the interval.
    Qd : (n, n)
        Discrete process-noise covariance (SI^2).
    H : (m, n)
        Measurement matrix; ``None`` skips the update.
    R : (m, m)
        Measurement-noise covariance (SI^2).
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace (symbols allowed).

    Returns
    -------
    (n, n)
        ``P+ = P- - (H P-)^T (H P- H^T + R)^-1 (H P-)`` with ``P- = Phi P Phi^T + Qd``;
        symmetric by construction for symmetric ``P``, ``Qd`` and ``R``.
    """
    p = Phi @ P @ xp.transpose(Phi) + Qd
    if H is None:
        return p
    hp = H @ p
    s = hp @ xp.transpose(H) + R
    return p - xp.transpose(hp) @ xp.solve(s, hp)


def _riccati(p, steps, r):
    """Numpy Riccati loop specialised to ``H = [I3 0]``; returns (K + 1, n, n)."""
    out = np.empty((len(steps.times) + 1,) + p.shape)
    out[0] = p
    for i in range(len(steps.times)):
        phi = steps.phi[i]
        p = phi @ p @ phi.T + steps.qd[i]
        if steps.update[i]:
            hp = p[:3]
            p = p - hp.T @ np.linalg.solve(hp[:, :3] + r, hp)
            p = 0.5 * (p + p.T)
        out[i + 1] = p
    return out


def predict(problem, schedule, states=None, rotation_step=ROTATION_STEP, p0=None):
    """Propagate the filter covariance along a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    rotation_step : float
        Largest sub-step inside rotations [s].
    p0 : ndarray (n, n), optional
        Initial covariance (default :func:`schedopt.errormodel.initial_covariance`).

    Returns
    -------
    CovarianceHistory
    """
    c = em.constants(problem, states)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c) if p0 is None else np.array(p0, dtype=float)
    r = em.measurement_noise(problem)
    dt = 1.0 / problem.alignment.measurement_rate
    steps = intervals(c, schedule, mat_nb, dt, rotation_step)
    covs = _riccati(p, steps, r)
    jac = em.euler_error_jacobian(mat_nb)
    att = np.einsum("ij,kjl,ml->kim", jac, covs[:, 3:6, 3:6], jac)
    sig = np.sqrt(np.maximum(np.diagonal(att, axis1=1, axis2=2), 0.0))
    return CovarianceHistory(np.concatenate([[0.0], steps.times]), covs, c.states, sig)


def predicted_attitude_sigma(problem, schedule, states=None):
    """Final predicted 1-sigma of (pitch, roll, heading) [rad], shape (3,)."""
    return predict(problem, schedule, states).attitude_sigma[-1]
