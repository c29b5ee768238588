"""Designs over a scenario set, and minimum-time designs.

Robust and expected heading (``objective.kind = "robust_heading"`` / ``"expected_heading"``)
    The scenarios of the problem's ``[uncertainty]`` section
    (:func:`schedopt.uncertainty.scenarios`; each a matched filter, its filter assuming
    its own values) share one schedule. ``robust_heading`` minimises the worst predicted
    heading 1-sigma over them in epigraph form (:class:`.scenario_nlp.ScenarioNLP`, mode
    ``worst``); ``expected_heading`` their mean (mode ``mean``), with every scenario in the
    programme. The worst case is solved by *constraint generation*: the epigraph holds the
    scenarios that are worst (on the analysis core) at the candidate plans; after each
    solve every scenario is evaluated on the core, the worst one joins the epigraph if it
    was not in it, and the programme is solved again. For any subset ``A`` of the scenarios
    ``min_x max_{s in A} sigma_s <= min_x max_s sigma_s``, so when the worst scenario at the
    solution is one of ``A`` the solution of the subset programme solves the whole one
    (to the extent the subset programme is solved: locally).
Minimum time (``objective.min_time``)
    The shortest fine alignment, at most ``alignment.fine_time``, whose predicted heading
    1-sigma meets ``objective.heading_target``: nominally (``heading``), in every scenario
    (``robust_heading``) or on their mean (``expected_heading``). The time is the
    programme's objective (mode ``time``): the dwells are free below the bound. First the
    best plan at the bound is designed; if it misses the target no shorter alignment can
    meet it and the result is ``infeasible`` with the best sigma reached. Otherwise the
    patterns of that plan, of the nominal design and of the standard plans are shortened
    on the core (:func:`schedopt.robust.plan_min_time`) and the programme starts from them.

Every candidate is ranked on the analysis core. The programme's model is within about
1e-3 of the core (:mod:`schedopt.symbolic`); for the fixed-time objectives the best
local solution is refined on the core with a linear correction of every scenario member
(value and gradient along the feasible directions, from forward differences of the core
minus the model, as :func:`schedopt.design.evaluation.refine` does for one objective),
for the minimum time with the values only (the core's heading sigma jumps at every
measurement instant, so its differences along a dwell are no gradient): the target
level of each member is calibrated until the core meets it. A minimum-time schedule that
ends between two measurements is shortened to the last one when the core still meets the
target (between measurements the heading sigma only grows). The returned plan is the
best on the core of: the refined solution, the nominal design, the standard plans and
the deterministic starts of the family (as they are, or shortened for the minimum time),
so it is never worse than any of them.

Status: ``locally_optimal`` (there is no global certificate for a heading objective;
the message says whether the worst case over every scenario is attained in the epigraph
set), ``infeasible`` with the reason, or ``failed``.

The result carries ``robustness`` (:attr:`schedopt.design.DesignResult.robustness`):
the heading 1-sigma of the designed plan, of the nominal design and of the standard plans
in every scenario with their regret (:func:`schedopt.robust.regret_table`), the scenarios
the epigraph held, for a minimum-time design the minimum time of every one of those
plans' patterns, and the sensitivities of the designed plan's nominal heading 1-sigma to every
uncertain parameter (:func:`schedopt.sensitivity.heading_sensitivities`; not for a filter with
Gauss-Markov states, whose sensitivities take seconds: the report has them).
"""

import time

import numpy as np

from .. import metrics as metrics_mod
from .. import robust as rb
from .. import symbolic as sy
from .. import units
from .._interrupt import check
from .._progress import Progress
from ..problem import ProblemError
from ..schedule import Schedule
from ..spec import SCENARIO_OBJECTIVES, SpecError
from ..uncertainty import nominal as nominal_scenario
from ..uncertainty import scenarios as scenario_set
from . import evaluation, orientations, starts as starts_mod
from . import status as status_mod
from .nlp import REFINE_RUN_ITER
from .result import DesignResult
from .scenario_nlp import ScenarioNLP
from .stats import SolverStats

#: Scenarios added to the epigraph per constraint-generation round (at most).
ADD_PER_ROUND = 2
#: Constraint-generation rounds (at most).
MAX_ROUNDS = 6
#: A scenario whose core log-variance is within this of the epigraph's worst counts as
#: attained by it [-] (1e-7 in sigma).
ATTAINED_TOL = 2e-7
#: Distinct local solutions of a round ranked on the core.
RANKED = 3
#: Core refinement iterations (fixed-time objectives) and calibration rounds (minimum time).
REFINE_ITERATIONS = 3
CALIBRATION_ROUNDS = 6
#: Refinement stops below this gain in the log objective [-] (1e-7 in sigma).
REFINE_TOL = 2e-7
REFINE_AGREEMENT = 0.1
#: Minimum-time calibration stops when the time changes by less than this [s].
TIME_TOL = 0.01


# -- set-up ---------------------------------------------------------------------------
class _Setup:
    """Scenarios, their problems and lazily built designer models of a design."""

    def __init__(self, prob, rule):
        self.prob = prob
        self.rule = rule
        self.nominal = nominal_scenario(prob).problem
        if rule == "nominal":
            self.scenarios = [nominal_scenario(prob)]
        else:
            if prob.uncertainty is None:
                raise ProblemError(prob.source or prob.name, "objective.kind",
                                   f"{prob.objective.heading_kind} needs an [uncertainty] section",
                                   "an [uncertainty] table with ranges, lists or scenarios; or kind = \"heading\"")
            self.scenarios = scenario_set(prob)
        self.problems = [s.problem for s in self.scenarios]
        self.href = evaluation.heading_reference_variance(self.nominal)
        self._models = {}

    def model(self, i):
        if i not in self._models:
            self._models[i] = sy.RiccatiModel(self.problems[i])
        return self._models[i]

    def members(self, idx):
        return [(self.problems[i], self.model(i)) for i in idx]

    def log_var(self, sigmas):
        return 2.0 * np.log(np.asarray(sigmas, dtype=float)) - np.log(self.href)


def _rule(prob):
    return rb.rule_of(prob.objective.heading_kind)


def _check_objective(prob):
    obj = prob.objective
    for key, value in (("heading_sigma_max", obj.heading_sigma_max), ("drift_residual_max", obj.drift_residual_max)):
        if value is not None:
            raise SpecError(f"objective.{key}", f"is not available with {obj.kind}"
                                                + (" and min_time" if obj.min_time else "")
                                                + "; remove it or design the heading objective")


class _Candidates:
    """Plans of the family evaluated on the core in every scenario (best first by the rule)."""

    def __init__(self, setup):
        self.setup = setup
        self.items = []

    def add(self, label, axes, schedule, sigmas=None):
        sig = rb.scenario_sigmas(self.setup.problems, schedule) if sigmas is None else np.asarray(sigmas)
        item = {"label": label, "axes": tuple(axes), "schedule": schedule, "sigmas": sig,
                "merit": rb.reduce(sig, self.setup.rule)}
        self.items.append(item)
        return item

    def best(self, feasible=None):
        pool = [c for c in self.items if feasible is None or feasible(c)]
        return min(pool, key=lambda c: c["merit"]) if pool else None


def _in_family(prob, schedule, seqs):
    """True when a schedule is a member of the family (axes, first angle, bounds, dwells)."""
    fam = prob.family
    if tuple(schedule.axes) not in {tuple(s) for s in seqs}:
        return False
    a = schedule.angles
    if np.any(a < fam.angle_min - 1e-12) or np.any(a > fam.angle_max + 1e-12):
        return False
    if fam.first_angle is not None and abs(a[0] - fam.first_angle) > 1e-12:
        return False
    return bool(np.all(schedule.dwells >= fam.min_dwell * (1 - 1e-12)))


def _nominal_design(prob, progress=False):
    """The heading design of the nominal problem (same family, rotations and starts)."""
    from .designer import design
    nom = prob.replace(uncertainty=None,
                       objective=prob.objective.replace(kind="heading", min_time=False, heading_target=None))
    return design(nom, progress=progress)


def _standard(prob):
    from .. import compare
    return compare.standard_plans(prob).plans


# -- the multi-start over an epigraph set --------------------------------------------------
def _start_plan(prob, seqs, extra, rng, first):
    plan = []
    for seq in seqs:
        sl = list(starts_mod.structured_starts(prob, seq))
        if first:
            cs, _ = starts_mod.convex_starts(prob, seq, {"heading": 1.0})
            sl += cs + starts_mod.random_starts(prob, seq, prob.solver.starts, rng)
        sl += [(e["schedule"].angles, e["schedule"].dwells, e["label"]) for e in extra if e["axes"] == seq]
        plan.append((seq, sl))
    return plan


def _search(prob, setup, seqs, idx, mode, extra, state, bar, rng, first):
    """Multi-start of the programme over the members ``idx``; returns ``(nlps, good)``."""
    from .designer import _multistart, _solved, note_parallel

    def make_nlp(seq, start_list):
        nlp = ScenarioNLP(prob, seq, setup.members(idx), mode, setup.href,
                          rule="mean" if setup.rule == "mean" else "worst")
        state["build_s"] += nlp.build_s
        return nlp

    plan = _start_plan(prob, seqs, extra, rng, first)
    state["starts"] += sum(len(p) for _, p in plan)
    before = len(state["runs"])
    nlps = _multistart(prob, plan, make_nlp, state["runs"], bar)
    note_parallel(state, nlps)
    good = [s for s in state["runs"][before:] if _solved(s, capped_ok=True)]
    return nlps, good


def _distinct(solutions, k):
    from .designer import _distinct as distinct
    return distinct(solutions, k)


# -- refinement on the core ---------------------------------------------------------------
def _directions(nlp, x2, fixed_time):
    """Feasible directions (2N, k) at ``x2`` and their steps: every free angle and every dwell
    (with a fixed time, every dwell but the longest, which takes up the time)."""
    from .evaluation import FD_ANGLE, FD_DWELL
    n = nlp.n
    grad = nlp.time_gradient(x2)
    slack = n + int(np.argmax(x2[n:2 * n])) if fixed_time else None
    cols, steps = [], []
    for i in range(2 * n):
        if i == slack or nlp.lbx2[i] == nlp.ubx2[i]:
            continue
        d = np.zeros(2 * n)
        d[i] = 1.0
        if slack is not None:
            d[slack] = -grad[i] / grad[slack]
        h = FD_ANGLE if i < n else FD_DWELL / nlp.total
        if np.any(x2 + h * d > nlp.ubx2) or np.any(x2 + h * d < nlp.lbx2):
            h = -h
        cols.append(d)
        steps.append(h)
    return np.array(cols).T, np.array(steps)


class _Core:
    """Analysis-core values of the programme's points, counted."""

    def __init__(self, prob, setup, fixed_time):
        self.prob, self.setup, self.fixed_time = prob, setup, fixed_time
        self.evaluations = 0

    def schedule(self, axes, angles, dwells):
        if self.fixed_time:
            return evaluation.exact_schedule(self.prob, axes, angles, dwells)[0]
        fam = self.prob.family
        a = np.clip(np.asarray(angles, dtype=float), fam.angle_min, fam.angle_max)
        if fam.first_angle is not None:
            a[0] = fam.first_angle
        d = np.maximum(np.asarray(dwells, dtype=float), fam.min_dwell)
        return Schedule.from_angles(a, d, self.prob.mechanism, axes)

    def members(self, idx, schedule):
        self.evaluations += len(idx)
        return self.setup.log_var(rb.scenario_sigmas([self.setup.problems[i] for i in idx], schedule))

    def all(self, schedule):
        self.evaluations += len(self.setup.problems)
        return rb.scenario_sigmas(self.setup.problems, schedule)


def _log_merit(setup, sigmas):
    """The rule's value of the scenario sigmas in the programme's log units."""
    if setup.rule == "mean":
        return float(np.log(np.mean(sigmas)) - 0.5 * np.log(setup.href))
    return float(setup.log_var([rb.reduce(sigmas, setup.rule)])[0])


def _refine(nlp, idx, sol, core, setup, runs, report):
    """Corrected refinement of a fixed-time local solution on the core (module docstring).

    Returns the candidate dict ``{"schedule", "sigmas", "axes", "x2"}`` of the best point.
    """
    n, t = nlp.n, nlp.total
    x2 = nlp.x2_of(sol.angles, sol.dwells)
    sch = core.schedule(nlp.axes, sol.angles, sol.dwells)
    sig = core.all(sch)
    cur = {"schedule": sch, "sigmas": sig, "axes": nlp.axes, "x2": x2, "merit": _log_merit(setup, sig)}
    trace = [cur["merit"]]
    for _ in range(REFINE_ITERATIONS):
        dirs, steps = _directions(nlp, x2, fixed_time=True)
        if dirs.size == 0:
            break
        c0 = core.members(idx, cur["schedule"])
        r0 = nlp.raw(x2)
        delta = np.empty((len(idx), len(steps)))
        for j, h in enumerate(steps):
            xp = x2 + h * dirs[:, j]
            cj = core.members(idx, core.schedule(nlp.axes, xp[:n], xp[n:] * t))
            delta[:, j] = ((cj - c0) - (nlp.raw(xp) - r0)) / h
        check()
        # Least-norm corrections: they leave the direction normal to the time row alone.
        lin = (dirs @ np.linalg.solve(dirs.T @ dirs, delta.T)).T
        nlp.set_corrections(lin, c0 - r0 - lin @ x2)
        predicted_from = nlp.evaluate(nlp.x_of(x2[:n], x2[n:] * t))[0]
        new = nlp.solve(nlp.x_of(x2[:n], x2[n:] * t), "core_refinement", max_iter=REFINE_RUN_ITER)
        check()
        runs.append(new)
        if not np.isfinite(new.objective) or new.violation > 1e-6:
            break
        sch = core.schedule(nlp.axes, new.angles, new.dwells)
        sig = core.all(sch)
        merit = _log_merit(setup, sig)
        if not merit < cur["merit"]:
            break
        gain = cur["merit"] - merit
        predicted = predicted_from - new.objective
        x2 = nlp.x2_of(new.angles, new.dwells)
        cur = {"schedule": sch, "sigmas": sig, "axes": nlp.axes, "x2": x2, "merit": merit}
        trace.append(merit)
        if gain < REFINE_TOL or abs(gain - predicted) <= REFINE_AGREEMENT * gain:
            break
    nlp.set_corrections()
    report.append({"axes": list(nlp.axes), "members": [setup.scenarios[i].name for i in idx],
                   "trace": trace, "core_evaluations": core.evaluations})
    return cur


# -- results -----------------------------------------------------------------------------
def _stats(state, certificate=None):
    return SolverStats.collect(state["runs"], time.perf_counter() - state["t0"], starts=state["starts"],
                               sequences=state["sequences"], build_s=state["build_s"], convex=state["convex"],
                               certificate=certificate, details=state["details"])


def _result(prob, state, status, message, schedule=None, objective=None, robustness=None, metrics_problem=None):
    objective = dict(objective or {"kind": prob.objective.kind, "value": None})
    if schedule is None:
        return DesignResult(status, message, None, {}, objective, _stats(state), prob, [], robustness or {})
    groups = orientations.distinct_orientations(schedule)
    note = orientations.describe(groups, schedule.n_positions)
    if note:
        message = f"{message}; {note}"
    mp = metrics_problem or prob.replace(uncertainty=None)
    return DesignResult(status, message, schedule, metrics_mod.evaluate(mp, schedule), objective, _stats(state),
                        prob, groups, robustness or {})


def _robustness(setup, designed, nominal_res, standard, extra=None):
    """The regret table of the designed plan, the nominal design and the standard plans."""
    plans = []
    if designed is not None:
        plans.append(("designed", "designed", designed["schedule"], designed["sigmas"]))
    if nominal_res is not None and nominal_res.schedule is not None:
        plans.append(("nominal design", "nominal", nominal_res.schedule))
    for p in standard:
        plans.append((p.name, "standard", p.schedule))
    out = rb.regret_table(setup.scenarios, plans)
    out["rule"] = setup.rule
    out.update(extra or {})
    out["sensitivities"] = _sensitivities(setup.prob, designed)
    return out


def _sensitivities(prob, designed):
    """Sensitivities of the designed plan to the uncertain keys (None without them).

    Left to :func:`schedopt.sensitivity.heading_sensitivities` (and the report) for a filter
    with Gauss-Markov states, whose full discretisation of every sub-step costs seconds.
    """
    from ..sensitivity import SENSITIVITY_KEYS, heading_sensitivities
    if prob.uncertainty is None or designed is None or prob.alignment.markov_states:
        return None
    keys = list(dict.fromkeys([k for k in prob.uncertainty.keys if k in SENSITIVITY_KEYS]
                              + [k for _, items in prob.uncertainty.scenarios for k, _ in items
                                 if k in SENSITIVITY_KEYS]))
    if not keys:
        return None
    return {"plan": "designed", **heading_sensitivities(prob, designed["schedule"], keys).to_dict()}


def _scenario_message(setup, idx, best, runs, good):
    worst = int(np.argmax(best["sigmas"]))
    held = ", ".join(setup.scenarios[i].name for i in idx)
    local = (f"best of {len(good)} local solutions from {len(runs)} IPOPT runs, refined on the analysis core; "
             "no global certificate exists for a heading objective")
    if setup.rule == "worst":
        at = "attained" if worst in idx else "NOT attained"
        return (f"worst case {best['sigmas'][worst] / units.ARCSEC:.6g} arcsec in {setup.scenarios[worst].name} "
                f"over {len(setup.scenarios)} scenarios ({at} by the epigraph's scenarios: {held}); {local}")
    return (f"mean {np.mean(best['sigmas']) / units.ARCSEC:.6g} arcsec over {len(setup.scenarios)} scenarios "
            f"(worst {best['sigmas'][worst] / units.ARCSEC:.6g} in {setup.scenarios[worst].name}); {local}")


# -- robust and expected heading at a fixed time ------------------------------------------
def _initial_set(setup, cands):
    """Scenarios worst at the best few candidates (the first epigraph set)."""
    idx = []
    for c in sorted(cands.items, key=lambda c: c["merit"])[:RANKED]:
        i = int(np.argmax(c["sigmas"]))
        if i not in idx:
            idx.append(i)
    return idx


def _fixed_time(prob, seqs, state, progress, nominal_res=None):
    """The robust or expected design at the problem's fine-alignment time.

    Returns ``(best candidate or None, setup, nominal result, standard plans, epigraph set, good runs)``.
    """
    setup = _Setup(prob, _rule(prob))
    rng = np.random.default_rng(prob.solver.seed)
    if nominal_res is None:
        nominal_res = _nominal_design(prob)
    standard = _standard(prob)
    cands = _Candidates(setup)
    if nominal_res.schedule is not None and _in_family(prob, nominal_res.schedule, seqs):
        cands.add("nominal_design", nominal_res.schedule.axes, nominal_res.schedule)
    for p in standard:
        if _in_family(prob, p.schedule, seqs):
            cands.add(f"standard {p.name}", p.schedule.axes, p.schedule)
    for seq in seqs:
        for a, d, o in starts_mod.structured_starts(prob, seq):
            cands.add(o, seq, evaluation.exact_schedule(prob, seq, a, d)[0])
    s_count = len(setup.scenarios)
    idx = list(range(s_count)) if setup.rule == "mean" else _initial_set(setup, cands)
    mode = "mean" if setup.rule == "mean" else "worst"
    details = state["details"]
    details["constraint_generation"] = rounds = []
    details["refinement"] = refinements = []
    core = _Core(prob, setup, fixed_time=True)
    good_all = []
    with Progress(None, f"{prob.objective.kind} design", enabled=progress, unit="start") as bar:
        for r in range(MAX_ROUNDS):
            extra = sorted(cands.items, key=lambda c: c["merit"])[:2]
            nlps, good = _search(prob, setup, seqs, idx, mode, extra, state, bar, rng, first=(r == 0))
            good_all += good
            ranked = []
            for s in _distinct(good, RANKED):
                sch = core.schedule(s.axes, s.angles, s.dwells)
                ranked.append((cands.add(f"round {r + 1}: {s.origin}", s.axes, sch), s))
            check()
            rec = {"round": r + 1, "members": [setup.scenarios[i].name for i in idx], "local_solutions": len(good)}
            rounds.append(rec)
            if not ranked:
                break
            top, sol = min(ranked, key=lambda c: c[0]["merit"])
            refined = _refine(nlps[sol.axes], idx, sol, core, setup, state["runs"], refinements)
            cands.add(f"round {r + 1}: refined", refined["axes"], refined["schedule"], refined["sigmas"])
            best = cands.best()
            rec["worst_scenario"] = setup.scenarios[int(np.argmax(refined["sigmas"]))].name
            rec["merit_arcsec"] = rb.reduce(refined["sigmas"], setup.rule) / units.ARCSEC
            if mode == "mean":
                break
            phi = setup.log_var(refined["sigmas"])
            held = phi[idx].max()
            new = [int(i) for i in np.argsort(-phi) if i not in idx and phi[i] > held + ATTAINED_TOL][:ADD_PER_ROUND]
            phi_b = setup.log_var(best["sigmas"])
            new_b = [int(i) for i in np.argsort(-phi_b) if i not in idx and i not in new
                     and phi_b[i] > phi_b[idx].max() + ATTAINED_TOL][:1]
            if not new and not new_b:
                break
            idx += new + new_b
    return cands.best(), setup, nominal_res, standard, idx, good_all


def design_scenarios(prob, seqs, state, progress=None):
    """``robust_heading`` or ``expected_heading`` design at a fixed alignment time (module docstring).

    Parameters
    ----------
    prob : Problem
        Prepared (:func:`schedopt.design.designer.prepare`), with an ``[uncertainty]`` section.
    seqs : list of tuple of str
        Axis sequences.
    state : dict
        The designer's bookkeeping (runs, timing, details).
    progress : bool or None
        Progress on stderr: None automatic, True always, False never.

    Returns
    -------
    DesignResult
        The design (``locally_optimal``, ``infeasible`` or ``failed``; ``optimal`` for a
        family of one schedule), with :attr:`DesignResult.robustness`.
    """
    _check_objective(prob)
    fam = prob.family
    if fam.positions == 1 and fam.first_angle is not None:
        setup = _Setup(prob, _rule(prob))
        sch = Schedule.from_angles([fam.first_angle], [prob.alignment.fine_time], prob.mechanism, [seqs[0][0]])
        designed = {"schedule": sch, "sigmas": rb.scenario_sigmas(setup.problems, sch)}
        rob = _robustness(setup, designed, None, _standard(prob))
        return _result(prob, state, "optimal", "one position at the fixed first angle: the family holds this "
                                               "schedule only", sch, _objective(prob, setup, designed), rob)
    best, setup, nominal_res, standard, idx, good = _fixed_time(prob, seqs, state, progress)
    if best is None:
        st, msg = status_mod.unsolved(prob, state["runs"], lambda term: None)
        return _result(prob, state, st, msg)
    msg = _scenario_message(setup, idx, best, state["runs"], good)
    from .designer import STRUCTURED_ORIGINS
    if best["label"] == "nominal_design" or best["label"].startswith("standard") or best["label"] in STRUCTURED_ORIGINS:
        msg += f"; the best plan on the core is the {best['label'].replace('_', ' ')}"
    rob = _robustness(setup, best, nominal_res, standard,
                      {"epigraph_scenarios": [setup.scenarios[i].name for i in idx]} if setup.rule == "worst" else {})
    return _result(prob, state, "locally_optimal", msg, best["schedule"], _objective(prob, setup, best), rob)


def _objective(prob, setup, best):
    sig = best["sigmas"]
    worst = int(np.argmax(sig))
    value = rb.reduce(sig, setup.rule) / units.ARCSEC
    return {"kind": prob.objective.kind, "value": value, "unit": "arcsec",
            "worst_arcsec": float(sig.max() / units.ARCSEC), "worst_scenario": setup.scenarios[worst].name,
            "mean_arcsec": float(sig.mean() / units.ARCSEC), "scenarios": len(setup.scenarios),
            "terms": {"heading_sigma_arcsec": value}}


# -- minimum time -------------------------------------------------------------------------
def _feasible(setup, sigmas, target):
    return rb.reduce(sigmas, setup.rule) <= target * (1 + rb.TARGET_RTOL)


def _at_instant(prob, setup, core, schedule, total):
    """The schedule with its last dwell changed so that it ends at ``total`` [s], evaluated
    on the core (None when the dwell would fall below the minimum)."""
    d = np.array(schedule.dwells, dtype=float)
    d[-1] += total - schedule.total
    if d[-1] < prob.family.min_dwell * (1 - 1e-12):
        return None
    new = Schedule.from_angles(schedule.angles, d, schedule.mechanism, schedule.axes)
    return {"schedule": new, "sigmas": core.all(new), "axes": tuple(schedule.axes)}


def _instants(prob, setup, core, schedule, target):
    """Core-feasible versions of a schedule ended at the measurement instants just before and
    just after its end (the heading 1-sigma falls only at a measurement)."""
    dt = 1.0 / prob.alignment.measurement_rate
    k = schedule.total / dt
    out = []
    for m in sorted({int(np.floor(k + 1e-9)), int(np.ceil(k - 1e-9))}):
        if m * dt > prob.alignment.fine_time * (1 + 1e-12) or m < 1:
            continue
        c = _at_instant(prob, setup, core, schedule, m * dt)
        if c is not None and _feasible(setup, c["sigmas"], target):
            out.append(c)
            break
    return out


def _calibrate(nlp, idx, sol, core, setup, target, runs, report):
    """Minimum-time calibration: each member's level matched to the core at the point, re-solved
    until the time settles.

    Returns
    -------
    points : list of dict
        The core-feasible points found (candidate dicts): the calibrated points and their
        ends at the neighbouring measurement instants.
    violators : list of int
        Scenarios outside the members that miss the target where the members meet it.
    """
    out, violators = [], []
    n = nlp.n
    prob = nlp.problem
    x2 = nlp.x2_of(sol.angles, sol.dwells)
    offset = np.zeros(len(idx))
    trace = []
    last = None
    for _ in range(CALIBRATION_ROUNDS):
        sch = core.schedule(nlp.axes, x2[:n], x2[n:] * nlp.total)
        sig = core.all(sch)
        trace.append({"total_s": float(sch.total), "heading_sigma_arcsec": rb.reduce(sig, setup.rule) / units.ARCSEC})
        met = _feasible(setup, sig, target)
        if met:
            out.append({"schedule": sch, "sigmas": sig, "axes": nlp.axes})
        elif setup.rule == "worst" and np.all(sig[idx] <= target * (1 + rb.TARGET_RTOL)):
            violators += [int(i) for i in np.flatnonzero(sig > target * (1 + rb.TARGET_RTOL)) if i not in idx]
        ends = _instants(prob, setup, core, sch, target)
        out += ends
        # Missed here but met at the next measurement: the time of this pattern is found
        # (the sigma falls only at a measurement, the calibration would creep towards it).
        if (ends and not met) or (last is not None and abs(sch.total - last) < TIME_TOL):
            break
        last = sch.total
        offset = offset + (setup.log_var(sig[idx]) - nlp.phi(x2))
        nlp.set_corrections(None, offset)
        new = nlp.solve(x2, "time_calibration", max_iter=REFINE_RUN_ITER)
        check()
        runs.append(new)
        if not np.isfinite(new.objective) or new.violation > 1e-6:
            break
        x2 = nlp.x2_of(new.angles, new.dwells)
    nlp.set_corrections()
    report.append({"axes": list(nlp.axes), "members": [setup.scenarios[i].name for i in idx], "trace": trace})
    return out, sorted(set(violators))


def design_min_time(prob, seqs, state, progress=None):
    """Minimum-time design (module docstring).

    Parameters
    ----------
    prob : Problem
        Prepared, with ``objective.min_time`` and ``objective.heading_target``.
    seqs : list of tuple of str
        Axis sequences.
    state : dict
        The designer's bookkeeping (runs, timing, details).
    progress : bool or None
        Progress on stderr: None automatic, True always, False never.

    Returns
    -------
    DesignResult
        The schedule's total is the minimum time; ``problem.alignment.fine_time`` is set
        to it and ``objective["time_bound_s"]`` keeps the bound.
    """
    _check_objective(prob)
    obj = prob.objective
    kind = obj.heading_kind
    target = obj.heading_target
    bound = prob.alignment.fine_time
    at_bound = prob.replace(objective=obj.replace(kind=kind, min_time=False, heading_target=None))
    details = state["details"]
    # The best plan at the bound: no shorter alignment meets a target that it misses.
    if kind in SCENARIO_OBJECTIVES:
        best_b, setup, nominal_res, standard, _, _ = _fixed_time(at_bound, seqs, state, progress)
    else:
        nominal_res = _nominal_design(at_bound, progress)
        setup = _Setup(prob, "nominal")
        standard = _standard(prob)
        best_b = None
        if nominal_res.schedule is not None:
            best_b = {"schedule": nominal_res.schedule, "axes": tuple(nominal_res.schedule.axes),
                      "sigmas": rb.scenario_sigmas(setup.problems, nominal_res.schedule)}
        details["design_at_bound"] = {"status": nominal_res.status, "runs": nominal_res.solver["ipopt_runs"]}
    objective = {"kind": obj.kind, "min_time": True, "heading_kind": kind, "rule": setup.rule,
                 "heading_target_arcsec": target / units.ARCSEC, "time_bound_s": bound, "value": None, "unit": "s"}
    if best_b is None:
        return _result(prob, state, "failed", "the heading design at the time bound found no schedule",
                       objective=objective)
    reach = rb.reduce(best_b["sigmas"], setup.rule)
    objective["best_at_bound_arcsec"] = reach / units.ARCSEC
    if reach > target * (1 + rb.TARGET_RTOL):
        details["best_at_bound"] = best_b["schedule"].to_dict()
        rob = _robustness(setup, best_b, nominal_res, standard)
        return _result(prob, state, "infeasible",
                       f"no fine alignment up to alignment.fine_s = {bound:g} s meets the heading target "
                       f"{target / units.ARCSEC:.6g} arcsec: the best {_rule_words(setup.rule)} heading 1-sigma "
                       f"the designer reaches in {bound:g} s is {reach / units.ARCSEC:.6g} arcsec",
                       objective=objective, robustness=rob)
    dt = 1.0 / prob.alignment.measurement_rate
    core = _Core(prob, setup, fixed_time=False)
    cands = _Candidates(setup)

    plans_min = {}

    def shortened(label, schedule, key=None):
        res = rb.plan_min_time(setup.problems, schedule, target, setup.rule, bound, prob.family.min_dwell, dt)
        core.evaluations += res["evaluations"] * len(setup.problems)
        if key is not None:
            plans_min[key] = res
        if not res["feasible"] or not _in_family(prob, schedule, seqs):
            return None
        return cands.add(label, schedule.axes, rb.scaled_schedule(schedule, res["min_time_s"]))

    if _in_family(prob, best_b["schedule"], seqs):
        shortened("design at the bound", best_b["schedule"])
    if nominal_res.schedule is not None:
        shortened("nominal design", nominal_res.schedule, "nominal design")
    for p in standard:
        shortened(f"standard {p.name}", p.schedule, p.name)
    for seq in seqs:
        for a, d, o in starts_mod.structured_starts(prob, seq):
            shortened(o, evaluation.exact_schedule(prob, seq, a, d)[0])
    feasible = lambda c: _feasible(setup, c["sigmas"], target)  # noqa: E731
    level = float(np.log(target ** 2 / setup.href))
    details["calibration"] = calib = []
    details["constraint_generation"] = rounds = []
    idx = list(range(len(setup.problems))) if setup.rule == "mean" else \
        sorted({int(np.argmax(c["sigmas"])) for c in sorted(cands.items, key=lambda c: c["schedule"].total)[:RANKED]})
    from .designer import _multistart, note_parallel
    with Progress(None, "minimum-time design", enabled=progress, unit="start") as bar:
        for r in range(MAX_ROUNDS):
            members = setup.members(idx)

            def make_nlp(seq, start_list):
                nlp = ScenarioNLP(prob, seq, members, "time", setup.href,
                                  rule="mean" if setup.rule == "mean" else "worst")
                nlp.level = level
                state["build_s"] += nlp.build_s
                return nlp

            plan = [(seq, [(c["schedule"].angles, c["schedule"].dwells, c["label"]) for c in
                           sorted(cands.items, key=lambda c: c["schedule"].total) if c["axes"] == seq][:4])
                    for seq in seqs]
            plan = [(seq, sl) for seq, sl in plan if sl]
            if not plan:
                break
            state["starts"] += sum(len(sl) for _, sl in plan)
            before = len(state["runs"])
            nlps = _multistart(prob, plan, make_nlp, state["runs"], bar)
            note_parallel(state, nlps)
            good = [s for s in state["runs"][before:] if np.isfinite(s.objective) and s.violation <= 1e-6]
            new = []
            for s in _distinct(good, 2):
                pts, missed = _calibrate(nlps[s.axes], idx, s, core, setup, target, state["runs"], calib)
                for c in pts:
                    cands.add(f"round {r + 1}: calibrated", c["axes"], c["schedule"], c["sigmas"])
                new += [i for i in missed if i not in new]
            check()
            rounds.append({"round": r + 1, "members": [setup.scenarios[i].name for i in idx],
                           "missed_by": [setup.scenarios[i].name for i in new]})
            # Scenarios that miss the target where the members meet it join the set.
            if setup.rule != "worst" or not new:
                break
            idx += new[:ADD_PER_ROUND]
    if not any(feasible(c) for c in cands.items):
        return _result(prob, state, "failed", "no shortened or calibrated plan met the target on the analysis core",
                       objective=objective)
    best = min((c for c in cands.items if feasible(c)), key=lambda c: c["schedule"].total)
    sch = best["schedule"]
    # The designed time is the schedule's own duration, to the last bit: the objective, the
    # report and the designed problem's fine_time agree with the schedule's total_s.
    t_star = float(sch.total)
    value = rb.reduce(best["sigmas"], setup.rule)
    objective.update(value=t_star, heading_sigma_arcsec=value / units.ARCSEC,
                     worst_arcsec=float(best["sigmas"].max() / units.ARCSEC),
                     terms={"heading_sigma_arcsec": value / units.ARCSEC, "min_time_s": t_star})
    designed = {"schedule": sch, "sigmas": best["sigmas"]}
    rob = _robustness(setup, designed, nominal_res, standard,
                      {"min_time": {"target_arcsec": target / units.ARCSEC, "designed_s": t_star,
                                    "plans": plans_min}})
    if setup.rule == "worst":
        rob["epigraph_scenarios"] = [setup.scenarios[i].name for i in idx]
    designed_prob = prob.replace(alignment=prob.alignment.replace(fine_time=t_star))
    origin = best["label"]
    msg = (f"shortest fine alignment found: {t_star:.6g} s (bound {bound:g} s) with a {_rule_words(setup.rule)} "
           f"heading 1-sigma of {value / units.ARCSEC:.6g} arcsec <= target {target / units.ARCSEC:.6g} arcsec "
           f"on the analysis core ({origin}); best of the calibrated local solutions and the shortened standard "
           "plans, no global certificate")
    return _result(designed_prob, state, "locally_optimal", msg, sch, objective, rob)


def _rule_words(rule):
    return {"nominal": "nominal", "worst": "worst-case", "mean": "mean"}[rule]
