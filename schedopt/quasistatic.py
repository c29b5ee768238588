"""Quasi-static information model of static-base alignment (analytic alignment).

The classic analytic-alignment model: at IMU orientation ``C = C_s^n`` the
accelerometers measure ``[f^n x] phi + C nabla`` and the gyros ``[w_ie^n x] phi +
C eps`` (resolved in ``n``), in white noise of root PSD VRW and ARW. Over the
states ``x = [phi (3), eps (3), nabla (3)]`` a time ``dt`` at ``C`` adds the Fisher
information ``dt (A^T A / VRW^2 + B^T B / ARW^2)`` with ``A = [[f^n x], 0, C]``
and ``B = [[w_ie^n x], C, 0]``; rotations contribute the same along their path.

Coordinates are scaled by the prior 1-sigma ``D`` of
:func:`schedopt.errormodel.initial_covariance` (:func:`prior_scale`), so the prior
information is the identity and the posterior information of a schedule is
``I + D (int info dt) D`` (:func:`information`). The D_s-optimal criterion of a
set of states (:func:`criterion`) is ``(1 / n_s) log det`` of their posterior
covariance in prior units: 0 for the prior alone, negative once the measurements
inform them; ``exp`` of it is the geometric mean of the posterior-to-prior
variance ratios.

The information is linear in the time spent at each orientation, which makes the
dwell allocation for fixed angles a convex programme
(:mod:`schedopt.design.convex`). Because ``C^T C = I``, the only blocks of the rate
that depend on the orientation are ``[w_ie^n x]^T C`` and ``[f^n x]^T C``: the rate is
affine in ``C``, and a schedule's information depends on it only through the drift
integral matrix ``M = int C_s^n dt`` and its duration
(:func:`information_from_drift_matrix`). Written once over the array namespace of
:mod:`schedopt._xp`; the designer evaluates the same expressions on CasADi symbols.

The model treats the gyro outputs as measurements of the Earth rate. The Kalman
filter of :mod:`schedopt.errormodel` uses them to propagate the attitude instead,
and there a drift along a fixed axis is practically unobservable within minutes;
the model therefore ranks schedules by the attitude information, not by what the
filter learns about the drifts (use the Riccati prediction for that).
"""

import numpy as np

from . import errormodel as em
from ._xp import NP, skew

#: Misalignment angles ``phi_E, phi_N, phi_U`` (indices into ``[phi, eps, nabla]``).
ATTITUDE = (0, 1, 2)
#: Gyro drifts ``eps_x, eps_y, eps_z``.
DRIFTS = (3, 4, 5)
#: Accelerometer biases ``nabla_x, nabla_y, nabla_z``.
BIASES = (6, 7, 8)
#: Noise densities below this floor are raised to it (a noise-free sensor would
#: carry infinite information) [SI].
NOISE_FLOOR = 1e-12


def prior_scale(problem):
    """Prior 1-sigma ``D`` of ``[phi (3), eps (3), nabla (3)]`` [rad, rad/s, m/s^2], shape (9,).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    ndarray (9,)
        Square roots of the attitude, drift and bias prior variances of the basic model
        (:func:`schedopt.errormodel.initial_covariance`) [rad, rad/s, m/s^2].
    """
    p0 = em.initial_covariance(problem, em.constants(problem, "basic"))
    return np.sqrt(np.diag(p0)[3:12])


def information_rate(problem, mat_ns, xp=NP):
    """Scaled information per unit time at orientation ``C_s^n`` [1/s].

    Parameters
    ----------
    problem : Problem
    mat_ns : array_like (..., 3, 3) or CasADi (3, 3)
        ``C_s^n`` [-].
    xp : namespace
        :data:`schedopt._xp.NP` (batched) or the CasADi namespace.

    Returns
    -------
    (..., 9, 9)
        ``D (A^T A / VRW^2 + B^T B / ARW^2) D`` (module docstring) [1/s].
    """
    site = problem.site
    fx = skew(-np.asarray(site.gravity_n, dtype=float))
    wx = skew(np.asarray(site.rate_n, dtype=float))
    vrw = max(problem.imu.accel.noise, NOISE_FLOOR)
    arw = max(problem.imu.gyro.noise, NOISE_FLOOR)
    d = prior_scale(problem)
    z = np.zeros((3, 3))
    if xp is NP:
        c = np.asarray(mat_ns, dtype=float)
        zb = np.zeros(c.shape[:-2] + (3, 3))
        a_ = np.concatenate([np.broadcast_to(fx, c.shape), zb, c], -1)
        b_ = np.concatenate([np.broadcast_to(wx, c.shape), c, zb], -1)
    else:
        c = mat_ns
        a_ = xp.block([[fx, z, c]])
        b_ = xp.block([[wx, c, z]])
    info = xp.transpose(a_) @ a_ * (1.0 / vrw ** 2) + xp.transpose(b_) @ b_ * (1.0 / arw ** 2)
    return info * np.outer(d, d) if xp is NP else xp.diag(list(d)) @ info @ xp.diag(list(d))


def information_from_drift_matrix(problem, m, total, xp=NP):
    """Scaled posterior information ``I + int information_rate dt`` from ``M`` and ``T``.

    Parameters
    ----------
    problem : Problem
    m : (3, 3) array or CasADi matrix
        ``M = int C_s^n dt`` over the schedule [s]
        (:func:`schedopt.equivalent.drift_integral_matrix`).
    total : float or CasADi scalar
        Duration ``T`` of the schedule [s].
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    (9, 9)
        Equal to :func:`information` of any schedule with that ``M`` and ``T`` [-].
    """
    site = problem.site
    fx = skew(-np.asarray(site.gravity_n, dtype=float))
    wx = skew(np.asarray(site.rate_n, dtype=float))
    vrw = max(problem.imu.accel.noise, NOISE_FLOOR)
    arw = max(problem.imu.gyro.noise, NOISE_FLOOR)
    d = prior_scale(problem)
    ff = fx.T @ fx / vrw ** 2 + wx.T @ wx / arw ** 2
    z = np.zeros((3, 3))
    if xp is NP:
        m = np.asarray(m, dtype=float)
        wm, fm = wx.T @ m / arw ** 2, fx.T @ m / vrw ** 2
        blocks = np.block([[total * ff, wm, fm], [wm.T, total * np.eye(3) / arw ** 2, z],
                           [fm.T, z, total * np.eye(3) / vrw ** 2]])
        return np.eye(9) + blocks * np.outer(d, d)
    wm, fm = (wx.T * (1.0 / arw ** 2)) @ m, (fx.T * (1.0 / vrw ** 2)) @ m
    blocks = xp.block([[total * ff, wm, fm], [xp.transpose(wm), total * np.eye(3) / arw ** 2, z],
                       [xp.transpose(fm), z, total * np.eye(3) / vrw ** 2]])
    return xp.eye(9) + xp.diag(list(d)) @ blocks @ xp.diag(list(d))


def information(problem, schedule, rotations_only=False):
    """Scaled posterior information of a schedule, ``I + int information_rate dt`` (9, 9).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    rotations_only : bool
        Return only what the rotations add (no prior, no dwells): the constant term
        of the information for fixed angles, affine in the dwells.

    Returns
    -------
    ndarray (9, 9)
        Information in prior units [-] over ``[phi, eps, nabla]``.
    """
    from .equivalent import mat_ns, time_nodes
    from ._xp import mat_bs

    mat_nb = problem.attitude.mat_nb
    t, w = time_nodes(schedule)
    total = np.einsum("k,kij->ij", w, information_rate(problem, mat_ns(schedule, mat_nb, t)))
    if not rotations_only:
        return np.eye(9) + total
    static = information_rate(problem, mat_nb @ mat_bs(schedule.gimbal_angles.T))
    # Dwells are constant: their exact contribution is the dwell-weighted rate.
    return total - np.einsum("k,kij->ij", schedule.dwells, static)


def criterion(info, states=ATTITUDE, xp=NP):
    """D_s criterion ``(1 / n_s) log det`` of the posterior covariance of ``states`` [-].

    Parameters
    ----------
    info : (9, 9)
        Scaled posterior information (:func:`information`).
    states : sequence of int
        Indices of the states of interest.
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    float or CasADi scalar
        The criterion [-]: 0 for the prior alone, negative once the measurements inform
        the states; ``inf`` for a singular information (NumPy).

    Notes
    -----
    ``log det (I^-1)_ss = log det I_rr - log det I`` (``r``: the other states), so
    no inverse is needed; on CasADi symbols the log-determinants come from a
    Cholesky factorisation. Infinite for a singular information (NumPy).
    """
    states = list(states)
    rest = [i for i in range(info.shape[0]) if i not in states]
    if xp is NP:
        info = 0.5 * (np.asarray(info, dtype=float) + np.asarray(info, dtype=float).T)
        sign, full = np.linalg.slogdet(info)
        sign_r, part = np.linalg.slogdet(info[np.ix_(rest, rest)]) if rest else (1.0, 0.0)
        if sign <= 0 or sign_r <= 0:
            return float("inf")
        return float((part - full) / len(states))
    val = -_logdet_spd(info, xp)
    if rest:
        val = val + _logdet_spd(xp.sub(info, rest, rest), xp)
    return val * (1.0 / len(states))


def _logdet_spd(m, xp):
    """log det of a symmetric positive definite matrix through its Cholesky factor."""
    n = m.shape[0]
    ell = [[None] * n for _ in range(n)]
    out = 0.0
    for j in range(n):
        s = xp.entry(m, j, j)
        for k in range(j):
            s = s - ell[j][k] * ell[j][k]
        ell[j][j] = xp.sqrt(s)
        out = out + xp.log(s)
        for i in range(j + 1, n):
            t = xp.entry(m, i, j)
            for k in range(j):
                t = t - ell[i][k] * ell[j][k]
            ell[i][j] = t / ell[j][j]
    return out
