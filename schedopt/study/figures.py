"""Summary figures of a study (matplotlib, headless, written atomically).

For every swept axis X other than ``family.positions`` (numeric axes on a linear
scale, others as categories):

``heading_sigma_vs_<X>.png``
    Predicted heading 1-sigma [arcsec] against X, one line per number of positions
    (Monte Carlo 1-sigma as open markers when the study simulates; ``[[marks]]`` as
    stars), one panel per combination of the remaining axes.
``schedule_vs_<X>.png``
    Designed index angles (mod 360) [deg] and dwells [s] against X, one line per
    position of every N, one row of panels per combination of the remaining axes.

``min_time_vs_<X>.png``
    For a study of minimum-time designs (``objective.min_time``): the shortest fine
    alignment [s] that meets the heading target against X (the target itself, typically),
    one line per number of positions; a point where no time up to the bound meets the
    target is a cross at the bound.

A figure that would need more than :data:`MAX_PANELS` panels is not drawn (the
table has the data). Failed points leave gaps.
"""

import io
import itertools

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .._io import atomic_write_bytes
from ..keys import BY_PATH
from .point import ERROR

MAX_PANELS = 12
#: Where the index angles of the schedule figure wrap [deg].
ANGLE_SEAM = 10.0
POSITIONS_AXIS = "family.positions"
#: Labels of sweep axes that are not problem keys.
_LABELS = {"imu.grade": "IMU grade"}
_STYLES = ("-", "--", ":", "-.")
_FAILED = ("failed", ERROR, "infeasible")


def axis_label(axis):
    """Axis label with unit for a sweep axis.

    Parameters
    ----------
    axis : Axis
        A sweep axis of the study.

    Returns
    -------
    str
        The problem key's label from :data:`schedopt.keys.BY_PATH` (``"IMU grade"`` for
        the grade axis), else ``"<key> [<unit>]"`` or the bare key without a unit.
    """
    if axis.key in _LABELS:
        return _LABELS[axis.key]
    k = BY_PATH.get(axis.key)
    if k is not None and k.label:
        return k.label
    return f"{axis.key} [{axis.unit}]" if axis.unit else axis.key


def _numeric(axis):
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in axis.values)


def _fmt(v):
    if isinstance(v, list):
        return "+".join(str(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def _x_of(axis, value):
    return float(value) if _numeric(axis) else float(axis.values.index(value))


def _panels(study, x_axis):
    others = [a for a in study.axes if a.key not in (x_axis.key, POSITIONS_AXIS) and len(a.values) > 1]
    combos = list(itertools.product(*(a.values for a in others)))
    return others, combos


def _select(study, records, fixed):
    """Records matching ``{axis key: value}``."""
    return [r for r in records if all(r["params"].get(k) == v for k, v in fixed.items())]


def _group_values(study):
    for a in study.axes:
        if a.key == POSITIONS_AXIS:
            return list(a.values)
    return [None]


def _colors(n):
    from matplotlib import colormaps
    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _heading(rec):
    m = rec.get("metrics") or {}
    return (m.get("predicted_sigma_arcsec") or {}).get("heading")


def _mc_heading(rec):
    s = (rec.get("simulation") or {}).get("heading_error_arcsec") or {}
    return s.get("one_sigma")


def _positions(rec):
    return len((rec.get("schedule") or {}).get("positions", [])) or None


def _series(x_axis, recs, value_fn):
    pts = []
    for r in recs:
        if r["status"] in _FAILED:
            continue
        y = value_fn(r)
        if y is not None:
            pts.append((_x_of(x_axis, r["params"][x_axis.key]), y))
    pts.sort()
    return np.array([p[0] for p in pts]), np.array([p[1] for p in pts])


def _finish_x(ax, x_axis):
    ax.set_xlabel(axis_label(x_axis))
    if not _numeric(x_axis):
        ax.set_xticks(range(len(x_axis.values)))
        ax.set_xticklabels([_fmt(v) for v in x_axis.values])
    ax.grid(True, alpha=0.3)


def _title(others, combo):
    return ", ".join(f"{a.key} = {_fmt(v)}" for a, v in zip(others, combo))


def _suptitle(fig, axs, others, text):
    # Panels titled by the other axes' values need a figure title; otherwise the
    # title goes on the panels, clear of a legend outside the plot.
    if others:
        fig.suptitle(text, fontsize=11)
    else:
        for ax in axs[0]:
            ax.set_title(text, fontsize=10)


def _save(fig, path):
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    return path


def _n_label(n, rec_sample):
    if n is not None:
        return f"N = {n}"
    return f"N = {_positions(rec_sample)}" if rec_sample is not None else "designed"


def _orientation(angle_deg):
    """Angle mod 360 in [-ANGLE_SEAM, 360 - ANGLE_SEAM) [deg].

    Angles 360 deg apart are the same IMU orientation (the table keeps the signed
    angles, which also tell the direction of each rotation); the seam sits just
    below 0 so that 0 and 359.9999 deg do not land at opposite ends.
    """
    return (angle_deg + ANGLE_SEAM) % 360.0 - ANGLE_SEAM


def heading_figure(study, records, x_axis, path):
    """Heading 1-sigma against one axis; returns the path or None when not drawn.

    Parameters
    ----------
    study : Study
        The study (axes, marks, ``simulate``, ``runs``, ``name``).
    records : list of dict
        Journal records (:func:`schedopt.study.runner.run_study`); failed points leave gaps.
    x_axis : Axis
        Sweep axis on the horizontal axis; the other axes with more than one value
        (but ``family.positions``, one line per value) make the panels.
    path : str or Path
        PNG file to write (atomically).

    Returns
    -------
    str or Path or None
        ``path``; None when the figure is not drawn (more than :data:`MAX_PANELS`
        panels).
    """
    others, combos = _panels(study, x_axis)
    if len(combos) > MAX_PANELS:
        return None
    groups = _group_values(study)
    colors = _colors(len(groups))
    ncols = min(3, len(combos))
    nrows = -(-len(combos) // ncols)
    fig = Figure(figsize=(8.4 if ncols == 1 else 4.6 * ncols + 2.4, 4.2 if nrows == 1 else 3.4 * nrows),
                 layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    all_y = []
    for i, combo in enumerate(combos):
        ax = axs[i // ncols][i % ncols]
        sub = _select(study, records, dict(zip((a.key for a in others), combo)))
        for g, c in zip(groups, colors):
            recs = sub if g is None else [r for r in sub if r["params"].get(POSITIONS_AXIS) == g]
            x, y = _series(x_axis, recs, _heading)
            if len(x):
                ax.plot(x, y, "o-", color=c, ms=4, label=_n_label(g, recs[0] if recs else None) + " predicted")
                all_y.extend(y)
            if study.simulate:
                x, y = _series(x_axis, recs, _mc_heading)
                if len(x):
                    ax.plot(x, y, "s", mfc="none", color=c, ms=6, label=_n_label(g, recs[0] if recs else None)
                            + f" Monte Carlo ({study.runs} runs)")
                    all_y.extend(y)
        for m in study.marks:
            if m.axis != x_axis.key:
                continue
            c = colors[groups.index(m.positions)] if m.positions in groups else "k"
            ax.plot([m.x], [m.heading_sigma_arcsec], "*", color=c, ms=12, mec="k", mew=0.6, label=m.label)
            all_y.append(m.heading_sigma_arcsec)
        if others:
            ax.set_title(_title(others, combo), fontsize=9)
        _finish_x(ax, x_axis)
    for j in range(len(combos), nrows * ncols):
        axs[j // ncols][j % ncols].set_visible(False)
    for row in axs:
        row[0].set_ylabel("heading error 1-sigma [arcsec]")
    pos = [v for v in all_y if v > 0]
    if pos and max(pos) / min(pos) > 20:
        axs[0][0].set_yscale("log")
    handles, labels = axs[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=8)
    _suptitle(fig, axs, others, f"{study.name}: heading accuracy")
    return _save(fig, path)


def schedule_figure(study, records, x_axis, path):
    """Designed angles and dwells against one axis; returns the path or None when not drawn.

    Parameters
    ----------
    study : Study
        The study (axes, marks, ``simulate``, ``runs``, ``name``).
    records : list of dict
        Journal records (:func:`schedopt.study.runner.run_study`); failed points leave gaps.
    x_axis : Axis
        Sweep axis on the horizontal axis; the other axes with more than one value
        (but ``family.positions``, one line per value) make the panels.
    path : str or Path
        PNG file to write (atomically).

    Returns
    -------
    str or Path or None
        ``path``; None when the figure is not drawn (more than ``MAX_PANELS // 2``
        rows of panels, or no schedule of two or more positions).
    """
    others, combos = _panels(study, x_axis)
    if len(combos) > MAX_PANELS // 2:
        return None
    groups = _group_values(study)
    colors = _colors(len(groups))
    nrows = len(combos)
    fig = Figure(figsize=(12.0, 3.6 * nrows), layout="constrained")
    axs = fig.subplots(nrows, 2, squeeze=False)
    drawn = False
    for i, combo in enumerate(combos):
        sub = _select(study, records, dict(zip((a.key for a in others), combo)))
        for g, c in zip(groups, colors):
            recs = sub if g is None else [r for r in sub if r["params"].get(POSITIONS_AXIS) == g]
            n = max((_positions(r) or 0 for r in recs), default=0)
            if n < 2:
                continue  # one position: nothing designed
            for k in range(n):
                style = _STYLES[k % len(_STYLES)]
                for col, field in ((0, "angle_deg"), (1, "dwell_s")):
                    def value(r, k=k, field=field):
                        p = (r.get("schedule") or {}).get("positions", [])
                        if k >= len(p):
                            return None
                        return _orientation(p[k][field]) if field == "angle_deg" else p[k][field]
                    x, y = _series(x_axis, recs, value)
                    if len(x):
                        drawn = True
                        axs[i][col].plot(x, y, "o" + style, color=c, ms=3,
                                         label=f"{_n_label(g, recs[0])}, position {k + 1}")
        for col, label in ((0, "index angle mod 360 [deg]"), (1, "dwell [s]")):
            ax = axs[i][col]
            ax.set_ylabel(label)
            if others:
                ax.set_title(_title(others, combo), fontsize=9)
            _finish_x(ax, x_axis)
    if not drawn:
        return None
    handles, labels = axs[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=8)
    _suptitle(fig, axs, others, f"{study.name}: designed schedules")
    return _save(fig, path)


def _min_time(rec):
    return (rec.get("min_time") or {}).get("min_time_s")


def min_time_figure(study, records, x_axis, path):
    """Minimum alignment time against one axis; returns the path or None when not drawn.

    Parameters
    ----------
    study : Study
        The study (axes, marks, ``simulate``, ``runs``, ``name``).
    records : list of dict
        Journal records (:func:`schedopt.study.runner.run_study`); failed points leave gaps.
    x_axis : Axis
        Sweep axis on the horizontal axis; the other axes with more than one value
        (but ``family.positions``, one line per value) make the panels.
    path : str or Path
        PNG file to write (atomically).

    Returns
    -------
    str or Path or None
        ``path``; None when the figure is not drawn (more than :data:`MAX_PANELS`
        panels, or no minimum-time result to show).
    """
    others, combos = _panels(study, x_axis)
    if len(combos) > MAX_PANELS:
        return None
    groups = _group_values(study)
    colors = _colors(len(groups))
    ncols = min(3, len(combos))
    nrows = -(-len(combos) // ncols)
    fig = Figure(figsize=(8.4 if ncols == 1 else 4.6 * ncols + 2.4, 4.2 if nrows == 1 else 3.4 * nrows),
                 layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    drawn = False
    for i, combo in enumerate(combos):
        ax = axs[i // ncols][i % ncols]
        sub = _select(study, records, dict(zip((a.key for a in others), combo)))
        for g, c in zip(groups, colors):
            recs = sub if g is None else [r for r in sub if r["params"].get(POSITIONS_AXIS) == g]
            x, y = _series(x_axis, recs, _min_time)
            label = _n_label(g, recs[0] if recs else None)
            if len(x):
                drawn = True
                ax.plot(x, y, "o-", color=c, ms=4, label=label)
            miss = [r for r in recs if r["status"] == "infeasible" and (r.get("min_time") or {}).get("time_bound_s")]
            if miss:
                drawn = True
                ax.plot([_x_of(x_axis, r["params"][x_axis.key]) for r in miss],
                        [r["min_time"]["time_bound_s"] for r in miss], "x", color=c, ms=7, mew=1.5,
                        label=f"{label}: not met within the bound")
        if others:
            ax.set_title(_title(others, combo), fontsize=9)
        _finish_x(ax, x_axis)
    if not drawn:
        return None
    for j in range(len(combos), nrows * ncols):
        axs[j // ncols][j % ncols].set_visible(False)
    for row in axs:
        row[0].set_ylabel("shortest fine alignment meeting the target [s]")
    handles, labels = axs[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=8)
    _suptitle(fig, axs, others, f"{study.name}: minimum alignment time")
    return _save(fig, path)


def write_figures(study, records, out_dir):
    """Draw every summary figure into ``out_dir``; returns the paths written.

    Parameters
    ----------
    study : Study
        The study.
    records : list of dict
        Journal records in sweep order.
    out_dir : Path
        Existing folder the PNG files are written to.

    Returns
    -------
    list of Path
        The figures written, in drawing order (empty when none could be drawn).
    """
    paths = []
    candidates = [a for a in study.axes if a.key != POSITIONS_AXIS and len(a.values) > 1]
    candidates.sort(key=lambda a: not _numeric(a))  # numeric axes first, stable otherwise
    min_time = any(r.get("min_time") for r in records)
    for a in candidates:
        stem = a.key.replace(".", "_")
        figures = ((heading_figure, f"heading_sigma_vs_{stem}.png"), (schedule_figure, f"schedule_vs_{stem}.png"))
        if min_time and _numeric(a):
            figures = ((min_time_figure, f"min_time_vs_{stem}.png"),) + figures
        for fn, name in figures:
            p = fn(study, records, a, out_dir / name)
            if p is not None:
                paths.append(p)
    if not candidates and any(a.key == POSITIONS_AXIS for a in study.axes):
        a = next(a for a in study.axes if a.key == POSITIONS_AXIS)
        p = _positions_figure(study, records, a, out_dir / "heading_sigma_vs_family_positions.png")
        if p is not None:
            paths.append(p)
    return paths


def _positions_figure(study, records, axis, path):
    x, y = _series(axis, records, _heading)
    if not len(x):
        return None
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(x, y, "o-", label="predicted")
    ax.set_ylabel("heading error 1-sigma [arcsec]")
    _finish_x(ax, axis)
    ax.legend(fontsize=8)
    fig.suptitle(f"{study.name}: predicted heading accuracy", fontsize=11)
    return _save(fig, path)
