"""Starting points of the multi-start search: structured, convex and seeded random.

Every start is ``(angles [rad] (N,), dwells [s] (N,), origin)`` with dwells that fit
the time budget with the exact rotation durations; offsets from the first angle
shrink until the rotations fit.
"""

import numpy as np

from ..schedule import Schedule, mat_bs_from_gimbal
from . import convex

_AXIS_INDEX = {"z": 0, "x": 1, "y": 2}


def first_angle(problem):
    """Angle of position 1 [rad]: the family's fixed one, else 0 clipped into the bounds.

    Parameters
    ----------
    problem : Problem
        Its family gives the fixed first angle and the angle bounds.

    Returns
    -------
    float
        Index angle of position 1 [rad].
    """
    fam = problem.family
    return fam.first_angle if fam.first_angle is not None else float(np.clip(0.0, fam.angle_min, fam.angle_max))


def _fit(problem, axes, angles, fractions):
    """Dwells ``min_dwell + share of the rest`` for these angles, or None if they do not fit."""
    fam = problem.family
    t = problem.alignment.fine_time
    rot = Schedule.from_angles(angles, np.zeros(len(angles)), problem.mechanism, axes).rotation_time
    free = t - rot - len(angles) * fam.min_dwell
    if free < 0:
        return None
    w = np.asarray(fractions, dtype=float)
    w = w / w.sum() if w.sum() > 0 else np.full(len(angles), 1.0 / len(angles))
    return fam.min_dwell + free * w


def _start(problem, axes, angles, fractions):
    """``(angles, dwells)`` of a start; offsets from the first angle shrink until the rotations fit."""
    fam = problem.family
    a = np.clip(np.asarray(angles, dtype=float), fam.angle_min, fam.angle_max)
    base = a[0]
    for _ in range(40):
        d = _fit(problem, axes, a, fractions)
        if d is not None:
            return a, d
        a = base + 0.5 * (a - base)
    return a, np.full(len(a), problem.alignment.fine_time / len(a))


def into_bounds(problem, angles):
    """Angles [rad] moved by whole turns, then clipped, into the family's bounds.

    Parameters
    ----------
    problem : Problem
        Its family gives the bounds ``angle_min``, ``angle_max`` [rad].
    angles : array_like (N,)
        Index angles [rad].

    Returns
    -------
    ndarray (N,)
        The angles within ``[angle_min, angle_max]`` [rad] (a copy).
    """
    fam = problem.family
    a = np.array(angles, dtype=float)
    for i in range(len(a)):
        while a[i] > fam.angle_max + 1e-12 and a[i] - 2 * np.pi >= fam.angle_min - 1e-12:
            a[i] -= 2 * np.pi
        while a[i] < fam.angle_min - 1e-12 and a[i] + 2 * np.pi <= fam.angle_max + 1e-12:
            a[i] += 2 * np.pi
    return np.clip(a, fam.angle_min, fam.angle_max)


def structured_starts(problem, axes):
    """Deterministic starts: equal spacing (both senses) and back-and-forth half turns.

    Parameters
    ----------
    problem : Problem
        The problem (family bounds, fine-alignment time, mechanism).
    axes : tuple of str
        Axis sequence.

    Returns
    -------
    list of tuple
        ``(angles [rad] (N,), dwells [s] (N,), origin)`` per start, dwells fitted to the
        time budget.
    """
    n = len(axes)
    a0 = first_angle(problem)
    out = []
    if n == 1:
        return [(np.array([a0]), np.array([problem.alignment.fine_time]), "single")]
    if len(set(axes)) == 1:
        k = np.arange(n)
        for sense in (1.0, -1.0):
            out.append((a0 + sense * 2 * np.pi * k / n, np.ones(n), f"equal_spacing_{'ccw' if sense > 0 else 'cw'}"))
        out.append((a0 + np.pi * (k % 2), np.ones(n), "back_and_forth"))
    else:
        a = np.empty(n)
        turns = {}
        for i, ax in enumerate(axes):
            turns[ax] = turns.get(ax, -1) + 1
            a[i] = a0 if i == 0 else (np.pi * (turns[ax] % 2) if ax == axes[0] else np.pi / 2 * (1 + (turns[ax] % 2)))
        out.append((a, np.ones(n), "half_turns"))
    res = []
    for ang, fr, name in out:
        ang, dw = _start(problem, axes, into_bounds(problem, ang), fr)
        res.append((ang, dw, name))
    return res


def random_starts(problem, axes, count, rng):
    """``count`` seeded starts: uniform angles in the bounds, Dirichlet dwell shares.

    Parameters
    ----------
    problem : Problem
        The problem (family bounds, fine-alignment time, mechanism).
    axes : tuple of str
        Axis sequence.
    count : int
        Number of starts.
    rng : numpy.random.Generator
        Seeded generator of the angles and dwell shares.

    Returns
    -------
    list of tuple
        ``(angles [rad] (N,), dwells [s] (N,), "random")`` per start; angle offsets from
        the first position are halved until the exact rotations fit the time budget.
    """
    fam = problem.family
    n = len(axes)
    out = []
    for _ in range(count):
        a = rng.uniform(fam.angle_min, fam.angle_max, n)
        a[0] = first_angle(problem) if fam.first_angle is not None else a[0]
        fr = rng.dirichlet(np.full(n, 2.0))
        ang, dw = _start(problem, axes, a, fr)
        out.append((ang, dw, "random"))
    return out


def convex_starts(problem, axes, weights):
    """Starts from the convex allocation on the angle grid (single-axis sequences).

    The allocation (:func:`schedopt.design.convex.drift_allocation` for a drift
    term, :func:`schedopt.design.convex.d_optimal_allocation` for a Riccati or
    observability term) runs on ``solver.grid_step``; the first position and the
    ``N - 1`` largest other weights become a start, visited counter-clockwise and
    clockwise.

    Parameters
    ----------
    problem : Problem
        The problem (family, fine-alignment time, ``solver.grid_step``).
    axes : tuple of str
        Axis sequence; starts only for one axis and N >= 2.
    weights : dict
        Objective terms.

    Returns
    -------
    starts : list of tuple
        ``(angles [rad] (N,), dwells [s] (N,), origin)`` per start, origin
        ``convex_<kind>_ccw`` or ``convex_<kind>_cw``; empty unless one axis and N >= 2.
    report : list of dict
        The allocations solved (kind, status, value, support).
    """
    n = len(axes)
    if len(set(axes)) != 1 or n < 2:
        return [], []
    fam = problem.family
    a0 = first_angle(problem)
    grid, _ = convex.orientation_grid(axes[0], problem.solver.grid_step)
    grid = grid + a0
    g = np.zeros(3)
    g[_AXIS_INDEX[axes[0]]] = 1.0
    mats = mat_bs_from_gimbal(np.outer(grid, g))
    lower = np.zeros(len(grid))
    lower[0] = fam.min_dwell
    t = problem.alignment.fine_time
    kinds = []
    if "drift" in weights:
        kinds.append("drift")
    if set(weights) & {"heading", "observability", "drift_estimation"}:
        kinds.append("d_optimal")
    starts, report = [], []
    for kind in kinds:
        res = convex.drift_allocation(problem, mats, t, lower=lower) if kind == "drift" else \
            convex.d_optimal_allocation(problem, mats, t, lower=lower)
        w = res["weights"]
        rep = {"kind": kind, "status": res["status"], "solver": res["solver"], "value": res["value"],
               "grid_points": len(grid), "axes": list(axes)}
        if w is None:
            report.append(rep)
            continue
        order = [0] + [int(i) for i in np.argsort(-w) if i != 0 and w[i] > 1e-6 * t]
        rep["support_points"] = len(order)
        rep["largest_deg"] = [float(np.degrees(grid[i] - a0)) for i in order[:2 * n]]
        rep["largest_s"] = [float(w[i]) for i in order[:2 * n]]
        report.append(rep)
        chosen = order[:n]
        while len(chosen) < n:  # fewer atoms than positions: split the largest
            chosen.append(chosen[len(chosen) % max(1, len(order))])
        offsets = np.mod(grid[chosen] - a0, 2 * np.pi)
        fr = np.maximum(w[chosen], fam.min_dwell)
        # The weights are exact to the cone solver's tolerance only; rounded, a start
        # does not depend on how the solver got there (first or re-used compilation).
        fr = np.round(fr, 6)
        for sense, name in ((1.0, "ccw"), (-1.0, "cw")):
            off = offsets if sense > 0 else np.mod(-offsets, 2 * np.pi)
            idx = [0] + sorted(range(1, n), key=lambda i: off[i])
            ang = a0 + sense * off[idx]
            ang, dw = _start(problem, axes, into_bounds(problem, ang), fr[idx])
            starts.append((ang, dw, f"convex_{kind}_{name}"))
    return starts, report
