"""Reports: one folder with ``report.html``, ``report.md`` and ``results.json``.

:func:`build_report` evaluates a set of plans (:mod:`schedopt.compare`), draws the
figures (:mod:`schedopt.report.figures` and :mod:`schedopt.figures`) and renders
the Jinja2 templates of ``templates/``:

``report.html``
    Self-contained: the figures are embedded as base64 PNG data URIs and the style
    sheet is inline, so the file opens offline and can be mailed on its own.
``report.md``
    The same content in Markdown; its figures are the PNG files in ``figures/``.
``results.json``
    Everything the report shows as data (see :func:`build_report`).

The folder is published atomically: everything is written into a temporary
folder beside the target (same file system) and renamed into place, swapping with
a previous report when there is one. An interrupted run leaves either the previous
complete report or none, and no temporary folder.
"""

import base64
import ctypes
import datetime
import errno
import importlib.metadata
import json
import os
import platform
import secrets
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from .. import __version__, stats, units
from ..compare import (Comparison, PlanSet, collect_plans, compare, format_angles, table_cells, table_legend,
                       vs_best)
from ..covariance import predict
from ..figures import observability_table
from ..observability import analyze
from ..problem import ProblemError, assumed_values, describe, format_assumed
from .._io import _umask, atomic_write_bytes, atomic_write_text, jsonable, process_alive
from . import figures as rfig

#: Files and folders a report folder holds; a target folder holding anything else is refused.
REPORT_ENTRIES = ("report.html", "report.md", "results.json", "figures")
#: Format version of ``results.json``.
RESULTS_VERSION = 1
#: Packages whose versions a report records.
PACKAGES = ("numpy", "scipy", "casadi", "cvxpy", "matplotlib", "jinja2")

_TMP_TAG = ".report-tmp-"


@dataclass
class Report:
    """A written report.

    Parameters
    ----------
    out_dir : Path
        The report folder.
    html, markdown, results : Path
        ``report.html``, ``report.md`` and ``results.json``.
    figures : list of Path
        PNG files under ``out_dir/figures``.
    comparison : Comparison
        The evaluated and ranked plans the report shows.
    data : dict
        The content of ``results.json``.
    wall_s : float
        Time taken [s].
    """

    out_dir: Path
    html: Path
    markdown: Path
    results: Path
    figures: list
    comparison: Comparison
    data: dict
    wall_s: float


def software_versions():
    """Versions of Python, schedopt and the numerical packages, and the platform.

    Returns
    -------
    dict
        ``python``, ``schedopt``, one key per :data:`PACKAGES` entry (None if not
        installed) and ``platform``.
    """
    out = {"python": platform.python_version(), "schedopt": __version__}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    out["platform"] = platform.platform()
    return out


def _describe_json(problem):
    return {sec: {k: {"value": v, "unit": u} for k, v, u in rows} for sec, rows in describe(problem).items()}


def _fmt_value(v, digits=6):
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_value(x, digits) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_fmt_value(x)}" for k, x in v.items())
    if v is None:
        return "-"
    return str(v)


#: Significant digits of angles in degrees: 270.735867 deg keeps its 0.004 arcsec, not 270.736 (1.8 arcsec off).
ANGLE_DIGITS = 10


def dms(deg):
    """An angle in degrees as degrees, minutes and seconds, e.g. ``270° 44′ 09.12″``.

    Parameters
    ----------
    deg : float
        Angle [deg].

    Returns
    -------
    str
        Seconds to 0.01 arcsec, the sign in front.
    """
    total = round(abs(float(deg)) * 3600.0, 2)
    d, rest = divmod(total, 3600.0)
    m, sec = divmod(rest, 60.0)
    sign = "-" if deg < 0 and total > 0 else ""
    return f"{sign}{int(d)}° {int(m):02d}′ {sec:05.2f}″"


def _fmt_entry(section, key, value):
    """Value text of a problem key: angles in degrees to all their digits, attitude also in d m s."""
    if key.endswith("_deg"):
        text = _fmt_value(value, ANGLE_DIGITS)
        if section == "attitude" and isinstance(value, float):
            text += f" ({dms(value)})"
        return text
    return _fmt_value(value)


def _summary(problem):
    """Problem summary for the templates: sections of (key, value text, unit)."""
    return [{"name": sec, "rows": [(k, _fmt_entry(sec, k, v), u) for k, v, u in rows]}
            for sec, rows in describe(problem).items()]


def _differences(other, main):
    """Keys whose values differ between two problems: (section, key, value, main value, unit)."""
    a, b = describe(other), describe(main)
    out = []
    for sec, rows in a.items():
        if sec == "problem":
            continue
        ref = {k: v for k, v, _ in b.get(sec, [])}
        for k, v, u in rows:
            w = ref.get(k)
            same = _fmt_entry(sec, k, v) == _fmt_entry(sec, k, w) if k in ref else False
            if not same:
                out.append((sec, k, _fmt_entry(sec, k, v), _fmt_entry(sec, k, w) if k in ref else "-", u))
    return out


def check_target(out_dir):
    """Refuse a report folder that exists but is not a report (checked before any work).

    Parameters
    ----------
    out_dir : str or Path
        The intended report folder; it may be missing or hold a previous report.

    Raises
    ------
    ProblemError
        ``out_dir`` is not a folder (or is a symbolic link), or holds entries other
        than :data:`REPORT_ENTRIES`.
    """
    _check_target(out_dir)


def _check_target(out_dir):
    out_dir = Path(out_dir)
    if out_dir.exists() or out_dir.is_symlink():
        if not out_dir.is_dir() or out_dir.is_symlink():
            raise ProblemError(str(out_dir), "--out", "exists and is not a folder",
                               "a new folder, or one holding a previous report")
        extra = sorted(set(os.listdir(out_dir)) - set(REPORT_ENTRIES))
        if extra:
            raise ProblemError(str(out_dir), "--out",
                               f"holds files that are not part of a report ({', '.join(extra[:5])})",
                               "a new or empty folder, or one holding a previous report")


def _remove_stale(out_dir):
    """Remove temporary folders of earlier runs for ``out_dir`` whose process is gone (a run
    killed with SIGKILL cannot clean up after itself)."""
    prefix = f".{out_dir.name}{_TMP_TAG}"
    try:
        entries = list(out_dir.parent.iterdir())
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not name.startswith(prefix) or not entry.is_dir() or entry.is_symlink():
            continue
        pid = name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not process_alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def _exchange(a, b):
    """Atomically swap two paths (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _open_permissions(folder):
    """Ordinary permissions (umask applied) for a folder built with private temporary names."""
    mask = _umask()
    os.chmod(folder, 0o777 & ~mask)
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            os.chmod(os.path.join(root, d), 0o777 & ~mask)
        for f in files:
            os.chmod(os.path.join(root, f), 0o666 & ~mask)


def _publish(tmp, out_dir):
    """Move the finished folder ``tmp`` to ``out_dir``, replacing a previous report."""
    if not out_dir.exists():
        os.rename(tmp, out_dir)
        return
    if _exchange(tmp, out_dir):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the previous report
        return
    old = Path(str(tmp) + ".old")
    os.rename(out_dir, old)
    try:
        os.rename(tmp, out_dir)
    except BaseException:
        os.rename(old, out_dir)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _environment():
    env = jinja2.Environment(loader=jinja2.PackageLoader("schedopt.report", "templates"),
                             autoescape=jinja2.select_autoescape(["html", "html.j2"]),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True)
    env.filters["md"] = _md_cell
    return env


def _md_cell(text):
    """Text safe inside a Markdown table cell."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _simulation_dict(sim):
    """Simulation summary plus every run's final pitch/roll/heading errors [arcsec]."""
    d = sim.to_dict()
    d["errors_arcsec"] = (np.asarray(sim.errors) / units.ARCSEC).tolist()
    return d


def _design_details(plan):
    """Status, message, objective and solver statistics of a designed plan (None otherwise)."""
    d = plan.design
    if d is None:
        return None
    data = d.to_dict() if hasattr(d, "to_dict") else {}
    objective = getattr(d, "objective", data.get("objective"))
    if isinstance(objective, dict):
        kind, value = objective.get("kind"), objective.get("value")
    else:
        kind, value = None, objective
    solver = getattr(d, "solver", None) or data.get("solver") or {}
    return {"status": getattr(d, "status", data.get("status")), "message": getattr(d, "message", data.get("message")),
            "objective_kind": kind, "objective_value": value,
            "solver": {k: solver.get(k) for k in ("starts", "iterations", "wall_s")}, "result": data}


def grid_plan(results):
    """The plan whose observability grid a report shows: the best predicted heading 1-sigma.

    Parameters
    ----------
    results : list of PlanResult
        The evaluated plans (at least one).

    Returns
    -------
    PlanResult
        The first of the smallest ``predicted_sigma_arcsec.heading``.
    """
    return min(results, key=lambda r: r.row["predicted_sigma_arcsec"]["heading"])


def _draw_figures(fig_dir, results, histories, observability, runs, seed, robustness=None):
    """Draw every figure, write its PNG into ``fig_dir`` and return the figure records."""
    figs = []

    def add(section, fig_id, fig_title, caption, draw):
        fig = draw()
        png = rfig.figure_png(fig)
        name = f"{len(figs) + 1:02d}_{fig_id}.png"
        atomic_write_bytes(fig_dir / name, png)
        figs.append({"section": section, "id": fig_id, "title": fig_title, "caption": caption,
                     "file": f"figures/{name}",
                     "data_uri": "data:image/png;base64," + base64.b64encode(png).decode("ascii"),
                     "width_px": int(round(fig.get_figwidth() * 96))})

    plans = [r.plan for r in results]
    add("Schedule time line", "timeline", "Schedule time line",
        "Gimbal angle against time for every plan; dwells shaded green, rotations orange.",
        lambda: rfig.plot_schedule_timeline(plans))
    add("Equivalent horizontal drift", "drift", "Equivalent horizontal gyro drift",
        "East and north equivalent gyro drift (left) and its running integral (right) for the problem's "
        "1-sigma gyro errors taken as constant errors; a plan that cancels the horizontal drift brings the "
        "integral back to zero at the end.",
        lambda: rfig.plot_equivalent_drift(plans))
    best = grid_plan(results).plan
    n_states = observability[best.name].n_states
    labels = ("every bar named by its state" if n_states <= 12
              else "bars coloured by state group, one symbol per group")
    add("Observability", "observability", f"Observability: {best.name}",
        f"Right-singular vectors of the scaled total observability matrix of {best.name}, the plan with the "
        f"smallest predicted heading 1-sigma: one panel per singular value, largest first, titled "
        f"'index: dominant state  s_i/s_max'; {labels}, the dominant state's bar solid (figure 1 of "
        f"Guo et al. 2016). Every plan's degrees are in the next figure and in results.json.",
        lambda: rfig.plot_observability(best.name, observability[best.name]))
    add("Observability", "observability_map", "Observability of every plan, state by state",
        "Top: SVD observability degree of every state (Cheng et al.; log colour, 0 = unobservable to "
        "round-off, cells give the nearest power of ten when they fit). Bottom: predicted 1-sigma at the "
        "end of the fine alignment over the prior 1-sigma, sqrt(1 - Ham & Brown degree) (0 = learnt "
        "exactly, 1 = nothing learnt). Grey: a state the plan's model does not estimate.",
        lambda: rfig.plot_observability_map({r.plan.name: observability[r.plan.name] for r in results}))
    add("Predicted heading accuracy", "heading_sigma", "Predicted heading 1-sigma",
        "Heading 1-sigma of the Kalman filter over the fine alignment (Riccati prediction), every plan.",
        lambda: rfig.plot_heading_sigma(histories))
    sims = {r.plan.name: r.simulation for r in results if r.simulation is not None}
    if sims:
        rows = [r.row for r in results]
        add("Monte Carlo", "monte_carlo_intervals", "Monte Carlo heading accuracy with 95 % intervals",
            f"{runs} Monte Carlo alignments per plan (seed {seed}, the same for every plan). Left: the heading "
            "1-sigma sqrt(sum e^2/(n-1)) (dot) with its 95 % chi-square interval (bar; it is also the "
            "interval of the RMS about the truth) and the filter's predicted 1-sigma (diamond); the best "
            "plan's interval is shaded, plans the F test at 95 % cannot tell from the best are blue, larger "
            "ones grey. Right: mean heading error with its 95 % t interval.",
            lambda: rfig.plot_mc_intervals(rows))
        add("Monte Carlo", "monte_carlo", "Monte Carlo heading errors",
            f"Final heading errors of {runs} Monte Carlo alignments per plan (seed {seed}); shaded band and "
            "dashed lines: the filter's predicted +-1 sigma; red line: sample mean. Brackets: 95 % intervals "
            "(RMS: chi-square, mean: t).",
            lambda: rfig.plot_mc_heading(sims))
    rob = robustness
    if rob is not None and rob.get("plans"):
        add("Robustness", "regret", "Regret of every plan in every scenario",
            f"The predicted heading 1-sigma of every plan in each of the {len(rob['scenarios'])} scenarios (each a "
            "matched filter: its filter assumes the scenario's values) over the least any plan of this report "
            "reaches in that scenario; 1 (white) is the best plan there. The scenarios are numbered as in the "
            "scenario table.",
            lambda: rfig.plot_regret_heatmap(rob))
        sens = rob.get("sensitivities")
        if sens and any(i.get("low") is not None for i in sens["items"]):
            add("Robustness", "tornado", f"What to measure first: {sens['plan']}",
                f"Heading 1-sigma of {sens['plan']} (the least worst case) with each uncertain parameter alone at "
                "the ends of its range and the others nominal (bars, analysis core), and the linear estimate from "
                "the derivative d sigma / d p (circles, CasADi); the longest bar is the datasheet number that "
                "matters most.",
                lambda: rfig.plot_tornado(sens))
        mt = rob.get("min_time")
        if mt and mt["plans"]:
            add("Robustness", "min_time", "Minimum alignment time per plan",
                f"The shortest fine alignment at which each plan's pattern (its angles, rotations and dwell "
                f"proportions) meets {mt['target_arcsec']:g} arcsec ({mt['rule']} heading 1-sigma), in whole "
                "measurement intervals; hatched: not met within the bound.",
                lambda: rfig.plot_min_time(mt))
    return figs


def _values_text(values):
    return ", ".join(f"{k} = {_fmt_value(v)}" for k, v in values.items()) or "(nominal)"


def _robustness_context(rob):
    """Tables of the robustness section for the templates (None without one)."""
    if rob is None or not rob.get("plans"):
        return None
    plans = rob["plans"]
    scen = [{"index": i + 1, "name": sc["name"], "setting": _values_text(sc["values"]),
             "sigmas": [f"{p['heading_sigma_arcsec'][i]:.2f}" for p in plans],
             "best": rob["best_plan"][i]} for i, sc in enumerate(rob["scenarios"])]
    out = {"rule": rob["rule"], "plan_names": [p["name"] for p in plans], "scenarios": scen,
           "left_out": rob.get("left_out") or [],
           "summary": [{"name": p["name"], "worst": f"{p['worst_arcsec']:.2f}", "in": p["worst_scenario"],
                        "mean": f"{p['mean_arcsec']:.2f}", "worst_regret": f"{p['worst_regret']:.3f}",
                        "mean_regret": f"{p['mean_regret']:.3f}"} for p in plans],
           "min_time": None, "sensitivities": None}
    mt = rob.get("min_time")
    if mt:
        out["min_time"] = {"target": f"{mt['target_arcsec']:g}", "rule": mt["rule"], "bound": f"{mt['bound_s']:g}",
                           "rows": [{"name": nm, "time": f"{v['min_time_s']:g}" if v["feasible"] else "-",
                                     "sigma": f"{v['heading_sigma_arcsec']:.2f}"
                                     if v.get("heading_sigma_arcsec") is not None else "-",
                                     "note": "" if v["feasible"] else v.get("reason", "")}
                                    for nm, v in mt["plans"].items()]}
    sens = rob.get("sensitivities")
    if sens:
        rows = []
        for i in sens["items"]:
            rng = f"{i['low']:g} to {i['high']:g}" if i.get("low") is not None else "-"
            swing = i.get("swing_arcsec")
            fd = "-" if i.get("fd_derivative") is None else f"{i['fd_derivative']:.6g}"
            rows.append({"key": i["key"], "unit": i["unit"], "nominal": f"{i['nominal']:g}", "range": rng,
                         "derivative": f"{i['derivative']:.6g}", "fd": fd,
                         "check": "-" if i.get("fd_agrees") is None else ("agrees" if i["fd_agrees"] else "DIFFERS"),
                         "swing": "-" if swing is None else f"{swing:.3f}",
                         "note": "" if i["in_filter"] else "not in the filter model"})
        out["sensitivities"] = {"plan": sens["plan"], "sigma": f"{sens['sigma_arcsec']:.4f}",
                                "agreement": f"{abs(sens['casadi_sigma_arcsec'] / sens['sigma_arcsec'] - 1):.1e}",
                                "rows": rows}
    return out


def _observability_json(results, observability, grid):
    """``observability_grid`` and ``observability_table`` of results.json."""
    names = [r.plan.name for r in results]
    tab = observability_table({n: observability[n] for n in names})
    table = {"plans": names, "states": tab["states"],
             **{k: tab[k] for k in ("degree", "covariance_degree", "sigma_ratio")}}
    return ({"plan": grid.plan.name, "chosen_by": "smallest predicted_sigma_arcsec.heading"}, table)


def _statistics_json(rows, simulated):
    """``statistics`` of results.json: the intervals and the not-distinguishable rule."""
    if not simulated:
        return None
    best = next((r.get("mc_heading_best_plan") for r in rows if r.get("mc_heading_best_plan")), None)
    return {"confidence": stats.CONFIDENCE, "best_plan": best,
            "intervals": {"mc_heading_mean_ci95_arcsec": "Student t, n - 1 degrees of freedom",
                          "mc_heading_rms_ci95_arcsec": "chi-square of sum e^2 with n degrees of freedom "
                                                        "(errors about the truth)",
                          "mc_heading_one_sigma_ci95_arcsec": "the same interval: the paper's 1-sigma and the "
                                                              "RMS estimate the same heading 1-sigma"},
            "rule": "not distinguishable from the best: the two-sided F test of equal heading RMS, "
                    "(rms^2 / best rms^2) against F(n, n_best), does not reject at 5 %",
            "not_distinguishable": [r["name"] for r in rows if r.get("mc_heading_not_distinguishable_from_best")]}


def _plan_details(results, observability):
    """Per-plan records of results.json and the solver table of the designed ones."""
    plans, designs = [], []
    for r in results:
        p = r.plan
        det = _design_details(p)
        obs = observability[p.name]
        ratio = (None if obs.covariance_degrees is None
                 else dict(zip(obs.states, np.sqrt(1.0 - np.asarray(obs.covariance_degrees)).tolist())))
        plans.append({"name": p.name, "source": p.source, "problem": p.problem.name, "origin": p.origin,
                      "schedule": p.schedule.to_dict(), "metrics": r.metrics,
                      "observability": obs.to_dict(), "predicted_to_prior_sigma": ratio,
                      "simulation": None if r.simulation is None else _simulation_dict(r.simulation),
                      "design": det})
        if det is not None:
            designs.append({"name": p.name, "angles": format_angles(r.row), **det})
    return plans, designs


def _practically_unobservable(results):
    """``[(plan, [states])]`` of the plans with practically unobservable states."""
    return [(r.plan.name, r.metrics.get("practically_unobservable", [])) for r in results
            if r.metrics.get("practically_unobservable")]


def _sections(figs):
    """Figures grouped into consecutive sections, in order."""
    out = []
    for f in figs:
        if not out or out[-1]["name"] != f["section"]:
            out.append({"name": f["section"], "figures": []})
        out[-1]["figures"].append(f)
    return out


def _schedules(results):
    return [{"name": r.plan.name, "problem": r.plan.problem.name, "source": r.plan.source,
             "origin": r.plan.origin, "ideal": r.plan.schedule.mechanism.ideal,
             "sequence": " → ".join(f"{p.axis} {p.angle / units.DEG:.4f} deg, {p.dwell:.3f} s"
                                    for p in r.plan.schedule.positions)}
            for r in results]


def build_report(problem, out_dir, plans=None, *, simulate=True, runs=100, seed=0, workers=1, sort=None,
                 descending=False, progress=None, title=None, command=None, robust=None):
    """Evaluate plans and write a report folder atomically.

    Parameters
    ----------
    problem : Problem
        The main problem.
    out_dir : str or Path
        Report folder; created, or replaced if it holds a previous report.
    plans : PlanSet or sequence of Plan, optional
        Default :func:`schedopt.compare.collect_plans` with its defaults.
    simulate : bool
        Run a Monte Carlo simulation of every plan.
    runs, seed, workers : int
        Monte Carlo runs, seed and worker processes.
    sort : str, optional
        Rank the table by this column (see :func:`schedopt.compare.sort_rows`).
    descending : bool
        Rank the largest first.
    progress : bool or None
        Progress of the simulations (:mod:`schedopt._progress`).
    title : str, optional
        Report title (default from the problem name).
    command : str, optional
        Command line recorded in the report.
    robust : bool or None
        The robustness section (:func:`schedopt.compare.robustness`): None where the
        problem has an ``[uncertainty]`` section or a heading target, True always, False
        never.

    Returns
    -------
    Report
        The paths of the files written, the comparison and the ``results.json`` data.

    Raises
    ------
    ProblemError
        ``out_dir`` exists and holds files that are not a report, or bad input.

    Notes
    -----
    ``results.json`` holds ``version``, ``created_utc``, ``title``, ``command``,
    ``problem`` (every key of :func:`schedopt.problem.describe` as
    ``{"value", "unit"}``), ``other_problems`` (the same for problems other plans
    were evaluated under), ``comparison`` (``{"problem", "sort", "rows",
    "skipped", "warnings"}``, rows as in :func:`schedopt.compare.plan_row`), ``monte_carlo``
    (``{"runs", "seed"}`` or None), ``plans`` (per plan: ``name``, ``source``,
    ``problem``, ``origin``, ``schedule`` (:meth:`Schedule.to_dict`), ``metrics``
    (:func:`schedopt.metrics.evaluate`), ``observability``
    (:meth:`ObservabilityResult.to_dict`), ``simulation``
    (:meth:`SimulationResult.to_dict` or None), ``design`` (status, message,
    objective, solver statistics and the full design result, or None)),
    ``figures`` (``id``, ``title``, ``file``), ``software``
    (:func:`software_versions`) and ``wall_s``. Since the intervals were added:
    every plan's ``predicted_to_prior_sigma`` (``{state: predicted 1-sigma at the
    end / prior 1-sigma}``, or None), ``observability_grid`` (``{"plan",
    "chosen_by"}``: the plan of the bar-chart grid, :func:`grid_plan`),
    ``observability_table`` (``plans``, ``states`` and per plan and state
    ``degree``, ``covariance_degree``, ``sigma_ratio``, None where a plan does not
    estimate a state, see :func:`schedopt.figures.observability_table`) and
    ``statistics`` (None without a simulation; else ``confidence``,
    ``best_plan``, ``intervals``, ``rule`` and ``not_distinguishable``, the plans
    marked by :func:`schedopt.compare.mark_best`). Where the comparison has a robustness
    section (:func:`schedopt.compare.robustness`: the problem has an ``[uncertainty]``
    section or a heading target), ``comparison`` holds it under ``robustness`` (sigma and
    regret per scenario, minimum time per plan, sensitivities), the rows carry
    ``worst_heading_arcsec``, ``mean_heading_arcsec``, ``worst_regret`` and ``min_time_s``,
    and the report gains a Robustness section with the regret heat map, the tornado
    chart and the minimum times.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    _check_target(out_dir)
    if plans is None:
        plans = collect_plans(problem)
    if not isinstance(plans, PlanSet):
        plans = PlanSet(list(plans))
    if not plans.plans:
        raise ProblemError(problem.source or problem.name, "plans", "nothing to report", "at least one plan")
    comparison = compare(problem, plans, simulate=simulate, runs=runs, seed=seed, workers=workers, sort=sort,
                         descending=descending, progress=progress, robust=robust)
    results = comparison.results
    # compare() keeps each plan's covariance history and observability on its metrics; a
    # result that crossed a process boundary carries the figures only and is evaluated again.
    histories, observability = {}, {}
    for r in results:
        hist = getattr(r.metrics, "covariance", None)
        obs = getattr(r.metrics, "observability", None)
        if hist is None or obs is None:
            hist = predict(r.plan.problem, r.plan.schedule)
            obs = analyze(r.plan.problem, r.plan.schedule, history=hist)
        histories[r.plan.name], observability[r.plan.name] = hist, obs
    others = {}
    for r in results:
        q = r.plan.problem
        if q is not problem and q.name not in others:
            others[q.name] = q
    title = title or f"schedopt report: {problem.name}"

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # The name is chosen before the folder exists, so that an interruption at any
    # point after its creation is inside the clean-up below.
    _remove_stale(out_dir)
    # The process id in the name tells a later run whether the folder's owner is still alive.
    tmp = out_dir.parent / f".{out_dir.name}{_TMP_TAG}{os.getpid()}-{secrets.token_hex(8)}"
    try:
        try:
            os.mkdir(tmp, 0o700)
        except FileExistsError:
            tmp = None   # not ours: leave it alone
            raise
        (tmp / "figures").mkdir()
        figs = _draw_figures(tmp / "figures", results, histories, observability, runs, seed, comparison.robustness)
        plan_data, designs = _plan_details(results, observability)
        versions = software_versions()
        created = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()
        simulated = any(r.simulation is not None for r in results)
        grid, obs_table = _observability_json(results, observability, grid_plan(results))
        data = jsonable({
            "version": RESULTS_VERSION, "created_utc": created, "title": title, "command": command,
            "problem": _describe_json(problem),
            "assumed": assumed_values(problem),
            "other_problems": {n: _describe_json(q) for n, q in others.items()},
            "comparison": comparison.to_dict(),
            "monte_carlo": {"runs": int(runs), "seed": int(seed)} if simulated else None,
            "plans": plan_data,
            "figures": [{k: f[k] for k in ("id", "section", "title", "file")} for f in figs],
            "observability_grid": grid,
            "observability_table": obs_table,
            "statistics": _statistics_json(comparison.rows, simulated),
            "software": versions,
            "wall_s": time.perf_counter() - t_start,
        })
        atomic_write_text(tmp / "results.json", json.dumps(data, indent=2, allow_nan=False) + "\n")
        header, cells = table_cells(comparison.rows)
        marks = [vs_best(r) for r in comparison.rows]
        context = {
            "warnings": comparison.warnings, "practically_unobservable": _practically_unobservable(results),
            "title": title, "created": created, "command": command, "problem": problem,
            "summary": _summary(problem), "assumed": format_assumed(problem),
            "others": [{"name": n, "source": q.source, "description": q.description,
                        "differences": _differences(q, problem)} for n, q in others.items()],
            "header": header, "cells": cells, "marks": marks, "legend": table_legend(comparison.rows),
            "best_mc": _statistics_json(comparison.rows, simulated),
            "skipped": comparison.skipped, "sort": comparison.sort,
            "sections": _sections(figs), "simulated": simulated, "runs": runs, "seed": seed,
            "designs": designs, "versions": versions, "schedules": _schedules(results),
            "robustness": _robustness_context(comparison.robustness),
        }
        env = _environment()
        atomic_write_text(tmp / "report.html", env.get_template("report.html.j2").render(**context))
        atomic_write_text(tmp / "report.md", env.get_template("report.md.j2").render(**context))
        _open_permissions(tmp)
        _check_target(out_dir)
        _publish(tmp, out_dir)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Report(out_dir, out_dir / "report.html", out_dir / "report.md", out_dir / "results.json",
                  [out_dir / f["file"] for f in figs], comparison, data, time.perf_counter() - t_start)
