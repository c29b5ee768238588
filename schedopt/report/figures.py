"""Figures specific to reports: schedule time lines, equivalent drift, Monte Carlo errors.

Every function draws on a new :class:`matplotlib.figure.Figure` (no pyplot state,
nothing to close, safe without a display), sized for a 6.5 in text width with 9 pt
type, units on every axis and attitude errors in arcsec. ``plans`` are
:class:`schedopt.compare.Plan` objects, or anything with ``name``, ``schedule`` and
``problem`` attributes.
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

from .. import units
from ..equivalent import equivalent_gyro_drift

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
    """Report type sizes and grid, for figures drawn inside the block."""
    with matplotlib.rc_context(RC):
        yield


def new_figure(height_in, width_in=WIDTH_IN, layout="constrained"):
    """A Figure (constrained layout by default) with an Agg canvas attached; sizes [in]."""
    fig = Figure(figsize=(width_in, height_in), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def figure_png(fig, dpi=DPI):
    """PNG bytes of a figure (drawn under the report style)."""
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


def _rows(n, per_row_in, extra_in=0.7):
    return extra_in + per_row_in * n


def plot_schedule_timeline(plans):
    """Gimbal angle against time for every plan, dwells and rotations shaded.

    Parameters
    ----------
    plans : sequence of Plan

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
            ax.set_ylim(lo - 0.12 * max(hi - lo, 90.0), hi + 0.12 * max(hi - lo, 90.0))
            ax.yaxis.set_major_locator(MultipleLocator(90.0 if hi - lo > 200 else 45.0))
            ax.set_ylabel("angle [deg]")
            ax.set_title(f"{plan.name}  (rotations {s.rotation_time:.1f} s of {s.total:.0f} s)", loc="left")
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
    schedule : Schedule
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
            a_d.set_ylabel("drift [deg/h]")
            a_i.set_ylabel("integral [arcsec]")
            a_d.set_title(plan.name, loc="left")
            end = integ[-1] / units.ARCSEC
            a_i.set_title(f"end: E {end[0]:.2f}, N {end[1]:.2f} arcsec", loc="right")
        handles = [Line2D([], [], color="tab:blue", label="east"),
                   Line2D([], [], color="tab:red", ls="--", label="north"),
                   Patch(color=DWELL_COLOUR, label="dwell"), Patch(color=ROTATION_COLOUR, label="rotation")]
        fig.legend(handles=handles, loc="outside upper center", ncols=len(handles), frameon=False)
        axes[-1, 0].set_xlabel("time in fine alignment [s]")
        axes[-1, 1].set_xlabel("time in fine alignment [s]")
    return fig


def plot_observability(plan_name, result, ncols=4):
    """The paper's figure 1 for one plan: right-singular vectors of the observability matrix.

    Draws :func:`schedopt.figures.plot_observability_bars` on a report-sized grid.

    Parameters
    ----------
    plan_name : str
    result : ObservabilityResult
    ncols : int
        Panels per row.

    Returns
    -------
    Figure
    """
    from ..figures import plot_observability_bars
    n = result.n_states
    nrows = int(np.ceil(n / ncols))
    with style():
        # A fixed grid: constrained layout would double the drawing time of the many
        # mathtext tick labels.
        height = 0.55 + 1.55 * nrows
        fig = new_figure(height, layout=None)
        axes = fig.subplots(nrows, ncols, squeeze=False, gridspec_kw={
            "left": 0.08, "right": 0.99, "top": 1.0 - 0.5 / height, "bottom": 0.45 / height,
            "hspace": 0.75, "wspace": 0.32}).ravel()
        plot_observability_bars(result, ax=axes[:n])
        for ax in axes[n:]:
            ax.set_visible(False)
        for ax in axes[:n]:
            ax.grid(False)
        fig.suptitle(f"{plan_name}: right-singular vectors of the scaled observability matrix, "
                     f"rank {result.rank} of {n}")
    return fig


def plot_heading_sigma(histories):
    """Predicted heading 1-sigma against time for every plan (log scale).

    Draws :func:`schedopt.figures.plot_heading_sigma` on a report-sized figure.

    Parameters
    ----------
    histories : dict of str -> CovarianceHistory

    Returns
    -------
    Figure
    """
    from ..figures import plot_heading_sigma as draw
    with style():
        fig = new_figure(3.6)
        ax = fig.add_subplot()
        draw(histories, ax=ax)
        ax.set_xlabel("time in fine alignment [s]")
        ax.set_ylabel("predicted heading 1-sigma [arcsec]")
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
        One panel per plan: the final heading errors [arcsec], the filter's
        predicted +-1 sigma band (shaded, dashed edges) and the sample mean.
    """
    items = list(simulations.items())
    if not items:
        raise ValueError("no simulations to plot")
    ncols = 2 if len(items) > 1 else 1
    nrows = int(np.ceil(len(items) / ncols))
    with style():
        fig = new_figure(0.5 + 2.1 * nrows)
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for ax, (name, sim) in zip(axes, items):
            e = np.asarray(sim.errors)[:, 2] / units.ARCSEC
            sig = float(np.asarray(sim.predicted_sigma)[2]) / units.ARCSEC
            nb = bins or int(np.clip(np.sqrt(len(e)), 5, 30))
            half = max(1.15 * np.max(np.abs(e)), 1.6 * sig)
            ax.axvspan(-sig, sig, color="#dde6f5", lw=0, zorder=0)
            counts, _, _ = ax.hist(e, bins=nb, range=(-half, half), color="tab:blue", edgecolor="k",
                                   linewidth=0.4, zorder=2)
            ax.axvline(-sig, color="k", ls="--", lw=1.0, label=f"predicted $\\pm 1\\sigma$ = {sig:.1f}\"")
            ax.axvline(sig, color="k", ls="--", lw=1.0)
            ax.axvline(float(np.mean(e)), color="tab:red", lw=1.2, label=f"mean {np.mean(e):.1f}\"")
            rms = float(np.sqrt(np.mean(e**2)))
            ax.set_title(f"{name}\n{len(e)} runs, RMS {rms:.1f}\"", loc="left")
            ax.set_xlabel("heading error [arcsec]")
            ax.set_ylabel("runs [-]")
            ax.set_xlim(-half, half)
            ax.set_ylim(0.0, 1.5 * max(float(np.max(counts)), 1.0))   # headroom for the legend
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.legend(loc="upper right", fontsize=7)
        for ax in axes[len(items):]:
            ax.set_visible(False)
    return fig
