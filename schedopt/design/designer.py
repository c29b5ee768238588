"""Global search for the best schedule of a problem: multi-start IPOPT, convex starts and checks."""

import itertools
import time
from collections import Counter

import numpy as np

from .. import covariance
from .. import equivalent as eq
from .. import metrics as metrics_mod
from .. import symbolic as sy
from .. import units
from ..schedule import Schedule, mat_bs_from_gimbal
from ..spec import Objective, SpecError
from . import convex
from .nlp import SCREEN_ITER, FamilyNLP
from .result import DesignResult

#: Largest constraint violation of an accepted local solution [-] (scaled rows).
FEASIBILITY_TOL = 1e-6
#: A drift residual within this of its lower bound is certified optimal [-].
CERTIFICATE_ATOL = 1e-7
#: A quasi-static criterion within this (relative) of its lower bound is certified optimal [-].
OBSERVABILITY_CERTIFICATE_TOL = 1e-6
#: Reduced-Hessian eigenvalues below this fraction of the largest count as flat.
FLAT_RTOL = 1e-6
#: Budget of analysis-core evaluations of the final pattern search.
POLISH_EVALUATIONS = 60
#: Local solutions (distinct) re-evaluated with the analysis core before polishing.
POLISH_CANDIDATES = 3
#: Screened starts refined to convergence per axis sequence (limited-memory programmes).
SCREEN_KEEP = 3
#: Largest constraint violation of a screened point worth refining [-].
SCREEN_VIOLATION = 1e-2
#: Relative slack of the drift constraint of the tie-breaking heading programme.
TIE_BREAK_SLACK = 1e-3
#: Weight of the proximal term (relative to r*^2) that returns the tie-break to the optimal set.
TIE_BREAK_PROXIMAL = 1e-6
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_INFEASIBLE = ("Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation")


# -- problem set-up -------------------------------------------------------------------
def prepare(problem, positions=None, objective=None, ideal_rotations=False, starts=None, seed=None):
    """The problem with the call's overrides applied (validated again).

    Parameters
    ----------
    problem : Problem
    positions : int, optional
        Number of positions N.
    objective : str or Objective, optional
        Objective kind (``drift``, ``observability``, ``heading``, ``weighted``) or a
        full :class:`schedopt.spec.Objective`.
    ideal_rotations : bool
        Instantaneous rotations.
    starts, seed : int, optional
        Seeded IPOPT starts and their seed.
    """
    fam = problem.family if positions is None else problem.family.replace(positions=positions)
    obj = problem.objective
    if isinstance(objective, Objective):
        obj = objective
    elif objective is not None:
        obj = obj.replace(kind=str(objective))
    mech = problem.mechanism.replace(ideal=True) if ideal_rotations else problem.mechanism
    sv = problem.solver
    if starts is not None:
        sv = sv.replace(starts=starts)
    if seed is not None:
        sv = sv.replace(seed=seed)
    return problem.replace(family=fam, objective=obj, mechanism=mech, solver=sv)


def objective_weights(obj):
    """``{term: weight}`` of an :class:`Objective` (a single term unless ``weighted``)."""
    if obj.kind != "weighted":
        return {obj.kind: 1.0}
    w = {k: float(v) for k, v in obj.weights if v > 0}
    if not w:
        raise SpecError("objective.weights", "the weighted objective needs at least one weight > 0")
    return w


def axis_sequences(family, n=None):
    """Every axis sequence of the family: position 1 on the first axis, the others free.

    Parameters
    ----------
    family : Family
    n : int, optional
        Positions (default ``family.positions``).

    Returns
    -------
    list of tuple of str
        ``len(axes)^(N-1)`` sequences (one for a single axis).
    """
    n = family.positions if n is None else n
    axes = family.axes
    if len(axes) == 1:
        return [(axes[0],) * n]
    return [(axes[0],) + rest for rest in itertools.product(axes, repeat=n - 1)]


def _check_sequences(problem, seqs):
    n = problem.family.positions
    out = []
    for s in seqs:
        s = tuple(s)
        if len(s) != n:
            raise SpecError("axes_sequences", f"sequence {list(s)} has {len(s)} axes for {n} positions")
        for a in s:
            if a not in problem.mechanism.axes:
                raise SpecError("axes_sequences", f"axis {a!r} is not on the mechanism "
                                                  f"(allowed: {list(problem.mechanism.axes)})")
        out.append(s)
    if not out:
        raise SpecError("axes_sequences", "give at least one sequence")
    return out


# -- schedules ------------------------------------------------------------------------
def exact_schedule(problem, axes, angles, dwells):
    """Schedule with exact rotations whose total equals the fine-alignment time.

    The smooth rotation model differs from the exact durations by the smoothing of
    vanishing turns (:mod:`schedopt.symbolic`); the difference goes to the longest
    dwell. Returns ``(schedule, adjustment [s])``.
    """
    fam = problem.family
    a = np.clip(np.asarray(angles, dtype=float), fam.angle_min, fam.angle_max)
    if fam.first_angle is not None:
        a[0] = fam.first_angle
    # IPOPT may leave a bound violated by its relaxation (1e-8 relative).
    d = np.maximum(np.asarray(dwells, dtype=float), fam.min_dwell)
    s = Schedule.from_angles(a, d, problem.mechanism, axes)
    diff = problem.alignment.fine_time - s.total
    if diff != 0.0:
        k = int(np.argmax(d))
        d[k] += diff
        s = Schedule.from_angles(a, d, problem.mechanism, axes)
    return s, float(diff)


def _fit(problem, axes, angles, fractions):
    """Dwells ``min_dwell + share of the rest`` for these angles, or None if they do not fit."""
    fam = problem.family
    t = problem.alignment.fine_time
    rot = Schedule.from_angles(angles, np.zeros(len(angles)), problem.mechanism, axes).rotation_time
    free = t - rot - len(angles) * fam.min_dwell
    if free < 0:
        return None
    w = np.asarray(fractions, dtype=float)
    w = w / w.sum() if w.sum() > 0 else np.full(len(angles), 1.0 / len(angles))
    return fam.min_dwell + free * w


def _start(problem, axes, angles, fractions):
    """``(angles, dwells)`` of a start; offsets from the first angle shrink until the rotations fit."""
    fam = problem.family
    a = np.clip(np.asarray(angles, dtype=float), fam.angle_min, fam.angle_max)
    base = a[0]
    for _ in range(40):
        d = _fit(problem, axes, a, fractions)
        if d is not None:
            return a, d
        a = base + 0.5 * (a - base)
    return a, np.full(len(a), problem.alignment.fine_time / len(a))


def _into_bounds(problem, a):
    fam = problem.family
    a = np.array(a, dtype=float)
    for i in range(len(a)):
        while a[i] > fam.angle_max + 1e-12 and a[i] - 2 * np.pi >= fam.angle_min - 1e-12:
            a[i] -= 2 * np.pi
        while a[i] < fam.angle_min - 1e-12 and a[i] + 2 * np.pi <= fam.angle_max + 1e-12:
            a[i] += 2 * np.pi
    return np.clip(a, fam.angle_min, fam.angle_max)


def _first_angle(problem):
    fam = problem.family
    return fam.first_angle if fam.first_angle is not None else float(np.clip(0.0, fam.angle_min, fam.angle_max))


def structured_starts(problem, axes):
    """Deterministic starts: equal spacing (both senses) and back-and-forth half turns.

    Parameters
    ----------
    problem : Problem
    axes : tuple of str
        Axis sequence.

    Returns
    -------
    list of ``(angles [rad] (N,), dwells [s] (N,), origin)``, dwells fitted to the time budget.
    """
    n = len(axes)
    a0 = _first_angle(problem)
    out = []
    if n == 1:
        return [(np.array([a0]), np.array([problem.alignment.fine_time]), "single")]
    if len(set(axes)) == 1:
        k = np.arange(n)
        for sense in (1.0, -1.0):
            out.append((a0 + sense * 2 * np.pi * k / n, np.ones(n), f"equal_spacing_{'ccw' if sense > 0 else 'cw'}"))
        out.append((a0 + np.pi * (k % 2), np.ones(n), "back_and_forth"))
    else:
        a = np.empty(n)
        turns = {}
        for i, ax in enumerate(axes):
            turns[ax] = turns.get(ax, -1) + 1
            a[i] = a0 if i == 0 else (np.pi * (turns[ax] % 2) if ax == axes[0] else np.pi / 2 * (1 + (turns[ax] % 2)))
        out.append((a, np.ones(n), "half_turns"))
    res = []
    for ang, fr, name in out:
        ang, dw = _start(problem, axes, _into_bounds(problem, ang), fr)
        res.append((ang, dw, name))
    return res


def random_starts(problem, axes, count, rng):
    """``count`` seeded starts: uniform angles in the bounds, Dirichlet dwell shares.

    Parameters
    ----------
    problem : Problem
    axes : tuple of str
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    list of ``(angles [rad], dwells [s], "random")``; angle offsets from the first
    position are halved until the exact rotations fit the time budget.
    """
    fam = problem.family
    n = len(axes)
    out = []
    for _ in range(count):
        a = rng.uniform(fam.angle_min, fam.angle_max, n)
        a[0] = _first_angle(problem) if fam.first_angle is not None else a[0]
        fr = rng.dirichlet(np.full(n, 2.0))
        ang, dw = _start(problem, axes, a, fr)
        out.append((ang, dw, "random"))
    return out


def convex_starts(problem, axes, weights):
    """Starts from the convex allocation on the angle grid (single-axis sequences).

    The allocation (:func:`schedopt.design.convex.drift_allocation` for a drift
    term, :func:`schedopt.design.convex.d_optimal_allocation` for a heading or
    observability term) runs on ``solver.grid_step``; the first position and the
    ``N - 1`` largest other weights become a start, visited counter-clockwise and
    clockwise.

    Parameters
    ----------
    problem : Problem
    axes : tuple of str
    weights : dict
        Objective terms.

    Returns
    -------
    starts : list of (angles, dwells, origin)
    report : list of dict
        The allocations solved (kind, status, value, support).
    """
    n = len(axes)
    if len(set(axes)) != 1 or n < 2:
        return [], []
    fam = problem.family
    a0 = _first_angle(problem)
    grid, _ = convex.orientation_grid(axes[0], problem.solver.grid_step)
    grid = grid + a0
    g = np.zeros(3)
    g[{"z": 0, "x": 1, "y": 2}[axes[0]]] = 1.0
    mats = mat_bs_from_gimbal(np.outer(grid, g))
    lower = np.zeros(len(grid))
    lower[0] = fam.min_dwell
    t = problem.alignment.fine_time
    kinds = []
    if "drift" in weights:
        kinds.append("drift")
    if "heading" in weights or "observability" in weights:
        kinds.append("d_optimal")
    starts, report = [], []
    for kind in kinds:
        res = convex.drift_allocation(problem, mats, t, lower=lower) if kind == "drift" else \
            convex.d_optimal_allocation(problem, mats, t, lower=lower)
        w = res["weights"]
        rep = {"kind": kind, "status": res["status"], "solver": res["solver"], "value": res["value"],
               "grid_points": len(grid)}
        if w is None:
            report.append(rep)
            continue
        order = [0] + [int(i) for i in np.argsort(-w) if i != 0 and w[i] > 1e-6 * t]
        rep["support_points"] = len(order)
        rep["largest_deg"] = [float(np.degrees(grid[i] - a0)) for i in order[:2 * n]]
        rep["largest_s"] = [float(w[i]) for i in order[:2 * n]]
        report.append(rep)
        chosen = order[:n]
        while len(chosen) < n:  # fewer atoms than positions: split the largest
            chosen.append(chosen[len(chosen) % max(1, len(order))])
        offsets = np.mod(grid[chosen] - a0, 2 * np.pi)
        fr = np.maximum(w[chosen], fam.min_dwell)
        for sense, name in ((1.0, "ccw"), (-1.0, "cw")):
            off = offsets if sense > 0 else np.mod(-offsets, 2 * np.pi)
            idx = [0] + sorted(range(1, n), key=lambda i: off[i])
            ang = a0 + sense * off[idx]
            ang, dw = _start(problem, axes, _into_bounds(problem, ang), fr[idx])
            starts.append((ang, dw, f"convex_{kind}_{name}"))
    return starts, report


# -- analysis-core values -------------------------------------------------------------
def core_terms(problem, schedule, heading=True, observability=True):
    """Objective terms of a schedule evaluated with the analysis core.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    heading, observability : bool
        Include the (costlier) heading sigma and quasi-static criterion.

    Returns
    -------
    dict
        ``r`` (:func:`schedopt.equivalent.horizontal_drift_residual`), ``r_general``
        (``r_g``), ``heading_sigma`` [rad] (:func:`schedopt.covariance.predict`) and
        ``observability`` (quasi-static criterion) where asked.
    """
    t = problem.alignment.fine_time
    m = eq.drift_integral_matrix(schedule, problem.attitude.mat_nb)
    out = {"r": eq.horizontal_drift_residual(m, t)}
    mats = convex.schedule_mats(schedule)
    rows = convex._drift_rows(problem, mats) @ schedule.dwells + convex._rotation_drift_rows(problem, schedule)
    out["r_general"] = float(np.linalg.norm(rows) / (t * np.sqrt(2.0)))
    if heading:
        out["heading_sigma"] = float(covariance.predict(problem, schedule).attitude_sigma[-1][2])
    if observability:
        info = np.eye(9) + convex._rotation_information(problem, schedule) + np.einsum(
            "j,jab->ab", schedule.dwells, convex.information_matrices(problem, mats))
        out["observability"] = convex.criterion_value(info)
    return out


def core_objective(weights, terms, heading_ref_var):
    """The designer's objective from core terms (same form as the NLP, :mod:`.nlp`)."""
    single = len(weights) == 1
    f = 0.0
    if "drift" in weights:
        f += weights["drift"] * terms["r_general"] ** 2
    if "heading" in weights:
        ratio = terms["heading_sigma"] ** 2 / heading_ref_var
        f += weights["heading"] * (np.log(ratio) if single else ratio)
    if "observability" in weights:
        o = terms["observability"]
        f += weights["observability"] * (o if single else np.exp(o))
    return f


def _core_feasible(problem, terms):
    obj = problem.objective
    if obj.drift_residual_max is not None and terms["r"] > obj.drift_residual_max * (1 + 1e-9) + 1e-12:
        return False
    if obj.heading_sigma_max is not None and terms.get("heading_sigma", 0.0) > obj.heading_sigma_max * (1 + 1e-9):
        return False
    return True


def heading_reference_variance(problem):
    """``sigma_1^2`` [rad^2]: heading variance of one static position for the whole alignment."""
    s = Schedule.from_angles([_first_angle(problem)], [problem.alignment.fine_time], problem.mechanism,
                             [problem.family.axes[0]])
    return float(covariance.predict(problem, s).attitude_sigma[-1][2] ** 2)


# -- polishing -----------------------------------------------------------------------
def polish(problem, schedule, weights, heading_ref_var, budget=POLISH_EVALUATIONS):
    """Compass search on the analysis-core objective around a schedule.

    The free coordinates are the angles (except a fixed first) and the dwells
    except the last, which takes up the time budget with exact rotation durations.
    Trial schedules that break a bound or an epsilon constraint are rejected.
    Steps start at 0.5 deg and 0.5 s and halve when no coordinate improves.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
        Starting point.
    weights : dict
        Objective terms (:func:`core_objective`).
    heading_ref_var : float
        ``sigma_1^2`` [rad^2].
    budget : int
        Largest number of core evaluations.

    Returns
    -------
    schedule, terms, report
    """
    fam = problem.family
    t = problem.alignment.fine_time
    axes = schedule.axes
    n = schedule.n_positions
    need_h = "heading" in weights or problem.objective.heading_sigma_max is not None
    need_o = "observability" in weights

    def evaluate(angles, dwells_head):
        angles = np.asarray(angles, dtype=float)
        if np.any(angles < fam.angle_min - 1e-12) or np.any(angles > fam.angle_max + 1e-12):
            return None
        rot = Schedule.from_angles(angles, np.zeros(n), problem.mechanism, axes).rotation_time
        last = t - rot - float(np.sum(dwells_head))
        d = np.concatenate([dwells_head, [last]])
        if np.any(d < fam.min_dwell - 1e-7):
            return None
        s = Schedule.from_angles(angles, d, problem.mechanism, axes)
        terms = core_terms(problem, s, heading=need_h, observability=need_o)
        if not _core_feasible(problem, terms):
            return None
        return core_objective(weights, terms, heading_ref_var), s, terms

    angles = schedule.angles.copy()
    head = schedule.dwells[:-1].copy()
    first = evaluate(angles, head)
    if first is None:
        return schedule, None, {"evaluations": 1, "improved": False}
    best_f, best_s, best_terms = first
    start_f = best_f
    free_angles = list(range(0 if fam.first_angle is None else 1, n))
    coords = [("a", i) for i in free_angles] + [("d", i) for i in range(n - 1)]
    step_a, step_d = 0.5 * units.DEG, 0.5
    evals = 1
    while evals < budget and step_a > 0.005 * units.DEG:
        improved = False
        for kind, i in coords:
            for sgn in (1.0, -1.0):
                if evals >= budget:
                    break
                a2, h2 = angles.copy(), head.copy()
                if kind == "a":
                    a2[i] += sgn * step_a
                else:
                    h2[i] += sgn * step_d
                r = evaluate(a2, h2)
                evals += 1
                if r is not None and r[0] < best_f * (1 - 1e-12):
                    best_f, best_s, best_terms = r
                    angles, head = a2, h2
                    improved = True
                    break
        if not improved:
            step_a *= 0.5
            step_d *= 0.5
    return best_s, best_terms, {"evaluations": evals, "improved": bool(best_f < start_f),
                                "objective_before": float(start_f), "objective_after": float(best_f)}


# -- the search ----------------------------------------------------------------------
def _distinct(solutions, k):
    """Up to ``k`` solutions with distinct (rounded) angles and dwells, best first."""
    out, seen = [], set()
    for s in sorted(solutions, key=lambda s: s.objective):
        key = (s.axes, tuple(np.round(np.degrees(s.angles), 1)), tuple(np.round(s.dwells, 1)))
        if key not in seen:
            seen.add(key)
            out.append(s)
        if len(out) >= k:
            break
    return out


def _run_starts(nlp, starts, runs):
    sols = []
    for ang, dw, origin in starts:
        sol = nlp.solve(nlp.x_of(ang, dw), origin)
        sols.append(sol)
        runs.append(sol)
    return sols


def _multistart(nlp, starts, runs):
    """Run IPOPT from every start.

    Exact-Hessian programmes converge in a few cheap iterations and run to the end
    from every start. The limited-memory (heading) programmes first take
    :data:`schedopt.design.nlp.SCREEN_ITER` iterations from every start; the
    :data:`SCREEN_KEEP` best distinct screened points then run to convergence.
    """
    if nlp.symbolic != "mx" or len(starts) <= SCREEN_KEEP:
        return _run_starts(nlp, starts, runs)
    screened = []
    for ang, dw, origin in starts:
        sol = nlp.solve(nlp.x_of(ang, dw), origin + ":screen", screen=True)
        runs.append(sol)
        screened.append(sol)
    done = [s for s in screened if s.status in _SUCCESS and _usable(s)]
    pool = [s for s in screened if s not in done and np.isfinite(s.objective) and s.violation <= SCREEN_VIOLATION]
    if not pool:
        pool = [s for s in screened if s not in done]
    refine = _distinct(pool, SCREEN_KEEP)
    return done + _run_starts(nlp, [(s.angles, s.dwells, s.origin.replace(":screen", ":refine"))
                                    for s in refine], runs)


def _usable(sol):
    return np.isfinite(sol.objective) and sol.violation <= FEASIBILITY_TOL


def _flat_directions(nlp, sol):
    """Number of flat directions of the reduced Hessian at a local solution (-1 if unknown)."""
    try:
        return nlp.flat_directions(sol, FLAT_RTOL)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return -1


def _infeasible_result(problem, message, solver, t0):
    solver = dict(solver)
    solver["wall_s"] = time.perf_counter() - t0
    return DesignResult("infeasible", message, None, {}, {"kind": problem.objective.kind, "value": None,
                                                            "terms": {}}, solver, problem)


def design(problem, positions=None, objective=None, ideal_rotations=False, starts=None, seed=None,
           axes_sequences=None):
    """Design the best schedule of a problem (see :mod:`schedopt.design`).

    Parameters
    ----------
    problem : Problem
    positions : int, optional
        Number of positions N (default ``family.positions``).
    objective : str or Objective, optional
        ``drift``, ``observability``, ``heading`` or ``weighted`` (default the problem's).
    ideal_rotations : bool
        Treat rotations as instantaneous (the paper's model).
    starts : int, optional
        Seeded IPOPT starts per axis sequence (default ``solver.starts``).
    seed : int, optional
        Seed of the starts (default ``solver.seed``).
    axes_sequences : sequence of sequence of str, optional
        Axis sequences to try (default: every sequence, :func:`axis_sequences`).

    Returns
    -------
    DesignResult
    """
    t0 = time.perf_counter()
    prob = prepare(problem, positions, objective, ideal_rotations, starts, seed)
    fam, obj = prob.family, prob.objective
    n = fam.positions
    t = prob.alignment.fine_time
    weights = objective_weights(obj)
    seqs = _check_sequences(prob, axes_sequences) if axes_sequences is not None else axis_sequences(fam)
    solver = {"starts": 0, "ipopt_runs": 0, "iterations": 0, "wall_s": 0.0, "sequences": [list(s) for s in seqs],
              "runs": [], "ipopt_statuses": {}, "build_s": 0.0, "convex": [], "certificate": None}
    if n * fam.min_dwell > t * (1 + 1e-12):
        return _infeasible_result(prob, f"the {n} dwells need at least {n} x {fam.min_dwell:g} s = "
                                        f"{n * fam.min_dwell:g} s but the fine alignment lasts {t:g} s "
                                        "(rotations not counted yet)", solver, t0)
    need_h = "heading" in weights or obj.heading_sigma_max is not None
    if n == 1 and fam.first_angle is not None:
        return _single_schedule(prob, weights, seqs[0], solver, t0)
    href = heading_reference_variance(prob) if need_h else 1.0
    rng = np.random.default_rng(prob.solver.seed)
    runs = []
    nlps = {}
    for seq in seqs:
        nlp = FamilyNLP(prob, seq, weights, drift_max=obj.drift_residual_max, heading_max=obj.heading_sigma_max,
                        heading_ref_var=href)
        nlps[seq] = nlp
        solver["build_s"] += nlp.build_s
        cs, rep = convex_starts(prob, seq, weights)
        for r in rep:
            r["axes"] = list(seq)
        solver["convex"] += rep
        structured = structured_starts(prob, seq)
        if obj.heading_sigma_max is not None:
            _calibrate_limit(prob, nlp, *structured[0][:2])
        st = structured + cs + random_starts(prob, seq, prob.solver.starts, rng)
        solver["starts"] += len(st)
        _multistart(nlp, st, runs)
    solver["runs"] = runs
    good = [s for s in runs if _usable(s) and s.status in _SUCCESS]
    if not good:
        return _finish_unsolved(prob, runs, solver, weights, t0)
    best = min(good, key=lambda s: s.objective)
    extra = {}
    if obj.heading_sigma_max is not None:
        best, extra["heading_limit_calibration"] = _meet_heading_limit(prob, nlps, best, runs)
    if set(weights) == {"drift"} and n >= 3:
        best, extra["tie_break"] = _tie_break(prob, nlps, good, best, href, runs)
    schedule, adjust = exact_schedule(prob, best.axes, best.angles, best.dwells)
    extra["dwell_adjust_s"] = adjust
    terms = core_terms(prob, schedule, heading=need_h, observability="observability" in weights)
    if need_h or ("observability" in weights and len(weights) > 1):
        # The NLP models the filter with K steps per dwell; choose among the best local
        # solutions with the analysis core, then refine with it.
        cands = []
        for s in _distinct([best] + [g for g in good if g is not best], POLISH_CANDIDATES):
            sch, _ = exact_schedule(prob, s.axes, s.angles, s.dwells)
            tm = core_terms(prob, sch, heading=need_h, observability="observability" in weights)
            if _core_feasible(prob, tm):
                cands.append((core_objective(weights, tm, href), sch, tm, s))
        if cands:
            _, schedule, terms, best = min(cands, key=lambda c: c[0])
        schedule, pterms, rep = polish(prob, schedule, weights, href)
        if pterms is not None:
            terms = pterms
        extra["polish"] = rep
    if not _core_feasible(prob, terms):
        solver.update(extra)
        solver["ipopt_runs"] = len(runs)
        solver["iterations"] = int(sum(max(r.iterations, 0) for r in runs))
        solver["ipopt_statuses"] = _status_counts(runs)
        solver["runs"] = [r.to_dict() for r in runs]
        solver["wall_s"] = time.perf_counter() - t0
        solver["rejected_schedule"] = schedule.to_dict()
        return DesignResult("failed", "the designer's model meets the epsilon constraints but the analysis core "
                                      f"does not at the best schedule found ({_term_report(terms)})", None, {},
                            {"kind": obj.kind, "value": None, "terms": _term_report(terms)}, solver, prob)
    if set(weights) <= {"drift", "observability"}:
        kind = "drift" if "drift" in weights else "observability"
        extra["dwell_check"] = convex.dwell_check(prob, schedule, kind)
    mets = metrics_mod.evaluate(prob, schedule)
    value = core_objective(weights, terms, href)
    objective = {"kind": obj.kind, "weights": weights, "terms": _term_report(terms),
                 "model_value": float(best.objective), "heading_reference_arcsec":
                 float(np.sqrt(href)) / units.ARCSEC if need_h else None}
    if obj.kind == "drift":
        objective["value"] = terms["r_general"]
    elif obj.kind == "heading":
        objective["value"] = terms["heading_sigma"] / units.ARCSEC
        objective["unit"] = "arcsec"
    elif obj.kind == "observability":
        objective["value"] = terms["observability"]
    else:
        objective["value"] = value
    status, message = _status(prob, weights, terms, best, good, runs)
    solver.update(extra)
    solver["certificate"] = message if status == "optimal" else None
    solver["ipopt_runs"] = len(runs)
    solver["iterations"] = int(sum(max(r.iterations, 0) for r in runs))
    solver["ipopt_statuses"] = _status_counts(runs)
    solver["runs"] = [r.to_dict() for r in runs]
    solver["wall_s"] = time.perf_counter() - t0
    return DesignResult(status, message, schedule, mets, objective, solver, prob)


def _calibrate_limit(prob, nlp, angles, dwells):
    """Scale the model's heading limit by the model-to-core ratio at a start.

    The designer's Riccati recursion differs from the analysis core by a smooth
    factor of order 1e-3 (:mod:`schedopt.symbolic`); the epsilon constraint is on
    the core's value, so the model's limit carries that factor.
    """
    sch, _ = exact_schedule(prob, nlp.axes, angles, dwells)
    core = float(covariance.predict(prob, sch).attitude_sigma[-1][2])
    model = float(np.sqrt(nlp.evaluate(nlp.x_of(sch.angles, sch.dwells))[2]["heading_var"]))
    nlp.heading_limit = prob.objective.heading_sigma_max * model / core
    return model / core


def _meet_heading_limit(prob, nlps, best, runs, rounds=3):
    """Re-solve with a recalibrated model limit until the core meets ``heading_sigma_max``."""
    limit = prob.objective.heading_sigma_max
    report = []
    for _ in range(rounds):
        sch, _ = exact_schedule(prob, best.axes, best.angles, best.dwells)
        core = float(covariance.predict(prob, sch).attitude_sigma[-1][2])
        nlp = nlps[best.axes]
        report.append({"model_limit_arcsec": nlp.heading_limit / units.ARCSEC,
                       "core_heading_arcsec": core / units.ARCSEC})
        if core <= limit * (1 + 1e-9):
            break
        nlp.heading_limit *= limit / core * (1 - 1e-6)
        sol = nlp.solve(nlp.x_of(best.angles, best.dwells), "heading_limit_calibration")
        runs.append(sol)
        if not (_usable(sol) and sol.status in _SUCCESS):
            break
        best = sol
    return best, report


def _single_schedule(prob, weights, axes, solver, t0):
    """One position at a fixed angle: the family holds a single schedule."""
    schedule = Schedule.from_angles([prob.family.first_angle], [prob.alignment.fine_time], prob.mechanism, axes)
    need_h = "heading" in weights or prob.objective.heading_sigma_max is not None
    terms = core_terms(prob, schedule, heading=need_h, observability="observability" in weights)
    if not _core_feasible(prob, terms):
        return _infeasible_result(prob, "the only schedule of the family (one position at the fixed first angle) "
                                        "violates an epsilon constraint", solver, t0)
    href = heading_reference_variance(prob) if need_h else 1.0
    solver = dict(solver, ipopt_runs=0, wall_s=time.perf_counter() - t0)
    value = {"drift": terms["r_general"], "heading": terms.get("heading_sigma", 0.0) / units.ARCSEC,
             "observability": terms.get("observability")}.get(prob.objective.kind,
                                                              core_objective(weights, terms, href))
    return DesignResult("optimal", "one position at the fixed first angle: the family holds this schedule only",
                        schedule, metrics_mod.evaluate(prob, schedule),
                        {"kind": prob.objective.kind, "weights": weights, "terms": _term_report(terms),
                         "value": value, "model_value": None}, solver, prob)


def _term_report(terms):
    out = {"horizontal_drift_residual": terms["r"], "generalised_drift_residual": terms["r_general"]}
    if "heading_sigma" in terms:
        out["heading_sigma_arcsec"] = terms["heading_sigma"] / units.ARCSEC
    if "observability" in terms:
        out["observability_criterion"] = terms["observability"]
    return out


def _status(prob, weights, terms, best, good, runs):
    obj = prob.objective
    local = (f"best of {len(good)} converged local solutions from {len(runs)} IPOPT runs "
             f"(IPOPT: {best.status}, start '{best.origin}')")
    if set(weights) == {"drift"}:
        lb = sy.drift_lower_bound(prob, prob.family.axes)
        r = terms["r_general"]
        if r <= lb * (1 + 1e-6) + CERTIFICATE_ATOL:
            why = ("the unmodulated column along the rotation axis" if lb > 0
                   else "complete cancellation")
            return "optimal", (f"global optimum: r = {r:.9g} attains the lower bound {lb:.9g} of every "
                               f"schedule of the family ({why}); {local}")
        return "locally_optimal", (f"{local}; r = {r:.6g} is above the analytic lower bound {lb:.6g}, "
                                   "no global certificate")
    if set(weights) == {"observability"} and len(set(prob.family.axes)) == 1:
        b = convex.observability_bound(prob, prob.family.axes[0])
        v = terms["observability"]
        if b["value"] is not None and v <= b["value"] + OBSERVABILITY_CERTIFICATE_TOL * max(1.0, abs(b["value"])):
            return "optimal", (f"global optimum: the criterion {v:.9g} attains the moment-relaxation lower bound "
                               f"{b['value']:.9g} of every single-axis schedule (cvxpy {b['solver']}, "
                               f"{b['status']}); {local}")
        if b["value"] is not None:
            return "locally_optimal", (f"{local}; the criterion {v:.6g} is above the moment-relaxation lower bound "
                                       f"{b['value']:.6g}, no global certificate")
    return "locally_optimal", f"{local}; no global certificate exists for the {obj.kind} objective"


def _status_counts(runs):
    """IPOPT return statuses counted, screening runs (capped on purpose) apart."""
    return dict(Counter(f"{r.status} (screening, at most {SCREEN_ITER} iterations)"
                        if r.origin.endswith(":screen") else r.status for r in runs))


def _finish_unsolved(prob, runs, solver, weights, t0):
    statuses = Counter(r.status for r in runs)
    solver = dict(solver)
    solver["ipopt_runs"] = len(runs)
    solver["iterations"] = int(sum(max(r.iterations, 0) for r in runs))
    solver["ipopt_statuses"] = _status_counts(runs)
    solver["runs"] = [r.to_dict() for r in runs]
    least = min((r.violation for r in runs if np.isfinite(r.violation)), default=float("nan"))
    text = ", ".join(f"{k} x{v}" for k, v in statuses.items())
    infeasible = any(s in _INFEASIBLE for s in statuses) or all(
        r.violation > FEASIBILITY_TOL for r in runs)
    obj = prob.objective
    if infeasible:
        why = [f"no start reached a feasible schedule (IPOPT: {text}; least constraint violation {least:.3g})"]
        if obj.drift_residual_max is not None:
            lim = _least(prob, {"drift": 1.0})
            if lim is not None:
                why.append(f"the least horizontal drift residual the designer reaches within the time budget "
                           f"is {lim['r']:.6g} > drift_residual_max {obj.drift_residual_max:.6g} "
                           f"(rotations take {lim['rotation_s']:.3g} s of {prob.alignment.fine_time:g} s)")
        if obj.heading_sigma_max is not None:
            lim = _least(prob, {"heading": 1.0})
            if lim is not None:
                why.append(f"the least heading sigma found is {lim['heading_arcsec']:.6g} arcsec > "
                           f"heading_sigma_max {obj.heading_sigma_max / units.ARCSEC:.6g} arcsec")
        return _infeasible_result(prob, "; ".join(why), solver, t0)
    solver["wall_s"] = time.perf_counter() - t0
    return DesignResult("failed", f"IPOPT did not converge from any start ({text})", None, {},
                        {"kind": obj.kind, "value": None, "terms": {}}, solver, prob)


def _least(prob, weights):
    """The best unconstrained value of a single term (to explain an infeasible epsilon constraint)."""
    free = prob.replace(objective=prob.objective.replace(drift_residual_max=None, heading_sigma_max=None,
                                                         kind=next(iter(weights))))
    res = design(free)
    if not res.success:
        return None
    return {"r": res.metrics["horizontal_drift_residual"],
            "heading_arcsec": res.metrics["predicted_sigma_arcsec"]["heading"],
            "rotation_s": res.schedule.rotation_time}


def _tie_break(prob, nlps, good, best, href, runs):
    """Among drift-optimal schedules, the one with the best predicted heading.

    With three or more positions the drift optimum is a family (the x, y columns of
    ``M`` cancel on a manifold of angles and dwells). When the reduced Hessian at the
    optimum has flat directions, a second programme minimises the heading variance
    subject to ``r_g^2 <= r*^2 (1 + 1e-6)``, and a third returns to the exact drift
    optimum from there; the analysis core then picks the best heading among the
    drift-optimal points found.
    """
    nlp = nlps[best.axes]
    flat = _flat_directions(nlp, best)
    rep = {"flat_directions": flat, "applied": False}
    if flat <= 0:
        return best, rep
    r2 = best.terms["r2_general"]
    tol_r2 = r2 * 1e-6 + 1e-14
    on = [s for s in good if s.terms["r2_general"] <= r2 + 10 * tol_r2]
    # A loose drift constraint keeps the heading programme well posed (the exact
    # optimal set has no interior); the projection below returns to it.
    href = heading_reference_variance(prob) if href == 1.0 else href
    hn = FamilyNLP(prob, best.axes, {"heading": 1.0}, heading_ref_var=href,
                   drift_general_max=np.sqrt(r2 * (1.0 + TIE_BREAK_SLACK) + 1e-12))
    stage2 = _run_starts(hn, [(s.angles, s.dwells, "tie_break") for s in _distinct(
        [s for s in on if s.axes == best.axes], 2)], runs)
    back = []
    proj = None
    for s in stage2:
        if _usable(s):
            if proj is None:
                proj = FamilyNLP(prob, best.axes, {"drift": 1.0}, proximal=TIE_BREAK_PROXIMAL * max(r2, 1e-12))
            x = proj.x_of(s.angles, s.dwells)
            sol = proj.solve(x, "tie_break_projection", anchor=x)
            runs.append(sol)
            back.append(sol)
    back = [s for s in back if _usable(s) and s.status in _SUCCESS and s.terms["r2_general"] <= r2 + 10 * tol_r2]
    scored = []
    for s in back + _distinct(on, 6):
        sch, _ = exact_schedule(prob, s.axes, s.angles, s.dwells)
        scored.append((float(covariance.predict(prob, sch).attitude_sigma[-1][2]), s))
    h, chosen = min(scored, key=lambda c: c[0])
    rep.update({"applied": True, "candidates": len(scored), "heading_arcsec": h / units.ARCSEC,
                "heading_range_arcsec": [min(c[0] for c in scored) / units.ARCSEC,
                                         max(c[0] for c in scored) / units.ARCSEC]})
    return chosen, rep


def design_pareto(problem, n_points=5, positions=None, ideal_rotations=False, starts=None, seed=None,
                  axes_sequences=None):
    """Pareto front between drift cancellation and predicted heading accuracy.

    Epsilon-constraint method: the end points are the drift-optimal and the
    heading-optimal designs; in between the heading sigma is minimised subject to
    ``r <= eps`` for ``eps`` evenly spaced between the two end points' residuals.

    Parameters
    ----------
    problem : Problem
    n_points : int
        Points on the front (>= 2), end points included.
    positions, ideal_rotations, starts, seed, axes_sequences
        As for :func:`design`.

    Returns
    -------
    list of DesignResult
        Ordered from the drift end to the heading end.
    """
    if n_points < 2:
        raise SpecError("n_points", "the Pareto front needs at least 2 points")
    kw = dict(positions=positions, ideal_rotations=ideal_rotations, starts=starts, seed=seed,
              axes_sequences=axes_sequences)
    base = problem.objective.replace(drift_residual_max=None, heading_sigma_max=None)
    d = design(problem, objective=base.replace(kind="drift"), **kw)
    h = design(problem, objective=base.replace(kind="heading"), **kw)
    if not (d.success and h.success):
        return [d, h]
    r_lo = d.metrics["horizontal_drift_residual"]
    r_hi = h.metrics["horizontal_drift_residual"]
    out = [d]
    for eps in np.linspace(r_lo, r_hi, n_points)[1:-1]:
        out.append(design(problem, objective=base.replace(kind="heading", drift_residual_max=float(eps)), **kw))
    out.append(h)
    return out
