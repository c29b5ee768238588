"""Kalman covariance (Riccati) prediction along a schedule.

The filter measures the velocity at ``alignment.measurement_rate``. Between two
measurements the covariance is propagated exactly: over a dwell ``F`` is constant
and one Van Loan discretisation per dwell and interval length is reused; during a
rotation ``F(t)`` varies and the interval is cut into sub-steps of at most
``rotation_step`` seconds, each discretised with ``F`` at its midpoint (error of
second order in the sub-step). The update uses the Joseph form.
Also valid for ideal (instantaneous) rotations, which have no sub-steps.
"""

from dataclasses import dataclass

import numpy as np

from . import errormodel as em

#: Largest sub-step inside rotations [s].
ROTATION_STEP = 0.05


@dataclass
class CovarianceHistory:
    """Predicted filter covariance over the fine alignment.

    Attributes
    ----------
    times : ndarray (K,)
        Times after the start of the fine alignment [s]; ``times[0] == 0``.
    covariance : ndarray (K, n, n)
        Covariance after the update at each time (SI^2).
    states : tuple of str
    attitude_sigma : ndarray (K, 3)
        1-sigma of pitch, roll, heading errors [rad].
    """

    times: np.ndarray
    covariance: np.ndarray
    states: tuple
    attitude_sigma: np.ndarray

    @property
    def final(self):
        return self.covariance[-1]

    @property
    def sigma(self):
        """1-sigma of every state over time (K, n) [SI]."""
        return np.sqrt(np.maximum(np.diagonal(self.covariance, axis1=1, axis2=2), 0.0))


def _steps(schedule, c, mat_nb, dt, rotation_step):
    """Yield ``(t_end, phi, qd, update)`` for every measurement interval."""
    total = schedule.total
    n_meas = int(np.floor(total / dt + 1e-9))
    times = [k * dt for k in range(1, n_meas + 1)]
    if total - (times[-1] if times else 0.0) > 1e-9:
        times.append(total)
    bounds = []
    for kind, k, t0, t1 in schedule.segments():
        if t1 > t0:
            bounds.append((kind, k, t0, t1))
    cache = {}
    t_prev = 0.0
    seg_i = 0
    for t_end in times:
        update = abs(t_end / dt - round(t_end / dt)) < 1e-9
        phi = None
        qd = None
        t = t_prev
        while t < t_end - 1e-12:
            while seg_i < len(bounds) - 1 and bounds[seg_i][3] <= t + 1e-12:
                seg_i += 1
            kind, k, s0, s1 = bounds[seg_i]
            t_stop = min(t_end, s1) if seg_i < len(bounds) - 1 else t_end
            h = t_stop - t
            if kind == "dwell":
                key = (k, round(h, 9))
                if key not in cache:
                    c_ns = mat_nb @ schedule.mat_bs(0.5 * (s0 + s1))
                    cache[key] = em.discretize_exact(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), h)
                pieces = [cache[key]]
            else:
                m = max(1, int(np.ceil(h / rotation_step - 1e-9)))
                mids = t + (np.arange(m) + 0.5) * h / m
                c_ns = mat_nb @ schedule.mat_bs(mids)
                rates = schedule.rate_bs_s(mids)
                # Sub-steps are short (<= rotation_step): a 5th-order Taylor series is
                # exact to rounding there and runs batched over all sub-steps.
                phis, qds = em.discretize(em.system_matrix(c, c_ns, rates.T), em.noise_matrix(c, c_ns),
                                          h / m, order=5, squarings=0)
                pieces = zip(phis, qds)
            for p_, q_ in pieces:
                if phi is None:
                    phi, qd = p_, q_
                else:
                    phi, qd = p_ @ phi, p_ @ qd @ p_.T + q_
            t = t_stop
        t_prev = t_end
        yield t_end, phi, qd, update


def predict(problem, schedule, states=None, rotation_step=ROTATION_STEP, p0=None):
    """Propagate the filter covariance along a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"`` or ``"scale_factor"`` (default: the problem's).
    rotation_step : float
        Largest sub-step inside rotations [s].
    p0 : ndarray (n, n), optional
        Initial covariance (default :func:`schedopt.errormodel.initial_covariance`).

    Returns
    -------
    CovarianceHistory
    """
    c = em.constants(problem, states)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c) if p0 is None else np.array(p0, dtype=float)
    r = em.measurement_noise(problem)
    n = c.n_states
    eye = np.eye(n)
    dt = 1.0 / problem.alignment.measurement_rate
    jac = em.euler_error_jacobian(mat_nb)
    times = [0.0]
    covs = [p.copy()]
    for t_end, phi, qd, update in _steps(schedule, c, mat_nb, dt, rotation_step):
        p = phi @ p @ phi.T + qd
        if update:
            s = p[:3, :3] + r
            k = np.linalg.solve(s, p[:3, :]).T
            ikh = eye.copy()
            ikh[:, :3] -= k
            p = ikh @ p @ ikh.T + k @ r @ k.T
        p = 0.5 * (p + p.T)
        times.append(t_end)
        covs.append(p)
    covs = np.array(covs)
    att = np.einsum("ij,kjl,ml->kim", jac, covs[:, 3:6, 3:6], jac)
    sig = np.sqrt(np.maximum(np.diagonal(att, axis1=1, axis2=2), 0.0))
    return CovarianceHistory(np.array(times), covs, c.states, sig)


def predicted_attitude_sigma(problem, schedule, states=None):
    """Final predicted 1-sigma of (pitch, roll, heading) [rad], shape (3,)."""
    return predict(problem, schedule, states).attitude_sigma[-1]
