"""What a design proves: the status, its certificate and the message."""

import numpy as np

from .. import symbolic as sy
from .. import units
from . import convex

#: A drift residual within this of its lower bound is certified optimal [-].
CERTIFICATE_ATOL = 1e-7
#: A quasi-static criterion within this (relative) of its lower bound is certified optimal [-].
OBSERVABILITY_CERTIFICATE_TOL = 1e-6
#: IPOPT statuses of a converged run.
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Statuses of a run stopped at an iteration cap (IPOPT's own, or the designer's
#: through the iteration callback, origin ``:capped``).
CAPPED = ("Maximum_Iterations_Exceeded", "User_Requested_Stop")
#: IPOPT statuses that point to an infeasible problem.
INFEASIBLE = ("Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation")


def certify(problem, weights, terms, best, good, runs):
    """``(status, message)`` of a design with a schedule.

    ``optimal`` only with a certificate: for the drift objective the residual attains
    its analytic lower bound (:func:`schedopt.symbolic.drift_lower_bound`); for the
    observability objective on one axis the criterion attains the moment-relaxation
    bound (:func:`schedopt.design.convex.observability_bound`). Otherwise
    ``locally_optimal``, the best of the converged local solutions.

    Parameters
    ----------
    problem : Problem
        The problem as designed (its family's axes set the bounds).
    weights : dict
        ``{term: weight}`` of the objective.
    terms : dict
        Core terms of the returned schedule (:func:`schedopt.design.evaluation.core_terms`).
    best : LocalSolution
        The local solution the schedule comes from.
    good, runs : list of LocalSolution
        The converged runs and all runs.

    Returns
    -------
    status : str
        ``"optimal"`` or ``"locally_optimal"``.
    message : str
        The certificate, or why there is none, with the local-search summary.
    """
    capped = sum(s.status in CAPPED for s in good)
    local = (f"best of {len(good)} local solutions from {len(runs)} IPOPT runs "
             + (f"({capped} stopped at the iteration cap, refined on the analysis core) " if capped else "")
             + f"(IPOPT: {best.status}, start '{best.origin}')")
    if set(weights) == {"drift"}:
        lb = sy.drift_lower_bound(problem, problem.family.axes)
        r = terms["r_general"]
        if r <= lb * (1 + 1e-6) + CERTIFICATE_ATOL:
            why = "the unmodulated column along the rotation axis" if lb > 0 else "complete cancellation"
            return "optimal", (f"global optimum: r = {r:.9g} attains the lower bound {lb:.9g} of every "
                               f"schedule of the family ({why}); {local}")
        return "locally_optimal", (f"{local}; r = {r:.6g} is above the analytic lower bound {lb:.6g}, "
                                   "no global certificate")
    if set(weights) == {"observability"} and len(set(problem.family.axes)) == 1:
        b = convex.observability_bound(problem, problem.family.axes[0])
        v = terms["observability"]
        if b["value"] is not None and v <= b["value"] + OBSERVABILITY_CERTIFICATE_TOL * max(1.0, abs(b["value"])):
            return "optimal", (f"global optimum: the criterion {v:.9g} attains the moment-relaxation lower bound "
                               f"{b['value']:.9g} of every single-axis schedule (cvxpy {b['solver']}, "
                               f"{b['status']}); {local}")
        if b["value"] is not None:
            return "locally_optimal", (f"{local}; the criterion {v:.6g} is above the moment-relaxation lower bound "
                                       f"{b['value']:.6g}, no global certificate")
    return "locally_optimal", f"{local}; no global certificate exists for the {problem.objective.kind} objective"


def unsolved(problem, runs, least):
    """``(status, message)`` when no run converged: ``infeasible`` or ``failed``.

    Parameters
    ----------
    problem : Problem
        The problem as designed (its epsilon constraints).
    runs : list of LocalSolution
        Every IPOPT run of the search.
    least : callable
        ``least(term)`` -> the best unconstrained design result for one term (to
        explain an epsilon constraint out of reach), or None.

    Returns
    -------
    status : str
        ``"infeasible"`` or ``"failed"``.
    message : str
        The IPOPT statuses counted and, for an infeasible problem, the least
        constraint violation and the best values reached by the constrained terms.
    """
    from collections import Counter

    from .designer import FEASIBILITY_TOL

    statuses = Counter(r.status for r in runs)
    text = ", ".join(f"{k} x{v}" for k, v in statuses.items())
    least_violation = min((r.violation for r in runs if np.isfinite(r.violation)), default=float("nan"))
    infeasible = any(s in INFEASIBLE for s in statuses) or all(r.violation > FEASIBILITY_TOL for r in runs)
    if not infeasible:
        return "failed", f"IPOPT did not converge from any start ({text})"
    obj = problem.objective
    why = [f"no start reached a feasible schedule (IPOPT: {text}; least constraint violation "
           f"{least_violation:.3g})"]
    if obj.drift_residual_max is not None:
        res = least("drift")
        if res is not None and res.success:
            why.append(f"the least horizontal drift residual the designer reaches within the time budget "
                       f"is {res.metrics['horizontal_drift_residual']:.6g} > drift_residual_max "
                       f"{obj.drift_residual_max:.6g} (rotations take {res.schedule.rotation_time:.3g} s of "
                       f"{problem.alignment.fine_time:g} s)")
    if obj.heading_sigma_max is not None:
        res = least("heading")
        if res is not None and res.success:
            why.append(f"the least heading sigma found is {res.metrics['predicted_sigma_arcsec']['heading']:.6g} "
                       f"arcsec > heading_sigma_max {obj.heading_sigma_max / units.ARCSEC:.6g} arcsec")
    return "infeasible", "; ".join(why)
