"""The CasADi/IPOPT programme over the index angles and dwells of one axis sequence.

Decision variables ``x = [alpha_1 .. alpha_N, u_1 .. u_N]``: the index angles [rad]
and the dwells as fractions of the fine-alignment time ``T`` (``tau_k = T u_k``;
scaling the dwells keeps every variable of order one). Constraints:

* ``sum tau_k + sum rotation durations = T`` (smooth durations,
  :func:`schedopt.symbolic.rotation_profile`);
* ``tau_k >= min_dwell``; ``angle_min <= alpha_k <= angle_max``; ``alpha_1`` fixed
  when the family fixes the first position;
* optional epsilon constraints ``r <= drift_residual_max`` and
  ``sigma_heading <= heading_sigma_max`` (the designer's model of both).

Objective terms (all dimensionless, see :mod:`schedopt.design`): ``drift`` = ``r_g^2``,
``heading`` = ``sigma_h^2 / sigma_1^2`` (``sigma_1``: one static position for the
whole alignment), ``observability`` = ``exp`` of the quasi-static ``D_s`` criterion.
A heading or observability term alone is minimised as its logarithm.

Problems with a heading term are MX graphs of shared per-dwell Riccati Functions
(small derivative graphs) solved with a limited-memory Hessian; the others are SX
graphs with the exact Hessian.
"""

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import symbolic as sy

#: Objective terms the programme knows.
TERMS = ("drift", "heading", "observability")
#: IPOPT tolerances and iteration cap of the limited-memory (heading) programmes.
LBFGS_TOL = 1e-6
LBFGS_ACCEPTABLE_TOL = 1e-4
LBFGS_OBJ_CHANGE_TOL = 1e-7
LBFGS_MAX_ITER = 150
LBFGS_HISTORY = 30
#: Iterations and tolerance of a screening run (first stage of a multi-start).
SCREEN_ITER = 8
SCREEN_TOL = 1e-4


@dataclass(eq=False)
class LocalSolution:
    """One IPOPT run.

    Attributes
    ----------
    axes : tuple of str
        Axis sequence.
    angles : ndarray (N,)
        Index angles [rad].
    dwells : ndarray (N,)
        Dwells of the smooth model [s] (the exact schedule may differ by the
        smoothing of vanishing rotations, see :mod:`schedopt.symbolic`).
    objective : float
        Model objective value [-].
    terms : dict
        Model values of every term computed: ``r2``, ``r2_general``, and where
        present ``heading_var`` [rad^2], ``observability`` [-].
    status : str
        IPOPT's return status.
    success : bool
        IPOPT reports success (including ``Solved_To_Acceptable_Level``).
    iterations : int
    wall_s : float
        Wall time of this run [s].
    violation : float
        Largest constraint violation at the returned point [-] (scaled rows).
    origin : str
        Where the start came from.
    """

    axes: tuple
    angles: np.ndarray
    dwells: np.ndarray
    objective: float
    terms: dict
    status: str
    success: bool
    iterations: int
    wall_s: float
    violation: float
    origin: str
    x0: np.ndarray = field(default=None, repr=False)
    lam_g: np.ndarray = field(default=None, repr=False)
    lam_x: np.ndarray = field(default=None, repr=False)

    def to_dict(self):
        """JSON-ready statistics of this run."""
        return {"axes": list(self.axes), "angles_deg": np.degrees(self.angles).tolist(),
                "dwells_s": self.dwells.tolist(), "objective": float(self.objective),
                "terms": {k: float(v) for k, v in self.terms.items()}, "ipopt_status": self.status,
                "success": bool(self.success), "iterations": int(self.iterations), "wall_s": float(self.wall_s),
                "violation": float(self.violation), "origin": self.origin}


class FamilyNLP:
    """IPOPT programme of one problem and axis sequence.

    Parameters
    ----------
    problem : Problem
        With ``mechanism.ideal`` already set as wanted.
    axes : sequence of str
        Gimbal axis of every position.
    weights : dict
        ``{term: weight}`` over :data:`TERMS` (zero weights dropped).
    drift_max : float or None
        Epsilon constraint on ``r`` [-].
    heading_max : float or None
        Epsilon constraint on the heading 1-sigma [rad] of the designer's model;
        :attr:`heading_limit` may be changed between solves (calibration against
        the analysis core).
    drift_general_max : float or None
        Constraint on the generalised residual ``r_g`` [-] (used to break ties
        between drift-optimal schedules).
    proximal : float
        Weight of ``||x - x_anchor||^2`` added to the objective, the anchor being
        given to :meth:`solve` (0: none). Used to return to an optimal set at the
        point nearest to the anchor.
    heading_ref_var : float
        ``sigma_1^2`` [rad^2] normalising the heading term.
    doublings, cruise_substeps : int
        Riccati resolution (:func:`schedopt.symbolic.riccati`).
    """

    def __init__(self, problem, axes, weights, drift_max=None, heading_max=None, heading_ref_var=1.0,
                 doublings=sy.DOUBLINGS, cruise_substeps=sy.CRUISE_SUBSTEPS,
                 drift_general_max=None, proximal=0.0):
        self.problem = problem
        self.axes = tuple(axes)
        self.weights = {k: float(v) for k, v in weights.items() if v > 0}
        unknown = set(self.weights) - set(TERMS)
        if unknown:
            raise ValueError(f"unknown objective terms {sorted(unknown)}")
        self.drift_max = drift_max
        self.heading_max = heading_max
        self.heading_ref_var = float(heading_ref_var)
        n = len(self.axes)
        self.n = n
        fam = problem.family
        self.total = problem.alignment.fine_time
        t = self.total
        self.needs_heading = "heading" in self.weights or heading_max is not None
        self.needs_obs = "observability" in self.weights

        x = ca.SX.sym("x", 2 * n)
        angles = [x[i] for i in range(n)]
        dwells = [t * x[n + i] for i in range(n)]
        ss = sy.SymbolicSchedule(angles, dwells, self.axes, problem.mechanism,
                                 max_change=fam.angle_max - fam.angle_min)
        drift = sy.drift_objective_terms(ss, problem)
        sx_terms = {"r2": drift["r2"], "r2_general": drift["r2_general"]}
        if self.needs_obs:
            info = sy.quasi_static_information(ss, problem)
            sx_terms["observability"] = sy.observability_criterion(info)
        g_time = ss.total / t - 1.0
        self._term_names = list(sx_terms)

        if self.needs_heading:
            model = sy.RiccatiModel(problem)
            segs = sy.riccati_segments(ss, problem, model, cruise_substeps)
            flat = []
            for _, dur, b in segs:
                flat += [dur, b]
            seg_fn = ca.Function("segments", [x], flat)
            base_fn = ca.Function("base", [x], [g_time] + [sx_terms[k] for k in self._term_names])
            xm = ca.MX.sym("x", 2 * n)
            vals = seg_fn(xm)
            segs_mx = [(kind, vals[2 * i], vals[2 * i + 1]) for i, (kind, _, _) in enumerate(segs)]
            p_fin = sy.riccati_from_segments(model, segs_mx, doublings)
            var_h = sy.attitude_variance(p_fin, problem.attitude.mat_nb)[2]
            base = base_fn(xm)
            xv, g_time_v = xm, base[0]
            terms = dict(zip(self._term_names, base[1:]))
            terms["heading_var"] = var_h
            sym = "mx"
        else:
            xv, g_time_v, terms, sym = x, g_time, dict(sx_terms), "sx"
        self.symbolic = sym

        # A single heading or observability term is minimised in logarithmic form
        # (scale-free: the heading variance ratio spans decades between problems);
        # inside a weighted sum every term is a ratio of order one or below.
        single = len(self.weights) == 1
        f = 0
        if "drift" in self.weights:
            f = f + self.weights["drift"] * terms["r2_general"]
        if "heading" in self.weights:
            ratio = terms["heading_var"] / self.heading_ref_var
            f = f + self.weights["heading"] * (ca.log(ratio) if single else ratio)
        if "observability" in self.weights:
            o = terms["observability"]
            f = f + self.weights["observability"] * (o if single else ca.exp(o))
        self.proximal = float(proximal)
        # Parameters: the anchor of the proximal term and the heading limit (so that
        # the limit can be recalibrated against the analysis core without a rebuild).
        par = (ca.MX if sym == "mx" else ca.SX).sym("p", 2 * n + 1)
        anchor, hlim = par[:2 * n], par[2 * n]
        self.heading_limit = heading_max
        if self.proximal > 0:
            f = f + self.proximal * ca.sumsqr(xv - anchor)
        g = [g_time_v]
        lbg, ubg = [0.0], [0.0]
        self.constraint_names = ["time"]
        if drift_max is not None:
            g.append(terms["r2"] / max(drift_max, 1e-12) ** 2 - 1.0)
            lbg.append(-np.inf)
            ubg.append(0.0)
            self.constraint_names.append("drift_residual_max")
        if drift_general_max is not None:
            g.append(terms["r2_general"] / max(drift_general_max, 1e-12) ** 2 - 1.0)
            lbg.append(-np.inf)
            ubg.append(0.0)
            self.constraint_names.append("drift_general_max")
        if heading_max is not None:
            g.append(terms["heading_var"] / hlim ** 2 - 1.0)
            lbg.append(-np.inf)
            ubg.append(0.0)
            self.constraint_names.append("heading_sigma_max")
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        gg = ca.vertcat(*g)
        self.term_keys = list(terms)
        self.evaluate_fn = ca.Function("evaluate", [xv, par], [f, gg] + [terms[k] for k in self.term_keys])
        self._xv, self._f, self._g, self._par = xv, f, gg, par
        self._hessian_fn = None

        sv = problem.solver
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(sv.max_iter), "ipopt.tol": float(sv.tol),
                "ipopt.acceptable_tol": max(1e-8, float(sv.tol)), "ipopt.acceptable_iter": 10}
        if sym == "mx":
            # The Riccati model agrees with the analysis core to about 1e-3, and a
            # limited-memory Hessian converges linearly: a tighter tolerance only
            # buys iterations. The final answer is refined with the core anyway.
            opts.update({"ipopt.hessian_approximation": "limited-memory",
                         # a long memory (beyond the 2N variables) converges in far
                         # fewer iterations on these flat landscapes than the default 6
                         "ipopt.limited_memory_max_history": LBFGS_HISTORY,
                         "ipopt.tol": max(float(sv.tol), LBFGS_TOL),
                         "ipopt.acceptable_tol": LBFGS_ACCEPTABLE_TOL, "ipopt.acceptable_iter": 5,
                         "ipopt.acceptable_obj_change_tol": LBFGS_OBJ_CHANGE_TOL,
                         "ipopt.max_iter": int(min(sv.max_iter, LBFGS_MAX_ITER))})
        t0 = time.perf_counter()
        self._nlp = {"x": xv, "f": f, "g": gg, "p": par}
        self._opts = opts
        self.solver = ca.nlpsol("schedule", "ipopt", self._nlp, opts)
        self._screen = None
        self.build_s = time.perf_counter() - t0

        lo = np.concatenate([np.full(n, fam.angle_min), np.full(n, fam.min_dwell / t)])
        hi = np.concatenate([np.full(n, fam.angle_max), np.ones(n)])
        if fam.first_angle is not None:
            lo[0] = hi[0] = fam.first_angle
        self.lbx, self.ubx = lo, hi

    # -- evaluation ------------------------------------------------------------------
    def _params(self, x, anchor):
        a = x if anchor is None else np.asarray(anchor, dtype=float)
        return np.concatenate([a, [1.0 if self.heading_limit is None else self.heading_limit]])

    def evaluate(self, x, anchor=None):
        """Model objective, constraint rows and terms at ``x`` (2N,)."""
        x = np.asarray(x, dtype=float)
        out = self.evaluate_fn(x, self._params(x, anchor))
        f = float(out[0])
        g = np.array(out[1]).ravel()
        terms = {k: float(v) for k, v in zip(self.term_keys, out[2:])}
        return f, g, terms

    def violation(self, g, x=None):
        """Largest violation of the constraint rows ``g`` (and of the bounds at ``x``)."""
        v = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        out = float(v.max()) if v.size else 0.0
        if x is not None:
            xb = np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0)
            out = max(out, float(xb.max()))
        return out

    def x_of(self, angles, dwells):
        """Decision vector of the programme for angles [rad] and dwells [s]."""
        return np.concatenate([np.asarray(angles, dtype=float), np.asarray(dwells, dtype=float) / self.total])

    # -- solving ---------------------------------------------------------------------
    def _screen_solver(self):
        if self._screen is None:
            opts = dict(self._opts)
            opts.update({"ipopt.max_iter": SCREEN_ITER, "ipopt.tol": SCREEN_TOL,
                         "ipopt.acceptable_tol": SCREEN_TOL, "ipopt.acceptable_obj_change_tol": SCREEN_TOL})
            t0 = time.perf_counter()
            self._screen = ca.nlpsol("screen", "ipopt", self._nlp, opts)
            self.build_s += time.perf_counter() - t0
        return self._screen

    def solve(self, x0, origin="", anchor=None, screen=False):
        """Run IPOPT from ``x0`` (clipped into the bounds) -> :class:`LocalSolution`.

        ``anchor`` (2N,) is the point of the proximal term (default ``x0``).
        ``screen`` runs at most :data:`SCREEN_ITER` iterations at a loose tolerance
        (the first stage of a multi-start).
        """
        x0 = np.clip(np.asarray(x0, dtype=float), self.lbx, self.ubx)
        anchor = x0 if anchor is None else np.asarray(anchor, dtype=float)
        solver = self._screen_solver() if screen else self.solver
        t0 = time.perf_counter()
        try:
            res = solver(x0=x0, p=self._params(x0, anchor), lbx=self.lbx, ubx=self.ubx, lbg=self.lbg,
                         ubg=self.ubg)
            st = solver.stats()
            status = str(st.get("return_status", "unknown"))
            iters = int(st.get("iter_count", -1))
            success = bool(st.get("success", False))
            x = np.array(res["x"]).ravel()
            lam_g, lam_x = np.array(res["lam_g"]).ravel(), np.array(res["lam_x"]).ravel()
        except RuntimeError as e:  # evaluation errors surface as exceptions
            status, iters, success, x = f"error: {e}", -1, False, x0
            lam_g, lam_x = None, None
        wall = time.perf_counter() - t0
        f, g, terms = self.evaluate(x, anchor)
        n = self.n
        if not np.isfinite(f):
            success = False
        return LocalSolution(axes=self.axes, angles=x[:n].copy(), dwells=x[n:] * self.total, objective=f,
                             terms=terms, status=status, success=success, iterations=iters, wall_s=wall,
                             violation=self.violation(g, x), origin=origin, x0=x0, lam_g=lam_g, lam_x=lam_x)

    def flat_directions(self, sol, rtol=1e-6):
        """Flat directions of the reduced Hessian of the Lagrangian at a solution.

        The tangent space is the null space of the gradients of the equality and
        active inequality rows and of the active bounds (the fixed first angle
        included). A count above zero means the optimum is a family of schedules,
        not an isolated point.
        """
        if self.symbolic != "sx":
            raise ValueError("flat_directions needs the exact-Hessian (SX) programme")
        if self._hessian_fn is None:
            lam = ca.SX.sym("lam", self._g.shape[0])
            lag = self._f + ca.dot(lam, self._g)
            self._hessian_fn = ca.Function("lagrangian_hessian", [self._xv, self._par, lam],
                                           [ca.hessian(lag, self._xv)[0], ca.jacobian(self._g, self._xv)])
        x = np.concatenate([sol.angles, sol.dwells / self.total])
        h, jg = self._hessian_fn(x, self._params(x, None), sol.lam_g)
        h, jg = np.array(h), np.array(jg)
        _, g, _ = self.evaluate(x)
        rows = [jg[0]]
        for i in range(1, len(g)):
            if g[i] > self.ubg[i] - 1e-7 or abs(sol.lam_g[i]) > 1e-9:
                rows.append(jg[i])
        scale = np.maximum(1.0, np.abs(self.ubx - self.lbx))
        for i in range(len(x)):
            at = min(x[i] - self.lbx[i], self.ubx[i] - x[i]) <= 1e-7 * scale[i]
            if at or self.lbx[i] == self.ubx[i]:
                e = np.zeros(len(x))
                e[i] = 1.0
                rows.append(e)
        a = np.array(rows)
        _, sv, vt = np.linalg.svd(a)
        rank = int(np.sum(sv > 1e-10 * sv.max()))
        z = vt[rank:].T
        if z.shape[1] == 0:
            return 0
        ev = np.linalg.eigvalsh(z.T @ h @ z)
        big = max(np.abs(ev).max(), 1e-300)
        return int(np.sum(np.abs(ev) <= rtol * big))
