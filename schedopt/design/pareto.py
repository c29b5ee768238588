"""Pareto front between drift cancellation and predicted heading accuracy."""

import numpy as np

from ..spec import SpecError


def design_pareto(problem, n_points=5, positions=None, ideal_rotations=False, starts=None, seed=None,
                  axes_sequences=None, progress=False):
    """Pareto front between drift cancellation and predicted heading accuracy.

    Epsilon-constraint method: the end points are the drift-optimal and the
    heading-optimal designs; in between the heading sigma is minimised subject to
    ``r <= eps`` for ``eps`` evenly spaced between the two end points' residuals.

    Parameters
    ----------
    problem : Problem
        The problem; its objective's epsilon constraints are replaced.
    n_points : int
        Points on the front (>= 2), end points included.
    positions, ideal_rotations, starts, seed, axes_sequences, progress
        As for :func:`schedopt.design.design`.

    Returns
    -------
    list of DesignResult
        Ordered from the drift end to the heading end.
    """
    from .designer import design

    if n_points < 2:
        raise SpecError("n_points", "the Pareto front needs at least 2 points")
    kw = dict(positions=positions, ideal_rotations=ideal_rotations, starts=starts, seed=seed,
              axes_sequences=axes_sequences, progress=progress)
    base = problem.objective.replace(drift_residual_max=None, heading_sigma_max=None)
    d = design(problem, objective=base.replace(kind="drift"), **kw)
    h = design(problem, objective=base.replace(kind="heading"), **kw)
    if not (d.success and h.success):
        return [d, h]
    r_lo = d.metrics["horizontal_drift_residual"]
    r_hi = h.metrics["horizontal_drift_residual"]
    out = [d]
    for eps in np.linspace(r_lo, r_hi, n_points)[1:-1]:
        out.append(design(problem, objective=base.replace(kind="heading", drift_residual_max=float(eps)), **kw))
    out.append(h)
    return out
