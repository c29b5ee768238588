"""CasADi expressions of the schedule physics, for the optimal schedule designer.

Everything here is a smooth function of the decision variables of a schedule
family (index angle and dwell of every position, for a fixed sequence of gimbal
axes), written with CasADi symbols and checked against the NumPy analysis core
(:mod:`schedopt.equivalent`, :mod:`schedopt.quasistatic`,
:mod:`schedopt.covariance`) in the tests. The physics itself (gimbal kinematics,
the generalised drift residual, the quasi-static information, the error model) is
the core's, evaluated on symbols through the array namespace of
:mod:`schedopt._xp`; this module only adds what a smooth programme needs.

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

Time integrals over a rotation use fixed-node Gauss-Legendre quadrature on the
acceleration phase, ``cruise_substeps`` equal pieces of the cruise and the
deceleration phase, with enough nodes for the largest sweep the angle bounds
allow (:func:`gauss_nodes_for_sweep`).

Riccati model
-------------
The filter of :mod:`schedopt.covariance` measures the velocity at
``alignment.measurement_rate`` ``f``. The designer's model of it works in
*navigation-frame sensor coordinates*: the constant sensor errors reach the
velocity and attitude equations only through ``z_a = nabla + diag(f^s) ka + dM_a
f^s`` and ``z_g = eps + diag(w_is^s) kg + dM_g w_is^s`` resolved in ``n``, so with
``xi_a = C_s^n z_a``, ``xi_g = C_s^n z_g`` (and the scale-factor and misalignment
states themselves) the system matrix of a dwell, ``[[A, B0], [0, 0]]``, and its
noise are the same at every orientation (``C_s^n C_s^n^T = I``). Hence:

* a dwell of ``tau`` is ``u = f tau`` filter steps (propagate ``1/f``, update) of
  one orientation-independent step: the steps' composition ``T^m`` (a Riccati
  map ``P -> H + A (P^-1 + G)^-1 A^T``, composed by the structure-preserving
  doubling formulas) is tabulated numerically once per problem for ``m = 0, 1,
  ...`` and interpolated between integers by C1 cubic Hermite polynomials
  (:class:`DwellTable`; alignments longer than :data:`TABLE_MAX` steps are
  tabulated in strides of several steps). At integer ``u`` the model *is* the
  discrete filter;
* a rotation is one update-and-propagation sub-step per acceleration and
  deceleration phase and ``cruise_substeps`` sub-steps of the cruise, each with the
  coupling averaged exactly over its Gauss-Legendre nodes (``h B`` is the exact
  integral of the coupling; the rest of ``int exp(A (h - s)) B(s) ds`` is of order
  ``A h``) and an update carrying the information of ``f h`` measurements;
* between positions the coordinates change by ``xi' = C_{k+1} C_k^T xi + ...``
  (:meth:`RiccatiModel.transform`).

The per-step maps (dwell, rotation sub-step, change of coordinates) reach the
designer as MX Functions of dense matrix products and a QR solve: every product is
one instruction of CasADi's virtual machine, a compiled loop, and so are the
products of their reverse derivatives; written as SX scalar code the same
arithmetic costs about three times as much with its gradient. SX callers
(:func:`riccati`) get that scalar form (``sym="sx"``); a test holds the two together.

States are scaled by their prior 1-sigma so that the covariance starts near the
identity. Zero-prior states are known exactly and stay out (their rows would be
zero next to huge scaled entries); a drift or bias whose own prior is zero stays in
(with zero variance) only while a scale-factor or misalignment state of the same
axis needs it as the coordinate of ``z``.
"""

from functools import lru_cache
from math import factorial

import casadi as ca
import numpy as np

from . import equivalent as eq
from . import errormodel as em
from . import kalman
from . import quasistatic as qs
from ._xp import casadi_namespace, mat_bs, rate_bs_s
from .spec import GIMBAL_AXES

#: Smoothing of ``|d|`` in the rotation duration [rad].
SMOOTH_ABS_EPS = 1e-3
#: Default sub-steps of a rotation's cruise phase.
CRUISE_SUBSTEPS = 2

_AXIS_INDEX = {a: i for i, a in enumerate(GIMBAL_AXES)}
_GROUP = {"eps": "g", "kg": "g", "mg": "g", "nabla": "a", "ka": "a", "ma": "a"}


# -- rotations ----------------------------------------------------------------------
def smooth_abs(x, eps=SMOOTH_ABS_EPS):
    """Smooth magnitude ``sqrt(x^2 + eps^2)`` [rad] (``>= |x|``, error ``eps^2 / 2|x|``).

    Parameters
    ----------
    x : SX or float
        Signed angle [rad].
    eps : float
        Smoothing [rad].

    Returns
    -------
    SX or float
        ``sqrt(x^2 + eps^2)`` [rad].
    """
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
    """Smooth duration of a rotation by ``d`` [rad] -> [s] (see :func:`rotation_profile`).

    Parameters
    ----------
    d : SX or float
        Signed angle change [rad].
    mechanism : Mechanism
        Rate [rad/s] and acceleration [rad/s^2] limits.
    eps : float
        Smoothing of ``|d|`` [rad].

    Returns
    -------
    SX, DM or float
        Duration [s] (``DM`` for a float ``d``; 0 for an ideal mechanism).
    """
    return rotation_profile(d, mechanism, eps)["duration"]


@lru_cache(maxsize=1)
def _reference_nodes():
    return np.polynomial.legendre.leggauss(96)


@lru_cache(maxsize=256)
def _gauss_nodes(sweep, tol):
    ref_x, ref_w = _reference_nodes()
    offsets = np.linspace(0.0, np.pi, 5)
    shapes = (lambda u: 0.5 * sweep * (u + 1.0), lambda u: 0.25 * sweep * (u + 1.0) ** 2)
    exact = [[ref_w @ np.cos(c + shape(ref_x)) for c in offsets] for shape in shapes]
    for n in range(3, 120):
        x, w = np.polynomial.legendre.leggauss(n)
        if all(abs(w @ np.cos(c + shape(x)) - e) <= tol
               for shape, row in zip(shapes, exact) for c, e in zip(offsets, row)):
            return n + 2
    raise ValueError(f"sweep {sweep} rad needs more than 120 Gauss-Legendre nodes")


def gauss_nodes_for_sweep(sweep, tol=1e-14):
    """Gauss-Legendre nodes that integrate a phase sweeping ``sweep`` [rad] to ``tol``.

    Tested on ``cos`` of a linear and of a quadratic phase (cruise and
    acceleration) at several offsets against a 96-node reference (exact to
    rounding for sweeps up to several turns); two nodes are added as a margin.

    Parameters
    ----------
    sweep : float
        Angle swept by the phase [rad]; its sign is ignored.
    tol : float
        Absolute quadrature tolerance on the test integrands [-].

    Returns
    -------
    int
        Number of Gauss-Legendre nodes (margin included).

    Raises
    ------
    ValueError
        If more than 120 nodes would be needed.
    """
    return _gauss_nodes(float(abs(sweep)), float(tol))


#: Quadrature tolerance of the Riccati sub-steps' coupling moments [-]: far below the
#: model's own 1e-3 class, far above the 1e-14 of the drift integrals.
RICCATI_NODE_TOL = 1e-9


def node_counts(mechanism, max_change, cruise_pieces=1, tol=1e-14):
    """Gauss nodes ``(accel/decel phase, cruise piece)`` for rotations up to ``max_change`` [rad].

    ``cruise_pieces`` equal pieces share the cruise; ``tol`` is the quadrature
    tolerance (:func:`gauss_nodes_for_sweep`).

    Parameters
    ----------
    mechanism : Mechanism
        Rate [rad/s] and acceleration [rad/s^2] limits.
    max_change : float
        Largest angle change of a rotation [rad].
    cruise_pieces : int
        Equal pieces of the cruise phase.
    tol : float
        Quadrature tolerance [-].

    Returns
    -------
    n_accel, n_cruise : int
        Nodes of the acceleration (and deceleration) phase and of one cruise piece.
    """
    w, a = mechanism.max_rate, mechanism.max_accel
    accel_sweep = min(0.5 * max_change, 0.5 * w * w / a) + SMOOTH_ABS_EPS
    cruise_sweep = max(max_change - w * w / a, 0.0) / cruise_pieces + SMOOTH_ABS_EPS
    return gauss_nodes_for_sweep(accel_sweep, tol), gauss_nodes_for_sweep(cruise_sweep, tol)


def _phase_pieces(profile, theta0, n_accel, n_cruise, cruise_pieces=1):
    """The rotation cut into pieces with Gauss-Legendre nodes.

    The acceleration and deceleration phases are one piece each with ``n_accel``
    nodes, the cruise is ``cruise_pieces`` equal pieces of ``n_cruise`` nodes.

    Returns
    -------
    list of ``(duration [s], [(weight [s], angle [rad], rate [rad/s], time from the
    start of the piece [s]), ...])``
    """
    s, a = profile["direction"], profile["accel"]
    ta, tc, wp, size = profile["accel_time"], profile["cruise_time"], profile["peak_rate"], profile["size"]
    ramp = wp * wp / (2.0 * a)
    # Python floats: NumPy scalars on the left of an SX product go through NumPy's
    # broadcasting machinery, a hundred times slower.
    xa, wa = (v.tolist() for v in np.polynomial.legendre.leggauss(n_accel))
    xc, wc = (v.tolist() for v in np.polynomial.legendre.leggauss(n_cruise))
    acc = [(0.5 * ta * wt, theta0 + s * 0.5 * a * tau * tau, s * a * tau, tau)
           for tau, wt in ((0.5 * ta * (x + 1.0), wt) for x, wt in zip(xa, wa))]
    pieces = [(ta, acc)]
    h = tc / cruise_pieces
    for j in range(cruise_pieces):
        pts = [(0.5 * h * wt, theta0 + s * (ramp + wp * (h * j + tau)), s * wp, tau)
               for tau, wt in ((0.5 * h * (x + 1.0), wt) for x, wt in zip(xc, wc))]
        pieces.append((h, pts))
    # Deceleration, timed back from the end of the rotation.
    dec = [(0.5 * ta * wt, theta0 + s * (size - 0.5 * a * tau * tau), s * a * tau, ta - tau)
           for tau, wt in ((0.5 * ta * (x + 1.0), wt) for x, wt in reversed(list(zip(xa, wa))))]
    pieces.append((ta, dec))
    return pieces


@lru_cache(maxsize=8)
def _orient_function(axis):
    """Function ``(gimbal (3), angle, rate) -> (C_s^b (3 x 3), rate_bs_s (3 x 1))`` with
    gimbal ``axis`` at ``angle`` [rad] turning at ``rate`` [rad/s]."""
    xp = casadi_namespace()
    g = ca.SX.sym("g", 3)
    th = ca.SX.sym("th")
    rate = ca.SX.sym("rate")
    i = _AXIS_INDEX[axis]
    gg = [g[0], g[1], g[2]]
    gg[i] = th
    rr = [0.0, 0.0, 0.0]
    rr[i] = rate
    return ca.Function(f"orient_{axis}", [g, th, rate], [mat_bs(gg, xp), rate_bs_s(gg, rr, xp)])


@lru_cache(maxsize=64)
def _rotation_function(axis, max_rate, max_accel, n_accel, n_cruise, cruise_pieces, eps):
    """CasADi Function ``(start gimbal (3), change) -> duration, then per piece: duration,
    node weights (K x 1), node C_s^b (3 x 3K), node rate_bs_s (3 x K), node times from the
    start of the piece (K x 1)``."""
    from .spec import Mechanism

    mech = Mechanism(axes=(axis,), max_rate=max_rate, max_accel=max_accel)
    g = ca.SX.sym("g", 3)
    d = ca.SX.sym("d")
    i = _AXIS_INDEX[axis]
    prof = rotation_profile(d, mech, eps)
    outs = [prof["duration"]]
    for dur, pts in _phase_pieces(prof, g[i], n_accel, n_cruise, cruise_pieces):
        orient = _orient_function(axis).map(len(pts))
        c, r = orient(g, ca.horzcat(*[q[1] for q in pts]), ca.horzcat(*[q[2] for q in pts]))
        outs += [dur, ca.vertcat(*[q[0] for q in pts]), c, r, ca.vertcat(*[q[3] for q in pts])]
    return ca.Function(f"rotation_{axis}", [g, d], outs)


def rotation_functions(axis, mechanism, nodes, riccati_nodes, cruise_substeps=CRUISE_SUBSTEPS, eps=SMOOTH_ABS_EPS):
    """The rotation Functions of :class:`SymbolicSchedule` for one gimbal axis (cached).

    Parameters
    ----------
    axis : str
        Gimbal axis ``"z"``, ``"x"`` or ``"y"``.
    mechanism : Mechanism
        Rotation limits (not ideal).
    nodes, riccati_nodes : tuple of int
        Gauss-Legendre nodes ``(accel/decel phase, cruise piece)`` of the quadrature
        and of the Riccati sub-steps (:func:`node_counts`) [-].
    cruise_substeps : int
        Pieces of every cruise phase [-].
    eps : float
        Smoothing of ``|d|`` [rad] (:func:`rotation_profile`).

    Returns
    -------
    tuple of casadi.Function
        ``(start gimbal (3), change) -> duration, then per piece ...`` with ``nodes``
        and with ``riccati_nodes`` (:func:`_rotation_function`).
    """
    return tuple(_rotation_function(axis, mechanism.max_rate, mechanism.max_accel, *k, int(cruise_substeps), eps)
                 for k in (tuple(nodes), tuple(riccati_nodes)))


def warm_rotations(axes, mechanism, max_change, cruise_substeps=CRUISE_SUBSTEPS, eps=SMOOTH_ABS_EPS):
    """Build the rotation Functions an axis sequence needs, into their cache.

    A programme built later in this process or in a process forked from it (the
    designer's second core, :mod:`schedopt.design.parallel`) finds them there: one
    built only in a forked child would be built again for every design.

    Parameters
    ----------
    axes : sequence of str
        The gimbal of every position; rotations are into positions 2, 3, ...
    mechanism : Mechanism
        Rotation limits (nothing to build for an ideal mechanism).
    max_change : float
        Largest angle change a rotation may make [rad].
    cruise_substeps : int
        Pieces of every cruise phase [-].
    eps : float
        Smoothing of ``|d|`` [rad].
    """
    if mechanism.ideal:
        return
    nodes = node_counts(mechanism, max_change, int(cruise_substeps))
    riccati_nodes = node_counts(mechanism, max_change, int(cruise_substeps), RICCATI_NODE_TOL)
    for axis in dict.fromkeys(tuple(axes)[1:]):
        rotation_functions(axis, mechanism, nodes, riccati_nodes, cruise_substeps, eps)


def node_sum(fn, weights, *mapped, extra=()):
    """``sum_q w_q fn(mapped_q..., extra...)`` over quadrature nodes with one mapped call.

    Parameters
    ----------
    fn : casadi.Function
        Its first ``len(mapped)`` inputs are given per node (``mapped``: horizontally
        stacked), the rest (``extra``) are shared.
    weights : SX (K, w)
        Node weights; each column gives one sum.
    *mapped : SX or DM
        Per-node inputs of ``fn``, the nodes stacked horizontally (K blocks).
    extra : tuple
        Inputs of ``fn`` shared by every node.

    Returns
    -------
    list of SX
        One weighted sum (shaped as ``fn``'s output) per column of ``weights``.
    """
    k = weights.shape[0]
    out = fn.map(k)(*mapped, *extra)
    r, c = fn.size_out(0)
    flat = ca.reshape(out, r * c, k)
    return [ca.reshape(flat @ weights[:, j], r, c) for j in range(weights.shape[1])]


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
    cruise_substeps : int
        Pieces of every cruise phase (quadrature and Riccati sub-steps).

    Attributes
    ----------
    positions : list of dict
        ``gimbal`` (3 expressions), ``mat_bs`` (3 x 3), ``dwell``.
    rotations : list of dict
        ``axis``, ``change`` (signed [rad]), ``duration`` [s], ``start_gimbal``,
        ``pieces``: the acceleration, cruise pieces and deceleration, each a dict of
        ``duration`` [s] and of its Gauss-Legendre nodes: ``weights`` (K, 1) [s],
        ``mat_bs`` (3, 3K), ``rate_bs_s`` (3, K) [rad/s] and ``times`` (K, 1) from the
        start of the piece [s]; ``riccati_pieces``: the same with the nodes of
        :data:`RICCATI_NODE_TOL`.
    rotation_time, total : SX
        Time spent rotating and schedule duration [s].
    nodes, riccati_nodes : tuple of int
        Gauss-Legendre nodes ``(accel/decel phase, cruise piece)`` of ``pieces`` and of
        ``riccati_pieces`` (:func:`node_counts`); ``(0, 0)`` for an ideal mechanism.
    """

    def __init__(self, angles, dwells, axes, mechanism, max_change, initial_gimbal=(0.0, 0.0, 0.0),
                 eps=SMOOTH_ABS_EPS, cruise_substeps=CRUISE_SUBSTEPS):
        xp = casadi_namespace()
        self.mechanism = mechanism
        self.axes = tuple(axes)
        if not (len(angles) == len(dwells) == len(self.axes)):
            raise ValueError("angles, dwells and axes need the same length")
        self.max_change = float(max_change)
        self.cruise_substeps = int(cruise_substeps)
        self.nodes = (node_counts(mechanism, max_change, self.cruise_substeps) if not mechanism.ideal
                      else (0, 0))
        self.riccati_nodes = (node_counts(mechanism, max_change, self.cruise_substeps, RICCATI_NODE_TOL)
                              if not mechanism.ideal else (0, 0))
        g = [ca.SX(v) for v in initial_gimbal]
        self.positions = []
        self.rotations = []
        for k, (axis, angle, dwell) in enumerate(zip(self.axes, angles, dwells)):
            i = _AXIS_INDEX[axis]
            if k > 0:
                change = angle - g[i]
                rot = {"axis": axis, "change": change, "start_gimbal": list(g), "pieces": [], "riccati_pieces":
                []}
                if mechanism.ideal:
                    rot["duration"] = ca.SX(0)
                else:
                    fn, fn_riccati = rotation_functions(axis, mechanism, self.nodes, self.riccati_nodes,
                                                        self.cruise_substeps, eps)
                    out = fn(ca.vertcat(*g), change)
                    rot["duration"] = out[0]
                    for j in range(len(out) // 5):
                        dur, ws, cs, rs, ts = out[1 + 5 * j: 6 + 5 * j]
                        rot["pieces"].append({"duration": dur, "weights": ws, "mat_bs": cs, "rate_bs_s": rs,
                                              "times": ts})
                    # Coarser nodes for the Riccati sub-steps' coupling moments.
                    out = fn_riccati(ca.vertcat(*g), change)
                    rot["riccati_pieces"] = [dict(zip(("duration", "weights", "mat_bs", "rate_bs_s", "times"),
                                                      out[1 + 5 * j: 6 + 5 * j])) for j in range(len(out) // 5)]
                self.rotations.append(rot)
            g = list(g)
            g[i] = angle
            self.positions.append({"gimbal": g, "mat_bs": mat_bs(g, xp), "dwell": dwell})
        self.rotation_time = sum((r["duration"] for r in self.rotations), ca.SX(0))
        self.total = sum((p["dwell"] for p in self.positions), ca.SX(0)) + self.rotation_time

    def integral(self, fn, mat_nb):
        """``int fn(C_s^n, rate_bs_s) dt`` over the schedule (dwells and rotation nodes).

        Parameters
        ----------
        fn : casadi.Function
            ``(C_s^n (3, 3), rate_bs_s (3, 1)) -> matrix``.
        mat_nb : ndarray (3, 3)
            Attitude ``C_b^n`` [-].

        Returns
        -------
        SX
            The integral, shaped as ``fn``'s output, in its unit times [s]: every
            dwell times ``fn`` at rest plus the quadrature over the rotations.
        """
        c_nb = ca.DM(np.asarray(mat_nb))
        zero = ca.DM.zeros(3, 1)
        acc = 0
        for p in self.positions:
            acc = acc + p["dwell"] * fn(c_nb @ p["mat_bs"], zero)
        for r in self.rotations:
            for pc in r["pieces"]:
                acc = acc + node_sum(fn, pc["weights"], c_nb @ pc["mat_bs"], pc["rate_bs_s"])[0]
        return acc


# -- drift ----------------------------------------------------------------------------
def drift_matrix(ss, mat_nb):
    """``M = int C_s^n dt`` over the schedule (3 x 3) [s], rows E, N, U; columns IMU x, y, z.

    Same quantity as :func:`schedopt.equivalent.drift_integral_matrix`.

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    mat_nb : ndarray (3, 3)
        Attitude ``C_b^n`` [-].

    Returns
    -------
    SX (3, 3)
        ``M`` [s].
    """
    c = ca.SX.sym("c", 3, 3)
    w = ca.SX.sym("w", 3)
    return ss.integral(ca.Function("c_ns", [c, w], [c]), mat_nb)


def _drift_rate_function(problem):
    c = ca.SX.sym("c", 3, 3)
    w = ca.SX.sym("w", 3)
    return ca.Function("drift_rate", [c, w], [eq.generalised_drift_rate(problem, c, w, casadi_namespace())])


def drift_vector(ss, problem):
    """Generalised drift vector ``v`` [s] (:func:`schedopt.equivalent.generalised_drift_vector`).

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    problem : Problem
        Gives the attitude, the site and the IMU's errors.

    Returns
    -------
    SX (R, 1)
        ``v`` [s], ``R = drift_rows(problem)`` (:func:`schedopt.equivalent.drift_rows`).
    """
    return ss.integral(_drift_rate_function(problem), problem.attitude.mat_nb)


def drift_objective_terms(ss, problem):
    """Drift-objective terms of a problem.

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    problem : Problem
        Gives the attitude, the site and the IMU's errors.

    Returns
    -------
    dict of SX
        ``r2``: the squared horizontal drift residual ``r^2`` [-]; ``r2_general``:
        the squared generalised residual ``r_g^2 = ||v||^2 / (2 T^2)``
        (:mod:`schedopt.equivalent`), equal to ``r^2`` without scale-factor errors.
    """
    v = drift_vector(ss, problem)
    tt = 2.0 * ss.total * ss.total
    return {"r2": ca.sumsqr(v[0:6]) / tt, "r2_general": ca.sumsqr(v) / tt}


def drift_lower_bound(problem, axes):
    """Analytic lower bound of ``r`` over every schedule that turns only the given axes.

    A single gimbal never modulates the IMU column along its own axis: with only
    gimbal ``a`` turning (the others at zero), the column of ``M`` along ``a`` is ``T
    C_b^n e_a`` whatever the schedule, and ``r >= ||(C_b^n e_a)[E, N]|| / sqrt 2``
    (bound attained when the other two columns cancel). With two or more axes in use
    the bound is 0. It is derived for ``r``; the generalised residual ``r_g`` only
    adds terms that are >= 0, so it bounds ``r_g`` too.

    Parameters
    ----------
    problem : Problem
        Gives the attitude ``C_b^n``.
    axes : sequence of str
        Gimbal axes the schedules turn.

    Returns
    -------
    float
        Lower bound of ``r`` [-].
    """
    used = sorted(set(axes))
    if len(used) > 1:
        return 0.0
    e = np.zeros(3)
    e[{"z": 2, "x": 0, "y": 1}[used[0]]] = 1.0
    col = problem.attitude.mat_nb @ e
    return float(np.linalg.norm(col[:2]) / np.sqrt(2.0))


# -- quasi-static information ---------------------------------------------------------
def quasi_static_information(ss, problem, m=None):
    """Scaled posterior information (9 x 9) over the schedule (:func:`schedopt.quasistatic.information`),
    from its drift matrix ``m`` (computed if not given) and duration
    (:func:`schedopt.quasistatic.information_from_drift_matrix`).

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    problem : Problem
        Gives the attitude, the site, the noise and the priors.
    m : SX (3, 3), optional
        Drift matrix ``M`` [s] (:func:`drift_matrix`); None: computed here.

    Returns
    -------
    SX (9, 9)
        Scaled information of ``[phi, eps, nabla]`` [-].
    """
    m = drift_matrix(ss, problem.attitude.mat_nb) if m is None else m
    return qs.information_from_drift_matrix(problem, m, ss.total, casadi_namespace())


def observability_criterion(info, states=qs.ATTITUDE):
    """D_s criterion of ``states`` for a symbolic information (:func:`schedopt.quasistatic.criterion`).

    Parameters
    ----------
    info : SX (9, 9)
        Scaled posterior information (:func:`quasi_static_information`).
    states : sequence of int
        Indices into ``[phi, eps, nabla]`` of the states of interest (default: attitude).

    Returns
    -------
    SX
        ``(1 / n_s) log det`` of the scaled posterior covariance of ``states`` [-].
    """
    return qs.criterion(info, states, casadi_namespace())


# -- Riccati --------------------------------------------------------------------------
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
        Noise intensity of the velocity/attitude states [state units^2/s].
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


def compose(t1, t2):
    """The Riccati map ``t1`` followed by ``t2`` as one map (structure-preserving doubling).

    A map ``t = (A, G, H)`` (NumPy, full n x n) takes ``P`` to ``H + A (P^-1 + G)^-1
    A^T``: an update carrying the information ``G``, then the transition ``A`` with
    process noise ``H``. With ``W = (I + H1 G2)^-1``: ``A = A2 W A1``, ``G = G1 +
    A1^T G2 W A1``, ``H = H2 + A2 W H1 A2^T``. ``I + H1 G2`` has eigenvalues >= 1
    (``H1, G2 >= 0``), so the composition is well conditioned however much
    information it carries.

    Parameters
    ----------
    t1, t2 : tuple of ndarray (n, n)
        Maps ``(A, G, H)``, applied ``t1`` first
        [A: state units per state unit; G: 1/state units^2; H: state units^2].

    Returns
    -------
    tuple of ndarray (n, n)
        ``(A, G, H)`` of the composition, ``G`` and ``H`` symmetrised
        [A: state units per state unit; G: 1/state units^2; H: state units^2].
    """
    a1, g1, h1 = t1
    a2, g2, h2 = t2
    w = np.linalg.inv(np.eye(a1.shape[0]) + h1 @ g2)
    a = a2 @ w @ a1
    g = g1 + a1.T @ g2 @ w @ a1
    h = h2 + a2 @ w @ h1 @ a2.T
    return a, 0.5 * (g + g.T), 0.5 * (h + h.T)


def apply(t, p):
    """``H + A (P^-1 + G)^-1 A^T`` of a map ``t`` for a covariance ``p`` (NumPy).

    Parameters
    ----------
    t : tuple of ndarray (n, n)
        Map ``(A, G, H)`` (:func:`compose`)
        [A: state units per state unit; G: 1/state units^2; H: state units^2].
    p : ndarray (n, n)
        Covariance before the map (need not be invertible) [state units^2].

    Returns
    -------
    ndarray (n, n)
        Covariance after the map, symmetrised [state units^2].
    """
    a, g, h = t
    x = np.linalg.solve(np.eye(p.shape[0]) + p @ g, p)
    out = h + a @ x @ a.T
    return 0.5 * (out + out.T)


class DwellTable:
    """Riccati maps ``T^(s m)`` of ``m = 0 .. M`` strides of ``s`` orientation-independent
    filter steps, and their C1 cubic Hermite interpolation in ``u = f tau / s``.

    Parameters
    ----------
    step : tuple of ndarray
        ``(A, G, H)`` of one step (:func:`compose`), scaled coordinates; the sensor
        rows of ``A`` are ``[0, I]`` and ``H`` lives on the first 6 states.
    count : int
        ``M``, the number of strides.
    stride : int
        ``s``, filter steps per table entry (1: every whole step is exact).

    Attributes
    ----------
    values : ndarray (M + 1, L)
        Packed maps: the first 6 rows of ``A``, the upper triangles of ``G`` and of
        the 6 x 6 block of ``H``.
    cells : ndarray (M, 4 L)
        Cubic coefficients ``c0, c1, c2, c3`` of the Hermite interpolant on ``[m, m +
        1]`` (slopes: central differences in ``m``); ``v(m + s) = c0 + c1 s + c2 s^2
        + c3 s^3`` equals ``values[m]`` at ``s = 0``.
    """

    def __init__(self, step, count, stride=1):
        a1, g1, h1 = step
        n = a1.shape[0]
        self.n = n
        self.count = int(count)
        self.stride = int(stride)
        self._iu = np.triu_indices(n)
        self._iu6 = np.triu_indices(6)
        # T^s by binary powers (all powers of one map commute)
        ident = (np.eye(n), np.zeros((n, n)), np.zeros((n, n)))
        power, base, k = ident, step, self.stride
        while k:
            if k & 1:
                power = compose(power, base)
            base = compose(base, base)
            k >>= 1
        step = power
        t = ident
        rows = [self._pack(t)]
        for _ in range(self.count):
            t = compose(t, step)
            rows.append(self._pack(t))
        v = np.array(rows)
        d = np.empty_like(v)
        d[1:-1] = 0.5 * (v[2:] - v[:-2])
        d[0] = v[1] - v[0]
        d[-1] = v[-1] - v[-2]
        self.values = v
        v0, v1, d0, d1 = v[:-1], v[1:], d[:-1], d[1:]
        self.cells = np.concatenate([v0, d0, 3 * (v1 - v0) - 2 * d0 - d1, 2 * (v0 - v1) + d0 + d1], 1)
        self._function = None

    def _pack(self, t):
        a, g, h = t
        return np.concatenate([a[:6].ravel(), g[self._iu], h[:6, :6][self._iu6]])

    def unpack(self, v, symbolic=False):
        """``(A, G, H)`` from a packed vector: full n x n (NumPy) or ``(A_y (6 x n), G,
        H_yy)`` (CasADi).

        Parameters
        ----------
        v : ndarray (L,) or MX (L, 1)
            Packed map (a row of ``values`` or an interpolated one) [entries of the maps in state units].
        symbolic : bool
            ``v`` is a CasADi expression; return the CasADi blocks.

        Returns
        -------
        tuple
            NumPy: ``(A, G, H)``, each ndarray (n, n). CasADi: ``(A_y (6, n), G (n, n),
            H_yy (6, 6))``.
        """
        n = self.n
        k = 6 * n
        ng = len(self._iu[0])
        idx_g = np.zeros((n, n), dtype=int)
        idx_g[self._iu] = np.arange(ng)
        idx_g = np.maximum(idx_g, idx_g.T)
        idx_h = np.zeros((6, 6), dtype=int)
        idx_h[self._iu6] = np.arange(len(self._iu6[0]))
        idx_h = np.maximum(idx_h, idx_h.T)
        if not symbolic:
            v = np.asarray(v)
            a = np.eye(n)
            a[:6] = v[:k].reshape(6, n)
            h = np.zeros((n, n))
            h[:6, :6] = v[k + ng:][idx_h]
            return a, v[k:k + ng][idx_g], h
        ay = ca.reshape(v[0:k], n, 6).T
        g = ca.reshape(v[(k + idx_g.T).ravel().tolist()], n, n)
        h = ca.reshape(v[(k + ng + idx_h.T).ravel().tolist()], 6, 6)
        return ay, g, h

    def evaluate(self, u):
        """Interpolated packed map at ``u`` steps (NumPy).

        Parameters
        ----------
        u : float
            Position in the table, in table entries (strides of ``stride`` filter
            steps); whole numbers give the tabulated maps [table entries].

        Returns
        -------
        ndarray (L,)
            Packed map (:meth:`unpack`) [entries of the maps in state units, see unpack].
        """
        k = int(np.clip(np.floor(u), 0, self.count - 1))
        s = u - k
        c = self.cells[k].reshape(4, -1)
        return c[0] + s * (c[1] + s * (c[2] + s * c[3]))

    def function(self):
        """MX Function ``u -> (A_y (6 x n), G (n x n), H_yy (6 x 6))``, C1 in ``u``.

        The cell's coefficients come from a linear interpolant evaluated at the
        integer ``floor(u)``, i.e. used as an exact lookup table (it keeps its data,
        where a constant matrix would be copied at every evaluation).

        Returns
        -------
        casadi.Function
            ``u`` (in table entries, as :meth:`evaluate`) -> ``(A_y, G, H_yy)``; built once.
        """
        if self._function is None:
            lookup = ca.interpolant("dwell_cells", "linear", [np.arange(self.count, dtype=float)],
                                    self.cells.ravel())
            u = ca.MX.sym("u")
            k = ca.floor(ca.fmin(ca.fmax(u, 0.0), self.count - 1.0))
            s = u - k
            c = lookup(k)
            ll = self.values.shape[1]
            v = c[0:ll] + s * (c[ll:2 * ll] + s * (c[2 * ll:3 * ll] + s * c[3 * ll:4 * ll]))
            self._function = ca.Function("dwell_table", [u], list(self.unpack(v, symbolic=True)))
        return self._function


#: Functions and tables shared between models with the same numbers (content keys),
#: so that repeated designs do not rebuild them and their derivatives.
_SHARED = {}
#: A design over a scenario set keeps one model (dwell table, dwell and sub-step
#: Functions) per scenario.
_SHARED_MAX = 128
#: Largest number of dwell-table entries; longer alignments use strides of several
#: filter steps per entry.
TABLE_MAX = 4096


def _remember(key, value):
    if len(_SHARED) >= _SHARED_MAX:
        _SHARED.pop(next(iter(_SHARED)))
    _SHARED[key] = value


def _symbols(sym):
    """The CasADi symbol class of ``sym`` (``"mx"`` or ``"sx"``)."""
    if sym not in ("mx", "sx"):
        raise ValueError(f"sym must be 'mx' or 'sx', not {sym!r}")
    return ca.MX if sym == "mx" else ca.SX


def _kind(x):
    """``"sx"`` for an SX expression, else ``"mx"`` (the kind of the per-step Functions to call)."""
    return "sx" if isinstance(x, ca.SX) else "mx"


@lru_cache(maxsize=16)
def _apply_function(n, sym="mx"):
    """Function ``(P~, A_y, G, H_yy) -> H + A (P^-1 + G)^-1 A^T`` (push-through form).

    ``sym="mx"`` (the designer's): dense matrix products and a QR solve, each one
    instruction of CasADi's virtual machine; ``"sx"``: the same arithmetic as scalar
    code, for callers whose expressions are SX (an MX solve has no SX form).
    """
    s = _symbols(sym)
    ps = s.sym("p", n, n)
    ay = s.sym("ay", 6, n)
    g = s.sym("g", n, n)
    hy = s.sym("h", 6, 6)
    a = ca.vertcat(ay, ca.horzcat(s(n - 6, 6), s.eye(n - 6)))
    m = s.eye(n) + ps @ g
    x = ca.solve(m, ps, "qr") if sym == "mx" else ca.solve(m, ps)
    out = a @ x @ a.T + ca.diagcat(hy, s(n - 6, n - 6))
    return ca.Function("apply", [ps, ay, g, hy], [0.5 * (out + out.T)])


@lru_cache(maxsize=16)
def _transform_function(n, sym="mx"):
    s = _symbols(sym)
    p = s.sym("p", n, n)
    t = s.sym("t", n - 6, n - 6)
    full = ca.blockcat([[s.eye(6), s(6, n - 6)], [s(n - 6, 6), t]])
    q = full @ p @ full.T
    return ca.Function("transform", [p, t], [0.5 * (q + q.T)])


def _velocity_rows(n):
    """``H = [I3 0]`` (3 x n), structurally sparse, of the zero-velocity measurement."""
    return ca.horzcat(ca.DM.eye(3), ca.DM(3, n - 3))


def _update(q, beta, r):
    """Update with the information of ``beta`` measurements (scaled): the kernel's
    information-weighted update (:func:`schedopt.kalman.update`)."""
    return kalman.update(q, _velocity_rows(q.shape[0]), ca.DM(r), beta, xp=casadi_namespace())


class RiccatiModel:
    """The designer's model of the alignment filter (module docstring).

    Parameters
    ----------
    problem : Problem
        Gives the site, the IMU, the attitude and the alignment filter settings.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    h_max : float, optional
        Longest rotation sub-step [s] (default: the fine-alignment time).

    Attributes
    ----------
    constants : ModelConstants
    source : ndarray (n - 6,) of int
        Indices (into the error-state vector) of the sensor states the model carries:
        the drifts ``eps`` if any gyro error is estimated, the biases ``nabla`` if any
        accelerometer error is, then every estimated scale-factor and misalignment
        state.
    n : int
        Model states (6 velocity and attitude, then the sensor coordinates
        ``xi_g``, ``xi_a`` and the scale-factor and misalignment states).
    scale : ndarray (n,)
        Prior 1-sigma of the model coordinates [SI].
    rate : float
        Measurement rate [Hz].
    table : DwellTable
        Maps of ``m`` dwell steps.
    """

    def __init__(self, problem, states=None, h_max=None):
        # Gauss-Markov bias states move; the model's dwell maps need constant sensor states, so
        # the designer folds the instability into the constant biases (their combined prior).
        # The analysis core re-evaluates every design with the full model.
        c = em.constants(problem, states, markov=False)
        self.problem = problem
        self.constants = c
        f0 = em.system_matrix(c, np.eye(3))
        q0 = em.noise_matrix(c, np.eye(3))  # C C^T = I for every orientation
        h_max = problem.alignment.fine_time if h_max is None else h_max
        self.series = TransitionSeries(f0[:6, :6], q0[:6, :6], h_max)
        p0 = em.initial_covariance(problem, c)
        est = em.estimated(p0)
        names = c.states
        group = [_GROUP[nm.split("_")[0]] for nm in names[6:]]
        self.use_gyro = any(e and gr == "g" for e, gr in zip(est[6:], group))
        self.use_accel = any(e and gr == "a" for e, gr in zip(est[6:], group))
        piv = ([6, 7, 8] if self.use_gyro else []) + ([9, 10, 11] if self.use_accel else [])
        comp = [i for i in range(12, len(names)) if est[i]]
        self.source = np.array(piv + comp, dtype=int)
        self.n_xi = len(piv)
        self.n = 6 + len(self.source)
        self._comp_terms = []  # (group, row, column in the model's sensor block, input component)
        for j, i in enumerate(comp):
            kind, ax = names[i].split("_")
            col = self.n_xi + j
            if kind in ("kg", "ka"):
                r = "xyz".index(ax)
                self._comp_terms.append((_GROUP[kind], r, col, r))
            else:
                self._comp_terms.append((_GROUP[kind], "xyz".index(ax[0]), col, "xyz".index(ax[1])))
        self._p0_sensor = p0[np.ix_(self.source, self.source)]
        self.rate = problem.alignment.measurement_rate
        # Scale: prior sigma, a common one for each xi triad (the triad rotates with C).
        ref = self.sensor_transform(problem.attitude.mat_nb)
        d_s = np.sqrt(np.maximum(np.diag(ref @ self._p0_sensor @ ref.T), 0.0))
        for k0 in range(0, self.n_xi, 3):
            d_s[k0:k0 + 3] = np.sqrt(np.mean(d_s[k0:k0 + 3] ** 2))
        self.scale = np.concatenate([np.sqrt(np.diag(p0)[:6]), d_s])
        dv = self.scale[:3]
        self.r = em.measurement_noise(problem) / np.outer(dv, dv)
        self._table = None
        self._functions = {}

    # -- coordinates -----------------------------------------------------------------
    def _xi_blocks(self, c_ns, w_s, f_s, xp):
        """``(L_g, L_a)`` (3 x (n - 6)): ``C z_g`` and ``C z_a`` in the model's sensor columns,
        for inputs ``w_s``, ``f_s`` (lists of 3 scalars) at ``C = c_ns``."""
        m = len(self.source)
        lg = [[0.0] * m for _ in range(3)]
        la = [[0.0] * m for _ in range(3)]
        if self.use_gyro:
            for r in range(3):
                lg[r][r] = 1.0
        if self.use_accel:
            o = 3 if self.use_gyro else 0
            for r in range(3):
                la[r][o + r] = 1.0
        for gr, r, col, inp in self._comp_terms:
            if gr == "g":
                lg[r][col] = w_s[inp]
            else:
                la[r][col] = f_s[inp]
        return c_ns @ xp.matrix(lg), c_ns @ xp.matrix(la)

    def _inputs(self, c_ns, rate_s, xp):
        c = self.constants
        ct = xp.transpose(c_ns)
        w = ct @ xp.matrix([[v] for v in c.rate_ie_n])
        f = ct @ xp.matrix([[v] for v in c.force_n])
        w_s = [xp.entry(w, i, 0) + (0.0 if rate_s is None else rate_s[i]) for i in range(3)]
        f_s = [xp.entry(f, i, 0) for i in range(3)]
        return w_s, f_s

    def sensor_transform(self, c_ns, xp=None):
        """``M(C)`` ((n - 6) x (n - 6)): the model's sensor coordinates from the error states
        (``self.source`` order) at a static orientation ``c_ns`` (NumPy or CasADi).

        Parameters
        ----------
        c_ns : ndarray or CasADi (3, 3)
            ``C_s^n`` of the dwell [-].
        xp : namespace, optional
            :data:`schedopt._xp.NP` (default) or the CasADi namespace.

        Returns
        -------
        ndarray or CasADi ((n - 6), (n - 6))
            ``M(C)``, unscaled [sensor-coordinate units per error-state unit].
        """
        from ._xp import NP

        xp = NP if xp is None else xp
        w_s, f_s = self._inputs(c_ns, None, xp)
        lg, la = self._xi_blocks(c_ns, w_s, f_s, xp)
        m = len(self.source)
        rows = []
        if self.use_gyro:
            rows.append(lg)
        if self.use_accel:
            rows.append(la)
        comp = np.zeros((m - self.n_xi, m))
        comp[:, self.n_xi:] = np.eye(m - self.n_xi)
        if comp.shape[0]:
            rows.append(comp if xp is NP else ca.DM(comp))
        return xp.block([[r] for r in rows]) if xp is not NP else np.vstack(rows)

    def coupling(self, c_ns, rate_s, c_ref, xp):
        """Coupling ``B'`` (6 x (n - 6), unscaled) of the model's sensor coordinates of a
        dwell at ``c_ref`` into velocity and attitude at orientation ``c_ns`` turning at
        ``rate_s`` (CasADi 3-column).

        Parameters
        ----------
        c_ns : ndarray or CasADi (3, 3)
            ``C_s^n`` at the instant [-].
        rate_s : sequence of 3 or (3, 1)
            Gimbal rate ``w_bs^s`` [rad/s].
        c_ref : ndarray or CasADi (3, 3)
            ``C_s^n`` of the dwell whose coordinates the state is in [-].
        xp : namespace
            :data:`schedopt._xp.NP` or the CasADi namespace.

        Returns
        -------
        ndarray or CasADi (6, n - 6)
            ``B'``: rows velocity (E, N, U) then attitude, unscaled
            [velocity and attitude rate per sensor-coordinate unit].
        """
        w_s, f_s = self._inputs(c_ns, [rate_s[0], rate_s[1], rate_s[2]], xp)
        w_r, f_r = self._inputs(c_ref, None, xp)
        lg, la = self._xi_blocks(c_ns, w_s, f_s, xp)
        lg_r, la_r = self._xi_blocks(c_ref, w_r, f_r, xp)
        rel = c_ns @ xp.transpose(c_ref)
        # C(t) z(t) in the coordinates of the reference dwell: the triads turn by C(t) C_ref^T,
        # the scale-factor and misalignment columns carry the change of their inputs.
        nx = self.n_xi
        m = len(self.source)
        vel = la - rel @ la_r
        att = lg - rel @ lg_r
        blocks_v, blocks_a = [], []
        o = 0
        if self.use_gyro:
            blocks_v.append(xp.zeros(3, 3))
            blocks_a.append(rel)
            o = 3
        if self.use_accel:
            blocks_v.append(rel)
            blocks_a.append(xp.zeros(3, 3))
        if m > nx:
            blocks_v.append(xp.sub(vel, slice(0, 3), slice(nx, m)))
            blocks_a.append(xp.sub(att, slice(0, 3), slice(nx, m)))
        del o
        return xp.block([blocks_v, [-b for b in blocks_a]])

    def transform(self, c_from, c_to, xp):
        """Change of the sensor coordinates from a dwell at ``c_from`` to one at ``c_to``
        ((n - 6) x (n - 6), unscaled).

        Parameters
        ----------
        c_from, c_to : ndarray or CasADi (3, 3)
            ``C_s^n`` of the two dwells [-].
        xp : namespace
            :data:`schedopt._xp.NP` or the CasADi namespace.

        Returns
        -------
        ndarray or CasADi (n - 6, n - 6)
            ``T`` with ``xi' = T xi`` [-] (between sensor coordinates of one kind).
        """
        w1, f1 = self._inputs(c_from, None, xp)
        w2, f2 = self._inputs(c_to, None, xp)
        lg1, la1 = self._xi_blocks(c_from, w1, f1, xp)
        lg2, la2 = self._xi_blocks(c_to, w2, f2, xp)
        rel = c_to @ xp.transpose(c_from)
        m = len(self.source)
        nx = self.n_xi
        rows = []
        if self.use_gyro:
            d = lg2 - rel @ lg1
            rows.append([rel if k == 0 else xp.zeros(3, 3) for k in range(nx // 3)]
                        + ([xp.sub(d, slice(0, 3), slice(nx, m))] if m > nx else []))
        if self.use_accel:
            d = la2 - rel @ la1
            rows.append([rel if (k == nx // 3 - 1) else xp.zeros(3, 3) for k in range(nx // 3)]
                        + ([xp.sub(d, slice(0, 3), slice(nx, m))] if m > nx else []))
        if m > nx:
            rows.append([xp.zeros(m - nx, 3) for _ in range(nx // 3)] + [xp.eye(m - nx)])
        return xp.block(rows)

    def initial(self, c_ns, xp):
        """Scaled prior (n x n) in the model's coordinates of a first dwell at ``c_ns``.

        Parameters
        ----------
        c_ns : ndarray or CasADi (3, 3)
            ``C_s^n`` of the first dwell [-].
        xp : namespace
            :data:`schedopt._xp.NP` or the CasADi namespace.

        Returns
        -------
        ndarray or DM (n, n)
            Scaled prior covariance [-]: identity velocity/attitude block, sensor block
            ``M(C) P0 M(C)^T`` (:meth:`sensor_transform`) divided by the scales.
        """
        msn = self.sensor_transform(c_ns, xp)
        d = 1.0 / self.scale[6:]
        if xp.name == "numpy":
            ps = (msn @ self._p0_sensor @ msn.T) * np.outer(d, d)
            out = np.eye(self.n)
            out[6:, 6:] = ps
            return out
        ps = ca.DM(np.diag(d)) @ msn @ ca.DM(self._p0_sensor) @ msn.T @ ca.DM(np.diag(d))
        return ca.blockcat([[ca.DM.eye(6), ca.DM(6, self.n - 6)], [ca.DM(self.n - 6, 6), ps]])

    def drift_jacobian(self, c_ns, xp):
        """Rows (3 x n) of ``eps`` (unscaled, s frame) in the scaled model coordinates of a
        dwell at ``c_ns``: ``eps = C^T xi_g - (scale-factor and misalignment terms)``.

        Parameters
        ----------
        c_ns : ndarray or CasADi (3, 3)
            ``C_s^n`` of the dwell [-].
        xp : namespace
            :data:`schedopt._xp.NP` or the CasADi namespace.

        Returns
        -------
        ndarray or CasADi (3, n)
            ``J`` with ``eps = J x~`` [rad/s] for the scaled state ``x~``.

        Raises
        ------
        ValueError
            If the problem estimates no gyro error.
        """
        if not self.use_gyro:
            raise ValueError("the problem estimates no gyro error")
        w_s, f_s = self._inputs(c_ns, None, xp)
        lg, _ = self._xi_blocks(c_ns, w_s, f_s, xp)
        m = len(self.source)
        ct = xp.transpose(c_ns)
        blocks = [xp.zeros(3, 6), ct]
        if self.use_accel:
            blocks.append(xp.zeros(3, 3))
        if m > self.n_xi:
            blocks.append(-(ct @ xp.sub(lg, slice(0, 3), slice(self.n_xi, m))))
        return xp.block([blocks]) @ xp.diag(list(self.scale))

    # -- the filter pieces -------------------------------------------------------------
    def _dwell_step(self):
        """One dwell step (propagate ``1/f``, then update) as a scaled Riccati map."""
        n = self.n
        h = 1.0 / self.rate
        phi, gam, qyd = self.series(h)
        b0 = np.zeros((6, n - 6))
        if self.use_gyro:
            b0[3:6, 0:3] = -np.eye(3)
        if self.use_accel:
            o = 3 if self.use_gyro else 0
            b0[0:3, o:o + 3] = np.eye(3)
        dy, ds = self.scale[:6], self.scale[6:]
        a = np.eye(n)
        a[:6, :6] = phi * np.outer(1.0 / dy, dy)
        a[:6, 6:] = (gam @ b0) * np.outer(1.0 / dy, ds)
        hq = np.zeros((n, n))
        hq[:6, :6] = qyd * np.outer(1.0 / dy, 1.0 / dy)
        g = np.zeros((n, n))
        g[:3, :3] = np.linalg.inv(self.r)
        return compose((a, np.zeros((n, n)), 0.5 * (hq + hq.T)), (np.eye(n), g, np.zeros((n, n))))


    def _key(self, *extra):
        """Content key of the model's numbers (Functions built from them are shared)."""
        parts = [self.series.a, self.series.qy, self.scale, self.r,
                 np.array([self.rate, self.n, self.use_gyro, self.use_accel])]
        return (b"".join(np.ascontiguousarray(v, dtype=float).tobytes() for v in parts),) + extra

    def dwell_function(self, sym="mx"):
        """MX Function ``(P~, tau) -> P~`` of a dwell of ``tau`` [s] (scaled covariance).

        Parameters
        ----------
        sym : {"mx", "sx"}
            Kind of the map applied (:func:`_apply_function`): ``"sx"`` for SX callers.

        Returns
        -------
        casadi.Function
            ``(P~ (n, n), tau [s]) -> P~ (n, n)``, shared between models with the same numbers.
        """
        name = f"dwell_{sym}"
        if name not in self._functions:
            key = self._key("dwell", self.table.count, sym)
            if key not in _SHARED:
                pm = ca.MX.sym("p", self.n, self.n)
                tau = ca.MX.sym("tau")
                ay_, g_, h_ = self.table.function()(self.rate / self.table.stride * tau)
                _remember(key, ca.Function("dwell", [pm, tau], [_apply_function(self.n, sym)(pm, ay_, g_, h_)]))
            self._functions[name] = _SHARED[key]
        return self._functions[name]

    @property
    def table(self):
        """The :class:`DwellTable` (built on first use): ``f T + 2`` steps, in strides of
        ``ceil(f T / TABLE_MAX)`` steps for the longest alignments."""
        if self._table is None:
            steps = int(np.ceil(self.problem.alignment.fine_time * self.rate)) + 2
            stride = max(1, int(np.ceil(steps / TABLE_MAX)))
            m = int(np.ceil(steps / stride)) + 1
            key = self._key("table", m, stride)
            if key not in _SHARED:
                _remember(key, DwellTable(self._dwell_step(), m, stride))
            self._table = _SHARED[key]
        return self._table

    def static_heading_variance(self, mat_ns, steps):
        """Heading variance [rad^2] after ``steps`` whole filter steps at one orientation.

        A table entry applied to the prior (NumPy): the discrete filter itself, to
        rounding, for a single position held for ``steps / f`` seconds.

        Parameters
        ----------
        mat_ns : ndarray (3, 3)
            ``C_s^n`` of the position [-].
        steps : int
            Number of measurement intervals (at most ``count * stride`` of the table;
            exact when a multiple of its ``stride``).

        Returns
        -------
        float
            Heading-error variance [rad^2].
        """
        from ._xp import NP

        t = self.table.unpack(self.table.evaluate(steps / self.table.stride))
        p = apply(t, self.initial(mat_ns, NP))
        jac = em.euler_error_jacobian(self.problem.attitude.mat_nb) * self.scale[3:6][None, :]
        return float(kalman.attitude_variance(p, jac)[2])

    def substep_function(self, h_max, sym="mx"):
        """Function ``(P~, h, M0, M1, M2) -> P~`` of a rotation sub-step of ``h <= h_max`` [s].

        Propagation with ``Phi_yb = int_0^h exp(A (h - s)) B(s) ds``, whose first three
        terms ``sum_j A^j / j! M_j`` use the exact moments ``M_j = int (h - s)^j B~(s) ds``
        of the scaled coupling (:meth:`scaled_coupling`) and the rest the mean coupling
        ``M0 / h``; then an update with the information of ``f h`` measurements.

        Parameters
        ----------
        h_max : float
            Longest sub-step the power series must cover [s].
        sym : {"mx", "sx"}
            ``"mx"``: matrix operations (the designer's); ``"sx"``: the same arithmetic
            as scalar code, for SX callers.

        Returns
        -------
        casadi.Function
            ``(P~ (n, n), h [s], M0, M1, M2 (6, n - 6)) -> P~ (n, n)``, shared between
            models with the same numbers.
        """
        key = self._key("substep", float(h_max), sym)
        if key not in _SHARED:
            n = self.n
            s = _symbols(sym)
            p = s.sym("p", n, n)
            h = s.sym("h")
            m0, m1, m2 = (s.sym(f"m{j}", 6, n - 6) for j in range(3))
            dy = self.scale[:6]
            series = TransitionSeries(self.series.a, self.series.qy, h_max)
            phi, gam, qyd = series(h)
            sc = np.outer(1.0 / dy, dy)
            a = ca.DM(self.series.a * sc)
            ayy = phi * ca.DM(sc)
            gam = gam * ca.DM(sc)
            hyy = qyd * ca.DM(np.outer(1.0 / dy, 1.0 / dy))
            mean = m0 / ca.fmax(h, 1e-300)
            ayb = gam @ mean + a @ (m1 - 0.5 * h * m0) + 0.5 * (a @ a) @ (m2 - h * h / 3.0 * m0)
            pyy, pyb, pbb = p[0:6, 0:6], p[0:6, 6:], p[6:, 6:]
            xx = ayy @ pyy + ayb @ pyb.T
            yy = ayy @ pyb + ayb @ pbb
            pyy_n = xx @ ayy.T + yy @ ayb.T + 0.5 * (hyy + hyy.T)
            q = ca.blockcat([[0.5 * (pyy_n + pyy_n.T), yy], [yy.T, pbb]])
            q = _update(q, self.rate * h, self.r)
            _remember(key, ca.Function("substep", [p, h, m0, m1, m2], [q]))
        return _SHARED[key]

    def transform_function(self, sym="mx"):
        """Function ``(P~, T~) -> P~`` changing the sensor coordinates (scaled ``T~``).

        Parameters
        ----------
        sym : {"mx", "sx"}
            ``"mx"``: matrix operations (the designer's); ``"sx"``: scalar code, for SX callers.

        Returns
        -------
        casadi.Function
            ``(P~ (n, n), T~ (n - 6, n - 6)) -> P~ (n, n)``.
        """
        return _transform_function(self.n, sym)

    def scaled_transform(self, c_from, c_to, xp=None):
        """:meth:`transform` in scaled coordinates (CasADi; NumPy when ``xp`` is given as NP).

        Parameters
        ----------
        c_from, c_to : ndarray or CasADi (3, 3)
            ``C_s^n`` of the two dwells [-].
        xp : namespace, optional
            :data:`schedopt._xp.NP` for NumPy; None: CasADi.

        Returns
        -------
        ndarray or CasADi (n - 6, n - 6)
            Scaled ``T~`` [-] (scaled coordinates).
        """
        if xp is not None and xp.name == "numpy":
            ds = self.scale[6:]
            return self.transform(c_from, c_to, xp) * np.outer(1.0 / ds, ds)
        if "scaled_transform" not in self._functions:
            a = ca.SX.sym("a", 3, 3)
            b = ca.SX.sym("b", 3, 3)
            ds = self.scale[6:]
            t = ca.DM(np.diag(1.0 / ds)) @ self.transform(a, b, casadi_namespace()) @ ca.DM(np.diag(ds))
            self._functions["scaled_transform"] = ca.Function("scaled_transform", [a, b], [t])
        return self._functions["scaled_transform"](c_from, c_to)

    def scaled_coupling(self, c_ns, rate_s, c_ref, xp=None):
        """:meth:`coupling` in scaled coordinates (CasADi; NumPy when ``xp`` is given as NP).

        Parameters
        ----------
        c_ns : ndarray or CasADi (3, 3)
            ``C_s^n`` at the instant [-].
        rate_s : sequence of 3 or (3, 1)
            Gimbal rate ``w_bs^s`` [rad/s].
        c_ref : ndarray or CasADi (3, 3)
            ``C_s^n`` of the reference dwell [-].
        xp : namespace, optional
            :data:`schedopt._xp.NP` for NumPy; None: CasADi.

        Returns
        -------
        ndarray or CasADi (6, n - 6)
            Scaled ``B~`` [1/s].
        """
        if xp is not None and xp.name == "numpy":
            return self.coupling(c_ns, rate_s, c_ref, xp) * np.outer(1.0 / self.scale[:6], self.scale[6:])
        return self.scaled_coupling_function()(c_ns, rate_s, c_ref)

    def scaled_coupling_function(self):
        """SX Function ``(C_s^n, rate_bs_s, C_ref) -> B~`` of :meth:`scaled_coupling`.

        Returns
        -------
        casadi.Function
            ``(C_s^n (3, 3), rate_bs_s (3, 1), C_ref (3, 3)) -> B~ (6, n - 6)``; built once.
        """
        if "scaled_coupling" not in self._functions:
            c = ca.SX.sym("c", 3, 3)
            w = ca.SX.sym("w", 3)
            r = ca.SX.sym("r", 3, 3)
            b = ca.DM(np.diag(1.0 / self.scale[:6])) @ self.coupling(c, w, r, casadi_namespace()) \
                @ ca.DM(np.diag(self.scale[6:]))
            self._functions["scaled_coupling"] = ca.Function("scaled_coupling", [c, w, r], [b])
        return self._functions["scaled_coupling"]


def riccati_segments(ss, problem, model):
    """The schedule as Riccati pieces.

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    problem : Problem
        Gives the attitude ``C_b^n``.
    model : RiccatiModel
        The filter model.

    Returns
    -------
    p0 : SX (n, n)
        Scaled prior in the coordinates of the first dwell.
    segments : list
        ``("dwell", tau [s])``, ``("substep", h [s], M0, M1, M2, h_max [s])`` (the
        moments of the scaled coupling over the sub-step, :meth:`RiccatiModel.substep_function`)
        and ``("transform", T~)``, in time order.
    c_last : SX (3, 3)
        ``C_s^n`` of the last dwell.
    """
    c_nb = ca.DM(np.asarray(problem.attitude.mat_nb))
    c_pos = [c_nb @ p["mat_bs"] for p in ss.positions]
    mech = ss.mechanism
    if not mech.ideal:
        w, a = mech.max_rate, mech.max_accel
        h_accel = w / a
        h_cruise = max(ss.max_change / w - w / a, 0.0) / ss.cruise_substeps + 1.0
    out = []
    coupling = model.scaled_coupling_function()
    for k, pos in enumerate(ss.positions):
        out.append(("dwell", pos["dwell"]))
        if k < len(ss.rotations):
            pieces = ss.rotations[k]["riccati_pieces"]
            for j, pc in enumerate(pieces):
                lag = pc["duration"] - pc["times"]
                w = pc["weights"]
                m = node_sum(coupling, ca.horzcat(w, w * lag, w * lag * lag), c_nb @ pc["mat_bs"],
                             pc["rate_bs_s"], extra=(c_pos[k],))
                hm = h_accel if j in (0, len(pieces) - 1) else h_cruise
                out.append(("substep", pc["duration"], m[0], m[1], m[2], hm))
            out.append(("transform", model.scaled_transform(c_pos[k], c_pos[k + 1])))
    return model.initial(c_pos[0], casadi_namespace()), out, c_pos[-1]


def riccati_from_segments(model, p0, segments):
    """Final scaled covariance (model coordinates) after the segments; SX or MX inputs.

    Parameters
    ----------
    model : RiccatiModel
        The filter model.
    p0 : SX or MX (n, n)
        Scaled prior (:func:`riccati_segments`).
    segments : list
        Segments of :func:`riccati_segments`, in time order.

    Returns
    -------
    SX or MX (n, n)
        Scaled covariance in the model coordinates of the last dwell, of the kind of ``p0``.
    """
    sym = _kind(p0)
    dwell = model.dwell_function(sym)
    tr = model.transform_function(sym)
    p = p0
    for seg in segments:
        if seg[0] == "dwell":
            p = dwell(p, seg[1])
        elif seg[0] == "substep":
            p = model.substep_function(seg[5], sym)(p, *seg[1:5])
        else:
            p = tr(p, seg[1])
    return p


def riccati(ss, problem, states=None, model=None):
    """Final filter covariance along a symbolic schedule (SX, scaled model coordinates).

    The expression is scalar code throughout; the designer evaluates the same segments
    as an MX graph of matrix operations instead (:func:`schedopt.design.nlp.riccati_graph`),
    about three times faster with its gradient.

    Parameters
    ----------
    ss : SymbolicSchedule
        The schedule.
    problem : Problem
        Gives the attitude and the filter model.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    model : RiccatiModel, optional
        To share the numeric pieces between calls.

    Returns
    -------
    p : SX (n, n)
        Scaled covariance in the model coordinates of the last dwell.
    model : RiccatiModel
        The model used (``model`` or the one built here).
    c_last : SX (3, 3)
        ``C_s^n`` of the last dwell (for :meth:`RiccatiModel.drift_jacobian`).
    """
    model = model or RiccatiModel(problem, states)
    p0, segs, c_last = riccati_segments(ss, problem, model)
    return riccati_from_segments(model, p0, segs), model, c_last


def attitude_variance(p, model, mat_nb):
    """Variances of (pitch, roll, heading) errors [rad^2] from a scaled model covariance.

    Parameters
    ----------
    p : MX or SX (n, n)
        Scaled model covariance (:func:`riccati`).
    model : RiccatiModel
        Gives the scale of the attitude states.
    mat_nb : ndarray (3, 3)
        Attitude ``C_b^n`` [-].

    Returns
    -------
    pitch, roll, heading : MX or SX
        Variances [rad^2].
    """
    jac = em.euler_error_jacobian(np.asarray(mat_nb)) * model.scale[3:6][None, :]
    var = kalman.attitude_variance(p, ca.DM(jac), casadi_namespace())
    return var[0], var[1], var[2]


def drift_criterion(p, model, c_last):
    """D-optimal criterion of the estimated gyro drifts [-]: ``(1 / n) log det`` of their
    covariance over their prior (0 for the prior, negative once learned).

    Parameters
    ----------
    p : MX or SX (n, n)
        Scaled model covariance at the end (:func:`riccati`).
    model : RiccatiModel
        The model of ``p`` (:func:`riccati`).
    c_last : SX or DM (3, 3)
        ``C_s^n`` of the last dwell.

    Returns
    -------
    MX or SX
        Criterion [-].
    """
    idx = drift_states(model.problem, model.constants)
    jac = model.drift_jacobian(c_last, casadi_namespace())[idx, :]
    sig = np.sqrt(np.diag(em.initial_covariance(model.problem, model.constants))[6:9])[idx]
    jac = ca.DM(np.diag(1.0 / sig)) @ jac
    cov = jac @ p @ jac.T
    return qs._logdet_spd(0.5 * (cov + cov.T), _MXNamespace()) * (1.0 / len(idx))


def drift_states(problem, constants=None):
    """Indices (0, 1, 2 for x, y, z) of the gyro drifts with a positive prior.

    Parameters
    ----------
    problem : Problem
        Gives the priors.
    constants : ModelConstants, optional
        Error-model constants; None: :func:`schedopt.errormodel.constants` of the problem.

    Returns
    -------
    list of int
        Indices of the drifts in ``[eps_x, eps_y, eps_z]``.

    Raises
    ------
    ValueError
        If every gyro drift has a zero prior.
    """
    c = constants or em.constants(problem)
    p0 = em.initial_covariance(problem, c)
    idx = [i for i in range(3) if p0[6 + i, 6 + i] > 0]
    if not idx:
        raise ValueError("the problem declares every gyro drift zero: there is no drift to estimate")
    return idx


class _MXNamespace:
    """The entries of the array namespace that :func:`schedopt.quasistatic._logdet_spd` uses,
    for MX or SX matrices."""

    name = "casadi"

    @staticmethod
    def entry(a, i, j):
        return a[i, j]

    @staticmethod
    def sqrt(x):
        return ca.sqrt(x)

    @staticmethod
    def log(x):
        return ca.log(x)
