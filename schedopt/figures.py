"""Figures of the analysis results (matplotlib, headless).

Every function takes results that were already computed (it never runs an
analysis), draws on a given axes or on a new :class:`matplotlib.figure.Figure`
(no pyplot state, so figures work in threads and without a display) and returns
the Figure. :func:`save_figure` writes it atomically.
"""

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import units
from ._io import atomic_write_bytes

#: Colour of each state group, by name prefix.
_GROUP_COLOURS = {"dV": "tab:blue", "phi": "tab:red", "eps": "tab:green", "nabla": "tab:orange",
                  "kg": "tab:purple", "ka": "tab:brown", "mg": "tab:pink", "ma": "tab:olive"}


def _new_figure(figsize):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _axes(ax, figsize=(7.0, 4.0)):
    if ax is None:
        fig = _new_figure(figsize)
        return fig, fig.add_subplot()
    return ax.figure, ax


def _colour(name):
    return _GROUP_COLOURS.get(name.split("_")[0], "tab:gray")


def _label(name):
    """State name as mathtext, e.g. ``nabla_x`` -> ``$\\nabla_x$``."""
    head, _, tail = name.partition("_")
    sym = {"dV": r"\delta V", "phi": r"\phi", "eps": r"\varepsilon", "nabla": r"\nabla",
           "kg": r"k_g", "ka": r"k_a", "mg": r"m_g", "ma": r"m_a"}.get(head, head)
    if head in ("kg", "ka", "mg", "ma"):
        return f"${sym[0]}_{{{sym[2]}{tail}}}$"
    return f"${sym}_{{{tail}}}$" if tail else f"${sym}$"


def plot_observability_bars(result, ax=None, ncols=4):
    """Paper-style bar charts of the right-singular vectors (Cheng et al. 1997).

    One panel per singular value ``s_i``: the absolute components ``|v_ik|`` of its
    right-singular vector over the states, the dominant state highlighted, and
    ``s_i / s_max`` with the dominant state in the title.

    Parameters
    ----------
    result : ObservabilityResult
        From :func:`schedopt.observability.analyze`.
    ax : sequence of Axes, optional
        One axes per singular value (at least ``n_states``); default a new figure
        with a grid of ``ncols`` columns.
    ncols : int
        Columns of the new grid.

    Returns
    -------
    Figure
    """
    n = result.n_states
    if ax is None:
        nrows = int(np.ceil(n / ncols))
        fig = _new_figure((3.0 * ncols, 2.2 * nrows))
        axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(n)]
    else:
        axes = list(np.ravel(ax))
        if len(axes) < n:
            raise ValueError(f"need {n} axes, got {len(axes)}")
        fig = axes[0].figure
    s = np.asarray(result.singular_values)
    smax = s[0] if s[0] > 0 else 1.0
    x = np.arange(n)
    labels = [_label(st) for st in result.states]
    for i in range(n):
        a = axes[i]
        v = np.abs(result.right_vectors[:, i])
        dom = int(np.argmax(v))
        colours = [_colour(st) if k == dom else "lightgray" for k, st in enumerate(result.states)]
        a.bar(x, v, color=colours, edgecolor="k", linewidth=0.3)
        a.set_ylim(0.0, 1.05)
        a.set_xticks(x, labels, fontsize=8, rotation=90)
        a.tick_params(axis="y", labelsize=8)
        a.set_title(f"$s_{{{i + 1}}}/s_{{max}}$ = {s[i] / smax:.2e}  ({_label(result.states[dom])})", fontsize=8)
        if i % ncols == 0:
            a.set_ylabel("|v| [-]", fontsize=8)
    fig.suptitle(f"Right-singular vectors of the scaled TOM, rank {result.rank} of {n}", fontsize=10)
    return fig


def plot_singular_values(result, ax=None):
    """Normalised singular values ``s_i / s_max`` (log scale), bars coloured and
    labelled by their dominant state.

    Parameters
    ----------
    result : ObservabilityResult
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    fig, ax = _axes(ax)
    s = np.asarray(result.singular_values, dtype=float)
    rel = s / s[0] if s[0] > 0 else s
    floor = 1e-20
    x = np.arange(1, len(s) + 1)
    ax.bar(x, np.maximum(rel, floor), color=[_colour(d) for d in result.dominant_state], edgecolor="k",
           linewidth=0.3)
    ax.set_yscale("log")
    ax.set_ylim(floor, 2.0)
    ax.axhline(result.tolerance / s[0] if s[0] > 0 else floor, color="k", ls="--", lw=0.8, label="rank tolerance")
    ax.set_xticks(x, [_label(d) for d in result.dominant_state], rotation=90)
    ax.set_xlabel("dominant state of each singular value")
    ax.set_ylabel(r"$s_i / s_{max}$ [-]")
    ax.legend(fontsize=8)
    return fig


def plot_degrees(results, ax=None, kind="degrees"):
    """Per-state observability degrees of several schedules as grouped bars (log scale).

    Parameters
    ----------
    results : dict of str -> ObservabilityResult
        Label -> result; all with the same states.
    ax : Axes, optional
    kind : str
        ``"degrees"`` (SVD, Cheng et al.) or ``"covariance_degrees"`` (Ham & Brown).

    Returns
    -------
    Figure
    """
    fig, ax = _axes(ax, (8.0, 4.0))
    if not results:
        raise ValueError("no results to plot")
    names = next(iter(results.values())).states
    x = np.arange(len(names))
    w = 0.8 / len(results)
    for j, (label, r) in enumerate(results.items()):
        d = getattr(r, kind)
        if d is None:
            raise ValueError(f"result {label!r} has no {kind}")
        ax.bar(x - 0.4 + (j + 0.5) * w, np.maximum(d, 1e-20), w, label=label)
    ax.set_yscale("log")
    ax.set_ylim(1e-20 if kind == "degrees" else 1e-6, 2.0)
    ax.set_xticks(x, [_label(s) for s in names])
    ax.set_ylabel("observability degree [-]" if kind == "degrees" else "1 - P/P0 [-]")
    ax.legend(fontsize=8)
    return fig


def plot_heading_sigma(histories, ax=None, log=True):
    """Predicted heading 1-sigma over time for several schedules.

    Parameters
    ----------
    histories : dict of str -> CovarianceHistory
        Label -> prediction of :func:`schedopt.covariance.predict`.
    ax : Axes, optional
    log : bool
        Logarithmic sigma axis.

    Returns
    -------
    Figure
    """
    fig, ax = _axes(ax)
    if not histories:
        raise ValueError("no histories to plot")
    for label, h in histories.items():
        ax.plot(h.times, h.attitude_sigma[:, 2] / units.ARCSEC,
                label=f"{label}: {h.attitude_sigma[-1, 2] / units.ARCSEC:.1f} arcsec")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("time in fine alignment [s]")
    ax.set_ylabel("predicted heading 1-sigma [arcsec]")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    return fig


def figure_png(fig, dpi=120):
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_figure(fig, path, dpi=120):
    """Write a figure atomically; the format follows the suffix (png, pdf, svg).

    Parameters
    ----------
    fig : Figure
    path : str or Path
    dpi : int
        Resolution of raster formats [dots per inch].
    """
    from pathlib import Path
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
