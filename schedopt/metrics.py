"""Figures of merit of one schedule: one result object, JSON-ready.

:func:`evaluate` is what the designer, the simulator and the reports quote for a
schedule; every value comes from the analysis modules (:mod:`schedopt.equivalent`,
:mod:`schedopt.covariance`, :mod:`schedopt.observability`), nothing is computed here.
The :class:`Metrics` it returns is the JSON-ready dictionary of the figures (units in
the key names, SI where a key says so) and keeps the analyses behind them
(``covariance``, ``observability``, ``drift_matrix``), so that comparisons and reports
reuse them instead of computing them again.
"""

import numpy as np

from . import covariance as cov
from . import units, validity
from .equivalent import drift_integral_matrix, horizontal_drift_residual
from .observability import analyze

_EULER = ("pitch", "roll", "heading")


class Metrics(dict):
    """The figures of merit of a schedule (see :func:`evaluate` for the keys), with the
    analyses they come from.

    A dictionary of JSON values (so ``json.dumps`` and every ``metrics["key"]`` work as
    for a plain dict) with three attributes that are not serialised:

    Attributes
    ----------
    covariance : schedopt.covariance.CovarianceHistory
        The Riccati prediction along the schedule at every measurement (SI), made when
        first asked for (the figures need only its end).
    observability : schedopt.observability.ObservabilityResult
        Observability analysis of the schedule.
    drift_matrix : ndarray, shape (3, 3)
        ``M = int C_s^n dt`` [s] (rows E, N, U; columns IMU x, y, z).
    """

    observability = None
    drift_matrix = None
    #: ``(problem, schedule, states)`` the history is predicted from when asked for.
    _source = None
    _covariance = None

    @property
    def covariance(self):
        """The prediction along the schedule (:func:`schedopt.covariance.predict`), or None."""
        if self._covariance is None and self._source is not None:
            self._covariance = cov.predict(*self._source)
        return self._covariance

    @covariance.setter
    def covariance(self, history):
        self._covariance = history

    def to_dict(self):
        """The figures as a plain dictionary (engineering units in the key names).

        Returns
        -------
        dict
            A shallow copy of the figures, without the analyses.
        """
        return dict(self)

    def __reduce__(self):
        # Pickled (worker processes, caches) as the figures alone: the analyses are large
        # and can be computed again.
        return (Metrics, (dict(self),))


def evaluate(problem, schedule, states=None):
    """Evaluate a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's ``filter.states``).

    Returns
    -------
    Metrics
        JSON-ready, engineering units at the boundary:

        ``horizontal_drift_residual`` [-]
            ``r`` of :func:`schedopt.equivalent.horizontal_drift_residual`
            (1: one level position, 0: horizontal drift cancelled).
        ``predicted_sigma_arcsec`` : {``heading``, ``pitch``, ``roll``} [arcsec]
            Final predicted 1-sigma of the Euler-angle errors (Riccati prediction).
        ``predicted_state_sigma`` : {state: value} [SI]
            Final predicted 1-sigma of every error state.
        ``observability_rank``, ``stripped_rank``, ``n_states`` [-]
            Ranks of the scaled total / stripped observability matrices.
        ``min_observability_degree`` [-]
            Weakest per-state SVD observability degree (Cheng et al.) in [0, 1]:
            ``s_i / s_max`` of the singular vector in which the weakest state has
            its largest component, in prior-sigma scaled coordinates (see
            :mod:`schedopt.observability`); about 1e-19 for an unobservable state.
        ``weakest_state`` : str
            The state with that degree.
        ``min_covariance_degree`` [-]
            Weakest Ham & Brown degree ``1 - P_kk / P0_kk`` in [0, 1].
        ``fisher_logdet`` [-]
            log-determinant of the scaled Fisher information.
        ``rotation_s``, ``total_s`` [s]
            Time spent rotating and the schedule duration.
        ``states`` : str
            The state model used.
        ``not_estimated`` : list of str
            States of the model with zero prior (error sources the problem declares absent).
        ``practically_unobservable`` : list of str
            States whose 1-sigma falls by less than
            :data:`schedopt.observability.PRACTICAL_FRACTION` of the prior.
        ``warnings`` : list of dict
            :func:`schedopt.validity.check`: where the linear model behind these
            numbers cannot be trusted (``{"code", "message"}``).
    """
    kind = states or problem.alignment.states
    # One discretisation, with each run of identical measurement intervals given once,
    # serves the final covariance and the Fisher information (the history along the
    # schedule is predicted when asked for, Metrics.covariance).
    steps = cov.final_intervals(problem, schedule, kind)
    hist = cov.predict(problem, schedule, kind, steps=steps)
    obs = analyze(problem, schedule, kind, history=hist, steps=steps)
    m = drift_integral_matrix(schedule, problem.attitude.mat_nb)
    sig = hist.attitude_sigma[-1] / units.ARCSEC
    weakest = int(np.argmin(obs.degrees))
    out = Metrics({
        "horizontal_drift_residual": horizontal_drift_residual(m, schedule.total),
        "predicted_sigma_arcsec": {k: float(v) for k, v in zip(_EULER, sig)},
        "predicted_state_sigma": {s: float(v) for s, v in zip(hist.states, hist.sigma[-1])},
        "observability_rank": int(obs.rank),
        "stripped_rank": int(obs.stripped_rank),
        "n_states": int(obs.n_states),
        "min_observability_degree": float(obs.degrees[weakest]),
        "weakest_state": obs.states[weakest],
        "min_covariance_degree": float(np.min(obs.covariance_degrees)),
        "fisher_logdet": float(obs.fisher.logdet),
        "rotation_s": float(schedule.rotation_time),
        "total_s": float(schedule.total),
        "states": kind,
        "not_estimated": list(obs.not_estimated),
        "practically_unobservable": list(obs.practically_unobservable),
        "warnings": validity.check(problem, schedule),
    })
    out._source, out.observability, out.drift_matrix = (problem, schedule, kind), obs, m
    return out


#: Engineering unit of every error state at the boundary: name prefix -> (factor, unit);
#: ``value_eng = value_si / factor``.
STATE_UNITS = {
    "dV": (1.0, "m/s"),
    "phi": (units.ARCSEC, "arcsec"),
    "eps": (units.DPH, "deg/h"),
    "nabla": (units.UG, "ug"),
    "kg": (units.PPM, "ppm"),
    "ka": (units.PPM, "ppm"),
    "mg": (units.ARCSEC, "arcsec"),
    "ma": (units.ARCSEC, "arcsec"),
    "bg": (units.DPH, "deg/h"), "ba": (units.UG, "ug"),
}


def state_unit(name):
    """``(factor, unit)`` of a state name: ``value_eng = value_si / factor``.

    Parameters
    ----------
    name : str
        State name, e.g. ``"eps_x"``.

    Returns
    -------
    factor : float
        SI value of one engineering unit (:data:`STATE_UNITS`) [SI unit per engineering unit].
    unit : str
        The engineering unit, e.g. ``"deg/h"``.

    Raises
    ------
    KeyError
        If the name's prefix (before the first ``_``) is not in :data:`STATE_UNITS`.
    """
    prefix = name.split("_")[0]
    if prefix not in STATE_UNITS:
        raise KeyError(f"no engineering unit for state {name!r} (known prefixes: {sorted(STATE_UNITS)})")
    return STATE_UNITS[prefix]
