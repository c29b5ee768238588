"""Analysis-core evaluation of designed schedules, and the refinement on the core.

The designer's programmes model the filter (:class:`schedopt.symbolic.RiccatiModel`,
about 1e-3 from the analysis core); every value a result reports comes from the
analysis core instead (:func:`core_terms`). Where the objective has a Riccati term
the best local solutions are ranked by the core and refined on it by
:func:`refine`, a model-corrected Newton iteration: the core's directional
derivatives along the feasible directions (forward differences, minus the model's
along the same steps, so that the curvature errors of both cancel) give a linear
correction ``c`` with which the model's gradient equals the core's; IPOPT then
minimises ``model + c . x`` from the point (the model supplies the curvature) and
the step is kept if the core objective decreases. Each iteration costs one core
evaluation per free coordinate and one at the new point; the iteration stops once
a step's core decrease agrees with the corrected model's prediction to
:data:`REFINE_AGREEMENT` (a Newton step on a model whose gradient is exact and
whose curvature is right to that fraction leaves about its square of the gain).
"""

import numpy as np

from .. import covariance
from .. import equivalent as eq
from .. import errormodel as em
from .. import quasistatic as qs
from .. import units
from .._interrupt import check
from ..schedule import Schedule
from .nlp import REFINE_RUN_ITER
from .starts import first_angle

#: Model-corrected refinement iterations on the analysis core (at most).
REFINE_ITERATIONS = 3
#: Forward-difference steps of the refinement: angles [rad], dwells [s].
FD_ANGLE = 1e-3
FD_DWELL = 0.05
#: A refinement stops when a step improves the core objective by less than this [-]:
#: for the logarithmic heading objective 2e-7 is 1e-7 in sigma, a tenth of the 1e-6
#: to which optima are resolved.
REFINE_TOL = 2e-7
#: ... or when the corrected model predicted the core's decrease to this fraction:
#: the next step would then gain of the order of its square.
REFINE_AGREEMENT = 0.1
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def exact_schedule(problem, axes, angles, dwells):
    """Schedule with exact rotations whose total equals the fine-alignment time.

    The smooth rotation model differs from the exact durations by the smoothing of
    vanishing turns (:mod:`schedopt.symbolic`); the difference goes to the longest
    dwell. Returns ``(schedule, adjustment [s])``.

    Parameters
    ----------
    problem : Problem
        Its family bounds the angles, fixes the first angle (if any) and the least
        dwell; its mechanism times the rotations.
    axes : sequence of str (N,)
        Gimbal axis of every position (``"z"``, ``"x"`` or ``"y"``).
    angles : array_like (N,)
        Index angles [rad], clipped to the family's bounds.
    dwells : array_like (N,)
        Dwells [s], raised to the family's least dwell.

    Returns
    -------
    schedule : Schedule
        The schedule with exact rotations; its total equals ``alignment.fine_time``.
    adjustment : float
        Time added to the longest dwell (negative: removed) [s].
    """
    fam = problem.family
    a = np.clip(np.asarray(angles, dtype=float), fam.angle_min, fam.angle_max)
    if fam.first_angle is not None:
        a[0] = fam.first_angle
    # IPOPT may leave a bound violated by its relaxation (1e-8 relative).
    d = np.maximum(np.asarray(dwells, dtype=float), fam.min_dwell)
    s = Schedule.from_angles(a, d, problem.mechanism, axes)
    diff = problem.alignment.fine_time - s.total
    if diff != 0.0:
        k = int(np.argmax(d))
        d[k] += diff
        s = Schedule.from_angles(a, d, problem.mechanism, axes)
    return s, float(diff)


def needs(weights, problem):
    """Which costly core terms an objective needs: ``{heading, observability, drift_estimation}``.

    Parameters
    ----------
    weights : dict of str to float
        ``{term: weight}`` of the objective (:func:`schedopt.design.designer.objective_weights`) [-].
    problem : Problem
        Its ``objective.heading_sigma_max`` asks for the heading too.

    Returns
    -------
    dict of str to bool
        Keyword arguments ``heading``, ``observability``, ``drift_estimation`` of
        :func:`core_terms`.
    """
    return {"heading": "heading" in weights or problem.objective.heading_sigma_max is not None,
            "observability": "observability" in weights,
            "drift_estimation": "drift_estimation" in weights}


def core_terms(problem, schedule, heading=True, observability=True, drift_estimation=False):
    """Objective terms of a schedule evaluated with the analysis core.

    Parameters
    ----------
    problem : Problem
        The problem the schedule is evaluated under.
    schedule : Schedule
        The schedule (exact rotations).
    heading, observability, drift_estimation : bool
        Include the (costlier) heading sigma, quasi-static criterion and drift
        criterion.

    Returns
    -------
    dict
        ``r`` (:func:`schedopt.equivalent.horizontal_drift_residual`), ``r_general``
        (:func:`schedopt.equivalent.generalised_drift_residual`), and where asked
        ``heading_sigma`` [rad] (:func:`schedopt.covariance.predict`),
        ``observability`` (:func:`schedopt.quasistatic.criterion`) and
        ``drift_estimation`` with ``drift_sigma_ratio`` (:func:`drift_estimation_of`).
    """
    t = problem.alignment.fine_time
    m = eq.drift_integral_matrix(schedule, problem.attitude.mat_nb)
    out = {"r": eq.horizontal_drift_residual(m, t), "r_general": eq.generalised_drift_residual(problem, schedule)}
    if heading or drift_estimation:
        hist = covariance.predict(problem, schedule, final_only=True)
        out["heading_sigma"] = float(hist.attitude_sigma[-1][2])
        if drift_estimation:
            out["drift_estimation"], out["drift_sigma_ratio"] = drift_estimation_of(problem, hist)
    if observability:
        out["observability"] = qs.criterion(qs.information(problem, schedule))
    return out


def drift_estimation_of(problem, history):
    """Drift criterion of a covariance history: ``((1/n) log det (P_eps / P0_eps), sigma / sigma_0)``.

    Over the gyro drifts with a positive prior; the criterion is 0 for the prior and
    negative once the filter learns the drifts, and ``sigma / sigma_0`` (per drift,
    NaN for a known one) is the final 1-sigma over the prior 1-sigma.

    Parameters
    ----------
    problem : Problem
        The problem whose prior covariance (:func:`schedopt.errormodel.initial_covariance`)
        normalises the drifts.
    history : CovarianceHistory
        Predicted covariance (:func:`schedopt.covariance.predict`); its final
        covariance is used.

    Returns
    -------
    criterion : float
        ``(1/n) log det`` of the final drift covariance over the prior [-], ``-inf``
        for a singular one.
    ratio : list of float (3,)
        Final over prior 1-sigma of ``eps_x, eps_y, eps_z`` [-].

    Raises
    ------
    ValueError
        When every gyro drift has a zero prior.
    """
    p0 = em.initial_covariance(problem, em.constants(problem))
    d0 = np.sqrt(np.diag(p0)[6:9])
    idx = [i for i in range(3) if d0[i] > 0]
    if not idx:
        raise ValueError("the problem declares every gyro drift zero: there is no drift to estimate")
    cov = history.final[6:9, 6:9][np.ix_(idx, idx)] / np.outer(d0[idx], d0[idx])
    sign, logdet = np.linalg.slogdet(0.5 * (cov + cov.T))
    ratio = np.full(3, np.nan)
    ratio[idx] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return (float(logdet / len(idx)) if sign > 0 else float("-inf")), [float(v) for v in ratio]


def core_objective(weights, terms, heading_ref_var):
    """The designer's objective from core terms (same form as the NLP, :mod:`.nlp`).

    Parameters
    ----------
    weights : dict of str to float
        ``{term: weight}`` of the objective; with one term the heading and the
        criteria enter in log form, with several the heading ratio and the
        exponentials of the criteria are weighted [-].
    terms : dict
        Core terms (:func:`core_terms`) holding every term of ``weights``.
    heading_ref_var : float
        Reference heading variance ``sigma_1^2`` [rad^2]
        (:func:`heading_reference_variance`).

    Returns
    -------
    float
        Objective value [-], lower is better.
    """
    single = len(weights) == 1
    f = 0.0
    if "drift" in weights:
        f += weights["drift"] * terms["r_general"] ** 2
    if "heading" in weights:
        ratio = terms["heading_sigma"] ** 2 / heading_ref_var
        f += weights["heading"] * (np.log(ratio) if single else ratio)
    for k in ("observability", "drift_estimation"):
        if k in weights:
            f += weights[k] * (terms[k] if single else np.exp(terms[k]))
    return float(f)


def core_feasible(problem, terms):
    """True when the core terms meet the epsilon constraints of the objective.

    Parameters
    ----------
    problem : Problem
        Its ``objective.drift_residual_max`` [-] and ``objective.heading_sigma_max``
        [rad] are the constraints (None: no constraint).
    terms : dict
        Core terms (:func:`core_terms`); a missing ``heading_sigma`` counts as met.

    Returns
    -------
    bool
        Whether ``r`` and ``heading_sigma`` are within their limits (relative
        tolerance 1e-9).
    """
    obj = problem.objective
    if obj.drift_residual_max is not None and terms["r"] > obj.drift_residual_max * (1 + 1e-9) + 1e-12:
        return False
    if obj.heading_sigma_max is not None and terms.get("heading_sigma", 0.0) > obj.heading_sigma_max * (1 + 1e-9):
        return False
    return True


def heading_reference_variance(problem, model=None):
    """``sigma_1^2`` [rad^2]: heading variance of one static position for the whole alignment.

    With a Riccati ``model`` and a whole number of measurement intervals ``f T`` (a
    multiple of the table's stride), one entry of its dwell table (the discrete
    filter, :meth:`RiccatiModel.static_heading_variance`); otherwise
    :func:`schedopt.covariance.predict`.

    Parameters
    ----------
    problem : Problem
        The problem; the static position is at :func:`schedopt.design.starts.first_angle`
        on the family's first axis.
    model : RiccatiModel, optional
        The designer's Riccati model (:class:`schedopt.symbolic.RiccatiModel`); None
        evaluates with the analysis core.

    Returns
    -------
    float
        ``sigma_1^2`` [rad^2].
    """
    s = Schedule.from_angles([first_angle(problem)], [problem.alignment.fine_time], problem.mechanism,
                             [problem.family.axes[0]])
    steps = problem.alignment.fine_time * problem.alignment.measurement_rate
    if model is not None and abs(steps - round(steps)) < 1e-9 and round(steps) % model.table.stride == 0:
        return model.static_heading_variance(problem.attitude.mat_nb @ s.mat_bs(0.0), round(steps))
    return float(covariance.predicted_attitude_sigma(problem, s)[2] ** 2)


def term_report(terms):
    """The core terms in engineering units, as reported in ``objective["terms"]``.

    Parameters
    ----------
    terms : dict
        Core terms (:func:`core_terms`).

    Returns
    -------
    dict
        ``horizontal_drift_residual`` and ``generalised_drift_residual`` [-], and where
        present ``heading_sigma_arcsec`` [arcsec], ``observability_criterion`` [-],
        ``drift_estimation_criterion`` [-] and ``drift_sigma_ratio`` (3,) [-].
    """
    out = {"horizontal_drift_residual": terms["r"], "generalised_drift_residual": terms["r_general"]}
    if "heading_sigma" in terms:
        out["heading_sigma_arcsec"] = terms["heading_sigma"] / units.ARCSEC
    if "observability" in terms:
        out["observability_criterion"] = terms["observability"]
    if "drift_estimation" in terms:
        out["drift_estimation_criterion"] = terms["drift_estimation"]
        out["drift_sigma_ratio"] = terms["drift_sigma_ratio"]
    return out


class CoreEvaluator:
    """Core objective of the programme's points, counted.

    Parameters
    ----------
    problem : Problem
        The problem the points are evaluated under.
    weights : dict
        ``{term: weight}`` of the objective.
    heading_ref_var : float
        ``sigma_1^2`` [rad^2].
    """

    def __init__(self, problem, weights, heading_ref_var):
        self.problem = problem
        self.weights = weights
        self.href = heading_ref_var
        self.need = needs(weights, problem)
        self.evaluations = 0
        self._seen = {}

    @staticmethod
    def key(axes, angles, dwells):
        """The memo's key of a point: its axes and the bits of its angles and dwells.

        Parameters
        ----------
        axes : sequence of str
            Gimbal of every position.
        angles : array_like (N,)
            Index angles [rad].
        dwells : array_like (N,)
            Dwells [s].

        Returns
        -------
        tuple
            ``(axes, bytes of the angles, bytes of the dwells)``.
        """
        return tuple(axes), np.asarray(angles, dtype=float).tobytes(), np.asarray(dwells, dtype=float).tobytes()

    def __contains__(self, key):
        return key in self._seen

    def __call__(self, axes, angles, dwells):
        """``(objective, schedule, terms, feasible)`` of the exact schedule of a point.

        A point asked for again (to the bit) is answered from the first evaluation, which
        :attr:`evaluations` counts once.
        """
        key = self.key(axes, angles, dwells)
        if key not in self._seen:
            sch, _ = exact_schedule(self.problem, axes, angles, dwells)
            terms = core_terms(self.problem, sch, **self.need)
            self.evaluations += 1
            self._seen[key] = (core_objective(self.weights, terms, self.href), sch, terms,
                               core_feasible(self.problem, terms))
        return self._seen[key]

    def entries(self):
        """The memo, in the order of evaluation.

        Returns
        -------
        list of (key, value)
            :meth:`key` of every point evaluated and its ``(objective, schedule, terms,
            feasible)``.
        """
        return list(self._seen.items())

    def merge(self, entries):
        """Take the evaluations another process made of the same problem (:meth:`entries`).

        A point evaluated here already keeps its value (the two are the same to the bit:
        the evaluation is deterministic); a new one counts in :attr:`evaluations` as if
        evaluated here.

        Parameters
        ----------
        entries : list of (key, value)
            Items of another evaluator's memo.

        Returns
        -------
        int
            Number of points new here.
        """
        new = 0
        for key, value in entries:
            if key not in self._seen:
                self._seen[key] = value
                self.evaluations += 1
                new += 1
        return new


class Prefetch:
    """Core evaluations known to be asked for later, made where a process would wait.

    The designer's ranking (:func:`schedopt.design.designer._rank_and_refine`) evaluates
    every structured start on the analysis core. Those points are known before the
    multi-start; a process of the multi-start that waits for the other one
    (:mod:`schedopt.design.parallel`) evaluates them meanwhile, one at a time, and the
    ranking finds them in the evaluator's memo. The values are those the ranking would
    compute.

    Parameters
    ----------
    evaluate : CoreEvaluator
        The evaluator the ranking uses.
    points : list of (axes, angles, dwells)
        The points, in the order this process takes them [rad, s].
    """

    def __init__(self, evaluate, points):
        self.evaluate = evaluate
        self.points = list(points)
        self._mark = 0

    def run(self, stop, reverse=False):
        """Evaluate the points not evaluated yet until ``stop()`` is true.

        Parameters
        ----------
        stop : callable
            Asked before every point; True ends the run (the other process is ready).
        reverse : bool
            Take the points from the last (the child: this process takes them from the
            first, so that the two seldom evaluate the same one).

        Returns
        -------
        int
            Points evaluated.
        """
        done = 0
        for axes, angles, dwells in (reversed(self.points) if reverse else self.points):
            if self.evaluate.key(axes, angles, dwells) in self.evaluate:
                continue
            if stop():
                break
            self.evaluate(axes, angles, dwells)
            done += 1
        return done

    def begin(self):
        """Mark the memo: :meth:`made` returns what is evaluated after this call (the child's
        own evaluations, to send back)."""
        self._mark = len(self.evaluate.entries())

    def made(self):
        """The memo's entries since :meth:`begin`.

        Returns
        -------
        list of (key, value)
            :meth:`CoreEvaluator.entries` evaluated since.
        """
        return self.evaluate.entries()[self._mark:]

    def merge(self, entries):
        """:meth:`CoreEvaluator.merge` of the other process's entries.

        Parameters
        ----------
        entries : list of (key, value) or None
            The other process's :meth:`made`.

        Returns
        -------
        int
            Points new here.
        """
        return self.evaluate.merge(entries or [])


def _directions(nlp, x):
    """Feasible directions (2N, k) at ``x``: every free angle and every dwell but the
    longest, which takes up the time (to first order), and the step of each."""
    n = nlp.n
    grad = nlp.time_gradient(x)
    slack = n + int(np.argmax(x[n:]))
    cols, steps = [], []
    for i in range(2 * n):
        if i == slack or nlp.lbx[i] == nlp.ubx[i]:
            continue
        d = np.zeros(2 * n)
        d[i] = 1.0
        d[slack] = -grad[i] / grad[slack]
        h = FD_ANGLE if i < n else FD_DWELL / nlp.total
        # Step inwards at a bound.
        if np.any(x + h * d > nlp.ubx) or np.any(x + h * d < nlp.lbx):
            h = -h
        cols.append(d)
        steps.append(h)
    return np.array(cols).T, np.array(steps)


def refine(nlp, x, evaluate, start=None, iterations=REFINE_ITERATIONS):
    """Model-corrected refinement of a local solution on the analysis core (module docstring).

    Parameters
    ----------
    nlp : FamilyNLP
        The programme the point solves.
    x : ndarray (2N,)
        Its decision vector [rad for the angles, - for the dwell fractions].
    evaluate : CoreEvaluator
        Core objective of the programme's points.
    start : tuple, optional
        ``evaluate`` at ``x`` if already known.
    iterations : int
        Largest number of corrected solves.

    Returns
    -------
    x : ndarray (2N,)
        The refined point (``x`` itself if no step improved the core)
        [rad for the angles, - for the dwell fractions].
    value : tuple
        ``evaluate`` at it.
    report : dict
        ``iterations``, ``core_evaluations``, ``objective_before``, ``objective_after``,
        ``trace`` (the core objective of every accepted point), ``improved``.
    runs : list of LocalSolution
        The corrected IPOPT runs.
    accepted : LocalSolution or None
        The run of the last step kept.
    """
    n = nlp.n
    t = nlp.total
    x = np.asarray(x, dtype=float)
    cur = evaluate(nlp.axes, x[:n], x[n:] * t) if start is None else start
    first = cur[0]
    runs = []
    accepted = None
    done = 0
    trace = [float(cur[0])]
    for _ in range(iterations):
        dirs, steps = _directions(nlp, x)
        if dirs.size == 0:
            break
        fm0 = nlp.evaluate(x)[0]
        delta = np.empty(len(steps))
        for j, h in enumerate(steps):
            xp = x + h * dirs[:, j]
            fc = evaluate(nlp.axes, xp[:n], xp[n:] * t)[0]
            delta[j] = ((fc - cur[0]) - (nlp.evaluate(xp)[0] - fm0)) / h
        check()
        # Any c with D^T c = delta corrects the gradient on the constraint manifold;
        # the least-norm one leaves the normal direction alone.
        lin = dirs @ np.linalg.solve(dirs.T @ dirs, delta)
        sol = nlp.solve(x, "core_refinement", lin=lin, max_iter=REFINE_RUN_ITER if nlp.symbolic == "mx" else None)
        check()
        runs.append(sol)
        done += 1
        if not (np.isfinite(sol.objective) and (sol.status in _SUCCESS or sol.origin.endswith(":capped")
                                                 or sol.status == "Maximum_Iterations_Exceeded")):
            break
        x1 = np.concatenate([sol.angles, sol.dwells / t])
        predicted = nlp.evaluate(x, lin=lin)[0] - sol.objective
        new = evaluate(nlp.axes, sol.angles, sol.dwells)
        if not (new[3] and new[0] < cur[0]):
            break
        gain = cur[0] - new[0]
        trace.append(float(new[0]))
        x, cur, accepted = x1, new, sol
        if gain < REFINE_TOL or abs(gain - predicted) <= REFINE_AGREEMENT * gain:
            break
    return x, cur, {"iterations": done, "core_evaluations": evaluate.evaluations,
                    "objective_before": float(first), "objective_after": float(cur[0]), "trace": trace,
                    "improved": bool(cur[0] < first)}, runs, accepted
