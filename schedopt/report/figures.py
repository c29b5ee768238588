"""Figures specific to reports: schedule time lines, equivalent drift, observability, Monte Carlo errors.

Every function draws on a new :class:`matplotlib.figure.Figure` (no pyplot state,
nothing to close, safe without a display), sized for a 6.5 in text width with 9 pt
type, units on every axis and attitude errors in arcsec. ``plans`` are
:class:`schedopt.compare.Plan` objects, or anything with ``name``, ``schedule`` and
``problem`` attributes. Each figure stays legible from 1 to 12 plans and for the
12-, 18- and 30-state error models: long plan names are shortened in the middle to
the space they have, and no two labels overlap (the tests check the drawn label
boxes with :func:`schedopt.figures.text_overlaps`).
"""

import io
from contextlib import contextmanager

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator, MultipleLocator

from .. import stats, units
from ..equivalent import equivalent_gyro_drift
from ..figures import fit_text, plain_text, text_size_pt

#: Text width the figures are drawn for [in].
WIDTH_IN = 6.5
#: Raster resolution of the embedded PNG images [dots per inch].
DPI = 150
#: Type sizes [pt]: legible at print size.
RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
      "legend.fontsize": 8, "figure.titlesize": 10, "axes.grid": True, "grid.linewidth": 0.4,
      "grid.alpha": 0.5, "lines.linewidth": 1.2}
#: Shading of the time line: dwells and rotations.
DWELL_COLOUR = "#d9ecd0"
ROTATION_COLOUR = "#f6c9a8"
_AXIS_STYLE = {"z": ("tab:blue", "-"), "x": ("tab:red", "--"), "y": ("tab:green", ":")}
_AXIS_INDEX = {"z": 0, "x": 1, "y": 2}


@contextmanager
def style():
    """Report type sizes and grid, for figures drawn inside the block.

    Yields
    ------
    None
        The block runs with :data:`RC` applied to matplotlib's rc parameters; the
        previous ones are restored on leaving it.
    """
    with matplotlib.rc_context(RC):
        yield


def new_figure(height_in, width_in=WIDTH_IN, layout="constrained"):
    """A Figure (constrained layout by default) with an Agg canvas attached; sizes [in].

    Parameters
    ----------
    height_in : float
        Figure height [in].
    width_in : float
        Figure width [in] (default the text width :data:`WIDTH_IN`).
    layout : str or None
        Matplotlib layout engine (``"constrained"``, ``"tight"``, ..., None for none).

    Returns
    -------
    matplotlib.figure.Figure
        The empty figure.
    """
    fig = Figure(figsize=(width_in, height_in), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def figure_png(fig, dpi=DPI):
    """PNG bytes of a figure (drawn under the report style).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    dpi : float
        Raster resolution [dots per inch].

    Returns
    -------
    bytes
        The PNG file content.
    """
    buf = io.BytesIO()
    with style():
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _samples(schedule, step=0.05):
    """Plot times [s] of a schedule and the times to evaluate it at, both (K,).

    Each dwell gives its start and end, evaluated at its middle (the values are
    constant, and an instantaneous rotation then shows as a jump at a repeated
    time); each rotation is sampled at most ``step`` apart.
    """
    ts, te = [], []
    for kind, _, t0, t1 in schedule.segments():
        if t1 <= t0:
            continue
        if kind == "dwell":
            ts.append(np.array([t0, t1]))
            te.append(np.full(2, 0.5 * (t0 + t1)))
        else:
            tt = np.linspace(t0, t1, max(8, int(np.ceil((t1 - t0) / step))) + 1)
            ts.append(tt)
            te.append(tt)
    return np.concatenate(ts), np.concatenate(te)


def _shade(ax, schedule):
    for kind, _, t0, t1 in schedule.segments():
        if t1 > t0:
            ax.axvspan(t0, t1, color=DWELL_COLOUR if kind == "dwell" else ROTATION_COLOUR, lw=0, zorder=0)
        elif kind == "rotation":
            # An instantaneous rotation: a line where the span would be.
            ax.axvline(t0, color=ROTATION_COLOUR, lw=2.0, zorder=0.5)


def _per_row(n, per_row_in):
    # Beyond four plans the rows get lower, so that twelve plans still fit a page.
    return per_row_in if n <= 4 else 0.78 * per_row_in


def _rows(n, per_row_in, extra_in=0.7):
    return extra_in + _per_row(n, per_row_in) * n


def _angle_step(span_deg, axes_in):
    """Tick step [deg] of a gimbal-angle axis: a multiple of 45 deg with labels at least 1.6 lines apart."""
    room = max(2, int(72.0 * axes_in // (1.6 * RC["ytick.labelsize"])))
    for step in (45.0, 90.0, 180.0, 360.0, 720.0):
        if span_deg / step + 1 <= room:
            return step
    return 1440.0


def _name_width_pt(share=1.0, margin_in=0.75):
    """Width a panel title may take: a share of the text width less the axis labels [pt]."""
    return 72.0 * (share * WIDTH_IN - margin_in)


def plot_schedule_timeline(plans):
    """Gimbal angle against time for every plan, dwells and rotations shaded.

    Parameters
    ----------
    plans : sequence of Plan
        The plans (at least one).

    Returns
    -------
    Figure
        One panel per plan (shared time axis): the angle [deg] of every gimbal the
        plan moves, dwells shaded green and rotations orange.
    """
    plans = list(plans)
    if not plans:
        raise ValueError("no plans to plot")
    with style():
        fig = new_figure(_rows(len(plans), 1.05))
        axes = fig.subplots(len(plans), 1, sharex=True, squeeze=False)[:, 0]
        used = set()
        for ax, plan in zip(axes, plans):
            s = plan.schedule
            t, te = _samples(s)
            g = s.gimbal(te) / units.DEG
            _shade(ax, s)
            for axis in dict.fromkeys(s.axes):
                colour, ls = _AXIS_STYLE[axis]
                ax.plot(t, g[:, _AXIS_INDEX[axis]], color=colour, ls=ls)
                used.add(axis)
            lo, hi = float(np.min(g[:, [_AXIS_INDEX[a] for a in set(s.axes)]])), \
                float(np.max(g[:, [_AXIS_INDEX[a] for a in set(s.axes)]]))
            pad = 0.12 * max(hi - lo, 90.0)
            ax.set_ylim(lo - pad, hi + pad)
            # The axes is the row less its title and the gap to the next row.
            step = _angle_step(hi - lo + 2 * pad, _per_row(len(plans), 1.05) - 0.4)
            ax.yaxis.set_major_locator(MultipleLocator(max(step, 90.0 if hi - lo > 200 else 45.0)))
            ax.set_ylabel("angle [deg]")
            tail = f"  (rotations {s.rotation_time:.1f} s of {s.total:.0f} s)"
            room = _name_width_pt() - text_size_pt(tail, RC["axes.titlesize"])[0]
            ax.set_title(fit_text(plan.name, room, RC["axes.titlesize"]) + tail, loc="left")
            ax.set_xlim(0.0, max(p.schedule.total for p in plans))
        axes[-1].set_xlabel("time in fine alignment [s]")
        handles = [Patch(color=DWELL_COLOUR, label="dwell"), Patch(color=ROTATION_COLOUR, label="rotation")]
        handles += [Line2D([], [], color=_AXIS_STYLE[a][0], ls=_AXIS_STYLE[a][1],
                                            label=f"{a} gimbal") for a in ("z", "x", "y") if a in used]
        fig.legend(handles=handles, loc="outside upper center", ncols=len(handles), frameon=False)
    return fig


def horizontal_drift_history(problem, schedule, step=0.05):
    """Equivalent horizontal gyro drift along a schedule and its running integral.

    The problem's 1-sigma gyro errors are taken as the actual constant errors
    (bias, scale factor and misalignment), so the curves show how the schedule
    modulates a drift of that size (paper eq. 8, rotations included).

    Parameters
    ----------
    problem : Problem
        Its attitude, Earth rate and 1-sigma gyro errors.
    schedule : Schedule
        The schedule.
    step : float
        Sampling step inside rotations [s]; dwells are constant.

    Returns
    -------
    t : ndarray (K,)
        Times [s], non-decreasing: each dwell contributes its start and end, each
        rotation its samples, so an instantaneous rotation shows as a jump (the same
        time twice).
    drift_en : ndarray (K, 2)
        East and north equivalent drift [rad/s].
    integral_en : ndarray (K, 2)
        Running integral of ``drift_en`` from 0 to ``t`` [rad]: exact over dwells,
        trapezoidal rule over the samples of a rotation.
    """
    g = problem.imu.gyro
    t, te = _samples(schedule, step)
    d = equivalent_gyro_drift(schedule, problem.attitude.mat_nb, problem.site.rate_n, te, g.bias,
                              g.scale_factor, g.misalignment_matrix)[:, :2]
    # Within a segment the integrand is continuous: constant over a dwell (where the
    # trapezoid is exact) and smooth over a rotation; a jump sits at a repeated time
    # and adds nothing.
    inc = 0.5 * (d[1:] + d[:-1]) * np.diff(t)[:, None]
    return t, d, np.vstack([np.zeros((1, 2)), np.cumsum(inc, axis=0)])


def plot_equivalent_drift(plans):
    """Equivalent horizontal drift against time and its running integral, per plan.

    Parameters
    ----------
    plans : sequence of Plan
        The plans (at least one).

    Returns
    -------
    Figure
        One row per plan: left the east and north equivalent drift [deg/h], right
        their running integrals [arcsec], the time line shaded as in
        :func:`plot_schedule_timeline`.
    """
    plans = list(plans)
    if not plans:
        raise ValueError("no plans to plot")
    with style():
        fig = new_figure(_rows(len(plans), 1.25))
        axes = fig.subplots(len(plans), 2, sharex=True, squeeze=False)
        tmax = max(p.schedule.total for p in plans)
        for (a_d, a_i), plan in zip(axes, plans):
            t, d, integ = horizontal_drift_history(plan.problem, plan.schedule)
            for ax in (a_d, a_i):
                _shade(ax, plan.schedule)
                ax.set_xlim(0.0, tmax)
            a_d.plot(t, d[:, 0] / units.DPH, color="tab:blue", label="east")
            a_d.plot(t, d[:, 1] / units.DPH, color="tab:red", ls="--", label="north")
            a_i.plot(t, integ[:, 0] / units.ARCSEC, color="tab:blue", label="east")
            a_i.plot(t, integ[:, 1] / units.ARCSEC, color="tab:red", ls="--", label="north")
            # Low rows have no room for long axis labels: the units stay, the words go to the title.
            a_d.set_ylabel("drift [deg/h]" if len(plans) <= 4 else "[deg/h]")
            a_i.set_ylabel("integral [arcsec]" if len(plans) <= 4 else "[arcsec]")
            a_d.set_title(fit_text(plan.name, _name_width_pt(0.5, 0.6), RC["axes.titlesize"]), loc="left")
            end = integ[-1] / units.ARCSEC
            a_i.set_title(f"end: E {end[0]:.2f}, N {end[1]:.2f} arcsec", loc="right")
        handles = [Line2D([], [], color="tab:blue", label="east"),
                   Line2D([], [], color="tab:red", ls="--", label="north"),
                   Patch(color=DWELL_COLOUR, label="dwell"), Patch(color=ROTATION_COLOUR, label="rotation")]
        heading = (None if len(plans) <= 4
                   else "left: equivalent horizontal drift [deg/h]; right: its running integral [arcsec]")
        fig.legend(handles=handles, loc="outside upper center", ncols=len(handles), frameon=False, title=heading,
                   title_fontsize=RC["axes.titlesize"])
        axes[-1, 0].set_xlabel("time in fine alignment [s]")
        axes[-1, 1].set_xlabel("time in fine alignment [s]")
    return fig


def plot_observability(plan_name, result, ncols=None):
    """The paper's figure 1 for one plan: right-singular vectors of the observability matrix.

    Draws :func:`schedopt.figures.observability_bar_figure` at the report width: one
    panel per singular value, every bar named when the states fit (12-state model),
    one symbol per state group otherwise (18 and 30 states).

    Parameters
    ----------
    plan_name : str
        Plan name, in the title.
    result : ObservabilityResult
        Observability analysis of the plan (:func:`schedopt.observability.analyze`).
    ncols : int, optional
        Panels per row (default: the most that keep the labels apart).

    Returns
    -------
    Figure
        The bar-chart figure.
    """
    from ..figures import observability_bar_figure
    with style():
        tail = f": right-singular vectors of the scaled TOM, rank {result.rank} of {result.n_states}"
        room = 72.0 * (WIDTH_IN - 0.2) - text_size_pt(tail, 10)[0]
        fig = observability_bar_figure(result, width_in=WIDTH_IN, ncols=ncols,
                                       title=fit_text(plan_name, room, 10) + tail)
    return fig


def plot_observability_map(observability):
    """Plans x states: SVD observability degree and predicted-to-prior 1-sigma.

    Draws :func:`schedopt.figures.plot_observability_map` at the report width.

    Parameters
    ----------
    observability : dict of str -> ObservabilityResult
        Plan name -> result with covariance degrees.

    Returns
    -------
    Figure
        The map figure.
    """
    from ..figures import plot_observability_map as draw
    with style():
        return draw(observability, width_in=WIDTH_IN)


def plot_heading_sigma(histories):
    """Predicted heading 1-sigma against time for every plan (log scale).

    Draws :func:`schedopt.figures.plot_heading_sigma` on a report-sized figure, the
    legend below the axes in as many columns as the names allow.

    Parameters
    ----------
    histories : dict of str -> CovarianceHistory
        Plan name -> predicted covariance (:func:`schedopt.covariance.predict`).

    Returns
    -------
    Figure
        One curve per plan [arcsec] against time [s].
    """
    from ..figures import plot_heading_sigma as draw
    n = len(histories)
    with style():
        size = RC["legend.fontsize"]
        labels = [f"{name}: {h.attitude_sigma[-1, 2] / units.ARCSEC:.1f} arcsec" for name, h in histories.items()]
        widest = max(text_size_pt(plain_text(t), size)[0] for t in labels) + 30.0   # plus the line sample
        ncols = int(max(1, min(3, 72.0 * WIDTH_IN // widest)))
        if widest * ncols > 72.0 * WIDTH_IN:
            ncols = 1
        room = 72.0 * WIDTH_IN / ncols - 30.0
        rows = int(np.ceil(n / ncols))
        fig = new_figure(3.2 + 0.17 * rows)
        ax = fig.add_subplot()
        draw(histories, ax=ax)
        ax.get_legend().remove()
        ax.set_xlabel("time in fine alignment [s]")
        ax.set_ylabel("predicted heading 1-sigma [arcsec]")
        handles = ax.get_lines()
        for line, name, h in zip(handles, histories, histories.values()):
            tail = f": {h.attitude_sigma[-1, 2] / units.ARCSEC:.1f} arcsec"
            line.set_label(fit_text(name, room - text_size_pt(tail, size)[0], size) + tail)
        fig.legend(handles=handles, loc="outside lower center", ncols=ncols, frameon=False)
    return fig


def _mc_rows(rows):
    return [r for r in rows if r.get("mc_heading_one_sigma_ci95_arcsec") is not None
            or r.get("mc_heading_rms_ci95_arcsec") is not None]


#: Marker colours of the Monte Carlo interval figure, by :func:`schedopt.compare.vs_best`.
VS_BEST_COLOURS = {"best": "tab:green", "tie": "tab:blue", "worse": "0.55"}


def plot_mc_intervals(rows):
    """Monte Carlo heading 1-sigma and mean of every plan with their 95 % intervals.

    Parameters
    ----------
    rows : list of dict
        Comparison rows (:func:`schedopt.compare.plan_row`, marked by
        :func:`schedopt.compare.mark_best`); rows without Monte Carlo numbers are left out.

    Returns
    -------
    Figure
        Left: the paper's 1-sigma (dot) with its chi-square 95 % interval (bar) and the
        filter's predicted 1-sigma (open diamond), [arcsec]; the best plan's interval
        shaded across, plans not distinguishable from the best in blue, the ones that
        are worse in grey. Right: the mean heading error with its t interval against
        zero. One line per plan, in row order.
    """
    from ..compare import vs_best
    mc = _mc_rows(rows)
    if not mc:
        raise ValueError("no Monte Carlo rows to plot")
    n = len(mc)
    with style():
        size = RC["ytick.labelsize"]
        names = [r["name"] for r in mc]
        label_pt = min(max(text_size_pt(plain_text(nm), size)[0] for nm in names), 0.32 * 72.0 * WIDTH_IN)
        height = 1.15 + 0.24 * n
        fig = new_figure(height, layout=None)
        left = (label_pt + 12.0) / 72.0 / WIDTH_IN
        bottom, top = 0.62 / height, 1.0 - 0.5 / height
        gs = fig.add_gridspec(1, 2, width_ratios=(3.0, 1.3), left=left, right=0.98, bottom=bottom, top=top,
                              wspace=0.08)
        a_s = fig.add_subplot(gs[0, 0])
        a_m = fig.add_subplot(gs[0, 1], sharey=a_s)
        y = np.arange(n)[::-1]
        for k, r in zip(y, mc):
            mark = vs_best(r) or "tie"
            colour = VS_BEST_COLOURS[mark]
            value = r.get("mc_heading_one_sigma_arcsec")
            ci = r.get("mc_heading_one_sigma_ci95_arcsec")
            if value is None or ci is None:      # one run: the RMS and its interval
                value, ci = r["mc_heading_rms_arcsec"], r["mc_heading_rms_ci95_arcsec"]
            if mark == "best":
                a_s.axvspan(ci[0], ci[1], color="#d8eed8", lw=0, zorder=0)
            a_s.plot(ci, [k, k], color=colour, lw=2.2, solid_capstyle="butt", zorder=2)
            a_s.plot([value], [k], "o", color=colour, mec="k", mew=0.5, ms=5, zorder=3)
            a_s.plot([r["predicted_sigma_arcsec"]["heading"]], [k], "D", mfc="none", mec="k", ms=5, zorder=4)
            mean_ci = r.get("mc_heading_mean_ci95_arcsec")
            if mean_ci is not None:
                a_m.plot(mean_ci, [k, k], color="0.3", lw=2.0, solid_capstyle="butt")
            a_m.plot([r["mc_heading_mean_arcsec"]], [k], "o", color="0.3", ms=4)
        a_m.axvline(0.0, color="k", lw=0.8)
        a_s.set_yticks(y, [fit_text(nm, label_pt, size) for nm in names])
        a_s.set_ylim(-0.7, n - 0.3)
        a_m.tick_params(axis="y", labelleft=False)
        a_s.set_xlabel("heading 1-sigma [arcsec]")
        a_m.set_xlabel("mean [arcsec]")
        a_s.set_ylabel("")
        lo = min(min(r.get("mc_heading_one_sigma_ci95_arcsec") or r["mc_heading_rms_ci95_arcsec"]) for r in mc)
        hi = max(max(r.get("mc_heading_one_sigma_ci95_arcsec") or r["mc_heading_rms_ci95_arcsec"]) for r in mc)
        hi = max(hi, max(r["predicted_sigma_arcsec"]["heading"] for r in mc))
        a_s.set_xlim(0.0, 1.05 * hi if lo < 0.5 * hi else None)
        a_m.xaxis.set_major_locator(MaxNLocator(4, symmetric=True))
        handles = [Line2D([], [], color=VS_BEST_COLOURS["best"], marker="o", mec="k", lw=2.2, label="best"),
                   Line2D([], [], color=VS_BEST_COLOURS["tie"], marker="o", mec="k", lw=2.2,
                          label="not distinguishable"),
                   Line2D([], [], color=VS_BEST_COLOURS["worse"], marker="o", mec="k", lw=2.2, label="worse"),
                   Line2D([], [], ls="none", marker="D", mfc="none", mec="k", label="predicted")]
        fig.legend(handles=handles, loc="upper center", ncols=4, frameon=False, bbox_to_anchor=(0.5, 1.0))
    return fig


def plot_mc_heading(simulations, bins=None):
    """Monte Carlo heading errors per plan: histogram with the predicted +-1 sigma.

    Parameters
    ----------
    simulations : dict of str -> SimulationResult
        Plan name -> result of :func:`schedopt.sim.simulate` (``errors`` (runs, 3)
        pitch/roll/heading [rad], ``predicted_sigma`` (3,) [rad]).
    bins : int, optional
        Histogram bins (default about sqrt(runs), 5 to 30).

    Returns
    -------
    Figure
        One panel per plan (up to three per row): the final heading errors [arcsec],
        the filter's predicted +-1 sigma band (shaded, dashed edges) and the sample
        mean; the title gives the RMS about the truth with its 95 % chi-square
        interval, the legend the mean with its 95 % t interval; the number of runs
        is in the figure title.
    """
    items = list(simulations.items())
    if not items:
        raise ValueError("no simulations to plot")
    ncols = 1 if len(items) == 1 else (2 if len(items) <= 4 else 3)
    nrows = int(np.ceil(len(items) / ncols))
    with style():
        fig = new_figure(0.5 + (2.2 if ncols < 3 else 1.95) * nrows)
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        room = 72.0 * (WIDTH_IN / ncols - 0.55)
        for ax, (name, sim) in zip(axes, items):
            e = np.asarray(sim.errors)[:, 2] / units.ARCSEC
            sig = float(np.asarray(sim.predicted_sigma)[2]) / units.ARCSEC
            nb = bins or int(np.clip(np.sqrt(len(e)), 5, 30))
            half = max(1.15 * np.max(np.abs(e)), 1.6 * sig)
            ax.axvspan(-sig, sig, color="#dde6f5", lw=0, zorder=0)
            counts, _, _ = ax.hist(e, bins=nb, range=(-half, half), color="tab:blue", edgecolor="k",
                                   linewidth=0.4, zorder=2)
            ax.axvline(-sig, color="k", ls="--", lw=1.0, label=f"predicted $\\pm 1\\sigma$ {sig:.1f}\"")
            ax.axvline(sig, color="k", ls="--", lw=1.0)
            mean = float(np.mean(e))
            mean_label = f"mean {mean:.1f}\""
            if len(e) >= 2:
                m_lo, m_hi = stats.mean_interval(e)
                mean_label += f" [{m_lo:.1f}, {m_hi:.1f}]"
            ax.axvline(mean, color="tab:red", lw=1.2, label=mean_label)
            rms = float(np.sqrt(np.mean(e**2)))
            lo, hi = stats.rms_interval(e)
            ax.set_title(f"{fit_text(name, room, RC['axes.titlesize'])}\nRMS {rms:.1f}\" [{lo:.1f}, {hi:.1f}]",
                         loc="left")
            ax.set_xlabel("heading error [arcsec]")
            ax.set_ylabel("runs [-]")
            ax.set_xlim(-half, half)
            ax.set_ylim(0.0, 1.7 * max(float(np.max(counts)), 1.0))   # headroom for the legend
            ax.yaxis.set_major_locator(MaxNLocator(4, integer=True))
            ax.xaxis.set_major_locator(MaxNLocator(4 if ncols == 3 else 6, symmetric=True))
            ax.legend(loc="upper right", fontsize=7 if ncols < 3 else 6.5, handlelength=1.2, borderpad=0.3,
                      labelspacing=0.25)
        for ax in axes[len(items):]:
            ax.set_visible(False)
        runs = sorted({len(np.asarray(sim.errors)) for sim in simulations.values()})
        fig.suptitle(f"{'/'.join(map(str, runs))} runs per plan; brackets: 95 % intervals", fontsize=8, x=0.02,
                     ha="left")
    return fig


# -- robustness ------------------------------------------------------------------------
def _label_width(names, size, share=0.32):
    return min(max(text_size_pt(plain_text(nm), size)[0] for nm in names), share * 72.0 * WIDTH_IN)


def plot_regret_heatmap(table):
    """Regret of every plan in every scenario, with the heading 1-sigma in the cells.

    Parameters
    ----------
    table : dict
        :func:`schedopt.robust.regret_table` (``scenarios``, ``plans`` with
        ``heading_sigma_arcsec`` and ``regret``).

    Returns
    -------
    Figure
        Rows: plans (in table order); columns: scenarios. Colour: regret, sigma over the
        least sigma of any plan in the scenario (1: the best plan there), on a log scale;
        cells give the sigma [arcsec] when they are wide enough.
    """
    from matplotlib.colors import LogNorm
    plans = table["plans"]
    scen = table["scenarios"]
    if not plans or not scen:
        raise ValueError("no plans or scenarios to draw")
    reg = np.array([p["regret"] for p in plans])
    sig = np.array([p["heading_sigma_arcsec"] for p in plans])
    n, m = reg.shape
    with style():
        size = RC["ytick.labelsize"]
        names = [p["name"] for p in plans]
        label_pt = _label_width(names, size)
        height = 1.2 + 0.28 * n
        fig = new_figure(height, layout=None)
        left = (label_pt + 12.0) / 72.0 / WIDTH_IN
        box = [0.55 / height, 1.0 - 0.9 / height]
        ax = fig.add_axes([left, box[0], 0.86 - left, box[1]])
        top = max(float(reg.max()), 1.0 + 1e-6)
        im = ax.imshow(reg, cmap="Reds", norm=LogNorm(vmin=1.0, vmax=top), aspect="auto", interpolation="nearest")
        cell_pt = (0.86 - left) * 72.0 * WIDTH_IN / m
        cell_size = 6.5
        if all(text_size_pt(f"{v:.1f}", cell_size)[0] < cell_pt - 2 for v in sig.ravel()):
            for i in range(n):
                for j in range(m):
                    dark = np.log(reg[i, j]) > 0.6 * np.log(top) if top > 1 else False
                    ax.text(j, i, f"{sig[i, j]:.1f}", ha="center", va="center", fontsize=cell_size,
                            color="white" if dark else "black")
        ax.set_yticks(range(n), [fit_text(nm, label_pt, size) for nm in names])
        step = max(1, int(np.ceil(m / max(1, (0.86 - left) * 72.0 * WIDTH_IN / 14.0))))
        ax.set_xticks(range(0, m, step), [str(j + 1) for j in range(0, m, step)])
        ax.set_xlabel("scenario (numbered as in the scenario table)")
        ax.grid(False)
        cax = fig.add_axes([0.88, box[0], 0.025, box[1]])
        cb = fig.colorbar(im, cax=cax)
        # Ticks at least a tenth of the (log) bar apart, so that their labels never touch.
        ticks = [1.0]
        for t in (1.01, 1.02, 1.05, 1.1, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0):
            if t <= top and np.log(t / ticks[-1]) >= 0.1 * np.log(top):
                ticks.append(t)
        cb.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
        cb.ax.minorticks_off()
        cb.set_label("regret [-]")
        fig.suptitle("regret: heading 1-sigma / least of any plan in the scenario; cells: 1-sigma [arcsec]",
                     fontsize=8, x=0.02, ha="left")
    return fig


def plot_tornado(sensitivities):
    """Tornado chart: the heading 1-sigma with each uncertain parameter alone at its range ends.

    Parameters
    ----------
    sensitivities : dict
        :meth:`schedopt.sensitivity.SensitivityResult.to_dict` (``sigma_arcsec``, ``items``
        with ``label``, ``low``, ``high``, ``sigma_low``, ``sigma_high``, ``derivative``).

    Returns
    -------
    Figure
        One bar per parameter from the sigma at the low end to the sigma at the high end
        of its range [arcsec] (the others at their nominal values), largest swing on top;
        the line is the nominal sigma, the open markers the linear estimate
        ``sigma + d sigma / d p (p - p0)`` at the two ends.
    """
    items = [s for s in sensitivities["items"] if s.get("low") is not None]
    if not items:
        raise ValueError("no parameter with a range to draw")
    s0 = sensitivities["sigma_arcsec"]
    with style():
        size = RC["ytick.labelsize"]
        names = [s["label"].split(" [")[0] for s in items]
        ranges = [f"{_g(s['low'])} to {_g(s['high'])} {s['unit']}".strip() for s in items]
        label_pt = _label_width(names + ranges, size, 0.4)
        labels = [f"{fit_text(a, label_pt, size)}\n{fit_text(b, label_pt, size)}" for a, b in zip(names, ranges)]
        n = len(items)
        height = 1.0 + 0.42 * n
        fig = new_figure(height, layout=None)
        left = (label_pt + 12.0) / 72.0 / WIDTH_IN
        ax = fig.add_axes([left, 0.6 / height, 0.96 - left, 1.0 - 1.0 / height])
        y = np.arange(n)[::-1]
        for k, s in zip(y, items):
            lo, hi = s["sigma_low"], s["sigma_high"]
            ax.barh(k, hi - s0, left=s0, height=0.6, color="tab:red", alpha=0.8)
            ax.barh(k, lo - s0, left=s0, height=0.6, color="tab:blue", alpha=0.8)
            lin = [s0 + s["derivative"] * (s["low"] - s["nominal"]), s0 + s["derivative"] * (s["high"] - s["nominal"])]
            ax.plot(lin, [k, k], "o", mfc="none", mec="k", ms=4)
        ax.axvline(s0, color="k", lw=1.0)
        ax.set_yticks(y, labels)
        ax.set_ylim(-0.7, n - 0.3)
        ax.set_xlabel("predicted heading 1-sigma [arcsec]")
        handles = [Patch(color="tab:blue", alpha=0.8, label="low end"), Patch(color="tab:red", alpha=0.8,
                                                                              label="high end"),
                   Line2D([], [], ls="none", marker="o", mfc="none", mec="k", label="linear estimate")]
        fig.legend(handles=handles, loc="upper center", ncols=3, frameon=False, bbox_to_anchor=(0.5, 1.0))
    return fig


def _g(v):
    return f"{v:g}"


def plot_min_time(min_time):
    """Minimum fine-alignment time of every plan's pattern for the heading target.

    Parameters
    ----------
    min_time : dict
        ``{"target_arcsec", "rule", "bound_s", "plans": {name: plan_min_time}}``
        (:func:`schedopt.compare.robustness`).

    Returns
    -------
    Figure
        One bar per plan [s]; a plan that misses the target within the bound is drawn
        hatched to the bound and labelled with its sigma there.
    """
    plans = list(min_time["plans"].items())
    if not plans:
        raise ValueError("no plans to draw")
    bound = float(min_time["bound_s"])
    with style():
        size = RC["ytick.labelsize"]
        names = [nm for nm, _ in plans]
        label_pt = _label_width(names, size)
        n = len(plans)
        height = 1.1 + 0.27 * n
        fig = new_figure(height, layout=None)
        left = (label_pt + 12.0) / 72.0 / WIDTH_IN
        ax = fig.add_axes([left, 0.6 / height, 0.96 - left, 1.0 - 1.0 / height])
        y = np.arange(n)[::-1]
        for k, (_, v) in zip(y, plans):
            if v["feasible"]:
                ax.barh(k, v["min_time_s"], height=0.6, color="tab:green", alpha=0.8)
                ax.text(v["min_time_s"], k, f" {v['min_time_s']:g} s", va="center", fontsize=7)
            else:
                ax.barh(k, bound, height=0.6, color="none", edgecolor="0.5", hatch="///")
                sig = v.get("bound_heading_sigma_arcsec")
                note = f" {sig:.1f}\" at the bound" if sig is not None else " not within the bound"
                ax.text(0.02 * bound, k, note, va="center", fontsize=7,
                        bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.6})
        ax.axvline(bound, color="k", ls="--", lw=0.8)
        ax.set_xlim(0.0, 1.15 * bound)
        ax.set_yticks(y, [fit_text(nm, label_pt, size) for nm in names])
        ax.set_ylim(-0.7, n - 0.3)
        ax.set_xlabel("shortest fine alignment meeting the target [s]")
        fig.suptitle(f"target {min_time['target_arcsec']:g} arcsec ({min_time['rule']} heading 1-sigma); dashed: the "
                     "bound alignment.fine_s", fontsize=8, x=0.02, ha="left")
    return fig
