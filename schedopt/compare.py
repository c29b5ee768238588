"""Plans and their comparison table.

A *plan* is a named schedule together with the problem it is evaluated under.
:func:`collect_plans` gathers the plans a comparison usually wants:

* the standard references of the literature, built for the problem's fine
  alignment time and mechanism (:func:`standard_plans`): ``0/180``,
  ``0/120/240``, ``0/180/0`` and ``0/90/180/270`` about the first mechanism axis,
  and the dual-axis three-position plan ``z0/z180/x90`` when the mechanism has both
  a ``z`` and an ``x`` gimbal (otherwise it is listed as skipped, with the reason);
  every position dwells equally long, the dwells filling the fine alignment time
  less the rotation time;
* the problem's own ``[reference]`` plan;
* designed plans, one per requested number of positions
  (:func:`schedopt.design.design`);
* extra plans from files (:func:`plans_from_file`): a schedule JSON is evaluated
  under the main problem (its rotations timed with the mechanism stored in the
  file, the main problem's when the file stores none), a problem TOML contributes
  its own reference plan evaluated under *its own* problem, labelled
  ``"<problem name>: <plan name>"``.

:func:`compare` evaluates every plan (:func:`schedopt.metrics.evaluate`,
optionally a Monte Carlo run of :func:`schedopt.sim.simulate`) into one row of
JSON-ready numbers in engineering units (see :data:`ROW_KEYS`) and ranks the rows
by any numeric column (:func:`sort_rows`).

Robustness. Where the problem has an ``[uncertainty]`` section (or a heading target,
``objective.heading_target_arcsec``), :func:`compare` adds a robustness section
(:func:`robustness`): the predicted heading 1-sigma of every plan in every scenario (each a
matched filter) and its regret (the sigma over the least any plan of the comparison reaches
in that scenario, :func:`schedopt.robust.regret_table`), the minimum time of every plan's
pattern for the target (:func:`schedopt.robust.plan_min_time`) and the sensitivities of the
most robust plan to every uncertain parameter (:func:`schedopt.sensitivity.heading_sensitivities`);
the rows gain ``worst_heading_arcsec``, ``mean_heading_arcsec``, ``worst_regret`` and
``min_time_s``.

Monte Carlo numbers come with their 95 % intervals (:mod:`schedopt.stats`): the
t interval of the mean heading error and the chi-square interval of the heading
1-sigma about the truth, which the RMS and the paper's ``sqrt(sum e^2 / (n - 1))``
both estimate. :func:`mark_best` names the plan with the smallest Monte Carlo
heading RMS and marks every plan whose RMS the F test of
:func:`schedopt.stats.mean_square_test` cannot tell from it at 95 %.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import stats, units, validity
from .metrics import evaluate
from .problem import ProblemError, load_problem, load_schedule_file, reference_schedule
from .schedule import Schedule

#: Keys of a comparison row, in table order; nested keys are dotted.
ROW_KEYS = ("name", "source", "problem", "positions", "angles_deg", "axes", "dwells_s", "rotation_s",
            "total_s", "horizontal_drift_residual", "observability_rank", "n_states",
            "min_observability_degree", "weakest_state", "predicted_sigma_arcsec.heading",
            "predicted_sigma_arcsec.pitch", "predicted_sigma_arcsec.roll", "mc_runs", "mc_seed",
            "mc_heading_mean_arcsec", "mc_heading_rms_arcsec", "mc_heading_one_sigma_arcsec",
            "mc_heading_mean_ci95_arcsec", "mc_heading_rms_ci95_arcsec", "mc_heading_one_sigma_ci95_arcsec",
            "mc_heading_best_plan", "mc_heading_f_test_p", "mc_heading_not_distinguishable_from_best",
            "design_status", "worst_heading_arcsec", "mean_heading_arcsec", "worst_regret", "min_time_s")

#: Row keys that hold numbers, the ones a comparison can be ranked by.
NUMERIC_KEYS = ("positions", "rotation_s", "total_s", "horizontal_drift_residual", "observability_rank", "n_states",
                "min_observability_degree", "predicted_sigma_arcsec.heading", "predicted_sigma_arcsec.pitch",
                "predicted_sigma_arcsec.roll", "mc_runs", "mc_seed", "mc_heading_mean_arcsec", "mc_heading_rms_arcsec",
                "mc_heading_one_sigma_arcsec", "worst_heading_arcsec", "mean_heading_arcsec", "worst_regret",
                "min_time_s")
#: Row keys of the robustness section (present only where the comparison has one).
ROBUST_KEYS = ("worst_heading_arcsec", "mean_heading_arcsec", "worst_regret", "min_time_s")

#: Plan sources (``row["source"]``).
SOURCES = ("standard", "reference", "designed", "schedule", "problem")

#: Standard single-axis references: name -> index angles [deg].
STANDARD_ANGLES_DEG = {"0/180": (0.0, 180.0), "0/120/240": (0.0, 120.0, 240.0),
                       "0/180/0": (0.0, 180.0, 0.0), "0/90/180/270": (0.0, 90.0, 180.0, 270.0)}
#: The dual-axis three-position reference: (axis, angle [deg]) per position.
DUAL_AXIS_PLAN = (("z", 0.0), ("z", 180.0), ("x", 90.0))
DUAL_AXIS_NAME = "z0/z180/x90"

#: Designed plans included by default: numbers of positions.
DEFAULT_DESIGN_POSITIONS = (2, 3)


@dataclass
class Plan:
    """A named schedule and the problem it is evaluated under.

    Parameters
    ----------
    name : str
        Label, unique within a comparison.
    schedule : Schedule
        The rotation schedule (angles [rad], dwells [s], rotations).
    problem : Problem
        The problem whose site, attitude, IMU and filter evaluate the schedule.
    source : str
        One of :data:`SOURCES`.
    origin : str, optional
        Where it came from (file path, or a short note).
    design : object or None, optional
        The :class:`schedopt.design.DesignResult` of a designed plan.
    """

    name: str
    schedule: Schedule
    problem: object
    source: str
    origin: str = ""
    design: object = None


@dataclass
class PlanSet:
    """Plans gathered by :func:`collect_plans` and the ones left out.

    Parameters
    ----------
    plans : list of Plan, optional
        The plans, in comparison order (default: none).
    skipped : list of dict, optional
        ``{"name", "source", "reason"}`` for every plan that was asked for but not
        built (mechanism without the axis, no time left to dwell, a failed design...).
    """

    plans: list = field(default_factory=list)
    skipped: list = field(default_factory=list)

    def extend(self, other):
        """Append the plans and skipped entries of another :class:`PlanSet`.

        Parameters
        ----------
        other : PlanSet
            The set whose plans and skipped entries are appended (in place).

        Returns
        -------
        PlanSet
            This set, extended.
        """
        self.plans.extend(other.plans)
        self.skipped.extend(other.skipped)
        return self


def _mechanism(problem, ideal_rotations):
    return problem.mechanism.replace(ideal=True) if ideal_rotations else problem.mechanism


def _within_bounds(problem, schedule):
    fa = problem.family
    return all(fa.angle_min - 1e-12 <= p.angle <= fa.angle_max + 1e-12 for p in schedule.positions)


def equal_dwell_schedule(problem, angles, axes, ideal_rotations=False):
    """Schedule visiting ``angles`` with equal dwells that fill the fine alignment.

    Parameters
    ----------
    problem : Problem
        Its fine-alignment time and mechanism (rotation limits) set the dwells.
    angles : sequence of float
        Index angles [rad].
    axes : sequence of str
        Gimbal axis of every position.
    ideal_rotations : bool
        Instantaneous rotations instead of the mechanism's limits.

    Returns
    -------
    Schedule
        Dwells ``(fine_time - rotation_time) / N`` [s] each.

    Raises
    ------
    ProblemError
        If the rotations leave no time to dwell.
    """
    mech = _mechanism(problem, ideal_rotations)
    n = len(angles)
    probe = Schedule.from_angles(angles, [0.0] * n, mech, axes)
    dwell = (problem.alignment.fine_time - probe.rotation_time) / n
    if dwell <= 0.0:
        raise ProblemError(problem.source or problem.name, "alignment.fine_s",
                           f"the rotations take {probe.rotation_time:.6g} s, no time is left to dwell",
                           f"fine_s > {probe.rotation_time:.6g} s")
    return Schedule.from_angles(angles, [dwell] * n, mech, axes)


def standard_plans(problem, ideal_rotations=False):
    """The standard reference plans for a problem.

    Parameters
    ----------
    problem : Problem
        The problem the plans are built for and evaluated under.
    ideal_rotations : bool
        Instantaneous rotations.

    Returns
    -------
    PlanSet
        The single-axis references of :data:`STANDARD_ANGLES_DEG` about the first
        mechanism axis and, with a ``z`` and an ``x`` gimbal, :data:`DUAL_AXIS_PLAN`.
        A plan whose angles fall outside the family's angle bounds, or whose rotations
        leave no time to dwell, is skipped with the reason.
    """
    out = PlanSet()
    axis = problem.mechanism.axes[0]
    candidates = [(name if axis == "z" else f"{axis}:{name}", [a * units.DEG for a in ang], [axis] * len(ang))
                  for name, ang in STANDARD_ANGLES_DEG.items()]
    dual_axes = [a for a, _ in DUAL_AXIS_PLAN]
    if all(a in problem.mechanism.axes for a in dual_axes):
        candidates.append((DUAL_AXIS_NAME, [x * units.DEG for _, x in DUAL_AXIS_PLAN], dual_axes))
    else:
        axes = list(problem.mechanism.axes)
        out.skipped.append({"name": DUAL_AXIS_NAME, "source": "standard",
                            "reason": f"the mechanism has no x gimbal (mechanism.axes = {axes})"})
    for name, angles, axes in candidates:
        try:
            sched = equal_dwell_schedule(problem, angles, axes, ideal_rotations)
        except ProblemError as e:
            out.skipped.append({"name": name, "source": "standard", "reason": e.message})
            continue
        if not _within_bounds(problem, sched):
            fa = problem.family
            out.skipped.append({"name": name, "source": "standard",
                                "reason": f"angles outside the family bounds [{fa.angle_min / units.DEG:g}, "
                                          f"{fa.angle_max / units.DEG:g}] deg"})
            continue
        out.plans.append(Plan(name, sched, problem, "standard", "standard reference"))
    return out


def reference_name(problem):
    """Name of the problem's ``[reference]`` plan: ``reference.name`` of its file, else ``"reference"``.

    Parameters
    ----------
    problem : Problem
        The problem.

    Returns
    -------
    str
        The plan name.
    """
    return problem.reference.name if problem.reference is not None else "reference"


def reference_plan(problem, ideal_rotations=False, label=None, source="reference"):
    """The problem's ``[reference]`` plan, or None if it has none.

    Parameters
    ----------
    problem : Problem
        The problem whose ``[reference]`` plan is built and which evaluates it.
    ideal_rotations : bool
        Instantaneous rotations (False: the problem's ``mechanism.ideal``).
    label : str, optional
        Plan name (default :func:`reference_name`).
    source : str
        Row source, ``"reference"`` or ``"problem"``.

    Returns
    -------
    Plan or None
        The plan (origin: the problem's source file), None without a ``[reference]``
        section.
    """
    sched = reference_schedule(problem, ideal=True if ideal_rotations else None)
    if sched is None:
        return None
    return Plan(label or reference_name(problem), sched, problem, source, problem.source)


def designed_plans(problem, positions=DEFAULT_DESIGN_POSITIONS, ideal_rotations=False, seed=None, progress=None):
    """Designed plans, one per number of positions.

    Parameters
    ----------
    problem : Problem
        The problem designed for; the plans are evaluated under it.
    positions : sequence of int
        Numbers of positions to design for.
    ideal_rotations : bool
        Instantaneous rotations in every design.
    seed : int, optional
        Seed of the designer's starts (default: the problem's ``solver.seed``).
    progress : bool or None
        Progress of every design (:mod:`schedopt._progress`).

    Returns
    -------
    PlanSet
        A design that ends without a schedule is skipped with its solver status and
        message; it is never shown as a result.
    """
    out = PlanSet()
    if not positions:
        return out
    try:
        from .design import design
    except ImportError as e:
        for n in positions:
            out.skipped.append({"name": f"designed {n}-position", "source": "designed",
                                "reason": f"the designer is not available ({e})"})
        return out
    for n in positions:
        name = f"designed {n}-position"
        res = design(problem, positions=int(n), ideal_rotations=ideal_rotations, seed=seed, progress=progress)
        if getattr(res, "schedule", None) is None:
            out.skipped.append({"name": name, "source": "designed",
                                "reason": f"design failed: {res.status}: {res.message}"})
            continue
        out.plans.append(Plan(name, res.schedule, problem, "designed", f"design(positions={n})", res))
    return out


def _check_fits(problem, schedule, path):
    fine = problem.alignment.fine_time
    if schedule.total > fine * (1 + 1e-9) + 1e-9:
        raise ProblemError(str(path), "(schedule)",
                           f"the schedule needs {schedule.total:.6g} s (rotations {schedule.rotation_time:.6g} s) "
                           f"but the fine alignment of {problem.name!r} lasts {fine:.6g} s",
                           "dwells plus rotation times <= alignment.fine_s (try --ideal-rotations for a plan "
                           "designed with instantaneous rotations)")


def _is_json(path):
    if path.suffix.lower() == ".json":
        return True
    if path.suffix.lower() == ".toml":
        return False
    try:
        json.loads(path.read_text(encoding="utf-8"))
        return True
    except (OSError, UnicodeDecodeError, ValueError):
        return False


def plans_from_file(problem, path, ideal_rotations=False):
    """Plan(s) named by an extra file of a comparison.

    Parameters
    ----------
    problem : Problem
        The main problem.
    path : str or Path
        A schedule JSON (``.json``; a design result with a ``schedule`` key works too),
        evaluated under ``problem`` with the mechanism stored in the file (``problem``'s
        when it stores none), or a problem TOML, whose ``[reference]`` plan is
        evaluated under that problem.
    ideal_rotations : bool
        Instantaneous rotations (a schedule JSON: instead of its stored mechanism).

    Returns
    -------
    PlanSet
        One plan, named after the file stem (schedule) or ``"<problem name>: <plan name>"``.

    Raises
    ------
    ProblemError
        Unreadable file, a problem without a reference plan, or a schedule longer than
        the fine alignment.
    """
    path = Path(path)
    if _is_json(path):
        sched = load_schedule_file(problem, path, ideal_rotations)
        _check_fits(problem, sched, path)
        return PlanSet([Plan(path.stem, sched, problem, "schedule", str(path))])
    other = load_problem(path)
    plan = reference_plan(other, ideal_rotations, source="problem")
    if plan is None:
        raise ProblemError(str(path), "reference", "the problem has no [reference] plan to compare",
                           "a problem file with a [reference] table, or a schedule JSON")
    plan.name = f"{other.name}: {plan.name}"
    return PlanSet([plan])


def _unique_names(plans):
    """Make names unique: a repeated name gets its source, then a number, appended."""
    taken = set()
    for p in plans:
        name = p.name
        if name in taken:
            name = f"{p.name} ({p.source})"
            k = 2
            while name in taken:
                name = f"{p.name} ({p.source} {k})"
                k += 1
        p.name = name
        taken.add(name)


def _same_schedule(a, b):
    return a.axes == b.axes and np.allclose(a.angles, b.angles, rtol=0, atol=1e-9) \
        and np.allclose(a.dwells, b.dwells, rtol=0, atol=1e-9) and a.mechanism == b.mechanism


def collect_plans(problem, files=(), design_positions=DEFAULT_DESIGN_POSITIONS, standard=True, reference=True,
                  ideal_rotations=False, seed=None, progress=None):
    """Gather the plans of a comparison (see the module docstring).

    Parameters
    ----------
    problem : Problem
        The main problem.
    files : sequence of str or Path
        Extra schedule JSON or problem TOML files (:func:`plans_from_file`).
    design_positions : sequence of int
        Designed plans to include; empty for none.
    standard, reference : bool
        Include the standard references / the problem's own reference plan.
    ideal_rotations : bool
        Instantaneous rotations in every plan built here.
    seed : int, optional
        Designer seed.
    progress : bool or None
        Progress of the designs (:mod:`schedopt._progress`).

    Returns
    -------
    PlanSet
        In the order reference, standard, designed, files. A standard plan identical
        to the problem's reference plan is skipped as a duplicate; names are made unique.
    """
    out = PlanSet()
    ref = reference_plan(problem, ideal_rotations) if reference else None
    if ref is not None:
        out.plans.append(ref)
    if standard:
        std = standard_plans(problem, ideal_rotations)
        for p in std.plans:
            if ref is not None and _same_schedule(p.schedule, ref.schedule):
                out.skipped.append({"name": p.name, "source": "standard",
                                    "reason": f"same schedule as the reference plan {ref.name!r}"})
            else:
                out.plans.append(p)
        out.skipped.extend(std.skipped)
    out.extend(designed_plans(problem, design_positions, ideal_rotations, seed, progress))
    for f in files:
        out.extend(plans_from_file(problem, f, ideal_rotations))
    _unique_names(out.plans)
    return out


# -- evaluation ------------------------------------------------------------------------
@dataclass
class PlanResult:
    """One evaluated plan.

    Parameters
    ----------
    plan : Plan
        The plan evaluated.
    metrics : dict
        :func:`schedopt.metrics.evaluate` output.
    simulation : object or None, optional
        :class:`schedopt.sim.SimulationResult` when simulated.
    row : dict, optional
        The comparison row (see :func:`plan_row`).
    """

    plan: Plan
    metrics: dict
    simulation: object = None
    row: dict = None


@dataclass
class Comparison:
    """Rows of a comparison, ranked.

    Parameters
    ----------
    problem : Problem
        The main problem.
    results : list of PlanResult
        In row order.
    skipped : list of dict, optional
        Plans left out, with the reason.
    sort : dict or None, optional
        ``{"column": key, "descending": bool}`` of the ranking; None: plan order.
    robustness : dict or None, optional
        The robustness section (:func:`robustness`), None without one.
    """

    problem: object
    results: list
    skipped: list = field(default_factory=list)
    sort: dict = None
    robustness: dict = None

    @property
    def rows(self):
        """The comparison rows (:func:`plan_row`) of the results, in row order."""
        return [r.row for r in self.results]

    @property
    def warnings(self):
        """Validity warnings of every plan (:mod:`schedopt.validity`), each once with the plans it
        concerns: ``[{"code", "message", "plans"}]``, Monte Carlo refutations included."""
        out = {}
        for r in self.results:
            items = list(r.metrics.get("warnings", []))
            if r.simulation is not None:
                items += validity.consistency(r.simulation)
            for w in items:
                entry = out.setdefault(w["message"], {"code": w["code"], "message": w["message"], "plans": []})
                entry["plans"].append(r.plan.name)
        return list(out.values())

    def to_dict(self):
        """``{"problem": name, "sort": ..., "rows": [...], "skipped": [...], "warnings": [...]}`` (JSON-ready),
        and ``"robustness"`` where the comparison has that section.

        Returns
        -------
        dict
            The keys above; the rows in engineering units (:data:`ROW_KEYS`).
        """
        out = {"problem": self.problem.name, "sort": self.sort, "rows": self.rows, "skipped": list(self.skipped),
               "warnings": self.warnings}
        if self.robustness is not None:
            out["robustness"] = self.robustness
        return out

    def sorted(self, column, descending=False):
        """A copy ranked by ``column`` (see :func:`sort_rows`).

        Parameters
        ----------
        column : str
            Numeric row key, dotted for nested (e.g. ``predicted_sigma_arcsec.heading``).
        descending : bool
            Largest first. Ties keep their order; rows without the value come last.

        Returns
        -------
        Comparison
            The same results reordered, with :attr:`sort` set.

        Raises
        ------
        ProblemError
            If no row has a number under ``column``.
        """
        order = _sort_order(self.rows, column, descending)
        return Comparison(self.problem, [self.results[i] for i in order], list(self.skipped),
                          {"column": column, "descending": bool(descending)}, self.robustness)


def _float_or_none(v):
    return None if v is None else float(v)


def plan_row(plan, metrics, simulation=None):
    """The comparison row of one plan (JSON-ready, engineering units).

    Parameters
    ----------
    plan : Plan
        The plan evaluated.
    metrics : dict
        :func:`schedopt.metrics.evaluate` of the plan.
    simulation : SimulationResult, optional
        Its Monte Carlo simulation (:func:`schedopt.sim.simulate`); None: no ``mc_`` keys.

    Returns
    -------
    dict
        ``name``, ``source``, ``problem`` (name of the problem evaluated under),
        ``positions`` (N), ``angles_deg``, ``axes``, ``dwells_s``, ``rotation_s``,
        ``total_s`` [s], ``horizontal_drift_residual`` [-], ``observability_rank``,
        ``n_states``, ``min_observability_degree`` [-], ``weakest_state``,
        ``predicted_sigma_arcsec`` {``heading``, ``pitch``, ``roll``} [arcsec]; for a
        designed plan ``design_status``; with a simulation also ``mc_runs``,
        ``mc_seed``, ``mc_heading_mean_arcsec``, ``mc_heading_rms_arcsec`` and
        ``mc_heading_one_sigma_arcsec`` [arcsec] (1-sigma as in the paper,
        ``sqrt(sum e^2 / (n - 1))``), and their 95 % intervals ``[low, high]``
        [arcsec]: ``mc_heading_mean_ci95_arcsec`` (Student t),
        ``mc_heading_rms_ci95_arcsec`` and ``mc_heading_one_sigma_ci95_arcsec``
        (chi-square with ``n`` degrees of freedom, the same interval: both estimate
        the heading 1-sigma about the truth; see :mod:`schedopt.stats`). The mean and
        1-sigma and their intervals are None for a single run. The marks against the
        best plan are added by :func:`mark_best`.
    """
    s = plan.schedule
    ps = metrics["predicted_sigma_arcsec"]
    row = {
        "name": plan.name, "source": plan.source, "problem": plan.problem.name,
        "positions": int(s.n_positions),
        "angles_deg": [float(a) / units.DEG for a in s.angles],
        "axes": list(s.axes),
        "dwells_s": [float(d) for d in s.dwells],
        "rotation_s": float(metrics["rotation_s"]),
        "total_s": float(metrics["total_s"]),
        "horizontal_drift_residual": float(metrics["horizontal_drift_residual"]),
        "observability_rank": int(metrics["observability_rank"]),
        "n_states": int(metrics["n_states"]),
        "min_observability_degree": float(metrics["min_observability_degree"]),
        "weakest_state": metrics.get("weakest_state"),
        "predicted_sigma_arcsec": {k: float(ps[k]) for k in ("heading", "pitch", "roll")},
    }
    if plan.design is not None:
        row["design_status"] = getattr(plan.design, "status", None)
    if simulation is not None:
        d = simulation.to_dict()
        h = d["heading_error_arcsec"]
        row.update({"mc_runs": int(d.get("runs", np.shape(simulation.errors)[0])),
                    "mc_seed": d.get("seed"),
                    "mc_heading_mean_arcsec": _float_or_none(h["mean"]),
                    "mc_heading_rms_arcsec": _float_or_none(h["rms"]),
                    # None for a single run: the (n - 1) estimate needs two.
                    "mc_heading_one_sigma_arcsec": _float_or_none(h["one_sigma"])})
        row.update(mc_intervals(np.asarray(simulation.errors)[:, 2] / units.ARCSEC))
    return row


def mc_intervals(errors_arcsec, confidence=stats.CONFIDENCE):
    """The interval keys of a comparison row from the Monte Carlo heading errors.

    Parameters
    ----------
    errors_arcsec : array_like, shape (n,)
        Final heading errors of the runs, computed minus true [arcsec].
    confidence : float
        Confidence level [-]; the key names say 95 %, the level of the rows.

    Returns
    -------
    dict
        ``mc_heading_mean_ci95_arcsec``, ``mc_heading_rms_ci95_arcsec``,
        ``mc_heading_one_sigma_ci95_arcsec``: ``[low, high]`` [arcsec], the mean and
        1-sigma ones None for fewer than two runs.
    """
    e = np.asarray(errors_arcsec, dtype=float)
    several = e.size >= 2
    return {"mc_heading_mean_ci95_arcsec": list(stats.mean_interval(e, confidence)) if several else None,
            "mc_heading_rms_ci95_arcsec": list(stats.rms_interval(e, confidence)),
            "mc_heading_one_sigma_ci95_arcsec": list(stats.one_sigma_interval(e, confidence)) if several else None}


def _has_mc(row):
    return _is_number(row.get("mc_heading_rms_arcsec")) and _is_number(row.get("mc_runs")) and row["mc_runs"] >= 1


def mark_best(rows, confidence=stats.CONFIDENCE):
    """Mark the Monte Carlo rows that are not distinguishable from the best one.

    The best row has the smallest ``mc_heading_rms_arcsec`` (the first in row order
    on a tie). Every row with a Monte Carlo result gains, in place:

    ``mc_heading_best_plan``
        Name of the best row.
    ``mc_heading_f_test_p``
        p-value [-] of the two-sided F test of equal heading RMS against the best
        (:func:`schedopt.stats.mean_square_test` on ``rms^2`` and ``mc_runs``); 1 for
        the best row itself.
    ``mc_heading_not_distinguishable_from_best``
        True for the best row and every row whose p-value is at least
        ``1 - confidence``.

    Parameters
    ----------
    rows : list of dict
        Comparison rows; rows without Monte Carlo numbers are left as they are.
    confidence : float
        Confidence level of the test [-].

    Returns
    -------
    list of dict
        ``rows``.
    """
    mc = [r for r in rows if _has_mc(r)]
    if not mc:
        return rows
    best = min(mc, key=lambda r: r["mc_heading_rms_arcsec"])
    for r in mc:
        if r is best:
            p = 1.0
        else:
            p = stats.mean_square_test(r["mc_heading_rms_arcsec"] ** 2, int(r["mc_runs"]),
                                       best["mc_heading_rms_arcsec"] ** 2, int(best["mc_runs"]))
        r["mc_heading_best_plan"] = best["name"]
        r["mc_heading_f_test_p"] = float(p)
        r["mc_heading_not_distinguishable_from_best"] = bool(r is best or not p < 1.0 - confidence)
    return rows


def evaluate_plan(plan, simulate=False, runs=100, seed=0, workers=1, progress=None):
    """Evaluate one plan.

    Parameters
    ----------
    plan : Plan
        The plan, evaluated under its own problem.
    simulate : bool
        Also run the Monte Carlo simulation.
    runs : int
        Monte Carlo runs [-].
    seed : int
        Monte Carlo seed [-].
    workers : int
        Simulation worker processes [-].
    progress : bool or None
        The simulator's progress (:mod:`schedopt._progress`).

    Returns
    -------
    PlanResult
        Metrics, simulation (None unless ``simulate``) and the comparison row.
    """
    metrics = evaluate(plan.problem, plan.schedule)
    sim = None
    if simulate:
        from .sim import simulate as run_sim
        sim = run_sim(plan.problem, plan.schedule, runs=runs, seed=seed, progress=progress, workers=workers)
    return PlanResult(plan, metrics, sim, plan_row(plan, metrics, sim))


def compare(problem, plans, skipped=(), simulate=False, runs=100, seed=0, workers=1, sort=None,
            descending=False, progress=None, robust=None):
    """Evaluate plans into a ranked comparison.

    Parameters
    ----------
    problem : Problem
        The main problem.
    plans : sequence of Plan or PlanSet
        A :class:`PlanSet` brings its skipped plans along. Repeated names are made
        unique in place (see :func:`collect_plans`).
    skipped : sequence of dict
        Further plans left out, with the reason.
    simulate : bool
        Run the Monte Carlo simulation of every plan (same seed for each).
    runs, seed, workers : int
        Monte Carlo runs, seed and worker processes.
    sort : str, optional
        Column to rank by (any numeric row key, dotted for nested, e.g.
        ``predicted_sigma_arcsec.heading``); default: keep the plan order.
    descending : bool
        Largest first.
    progress : bool or None
        Progress of the simulations (:mod:`schedopt._progress`).
    robust : bool or None
        Add the robustness section (:func:`robustness`): None where the problem has an
        ``[uncertainty]`` section or a heading target, True always, False never.

    Returns
    -------
    Comparison
        With a simulation, the rows carry the marks of :func:`mark_best`.

    Raises
    ------
    ProblemError
        Unknown or non-numeric sort column.
    """
    if sort:
        # Checked before the (possibly long) evaluation.
        if sort not in NUMERIC_KEYS:
            raise ProblemError("command line", "--sort", f"cannot rank by {sort!r}", ", ".join(NUMERIC_KEYS))
        if sort.startswith("mc_") and not simulate:
            raise ProblemError("command line", "--sort", f"{sort!r} needs the Monte Carlo simulation",
                               "--simulate (compare), no --no-simulate (report), or another column")
    skipped = list(skipped)
    if isinstance(plans, PlanSet):
        skipped = list(plans.skipped) + skipped
        plans = plans.plans
    plans = list(plans)
    _unique_names(plans)
    results = [evaluate_plan(p, simulate, runs, seed, workers, progress) for p in plans]
    mark_best([r.row for r in results])
    if robust is None:
        robust = problem.uncertainty is not None or problem.objective.heading_target is not None
    out = Comparison(problem, results, skipped, robustness=robustness(problem, results) if robust else None)
    if sort:
        out = out.sorted(sort, descending)
    return out


# -- ranking ---------------------------------------------------------------------------
def row_value(row, column):
    """Value of a dotted ``column`` in a row (None when absent).

    Parameters
    ----------
    row : dict
        A comparison row.
    column : str
        Dotted key, e.g. ``predicted_sigma_arcsec.heading``.

    Returns
    -------
    object
        The value stored under the key, or None.
    """
    v = row
    for part in column.split("."):
        if not isinstance(v, dict) or part not in v:
            return None
        v = v[part]
    return v


def numeric_columns(rows):
    """Dotted keys whose values are numbers in at least one row, in :data:`NUMERIC_KEYS` order.

    Parameters
    ----------
    rows : list of dict
        Comparison rows.

    Returns
    -------
    list of str
        The columns the rows can be ranked by.
    """
    found = []
    for key in NUMERIC_KEYS:
        if any(_is_number(row_value(r, key)) for r in rows):
            found.append(key)
    return found


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _sort_order(rows, column, descending):
    if column not in numeric_columns(rows):
        raise ProblemError("command line", "--sort", f"cannot rank by {column!r}",
                           ", ".join(numeric_columns(rows)))
    have = [i for i, r in enumerate(rows) if _is_number(row_value(r, column))]
    missing = [i for i in range(len(rows)) if i not in have]
    # Stable: ties keep the plan order; rows without the value go last either way.
    have.sort(key=lambda i: row_value(rows[i], column), reverse=bool(descending))
    return have + missing


def sort_rows(rows, column, descending=False):
    """Rows ranked by a numeric column.

    Parameters
    ----------
    rows : list of dict
        Comparison rows (:func:`plan_row`).
    column : str
        Dotted key, e.g. ``rotation_s`` or ``predicted_sigma_arcsec.heading``.
    descending : bool
        Largest first. Ties keep their order; rows without the value come last.

    Returns
    -------
    list of dict
        The same row objects in ranked order (a new list).

    Raises
    ------
    ProblemError
        If no row has a number under ``column`` (the message lists the columns).
    """
    return [rows[i] for i in _sort_order(rows, column, descending)]


# -- text table ------------------------------------------------------------------------
#: Columns of the text and report tables: (header, unit, row key, format).
TABLE_COLUMNS = (
    ("plan", "", "name", "{}"),
    ("source", "", "source", "{}"),
    ("N", "", "positions", "{:d}"),
    ("angles", "deg", "angles_deg", None),
    ("rotations", "s", "rotation_s", "{:.2f}"),
    ("drift residual r", "-", "horizontal_drift_residual", "{:.4f}"),
    ("rank", "", "observability_rank", None),
    ("weakest degree", "-", "min_observability_degree", "{:.2e}"),
    ("sigma heading", "arcsec", "predicted_sigma_arcsec.heading", "{:.2f}"),
    ("sigma pitch", "arcsec", "predicted_sigma_arcsec.pitch", "{:.2f}"),
    ("sigma roll", "arcsec", "predicted_sigma_arcsec.roll", "{:.2f}"),
    ("MC heading RMS", "arcsec", "mc_heading_rms_arcsec", "{:.2f}"),
    ("MC heading 1-sigma", "arcsec", "mc_heading_one_sigma_arcsec", "{:.2f}"),
    ("1-sigma 95% CI", "arcsec", "mc_heading_one_sigma_ci95_arcsec", "[{:.1f}, {:.1f}]"),
    ("vs best", "", "mc_heading_not_distinguishable_from_best", None),
    ("worst sigma heading", "arcsec", "worst_heading_arcsec", "{:.2f}"),
    ("mean sigma heading", "arcsec", "mean_heading_arcsec", "{:.2f}"),
    ("worst regret", "-", "worst_regret", "{:.3f}"),
    ("min time", "s", "min_time_s", "{:.0f}"),
)

#: Cells of the ``vs best`` column.
VS_BEST = {"best": "best", "tie": "~best", "worse": "worse"}


def vs_best(row):
    """``"best"``, ``"tie"`` (not distinguishable from the best) or ``"worse"``; None without the marks.

    Parameters
    ----------
    row : dict
        A comparison row, marked by :func:`mark_best`.

    Returns
    -------
    str or None
        A key of :data:`VS_BEST`, or None.
    """
    flag = row.get("mc_heading_not_distinguishable_from_best")
    if flag is None:
        return None
    if row.get("mc_heading_best_plan") == row["name"]:
        return "best"
    return "tie" if flag else "worse"


def table_legend(rows):
    """Explanation of the interval and ``vs best`` columns, or None when the table has neither.

    Parameters
    ----------
    rows : list of dict
        Comparison rows.

    Returns
    -------
    str or None
        Two lines of text, or None.
    """
    if not any("mc_heading_not_distinguishable_from_best" in r or "mc_heading_one_sigma_ci95_arcsec" in r
               for r in rows):
        return None
    return ("CI: 95 % interval of the heading 1-sigma (chi-square, n runs about the truth).\n"
            f"{VS_BEST['tie']}: Monte Carlo heading RMS not distinguishable from the best plan's "
            f"(two-sided F test, 95 %); {VS_BEST['worse']}: larger at that level.")


def format_angles(row):
    """``"z0/z180/x90"`` for several axes, ``"0/180"`` for one; angles to 0.1 deg.

    Parameters
    ----------
    row : dict
        A comparison row (its ``axes`` and ``angles_deg`` [deg]).

    Returns
    -------
    str
        The angles [deg] joined by ``/``.
    """
    axes = row["axes"]
    single = len(set(axes)) == 1

    def deg(a):
        return f"{round(a, 1) + 0.0:g}"   # + 0.0 turns -0.0 into 0

    return "/".join((deg(a) if single else f"{ax}{deg(a)}") for ax, a in zip(axes, row["angles_deg"]))


def table_cells(rows):
    """Header and formatted cells of the comparison table.

    Parameters
    ----------
    rows : list of dict
        Comparison rows, in table order.

    Returns
    -------
    header : list of str
        ``"name [unit]"`` per column; the Monte Carlo columns only when a row has them.
    cells : list of list of str
        One list per row, one cell per column (``"-"`` for a missing value).
    """
    cols = [c for c in TABLE_COLUMNS
            if not (c[2].startswith("mc_") or c[2] in ROBUST_KEYS) or any(c[2] in r for r in rows)]
    header = [f"{h} [{u}]" if u else h for h, u, _, _ in cols]
    cells = []
    for r in rows:
        line = []
        for _, _, key, fmt in cols:
            v = row_value(r, key)
            if key == "angles_deg":
                line.append(format_angles(r))
            elif key == "observability_rank":
                line.append(f"{r['observability_rank']}/{r['n_states']}")
            elif key == "mc_heading_not_distinguishable_from_best":
                mark = vs_best(r)
                line.append("-" if mark is None else VS_BEST[mark])
            elif v is None:
                line.append("-")
            elif isinstance(v, (list, tuple)):
                line.append(fmt.format(*v))
            else:
                line.append(fmt.format(v))
        cells.append(line)
    return header, cells


def format_table(rows):
    """The comparison as a fixed-width text table (with the :func:`table_legend` line below it).

    Parameters
    ----------
    rows : list of dict
        Comparison rows, in table order.

    Returns
    -------
    str
        The table: header, rule, one line per row, then the legend if any.
    """
    header, cells = table_cells(rows)
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(header)]
    left = {0, 1, 3}

    def line(items):
        return "  ".join(s.ljust(w) if i in left else s.rjust(w) for i, (s, w) in enumerate(zip(items, widths)))

    out = [line(header), "  ".join("-" * w for w in widths)]
    out += [line(c) for c in cells]
    legend = table_legend(rows)
    if legend:
        out.append(legend)
    return "\n".join(out)


# -- robustness ------------------------------------------------------------------------
def _focus(table):
    """The plan of the sensitivities: the least worst-case heading sigma."""
    return min(table["plans"], key=lambda p: p["worst_arcsec"])["name"]


def robustness(problem, results, sensitivities=True):
    """The robustness section of a comparison (see the module docstring).

    Parameters
    ----------
    problem : Problem
        The main problem: its ``[uncertainty]`` scenarios (the nominal problem alone
        without one) and its ``objective.heading_target``.
    results : list of PlanResult
        The evaluated plans; those evaluated under another problem are left out (their
        scenarios would be another problem's).
    sensitivities : bool
        Also the sensitivities of the most robust plan (needs an ``[uncertainty]`` section).

    Returns
    -------
    dict
        JSON-ready: the regret table of :func:`schedopt.robust.regret_table` (``scenarios``,
        ``best_arcsec``, ``best_plan``, ``plans``), ``rule`` (``worst``, or ``mean`` for an
        ``expected_heading`` problem, ``nominal`` without scenarios), ``left_out`` (plans of
        other problems), ``min_time`` (``{"target_arcsec", "rule", "plans": {name:
        plan_min_time}}`` or None without a target) and ``sensitivities``
        (``{"plan", ...SensitivityResult.to_dict()}`` or None). The rows of the plans
        gain the keys of :data:`ROBUST_KEYS`.
    """
    from . import robust as rb
    from .uncertainty import nominal, scenarios

    scen = scenarios(problem) if problem.uncertainty is not None else [nominal(problem)]
    rule = ("mean" if problem.objective.kind == "expected_heading" else "worst") if problem.uncertainty is not None \
        else "nominal"
    mine = [r for r in results if r.plan.problem is problem]
    out = {"rule": rule, "left_out": [r.plan.name for r in results if r.plan.problem is not problem],
           "min_time": None, "sensitivities": None}
    if not mine:
        out.update(scenarios=[{"name": s.name, "values": dict(s.values)} for s in scen], plans=[], best_arcsec=[],
                   best_plan=[])
        return out
    table = rb.regret_table(scen, [(r.plan.name, r.plan.source, r.plan.schedule) for r in mine])
    out.update(table)
    target = problem.objective.heading_target
    problems = [s.problem for s in scen]
    if target is not None:
        dt = 1.0 / problem.alignment.measurement_rate
        out["min_time"] = {"target_arcsec": target / units.ARCSEC, "rule": rule, "bound_s": problem.alignment.fine_time,
                           "plans": {r.plan.name: rb.plan_min_time(problems, r.plan.schedule, target, rule,
                                                                   problem.alignment.fine_time,
                                                                   problem.family.min_dwell, dt) for r in mine}}
    for r, p in zip(mine, table["plans"]):
        r.row["worst_heading_arcsec"] = p["worst_arcsec"]
        r.row["mean_heading_arcsec"] = p["mean_arcsec"]
        r.row["worst_regret"] = p["worst_regret"]
        if out["min_time"] is not None:
            r.row["min_time_s"] = out["min_time"]["plans"][r.plan.name]["min_time_s"]
    if sensitivities and problem.uncertainty is not None:
        from .sensitivity import SENSITIVITY_KEYS, heading_sensitivities
        name = _focus(table)
        plan = next(r.plan for r in mine if r.plan.name == name)
        keys = [k for k in problem.uncertainty.keys if k in SENSITIVITY_KEYS] or None
        for _, items in problem.uncertainty.scenarios:
            keys = list(dict.fromkeys((keys or []) + [k for k, _ in items if k in SENSITIVITY_KEYS])) or None
        if keys:
            out["sensitivities"] = {"plan": name, **heading_sensitivities(problem, plan.schedule, keys).to_dict()}
    return out


def format_robustness(rob):
    """The robustness section (:func:`robustness`) as text: the scenarios, the heading 1-sigma of
    every plan in each, the minimum times and the sensitivities.

    Parameters
    ----------
    rob : dict
        :attr:`Comparison.robustness`.

    Returns
    -------
    str
        The text, one line per scenario, minimum time and sensitivity.
    """
    plans = rob.get("plans") or []
    if not plans:
        return "robustness: no plan evaluated under the main problem"
    names = [p["name"] for p in plans]
    w = max(8, *(len(n) for n in names))
    out = [f"heading 1-sigma [arcsec] in {len(rob['scenarios'])} scenarios (each filter matched to its scenario; "
           f"rule: {rob['rule']}):",
           "  " + f"{'scenario':14s} " + " ".join(f"{n:>{w}s}" for n in names) + "  values"]
    for i, sc in enumerate(rob["scenarios"]):
        vals = ", ".join(f"{k} = {v:g}" for k, v in sc["values"].items()) or "(nominal)"
        cells = " ".join(f"{p['heading_sigma_arcsec'][i]:{w}.2f}" for p in plans)
        out.append(f"  {sc['name']:14s} {cells}  {vals}")
    mt = rob.get("min_time")
    if mt:
        out.append(f"minimum time for {mt['target_arcsec']:g} arcsec ({mt['rule']} heading 1-sigma, bound "
                   f"{mt['bound_s']:g} s):")
        for name, v in mt["plans"].items():
            out.append(f"  {name:{w}s} " + (f"{v['min_time_s']:g} s" if v["feasible"] else f"- ({v.get('reason', '')})"))
    sens = rob.get("sensitivities")
    if sens:
        out.append(f"sensitivities of {sens['plan']} (heading 1-sigma {sens['sigma_arcsec']:.4f} arcsec), "
                   "d sigma / d p [arcsec per unit] and the swing over the range:")
        for i in sens["items"]:
            check = "" if i.get("fd_agrees") is None else ("  (agrees with the core's differences)" if i["fd_agrees"]
                                                            else "  (DIFFERS from the core's differences)")
            swing = "" if i.get("swing_arcsec") is None else f"  swing {i['swing_arcsec']:.3f} arcsec"
            out.append(f"  {i['key']:30s} {i['derivative']:12.6g} arcsec/{i['unit'] or '1'}{swing}{check}")
    return "\n".join(out)
