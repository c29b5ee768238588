"""Global search for the best schedule of a problem: the orchestration of the design.

Stages (each in its own module): starting points (:mod:`.starts`), the IPOPT
programmes (:mod:`.nlp`), the multi-start search (here), the epsilon constraint on
the heading (here), the drift tie-break (:mod:`.tiebreak`), the ranking and
refinement on the analysis core (:mod:`.evaluation`), the status and its
certificate (:mod:`.status`) and the distinct orientations of the schedule
(:mod:`.orientations`). Interrupts are checked after every IPOPT run
(:func:`schedopt._interrupt.check`), so an interrupted search raises
:class:`schedopt._interrupt.Interrupted` and never returns a status.
"""

import dataclasses
import itertools
import time

import numpy as np

from .. import covariance
from .. import errormodel as em
from .. import metrics as metrics_mod
from .. import symbolic as sy
from .. import units
from .._interrupt import check
from .._progress import Progress
from ..schedule import Schedule
from ..spec import SCENARIO_OBJECTIVES, Objective, SpecError
from . import convex, evaluation, orientations, parallel, starts as starts_mod, status as status_mod
from . import scenarios as scenarios_mod
from .nlp import REFINE_RUN_ITER, RICCATI_TERMS, SCREEN_ITER, FamilyNLP, start_point
from .result import DesignResult
from .stats import SolverStats
from .tiebreak import equal_optima, tie_break

#: Largest constraint violation of an accepted local solution [-] (scaled rows).
FEASIBILITY_TOL = 1e-6
#: Local solutions (distinct) ranked with the analysis core before the refinement.
CORE_CANDIDATES = 3
#: Only local solutions whose model objective is within this fraction (of ``max(1,
#: |f|)``) of the best are ranked: the Riccati model is within about 1e-3 of the core.
RANK_MARGIN = 5e-3
#: A further ranked candidate is refined only when its core objective is within this
#: many times the best candidate's refinement gain (plus 1e-8) of the refined best.
REFINE_GAIN_FACTOR = 3.0
#: Ranked candidates refined on the analysis core (at most).
REFINE_CANDIDATES = 2
#: Origins of the deterministic starts, which are also ranked as they are.
STRUCTURED_ORIGINS = ("equal_spacing_ccw", "equal_spacing_cw", "back_and_forth", "half_turns")
#: Screened starts refined to convergence per axis sequence (limited-memory programmes).
SCREEN_KEEP = 3
#: Largest constraint violation of a screened point worth refining [-].
SCREEN_VIOLATION = 1e-2
#: Axis sequences whose best screened point is within this fraction (of ``max(1,
#: |f|)``) of the best of all are refined (2.5 % in heading sigma for the log form).
SEQUENCE_MARGIN = 0.05


# -- problem set-up -------------------------------------------------------------------
def prepare(problem, positions=None, objective=None, ideal_rotations=False, starts=None, seed=None,
            min_time=None, heading_target=None):
    """The problem with the call's overrides applied (validated again).

    Parameters
    ----------
    problem : Problem
        The problem to design for.
    positions : int, optional
        Number of positions N.
    objective : str or Objective, optional
        Objective kind (one of :data:`schedopt.spec.OBJECTIVES`) or a full
        :class:`schedopt.spec.Objective`.
    ideal_rotations : bool
        Instantaneous rotations.
    starts, seed : int, optional
        Seeded IPOPT starts and their seed.
    min_time : bool, optional
        Minimum-time design (``objective.min_time``).
    heading_target : float, optional
        Heading 1-sigma target of a minimum-time design [rad] (``objective.heading_target``).

    Returns
    -------
    Problem
        A copy of ``problem`` with its family, objective, mechanism and solver replaced;
        an argument left at None keeps the problem's own setting.
    """
    fam = problem.family if positions is None else problem.family.replace(positions=positions)
    obj = problem.objective
    if isinstance(objective, Objective):
        obj = objective
    elif objective is not None:
        obj = obj.replace(kind=str(objective))
    if heading_target is not None:
        obj = obj.replace(heading_target=float(heading_target))
    if min_time is not None:
        obj = obj.replace(min_time=bool(min_time))
    mech = problem.mechanism.replace(ideal=True) if ideal_rotations else problem.mechanism
    sv = problem.solver
    if starts is not None:
        sv = sv.replace(starts=starts)
    if seed is not None:
        sv = sv.replace(seed=seed)
    return problem.replace(family=fam, objective=obj, mechanism=mech, solver=sv)


def objective_weights(obj):
    """``{term: weight}`` of an :class:`Objective` (a single term unless ``weighted``).

    Parameters
    ----------
    obj : Objective
        The objective specification.

    Returns
    -------
    dict of str to float
        ``{obj.kind: 1.0}``, or for ``weighted`` the terms with a positive weight [-].

    Raises
    ------
    SpecError
        A ``weighted`` objective without any positive weight.
    """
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
        The schedule family (its ``axes`` and ``positions``).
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


# -- the multi-start search -------------------------------------------------------------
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


def _usable(sol):
    return np.isfinite(sol.objective) and sol.violation <= FEASIBILITY_TOL


def _solved(sol, capped_ok=False):
    """A usable local solution: converged, or (``capped_ok``: a limited-memory run whose
    result the core refinement continues) stopped at its iteration cap when feasible."""
    capped = sol.status == "Maximum_Iterations_Exceeded" or sol.origin.endswith(":capped")
    return _usable(sol) and (sol.status in status_mod.SUCCESS or (capped_ok and capped))


def _run(nlp, x0, origin, runs, bar=None, **kw):
    sol = nlp.solve(x0, origin, **kw)
    # CasADi turns Ctrl-C during a solve into a status and carries on.
    check()
    runs.append(sol)
    if bar is not None:
        bar.update()
    return sol


def _screen(nlp, start_list, runs, bar, part=None, known=None):
    """First stage of the multi-start from every start (or the starts ``part``).

    Exact-Hessian programmes converge in a few cheap iterations and run to the end
    from every start. The limited-memory (Riccati) programmes take
    :data:`schedopt.design.nlp.SCREEN_ITER` iterations from every start; a screening
    run whose iterate comes within the join radius of a solution an earlier run
    converged to stops there (it found a known basin). Which of the two a programme
    does depends on the whole list, whatever ``part`` is screened.

    Parameters
    ----------
    nlp : FamilyNLP or ScenarioNLP
        The programme.
    start_list : list of (angles, dwells, origin)
        Every start of the sequence.
    runs : list
        The runs, appended in order.
    bar : Progress or None
        Advanced by every run.
    part : iterable of int, optional
        Indices into ``start_list`` to screen, in order (default all).
    known : list, optional
        Decision vectors of the converged screening runs so far, which later runs join;
        appended in place (default: a new list).

    Returns
    -------
    list of LocalSolution
        The runs that did not join a known solution.
    """
    part = range(len(start_list)) if part is None else part
    if nlp.symbolic != "mx" or len(start_list) <= SCREEN_KEEP:
        return [_run(nlp, nlp.x_of(a, d), o, runs, bar) for a, d, o in (start_list[i] for i in part)]
    screened, known = [], [] if known is None else known
    for a, d, o in (start_list[i] for i in part):
        s = _run(nlp, nlp.x_of(a, d), o + ":screen", runs, bar, max_iter=SCREEN_ITER, known=known)
        screened.append(s)
        if s.status in status_mod.SUCCESS and _usable(s):
            known.append(nlp.x_of(s.angles, s.dwells))
    return [s for s in screened if not s.origin.endswith(":joined")]


def _refine_points(screened):
    """The screened points of one sequence that the second stage runs to convergence.

    Returns
    -------
    list of LocalSolution
        The :data:`SCREEN_KEEP` best distinct capped screening runs that did not converge,
        best first (none where the screening ran to the end).
    """
    if not screened or not any(s.origin.endswith(":screen") for s in screened):
        return []
    done = [s for s in screened if s.status in status_mod.SUCCESS and _usable(s)]
    pool = [s for s in screened if s not in done and np.isfinite(s.objective) and s.violation <= SCREEN_VIOLATION]
    if not pool:
        pool = [s for s in screened if s not in done]
    return _distinct(pool, SCREEN_KEEP)


def _refine_point(nlp, s, runs):
    """Second stage for one capped screening run ``s``: IPOPT to convergence from it."""
    return _run(nlp, nlp.x_of(s.angles, s.dwells), s.origin.replace(":screen", ":refine"), runs,
                max_iter=REFINE_RUN_ITER)


class Programmes(dict):
    """``{axes: programme}`` of a multi-start, each built when first asked for.

    The multi-start builds the programmes of the sequences it screens here; those a
    forked child screened (:mod:`.parallel`) are built on first use by a later stage.
    Building is deterministic, so a programme built later equals the child's.

    Parameters
    ----------
    make_nlp : callable
        ``make_nlp(axes, starts) -> programme``.
    plan : list of (axes, starts)
        The multi-start plan.

    Attributes
    ----------
    parallel : dict or None
        What the child did (:func:`schedopt.design.parallel.multistart`), None without one.
    """

    def __init__(self, make_nlp, plan):
        super().__init__()
        self._make = make_nlp
        self._starts = {seq: start_list for seq, start_list in plan}
        self.parallel = None

    def __missing__(self, seq):
        nlp = self[seq] = self._make(seq, self._starts[seq])
        return nlp


def _refine_selection(plan, screened):
    """The axis sequences refined after the screening (:func:`_multistart`), in plan order."""
    values = {seq: min((s.objective for s in sc if np.isfinite(s.objective) and s.violation <= SCREEN_VIOLATION),
                       default=np.inf) for seq, sc in screened.items()}
    top = min(values.values())
    return [seq for seq, _ in plan
            if len(plan) == 1 or values[seq] <= top + SEQUENCE_MARGIN * max(1.0, abs(top))]


def note_parallel(state, nlps):
    """Record in the design's details what a forked child did for ``nlps`` (if one did).

    Parameters
    ----------
    state : dict
        The design's bookkeeping; ``state["details"]["parallel_screening"]`` gets the
        child's report (:func:`schedopt.design.parallel.multistart`) appended.
    nlps : Programmes
        The programmes a multi-start returned.
    """
    if nlps.parallel is not None:
        state["details"].setdefault("parallel_screening", []).append(nlps.parallel)


def _multistart(problem, plan, make_nlp, runs, bar, idle=None):
    """The multi-start over every axis sequence.

    All sequences are screened first (two processes share the work where
    :func:`schedopt.design.parallel.available`; the rotation Functions of every
    sequence are built here first, :func:`schedopt.symbolic.warm_rotations`, so that a
    sequence the child builds finds them cached); an axis sequence whose best screened
    point is worse than the best of all by more than :data:`SEQUENCE_MARGIN` (of
    ``max(1, |f|)``) is not refined further, the others are (:func:`_refine_points`).
    The runs are appended to ``runs`` in plan order, the same either way. ``idle``
    (:class:`schedopt.design.evaluation.Prefetch`, optional) holds core evaluations
    that a process waiting for the other makes meanwhile.

    Returns
    -------
    nlps : Programmes
        ``{axes: FamilyNLP}``.
    """
    fam = problem.family
    for seq, _ in plan:
        sy.warm_rotations(seq, problem.mechanism, fam.angle_max - fam.angle_min)
    nlps = Programmes(make_nlp, plan)
    screen_runs, refine_runs, nlps.parallel = parallel.multistart(
        plan, nlps, bar, screen=_screen, select=_refine_selection, points=_refine_points, refine=_refine_point,
        idle=idle)
    for stage in (screen_runs, refine_runs):
        for seq, _ in plan:
            runs.extend(stage.get(seq, ()))
    return nlps


# -- the heading epsilon constraint -------------------------------------------------------
def _calibrate_limit(prob, nlp, angles, dwells):
    """Scale the model's heading limit by the model-to-core ratio at a start.

    The designer's Riccati model differs from the analysis core by a smooth factor
    of order 1e-3 (:mod:`schedopt.symbolic`); the epsilon constraint is on the core's
    value, so the model's limit carries that factor.
    """
    sch, _ = evaluation.exact_schedule(prob, nlp.axes, angles, dwells)
    core = float(covariance.predicted_attitude_sigma(prob, sch)[2])
    model = float(np.sqrt(nlp.evaluate(nlp.x_of(sch.angles, sch.dwells))[2]["heading_var"]))
    nlp.heading_limit = prob.objective.heading_sigma_max * model / core
    return model / core


def _meet_heading_limit(prob, nlps, best, runs, rounds=3):
    """Re-solve with a recalibrated model limit until the core meets ``heading_sigma_max``."""
    limit = prob.objective.heading_sigma_max
    report = []
    for _ in range(rounds):
        sch, _ = evaluation.exact_schedule(prob, best.axes, best.angles, best.dwells)
        core = float(covariance.predicted_attitude_sigma(prob, sch)[2])
        nlp = nlps[best.axes]
        report.append({"model_limit_arcsec": nlp.heading_limit / units.ARCSEC,
                       "core_heading_arcsec": core / units.ARCSEC})
        if core <= limit * (1 + 1e-9):
            break
        nlp.heading_limit *= limit / core * (1 - 1e-6)
        sol = _run(nlp, nlp.x_of(best.angles, best.dwells), "heading_limit_calibration", runs)
        if not (_usable(sol) and sol.status in status_mod.SUCCESS):
            break
        best = sol
    return best, report


# -- results -----------------------------------------------------------------------------
def _result(prob, state, status, message, schedule=None, terms=None, best=None, weights=None, href=1.0):
    """The one place a :class:`DesignResult` is assembled (its statistics with it)."""
    stats = SolverStats.collect(state["runs"], time.perf_counter() - state["t0"], starts=state["starts"],
                                sequences=state["sequences"], build_s=state["build_s"], convex=state["convex"],
                                certificate=message if status == "optimal" else None, details=state["details"])
    obj = prob.objective
    if schedule is None:
        objective = {"kind": obj.kind, "value": None, "terms": {} if terms is None else
                     evaluation.term_report(terms)}
        return DesignResult(status, message, None, {}, objective, stats, prob)
    value = evaluation.core_objective(weights, terms, href)
    objective = {"kind": obj.kind, "weights": weights, "terms": evaluation.term_report(terms),
                 "model_value": None if best is None else float(best.objective),
                 "heading_reference_arcsec": float(np.sqrt(href)) / units.ARCSEC if href != 1.0 else None}
    if obj.kind == "drift":
        objective["value"] = terms["r_general"]
    elif obj.kind == "heading":
        objective["value"] = terms["heading_sigma"] / units.ARCSEC
        objective["unit"] = "arcsec"
    elif obj.kind in ("observability", "drift_estimation"):
        objective["value"] = terms[obj.kind]
    else:
        objective["value"] = value
    groups = orientations.distinct_orientations(schedule)
    note = orientations.describe(groups, schedule.n_positions)
    if note:
        message = f"{message}; {note}"
    return DesignResult(status, message, schedule, metrics_mod.evaluate(prob, schedule), objective, stats, prob,
                        groups)


def _single_schedule(prob, weights, axes, state):
    """One position at a fixed angle: the family holds a single schedule."""
    schedule = Schedule.from_angles([prob.family.first_angle], [prob.alignment.fine_time], prob.mechanism, axes)
    terms = evaluation.core_terms(prob, schedule, **evaluation.needs(weights, prob))
    if not evaluation.core_feasible(prob, terms):
        return _result(prob, state, "infeasible", "the only schedule of the family (one position at the fixed "
                                                  "first angle) violates an epsilon constraint", terms=terms)
    href = evaluation.heading_reference_variance(prob) if "heading" in weights else 1.0
    return _result(prob, state, "optimal", "one position at the fixed first angle: the family holds this "
                                           "schedule only", schedule, terms, None, weights, href)


def _least(prob, term):
    """The best unconstrained design of a single term (to explain an infeasible epsilon constraint)."""
    free = prob.replace(objective=prob.objective.replace(drift_residual_max=None, heading_sigma_max=None,
                                                         kind=term))
    return design(free, progress=False)


def design(problem, positions=None, objective=None, ideal_rotations=False, starts=None, seed=None,
           axes_sequences=None, progress=None, min_time=None, heading_target=None):
    """Design the best schedule of a problem (see :mod:`schedopt.design`).

    Parameters
    ----------
    problem : Problem
        The problem to design for (site, attitude, IMU, filter, family, objective, solver).
    positions : int, optional
        Number of positions N (default ``family.positions``).
    objective : str or Objective, optional
        One of :data:`schedopt.spec.OBJECTIVES` (default the problem's).
    ideal_rotations : bool
        Treat rotations as instantaneous (the paper's model).
    starts : int, optional
        Seeded IPOPT starts per axis sequence (default ``solver.starts``).
    seed : int, optional
        Seed of the starts (default ``solver.seed``).
    axes_sequences : sequence of sequence of str, optional
        Axis sequences to try (default: every sequence, :func:`axis_sequences`).
    progress : bool or None
        Progress on stderr, one step per IPOPT start (:class:`schedopt._progress.Progress`):
        None automatic, True always, False never.
    min_time : bool, optional
        Design the shortest fine alignment (at most ``alignment.fine_time``) that meets
        ``heading_target`` (default ``objective.min_time``; :mod:`.scenarios`).
    heading_target : float, optional
        Heading 1-sigma target [rad] (default ``objective.heading_target``).

    Returns
    -------
    DesignResult
        Status, message, schedule, metrics, objective and solver statistics.

    Raises
    ------
    schedopt._interrupt.Interrupted
        When SIGINT or SIGTERM arrives (inside :func:`schedopt._interrupt.handling`).
    """
    prob = prepare(problem, positions, objective, ideal_rotations, starts, seed, min_time, heading_target)
    fam, obj = prob.family, prob.objective
    n = fam.positions
    t = prob.alignment.fine_time
    weights = objective_weights(obj)
    seqs = _check_sequences(prob, axes_sequences) if axes_sequences is not None else axis_sequences(fam)
    state = {"t0": time.perf_counter(), "runs": [], "starts": 0, "sequences": seqs, "build_s": 0.0,
             "convex": [], "details": {}}
    if n * fam.min_dwell > t * (1 + 1e-12):
        return _result(prob, state, "infeasible", f"the {n} dwells need at least {n} x {fam.min_dwell:g} s = "
                                                  f"{n * fam.min_dwell:g} s but the fine alignment lasts {t:g} s "
                                                  "(rotations not counted yet)")
    if obj.min_time:
        return scenarios_mod.design_min_time(prob, seqs, state, progress)
    if obj.kind in SCENARIO_OBJECTIVES:
        return scenarios_mod.design_scenarios(prob, seqs, state, progress)
    if n == 1 and fam.first_angle is not None:
        return _single_schedule(prob, weights, seqs[0], state)
    need = evaluation.needs(weights, prob)
    riccati = bool(set(weights) & set(RICCATI_TERMS)) or need["heading"]
    model = sy.RiccatiModel(prob) if riccati else None
    href = evaluation.heading_reference_variance(prob, model) if need["heading"] else 1.0
    rng = np.random.default_rng(prob.solver.seed)
    plan = []
    for seq in seqs:
        cs, rep = starts_mod.convex_starts(prob, seq, weights)
        state["convex"] += rep
        plan.append((seq, starts_mod.structured_starts(prob, seq) + cs
                     + starts_mod.random_starts(prob, seq, prob.solver.starts, rng)))
    state["starts"] = sum(len(p) for _, p in plan)
    runs = state["runs"]

    # The observability tie-break projects onto the optimal set with this programme
    # (tunable: scaled, with a proximal term) where its constraints are the projection's.
    # Its Hessian is dense either way, so the multi-start's runs are those of the plain
    # programme bit for bit. Not for drift: there the proximal diagonal would change the
    # Hessian's sparsity, hence the linear solver's pivoting and the rounding of every run.
    tunable = (set(weights) == {"observability"} and n >= 3 and obj.drift_residual_max is None
               and obj.heading_sigma_max is None)

    def make_nlp(seq, start_list):
        nlp = FamilyNLP(prob, seq, weights, drift_max=obj.drift_residual_max, heading_max=obj.heading_sigma_max,
                        heading_ref_var=href, model=model, tunable=tunable)
        state["build_s"] += nlp.build_s
        if obj.heading_sigma_max is not None:
            _calibrate_limit(prob, nlp, *start_list[0][:2])
        return nlp

    # The ranking on the analysis core (_rank_and_refine) evaluates every structured
    # start; a process of the multi-start that waits for the other evaluates them then.
    ranking = riccati and bool(set(weights) & set(RICCATI_TERMS))
    evaluate = evaluation.CoreEvaluator(prob, weights, href)
    idle = evaluation.Prefetch(evaluate, _structured_points(prob, plan)) if ranking else None
    with Progress(state["starts"], "design", enabled=progress, unit="start") as bar:
        nlps = _multistart(prob, plan, make_nlp, runs, bar, idle)
    note_parallel(state, nlps)
    good = [s for s in runs if _solved(s, capped_ok=riccati)]
    if not good:
        st, msg = status_mod.unsolved(prob, runs, lambda term: _least(prob, term))
        return _result(prob, state, st, msg)
    best = min(good, key=lambda s: s.objective)
    details = state["details"]
    if obj.heading_sigma_max is not None:
        best, details["heading_limit_calibration"] = _meet_heading_limit(prob, nlps, best, runs)
    if set(weights) == {"drift"} and n >= 3:
        best, details["tie_break"] = tie_break(prob, nlps, good, best, href, runs, _distinct, _usable, model)
        state["build_s"] += details["tie_break"].get("build_s", 0.0)
    elif set(weights) == {"observability"} and n >= 3:
        best, details["tie_break"] = tie_break(prob, nlps, good, best, href, runs, _distinct, _usable, model,
                                               kind="observability")
        if not details["tie_break"]["applied"]:
            def criterion(s):
                sch, _ = evaluation.exact_schedule(prob, s.axes, s.angles, s.dwells)
                return evaluation.core_terms(prob, sch, heading=False, observability=True)["observability"]
            best, rep = equal_optima(prob, good, best, _distinct, criterion,
                                     status_mod.OBSERVABILITY_CERTIFICATE_TOL * max(1.0, abs(best.objective)))
            if rep is not None:
                details["tie_break"].update(rep, applied=True)
        state["build_s"] += details["tie_break"].get("build_s", 0.0)
    if ranking:
        best, schedule, terms, details["refinement"] = _rank_and_refine(prob, nlps, good, best, evaluate, runs)
    else:
        schedule, _ = evaluation.exact_schedule(prob, best.axes, best.angles, best.dwells)
        terms = evaluation.core_terms(prob, schedule, **need)
    _, details["dwell_adjust_s"] = evaluation.exact_schedule(prob, best.axes, best.angles, best.dwells)
    if not evaluation.core_feasible(prob, terms):
        details["rejected_schedule"] = schedule.to_dict()
        return _result(prob, state, "failed", "the designer's model meets the epsilon constraints but the "
                                              "analysis core does not at the best schedule found "
                                              f"({evaluation.term_report(terms)})", terms=terms)
    if set(weights) <= {"drift", "observability"}:
        details["dwell_check"] = convex.dwell_check(prob, schedule, "drift" if "drift" in weights else "observability")
    st, msg = status_mod.certify(prob, weights, terms, best, good, runs)
    return _result(prob, state, st, msg, schedule, terms, best, weights, href)


def _structured_points(prob, plan):
    """The points of the structured starts that :func:`_rank_and_refine` evaluates.

    The first start of each structured origin (:data:`STRUCTURED_ORIGINS`) of every
    sequence, at the decision vector its run begins from (:func:`schedopt.design.nlp.start_point`).

    Returns
    -------
    list of (axes, angles, dwells)
        In plan order [rad, s].
    """
    out, seen = [], set()
    t = prob.alignment.fine_time
    for seq, start_list in plan:
        for angles, dwells, origin in start_list:
            if origin in STRUCTURED_ORIGINS and (tuple(seq), origin) not in seen:
                seen.add((tuple(seq), origin))
                x0 = start_point(prob, angles, dwells)
                out.append((tuple(seq), x0[:len(seq)], x0[len(seq):] * t))
    return out


def _rank_and_refine(prob, nlps, good, best, evaluate, runs):
    """Rank the best distinct local solutions with the analysis core and refine on it.

    Returns ``(local solution, schedule, core terms, report)`` of the best point.
    """
    ranked = []
    margin = RANK_MARGIN * max(1.0, abs(best.objective))
    near = [g for g in good if g is not best and g.objective <= best.objective + margin]
    for s in _distinct([best] + near, CORE_CANDIDATES):
        value = evaluate(s.axes, s.angles, s.dwells)
        if value[3]:
            ranked.append((value, s))
    # The deterministic starts (equal spacing, back-and-forth) as they are: where the model
    # departs from the core (Gauss-Markov biases folded into constants), a local optimum of
    # the model can be worse on the core than a standard plan, and the design must not be.
    seen = set()
    for s in runs:
        origin = s.origin.split(":")[0]
        if s.x0 is None or origin not in STRUCTURED_ORIGINS or (s.axes, origin) in seen:
            continue
        seen.add((s.axes, origin))
        n = len(s.axes)
        value = evaluate(s.axes, s.x0[:n], s.x0[n:] * prob.alignment.fine_time)
        if value[3]:
            start = dataclasses.replace(s, angles=s.x0[:n].copy(), dwells=s.x0[n:] * prob.alignment.fine_time,
                                        origin=s.origin.split(":")[0] + ":start")
            ranked.append((value, start))
    if not ranked:
        schedule, _ = evaluation.exact_schedule(prob, best.axes, best.angles, best.dwells)
        return best, schedule, evaluation.core_terms(prob, schedule, **evaluate.need), {"candidates": 0}
    ranked.sort(key=lambda c: c[0][0])
    todo = ranked[:REFINE_CANDIDATES]

    def refine(k):
        value, s = todo[k]
        nlp = nlps[s.axes]
        _, val, rep, more, accepted = evaluation.refine(nlp, nlp.x_of(s.angles, s.dwells), evaluate, start=value)
        rep["origin"] = s.origin
        return val, rep, more, accepted

    def wanted(first):
        # A further candidate is refined only where it may beat the refined best.
        val, rep = first[:2]
        gain = rep["objective_before"] - rep["objective_after"]
        return todo[1][0][0] <= val[0] + REFINE_GAIN_FACTOR * gain + 1e-8

    def ahead():
        # The second refinement, run ahead: its result and the core evaluations it made.
        before = len(evaluate.entries())
        return refine(1), evaluate.entries()[before:]

    report = {"candidates": len(ranked)}
    if len(todo) > 1 and _refine_ahead(prob):
        first, second, report["parallel"] = parallel.ahead(lambda: refine(0), ahead, wanted)
        done = [first]
        if second is not None:
            # The child's evaluations count as if made here after the first refinement's:
            # a point both made counts once.
            evaluate.merge(second[1])
            second[0][1]["core_evaluations"] = evaluate.evaluations
            done.append(second[0])
    else:
        done = [refine(0)]
        if len(todo) > 1 and wanted(done[0]):
            done.append(refine(1))
    out = None
    for (val, rep, more, accepted), (_, s) in zip(done, todo):
        runs.extend(more)
        if out is None or val[0] < out[1][0]:
            out = (accepted or s, val)
    sol, val = out
    report.update(refined=[d[1] for d in done], core_evaluations=evaluate.evaluations)
    return sol, val[1], val[2], report


def _refine_ahead(prob):
    """Whether a design refines its second candidate ahead, in a forked child, while the
    first is refined (:func:`schedopt.design.parallel.ahead`).

    Where the analysis core carries Gauss-Markov bias states, which the designer's model
    folds into constants, the model departs most from the core and a refinement makes
    the most core evaluations (each about 9 ms). On the shipped problems with such
    states, 5 of the 12 heading and drift-estimation designs refine a second candidate;
    in ``mems_north_finder`` at 2 positions that is 9 core evaluations and 3 corrected
    IPOPT runs (about 0.12 s). The child's start costs about 10 ms where it is not
    wanted. The design is the same either way.
    """
    return em.constants(prob).markov
