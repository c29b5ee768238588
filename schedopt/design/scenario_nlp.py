"""The CasADi/IPOPT programme over a set of scenarios: worst case, mean, or shortest time.

Each *member* of the programme is a scenario's problem with its own designer model
(:class:`schedopt.symbolic.RiccatiModel`: its noise, biases, latitude and attitude), all
sharing one schedule of index angles and dwells. With ``h_s(x)`` the member's heading
variance and ``c_s(x) = l_s . x + o_s`` a linear correction (0 unless the analysis-core
refinement sets it, :mod:`.scenarios`), the member's value is the log-variance

    ``phi_s(x) = log(h_s(x) / h_ref) + c_s(x)``

with one reference ``h_ref`` for all members, so that values compare across scenarios.

``worst`` (the ``robust_heading`` objective), epigraph form
    ``min t`` over ``x = [alpha_1 .. alpha_N, u_1 .. u_N, t]`` subject to ``phi_s(x) <= t``
    for every member and the time row ``sum tau_k + rotations = T``.
``mean`` (``expected_heading``)
    ``min log(mean_s exp(phi_s / 2))``: the log of the mean heading 1-sigma over
    ``sqrt(h_ref)``, with the time row.
``time`` (minimum time)
    ``min (sum tau_k + rotations) / T`` subject to the heading target: ``phi_s(x) <= L``
    for every member (rule ``worst``; the nominal design is one member), or
    ``log(mean_s exp(phi_s / 2)) <= L / 2`` (rule ``mean``), with ``L = log(target^2 /
    h_ref)`` a parameter, and ``sum tau_k + rotations <= T`` (``T``: the problem's
    ``alignment.fine_time``, the bound).

Dwells are fractions of ``T`` (``tau_k = T u_k``) as in :mod:`.nlp`; the limited-memory
IPOPT settings are those of the Riccati programmes there. The interface follows
:class:`schedopt.design.nlp.FamilyNLP` (``x_of``, ``solve``, ``evaluate``, ``violation``),
so the designer's multi-start (screening, joining known solutions) runs it unchanged.
"""

import time

import casadi as ca
import numpy as np

from .. import symbolic as sy
from .nlp import (JOIN_ANGLE, JOIN_DWELL, LBFGS_ACCEPTABLE_TOL, LBFGS_HISTORY, LBFGS_MAX_ITER,
                  LBFGS_OBJ_CHANGE_TOL, LBFGS_TOL, LocalSolution, _IterationCap, decision_vector, family_bounds,
                  riccati_graph)

#: Modes of the programme.
MODES = ("worst", "mean", "time")


class ScenarioNLP:
    """IPOPT programme of one axis sequence over several scenario members (module docstring).

    Parameters
    ----------
    problem : Problem
        The nominal problem: family, mechanism and ``alignment.fine_time`` (the
        alignment time, or the bound of a minimum-time design).
    axes : sequence of str
        Gimbal axis of every position.
    members : sequence of (Problem, RiccatiModel)
        The scenarios' problems and their designer models.
    mode : str
        One of :data:`MODES`.
    href : float
        Reference heading variance ``h_ref`` [rad^2].
    rule : str
        ``"worst"`` or ``"mean"``: how the ``time`` mode holds the target.
    cruise_substeps : int
        Riccati sub-steps of every cruise phase (:mod:`schedopt.symbolic`).

    Attributes
    ----------
    level : float
        ``L = log(target^2 / h_ref)`` of the ``time`` mode [-] (set before solving).
    lin, offset : ndarray (M, 2N), (M,)
        The members' linear corrections ``l_s``, ``o_s`` [-].
    """

    def __init__(self, problem, axes, members, mode, href, rule="worst", cruise_substeps=sy.CRUISE_SUBSTEPS):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}")
        if rule not in ("worst", "mean"):
            raise ValueError("rule must be 'worst' or 'mean'")
        if not members:
            raise ValueError("the programme needs at least one scenario member")
        t_build = time.perf_counter()
        self.problem = problem
        self.axes = tuple(axes)
        self.mode, self.rule = mode, rule
        self.members = list(members)
        self.href = float(href)
        n = len(self.axes)
        self.n = n
        m = len(self.members)
        fam = problem.family
        self.total = t = problem.alignment.fine_time
        self.symbolic = "mx"
        self.level = 0.0
        self.lin = np.zeros((m, 2 * n))
        self.offset = np.zeros(m)

        x = ca.SX.sym("x", 2 * n)
        ss = sy.SymbolicSchedule([x[i] for i in range(n)], [t * x[n + i] for i in range(n)], self.axes,
                                 problem.mechanism, max_change=fam.angle_max - fam.angle_min,
                                 cruise_substeps=cruise_substeps)
        x2 = ca.MX.sym("x", 2 * n)
        g_time = ca.Function("time", [x], [ss.total / t - 1.0])(x2)
        raw = []
        for q, model in self.members:
            p_fin, _ = riccati_graph(x, ss, q, model, x2)
            var = sy.attitude_variance(p_fin, model, q.attitude.mat_nb)[2]
            raw.append(ca.log(var / self.href))
        raw = ca.vertcat(*raw)
        # Parameters: the level, the offsets and the linear corrections, so that the
        # core refinement and the target need no rebuild.
        par = ca.MX.sym("p", 1 + m + 2 * n * m)
        level, off = par[0], par[1:1 + m]
        lin = ca.reshape(par[1 + m:], 2 * n, m)
        phi = raw + off + lin.T @ x2
        self.raw_fn = ca.Function("raw", [x2], [raw])
        mean_log = ca.log(ca.sum1(ca.exp(0.5 * phi)) / m)
        if mode == "worst":
            tv = ca.MX.sym("t")
            xv = ca.vertcat(x2, tv)
            f = tv
            g = [g_time, phi - tv]
            lbg = [0.0] + [-np.inf] * m
            ubg = [0.0] + [0.0] * m
            self.constraint_names = ["time"] + [f"heading_{i}" for i in range(m)]
        elif mode == "mean":
            xv = x2
            f = mean_log
            g, lbg, ubg = [g_time], [0.0], [0.0]
            self.constraint_names = ["time"]
        else:
            xv = x2
            f = g_time + 1.0
            rows = [phi - level] if rule == "worst" else [mean_log - 0.5 * level]
            g = [g_time] + rows
            k = m if rule == "worst" else 1
            lbg, ubg = [-np.inf] + [-np.inf] * k, [0.0] + [0.0] * k
            self.constraint_names = ["time"] + [f"heading_{i}" for i in range(k)]
        gg = ca.vertcat(*g)
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.evaluate_fn = ca.Function("evaluate", [xv, par], [f, gg, phi, mean_log])
        self._xv, self._x2, self._f, self._g, self._par = xv, x2, f, gg, par
        self._time_jac = ca.Function("time_gradient", [x2], [ca.gradient(g_time, x2)])
        self.nx = int(xv.shape[0])

        sv = problem.solver
        self._cap = _IterationCap(self.nx, gg.shape[0])
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.fixed_variable_treatment": "relax_bounds", "iteration_callback": self._cap,
                "ipopt.hessian_approximation": "limited-memory",
                "ipopt.limited_memory_max_history": LBFGS_HISTORY,
                "ipopt.tol": max(float(sv.tol), LBFGS_TOL),
                "ipopt.acceptable_tol": LBFGS_ACCEPTABLE_TOL, "ipopt.acceptable_iter": 5,
                "ipopt.acceptable_obj_change_tol": LBFGS_OBJ_CHANGE_TOL,
                "ipopt.max_iter": int(min(sv.max_iter, LBFGS_MAX_ITER))}
        self.solver = ca.nlpsol("scenarios", "ipopt", {"x": xv, "f": f, "g": gg, "p": par}, opts)
        lo, hi = family_bounds(problem, n)
        self.lbx2, self.ubx2 = lo, hi
        if mode == "worst":
            lo, hi = np.append(lo, -np.inf), np.append(hi, np.inf)
        self.lbx, self.ubx = lo, hi
        self.build_s = time.perf_counter() - t_build

    # -- parameters and evaluation -----------------------------------------------------
    def set_corrections(self, lin=None, offset=None):
        """Set the members' corrections ``l_s`` (M, 2N) and ``o_s`` (M,) (None: zero).

        Parameters
        ----------
        lin : array_like (M, 2N), optional
            Linear corrections ``l_s`` of the members, over the schedule coordinates [-].
        offset : array_like (M,), optional
            Constant corrections ``o_s`` [-].
        """
        m = len(self.members)
        self.lin = np.zeros((m, 2 * self.n)) if lin is None else np.asarray(lin, dtype=float).reshape(m, 2 * self.n)
        self.offset = np.zeros(m) if offset is None else np.asarray(offset, dtype=float).reshape(m)

    def _params(self):
        return np.concatenate([[self.level], self.offset, self.lin.ravel()])

    def x2_of(self, angles, dwells):
        """Angles [rad] and dwells [s] as the programme's (2N,) schedule coordinates.

        Parameters
        ----------
        angles : array_like (N,)
            Index angles [rad].
        dwells : array_like (N,)
            Dwells [s].

        Returns
        -------
        ndarray (2N,)
            ``[angles, dwells / T]`` with ``T`` the fine-alignment time.
        """
        return decision_vector(angles, dwells, self.total)

    def raw(self, x2):
        """Uncorrected member values ``log(h_s / h_ref)`` (M,) at schedule coordinates ``x2``.

        Parameters
        ----------
        x2 : array_like (2N,)
            Schedule coordinates: angles [rad], then dwells over the fine-alignment time [-].

        Returns
        -------
        ndarray (M,)
            Log heading-variance ratio of every member [-].
        """
        return np.array(self.raw_fn(np.asarray(x2, dtype=float))).ravel()

    def phi(self, x2):
        """Corrected member values ``phi_s`` (M,) at schedule coordinates ``x2``.

        Parameters
        ----------
        x2 : array_like (2N,)
            Schedule coordinates: angles [rad], then dwells over the fine-alignment time [-].

        Returns
        -------
        ndarray (M,)
            ``log(h_s / h_ref) + l_s . x2 + o_s`` of every member [-].
        """
        x2 = np.asarray(x2, dtype=float)
        return self.raw(x2) + self.offset + self.lin @ x2

    def x_of(self, angles, dwells):
        """Decision vector for angles [rad] and dwells [s]; in ``worst`` mode the epigraph
        variable starts at the largest member value (a feasible start).

        Parameters
        ----------
        angles : array_like (N,)
            Index angles [rad].
        dwells : array_like (N,)
            Dwells [s].

        Returns
        -------
        ndarray (nx,)
            ``[angles, dwells / T]``, followed in ``worst`` mode by the epigraph variable
            ``t`` [-] (``nx = 2N + 1``; else ``nx = 2N``).
        """
        x2 = self.x2_of(angles, dwells)
        if self.mode != "worst":
            return x2
        return np.append(x2, float(self.phi(x2).max()))

    def _full(self, x):
        x = np.asarray(x, dtype=float)
        if self.mode == "worst" and x.size == 2 * self.n:
            x = np.append(x, float(self.phi(x).max()))
        return x

    def evaluate(self, x):
        """Objective, constraint rows and terms (``phi_i`` per member, ``log_mean_sigma``) at ``x``.

        Parameters
        ----------
        x : array_like (nx,) or (2N,)
            Decision vector; in ``worst`` mode a (2N,) vector gets the epigraph variable
            at the largest member value
            [rad for the angles, - for the dwell fractions and the epigraph variable].

        Returns
        -------
        f : float
            Objective [-]: ``t`` (``worst``), the log of the mean heading 1-sigma over
            ``sqrt(h_ref)`` (``mean``) or the used time over ``T`` (``time``).
        g : ndarray (m,)
            Constraint rows in the order of :attr:`constraint_names` (``time`` first) [-].
        terms : dict of str to float
            ``phi_0`` .. ``phi_{M-1}`` and ``log_mean_sigma`` [-].
        """
        x = self._full(x)
        f, g, phi, mean_log = self.evaluate_fn(x, self._params())
        phi = np.array(phi).ravel()
        terms = {f"phi_{i}": float(v) for i, v in enumerate(phi)}
        terms["log_mean_sigma"] = float(mean_log)
        return float(f), np.array(g).ravel(), terms

    def violation(self, g, x=None):
        """Largest violation of the rows ``g`` (and of the bounds at ``x``).

        Parameters
        ----------
        g : ndarray (m,)
            Constraint rows (:meth:`evaluate`) [-].
        x : ndarray (nx,), optional
            Full decision vector whose bound violation counts too (None: rows only)
            [rad for the angles, - for the dwell fractions and the epigraph variable].

        Returns
        -------
        float
            Largest violation [-]; 0 when everything is met.
        """
        v = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        out = float(v.max()) if v.size else 0.0
        if x is not None:
            xb = np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0)
            out = max(out, float(xb.max()))
        return out

    def time_gradient(self, x2):
        """Gradient (2N,) of the time row ``total / T - 1`` at schedule coordinates ``x2``.

        Parameters
        ----------
        x2 : array_like (2N,) or (nx,)
            Schedule coordinates (an epigraph variable after them is ignored)
            [rad for the angles, - for the dwell fractions and the epigraph variable].

        Returns
        -------
        ndarray (2N,)
            Derivatives of the row with respect to the angles [1/rad] and to the
            dwell fractions [-].
        """
        return np.array(self._time_jac(np.asarray(x2, dtype=float)[:2 * self.n])).ravel()

    def join_radius(self, angle=JOIN_ANGLE, dwell=JOIN_DWELL):
        """Per-coordinate radius within which an iterate joins a known solution (the
        epigraph variable is free).

        Parameters
        ----------
        angle : float
            Radius on the angles [rad].
        dwell : float
            Radius on the dwells [s].

        Returns
        -------
        ndarray (nx,)
            ``angle`` for every angle, ``dwell / T`` for every dwell fraction, and
            ``inf`` for the epigraph variable in ``worst`` mode
            [rad for the angles, - for the dwell fractions and the epigraph variable].
        """
        r = np.concatenate([np.full(self.n, angle), np.full(self.n, dwell / self.total)])
        return np.append(r, np.inf) if self.mode == "worst" else r

    # -- solving -------------------------------------------------------------------------
    def solve(self, x0, origin="", max_iter=None, known=None):
        """Run IPOPT from ``x0`` (clipped into the bounds) -> :class:`LocalSolution`.

        ``max_iter`` caps the iterations of this run; ``known`` (K, nx) are solutions found
        already, which a run joins (and stops) when it comes within :meth:`join_radius`.

        Parameters
        ----------
        x0 : array_like (nx,) or (2N,)
            Start (a (2N,) start gets the epigraph variable in ``worst`` mode)
            [rad for the angles, - for the dwell fractions and the epigraph variable].
        origin : str
            Label of the start, kept in :attr:`LocalSolution.origin` (``:joined`` or
            ``:capped`` appended where the run stopped that way).
        max_iter : int, optional
            Iteration cap of this run (default: the programme's own IPOPT cap).
        known : array_like (K, nx), optional
            Decision vectors of solutions already found (default: none)
            [rad for the angles, - for the dwell fractions and the epigraph variable].

        Returns
        -------
        LocalSolution
            The run, with the terms of :meth:`evaluate`; an evaluation error gives
            status ``error: ...`` at ``x0``.
        """
        x0 = np.clip(self._full(x0), self.lbx, self.ubx)
        self._cap.limit, self._cap.count, self._cap.joined = max_iter, 0, None
        self._cap.known = None if known is None or not len(known) else np.asarray(known, dtype=float)
        self._cap.radius = self.join_radius()
        t0 = time.perf_counter()
        try:
            res = self.solver(x0=x0, p=self._params(), lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
            st = self.solver.stats()
            status = str(st.get("return_status", "unknown"))
            iters = int(st.get("iter_count", -1))
            success = bool(st.get("success", False))
            x = np.array(res["x"]).ravel()
            lam_g, lam_x = np.array(res["lam_g"]).ravel(), np.array(res["lam_x"]).ravel()
        except RuntimeError as e:  # evaluation errors surface as exceptions
            status, iters, success, x = f"error: {e}", -1, False, x0
            lam_g, lam_x = None, None
        wall = time.perf_counter() - t0
        if self._cap.joined is not None:
            origin = f"{origin}:joined"
        elif max_iter is not None and self._cap.count > max_iter and not origin.endswith(":screen"):
            origin = f"{origin}:capped"
        f, g, terms = self.evaluate(x)
        n = self.n
        if not np.isfinite(f):
            success = False
        return LocalSolution(axes=self.axes, angles=x[:n].copy(), dwells=x[n:2 * n] * self.total, objective=f,
                             terms=terms, status=status, success=success, iterations=iters, wall_s=wall,
                             violation=self.violation(g, x), origin=origin, x0=x0, lam_g=lam_g, lam_x=lam_x)
