"""Fine-alignment Kalman filter of the simulator (closed loop, zero-velocity measurement).

Model
    The error model of :mod:`schedopt.errormodel` (``system_matrix``, ``noise_matrix``,
    ``measurement_matrix``, ``initial_covariance``, ``measurement_noise``), with the
    IMU-frame drift and bias states mapped into n through ``C_s^n(t)``. The nominal
    filter's transition matrices are those of the analysis core
    (:func:`schedopt.covariance.intervals`) on the simulator's measurement grid, with
    rotation sub-steps of one IMU sample; the per-run filter uses the same sub-steps
    (:class:`schedopt.covariance.Grid`) with each run's own ``C_s^n``. Both run the
    Kalman kernel :mod:`schedopt.kalman` (Joseph-form updates).

Nominal model (default)
    ``C_s^n(t) = C_b^n C_s^b(t)`` with the problem's attitude and the schedule's gimbal
    angles. Feedback keeps each run's navigated ``C_s^n`` within its (small)
    misalignment of this nominal one, so one model serves every run, and the covariance
    and the gains, which do not depend on the data, are computed once
    (:class:`NominalFilter`) and applied to all runs.
Per-run model
    :class:`PerRunFilter` builds ``F`` from each run's own navigated body attitude
    ``C^_b^n`` (at the start of every measurement interval) and the gimbal angles,
    ``C_s^n = C^_b^n C_s^b(t)``, with one covariance and gain per run. It exists to check
    the nominal choice (their results agree to the size of the misalignment).

Feedback (closed loop) after each update: the attitude ``q_ns <- q(phi^) * q_ns`` (paper
eq. 24, ``C = (I + [phi^ x]) C'``), the velocity ``v <- v - dV^``, and the drift, bias
and scale-factor estimates are accumulated and compensate the raw IMU output of the
following samples; the estimate is then zero, so the state prediction is trivial.
"""

from dataclasses import dataclass

import numpy as np

from .. import covariance
from .. import errormodel as em
from .. import kalman



@dataclass(frozen=True)
class MeasurementPlan:
    """Filter intervals on the fine-alignment samples.

    Parameters
    ----------
    bounds : ndarray (J + 1,)
        Sample indices of the interval ends [samples], ``bounds[0] == 0``.
    update : ndarray (J,) of bool
        Whether interval ``j`` ends with a zero-velocity update (only a trailing
        partial interval does not) [-].
    sample_rate : float
        IMU rate [Hz].
    """

    bounds: np.ndarray
    update: np.ndarray
    sample_rate: float

    @property
    def n_intervals(self):
        """Number of filter intervals ``J``."""
        return len(self.update)

    @property
    def times(self):
        """Interval end times [s] from the start of the fine alignment, ``(J + 1,)``."""
        return self.bounds / self.sample_rate


def measurement_plan(n_fine, sample_rate, measurement_rate):
    """Zero-velocity updates at ``measurement_rate`` [Hz], on the nearest IMU sample.

    Parameters
    ----------
    n_fine : int
        Samples of the fine alignment.
    sample_rate, measurement_rate : float
        IMU rate and zero-velocity update rate [Hz].

    Returns
    -------
    MeasurementPlan
        Intervals of about ``sample_rate / measurement_rate`` samples each, all ending
        with an update, plus a trailing interval without update when the last update
        falls short of ``n_fine``.
    """
    step = sample_rate / measurement_rate
    n_meas = int(np.floor(n_fine / step + 1e-9))
    idx = np.unique(np.rint(np.arange(1, n_meas + 1) * step).astype(int))
    idx = idx[(idx >= 1) & (idx <= n_fine)]
    update = [True] * len(idx)
    if not len(idx) or idx[-1] < n_fine:
        idx = np.append(idx, n_fine)
        update.append(False)
    return MeasurementPlan(np.concatenate([[0], idx]).astype(int), np.array(update), float(sample_rate))


class NominalFilter:
    """Covariance and gains of the nominal model, computed once for all runs.

    Parameters
    ----------
    problem : Problem
        Site, IMU model, nominal attitude ``problem.attitude`` and filter settings.
    schedule : Schedule
        Gimbal angles of the fine alignment.
    plan : MeasurementPlan
        Filter intervals on the IMU samples.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default the problem's).
    p0 : ndarray (n, n), optional
        Covariance at the start [state units^2] (default
        :func:`schedopt.errormodel.initial_covariance`).
    start : int
        The filter starts at the end of interval ``start`` (``-1``: at the start of the
        fine alignment); earlier intervals have zero gain and the covariance ``p0``.

    Attributes
    ----------
    gains : ndarray (J, n, 3)
        Kalman gain of every interval (zero where there is no update).
    covariances : ndarray (J + 1, n, n)
        ``P0`` then the covariance at every interval end (after its update) [SI^2].
    per_run : bool
        False: one gain for all runs (the interface flag :func:`schedopt.sim.engine.run` reads).
    """

    per_run = False

    def __init__(self, problem, schedule, plan, states=None, p0=None, start=-1):
        self.c = c = em.constants(problem, states)
        self.plan = plan
        self.start = int(start)
        # The analysis core's discretisation on the simulator's measurement grid, with
        # rotation sub-steps of one IMU sample (the mechanisation's own step).
        steps = covariance.intervals(c, schedule, problem.attitude.mat_nb, None,
                                     rotation_step=1.0 / plan.sample_rate,
                                     times=plan.times[1:], update=plan.update)
        p0 = em.initial_covariance(problem, c) if p0 is None else np.asarray(p0, dtype=float)
        first = self.start + 1
        n, n_j = c.n_states, plan.n_intervals
        covs, gains = kalman.riccati(p0, steps.phi[first:], steps.qd[first:], em.measurement_matrix(c),
                                     em.measurement_noise(problem), plan.update[first:], joseph=True)
        self.covariances = np.concatenate([np.broadcast_to(p0, (first, n, n)), covs])
        self.gains = np.concatenate([np.zeros((first, n, 3)), gains]) if first else gains
        assert self.covariances.shape[0] == n_j + 1

    def gain(self, j, mat_nb_hat=None):
        """Gain ``(n, 3)`` of interval ``j`` (the same for every run).

        Parameters
        ----------
        j : int
            Interval index.
        mat_nb_hat : ignored
            Accepted for the interface of :class:`PerRunFilter`.

        Returns
        -------
        ndarray (n, 3)
            Kalman gain [state units per m/s], zero where the interval has no update or lies
            before ``start``.
        """
        return self.gains[j]

    def covariance(self, j):
        """Covariance ``(n, n)`` at the end of interval ``j`` (``j = -1``: ``P0``).

        Parameters
        ----------
        j : int
            Interval index.

        Returns
        -------
        ndarray (n, n)
            Error-state covariance after the update of interval ``j`` [SI^2].
        """
        return self.covariances[j + 1]


class PerRunFilter:
    """Covariance and gain of every run from its own navigated attitude.

    Call :meth:`gain` once per interval, in order, with the runs' body attitude
    estimates at the interval start. The sub-steps are those of the nominal filter
    (:class:`schedopt.covariance.Grid` with rotation sub-steps of one IMU sample);
    only the coupling of the sensor states, which depends on ``C_s^n``, is evaluated
    per run.

    Parameters
    ----------
    problem : Problem
        Site, IMU model and filter settings (``P0``, measurement noise).
    schedule : Schedule
        Gimbal angles of the fine alignment.
    plan : MeasurementPlan
        Filter intervals on the IMU samples.
    runs : int
        Number of runs ``R``.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default the problem's).

    Attributes
    ----------
    history : list of ndarray (R, n, n)
        ``P0`` then the covariances at the end of every interval reached so far [SI^2].
    per_run : bool
        True: one gain per run (the interface flag :func:`schedopt.sim.engine.run` reads).
    """

    per_run = True

    def __init__(self, problem, schedule, plan, runs, states=None):
        self.c = em.constants(problem, states)
        self.plan = plan
        self.grid = covariance.Grid(self.c, schedule, plan.times[1:], rotation_step=1.0 / plan.sample_rate)
        self.r = em.measurement_noise(problem)
        self.h = em.measurement_matrix(self.c)
        p0 = em.initial_covariance(problem, self.c)
        self.p = np.broadcast_to(p0, (runs,) + p0.shape).copy()
        self.history = [self.p.copy()]
        self._j = 0

    def gain(self, j, mat_nb_hat):
        """Propagate every run's covariance over interval ``j`` and update it.

        Parameters
        ----------
        j : int
            Interval index (must be the next one).
        mat_nb_hat : ndarray (R, 3, 3)
            Navigated body attitudes ``C_b^n`` at the interval start [-].

        Returns
        -------
        ndarray (n, 3, R)
            Gains [state units per m/s] (zero if the interval has no update).
        """
        if j != self._j:
            raise ValueError("PerRunFilter.gain must be called for consecutive intervals")
        self._j += 1
        phi, qd = self.grid.transitions(mat_nb_hat, j)
        p = kalman.propagate(self.p, phi[:, 0], qd[0])
        k = np.zeros(p.shape[:1] + (self.c.n_states, self.h.shape[0]))
        if self.plan.update[j]:
            k = kalman.gain(p, self.h, self.r)
            p = kalman.update_joseph(p, k, self.h, self.r)
        self.p = p
        self.history.append(p.copy())
        return np.moveaxis(k, 0, -1)

    def covariance(self, j):
        """Covariances ``(R, n, n)`` at the end of interval ``j`` (``j = -1``: ``P0``).

        Parameters
        ----------
        j : int
            Interval index (an interval :meth:`gain` has already been called for).

        Returns
        -------
        ndarray (R, n, n)
            Error-state covariance of every run after the update of interval ``j`` [SI^2].
        """
        return self.history[j + 1]


def nees(error, cov):
    """Normalised estimation error squared of every run.

    States whose variance is zero (error sources the problem leaves out) are skipped.

    Parameters
    ----------
    error : ndarray (n, R)
        True minus estimated state [SI: state units].
    cov : ndarray (n, n) or (R, n, n)
        Filter covariance [state units^2].

    Returns
    -------
    values : ndarray (R,)
        NEES of every run [-].
    dof : int
        Number of states used.
    """
    cov = np.asarray(cov)
    d = np.diagonal(cov, axis1=-2, axis2=-1)
    d = d if d.ndim == 1 else d.max(0)
    keep = np.flatnonzero(d > 0.0)
    e = np.asarray(error)[keep].T                                    # (R, m)
    sub = cov[..., keep[:, None], keep[None, :]]
    s = np.sqrt(np.diagonal(sub, axis1=-2, axis2=-1))
    # Scaling to unit diagonal keeps the solve well conditioned across units.
    corr = sub / (s[..., :, None] * s[..., None, :])
    z = e / s
    inv = np.linalg.inv(corr)
    # An elementwise product and a running sum per run: each run's value is the same whatever
    # the number of runs evaluated together (a multi-axis sum may reorder its additions).
    terms = (z[:, :, None] * inv * z[:, None, :]).reshape(len(z), -1)
    return np.cumsum(terms, axis=1)[:, -1], len(keep)


def nees_bounds(dof, runs, level=0.95):
    """Two-sided ``level`` bounds of the mean NEES of ``runs`` runs with ``dof`` states.

    The sum of the runs' NEES is chi-square with ``dof * runs`` degrees of freedom; the
    bounds are its ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles divided by ``runs``.

    Parameters
    ----------
    dof : int
        States per run (the ``dof`` of :func:`nees`).
    runs : int
        Number of runs averaged.
    level : float
        Probability inside the bounds [-].

    Returns
    -------
    lower, upper : float
        Bounds of the mean NEES [-].
    """
    from scipy.stats import chi2          # imported on use: scipy.stats is slow to import
    a = 0.5 * (1.0 - level)
    k = dof * runs
    return float(chi2.ppf(a, k) / runs), float(chi2.ppf(1.0 - a, k) / runs)
