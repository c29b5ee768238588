"""The work of one study point: design a schedule, optionally simulate it.

:func:`run_task` is a module-level function of a plain dictionary so that every
backend (in-process, process pool, Dask workers on other machines) can run it: the
task carries the point's complete problem data, so workers need schedopt but not
the study or problem files.
"""

import threading
import time

from .._io import jsonable
from ..problem import parse_problem

#: Status of a point whose computation raised; such points are retried on resume.
ERROR = "error"


#: A Dask worker may run several tasks in threads of one process; the NLP solver's
#: linear algebra (MUMPS) keeps process-global state, so designs take turns.
_DESIGN_LOCK = threading.Lock()
#: Designer statistics kept in the journal (per-start details are left out).
_SOLVER_KEYS = ("starts", "iterations", "wall_s", "ipopt_statuses", "certificate")


def _design(problem, seed):
    from ..design import design
    with _DESIGN_LOCK:
        res = design(problem, seed=seed)
    solver = {k: res.solver[k] for k in _SOLVER_KEYS if k in (res.solver or {})}
    obj = res.objective or {}
    out = {"status": res.status, "message": res.message, "schedule": res.schedule,
           "metrics": dict(res.metrics) if res.metrics else None, "solver": solver,
           "objective_value": obj.get("value"), "objective_unit": obj.get("unit", "")}
    if obj.get("min_time"):
        # A minimum-time point: the time found (None when no time up to the bound meets the
        # target), the bound, and the best heading sigma reachable within it.
        out["min_time"] = {"min_time_s": obj.get("value"), "time_bound_s": obj.get("time_bound_s"),
                           "heading_target_arcsec": obj.get("heading_target_arcsec"),
                           "best_at_bound_arcsec": obj.get("best_at_bound_arcsec"), "rule": obj.get("rule")}
    return out


def _simulation_summary(sim):
    # Statistics only: per-run arrays and the wall time stay out of the table's source.
    d = sim.to_dict()
    keep = ("runs", "seed", "pitch_error_arcsec", "roll_error_arcsec", "heading_error_arcsec",
            "predicted_sigma_arcsec", "nees", "options")
    return {k: d[k] for k in keep if k in d}, d.get("wall_s")


def run_task(task):
    """Design (and simulate) one study point.

    Parameters
    ----------
    task : dict
        From :meth:`schedopt.study.Study.task`: ``data`` (problem TOML data),
        ``source``, ``seed``, ``simulate``, ``runs``.

    Returns
    -------
    dict
        JSON-ready: ``status``, ``message``, ``objective`` (kind), ``objective_value``
        and ``objective_unit`` (the designer's objective on the schedule), for a minimum-time
        design ``min_time`` (``min_time_s``, None when infeasible, ``time_bound_s``,
        ``heading_target_arcsec``, ``best_at_bound_arcsec``, ``rule``), ``schedule``
        (:meth:`Schedule.to_dict` or None), ``metrics`` (as
        :func:`schedopt.metrics.evaluate`), ``solver``, ``simulation`` and
        ``timing`` {``wall_s``, ``design_s``, ``simulate_s``} [s]. An exception is
        caught and reported as status ``"error"`` with its message.
    """
    t0 = time.perf_counter()
    out = {"status": ERROR, "message": "", "objective": None, "objective_value": None, "objective_unit": "",
           "schedule": None, "metrics": None, "solver": None, "simulation": None}
    t_design = t_sim = None
    try:
        problem = parse_problem(task["data"], task["source"])
        out["objective"] = problem.objective.kind
        d = _design(problem, task["seed"])
        t_design = time.perf_counter() - t0
        schedule = d.pop("schedule")
        out.update(d)
        out["schedule"] = schedule.to_dict() if schedule is not None else None
        if task.get("simulate") and schedule is not None:
            from ..sim import simulate
            t1 = time.perf_counter()
            # The study shows its own progress, point by point.
            sim = simulate(problem, schedule, runs=task["runs"], seed=task["seed"], progress=False)
            out["simulation"], _ = _simulation_summary(sim)
            t_sim = time.perf_counter() - t1
    except Exception as e:  # reported in the table, retried on resume
        out.update(status=ERROR, message=f"{type(e).__name__}: {e}", objective_value=None, schedule=None,
                   metrics=None, solver=None, simulation=None)
    out["timing"] = {"wall_s": time.perf_counter() - t0, "design_s": t_design, "simulate_s": t_sim}
    return jsonable(out)
