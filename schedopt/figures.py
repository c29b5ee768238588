"""Figures of the analysis results (matplotlib, headless).

Every function takes results that were already computed (it never runs an
analysis), draws on a given axes or on a new :class:`matplotlib.figure.Figure`
(no pyplot state, so figures work in threads and without a display) and returns
the Figure. :func:`save_figure` writes it atomically.

Legibility is part of every figure: layouts are computed from the measured sizes
of their labels (:func:`text_size_pt`), long names are shortened in the middle
(:func:`fit_text`), and :func:`text_overlaps` lists any drawn labels that overlap
or leave the figure, which the tests require to be none for 12, 18 and 30 states
and 1 to 12 plans.
"""

import io

import matplotlib
import numpy as np
from matplotlib import cbook
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.text import Text
from matplotlib.textpath import text_to_path

from . import units
from ._io import atomic_write_bytes
from .errormodel import MODEL_STATES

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


#: Symbol of each state group, labelling the bar charts when the states are too many to name.
_GROUP_SYMBOLS = {"dV": r"$\delta V$", "phi": r"$\phi$", "eps": r"$\varepsilon$", "nabla": r"$\nabla$",
                  "kg": r"$k_g$", "ka": r"$k_a$", "mg": r"$m_g$", "ma": r"$m_a$"}
#: Type size of the bar charts' tick labels and panel titles [pt].
BAR_FONTSIZE = 8
#: Clear space kept between neighbouring tick labels [pt].
LABEL_GAP_PT = 1.5
#: Fixed parts of the bar-chart grid [in]: margins, gaps, bar height.
_BAR_GRID = {"left": 0.5, "right": 0.12, "gap": 0.16, "bars": 0.78, "title": 0.2, "row_gap": 0.1,
             "top": 0.34, "bottom": 0.06}


def text_size_pt(text, fontsize):
    """Width and total height of a text as matplotlib lays it out, mathtext included.

    Parameters
    ----------
    text : str
    fontsize : float
        Type size [pt].

    Returns
    -------
    width, height : float
        [pt]; the height includes the descent.
    """
    w, h, _ = text_to_path.get_text_width_height_descent(text, FontProperties(size=fontsize),
                                                         ismath=cbook.is_math_text(text))
    return float(w), float(h)


def plain_text(text):
    """A name as literal text for matplotlib (dollar signs do not start mathtext).

    Parameters
    ----------
    text : str or object
        Name to show; converted with ``str``.

    Returns
    -------
    str
        ``text`` with every ``$`` escaped as ``\\$``.
    """
    return str(text).replace("$", r"\$")


def fit_text(text, width_pt, fontsize):
    """Plain text shortened in the middle (with an ellipsis) to fit a width.

    Parameters
    ----------
    text : str
        Plain text (no mathtext).
    width_pt : float
        Available width [pt].
    fontsize : float
        Type size [pt].

    Returns
    -------
    str
        ``text`` itself when it fits, else its start and end around "...", escaped
        for matplotlib by :func:`plain_text`.
    """
    text = str(text)
    if text_size_pt(plain_text(text), fontsize)[0] <= width_pt:
        return plain_text(text)
    lo, hi = 0, len(text)
    while lo < hi:   # the longest kept length that fits
        k = (lo + hi + 1) // 2
        cut = text[:(k + 1) // 2] + "..." + text[len(text) - k // 2:]
        if text_size_pt(plain_text(cut), fontsize)[0] <= width_pt:
            lo = k
        else:
            hi = k - 1
    return plain_text(text[:(lo + 1) // 2] + "..." + text[len(text) - lo // 2:])


def _groups(states):
    """Consecutive runs of one state group: ``[(prefix, first, last), ...]`` (indices)."""
    out = []
    for k, st in enumerate(states):
        g = st.split("_")[0]
        if out and out[-1][0] == g:
            out[-1] = (g, out[-1][1], k)
        else:
            out.append((g, k, k))
    return out


def _bar_label_mode(states, panel_pt, fontsize=BAR_FONTSIZE):
    """How the x axis of a bar panel ``panel_pt`` wide can be labelled without overlap.

    Returns ``(mode, depth_pt, size_pt)``: ``mode`` ``"state"`` when every state label
    fits at ``fontsize`` (rotated by 90 deg, one per bar), ``"group"`` when one
    horizontal symbol per state group fits at ``fontsize`` or 1 pt less; ``depth_pt``
    is the depth the labels need below the axes and ``size_pt`` their type size.
    None when neither fits.
    """
    n = len(states)
    step = panel_pt / n
    sizes = [text_size_pt(_label(st), fontsize) for st in states]
    # Rotated labels are as wide as they are tall.
    if max(h for _, h in sizes) + LABEL_GAP_PT <= step:
        return "state", max(w for w, _ in sizes), fontsize
    groups = _groups(states)
    centres = [step * (0.5 * (a + b) + 0.5) for _, a, b in groups]
    for size in (fontsize, fontsize - 1.0):
        dims = [text_size_pt(_GROUP_SYMBOLS.get(g, g), size) for g, _, _ in groups]
        if all(0.5 * (dims[k][0] + dims[k + 1][0]) + LABEL_GAP_PT <= centres[k + 1] - centres[k]
               for k in range(len(groups) - 1)):
            return "group", max(h for _, h in dims), size
    return None


def _bar_grid(states, width_in, ncols=None):
    """Columns and :func:`_bar_label_mode` of the bar-chart grid for a figure width [in]."""
    g = _BAR_GRID
    usable = width_in - g["left"] - g["right"]

    def panel_pt(c):
        return 72.0 * (usable - (c - 1) * g["gap"]) / c

    n = len(states)
    fallback = ("group", BAR_FONTSIZE * 1.3, BAR_FONTSIZE - 1.0)
    if ncols is not None:
        return ncols, _bar_label_mode(states, panel_pt(ncols)) or fallback
    # Most columns first (a shorter figure), named states before group symbols.
    for c in [c for c in (4, 3) if c <= n] or [max(n, 1)]:
        mode = _bar_label_mode(states, panel_pt(c))
        if mode is not None and mode[0] == "state":
            return c, mode
    for c in range(min(5, max(n, 1)), 0, -1):
        mode = _bar_label_mode(states, panel_pt(c))
        if mode is not None:
            return c, mode
    return 1, fallback


def observability_bar_figure(result, width_in=None, ncols=None, title=None):
    """A new figure holding the bar-chart grid of :func:`plot_observability_bars`.

    The grid is laid out in inches (no constrained layout, whose iterations would
    double the drawing time of the many mathtext labels): as many columns as let
    every bar carry its state's name (3 or 4 for the 12-state model); when the
    states are too many (18 or 30), one symbol per state group instead, the
    dominant state of each panel named in its title.

    Parameters
    ----------
    result : ObservabilityResult
    width_in : float, optional
        Figure width [in] (default 2.3 in per column of 4).
    ncols : int, optional
        Panels per row (default: as above).
    title : str, optional
        Figure title, as matplotlib text (default: rank and number of states).

    Returns
    -------
    Figure
    """
    states = list(result.states)
    n = len(states)
    width_in = float(width_in or 9.2)
    ncols, (mode, depth_pt, size_pt) = _bar_grid(states, width_in, ncols)
    g = dict(_BAR_GRID)
    nrows = int(np.ceil(n / ncols))
    if nrows > 4:
        g["bars"] = 0.6     # many rows: lower bars keep the figure within a page
    # Tick length and padding sit between the axes and its labels.
    row_in = g["title"] + g["bars"] + (depth_pt + 6.0) / 72.0 + g["row_gap"]
    height_in = g["top"] + nrows * row_in + g["bottom"]
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    panel_in = (width_in - g["left"] - g["right"] - (ncols - 1) * g["gap"]) / ncols
    axes = []
    for i in range(n):
        r, c = divmod(i, ncols)
        x0 = g["left"] + c * (panel_in + g["gap"])
        top = height_in - g["top"] - r * row_in - g["title"]
        axes.append(fig.add_axes((x0 / width_in, (top - g["bars"]) / height_in, panel_in / width_in,
                                  g["bars"] / height_in)))
    plot_observability_bars(result, ax=axes, label_mode=mode, label_size=size_pt)
    text = title if title is not None else f"Right-singular vectors of the scaled TOM, rank {result.rank} of {n}"
    fig.suptitle(text, fontsize=10, y=1.0 - 0.06 / height_in, va="top")
    return fig


def plot_observability_bars(result, ax=None, ncols=None, label_mode=None, label_size=BAR_FONTSIZE):
    """Paper-style bar charts of the right-singular vectors (Cheng et al. 1997).

    One panel per singular value ``s_i``: the absolute components ``|v_ik|`` of its
    right-singular vector over the states, every bar in its state group's colour,
    the dominant state's bar solid and the others pale; the title reads
    ``i: dominant state  s_i / s_max``.

    Parameters
    ----------
    result : ObservabilityResult
        From :func:`schedopt.observability.analyze`.
    ax : sequence of Axes, optional
        One axes per singular value (at least ``n_states``); default a new figure
        (:func:`observability_bar_figure`).
    ncols : int, optional
        Columns of the new grid.
    label_mode : {"state", "group"}, optional
        Name every bar, or put one symbol per state group; default: names when they
        fit the width of the axes without overlapping.
    label_size : float
        Type size of the x tick labels [pt] (with an explicit ``label_mode``).

    Returns
    -------
    Figure
    """
    n = result.n_states
    if ax is None:
        return observability_bar_figure(result, ncols=ncols)
    axes = list(np.ravel(ax))
    if len(axes) < n:
        raise ValueError(f"need {n} axes, got {len(axes)}")
    fig = axes[0].figure
    states = list(result.states)
    if label_mode is None:
        w_pt = axes[0].get_position().width * fig.get_figwidth() * 72.0
        label_mode, _, label_size = _bar_label_mode(states, w_pt) or ("group", 0.0, BAR_FONTSIZE - 1.0)
    s = np.asarray(result.singular_values)
    smax = s[0] if s[0] > 0 else 1.0
    x = np.arange(n)
    base = [_colour(st) for st in states]
    groups = _groups(states)
    # The first column of the grid, found by position: it alone carries the y labels.
    x0 = np.array([a.get_position().x0 for a in axes[:n]])
    first_col = np.isclose(x0, np.min(x0), rtol=0, atol=1e-6)
    for i in range(n):
        a = axes[i]
        v = np.abs(result.right_vectors[:, i])
        dom = int(np.argmax(v))
        a.bar(x, v, color=base, alpha=0.35, edgecolor="none", width=0.8)
        a.bar([dom], [v[dom]], color=base[dom], edgecolor="k", linewidth=0.4, width=0.8)
        for _, first, _ in groups[1:]:
            a.axvline(first - 0.5, color="0.6", lw=0.4, zorder=0)
        a.set_xlim(-0.6, n - 0.4)
        a.set_ylim(0.0, 1.05)
        a.set_yticks([0.0, 0.5, 1.0])
        if label_mode == "state":
            a.set_xticks(x, [_label(st) for st in states], fontsize=label_size, rotation=90)
        else:
            a.set_xticks([0.5 * (f + l) for _, f, l in groups],
                         [_GROUP_SYMBOLS.get(g, g) for g, _, _ in groups], fontsize=label_size)
        a.tick_params(axis="x", length=2.0)
        a.tick_params(axis="y", labelsize=BAR_FONTSIZE)
        a.grid(False)
        a.set_title(f"{i + 1}: {_label(states[dom])}  {s[i] / smax:.1e}", fontsize=BAR_FONTSIZE, pad=3.0)
        if first_col[i]:
            a.set_ylabel("|v| [-]", fontsize=BAR_FONTSIZE)
        else:
            a.tick_params(axis="y", labelleft=False)
    return fig


def _state_union(results):
    """States of several results in the order of the largest error model."""
    seen = set()
    for r in results:
        seen.update(r.states)
    order = {st: k for k, st in enumerate(MODEL_STATES["misalignment"])}
    return sorted(seen, key=lambda st: (order.get(st, len(order)), st))


def observability_table(results):
    """Per-plan, per-state SVD degree, Ham & Brown degree and predicted-to-prior sigma.

    Parameters
    ----------
    results : dict of str -> ObservabilityResult
        Label -> result; the states may differ between results (other error models,
        states left out for a zero prior).

    Returns
    -------
    dict
        ``states`` (list of str, union in model order) and ``degree``,
        ``covariance_degree``, ``sigma_ratio``: arrays (plans, states) [-] in the order
        of ``results``, NaN where a plan does not estimate a state (and for the last
        two where a result has no covariance degrees). ``sigma_ratio`` is the
        predicted 1-sigma at the end over the prior 1-sigma,
        ``sqrt(1 - covariance_degree)`` (the degree is ``1 - P~_kk`` clipped to [0, 1]).
    """
    states = _state_union(results.values())
    col = {st: k for k, st in enumerate(states)}
    shape = (len(results), len(states))
    deg, cdeg = np.full(shape, np.nan), np.full(shape, np.nan)
    for i, r in enumerate(results.values()):
        idx = [col[st] for st in r.states]
        deg[i, idx] = r.degrees
        if r.covariance_degrees is not None:
            cdeg[i, idx] = r.covariance_degrees
    return {"states": states, "degree": deg, "covariance_degree": cdeg, "sigma_ratio": np.sqrt(1.0 - cdeg)}


def plot_observability_map(results, width_in=7.0, degree_floor=1e-12, fontsize=8):
    """Plans x states heat maps: SVD observability degree and predicted-to-prior sigma.

    Parameters
    ----------
    results : dict of str -> ObservabilityResult
        Label -> result with covariance degrees.
    width_in : float
        Figure width [in].
    degree_floor : float
        Bottom of the logarithmic degree scale [-]; smaller degrees (unobservable
        to round-off, below the rank tolerance) take its colour.
    fontsize : float
        Type size of labels [pt].

    Returns
    -------
    Figure
        Top: SVD degree (log colour, bright = well observable); bottom: predicted
        1-sigma at the end over the prior 1-sigma (bright = well estimated). Grey
        cells: a state the plan does not estimate. Values are printed in the cells
        when they fit.
    """
    if not results:
        raise ValueError("no results to plot")
    tab = observability_table(results)
    states, names = tab["states"], list(results)
    n_p, n_s = len(names), len(states)
    label_w = min(max(text_size_pt(plain_text(nm), fontsize)[0] for nm in names), 0.3 * 72.0 * width_in)
    left_in = (label_w + 10.0) / 72.0
    bar_in = 0.75      # colour bar and its labels
    cell_w = (width_in - left_in - bar_in - 0.1) / n_s
    # Rows 0.2 in high, but a panel at least 0.55 in: room for the colour bar's labels.
    cell_h = max(0.2, 0.55 / n_p)
    state_labels = [_label(st) for st in states]
    # Horizontal state names if they fit, else rotated ones, in a smaller type if need be.
    for state_size in (fontsize, fontsize - 1.0, fontsize - 1.5, fontsize - 2.0):
        sizes = [text_size_pt(t, state_size) for t in state_labels]
        rotate = max(w for w, _ in sizes) + LABEL_GAP_PT > 72.0 * cell_w
        if not rotate or max(h for _, h in sizes) + LABEL_GAP_PT <= 72.0 * cell_w:
            break
    depth_in = ((max(w for w, _ in sizes) if rotate else max(h for _, h in sizes)) + 6.0) / 72.0
    panel_in = n_p * cell_h
    title_in = 0.25
    height_in = 2 * (title_in + panel_in + depth_in) + 0.15
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    cell_font = fontsize - 1.5
    cell_text = {"degree": [[_degree_text(v, degree_floor) for v in row] for row in tab["degree"]],
                 "sigma_ratio": [[f"{v:.2f}" for v in row] for row in tab["sigma_ratio"]]}
    widest = max(text_size_pt(t, cell_font)[0] for rows in cell_text.values() for row in rows for t in row)
    annotate = widest + 2.0 <= 72.0 * cell_w and 72.0 * cell_h >= cell_font + 3.0
    panels = [("degree", "SVD observability degree [-] (log)", np.clip(tab["degree"], degree_floor, 1.0),
               LogNorm(degree_floor, 1.0), "viridis"),
              ("sigma_ratio", "predicted / prior 1-sigma [-]", tab["sigma_ratio"], Normalize(0.0, 1.0), "viridis_r")]
    short = [fit_text(nm, label_w, fontsize) for nm in names]
    for k, (key, title, data, norm, cmap_name) in enumerate(panels):
        top = height_in - 0.05 - k * (title_in + panel_in + depth_in) - title_in
        ax = fig.add_axes((left_in / width_in, (top - panel_in) / height_in, n_s * cell_w / width_in,
                           panel_in / height_in))
        cmap = matplotlib.colormaps[cmap_name].with_extremes(bad="0.85")
        img = ax.imshow(np.ma.masked_invalid(data), cmap=cmap, norm=norm, aspect="auto", interpolation="nearest")
        ax.set_yticks(np.arange(n_p), short, fontsize=fontsize)
        ax.set_xticks(np.arange(n_s), state_labels, fontsize=state_size, rotation=90 if rotate else 0)
        ax.tick_params(length=2.0)
        ax.grid(False)
        ax.set_title(title, fontsize=fontsize + 1, loc="left", pad=4.0)
        for _, first, _ in _groups(states)[1:]:
            ax.axvline(first - 0.5, color="w", lw=1.0)
        if annotate:
            for (i, j), val in np.ndenumerate(tab[key]):
                if np.isfinite(val):
                    # Dark text on light cells and light on dark (luma of the cell colour).
                    lum = np.dot(cmap(norm(data[i, j]))[:3], (0.299, 0.587, 0.114))
                    ax.text(j, i, cell_text[key][i][j], ha="center", va="center", fontsize=cell_font,
                            color="k" if lum > 0.5 else "w")
        cax = fig.add_axes(((left_in + n_s * cell_w + 0.12) / width_in, (top - panel_in) / height_in,
                            0.12 / width_in, panel_in / height_in))
        bar = fig.colorbar(img, cax=cax)
        bar.ax.tick_params(labelsize=fontsize - 1)
        ticks = [degree_floor, 1e-8, 1e-4, 1.0] if key == "degree" else [0.0, 0.5, 1.0]
        bar.set_ticks(ticks if n_p >= 3 else ticks[::len(ticks) - 1])
        bar.ax.minorticks_off()
    return fig


def _degree_text(value, floor):
    """Cell text of an SVD degree: ``1e-5`` (nearest power of ten), 0 at or below the floor, "" for NaN."""
    if not np.isfinite(value):
        return ""
    if value <= floor:
        return "0"
    if value >= 0.095:
        return f"{value:.1f}"
    return f"1e{int(np.round(np.log10(value)))}"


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


#: Line styles of many curves: ten colours, then the same colours dashed, dotted, dash-dotted.
LINE_STYLES = tuple((f"C{k % 10}", ("-", "--", ":", "-.")[(k // 10) % 4]) for k in range(40))


def line_style(k):
    """Colour and line style of curve ``k``; distinct for the first 40 curves.

    Parameters
    ----------
    k : int
        Index of the curve (0-based); it wraps around after 40.

    Returns
    -------
    colour, linestyle : str
        A matplotlib colour cycle entry ``"C0"`` ... ``"C9"`` and one of ``"-"``,
        ``"--"``, ``":"``, ``"-."``.
    """
    return LINE_STYLES[k % len(LINE_STYLES)]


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
        One curve per schedule (distinct colour and line style, :func:`line_style`),
        labelled with its final value.
    """
    fig, ax = _axes(ax)
    if not histories:
        raise ValueError("no histories to plot")
    for k, (label, h) in enumerate(histories.items()):
        colour, ls = line_style(k)
        ax.plot(h.times, h.attitude_sigma[:, 2] / units.ARCSEC, color=colour, ls=ls,
                label=f"{plain_text(label)}: {h.attitude_sigma[-1, 2] / units.ARCSEC:.1f} arcsec")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("time in fine alignment [s]")
    ax.set_ylabel("predicted heading 1-sigma [arcsec]")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    return fig


def text_overlaps(fig, pad_px=0.5):
    """Drawn texts of a figure that overlap each other or leave the figure.

    Every visible, non-empty text is checked: tick labels of the ticks inside the
    view limits, axis labels, titles, figure titles, legend entries and texts placed
    in axes. Used by the tests to prove that labels stay legible.

    Parameters
    ----------
    fig : Figure
        With a canvas (every figure of this package has one).
    pad_px : float
        Overlaps of at most this depth are taken as touching [px].

    Returns
    -------
    list of (str, str)
        The texts of each overlapping pair; ``"<figure edge>"`` as the second item
        for a text that reaches outside the figure. Empty when all is legible.
    """
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    hidden = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(abs(lo), abs(hi), 1.0)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - eps <= tick.get_loc() <= hi + eps:
                    hidden.update((id(tick.label1), id(tick.label2)))
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    for leg in legends:
        if not leg.get_visible() or (leg.axes is not None and not leg.axes.get_visible()):
            hidden.update(id(t) for t in leg.get_texts())
            hidden.add(id(leg.get_title()))
    texts, boxes = [], []
    for t in fig.findobj(Text):
        if id(t) in hidden or not t.get_visible() or not t.get_text().strip():
            continue
        if t.axes is not None and not t.axes.get_visible():
            continue
        bb = t.get_window_extent(renderer)
        if bb.width <= 0 or bb.height <= 0:
            continue
        texts.append(t.get_text())
        boxes.append((bb.x0, bb.y0, bb.x1, bb.y1))
    out = []
    if not boxes:
        return out
    b = np.array(boxes)
    w, h = fig.bbox.width, fig.bbox.height
    for k in np.flatnonzero((b[:, 0] < -pad_px) | (b[:, 1] < -pad_px) | (b[:, 2] > w + pad_px)
                            | (b[:, 3] > h + pad_px)):
        out.append((texts[k], "<figure edge>"))
    ox = (b[:, None, 0] < b[None, :, 2] - pad_px) & (b[None, :, 0] < b[:, None, 2] - pad_px)
    oy = (b[:, None, 1] < b[None, :, 3] - pad_px) & (b[None, :, 1] < b[:, None, 3] - pad_px)
    i, j = np.nonzero(np.triu(ox & oy, k=1))
    out += [(texts[a], texts[c]) for a, c in zip(i, j)]
    return out


def figure_png(fig, dpi=120):
    """The figure as PNG bytes.

    Parameters
    ----------
    fig : Figure
    dpi : int
        Resolution [dots per inch].

    Returns
    -------
    bytes
        The PNG file.
    """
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


def plot_alignment(result, width_in=7.0):
    """Time history of an alignment of recorded data (:class:`schedopt.align.AlignResult`).

    Two panels over the fine alignment: the base heading's estimate relative to its
    final value with the filter's 1-sigma band, and the same for pitch and roll.
    Detected (or logged) turns are shaded: inside them the base attitude rests on the
    modelled turn profile, so a bump there is the model's, not the base's.

    Parameters
    ----------
    result : AlignResult
    width_in : float
        Figure width [in].

    Returns
    -------
    Figure
    """
    h = result.history
    t = h["times"]
    fig = _new_figure((width_in, 0.75 * width_in))
    ax_h, ax_l = fig.subplots(2, 1, sharex=True)
    for tr in result.detected.transitions:
        for ax in (ax_h, ax_l):
            ax.axvspan(tr.start - result.fine_start, tr.end - result.fine_start, color="0.9", lw=0)
    rel = (h["body_attitude"] - result.body_attitude) / units.ARCSEC
    sig = h["sigma"] / units.ARCSEC
    late = slice(len(t) // 2, None)

    def panel(ax, cols):
        lim = 1.0
        for i, name, colour in cols:
            ok = np.isfinite(sig[:, i])
            ax.fill_between(t[ok], -sig[ok, i], sig[ok, i], color=colour, alpha=0.15, lw=0)
            ax.plot(t, rel[:, i], color=colour, lw=1.0, label=f"{name} estimate - final (band: 1-sigma)")
            late_sig = sig[late, i][np.isfinite(sig[late, i])]
            lim = max(lim, 5.0 * float(late_sig.min()) if late_sig.size else 0.0,
                      1.2 * float(np.nanmax(np.abs(rel[late, i]))) if len(t) else 0.0)
        ax.set_ylim(-lim, lim)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8, loc="upper right")

    panel(ax_h, [(2, "heading", "tab:red")])
    panel(ax_l, [(0, "pitch", "tab:blue"), (1, "roll", "tab:green")])
    ax_h.set_ylabel("heading [arcsec]")
    ax_l.set_ylabel("level [arcsec]")
    ax_l.set_xlabel("time in fine alignment [s]")
    s = result.body_sigma[2] / units.ARCSEC
    ax_h.set_title(f"base heading {result.body_attitude[2] / units.DEG:.5f} deg"
                   + (f" +- {s:.3g} arcsec (1-sigma)" if np.isfinite(s) else ""), fontsize=9)
    return fig
