"""Analytic coarse alignment on a static base, from gravity and the Earth rate.

With the mean specific force ``f`` and angular rate ``w`` sensed in ``s`` over the coarse
period, and their known navigation-frame values ``f^n = [0, 0, g]`` and ``w_ie^n``, the
orthonormal triads::

    e1 = f / |f|,   e2 = (f x w) / |f x w|,   e3 = e1 x e2

built in both frames give ``C_s^n = [e1 e2 e3]^n ([e1 e2 e3]^s)^T`` (double-vector
attitude determination). The result is a rotation by construction and is exact for
error-free data, since cross products commute with rotations.
"""

import numpy as np


def _triad(f, w):
    e1 = f / np.linalg.norm(f, axis=-1, keepdims=True)
    e2 = np.cross(f, w)
    e2 = e2 / np.linalg.norm(e2, axis=-1, keepdims=True)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], -1)          # columns e1, e2, e3


def analytic(force_s, rate_s, force_n, rate_n):
    """Attitude ``C_s^n`` from measured and reference gravity and Earth-rate vectors.

    Parameters
    ----------
    force_s : array_like, shape (..., 3)
        Mean specific force sensed in ``s`` [m/s^2].
    rate_s : array_like, shape (..., 3)
        Mean angular rate sensed in ``s`` [rad/s].
    force_n, rate_n : array_like, shape (3,)
        The same vectors in ``n``: ``[0, 0, g]`` [m/s^2] and ``[0, W cos L, W sin L]`` [rad/s].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``C_s^n`` [-].
    """
    ts = _triad(np.asarray(force_s, dtype=float), np.asarray(rate_s, dtype=float))
    tn = _triad(np.asarray(force_n, dtype=float), np.asarray(rate_n, dtype=float))
    return tn @ np.swapaxes(ts, -1, -2)


def align(problem, sum_dtheta, sum_dvel, duration):
    """Coarse alignment from the summed IMU increments of the coarse period.

    Parameters
    ----------
    problem : Problem
        Site: gravity and Earth rate.
    sum_dtheta, sum_dvel : array_like, shape (..., 3)
        Sums of the angle [rad] and velocity [m/s] increments.
    duration : float
        Length of the coarse period [s].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``C_s^n`` at position 1 [-].
    """
    return analytic(np.asarray(sum_dvel) / duration, np.asarray(sum_dtheta) / duration,
                    -problem.site.gravity_n, problem.site.rate_n)
