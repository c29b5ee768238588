"""Convex sub-problems of the schedule design, solved to global optimality with cvxpy.

For a fixed set of candidate IMU orientations, the generalised drift vector
(:func:`schedopt.equivalent.generalised_drift_rate`) and the quasi-static
information (:mod:`schedopt.quasistatic`) are *affine* in the time spent at each
orientation. Two convex problems follow:

* **Drift allocation** (SOCP): ``min ||sum_j lambda_j v_j + v_0||`` over ``lambda >=
  0`` with a fixed sum, ``v_j`` the drift rate at orientation ``j`` and ``v_0`` the
  rotations' part; it minimises the generalised residual ``r_g``.
* **D_s-optimal allocation** (SDP with a log-det cone): ``max log det S`` subject
  to ``[[I_ss - S, I_sr], [I_rs, I_rr]] >= 0`` with ``I = I_0 + sum_j lambda_j I_j``,
  i.e. the Schur complement of the states of interest, the inverse of their
  posterior covariance in the quasi-static model.

Two uses: on a *grid* of orientations (every gimbal angle on
``solver.grid_step``, rotations treated as free) the optimum is a relaxation of the
N-position design whose support gives starting points for IPOPT; for the *fixed
angles* of a schedule (rotations included as a constant term) it is the globally
optimal dwell allocation for those angles, which checks IPOPT's dwells.

The problems are written with cvxpy parameters (disciplined parametrised
programmes): each structure (grid size, states of interest) is compiled once per
process and re-solved with new numbers, since compilation, not the solve, is most
of the cost of such small cones.
"""

import warnings

import cvxpy as cp
import numpy as np

from .. import equivalent as eq
from .. import quasistatic as qs
from ..schedule import mat_bs_from_gimbal

_AXIS_INDEX = {"z": 0, "x": 1, "y": 2}


_COMPILED = {}


def _compiled(key, build):
    """The parametrised problem of a structure, built by ``build()`` on first use."""
    if key not in _COMPILED:
        _COMPILED[key] = build()
    return _COMPILED[key]


def _solve(prob):
    """Solve with Clarabel, falling back to SCS; returns the solver name used.

    An inaccurate solve is accepted with its status ``optimal_inaccurate`` (reported
    by the callers) rather than a warning.
    """
    for name in ("CLARABEL", "SCS"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                # warm_start=False: cvxpy would warm-start the cached problem's solver from the
                # last solve, and where the optimum is not unique (dwell allocations of one
                # residual) the answer would then depend on what was solved before
                prob.solve(solver=name, warm_start=False)
        except (cp.error.SolverError, ValueError):
            continue
        if prob.status in ("optimal", "optimal_inaccurate"):
            return name
    return None


def orientation_grid(axis, step, initial_gimbal=(0.0, 0.0, 0.0)):
    """Orientations of one gimbal on ``[0, 2 pi)`` with spacing ``<= step`` [rad].

    Parameters
    ----------
    axis : {"z", "x", "y"}
        The gimbal that turns.
    step : float
        Largest grid spacing [rad]; at least three orientations are returned.
    initial_gimbal : sequence of float (3,)
        Angles ``(a_z, a_x, a_y)`` of the gimbals [rad]; the entry of ``axis`` is
        replaced by the grid.

    Returns
    -------
    angles : ndarray (J,)
        Gimbal angles [rad].
    mats : ndarray (J, 3, 3)
        ``C_s^b`` with the other gimbals at ``initial_gimbal`` [-].
    """
    j = max(3, int(np.ceil(2 * np.pi / step - 1e-9)))
    angles = 2 * np.pi * np.arange(j) / j
    g = np.broadcast_to(np.asarray(initial_gimbal, dtype=float), (j, 3)).copy()
    g[:, _AXIS_INDEX[axis]] = angles
    return angles, mat_bs_from_gimbal(g)


def drift_rates(problem, mats_bs):
    """Generalised drift rate (R, J) at every candidate ``C_s^b`` (J, 3, 3) [-].

    Parameters
    ----------
    problem : Problem
        The problem; its attitude ``C_b^n`` turns ``C_s^b`` into ``C_s^n``.
    mats_bs : ndarray (J, 3, 3)
        Candidate IMU orientations ``C_s^b`` [-].

    Returns
    -------
    ndarray (R, J)
        Column ``j``: :func:`schedopt.equivalent.generalised_drift_rate` at orientation
        ``j`` [-] (its time integral is in [s]).
    """
    return eq.generalised_drift_rate(problem, problem.attitude.mat_nb @ mats_bs).T


def drift_allocation(problem, mats_bs, budget, offset=None, lower=None):
    """Time allocation over orientations minimising the generalised drift residual.

    Parameters
    ----------
    problem : Problem
        The problem (attitude, IMU, fine-alignment time).
    mats_bs : ndarray (J, 3, 3)
        Candidate ``C_s^b`` [-].
    budget : float
        Total time to allocate [s].
    offset : ndarray (R,), optional
        Constant term (the rotations' part, :func:`schedopt.equivalent.generalised_drift_vector`) [s].
    lower : ndarray (J,), optional
        Lower bounds of the allocations [s] (default 0).

    Returns
    -------
    dict
        ``status`` (cvxpy), ``solver``, ``value`` (``r_g`` at the optimum, normalised by
        the fine-alignment time as ``r``) [-], ``weights`` (J,) [s].
    """
    t = problem.alignment.fine_time
    a_ = drift_rates(problem, mats_bs)
    r, j = a_.shape
    off = np.zeros(r) if offset is None else np.asarray(offset, dtype=float)
    lo = np.zeros(j) if lower is None else np.asarray(lower, dtype=float)

    def build():
        lam = cp.Variable(j)
        par = {"a": cp.Parameter((r, j)), "off": cp.Parameter(r), "lo": cp.Parameter(j), "budget": cp.Parameter()}
        prob = cp.Problem(cp.Minimize(cp.norm(par["a"] @ lam + par["off"], 2)),
                          [lam >= par["lo"], cp.sum(lam) == par["budget"]])
        return prob, par, lam

    prob, par, lam = _compiled(("drift", r, j), build)
    # Scaled to order one: the solver's tolerances are absolute.
    scale = 1.0 / max(budget, 1e-300)
    par["a"].value, par["off"].value = a_, off * scale
    par["lo"].value, par["budget"].value = lo * scale, 1.0
    name = _solve(prob)
    if name is None:
        return {"status": prob.status, "solver": None, "value": None, "weights": None}
    w = np.maximum(np.asarray(lam.value, dtype=float), 0.0) * budget
    val = float(np.linalg.norm(a_ @ w + off)) / (t * np.sqrt(2.0))
    return {"status": prob.status, "solver": name, "value": val, "weights": w}


def information_matrices(problem, mats_bs):
    """Scaled quasi-static information rates (J, 9, 9) [1/s] at ``C_s^b`` (J, 3, 3).

    Parameters
    ----------
    problem : Problem
        The problem; its attitude ``C_b^n`` turns ``C_s^b`` into ``C_s^n``.
    mats_bs : ndarray (J, 3, 3)
        Candidate IMU orientations ``C_s^b`` [-].

    Returns
    -------
    ndarray (J, 9, 9)
        :func:`schedopt.quasistatic.information_rate` at every orientation [1/s],
        states ``[phi, eps, nabla]`` scaled by their prior 1-sigma.
    """
    return qs.information_rate(problem, problem.attitude.mat_nb @ mats_bs)


def d_optimal_allocation(problem, mats_bs, budget, offset=None, lower=None, states=qs.ATTITUDE):
    """Time allocation maximising the quasi-static information of the states of interest.

    Parameters
    ----------
    problem : Problem
        The problem (site, attitude, IMU noise, priors).
    mats_bs : ndarray (J, 3, 3)
        Candidate ``C_s^b`` [-].
    budget : float
        Total time [s].
    offset : ndarray (9, 9), optional
        Information outside the allocation (rotations); the prior (identity) is
        always added [1/prior-sigma^2 of the drift states].
    lower : ndarray (J,), optional
        Lower bounds [s].
    states : sequence of int
        States of interest.

    Returns
    -------
    dict
        ``status``, ``solver``, ``value`` (the criterion of
        :func:`schedopt.quasistatic.criterion`, lower is better) [-],
        ``weights`` (J,) [s].
    """
    rates = information_matrices(problem, mats_bs)
    j = len(mats_bs)
    lo = np.zeros(j) if lower is None else np.asarray(lower, dtype=float)
    base = np.eye(9) + (0.0 if offset is None else offset)
    d = _balance(base + budget / j * rates.sum(0))

    def build():
        lam = cp.Variable(j)
        par = {"a": cp.Parameter((81, j)), "b": cp.Parameter(81), "lo": cp.Parameter(j), "budget": cp.Parameter()}
        # sum_j lam_j I_j as one affine matrix expression (9 x 9), balanced by D.
        info = cp.reshape(par["b"] + par["a"] @ lam, (9, 9), order="C")
        cons = [lam >= par["lo"], cp.sum(lam) == par["budget"]]
        return cp.Problem(cp.Maximize(_schur_logdet(info, states, cons)), cons), par, lam

    prob, par, lam = _compiled(("d_optimal", j, tuple(states)), build)
    par["a"].value = (rates * np.outer(d, d)).reshape(j, 81).T
    par["b"].value = (base * np.outer(d, d)).ravel()
    par["lo"].value, par["budget"].value = lo, budget
    name = _solve(prob)
    if name is None:
        return {"status": prob.status, "solver": None, "value": None, "weights": None}
    w = np.maximum(np.asarray(lam.value, dtype=float), 0.0)
    full = base + np.einsum("j,jab->ab", w, rates)
    return {"status": prob.status, "solver": name, "value": qs.criterion(full, states), "weights": w}


def _balance(info):
    """Diagonal scaling ``D`` making ``D I D`` unit-diagonal: the information spans many
    decades (velocity-aided tilt versus gyrocompass heading), which interior-point
    solvers handle badly. A diagonal congruence changes ``log det`` of the Schur
    complement by a constant only, so the optimum is unchanged."""
    return 1.0 / np.sqrt(np.maximum(np.diag(info), 1e-300))


def _schur_logdet(info, states, cons):
    """``log det S`` with ``S`` bounded by the Schur complement of the states of
    interest (constraint appended to ``cons``); concave in ``info``."""
    s_idx = list(states)
    r_idx = [i for i in range(info.shape[0]) if i not in s_idx]
    perm = s_idx + r_idx
    info_p = info[perm, :][:, perm]
    ns = len(s_idx)
    s = cp.Variable((ns, ns), symmetric=True)
    lmi = cp.bmat([[info_p[:ns, :ns] - s, info_p[:ns, ns:]], [info_p[ns:, :ns], info_p[ns:, ns:]]])
    cons.append(0.5 * (lmi + lmi.T) >> 0)
    return cp.log_det(s)


def schedule_mats(schedule):
    """``C_s^b`` of every position of a schedule (N, 3, 3).

    Parameters
    ----------
    schedule : Schedule
        The schedule; its gimbal angles (N, 3) [rad] set the orientations.

    Returns
    -------
    ndarray (N, 3, 3)
        ``C_s^b`` during the dwell of every position [-].
    """
    return mat_bs_from_gimbal(schedule.gimbal_angles)


def dwell_check(problem, schedule, kind):
    """Globally optimal dwells for the angles of ``schedule`` (its rotations kept).

    Parameters
    ----------
    problem : Problem
        The problem (its family's least dwell and fine-alignment time).
    schedule : Schedule
        The schedule whose angles and rotations are kept.
    kind : str
        ``"drift"`` (generalised drift residual) or ``"observability"``.

    Returns
    -------
    dict
        ``status``, ``solver``, ``value`` (optimum over the dwells), ``schedule_value``
        (the same measure at the schedule's own dwells), ``dwells_s`` (optimal).
    """
    fam = problem.family
    mats = schedule_mats(schedule)
    budget = problem.alignment.fine_time - schedule.rotation_time
    lower = np.full(len(mats), fam.min_dwell)
    if budget < lower.sum():
        return {"status": "infeasible", "solver": None, "value": None, "schedule_value": None, "dwells_s": None}
    if kind == "drift":
        off = eq.generalised_drift_vector(problem, schedule, rotations_only=True)
        res = drift_allocation(problem, mats, budget, offset=off, lower=lower)
        own = eq.generalised_drift_residual(problem, schedule)
    else:
        off = qs.information(problem, schedule, rotations_only=True)
        res = d_optimal_allocation(problem, mats, budget, offset=off, lower=lower)
        own = qs.criterion(qs.information(problem, schedule))
    return {"status": res["status"], "solver": res["solver"], "value": res["value"], "schedule_value": own,
            "dwells_s": None if res["weights"] is None else res["weights"].tolist()}


def observability_bound(problem, axis, states=qs.ATTITUDE):
    """Lower bound of the quasi-static criterion over *every* schedule turning one gimbal.

    With only gimbal ``axis`` turning (the others at zero), the information rate is a
    trigonometric polynomial of degree two in the gimbal angle (its entries are
    products of two entries of ``C_s^n``), so a schedule enters the information only
    through the first two moments ``m_k = (1/T) int exp(i k alpha(t)) dt`` of its
    angle history, rotations included. Such moments exist exactly when the Toeplitz
    matrix ``[[1, m1, m2], [m1*, 1, m1], [m2*, m1*, 1]]`` is positive semidefinite
    (Caratheodory-Toeplitz), so minimising the criterion over that convex set bounds
    it from below for every number of positions, every angle and every rotation
    profile.

    Parameters
    ----------
    problem : Problem
        The problem (site, attitude, IMU noise, priors, fine-alignment time).
    axis : {"z", "x", "y"}
        The gimbal that turns.
    states : sequence of int
        States of interest, indices into the quasi-static states ``[phi (3), eps (3),
        nabla (3)]`` (default: the misalignment angles).

    Returns
    -------
    dict
        ``status`` (cvxpy), ``solver`` (name, None when no solver succeeded), ``value``
        (the bound; lower is better) [-], ``moments`` (``[[Re m1, Im m1], [Re m2, Im
        m2]]`` at the optimum) [-]; ``value`` and ``moments`` are None when no solver
        succeeded.
    """
    t = problem.alignment.fine_time
    nodes = 2 * np.pi * np.arange(5) / 5
    g = np.zeros((5, 3))
    g[:, _AXIS_INDEX[axis]] = nodes
    rates = information_matrices(problem, mat_bs_from_gimbal(g))  # (5, 9, 9)
    basis = np.stack([np.ones(5), np.cos(nodes), np.sin(nodes), np.cos(2 * nodes), np.sin(2 * nodes)], 1)
    coef = np.linalg.solve(basis, rates.reshape(5, 81)).reshape(5, 9, 9)
    d = _balance(np.eye(9) + t * coef[0])
    cf = coef * np.outer(d, d)

    def build():
        x = cp.Variable(4)  # Re m1, Im m1, Re m2, Im m2
        re = cp.bmat([[1, x[0], x[2]], [x[0], 1, x[0]], [x[2], x[0], 1]])
        im = cp.bmat([[0, x[1], x[3]], [-x[1], 0, x[1]], [-x[3], -x[1], 0]])
        # A Hermitian matrix Re + i Im is PSD iff [[Re, -Im], [Im, Re]] is.
        herm = cp.bmat([[re, -im], [im, re]])
        cons = [0.5 * (herm + herm.T) >> 0]
        par = {"c0": cp.Parameter(81), "cx": cp.Parameter((81, 4))}
        info = cp.reshape(par["c0"] + par["cx"] @ x, (9, 9), order="C")
        return cp.Problem(cp.Maximize(_schur_logdet(info, states, cons)), cons), par, x

    prob, par, x = _compiled(("moments", tuple(states)), build)
    par["c0"].value = (np.diag(d * d) + t * cf[0]).ravel()
    par["cx"].value = t * cf[1:].reshape(4, 81).T
    name = _solve(prob)
    if name is None:
        return {"status": prob.status, "solver": None, "value": None, "moments": None}
    mv1, mv2 = complex(x.value[0], x.value[1]), complex(x.value[2], x.value[3])
    full = np.eye(9) + t * (coef[0] + coef[1] * mv1.real + coef[2] * mv1.imag + coef[3] * mv2.real
                            + coef[4] * mv2.imag)
    return {"status": prob.status, "solver": name, "value": qs.criterion(full, states),
            "moments": [[mv1.real, mv1.imag], [mv2.real, mv2.imag]]}
