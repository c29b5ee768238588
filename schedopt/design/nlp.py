"""The CasADi/IPOPT programme over the index angles and dwells of one axis sequence.

Decision variables ``x = [alpha_1 .. alpha_N, u_1 .. u_N]``: the index angles [rad]
and the dwells as fractions of the fine-alignment time ``T`` (``tau_k = T u_k``;
scaling the dwells keeps every variable of order one). Constraints:

* ``sum tau_k + sum rotation durations = T`` (smooth durations,
  :func:`schedopt.symbolic.rotation_profile`);
* ``tau_k >= min_dwell``; ``angle_min <= alpha_k <= angle_max``; ``alpha_1`` fixed
  when the family fixes the first position;
* optional epsilon constraints ``r <= drift_residual_max`` and
  ``sigma_heading <= heading_sigma_max`` (the designer's model of both), and
  ``r_g <= drift_general_max`` (the drift tie-break).

Objective terms (all dimensionless, see :mod:`schedopt.design`): ``drift`` = ``r_g^2``,
``heading`` = ``sigma_h^2 / sigma_1^2`` (``sigma_1``: one static position for the
whole alignment), ``observability`` = ``exp`` of the quasi-static ``D_s`` criterion of
the misalignments, ``drift_estimation`` = ``exp`` of the Riccati ``D`` criterion of
the gyro drifts. A single heading, observability or drift-estimation term is
minimised as its logarithm. Two parameters shape the objective without a rebuild:
a proximal term ``w ||x - anchor||^2`` and a linear term ``c . x`` (the correction
that makes the model's gradient the analysis core's, :mod:`.evaluation`). A
*tunable* programme also takes the scale of its objective terms and the proximal
weight as parameters, so that the multi-start and the projection of the tie-break
(:mod:`.tiebreak`) share one solver: an exact Hessian of an SX programme at N = 8
takes about half a second to build.

Programmes with a Riccati term (heading, drift estimation) are MX graphs of
shared per-step Functions (:class:`schedopt.symbolic.RiccatiModel`) solved with a
limited-memory Hessian (IPOPT evaluates their objective with its gradient in one
sweep where the trial point is likely to be accepted, :class:`_SharedObjective`);
the others are SX graphs with the exact Hessian. One IPOPT
solver serves every run; the iteration cap of a run (a screening run stops early)
is applied through IPOPT's iteration callback.
"""

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import symbolic as sy
from .. import units

#: Objective terms the programme knows.
TERMS = ("drift", "heading", "observability", "drift_estimation")
#: Terms that need the Riccati model.
RICCATI_TERMS = ("heading", "drift_estimation")
#: IPOPT tolerances and iteration cap of the limited-memory (Riccati) programmes.
LBFGS_TOL = 1e-6
LBFGS_ACCEPTABLE_TOL = 1e-4
LBFGS_OBJ_CHANGE_TOL = 1e-7
LBFGS_MAX_ITER = 150
#: Iteration cap of the limited-memory runs whose result the analysis-core refinement
#: continues (multi-start refinement, corrected solves); reaching it is ``:capped``.
REFINE_RUN_ITER = 60
LBFGS_HISTORY = 30
#: Iterations of a screening run (first stage of a multi-start).
SCREEN_ITER = 8
#: A run whose iterate comes this close (angles [rad], dwells [s]) to a known
#: solution joins it and stops (multi-start).
JOIN_ANGLE = 1.0 * units.DEG
JOIN_DWELL = 1.0


@dataclass(eq=False)
class LocalSolution:
    """One IPOPT run.

    Parameters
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
        present ``heading_var`` [rad^2], ``observability``, ``drift_estimation`` [-].
    status : str
        IPOPT's return status (``User_Requested_Stop`` for a screening run that
        reached its iteration cap).
    success : bool
        IPOPT reports success (including ``Solved_To_Acceptable_Level``).
    iterations : int
        IPOPT iterations of this run (-1 when the run raised an evaluation error).
    wall_s : float
        Wall time of this run [s].
    violation : float
        Largest constraint violation at the returned point [-] (scaled rows).
    origin : str
        Where the start came from (``:screen`` for a capped screening run).
    x0 : ndarray (2N,), optional
        Start of the run, clipped into the bounds: angles [rad], then dwells as
        fractions of the fine-alignment time [-].
    lam_g : ndarray (m,), optional
        IPOPT's multipliers of the constraint rows (None after an evaluation error)
        [objective units per constraint unit].
    lam_x : ndarray (2N,), optional
        IPOPT's multipliers of the variable bounds (None after an evaluation error)
        [objective units per unit of x].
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
        """JSON-ready statistics of this run.

        Returns
        -------
        dict
            ``axes``, ``angles_deg`` [deg], ``dwells_s`` [s], ``objective`` and
            ``terms`` (model values), ``ipopt_status``, ``success``, ``iterations``,
            ``wall_s`` [s], ``violation``, ``origin``; the start and the multipliers
            are left out.
        """
        return {"axes": list(self.axes), "angles_deg": (np.asarray(self.angles) / units.DEG).tolist(),
                "dwells_s": np.asarray(self.dwells).tolist(), "objective": float(self.objective),
                "terms": {k: float(v) for k, v in self.terms.items()}, "ipopt_status": self.status,
                "success": bool(self.success), "iterations": int(self.iterations), "wall_s": float(self.wall_s),
                "violation": float(self.violation), "origin": self.origin}


def family_bounds(problem, n):
    """Bounds of the decision vector of an ``n``-position programme of the problem's family.

    Parameters
    ----------
    problem : Problem
        Its family gives the angle range, the shortest dwell and a fixed first angle.
    n : int
        Number of positions.

    Returns
    -------
    lbx, ubx : ndarray (2N,)
        Lower and upper bounds: angles [rad], then dwells over the fine-alignment time [-]
        (a fixed first angle has equal bounds).
    """
    fam = problem.family
    t = problem.alignment.fine_time
    lo = np.concatenate([np.full(n, fam.angle_min), np.full(n, fam.min_dwell / t)])
    hi = np.concatenate([np.full(n, fam.angle_max), np.ones(n)])
    if fam.first_angle is not None:
        lo[0] = hi[0] = fam.first_angle
    return lo, hi


def decision_vector(angles, dwells, total):
    """``[angles, dwells / total]``: the decision vector of angles [rad] and dwells [s].

    Parameters
    ----------
    angles : array_like (N,)
        Index angles [rad].
    dwells : array_like (N,)
        Dwells [s].
    total : float
        Fine-alignment time [s].

    Returns
    -------
    ndarray (2N,)
        Angles [rad], then dwell fractions [-].
    """
    return np.concatenate([np.asarray(angles, dtype=float), np.asarray(dwells, dtype=float) / total])


def start_point(problem, angles, dwells):
    """The decision vector a run from a start begins at: :func:`decision_vector` clipped
    into :func:`family_bounds` (what :meth:`FamilyNLP.solve` starts from).

    Parameters
    ----------
    problem : Problem
        The problem of the programme.
    angles : array_like (N,)
        Index angles of the start [rad].
    dwells : array_like (N,)
        Dwells of the start [s].

    Returns
    -------
    ndarray (2N,)
        Angles [rad], then dwell fractions [-].
    """
    lo, hi = family_bounds(problem, len(angles))
    return np.clip(decision_vector(angles, dwells, problem.alignment.fine_time), lo, hi)


class _IterationCap(ca.Callback):
    """IPOPT iteration callback that halts a run after ``limit`` iterations, or once the
    iterate is within ``radius`` (per coordinate) of one of the ``known`` points."""

    def __init__(self, nx, ng):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.limit = None
        self.count = 0
        self.known = None
        self.radius = None
        self.joined = None
        self.construct("iteration_cap", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.count += 1
        if self.limit is not None and self.count > self.limit:
            return [1]
        if self.known is not None and len(self.known) and self.count > 1:
            x = np.array(arg[0]).ravel()
            near = np.all(np.abs(self.known - x) <= self.radius, axis=1)
            if near.any():
                self.joined = int(np.argmax(near))
                return [1]
        return [0]


class _SharedObjective(ca.Callback):
    """The objective ``f(x, p)`` of a limited-memory programme, for IPOPT.

    IPOPT asks for ``f`` at every trial point and, when it accepts the point, for the
    gradient there; the graph's gradient Function evaluates ``f`` on its way (its
    forward sweep), so computing both at a trial point saves the separate forward
    sweep of ``f`` whenever the point is accepted, and costs the reverse sweep in vain
    when it is not. The last trial point decides: after an accepted point the next
    trial is evaluated with its gradient, after a rejected one (IPOPT backtracking)
    ``f`` alone. The values are those of the graph's own Functions either way.

    Parameters
    ----------
    f : casadi.Function
        ``(x, p) -> f``.
    fg : casadi.Function
        ``(x, p) -> (f, gradient of f over x, gradient of f over p)``.
    """

    def __init__(self, f, fg):
        ca.Callback.__init__(self)
        self.f, self.fg = f, fg
        self.nx, self.npar = f.size1_in(0), f.size1_in(1)
        self.key, self.value, self.grad = None, None, None
        #: Whether the last trial point was asked for its gradient (accepted).
        self.accepted = True
        self._reverse = None
        self.construct("objective", {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nx if i == 0 else self.npar)

    def get_sparsity_out(self, i):
        return ca.Sparsity.scalar()

    @staticmethod
    def _key(x, p):
        # The exact bits of the point (a DM's nonzeros are fast to read; NumPy's
        # conversion of a DM costs ten times as much).
        return np.array(x.nonzeros() + p.nonzeros()).tobytes()

    def eval(self, arg):
        key = self._key(arg[0], arg[1])
        if key != self.key:
            if self.accepted:
                f, gx, gp = self.fg(arg[0], arg[1])
                self.grad = (gx, gp)
            else:
                f, self.grad = self.f(arg[0], arg[1]), None
            self.key, self.value, self.accepted = key, float(f), False
        return [self.value]

    def gradient(self, x, p):
        """Gradients ``(df/dx, df/dp)`` (DM), from the last trial point when it is there.

        Parameters
        ----------
        x : DM (nx,)
            Decision vector.
        p : DM (npar,)
            Parameters.

        Returns
        -------
        tuple of DM
            ``(df/dx (nx,), df/dp (npar,))``.
        """
        key = self._key(x, p)
        if key == self.key:
            self.accepted = True
            if self.grad is None:
                self.grad = tuple(self.fg(x, p)[1:])
            return self.grad
        return tuple(self.fg(x, p)[1:])

    def has_reverse(self, nadj):
        return nadj == 1

    def get_reverse(self, nadj, name, inames, onames, opts):
        # Kept on the object: CasADi holds no reference to a Python callback it is given.
        self._reverse = _SharedGradient(self, name)
        return self._reverse


class _SharedGradient(ca.Callback):
    """Reverse derivative ``(x, p, f, adj) -> (adj df/dx, adj df/dp)`` of a :class:`_SharedObjective`."""

    def __init__(self, objective, name):
        ca.Callback.__init__(self)
        self.objective = objective
        self.construct(name, {})

    def get_n_in(self):
        return 4

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        o = self.objective
        return ca.Sparsity.dense(o.nx) if i == 0 else ca.Sparsity.dense(o.npar) if i == 1 else ca.Sparsity.scalar()

    def get_sparsity_out(self, i):
        o = self.objective
        return ca.Sparsity.dense(o.nx if i == 0 else o.npar)

    def eval(self, arg):
        gx, gp = self.objective.gradient(arg[0], arg[1])
        adj = float(arg[3])
        return [gx, gp] if adj == 1.0 else [adj * gx, adj * gp]


def riccati_graph(x, ss, problem, model, xv):
    """The designer's Riccati recursion along a symbolic schedule, as an MX graph.

    The schedule's segments (SX in ``x``) become one SX Function evaluated at the MX
    variables ``xv``; the recursion then calls the model's shared per-step Functions.

    Parameters
    ----------
    x : SX (2N,)
        Symbols the schedule ``ss`` is built from.
    ss : SymbolicSchedule
        The symbolic schedule (:class:`schedopt.symbolic.SymbolicSchedule`) of ``x``.
    problem : Problem
        Whose attitude and filter the recursion models.
    model : RiccatiModel
        The model of ``problem``.
    xv : MX (2N,)
        The programme's variables.

    Returns
    -------
    p_fin : MX (n, n)
        Final scaled covariance (model coordinates).
    c_last : MX (3, 3)
        ``C_s^n`` of the last dwell.
    """
    p0, segs, c_last = sy.riccati_segments(ss, problem, model)
    flat = [p0, c_last]
    for seg in segs:
        flat += list(seg[1:5] if seg[0] == "substep" else seg[1:])
    vals = ca.Function("segments", [x], flat)(xv)
    i = 2
    segs_mx = []
    for seg in segs:
        k = 4 if seg[0] == "substep" else len(seg) - 1
        segs_mx.append((seg[0],) + tuple(vals[i:i + k]) + ((seg[5],) if seg[0] == "substep" else ()))
        i += k
    return sy.riccati_from_segments(model, vals[0], segs_mx), vals[1]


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
    heading_ref_var : float
        ``sigma_1^2`` [rad^2] normalising the heading term.
    drift_general_max : float or None
        Constraint on the generalised residual ``r_g`` [-] (used to break ties
        between drift-optimal schedules).
    proximal : float
        Weight of ``||x - anchor||^2`` added to the objective, the anchor being
        given to :meth:`solve` (0: none). With no objective term and a
        ``drift_general_max`` constraint, the programme projects the anchor onto the
        drift-optimal set [objective units per unit of x squared].
    cruise_substeps : int
        Riccati sub-steps of every cruise phase (:mod:`schedopt.symbolic`).
    model : RiccatiModel, optional
        Shared between the programmes of one design.
    observability_max : float or None
        Constraint on the quasi-static criterion [-] (used to break ties between
        observability-optimal schedules).
    tunable : bool
        The scale of the objective terms and the proximal weight are parameters,
        given per run to :meth:`solve` (default 1 and ``proximal``). With a scale
        of 1 and no proximal weight the programme's values are those of the plain
        programme, bit for bit (a product with 1 and a sum with 0 are exact).
    """

    def __init__(self, problem, axes, weights, drift_max=None, heading_max=None, heading_ref_var=1.0,
                 drift_general_max=None, proximal=0.0, cruise_substeps=sy.CRUISE_SUBSTEPS, model=None,
                 observability_max=None, tunable=False):
        t_build = time.perf_counter()
        self.problem = problem
        self.axes = tuple(axes)
        self.weights = {k: float(v) for k, v in weights.items() if v > 0}
        unknown = set(self.weights) - set(TERMS)
        if unknown:
            raise ValueError(f"unknown objective terms {sorted(unknown)}")
        if not self.weights and proximal <= 0:
            raise ValueError("the programme needs an objective term or a proximal term")
        self.heading_ref_var = float(heading_ref_var)
        n = len(self.axes)
        self.n = n
        fam = problem.family
        self.total = t = problem.alignment.fine_time
        self.needs_heading = "heading" in self.weights or heading_max is not None
        self.needs_riccati = self.needs_heading or "drift_estimation" in self.weights

        x = ca.SX.sym("x", 2 * n)
        angles = [x[i] for i in range(n)]
        dwells = [t * x[n + i] for i in range(n)]
        ss = sy.SymbolicSchedule(angles, dwells, self.axes, problem.mechanism,
                                 max_change=fam.angle_max - fam.angle_min, cruise_substeps=cruise_substeps)
        sx_terms = dict(sy.drift_objective_terms(ss, problem))
        if "observability" in self.weights or observability_max is not None:
            sx_terms["observability"] = sy.observability_criterion(sy.quasi_static_information(ss, problem))
        g_time = ss.total / t - 1.0
        names = list(sx_terms)

        if self.needs_riccati:
            self.model = model or sy.RiccatiModel(problem)
            base_fn = ca.Function("base", [x], [g_time] + [sx_terms[k] for k in names])
            xv = ca.MX.sym("x", 2 * n)
            p_fin, c_lastm = riccati_graph(x, ss, problem, self.model, xv)
            base = base_fn(xv)
            g_time_v = base[0]
            terms = dict(zip(names, base[1:]))
            if self.needs_heading:
                terms["heading_var"] = sy.attitude_variance(p_fin, self.model, problem.attitude.mat_nb)[2]
            if "drift_estimation" in self.weights:
                terms["drift_estimation"] = sy.drift_criterion(p_fin, self.model, c_lastm)
            sym = ca.MX
        else:
            self.model = model
            xv, g_time_v, terms, sym = x, g_time, dict(sx_terms), ca.SX
        self.symbolic = "mx" if sym is ca.MX else "sx"

        # A single heading, observability or drift-estimation term is minimised in
        # logarithmic form (scale-free: the heading variance ratio spans decades
        # between problems); inside a weighted sum every term is a ratio of order one.
        single = len(self.weights) == 1
        f = 0
        if "drift" in self.weights:
            f = f + self.weights["drift"] * terms["r2_general"]
        if "heading" in self.weights:
            ratio = terms["heading_var"] / self.heading_ref_var
            f = f + self.weights["heading"] * (ca.log(ratio) if single else ratio)
        for k in ("observability", "drift_estimation"):
            if k in self.weights:
                f = f + self.weights[k] * (terms[k] if single else ca.exp(terms[k]))
        # Parameters: the anchor of the proximal term, the heading limit and the
        # linear correction (and for a tunable programme the scale of the terms and
        # the proximal weight), so that none of them needs a rebuild.
        self.tunable = bool(tunable)
        par = sym.sym("p", 4 * n + 1 + (2 if self.tunable else 0))
        anchor, hlim, lin = par[:2 * n], par[2 * n], par[2 * n + 1:4 * n + 1]
        self.heading_limit = heading_max
        self.proximal = float(proximal)
        if self.tunable:
            f = par[4 * n + 1] * f + par[4 * n + 2] * ca.sumsqr(xv - anchor)
        elif self.proximal > 0:
            f = f + self.proximal * ca.sumsqr(xv - anchor)
        f = f + ca.dot(lin, xv)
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
        if observability_max is not None:
            g.append(terms["observability"] - observability_max)
            lbg.append(-np.inf)
            ubg.append(0.0)
            self.constraint_names.append("observability_max")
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
        self._time_jac = None

        sv = problem.solver
        self._cap = _IterationCap(2 * n, gg.shape[0])
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(sv.max_iter), "ipopt.tol": float(sv.tol),
                "ipopt.acceptable_tol": max(1e-8, float(sv.tol)), "ipopt.acceptable_iter": 10,
                # A fixed first angle removed as a parameter (IPOPT's default) costs
                # about twice the gradient evaluations; relaxing its bound does not.
                "ipopt.fixed_variable_treatment": "relax_bounds",
                "iteration_callback": self._cap}
        if self.symbolic == "mx":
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
        f_solver = f
        if self.symbolic == "mx":
            grad = ca.gradient(f, ca.vertcat(xv, par))
            fg = ca.Function("objective_gradient", [xv, par], [f, grad[:2 * n], grad[2 * n:]])
            self._objective = _SharedObjective(ca.Function("objective", [xv, par], [f]), fg)
            f_solver = self._objective(xv, par)
        self.solver = ca.nlpsol("schedule", "ipopt", {"x": xv, "f": f_solver, "g": gg, "p": par}, opts)
        self.build_s = time.perf_counter() - t_build

        self.lbx, self.ubx = family_bounds(problem, n)

    # -- evaluation ------------------------------------------------------------------
    def _params(self, x, anchor, lin, scale=None, proximal=None):
        a = x if anchor is None else np.asarray(anchor, dtype=float)
        c = np.zeros(2 * self.n) if lin is None else np.asarray(lin, dtype=float)
        head = [a, [1.0 if self.heading_limit is None else self.heading_limit], c]
        if self.tunable:
            head.append([1.0 if scale is None else float(scale), self.proximal if proximal is None else float(proximal)])
        elif scale is not None or proximal is not None:
            raise ValueError("scale and proximal are parameters of a tunable programme only (tunable=True)")
        return np.concatenate(head)

    def evaluate(self, x, anchor=None, lin=None, scale=None, proximal=None):
        """Model objective, constraint rows and terms at ``x`` (2N,).

        Parameters
        ----------
        x : array_like (2N,)
            Decision vector: angles [rad], then dwells over the fine-alignment time [-].
        anchor : array_like (2N,), optional
            Point of the proximal term (default ``x``: the term vanishes)
            [rad for the angles, - for the dwell fractions].
        lin : array_like (2N,), optional
            Linear term ``c`` of the objective (default 0) [objective units per unit of x].
        scale : float, optional
            Scale of the objective terms (tunable programmes; default 1) [-].
        proximal : float, optional
            Proximal weight (tunable programmes; default the programme's ``proximal``)
            [objective units per unit of x squared].

        Returns
        -------
        f : float
            Model objective, proximal and linear terms included [-].
        g : ndarray (m,)
            Constraint rows in the order of :attr:`constraint_names` (``time`` first) [-].
        terms : dict of str to float
            Model terms: ``r2``, ``r2_general`` [-], and where built ``observability``,
            ``heading_var`` [rad^2], ``drift_estimation`` [-].
        """
        x = np.asarray(x, dtype=float)
        out = self.evaluate_fn(x, self._params(x, anchor, lin, scale, proximal))
        f = float(out[0])
        g = np.array(out[1]).ravel()
        terms = {k: float(v) for k, v in zip(self.term_keys, out[2:])}
        return f, g, terms

    def violation(self, g, x=None):
        """Largest violation of the constraint rows ``g`` (and of the bounds at ``x``).

        Parameters
        ----------
        g : ndarray (m,)
            Constraint rows (:meth:`evaluate`) [-].
        x : ndarray (2N,), optional
            Decision vector whose bound violation counts too (None: rows only)
            [rad for the angles, - for the dwell fractions].

        Returns
        -------
        float
            Largest violation [-] (angles in [rad], dwells as fractions of the time); 0
            when everything is met.
        """
        v = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        out = float(v.max()) if v.size else 0.0
        if x is not None:
            xb = np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0)
            out = max(out, float(xb.max()))
        return out

    def time_gradient(self, x):
        """Gradient (2N,) of the time row ``total / T - 1`` at ``x``.

        Parameters
        ----------
        x : array_like (2N,)
            Decision vector: angles [rad], then dwells over the fine-alignment time [-].

        Returns
        -------
        ndarray (2N,)
            Derivatives of the row with respect to the angles [1/rad] and to the
            dwell fractions [-].
        """
        if self._time_jac is None:
            self._time_jac = ca.Function("time_gradient", [self._xv], [ca.gradient(self._g[0], self._xv)])
        return np.array(self._time_jac(np.asarray(x, dtype=float))).ravel()

    def x_of(self, angles, dwells):
        """Decision vector of the programme for angles [rad] and dwells [s].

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

    # -- solving ---------------------------------------------------------------------
    def join_radius(self, angle=JOIN_ANGLE, dwell=JOIN_DWELL):
        """Per-coordinate radius (2N,) within which an iterate joins a known solution.

        Parameters
        ----------
        angle : float
            Radius on the angles [rad].
        dwell : float
            Radius on the dwells [s].

        Returns
        -------
        ndarray (2N,)
            ``angle`` for every angle, then ``dwell / T`` for every dwell fraction
            [rad for the angles, - for the dwell fractions].
        """
        return np.concatenate([np.full(self.n, angle), np.full(self.n, dwell / self.total)])

    def solve(self, x0, origin="", anchor=None, max_iter=None, lin=None, known=None, scale=None, proximal=None):
        """Run IPOPT from ``x0`` (clipped into the bounds) -> :class:`LocalSolution`.

        ``anchor`` (2N,) is the point of the proximal term (default ``x0``);
        ``max_iter`` caps the iterations of this run (a screening run); ``lin`` (2N,)
        is the linear term of the objective (default 0); ``known`` (K, 2N) are
        solutions found already: the run stops when its iterate comes within
        :meth:`join_radius` of one of them (status ``User_Requested_Stop``, ``joined``
        in :attr:`LocalSolution.origin`).

        Parameters
        ----------
        x0 : array_like (2N,)
            Start: angles [rad], then dwells over the fine-alignment time [-].
        origin : str
            Label of the start, kept in :attr:`LocalSolution.origin` (``:joined`` or
            ``:capped`` appended where the run stopped that way).
        anchor : array_like (2N,), optional
            Point of the proximal term (default ``x0``) [rad for the angles, - for the dwell fractions].
        max_iter : int, optional
            Iteration cap of this run (default: the programme's own IPOPT cap).
        lin : array_like (2N,), optional
            Linear term of the objective (default 0) [objective units per unit of x].
        known : array_like (K, 2N), optional
            Decision vectors of solutions already found (default: none)
            [rad for the angles, - for the dwell fractions].
        scale : float, optional
            Scale of the objective terms of this run (tunable programmes; default 1) [-].
        proximal : float, optional
            Proximal weight of this run (tunable programmes; default the programme's
            ``proximal``) [objective units per unit of x squared].

        Returns
        -------
        LocalSolution
            The run; an evaluation error gives status ``error: ...`` at ``x0``.
        """
        x0 = np.clip(np.asarray(x0, dtype=float), self.lbx, self.ubx)
        anchor = x0 if anchor is None else np.asarray(anchor, dtype=float)
        self._cap.limit, self._cap.count, self._cap.joined = max_iter, 0, None
        self._cap.known = None if known is None or not len(known) else np.asarray(known, dtype=float)
        self._cap.radius = self.join_radius()
        t0 = time.perf_counter()
        try:
            res = self.solver(x0=x0, p=self._params(x0, anchor, lin, scale, proximal), lbx=self.lbx, ubx=self.ubx,
                              lbg=self.lbg, ubg=self.ubg)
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
        f, g, terms = self.evaluate(x, anchor, lin, scale, proximal)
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

        Parameters
        ----------
        sol : LocalSolution
            A solution of this programme (its ``lam_g`` is used).
        rtol : float
            An eigenvalue of the reduced Hessian is flat when its magnitude is at most
            ``rtol`` times the largest [-].

        Returns
        -------
        int
            Number of flat directions.

        Raises
        ------
        ValueError
            On a limited-memory (MX) programme, which has no exact Hessian.
        """
        if self.symbolic != "sx":
            raise ValueError("flat_directions needs the exact-Hessian (SX) programme")
        if self._hessian_fn is None:
            # IPOPT's own Hessian of the Lagrangian (upper triangle), built with the
            # solver: differentiating the Lagrangian twice again costs as much as the
            # whole programme's construction.
            hess = self.solver.get_function("nlp_hess_l")
            lam = ca.SX.sym("lam", self._g.shape[0])
            h = hess(self._xv, self._par, 1.0, lam)
            if hess.sparsity_out(0).is_triu():
                h = ca.triu2symm(h)
            self._hessian_fn = ca.Function("lagrangian_hessian", [self._xv, self._par, lam],
                                           [h, ca.jacobian(self._g, self._xv)])
        x = np.concatenate([sol.angles, sol.dwells / self.total])
        h, jg = self._hessian_fn(x, self._params(x, None, None), sol.lam_g)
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
