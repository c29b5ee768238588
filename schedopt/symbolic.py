"""CasADi expressions of the schedule physics, for the optimal schedule designer.

Everything here is a smooth function of the decision variables of a schedule
family (index angle and dwell of every position, for a fixed sequence of gimbal
axes), written with CasADi ``SX`` symbols and checked against the NumPy analysis
core (:mod:`schedopt.equivalent`, :mod:`schedopt.covariance`) in the tests.

Rotations
---------
A rotation turns one gimbal by the signed difference ``d`` of its angles (no
wrapping, :mod:`schedopt.schedule`). Its rest-to-rest trapezoidal duration
``|d|/w + w/a`` (``|d| >= w^2/a``) or ``2 sqrt(|d|/a)`` is C1 at the switch but not
differentiable at ``d = 0``; the designer uses the smooth magnitude
``D = sqrt(d^2 + SMOOTH_ABS_EPS^2)`` and the smooth direction ``d / D``, so that the
modelled rotation sweeps exactly ``d`` with the profile of a turn of size ``D``.
For a real turn (``|d| >> SMOOTH_ABS_EPS``) the duration error is
``SMOOTH_ABS_EPS^2 / (2 |d| w)`` (below 1e-6 s); a vanishing turn costs
``2 sqrt(SMOOTH_ABS_EPS / a)`` instead of 0 (a few hundredths of a second), which
the designer removes from the dwells when it builds the exact schedule.

Time integrals over a rotation use fixed-node Gauss-Legendre quadrature on each
of the acceleration, cruise and deceleration phases, with enough nodes for the
largest sweep the angle bounds allow (:func:`gauss_nodes_for_sweep`).

Riccati recursion
-----------------
The filter of :mod:`schedopt.covariance` updates at ``alignment.measurement_rate``
``f``; the number of updates in a dwell is not a smooth function of the dwell. The
designer's recursion takes a fixed number ``K`` of steps per dwell, of length
``h = tau / K``, each followed by one update whose noise carries the information of
the ``f h`` measurements it stands for: ``R_step = R / (f h)``, written in
information form ``P+ = P - P H^T (f h) (f h H P H^T + R)^-1 H P`` so that a step of
zero length is no update at all. Summed over a dwell the information is ``f tau
R^-1``, as in the discrete filter; the two differ only by how the information is
spread over the dwell (checked in the tests: with ``K = tau f`` the recursion *is*
the discrete filter). Rotations are a few sub-steps, one per acceleration and
deceleration phase and ``cruise_substeps`` for the cruise, each with the system
matrix at its midpoint.

The transition matrices exploit the structure of :func:`schedopt.errormodel.system_matrix`:
``F = [[A, B(C_s^n)], [0, 0]]`` with ``A`` (velocity and attitude, 6 x 6) the same at
every IMU orientation and ``B`` the coupling of the sensor states. Hence
``Phi(h) = [[exp(A h), Gamma(h) B], [0, I]]`` with ``Gamma(h) = int_0^h exp(A s) ds``
and ``Qd(h) = blockdiag(int_0^h exp(A s) Qy exp(A s)^T ds, 0)`` where ``Qy`` is the
noise intensity of :func:`schedopt.errormodel.noise_matrix`, independent of the
orientation because ``C_s^n C_s^n^T = I``. The three functions of ``h`` are power
series with numeric matrix coefficients; their terms decay like
``(omega_s h)^k / k!`` (Schuler rate ``omega_s``), so a series truncated at the
first negligible term is exact to rounding for every step up to the alignment time.

Quasi-static information model
------------------------------
The observability objective uses the Fisher information of the static IMU
outputs, the classic analytic-alignment model: at orientation ``C = C_s^n`` the
accelerometers give ``[f^n x] phi + C nabla`` and the gyros ``[w_ie^n x] phi + C eps``
(resolved in ``n``), in white noise of root PSD VRW and ARW, so that a dwell of
``tau`` at ``C`` adds ``tau (A^T A / VRW^2 + B^T B / ARW^2)`` with
``A = [[f^n x], 0, C]``, ``B = [[w_ie^n x], C, 0]`` over ``x = [phi, eps, nabla]``.
Rotations contribute in the same way along their path. With the prior of
:func:`schedopt.errormodel.initial_covariance` and coordinates scaled by the prior
sigma, the criterion is the D-optimal (``D_s``) measure of the states of interest
(default: the three misalignment angles): ``(1 / n_s) log det`` of their posterior
covariance in prior units. The information is linear in the dwells, so for fixed
angles the allocation is a convex problem (:mod:`schedopt.design.convex`).
"""

from math import factorial

import casadi as ca
import numpy as np

from . import errormodel as em
from ._xp import casadi_namespace, mat_bs, rate_bs_s
from .spec import GIMBAL_AXES

#: Smoothing of ``|d|`` in the rotation duration [rad].
SMOOTH_ABS_EPS = 1e-3
#: Default doublings of the designer's Riccati recursion: ``2^d + 1`` steps per dwell.
DOUBLINGS = 5
#: Default sub-steps of a rotation's cruise phase in the Riccati recursion.
CRUISE_SUBSTEPS = 2
#: Default states of interest of the observability criterion (indices into
#: ``[phi_E, phi_N, phi_U, eps_x, eps_y, eps_z, nabla_x, nabla_y, nabla_z]``).
ATTITUDE = (0, 1, 2)
#: Noise densities below this floor are raised to it in the information model
#: (a noise-free sensor would carry infinite information) [SI].
NOISE_FLOOR = 1e-12

_AXIS_INDEX = {a: i for i, a in enumerate(GIMBAL_AXES)}


# -- rotations ----------------------------------------------------------------------
def smooth_abs(x, eps=SMOOTH_ABS_EPS):
    """Smooth magnitude ``sqrt(x^2 + eps^2)`` [rad] (``>= |x|``, error ``eps^2 / 2|x|``)."""
    return ca.sqrt(x * x + eps * eps)


def rotation_profile(d, mechanism, eps=SMOOTH_ABS_EPS):
    """Smooth trapezoidal profile of a rotation by the signed angle ``d``.

    Parameters
    ----------
    d : SX or float
        Signed angle change [rad].
    mechanism : Mechanism
        Rate ``w`` [rad/s] and acceleration ``a`` [rad/s^2] limits.
    eps : float
        Smoothing of ``|d|`` [rad].

    Returns
    -------
    dict
        ``size`` (smooth ``|d|``) [rad], ``direction`` (``d / size``) [-], ``peak_rate``
        [rad/s], ``accel_time``, ``cruise_time``, ``duration`` [s], ``accel`` [rad/s^2].
        All zero for an ideal mechanism.
    """
    if mechanism.ideal:
        z = ca.SX(0) if isinstance(d, ca.SX) else 0.0
        return {"size": z, "direction": z, "peak_rate": z, "accel_time": z, "cruise_time": z,
                "duration": z, "accel": mechanism.max_accel}
    w, a = mechanism.max_rate, mechanism.max_accel
    size = smooth_abs(d, eps)
    trap = size >= w * w / a
    peak = ca.if_else(trap, w, ca.sqrt(a * size))
    cruise = ca.if_else(trap, size / w - w / a, 0.0)
    accel_time = peak / a
    return {"size": size, "direction": d / size, "peak_rate": peak, "accel_time": accel_time,
            "cruise_time": cruise, "duration": 2.0 * accel_time + cruise, "accel": a}


def rotation_duration(d, mechanism, eps=SMOOTH_ABS_EPS):
    """Smooth duration of a rotation by ``d`` [rad] -> [s] (see :func:`rotation_profile`)."""
    return rotation_profile(d, mechanism, eps)["duration"]


def gauss_nodes_for_sweep(sweep, tol=1e-14):
    """Gauss-Legendre nodes that integrate a phase sweeping ``sweep`` [rad] to ``tol``.

    Tested on ``cos`` of a linear and of a quadratic phase (cruise and
    acceleration) at several offsets; two nodes are added as a margin.
    """
    sweep = float(abs(sweep))
    ref_x, ref_w = np.polynomial.legendre.leggauss(200)
    offsets = np.linspace(0.0, np.pi, 5)
    for n in range(3, 120):
        x, w = np.polynomial.legendre.leggauss(n)
        ok = True
        for shape in (lambda u: 0.5 * sweep * (u + 1.0), lambda u: 0.25 * sweep * (u + 1.0) ** 2):
            for c in offsets:
                exact = ref_w @ np.cos(c + shape(ref_x))
                if abs(w @ np.cos(c + shape(x)) - exact) > tol:
                    ok = False
                    break
            if not ok:
                break
        if ok:
            return n + 2
    raise ValueError(f"sweep {sweep} rad needs more than 120 Gauss-Legendre nodes")


def node_counts(mechanism, max_change):
    """Gauss nodes ``(accel/decel phase, cruise phase)`` for rotations up to ``max_change`` [rad]."""
    w, a = mechanism.max_rate, mechanism.max_accel
    accel_sweep = min(0.5 * max_change, 0.5 * w * w / a) + SMOOTH_ABS_EPS
    cruise_sweep = max(max_change - w * w / a, 0.0) + SMOOTH_ABS_EPS
    return gauss_nodes_for_sweep(accel_sweep), gauss_nodes_for_sweep(cruise_sweep)


def _phase_pieces(profile, theta0, n_accel, n_cruise, cruise_pieces=1):
    """The rotation cut into pieces with Gauss-Legendre nodes.

    The acceleration and deceleration phases are one piece each with ``n_accel``
    nodes, the cruise is ``cruise_pieces`` equal pieces of ``n_cruise`` nodes.

    Returns
    -------
    list of ``(duration [s], [(weight [s], angle [rad], rate [rad/s]), ...])``
    """
    s, a = profile["direction"], profile["accel"]
    ta, tc, wp, size = profile["accel_time"], profile["cruise_time"], profile["peak_rate"], profile["size"]
    ramp = wp * wp / (2.0 * a)
    xa, wa = np.polynomial.legendre.leggauss(n_accel)
    xc, wc = np.polynomial.legendre.leggauss(n_cruise)
    acc = [(0.5 * ta * wt, theta0 + s * 0.5 * a * tau * tau, s * a * tau)
           for tau, wt in ((0.5 * ta * (x + 1.0), wt) for x, wt in zip(xa, wa))]
    pieces = [(ta, acc)]
    h = tc / cruise_pieces
    for j in range(cruise_pieces):
        pts = [(0.5 * h * wt, theta0 + s * (ramp + wp * tau), s * wp)
               for tau, wt in ((h * (j + 0.5 * (x + 1.0)), wt) for x, wt in zip(xc, wc))]
        pieces.append((h, pts))
    # Deceleration, timed back from the end of the rotation.
    dec = [(0.5 * ta * wt, theta0 + s * (size - 0.5 * a * tau * tau), s * a * tau)
           for tau, wt in ((0.5 * ta * (x + 1.0), wt) for x, wt in reversed(list(zip(xa, wa))))]
    pieces.append((ta, dec))
    return pieces


class SymbolicSchedule:
    """A schedule of fixed axis sequence whose angles and dwells are CasADi expressions.

    Parameters
    ----------
    angles : sequence of SX or float, length N
        Index angle of every position [rad].
    dwells : sequence of SX or float, length N
        Dwell of every position [s].
    axes : sequence of str, length N
        Gimbal set by every position.
    mechanism : Mechanism
        Rotation limits (``ideal``: instantaneous rotations).
    max_change : float
        Largest angle change a rotation may make (sizes the quadrature) [rad].
    initial_gimbal : 3-sequence of float
        Gimbal angles (z, x, y) before position 1 [rad].
    eps : float
        Smoothing of ``|d|`` [rad] (:func:`rotation_profile`).

    Attributes
    ----------
    positions : list of dict
        ``gimbal`` (3 expressions), ``mat_bs`` (3 x 3), ``dwell``.
    rotations : list of dict
        ``axis``, ``change`` (signed [rad]), ``profile`` (:func:`rotation_profile`),
        ``start_gimbal``, ``quadrature``: list of ``(weight [s], mat_bs, rate_bs_s)``.
    rotation_time, total : SX
        Time spent rotating and schedule duration [s].
    """

    def __init__(self, angles, dwells, axes, mechanism, max_change, initial_gimbal=(0.0, 0.0, 0.0),
                 eps=SMOOTH_ABS_EPS):
        xp = casadi_namespace()
        self.mechanism = mechanism
        self.axes = tuple(axes)
        if not (len(angles) == len(dwells) == len(self.axes)):
            raise ValueError("angles, dwells and axes need the same length")
        self.max_change = float(max_change)
        self.nodes = node_counts(mechanism, max_change) if not mechanism.ideal else (0, 0)
        g = [ca.SX(v) for v in initial_gimbal]
        self.positions = []
        self.rotations = []
        for k, (axis, angle, dwell) in enumerate(zip(self.axes, angles, dwells)):
            i = _AXIS_INDEX[axis]
            if k > 0:
                change = angle - g[i]
                prof = rotation_profile(change, mechanism, eps)
                quad = []
                if not mechanism.ideal:
                    for _, pts in _phase_pieces(prof, g[i], *self.nodes):
                        quad += _orient(pts, g, i, xp)
                self.rotations.append({"axis": axis, "change": change, "profile": prof,
                                       "start_gimbal": list(g), "quadrature": quad})
            g = list(g)
            g[i] = angle
            self.positions.append({"gimbal": g, "mat_bs": mat_bs(g, xp), "dwell": dwell})
        self.rotation_time = sum((r["profile"]["duration"] for r in self.rotations), ca.SX(0))
        self.total = sum((p["dwell"] for p in self.positions), ca.SX(0)) + self.rotation_time

    def substeps(self, cruise_substeps=CRUISE_SUBSTEPS):
        """Rotation sub-steps for the Riccati recursion.

        Returns
        -------
        list (one per rotation) of list of ``(duration [s], [(weight [s], mat_bs,
        rate_bs_s), ...])``: the acceleration and deceleration phases and
        ``cruise_substeps`` equal pieces of the cruise, each with its own
        Gauss-Legendre nodes (time averages over a sub-step are exact).
        """
        xp = casadi_namespace()
        out = []
        if self.mechanism.ideal:
            return [[] for _ in self.rotations]
        n_accel, _ = self.nodes
        n_cruise = node_counts(self.mechanism, self.max_change / cruise_substeps)[1]
        for r in self.rotations:
            i = _AXIS_INDEX[r["axis"]]
            pieces = _phase_pieces(r["profile"], r["start_gimbal"][i], n_accel, n_cruise, cruise_substeps)
            out.append([(dur, [q[:3] for q in _orient(pts, r["start_gimbal"], i, xp)]) for dur, pts in pieces])
        return out


def _orient(points, gimbal, i, xp):
    """``(weight, mat_bs, rate_bs_s, gimbal, gimbal_rate)`` at rotation nodes of gimbal ``i``."""
    out = []
    for wt, th, rate in points:
        gg = list(gimbal)
        gg[i] = th
        rr = [0.0, 0.0, 0.0]
        rr[i] = rate
        out.append((wt, mat_bs(gg, xp), rate_bs_s(gg, rr, xp or casadi_namespace()), gg, rr))
    return out


# -- drift --------------------------------------------------------------------------
def drift_matrix(ss, mat_nb):
    """``M = int C_s^n dt`` over the schedule (3 x 3) [s], rows E, N, U; columns IMU x, y, z.

    Same quantity as :func:`schedopt.equivalent.drift_integral_matrix`.
    """
    acc = ca.SX.zeros(3, 3)
    for p in ss.positions:
        acc = acc + p["dwell"] * p["mat_bs"]
    for r in ss.rotations:
        for wt, cbs, *_ in r["quadrature"]:
            acc = acc + wt * cbs
    return ca.DM(np.asarray(mat_nb)) @ acc


def horizontal_residual_sq(m, total):
    """``r^2 = ||M[E,N rows, :]||_F^2 / (2 T^2)`` [-] (see :func:`schedopt.equivalent.horizontal_drift_residual`)."""
    h = m[0:2, :]
    return ca.sumsqr(h) / (2.0 * total * total)


def sensor_coupling(ss, mat_nb, rate_ie_n, force_n):
    """Integrated scale-factor coupling matrices (3 x 3 each).

    ``K_g = int C_s^n diag(w_is^s) dt`` [rad] and ``K_a = int C_s^n diag(f^s) dt``
    [m/s]: ``K_g kg`` and ``K_a ka`` are the integrated equivalent gyro drift and
    accelerometer bias of scale-factor errors ``kg``, ``ka`` (rotation rate
    included, as in :func:`schedopt.equivalent.integrated_gyro_drift`).
    """
    c_nb = ca.DM(np.asarray(mat_nb))
    w_n = ca.DM(np.asarray(rate_ie_n, dtype=float).reshape(3, 1))
    f_n = ca.DM(np.asarray(force_n, dtype=float).reshape(3, 1))

    def term(cbs, rate_s):
        c_ns = c_nb @ cbs
        w_s = c_ns.T @ w_n + rate_s
        f_s = c_ns.T @ f_n
        return c_ns @ ca.diag(w_s), c_ns @ ca.diag(f_s)

    kg = ca.SX.zeros(3, 3)
    ka = ca.SX.zeros(3, 3)
    for p in ss.positions:
        g_, a_ = term(p["mat_bs"], ca.SX.zeros(3, 1))
        kg, ka = kg + p["dwell"] * g_, ka + p["dwell"] * a_
    for r in ss.rotations:
        for wt, cbs, rate_s, *_ in r["quadrature"]:
            g_, a_ = term(cbs, rate_s)
            kg, ka = kg + wt * g_, ka + wt * a_
    return kg, ka


def drift_objective_terms(ss, problem):
    """Drift-objective terms of a problem.

    Returns
    -------
    dict of SX
        ``r2``: the squared horizontal drift residual ``r^2`` [-];
        ``r2_general``: ``r^2`` plus the squared integrated horizontal equivalent
        drift and bias of the problem's 1-sigma scale-factor errors, each in units of
        what the rms constant bias gives unmodulated over the alignment::

            r_g^2 = r^2 + ||P K_g S_kg||^2 / (2 T^2 b_g^2) + ||P K_a S_ka||^2 / (2 T^2 b_a^2)

        (``P``: E, N rows; ``S``: diagonal 1-sigma; ``b``: rms bias, or the
        scale-factor magnitude times Earth rate / gravity where the bias is zero).
        Equal to ``r^2`` when the problem has no scale-factor errors.
    """
    m = drift_matrix(ss, problem.attitude.mat_nb)
    total = ss.total
    r2 = horizontal_residual_sq(m, total)
    g, a = problem.imu.gyro, problem.imu.accel
    out = {"r2": r2, "r2_general": r2, "drift_matrix": m}
    if np.any(g.scale_factor > 0) or np.any(a.scale_factor > 0):
        site = problem.site
        kg, ka = sensor_coupling(ss, problem.attitude.mat_nb, site.rate_n, -site.gravity_n)
        extra = 0.0
        bg, ba = bias_normalisers(problem)
        if np.any(g.scale_factor > 0):
            extra = extra + ca.sumsqr(kg[0:2, :] @ ca.DM(np.diag(g.scale_factor))) / (2.0 * bg * bg)
        if np.any(a.scale_factor > 0):
            extra = extra + ca.sumsqr(ka[0:2, :] @ ca.DM(np.diag(a.scale_factor))) / (2.0 * ba * ba)
        out["r2_general"] = r2 + extra / (total * total)
    return out


def bias_normalisers(problem):
    """``(b_g, b_a)``: rms constant gyro drift [rad/s] and accelerometer bias [m/s^2].

    Where a bias is zero, the rms scale factor times the Earth rate or gravity
    takes its place (the size of the scale-factor error on the static base).
    """
    site = problem.site
    g, a = problem.imu.gyro, problem.imu.accel
    bg = float(np.sqrt(np.mean(g.bias ** 2))) or float(np.sqrt(np.mean(g.scale_factor ** 2))
                                                       * np.linalg.norm(site.rate_n))
    ba = float(np.sqrt(np.mean(a.bias ** 2))) or float(np.sqrt(np.mean(a.scale_factor ** 2)) * site.gravity)
    return bg, ba


def drift_lower_bound(problem, axes):
    """Analytic lower bound of ``r`` over every schedule that turns only the given axes.

    A single gimbal never modulates the IMU column along its own axis: with only
    gimbal ``a`` turning (the others at zero), the column of ``M`` along ``a`` is ``T
    C_b^n e_a`` whatever the schedule, and ``r >= ||(C_b^n e_a)[E, N]|| / sqrt 2``
    (bound attained when the other two columns cancel). With two or more axes in use
    the bound is 0. Only valid for ``r`` (not for ``r_g``, whose extra terms are
    >= 0, so it bounds ``r_g`` too).
    """
    used = sorted(set(axes))
    if len(used) > 1:
        return 0.0
    e = np.zeros(3)
    e[{"z": 2, "x": 0, "y": 1}[used[0]]] = 1.0
    col = problem.attitude.mat_nb @ e
    return float(np.linalg.norm(col[:2]) / np.sqrt(2.0))


# -- quasi-static information -------------------------------------------------------
def _info_rate_blocks(problem):
    """Numeric pieces of the per-unit-time information: ``(Fx, Wx, vrw, arw)``."""
    site = problem.site
    f_n = -np.asarray(site.gravity_n, dtype=float)
    w_n = np.asarray(site.rate_n, dtype=float)
    fx = np.array([[0, -f_n[2], f_n[1]], [f_n[2], 0, -f_n[0]], [-f_n[1], f_n[0], 0]])
    wx = np.array([[0, -w_n[2], w_n[1]], [w_n[2], 0, -w_n[0]], [-w_n[1], w_n[0], 0]])
    vrw = max(problem.imu.accel.noise, NOISE_FLOOR)
    arw = max(problem.imu.gyro.noise, NOISE_FLOOR)
    return fx, wx, vrw, arw


def quasi_static_prior_scale(problem):
    """Prior 1-sigma of ``[phi (3), eps (3), nabla (3)]`` [rad, rad/s, m/s^2], shape (9,)."""
    p0 = em.initial_covariance(problem, em.constants(problem, "basic"))
    return np.sqrt(np.diag(p0)[3:12])


def information_rate(problem, c_ns, xp=None):
    """Scaled information per unit time at IMU orientation ``c_ns`` (9 x 9) [1/s].

    ``D (A^T A / VRW^2 + B^T B / ARW^2) D`` with ``A = [[f x], 0, C]``,
    ``B = [[w x], C, 0]`` and ``D`` the prior sigma (module docstring). ``c_ns`` may
    be a NumPy array or a CasADi matrix.
    """
    fx, wx, vrw, arw = _info_rate_blocks(problem)
    d = quasi_static_prior_scale(problem)
    if isinstance(c_ns, (ca.SX, ca.MX)):
        z = ca.DM.zeros(3, 3)
        a_ = ca.horzcat(ca.DM(fx), z, c_ns)
        b_ = ca.horzcat(ca.DM(wx), c_ns, z)
        dd = ca.DM(np.diag(d))
        return dd @ (a_.T @ a_ / vrw ** 2 + b_.T @ b_ / arw ** 2) @ dd
    c_ns = np.asarray(c_ns, dtype=float)
    z = np.zeros(c_ns.shape[:-2] + (3, 3))
    a_ = np.concatenate([np.broadcast_to(fx, c_ns.shape), z, c_ns], -1)
    b_ = np.concatenate([np.broadcast_to(wx, c_ns.shape), c_ns, z], -1)
    info = np.swapaxes(a_, -1, -2) @ a_ / vrw ** 2 + np.swapaxes(b_, -1, -2) @ b_ / arw ** 2
    return info * np.outer(d, d)


def quasi_static_information(ss, problem):
    """Scaled posterior information ``I + sum tau_k I_rate(C_k)`` (9 x 9) over the schedule."""
    c_nb = ca.DM(np.asarray(problem.attitude.mat_nb))
    info = ca.SX(ca.DM.eye(9))
    for p in ss.positions:
        info = info + p["dwell"] * information_rate(problem, c_nb @ p["mat_bs"])
    for r in ss.rotations:
        for wt, cbs, *_ in r["quadrature"]:
            info = info + wt * information_rate(problem, c_nb @ cbs)
    return info


def _logdet_spd(m):
    """log det of a symmetric positive definite SX matrix through a Cholesky factor."""
    n = m.shape[0]
    ell = [[None] * n for _ in range(n)]
    out = 0
    for j in range(n):
        s = m[j, j] - sum((ell[j][k] * ell[j][k] for k in range(j)), ca.SX(0))
        ell[j][j] = ca.sqrt(s)
        out = out + ca.log(s)
        for i in range(j + 1, n):
            t = m[i, j] - sum((ell[i][k] * ell[j][k] for k in range(j)), ca.SX(0))
            ell[i][j] = t / ell[j][j]
    return out


def observability_criterion(info, states=ATTITUDE):
    """``(1 / n_s) log det`` of the posterior covariance of the states of interest [-].

    Parameters
    ----------
    info : SX (9, 9)
        Scaled posterior information (:func:`quasi_static_information`).
    states : sequence of int
        Indices of the states of interest.

    Notes
    -----
    ``log det (I^-1)_ss = log det I_rr - log det I`` (``r``: the other states), so the
    criterion needs no matrix inverse. It is 0 for the prior alone and negative once
    the measurements add information; ``exp`` of it is the geometric mean of the
    posterior-to-prior variance ratios of the states of interest.
    """
    states = list(states)
    rest = [i for i in range(info.shape[0]) if i not in states]
    val = -_logdet_spd(info)
    if rest:
        val = val + _logdet_spd(info[rest, rest])
    return val / len(states)


# -- Riccati ------------------------------------------------------------------------
def _series_terms(mats, h_max, rtol=1e-17, max_order=80):
    """Truncation order of ``sum_k mats(k) h^k`` at ``h_max`` (relative to the largest term)."""
    norms = []
    for k in range(max_order):
        norms.append(np.abs(mats(k)).max() * h_max ** k)
        if k > 4 and max(norms[-3:]) <= rtol * max(norms):
            return k + 1
    raise ValueError("power series of the transition matrix does not converge")


class TransitionSeries:
    """``exp(A h)``, ``int_0^h exp(A s) ds`` and the velocity/attitude noise as power series in ``h``.

    Parameters
    ----------
    a : ndarray (6, 6)
        Velocity/attitude block of the system matrix [1/s].
    qy : ndarray (6, 6)
        Noise intensity of the velocity/attitude states.
    h_max : float
        Longest step the series must cover [s].
    """

    def __init__(self, a, qy, h_max):
        self.a = np.asarray(a, dtype=float)
        self.qy = np.asarray(qy, dtype=float)
        n = self.a.shape[0]
        pw = [np.eye(n)]
        for _ in range(80):
            pw.append(pw[-1] @ self.a)
        self._pw = pw
        order = _series_terms(lambda k: pw[k] / factorial(k), h_max)
        self.order = order
        self.phi_coef = [pw[k] / factorial(k) for k in range(order)]
        self.gamma_coef = [np.zeros((n, n))] + [pw[k] / factorial(k + 1) for k in range(order)]
        # int_0^h sum_j sum_k A^j Q A^kT s^(j+k) / (j! k!) ds
        q_coef = [np.zeros((n, n))]
        for m in range(order + 1):
            acc = np.zeros((n, n))
            for j in range(m + 1):
                acc += pw[j] @ self.qy @ pw[m - j].T / (factorial(j) * factorial(m - j))
            q_coef.append(acc / (m + 1))
        self.q_coef = q_coef

    @staticmethod
    def _horner(coef, h):
        acc = ca.DM(coef[-1])
        for c in reversed(coef[:-1]):
            acc = acc * h + ca.DM(c)
        return acc

    @staticmethod
    def _horner_np(coef, h):
        acc = coef[-1].copy()
        for c in reversed(coef[:-1]):
            acc = acc * h + c
        return acc

    def __call__(self, h):
        """``(exp(A h), Gamma(h), Qy_d(h))`` for a symbolic or numeric step ``h`` [s]."""
        if isinstance(h, (ca.SX, ca.MX)):
            return self._horner(self.phi_coef, h), self._horner(self.gamma_coef, h), self._horner(self.q_coef, h)
        return (self._horner_np(self.phi_coef, h), self._horner_np(self.gamma_coef, h),
                self._horner_np(self.q_coef, h))


class RiccatiModel:
    """Numeric pieces of the designer's Riccati recursion, in prior-scaled coordinates.

    States are scaled by the prior 1-sigma ``D`` (``x~ = D^-1 x``), so that the
    covariance starts near the identity and the doubling steps stay well
    conditioned.

    Parameters
    ----------
    problem : Problem
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    h_max : float, optional
        Longest step [s] (default: the fine-alignment time).

    Attributes
    ----------
    constants : ModelConstants
    series : TransitionSeries
        Unscaled ``exp(A h)``, ``Gamma(h)``, ``Qy_d(h)``.
    keep : ndarray (n,) of int
        Indices of the model states the recursion carries: velocity, attitude and the
        sensor states with a positive prior (:func:`schedopt.errormodel.estimated`).
    states : tuple of str
        Their names.
    scale : ndarray (n,)
        ``D`` [SI].
    p0 : ndarray (n, n)
        Scaled initial covariance.
    r : ndarray (3, 3)
        Scaled measurement covariance ``D_v^-1 R D_v^-1``.
    rate : float
        Measurement rate [Hz].
    """

    def __init__(self, problem, states=None, h_max=None):
        c = em.constants(problem, states)
        f0 = em.system_matrix(c, np.eye(3))
        q0 = em.noise_matrix(c, np.eye(3))  # C C^T = I for every orientation
        h_max = problem.alignment.fine_time if h_max is None else h_max
        self.constants = c
        self.series = TransitionSeries(f0[:6, :6], q0[:6, :6], h_max)
        p0 = em.initial_covariance(problem, c)
        # States of zero prior are known exactly and leave the recursion: their columns of
        # F never act, and keeping them would put zero next to huge scaled entries.
        keep = em.estimated(p0)
        keep[:6] = True
        self.keep = np.flatnonzero(keep)
        self.states = tuple(c.states[i] for i in self.keep)
        p0 = p0[np.ix_(self.keep, self.keep)]
        self.scale = np.sqrt(np.diag(p0))
        self.p0 = p0 / np.outer(self.scale, self.scale)
        dv = self.scale[:3]
        self.r = em.measurement_noise(problem) / np.outer(dv, dv)
        self.rate = problem.alignment.measurement_rate
        self.n = len(self.keep)
        self._coupling = None
        self._substep = None
        self._dwell = {}

    def coupling(self, c_ns, rate_s=(0.0, 0.0, 0.0)):
        """Unscaled sensor coupling block ``B`` (6 x m) of :func:`schedopt.errormodel.system_matrix`."""
        if self._coupling is None:
            xp = casadi_namespace()
            c = ca.SX.sym("c", 3, 3)
            w = ca.SX.sym("w", 3)
            b = em.system_matrix(self.constants, c, [w[0], w[1], w[2]], xp=xp)[0:6, list(self.keep[6:])]
            self._coupling = ca.Function("coupling", [c, w], [b])
        return self._coupling(c_ns, ca.vertcat(rate_s[0], rate_s[1], rate_s[2]))

    def dwell_function(self, doublings=None):
        """CasADi Function ``(P~, tau, B) -> P~`` of one dwell of ``tau`` [s] (scaled covariance).

        ``K = 2^doublings + 1`` steps (see :func:`riccati`); one Function shared by
        all dwells keeps the derivative graphs small.
        """
        doublings = DOUBLINGS if doublings is None else doublings
        if doublings not in self._dwell:
            p = ca.SX.sym("p", self.n, self.n)
            tau = ca.SX.sym("tau")
            b = ca.SX.sym("b", 6, self.n - 6)
            h = tau / (2 ** doublings + 1)
            q = _propagate(self, p, h, b)
            t = self.triple(h, b)
            for _ in range(doublings):
                t = _compose(t, t)
            q = _update(self, _apply(t, q), self.rate * h)
            self._dwell[doublings] = ca.Function(f"dwell{doublings}", [p, tau, b], [q])
        return self._dwell[doublings]

    def substep_function(self):
        """CasADi Function ``(P~, h, B) -> P~``: one propagation over ``h`` [s] and its update."""
        if self._substep is None:
            p = ca.SX.sym("p", self.n, self.n)
            h = ca.SX.sym("h")
            b = ca.SX.sym("b", 6, self.n - 6)
            self._substep = ca.Function("substep", [p, h, b], [_update(self, _propagate(self, p, h, b),
                                                                        self.rate * h)])
        return self._substep

    def triple(self, h, b):
        """One filter step ``(A, G, H)`` over ``h`` [s] with coupling ``b`` (scaled).

        The step is ``P -> H + A (P^-1 + G)^-1 A^T``: an update carrying the
        information ``G`` of ``rate h`` measurements, then the transition ``A`` with
        process noise ``H``. Returned as a dict of blocks: ``ayy``, ``ayb`` (the
        rows of the sensor states are ``[0, I]``), ``g`` (n x n), ``hyy`` (6 x 6;
        the sensor states carry no noise).
        """
        dy, db = self.scale[:6], self.scale[6:]
        phi, gam, qyd = self.series(h)
        ayy = ca.DM(np.diag(1.0 / dy)) @ phi @ ca.DM(np.diag(dy))
        ayb = ca.DM(np.diag(1.0 / dy)) @ (gam @ b) @ ca.DM(np.diag(db))
        hyy = ca.DM(np.diag(1.0 / dy)) @ qyd @ ca.DM(np.diag(1.0 / dy))
        g = ca.SX(self.n, self.n)
        g[0:3, 0:3] = (self.rate * h) * ca.DM(np.linalg.inv(self.r))
        return {"ayy": ayy, "ayb": ayb, "g": g, "hyy": 0.5 * (hyy + hyy.T)}


def _compose(t1, t2):
    """The step ``t1`` followed by ``t2`` as one step (structure-preserving doubling).

    With ``W = (I + H1 G2)^-1``: ``A = A2 W A1``, ``G = G1 + A1^T G2 W A1``,
    ``H = H2 + A2 W H1 A2^T``. ``I + H1 G2`` has eigenvalues >= 1 (``H1, G2 >= 0``),
    so the composition is well conditioned however much information it carries.
    Because ``H`` lives on the velocity/attitude block only, ``W`` needs a 6 x 6
    inverse.
    """
    m = t1["ayb"].shape[1]
    g2 = t2["g"]
    g2yy, g2yb = g2[0:6, 0:6], g2[0:6, 6:]
    mm = ca.SX.eye(6) + t1["hyy"] @ g2yy
    minv = ca.inv(mm)
    wyb = -(minv @ (t1["hyy"] @ g2yb))
    w = ca.blockcat([[minv, wyb], [ca.SX(m, 6), ca.SX.eye(m)]])
    a1 = ca.blockcat([[t1["ayy"], t1["ayb"]], [ca.SX(m, 6), ca.SX.eye(m)]])
    a2 = ca.blockcat([[t2["ayy"], t2["ayb"]], [ca.SX(m, 6), ca.SX.eye(m)]])
    a = a2 @ (w @ a1)
    g = t1["g"] + a1.T @ ((g2 @ w) @ a1)
    wh = minv @ t1["hyy"]
    hyy = t2["hyy"] + t2["ayy"] @ wh @ t2["ayy"].T
    return {"ayy": a[0:6, 0:6], "ayb": a[0:6, 6:], "g": 0.5 * (g + g.T), "hyy": 0.5 * (hyy + hyy.T)}


def _apply(t, p):
    """``H + A (P^-1 + G)^-1 A^T`` for a step ``t`` and covariance ``p`` (push-through form)."""
    n = p.shape[0]
    m = t["ayb"].shape[1]
    a = ca.blockcat([[t["ayy"], t["ayb"]], [ca.SX(m, 6), ca.SX.eye(m)]])
    x = ca.solve(ca.SX.eye(n) + p @ t["g"], p)  # (I + P G)^-1 P = (P^-1 + G)^-1
    out = a @ x @ a.T
    out[0:6, 0:6] = out[0:6, 0:6] + t["hyy"]
    return 0.5 * (out + out.T)


def _propagate(model, p, h, b):
    """Propagate the scaled covariance over ``h`` [s] with coupling ``b`` (no update)."""
    t = model.triple(h, b)
    pyy, pyb, pbb = p[0:6, 0:6], p[0:6, 6:], p[6:, 6:]
    x = t["ayy"] @ pyy + t["ayb"] @ pyb.T
    y = t["ayy"] @ pyb + t["ayb"] @ pbb
    pyy_n = x @ t["ayy"].T + y @ t["ayb"].T + t["hyy"]
    pyy_n = 0.5 * (pyy_n + pyy_n.T)
    return ca.blockcat([[pyy_n, y], [y.T, pbb]])


def _update(model, p, beta):
    """Update with the information of ``beta`` measurements (information form, scaled)."""
    u = p[:, 0:3]
    s = beta * p[0:3, 0:3] + ca.DM(model.r)
    k = ca.solve(s, u.T)  # (3, n)
    p = p - beta * (u @ k)
    return 0.5 * (p + p.T)


def riccati_segments(ss, problem, model, cruise_substeps=CRUISE_SUBSTEPS):
    """The schedule as Riccati segments ``[(kind, duration [s], B (6 x m)), ...]``.

    ``kind`` is ``"dwell"`` (``B`` at the dwell's orientation) or ``"substep"`` (a
    rotation sub-step; ``B`` averaged over it with Gauss-Legendre nodes, so that
    ``h B`` is the exact integral of the coupling, the first term of ``int exp(A (h -
    s)) B(s) ds``; the rest is of order ``A h``).
    """
    c_nb = ca.DM(np.asarray(problem.attitude.mat_nb))
    subs = ss.substeps(cruise_substeps)
    out = []
    for k, pos in enumerate(ss.positions):
        out.append(("dwell", pos["dwell"], model.coupling(c_nb @ pos["mat_bs"])))
        if k < len(subs):
            for dur, nodes in subs[k]:
                b_int = 0
                for wt, cbs, rate_s in nodes:
                    b_int = b_int + wt * model.coupling(c_nb @ cbs, rate_s)
                out.append(("substep", dur, b_int / ca.fmax(dur, 1e-300)))
    return out


def riccati_from_segments(model, segments, doublings=DOUBLINGS):
    """Final covariance (SI) over ``model.states`` after the segments; SX or MX inputs."""
    dwell = model.dwell_function(doublings)
    sub = model.substep_function()
    first = segments[0][1]
    sym = ca.MX if isinstance(first, ca.MX) else ca.SX
    p = sym(ca.DM(model.p0))
    for kind, dur, b in segments:
        p = dwell(p, dur, b) if kind == "dwell" else sub(p, dur, b)
    d = ca.DM(np.diag(model.scale))
    return d @ p @ d


def riccati(ss, problem, states=None, doublings=DOUBLINGS, cruise_substeps=CRUISE_SUBSTEPS, model=None):
    """Final filter covariance along a symbolic schedule (SX, SI units) over ``model.states``.

    Every dwell takes ``K = 2^doublings + 1`` filter steps of ``tau / K`` (module
    docstring): a propagation, then ``2^doublings`` (update, propagation) pairs
    composed by ``doublings`` structure-preserving doubling steps, then an update.

    Parameters
    ----------
    ss : SymbolicSchedule
    problem : Problem
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    doublings : int
        ``K = 2^doublings + 1`` steps per dwell.
    cruise_substeps : int
        Sub-steps of the cruise phase of every rotation.
    model : RiccatiModel, optional
        To share the numeric pieces between calls.
    """
    model = model or RiccatiModel(problem, states)
    return riccati_from_segments(model, riccati_segments(ss, problem, model, cruise_substeps), doublings)


def attitude_variance(p, mat_nb):
    """Variances of (pitch, roll, heading) errors [rad^2] (3 SX) from the covariance ``p``."""
    jac = ca.DM(em.euler_error_jacobian(np.asarray(mat_nb)))
    att = jac @ p[3:6, 3:6] @ jac.T
    return att[0, 0], att[1, 1], att[2, 2]
