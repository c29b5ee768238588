"""Breaking ties between equally optimal schedules by the predicted heading.

Drift objective, three positions or more (:func:`tie_break`):

From three positions on, the drift optimum is a family: the x, y columns of the
drift matrix cancel on a manifold of angles and dwells (with ideal rotations
``sum_k tau_k exp(i alpha_k) = 0``, every closed polygon of dwell-length sides)
and the column along the rotation axis is a floor no single-axis schedule changes.
When the reduced Hessian at the optimum has flat directions, a heading programme
minimises ``sigma_h^2 / sigma_1^2 + w r_g^2 / r*^2`` (a penalty, not a constraint: the
gradient of ``r_g^2`` vanishes on the optimal set, so a constraint ``r_g^2 <= r*^2
(1 + e)`` would be a thin tube with a degenerate boundary, on which L-BFGS crawls).
A weak penalty ``w = TIE_BREAK_PENALTY`` keeps the programme well conditioned: with
the residual's curvature of order one in units of ``r*^2`` and heading gradients of
order 1e-4, its optimum lies some 1e-4 of ``r*^2`` off the set, at the point whose
projection has the best heading to second order. A projection then returns to the
optimal set, and the analysis core picks the best predicted heading among the
optimal points.

The projection minimises ``r_g^2 / r*^2 + w ||x - x_h||^2`` from the heading point
``x_h``. On the optimal set the gradient of ``r_g^2`` vanishes, so a constraint
``r_g^2 <= r*^2 (1 + e)`` would be degenerate there; the scaled proximal form is
well posed: along the set the proximal term picks the nearest point, across it the
residual's curvature ``~1`` (in units of ``r*^2``) leaves an excess of order ``w^2``
times the squared distance, about 1e-9 of ``r*^2`` for ``w = PROJECTION_WEIGHT``.
The observability projection runs on the multi-start's own programme where that is
tunable (:class:`schedopt.design.nlp.FamilyNLP`), instead of building another exact
Hessian.
"""

import numpy as np

from .. import covariance
from .. import units
from .._interrupt import check
from . import parallel
from .evaluation import exact_schedule, heading_reference_variance
from .nlp import REFINE_RUN_ITER, FamilyNLP

#: Reduced-Hessian eigenvalues below this fraction of the largest count as flat.
FLAT_RTOL = 1e-6
#: Weight of the optimality penalty of the tie-breaking heading programme (in units
#: of the optimal value).
TIE_BREAK_PENALTY = 0.01
#: Proximal weight of the projection onto the optimal set (drift term scaled to 1).
PROJECTION_WEIGHT = 1e-3
#: Drift-optimal local solutions (distinct) the core ranks besides the projected ones.
TIE_BREAK_CANDIDATES = 8
#: Starts of the tie-breaking heading programme (the best-rated optimal points).
TIE_BREAK_STARTS = 2
_USABLE = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded", "User_Requested_Stop")
#: Optimal points the analysis core rates, shortlisted by the designer's model.
TIE_BREAK_SHORTLIST = 4
#: Local solutions whose model objectives differ by less than this are equally
#: optimal candidates of :func:`equal_optima` [-].
EQUAL_OPTIMA_TOL = 1e-9


def _core_heading(problem, sol):
    sch, _ = exact_schedule(problem, sol.axes, sol.angles, sol.dwells)
    return float(covariance.predicted_attitude_sigma(problem, sch)[2])


def equal_optima(problem, good, best, distinct, criterion, tol):
    """Among local solutions that are equally optimal on the analysis core, the best heading.

    Objectives whose model is the core's own expression (drift, observability) can
    have several isolated optima of one value, e.g. the mirror images of a schedule
    turning the other way. Every distinct local solution whose model objective is
    within :data:`EQUAL_OPTIMA_TOL` of the best is evaluated with the core; of those
    whose core ``criterion`` is within ``tol`` of the best, the one with the best
    predicted heading is chosen.

    Parameters
    ----------
    problem : Problem
        The problem as designed.
    good : list of LocalSolution
        Converged solutions.
    best : LocalSolution
        The best of them.
    distinct : callable
        ``distinct(solutions, k)`` (see :func:`tie_break`).
    criterion : callable
        ``criterion(solution) -> float``, the core value of the objective.
    tol : float
        Core values within ``tol`` of the best are equal [-].

    Returns
    -------
    chosen : LocalSolution
        The chosen solution (``best`` when there is no tie).
    report : dict or None
        ``candidates``, ``heading_arcsec`` and ``heading_range_arcsec`` when there was
        more than one candidate.
    """
    ref = abs(best.objective) + 1.0
    cands = distinct([s for s in good if s.objective <= best.objective + EQUAL_OPTIMA_TOL * ref],
                     TIE_BREAK_CANDIDATES)
    if len(cands) < 2:
        return best, None
    values = [(criterion(s), s) for s in cands]
    top = min(v for v, _ in values)
    equal = [s for v, s in values if v <= top + tol]
    if len(equal) < 2:
        return min(values, key=lambda c: c[0])[1], None
    scored = [(_core_heading(problem, s), s) for s in equal]
    h, chosen = min(scored, key=lambda c: c[0])
    return chosen, {"candidates": len(scored), "heading_arcsec": h / units.ARCSEC,
                    "heading_range_arcsec": [h / units.ARCSEC, max(c[0] for c in scored) / units.ARCSEC]}


def flat_directions(nlp, sol):
    """Number of flat directions of the reduced Hessian at a local solution (-1 if unknown).

    Parameters
    ----------
    nlp : FamilyNLP
        The programme the solution solves (an exact-Hessian one; else -1).
    sol : LocalSolution
        The local solution.

    Returns
    -------
    int
        :meth:`FamilyNLP.flat_directions` with tolerance :data:`FLAT_RTOL`, or -1 when
        it cannot be computed.
    """
    try:
        return nlp.flat_directions(sol, FLAT_RTOL)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return -1


def tie_break(problem, nlps, good, best, heading_ref_var, runs, distinct, usable, model=None, kind="drift"):
    """Among optimal schedules of a family of optima, the one with the best predicted heading.

    Parameters
    ----------
    problem : Problem
        The problem as designed.
    nlps : dict
        ``{axes: FamilyNLP}`` of the search.
    good : list of LocalSolution
        Converged solutions.
    best : LocalSolution
        The best of them.
    heading_ref_var : float
        ``sigma_1^2`` [rad^2] (1.0: not computed yet).
    runs : list
        IPOPT runs of the design (extended in place).
    distinct : callable
        ``distinct(solutions, k)`` -> up to ``k`` distinct solutions, best first.
    usable : callable
        ``usable(solution)`` -> True for a finite, feasible solution.
    model : RiccatiModel, optional
        Shared Riccati model.
    kind : str
        ``"drift"`` (optimal set ``r_g = r*``) or ``"observability"`` (the
        quasi-static criterion at its optimum).

    Returns
    -------
    chosen : LocalSolution
        The chosen solution (``best`` when not applied).
    report : dict
        ``flat_directions``, ``applied`` and, when applied, ``candidates``,
        ``heading_arcsec``, ``heading_range_arcsec`` and ``build_s`` [s].
    """
    nlp = nlps[best.axes]
    flat = flat_directions(nlp, best)
    rep = {"flat_directions": flat, "applied": False}
    if flat <= 0:
        return best, rep
    if kind == "drift":
        r2 = best.terms["r2_general"]
        tol = r2 * 1e-6 + 1e-14
        value = lambda s: s.terms["r2_general"]  # noqa: E731
        # r_g^2 in units of r*^2 (its exp-free form in the weighted sum)
        penalty = {"drift": TIE_BREAK_PENALTY / max(r2, 1e-12)}
        proj_weights = {"drift": 1.0 / max(r2, 1e-12)}
    else:
        v0 = best.terms["observability"]
        tol = 1e-6 * max(1.0, abs(v0))
        value = lambda s: s.terms["observability"]  # noqa: E731
        # exp(criterion) in units of its optimum (the weighted sum's form)
        penalty = {"observability": TIE_BREAK_PENALTY * np.exp(-v0)}
        proj_weights = {"observability": 1.0}
    (term, weight), = proj_weights.items()
    proj, proj_kw = None, {}
    if nlp.tunable and nlp.constraint_names == ["time"] and set(nlp.weights) == {term}:
        # the multi-start's own programme, scaled, with the proximal weight
        proj, proj_kw = nlp, {"scale": weight / nlp.weights[term], "proximal": PROJECTION_WEIGHT}
    top = value(best)
    on = distinct([s for s in good if value(s) <= top + 10 * tol], TIE_BREAK_CANDIDATES)
    # A loose constraint keeps the heading programme well posed (the exact optimal
    # set has no interior); the projection below returns to it.
    href = heading_reference_variance(problem) if heading_ref_var == 1.0 else heading_ref_var
    hn = FamilyNLP(problem, best.axes, {"heading": 1.0, **penalty}, heading_ref_var=href, model=model)
    # The designer's model (1e-3 from the core) shortlists the optimal points, the core
    # ranks the shortlist; the heading programme starts from the best of them.
    model_ranked = sorted((hn.evaluate(hn.x_of(s.angles, s.dwells))[2]["heading_var"], i, s)
                          for i, s in enumerate(on))
    ranked = sorted((_core_heading(problem, s), i, s) for _, i, s in model_ranked[:TIE_BREAK_SHORTLIST])
    starts = [s for _, _, s in ranked if s.axes == best.axes][:TIE_BREAK_STARTS]
    if proj is None and starts:
        proj = FamilyNLP(problem, best.axes, proj_weights, proximal=PROJECTION_WEIGHT)

    def chain(s):
        """The heading programme from ``s``, then the projection back -> (runs, projected or None)."""
        sol = hn.solve(hn.x_of(s.angles, s.dwells), "tie_break", max_iter=REFINE_RUN_ITER)
        check()
        if not usable(sol) or sol.status not in _USABLE:
            return [sol], None
        x = proj.x_of(sol.angles, sol.dwells)
        back_sol = proj.solve(x, "tie_break_projection", anchor=x, **proj_kw)
        check()
        return [sol, back_sol], back_sol

    # The chains are independent: all but the first run in a forked child where two CPUs
    # are free (schedopt.design.parallel.both), with the runs of one process either way.
    if len(starts) > 1:
        first, rest, shared = parallel.both(lambda: chain(starts[0]), lambda: [chain(s) for s in starts[1:]])
        chains = [first] + rest
        if shared is not None:
            rep["parallel"] = shared
    else:
        chains = [chain(s) for s in starts]
    back = []
    for more, back_sol in chains:
        runs.extend(more)
        if back_sol is not None:
            back.append(back_sol)
    back = [s for s in back if usable(s) and s.success and value(s) <= top + 10 * tol]
    scored = [(h, s) for h, _, s in ranked] + [(_core_heading(problem, s), s) for s in back]
    h, chosen = min(scored, key=lambda c: c[0])
    rep.update({"applied": True, "candidates": len(scored), "heading_arcsec": h / units.ARCSEC,
                "heading_range_arcsec": [min(c[0] for c in scored) / units.ARCSEC,
                                         max(c[0] for c in scored) / units.ARCSEC],
                "build_s": hn.build_s + (proj.build_s if proj is not None and proj is not nlp else 0.0)})
    return chosen, rep
