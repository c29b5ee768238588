"""Equivalent inertial-sensor errors in the navigation frame (paper eqs. 2, 4, 8-13).

With the IMU turning through a schedule, the IMU-frame errors reach the
navigation frame through ``C_s^n(t) = C_b^n C_s^b(t)``:

* gyro:  ``dw^n = C_s^n [(dKg + dG) w_is^s + eps^s]``
* accel: ``df^n = C_s^n [(dKa + dA) f^s + nabla^s]``

with ``w_is^s = C_n^s w_ie^n + w_bs^s`` (the rotation rate couples into the gyro
scale factor and misalignment during rotations) and ``f^s = C_n^s [0, 0, g]``.

Time integrals are exact to rounding: dwells are constant, and every rotation
phase is cut into pieces of at most a quarter turn integrated by 24-point
Gauss-Legendre quadrature, which is exact to machine precision for integrands
that are trigonometric in an angle changing by at most pi/2.

Generalised drift residual
--------------------------
What a schedule leaves of the constant sensor errors after integration is one
residual written once (:func:`generalised_drift_rate`, over the array namespace
of :mod:`schedopt._xp`): per unit time, the horizontal (E, N) rows of ``C_s^n``
(constant drift and bias, both multiplied by the same matrix) and, where the
problem has scale-factor errors, the horizontal equivalent drift ``C_s^n
diag(w_is^s) S_kg`` and bias ``C_s^n diag(f^s) S_ka`` of their 1-sigma values
``S``, each in units of the rms constant bias (:func:`bias_normalisers`). Its time
integral ``v`` over a schedule gives ``r_g = ||v|| / (T sqrt 2)``
(:func:`generalised_drift_residual`); without scale-factor errors ``r_g`` is the
horizontal drift residual ``r``. The NumPy analysis, the convex allocations and
the CasADi designer all integrate this one expression.
"""

import numpy as np

from . import _xp
from ._xp import NP


_GL_N = 24
_GL_X, _GL_W = np.polynomial.legendre.leggauss(_GL_N)
_MAX_PIECE_ANGLE = np.pi / 2


def time_nodes(schedule):
    """Quadrature nodes and weights covering the schedule exactly.

    One node per dwell (the integrand is constant there); every rotation phase of
    :meth:`schedopt.schedule.Schedule.phases` is cut into pieces of at most a quarter
    turn with 24 Gauss-Legendre nodes each.

    Parameters
    ----------
    schedule : Schedule
        The schedule to cover.

    Returns
    -------
    t : ndarray, shape (K,)
        Node times [s] (strictly inside phases).
    w : ndarray, shape (K,)
        Weights [s]; ``sum(w) == schedule.total``.
    """
    ts, ws = [], []
    for ph in schedule.phases():
        if not ph.rotation:
            ts.append(np.array([0.5 * (ph.start + ph.end)]))
            ws.append(np.array([ph.duration]))
            continue
        pieces = max(1, int(np.ceil(ph.sweep / _MAX_PIECE_ANGLE)))
        edges = ph.start + ph.duration * np.arange(pieces + 1) / pieces
        a, b = edges[:-1, None], edges[1:, None]
        ts.append((0.5 * (b - a) * _GL_X + 0.5 * (a + b)).ravel())
        ws.append((0.5 * (b - a) * _GL_W).ravel())
    if not ts:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(ts), np.concatenate(ws)


def mat_ns(schedule, mat_nb, t):
    """``C_s^n = C_b^n C_s^b(t)`` at times ``t`` [s], shape (..., 3, 3).

    Parameters
    ----------
    schedule : Schedule
        Gives ``C_s^b(t)``.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    t : array_like
        Times from the start of the schedule [s].

    Returns
    -------
    ndarray, shape t.shape + (3, 3)
        ``C_s^n`` at every time [-].
    """
    return np.asarray(mat_nb) @ schedule.mat_bs(t)


def drift_integral_matrix(schedule, mat_nb):
    """Integrated drift matrix ``M = int C_s^n(t) dt`` over the schedule.

    Parameters
    ----------
    schedule : Schedule
        The schedule to integrate over.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].

    Returns
    -------
    ndarray, shape (3, 3)
        Rows E, N, U; columns IMU x, y, z [s]. ``M @ eps`` is the integral of the
        equivalent constant drift ``eps`` [rad/s] over the schedule [rad].
    """
    t, w = time_nodes(schedule)
    return np.einsum("k,kij->ij", w, mat_ns(schedule, mat_nb, t))


def horizontal_drift_residual(drift_matrix, total_time):
    """``r = ||M[E,N rows, :]||_F / (T sqrt(2))``.

    1 for a single position of any attitude (the rows of a rotation are unit
    vectors), 0 when the horizontal equivalent drift cancels over the schedule.

    Parameters
    ----------
    drift_matrix : array_like, shape (3, 3)
        ``M`` [s].
    total_time : float
        ``T`` [s].

    Returns
    -------
    float
        ``r`` [-], in [0, 1] when ``T`` is the schedule duration.
    """
    m = np.asarray(drift_matrix)
    return float(np.linalg.norm(m[:2, :]) / (total_time * np.sqrt(2.0)))


def _sensor_matrix(scale_factor, misalignment):
    """``dK + dM`` (3, 3): diagonal scale factors [-] plus a misalignment matrix [rad]."""
    e = np.diag(np.asarray(scale_factor, dtype=float)) if np.ndim(scale_factor) == 1 \
        else np.asarray(scale_factor, dtype=float)
    if misalignment is not None:
        e = e + np.asarray(misalignment, dtype=float)
    return e


def rate_is_s(schedule, mat_nb, rate_ie_n, t):
    """Angular rate of s relative to inertial space, resolved in s [rad/s], (..., 3).

    ``w_is^s = C_n^s w_ie^n + w_bs^s`` on the static base.

    Parameters
    ----------
    schedule : Schedule
        Gives ``C_s^b(t)`` and the gimbal rate ``w_bs^s(t)``.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    rate_ie_n : array_like, shape (3,)
        Earth rate in n [rad/s].
    t : array_like
        Times from the start of the schedule [s].

    Returns
    -------
    ndarray, shape t.shape + (3,)
        ``w_is^s`` [rad/s].
    """
    c_ns = mat_ns(schedule, mat_nb, t)
    return np.einsum("...ji,j->...i", c_ns, rate_ie_n) + schedule.rate_bs_s(t)


def specific_force_s(schedule, mat_nb, gravity_n, t):
    """Specific force sensed on the static base, resolved in s [m/s^2], (..., 3).

    Parameters
    ----------
    schedule : Schedule
        Gives ``C_s^b(t)``.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    gravity_n : array_like, shape (3,)
        Gravity vector in n (pointing down, ``[0, 0, -g]``) [m/s^2].
    t : array_like
        Times from the start of the schedule [s].

    Returns
    -------
    ndarray, shape t.shape + (3,)
        ``f^s = -C_n^s gravity_n`` [m/s^2].
    """
    c_ns = mat_ns(schedule, mat_nb, t)
    return np.einsum("...ji,j->...i", c_ns, -np.asarray(gravity_n))


def equivalent_gyro_drift(schedule, mat_nb, rate_ie_n, t, bias, scale_factor=(0, 0, 0), misalignment=None):
    """Equivalent gyro drift ``dw^n(t)`` [rad/s], shape (..., 3).

    Parameters
    ----------
    schedule : Schedule
        Gives ``C_s^b(t)`` and the gimbal rate.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    rate_ie_n : array_like, shape (3,)
        Earth rate in n [rad/s].
    t : array_like
        Times from the start of the schedule [s].
    bias : array_like, shape (3,)
        Constant drift in s [rad/s].
    scale_factor : array_like, shape (3,) or (3, 3)
        Scale-factor errors [-]: the diagonal, or a full matrix.
    misalignment : array_like, shape (3, 3), optional
        Misalignment matrix (zero diagonal) [rad]; None: no misalignment.

    Returns
    -------
    ndarray, shape t.shape + (3,)
        ``dw^n = C_s^n [(dKg + dG) w_is^s + eps^s]`` [rad/s], rows E, N, U.
    """
    e = _sensor_matrix(scale_factor, misalignment)
    w = rate_is_s(schedule, mat_nb, rate_ie_n, t)
    err_s = w @ e.T + np.asarray(bias, dtype=float)
    return np.einsum("...ij,...j->...i", mat_ns(schedule, mat_nb, t), err_s)


def equivalent_accel_bias(schedule, mat_nb, gravity_n, t, bias, scale_factor=(0, 0, 0), misalignment=None):
    """Equivalent accelerometer bias ``df^n(t)`` [m/s^2], shape (..., 3).

    Same parameters as :func:`equivalent_gyro_drift` with ``gravity_n`` [m/s^2]
    and the bias in [m/s^2].

    Parameters
    ----------
    schedule : Schedule
        Gives ``C_s^b(t)``.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    gravity_n : array_like, shape (3,)
        Gravity vector in n (``[0, 0, -g]``) [m/s^2].
    t : array_like
        Times from the start of the schedule [s].
    bias : array_like, shape (3,)
        Constant accelerometer bias in s [m/s^2].
    scale_factor : array_like, shape (3,) or (3, 3)
        Scale-factor errors [-]: the diagonal, or a full matrix.
    misalignment : array_like, shape (3, 3), optional
        Misalignment matrix (zero diagonal) [rad]; None: no misalignment.

    Returns
    -------
    ndarray, shape t.shape + (3,)
        ``df^n = C_s^n [(dKa + dA) f^s + nabla^s]`` [m/s^2], rows E, N, U.
    """
    e = _sensor_matrix(scale_factor, misalignment)
    f = specific_force_s(schedule, mat_nb, gravity_n, t)
    err_s = f @ e.T + np.asarray(bias, dtype=float)
    return np.einsum("...ij,...j->...i", mat_ns(schedule, mat_nb, t), err_s)


def integrate(schedule, func):
    """Exact time integral over the schedule of ``func(t)`` -> (K, ...) arrays.

    Parameters
    ----------
    schedule : Schedule
        Gives the quadrature nodes (:func:`time_nodes`).
    func : callable
        ``func(t)`` for node times ``t`` (K,) [s], returning an array (K, ...).

    Returns
    -------
    ndarray, shape (...)
        ``sum_k w_k func(t)[k]``: the integral, in the unit of ``func`` times [s].
    """
    t, w = time_nodes(schedule)
    return np.tensordot(w, func(t), axes=(0, 0))


def integrated_gyro_drift(schedule, mat_nb, rate_ie_n, bias, scale_factor=(0, 0, 0), misalignment=None):
    """``int dw^n dt`` over the schedule [rad], shape (3,).

    Parameters
    ----------
    schedule : Schedule
        The schedule to integrate over.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    rate_ie_n : array_like, shape (3,)
        Earth rate in n [rad/s].
    bias : array_like, shape (3,)
        Constant drift in s [rad/s].
    scale_factor : array_like, shape (3,) or (3, 3)
        Scale-factor errors [-].
    misalignment : array_like, shape (3, 3), optional
        Misalignment matrix (zero diagonal) [rad]; None: no misalignment.

    Returns
    -------
    ndarray, shape (3,)
        Integral of :func:`equivalent_gyro_drift` [rad], rows E, N, U.
    """
    return integrate(schedule, lambda t: equivalent_gyro_drift(
        schedule, mat_nb, rate_ie_n, t, bias, scale_factor, misalignment))


def integrated_accel_bias(schedule, mat_nb, gravity_n, bias, scale_factor=(0, 0, 0), misalignment=None):
    """``int df^n dt`` over the schedule [m/s], shape (3,).

    Parameters
    ----------
    schedule : Schedule
        The schedule to integrate over.
    mat_nb : array_like, shape (3, 3)
        Attitude ``C_b^n`` [-].
    gravity_n : array_like, shape (3,)
        Gravity vector in n (``[0, 0, -g]``) [m/s^2].
    bias : array_like, shape (3,)
        Constant accelerometer bias in s [m/s^2].
    scale_factor : array_like, shape (3,) or (3, 3)
        Scale-factor errors [-].
    misalignment : array_like, shape (3, 3), optional
        Misalignment matrix (zero diagonal) [rad]; None: no misalignment.

    Returns
    -------
    ndarray, shape (3,)
        Integral of :func:`equivalent_accel_bias` [m/s], rows E, N, U.
    """
    return integrate(schedule, lambda t: equivalent_accel_bias(
        schedule, mat_nb, gravity_n, t, bias, scale_factor, misalignment))


def drift_summary(schedule, problem):
    """Drift matrix, residual and totals of a schedule for a problem.

    Parameters
    ----------
    schedule : Schedule
        The schedule to summarise.
    problem : Problem
        Gives the attitude, the site and the IMU's 1-sigma errors.

    Returns
    -------
    dict
        ``drift_integral_matrix_s`` (3x3 list [s]), ``horizontal_drift_residual`` [-],
        ``total_s``, ``rotation_s`` [s], and the integrated horizontal equivalent drift
        and bias of the problem's 1-sigma errors (``integrated_drift_en_rad``,
        ``integrated_bias_en_mps``), rotations and scale factors included.
    """
    mat_nb = problem.attitude.mat_nb
    m = drift_integral_matrix(schedule, mat_nb)
    g = problem.imu.gyro
    a = problem.imu.accel
    dg = integrated_gyro_drift(schedule, mat_nb, problem.site.rate_n, g.bias, g.scale_factor,
                               g.misalignment_matrix)
    da = integrated_accel_bias(schedule, mat_nb, problem.site.gravity_n, a.bias, a.scale_factor,
                               a.misalignment_matrix)
    return {
        "drift_integral_matrix_s": m.tolist(),
        "horizontal_drift_residual": horizontal_drift_residual(m, schedule.total),
        "total_s": schedule.total,
        "rotation_s": schedule.rotation_time,
        "integrated_drift_en_rad": dg[:2].tolist(),
        "integrated_bias_en_mps": da[:2].tolist(),
    }


# -- generalised drift residual -------------------------------------------------------
def bias_normalisers(problem):
    """``(b_g, b_a)``: rms constant gyro drift [rad/s] and accelerometer bias [m/s^2].

    Where a bias is zero, the rms scale factor times the Earth rate or gravity
    takes its place (the size of the scale-factor error on the static base).

    Parameters
    ----------
    problem : Problem
        Gives the IMU's 1-sigma errors and the site.

    Returns
    -------
    b_g : float
        Gyro normaliser [rad/s].
    b_a : float
        Accelerometer normaliser [m/s^2].
    """
    site = problem.site
    g, a = problem.imu.gyro, problem.imu.accel
    bg = float(np.sqrt(np.mean(g.bias ** 2))) or float(np.sqrt(np.mean(g.scale_factor ** 2))
                                                       * np.linalg.norm(site.rate_n))
    ba = float(np.sqrt(np.mean(a.bias ** 2))) or float(np.sqrt(np.mean(a.scale_factor ** 2)) * site.gravity)
    return bg, ba


def drift_rows(problem):
    """Number of rows of the generalised drift vector of a problem [-]: 6, 12 or 18.

    Parameters
    ----------
    problem : Problem
        Gives the IMU's scale-factor errors.

    Returns
    -------
    int
        6, plus 6 if any gyro scale-factor error is positive, plus 6 if any
        accelerometer scale-factor error is.
    """
    g, a = problem.imu.gyro, problem.imu.accel
    return 6 + 6 * bool(np.any(g.scale_factor > 0)) + 6 * bool(np.any(a.scale_factor > 0))


def generalised_drift_rate(problem, mat_ns, rate_bs_s=None, xp=NP):
    """Integrand of the generalised drift vector at IMU orientation ``C_s^n`` [-].

    Parameters
    ----------
    problem : Problem
        Gives the site, the IMU's scale-factor errors and the normalisers.
    mat_ns : array_like (..., 3, 3) or CasADi (3, 3)
        ``C_s^n`` [-].
    rate_bs_s : array_like (..., 3) or CasADi (3, 1), optional
        Gimbal rate resolved in s [rad/s] (0 on a dwell); it enters the gyro scale factor.
    xp : namespace
        :data:`schedopt._xp.NP` (batched) or the CasADi namespace.

    Returns
    -------
    ndarray (..., R) or CasADi (R, 1)
        ``R = drift_rows(problem)``: the E, N rows of ``C_s^n`` (row-major), then
        ``P C diag(w_is^s) S_kg / b_g`` and ``P C diag(f^s) S_ka / b_a`` (row-major)
        where the problem has gyro or accelerometer scale-factor errors [-]. Its time
        integral over a schedule is in [s].
    """
    g, a = problem.imu.gyro, problem.imu.accel
    site = problem.site
    bg, ba = bias_normalisers(problem)
    if xp is NP:
        c = np.asarray(mat_ns, dtype=float)
        parts = [c[..., :2, :].reshape(c.shape[:-2] + (6,))]
        if np.any(g.scale_factor > 0):
            w = np.einsum("...ji,j->...i", c, site.rate_n)
            if rate_bs_s is not None:
                w = w + np.asarray(rate_bs_s, dtype=float)
            k = c[..., :2, :] * (w * g.scale_factor / bg)[..., None, :]
            parts.append(k.reshape(c.shape[:-2] + (6,)))
        if np.any(a.scale_factor > 0):
            f = np.einsum("...ji,j->...i", c, -site.gravity_n)
            k = c[..., :2, :] * (f * a.scale_factor / ba)[..., None, :]
            parts.append(k.reshape(c.shape[:-2] + (6,)))
        return np.concatenate(parts, -1)
    c = mat_ns
    rows = [xp.entry(c, i, j) for i in range(2) for j in range(3)]
    c_t = xp.transpose(c)
    if np.any(g.scale_factor > 0):
        w = c_t @ xp.matrix([[v] for v in site.rate_n])
        if rate_bs_s is not None:
            w = w + rate_bs_s
        rows += [xp.entry(c, i, j) * xp.entry(w, j, 0) * (g.scale_factor[j] / bg) for i in range(2) for j in range(3)]
    if np.any(a.scale_factor > 0):
        f = c_t @ xp.matrix([[v] for v in -site.gravity_n])
        rows += [xp.entry(c, i, j) * xp.entry(f, j, 0) * (a.scale_factor[j] / ba) for i in range(2) for j in range(3)]
    return xp.matrix([[r] for r in rows])


def generalised_drift_vector(problem, schedule, rotations_only=False):
    """Time integral of :func:`generalised_drift_rate` over a schedule [s], shape (R,).

    Parameters
    ----------
    problem : Problem
        Gives the attitude, the site and the IMU's errors.
    schedule : Schedule
        The schedule to integrate over.
    rotations_only : bool
        Integrate over the rotations only (the dwells' part, ``sum_k tau_k
        rate(C_k)``, is affine in the dwells and is left to the caller).

    Returns
    -------
    ndarray, shape (R,)
        ``v`` [s], ``R = drift_rows(problem)``.
    """
    mat_nb = problem.attitude.mat_nb
    t, w = time_nodes(schedule)
    total = np.einsum("k,kr->r", w, generalised_drift_rate(problem, mat_ns(schedule, mat_nb, t),
                                                           schedule.rate_bs_s(t)))
    if not rotations_only:
        return total
    static = generalised_drift_rate(problem, mat_nb @ _xp.mat_bs(schedule.gimbal_angles.T))
    # Dwells are constant: subtracting their exact contribution leaves the rotations'.
    return total - schedule.dwells @ static


def generalised_drift_residual(problem, schedule):
    """``r_g = ||v|| / (T sqrt 2)`` of the generalised drift vector ``v`` [-].

    Equal to :func:`horizontal_drift_residual` when the problem has no scale-factor
    errors; 1 for one level position held for the whole time ``T``.

    Parameters
    ----------
    problem : Problem
        Gives the attitude, the site and the IMU's errors.
    schedule : Schedule
        The schedule to evaluate.

    Returns
    -------
    float
        ``r_g`` [-].
    """
    v = generalised_drift_vector(problem, schedule)
    return float(np.linalg.norm(v) / (schedule.total * np.sqrt(2.0)))
