"""Heading-free first stage of the alignment: converges from any heading error.

The fine-alignment filter of :mod:`schedopt.errormodel` is linear in small attitude
errors. A MEMS IMU whose gyro bias rivals the horizontal Earth rate leaves analytic
coarse alignment with tens of degrees of heading error, and a filter linearised about
that heading does not converge to what it predicts. This stage needs no heading at all.

Model
    On a static base the Earth rate and the specific force resolved in the body frame,
    ``u = C_n^b w_ie^n`` [rad/s] and ``a = C_n^b f^n`` [m/s^2], are constant whatever
    the heading. While the IMU dwells at gimbal orientation ``M = C_s^b`` the gyros and
    accelerometers average, over an interval of ``h`` seconds,

        y_g = sum(dtheta) / h = M^T u + eps + b_g + n_g,   E[n_g n_g^T] = ARW^2 / h
        y_a = sum(dv) / h     = M^T a + nab + b_a + n_a,   E[n_a n_a^T] = VRW^2 / h

    with the constant drift ``eps`` and bias ``nab`` (and, with ``filter.markov_states``,
    the Gauss-Markov parts ``b_g``, ``b_a``). Everything is *linear* in the state
    ``x = [u, a, eps, nab (, k_a) (, b_g, b_a)]``, so a Kalman filter over ``x`` is exact for
    any heading, from a diffuse prior on ``u`` and ``a``. With scale-factor states in the
    filter, the accelerometer scale factors ``k_a`` are states too: their output error
    ``diag(M^T a) k_a`` is linear in ``k_a`` about the nominal ``a``, which does not depend
    on the heading (only on pitch and roll), and a level error of ``k_a`` times the tilt
    would otherwise go unmodelled. The gyro scale factors are left out: times the Earth
    rate they are far below any drift. Intervals that contain a rotation carry no
    measurement (the turn rate times the gyro scale factor would corrupt them); the
    Gauss-Markov states propagate through them. Misalignment errors are left to the
    second stage. The covariance depends only on the schedule, so one covariance and
    one gain per interval serve every run.

Attitude
    ``C_b^n`` from ``a`` and ``u`` as analytic coarse alignment builds it from the mean
    specific force and rate (:func:`schedopt.sim.coarse.analytic`): gravity fixes the
    level, the horizontal Earth rate the heading, for any heading in (-180, 180] deg.

Handover
    At the first filter interval end of the fine alignment where the stage's heading
    1-sigma is below :data:`HANDOVER_SIGMA`, the linear filter takes over with the
    attitude, drift and bias estimates of this stage, zero velocity, and the prior
    ``P_B = T P_A T^T``: ``T`` maps the stage's errors into the linear filter's
    ``[phi, deps, dnab (, db_g, db_a)]`` through the Jacobian of the attitude with respect
    to ``u`` and ``a`` (central differences at the nominal attitude); the velocity prior is
    the problem's, the scale-factor and misalignment priors too. Every datum is used
    once: this stage before the handover, the linear filter after it. If the heading
    1-sigma never falls below the limit, the alignment ends in this stage: its covariance
    still predicts the error while the heading 1-sigma is below :data:`PREDICTION_LIMIT`
    (the stage is linear; only the attitude mapping is linearised), and beyond that nothing
    linear does (``predictable`` is False).
"""

from dataclasses import dataclass

import numpy as np

from . import errormodel as em
from . import kalman, units
from .rotation import mat_from_rotvec, small_angle_from_mat
from .schedule import mat_bs_from_gimbal

#: Heading 1-sigma below which the linear filter takes over [rad].
HANDOVER_SIGMA = 2.0 * units.DEG
#: Heading 1-sigma below which the stage's own covariance is a prediction of its attitude
#: error [rad]: its model is linear for any heading, and only the mapping of ``u``, ``a``
#: into the attitude is linearised, which holds to a few per cent up to here.
PREDICTION_LIMIT = 10.0 * units.DEG
_DIFF = 1e-7


def state_names(markov=False, scale_factor=False):
    """Names of the stage's states.

    Parameters
    ----------
    markov : bool
        Append the Gauss-Markov bias states ``bg_x ... ba_z``.
    scale_factor : bool
        Insert the accelerometer scale factors ``ka_x, ka_y, ka_z`` after the biases.

    Returns
    -------
    tuple of str
        ``u_x ... u_z, a_x ... a_z, eps_x ... eps_z, nabla_x ... nabla_z`` and the optional
        states, in the order of the stage's state vector.
    """
    names = tuple(f"{q}_{a}" for q in ("u", "a", "eps", "nabla") for a in "xyz")
    if scale_factor:
        names += ("ka_x", "ka_y", "ka_z")
    return names + (em.MARKOV_STATES if markov else ())


def _layout(problem):
    """``(markov, scale_factor, slices)`` of the stage's states for a problem."""
    markov = problem.alignment.markov_states
    sf = problem.alignment.states in ("scale_factor", "misalignment")
    sl = {"u": slice(0, 3), "a": slice(3, 6), "eps": slice(6, 9), "nab": slice(9, 12)}
    k = 12
    if sf:
        sl["ka"] = slice(k, k + 3)
        k += 3
    if markov:
        sl["bg"], sl["ba"] = slice(k, k + 3), slice(k + 3, k + 6)
    return markov, sf, sl


def body_vectors(problem, mat_nb=None):
    """True ``u = C_n^b w_ie^n`` [rad/s] and ``a = C_n^b f^n`` [m/s^2] of an attitude (default the problem's).

    Parameters
    ----------
    problem : Problem
        Site (Earth rate, gravity) and, without ``mat_nb``, the attitude.
    mat_nb : ndarray (3, 3), optional
        Attitude ``C_b^n`` [-]; None takes ``problem.attitude.mat_nb``.

    Returns
    -------
    u : ndarray (3,)
        Earth rate resolved in b [rad/s].
    a : ndarray (3,)
        Specific force resolved in b [m/s^2].
    """
    mat_nb = problem.attitude.mat_nb if mat_nb is None else np.asarray(mat_nb)
    return mat_nb.T @ problem.site.rate_n, mat_nb.T @ (-problem.site.gravity_n)


def attitude(problem, u, a):
    """``C_b^n`` (..., 3, 3) from body-frame Earth rate ``u`` and specific force ``a`` (..., 3).

    Parameters
    ----------
    problem : Problem
        Site: the reference gravity and Earth-rate vectors in n.
    u : array_like (..., 3)
        Earth rate resolved in b [rad/s].
    a : array_like (..., 3)
        Specific force resolved in b [m/s^2].

    Returns
    -------
    ndarray (..., 3, 3)
        Attitude ``C_b^n`` by analytic coarse alignment (:func:`schedopt.sim.coarse.analytic`) [-].
    """
    from .sim.coarse import analytic
    return analytic(a, u, -problem.site.gravity_n, problem.site.rate_n)


def attitude_jacobian(problem, mat_nb=None):
    """``d phi / d [u, a]`` (3, 6) of :func:`attitude` at an attitude (default the problem's).

    ``phi`` is the misalignment of the computed attitude in the package convention
    (``C_n'b = (I - [phi x]) C_nb``); central differences with steps relative to the
    vectors' magnitudes.

    Parameters
    ----------
    problem : Problem
    mat_nb : ndarray (3, 3), optional
        Attitude ``C_b^n`` to linearise about [-]; None takes ``problem.attitude.mat_nb``.

    Returns
    -------
    ndarray (3, 6)
        Columns ``d phi / d u`` [rad/(rad/s)] then ``d phi / d a`` [rad/(m/s^2)].
    """
    mat_nb = problem.attitude.mat_nb if mat_nb is None else np.asarray(mat_nb)
    u0, a0 = body_vectors(problem, mat_nb)
    x0 = np.concatenate([u0, a0])
    scale = np.concatenate([np.full(3, np.linalg.norm(u0)), np.full(3, np.linalg.norm(a0))])
    jac = np.zeros((3, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = _DIFF * scale[i]
        up = small_angle_from_mat(mat_nb, attitude(problem, (x0 + d)[:3], (x0 + d)[3:]))
        dn = small_angle_from_mat(mat_nb, attitude(problem, (x0 - d)[:3], (x0 - d)[3:]))
        jac[:, i] = (up - dn) / (2.0 * d[i])
    return jac


@dataclass
class Stage:
    """The heading-free stage of one schedule: covariance, gains and the handover.

    Parameters
    ----------
    states : tuple of str
        :func:`state_names`.
    h : ndarray (J, 6, m)
        Measurement matrix of every interval (zero where ``measured`` is False)
        [measurement units (rad/s, m/s^2) per stage state unit].
    measured : ndarray (J,) of bool
        The interval lies within one dwell and carries a measurement [-].
    phi, qd : ndarray (J, m, m)
        Transition and process noise of every interval (identity and zero but for the
        Gauss-Markov states) [state units per state unit], [state units^2].
    r : ndarray (J, 6, 6)
        Measurement covariance of every interval [SI^2].
    covariances : ndarray (J + 1, m, m)
        Prior, then the covariance after every interval [SI^2].
    gains : ndarray (J, m, 6)
        Gain of every interval (zero without measurement) [state units per measurement unit].
    heading_sigma : ndarray (J + 1,)
        Heading 1-sigma of the stage's attitude [rad] after every interval.
    handover : int or None
        Index of the interval after which the linear filter takes over (``-1``: before the
        first interval), or None if the heading 1-sigma never falls below the limit.
    jacobian : ndarray (3, 6)
        :func:`attitude_jacobian` at the nominal attitude [rad/(rad/s)], [rad/(m/s^2)].
    """

    states: tuple
    h: np.ndarray
    measured: np.ndarray
    phi: np.ndarray
    qd: np.ndarray
    r: np.ndarray
    covariances: np.ndarray
    gains: np.ndarray
    heading_sigma: np.ndarray
    handover: int | None
    jacobian: np.ndarray

    @property
    def converged(self):
        """True if the heading 1-sigma fell below :data:`HANDOVER_SIGMA`."""
        return self.handover is not None

    @property
    def predictable(self):
        """True if the final heading 1-sigma, with or without a handover, is below
        :data:`PREDICTION_LIMIT`: the stage's covariance then predicts its error."""
        return self.handover is not None or self.heading_sigma[-1] <= PREDICTION_LIMIT

    def attitude_covariance(self, p):
        """Covariance of the stage's attitude misalignment ``phi`` (..., 3, 3) [rad^2].

        Parameters
        ----------
        p : ndarray (..., m, m)
            Covariance of the stage's states [SI^2] (e.g. an element of ``covariances``).

        Returns
        -------
        ndarray (..., 3, 3)
            ``J P_ua J^T`` with ``J`` = ``jacobian`` and ``P_ua`` the ``u``, ``a`` block [rad^2].
        """
        j = self.jacobian
        return j @ p[..., :6, :6] @ j.T

    def linear_prior(self, problem, c):
        """Prior ``P_B`` (n, n) of the linear filter's states ``c.states`` at the handover [SI^2].

        Parameters
        ----------
        problem : Problem
        c : ModelConstants
            The linear filter's model.

        Returns
        -------
        ndarray (n, n)
            The stage's covariance at the handover mapped into ``phi``, drift, bias (and
            accelerometer scale-factor, Gauss-Markov) states; the other states keep the
            problem's prior (:func:`schedopt.errormodel.initial_covariance`), uncorrelated
            [state units^2].

        Raises
        ------
        ValueError
            If the stage has no handover (``handover`` is None).
        """
        if self.handover is None:
            raise ValueError("the heading-free stage never reached the handover")
        pa = self.covariances[self.handover + 1]
        m = len(self.states)
        _, sf, sl = _layout(problem)
        lin = em.state_slices(c)
        # Linear errors are true minus estimated; phi depends on the estimated minus true u, a.
        rows = [(lin["attitude"], None), (lin["drift"], sl["eps"]), (lin["bias"], sl["nab"])]
        if sf and "accel_scale" in lin:
            rows.append((lin["accel_scale"], sl["ka"]))
        if c.markov:
            rows += [(lin["gyro_markov"], sl["bg"]), (lin["accel_markov"], sl["ba"])]
        idx = [i for target, _ in rows for i in range(c.n_states)[target]]
        t = np.zeros((len(idx), m))
        r = 0
        for target, source in rows:
            w = target.stop - target.start
            if source is None:
                t[r:r + 3, 0:6] = -self.jacobian
            else:
                t[r:r + w, source] = np.eye(w)
            r += w
        pb = em.initial_covariance(problem, c)
        sub = t @ pa @ t.T
        pb[np.ix_(idx, idx)] = sub
        rest = [i for i in range(c.n_states) if i not in idx]
        pb[np.ix_(rest, idx)] = 0.0
        pb[np.ix_(idx, rest)] = 0.0
        return 0.5 * (pb + pb.T)


def prior(problem):
    """Prior mean (m,) and covariance (m, m) of the stage's states.

    Nothing is known of the heading: the horizontal part of ``u`` (across the nominal
    vertical) is centred on zero with the variance ``(W cos L)^2 / 2`` per axis of a
    direction uniform on its circle, its vertical part is ``W sin L`` (the latitude is
    known). The vertical in the body frame comes from the problem's pitch and roll (which
    do not depend on the heading) within the problem's level 1-sigma
    (``filter.initial_level_sigma_arcsec``), and the vertical part of ``u`` is uncertain by
    that tilt times the horizontal Earth rate. ``a`` is gravity along that vertical, its
    magnitude known (the component along the vertical uncertain to second order in the tilt). Drifts, biases, scale factors and Gauss-Markov states
    have the problem's priors.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    mean : ndarray (m,)
        Prior mean of the stage's states (:func:`state_names` order) [SI].
    cov : ndarray (m, m)
        Prior covariance [SI^2].
    """
    markov, sf, sl = _layout(problem)
    g, a = problem.imu.gyro, problem.imu.accel
    lat = problem.site.latitude
    w = np.linalg.norm(problem.site.rate_n)
    f = problem.site.gravity
    lev = problem.alignment.initial_level_sigma
    u0, a0 = body_vectors(problem)
    up = a0 / np.linalg.norm(a0)
    across = np.eye(3) - np.outer(up, up)
    m = len(state_names(markov, sf))
    mean = np.zeros(m)
    mean[sl["u"]] = w * np.sin(lat) * up
    mean[sl["a"]] = f * up
    cov = np.zeros((m, m))
    cov[sl["u"], sl["u"]] = 0.5 * (w * np.cos(lat)) ** 2 * across + (w * np.cos(lat) * lev) ** 2 * np.outer(up, up)
    # Gravity's magnitude is known: a tilt of the vertical changes its component along the
    # nominal vertical only to second order.
    cov[sl["a"], sl["a"]] = (f * lev) ** 2 * across + (f * lev * lev) ** 2 * np.outer(up, up)
    if markov:
        eps, nab = g.bias, a.bias
    else:
        eps, nab = np.sqrt(g.bias**2 + g.bias_instability**2), np.sqrt(a.bias**2 + a.bias_instability**2)
    d = [eps, nab]
    if sf:
        d.append(a.scale_factor)
    if markov:
        d += [g.bias_instability, a.bias_instability]
    rest = np.concatenate(d) ** 2
    cov[6:, 6:] = np.diag(rest)
    return mean, cov


def build(problem, schedule, bounds, sample_rate, coarse_samples=0):
    """The heading-free stage of a schedule on a grid of filter intervals.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    bounds : array_like (J + 1,) of int
        Sample indices of the interval ends [samples], counted from the start of the *coarse*
        alignment (the coarse period is static at position 1 and is used too).
    sample_rate : float
        IMU rate [Hz].
    coarse_samples : int
        Samples of the coarse period; intervals ending before it lie at position 1, the
        handover is searched only from its end on.

    Returns
    -------
    Stage
    """
    markov, sf, sl = _layout(problem)
    names = state_names(markov, sf)
    m = len(names)
    bounds = np.asarray(bounds, dtype=int)
    n_j = len(bounds) - 1
    fs = float(sample_rate)
    t0 = (bounds[:-1] - coarse_samples) / fs
    t1 = (bounds[1:] - coarse_samples) / fs
    lengths = t1 - t0
    # An interval is static if one dwell (or the coarse period) holds it whole.
    dwells = [(s, e, k) for kind, k, s, e in schedule.segments() if kind == "dwell" and e > s]
    measured = np.zeros(n_j, dtype=bool)
    position = np.zeros(n_j, dtype=int)
    for j in range(n_j):
        if t1[j] <= 1e-9:
            measured[j], position[j] = True, 0
            continue
        for s, e, k in dwells:
            if t0[j] >= s - 1e-9 and t1[j] <= e + 1e-9:
                measured[j], position[j] = True, k
                break
    mats = mat_bs_from_gimbal(schedule.gimbal_angles)                      # (N, 3, 3) C_s^b
    h = np.zeros((n_j, 6, m))
    h[:, 0:3, 0:3] = np.swapaxes(mats[position], -1, -2)
    h[:, 3:6, 3:6] = h[:, 0:3, 0:3]
    h[:, 0:3, 6:9] = np.eye(3)
    h[:, 3:6, 9:12] = np.eye(3)
    if sf:
        # diag(M^T a0) about the nominal body-frame specific force (pitch and roll only).
        a0 = body_vectors(problem)[1]
        f_s = h[:, 0:3, 0:3] @ a0
        h[:, 3:6, sl["ka"]] = f_s[:, :, None] * np.eye(3)
    if markov:
        h[:, 0:3, sl["bg"]] = np.eye(3)
        h[:, 3:6, sl["ba"]] = np.eye(3)
    h[~measured] = 0.0
    g, a = problem.imu.gyro, problem.imu.accel
    r = np.zeros((n_j, 6, 6))
    # A noise-free sensor would be infinitely informative; a floor far below any real
    # sensor keeps the update defined.
    r[:, 0:3, 0:3] = np.eye(3) * (max(g.noise, 1e-12) ** 2 / lengths)[:, None, None]
    r[:, 3:6, 3:6] = np.eye(3) * (max(a.noise, 1e-12) ** 2 / lengths)[:, None, None]
    phi = np.broadcast_to(np.eye(m), (n_j, m, m)).copy()
    qd = np.zeros((n_j, m, m))
    if markov:
        tau = np.array([g.bias_instability_tau] * 3 + [a.bias_instability_tau] * 3)
        sig = np.concatenate([g.bias_instability, a.bias_instability])
        decay = np.exp(-lengths[:, None] / tau[None, :])
        idx = np.arange(sl["bg"].start, sl["ba"].stop)
        phi[:, idx, idx] = decay
        qd[:, idx, idx] = sig**2 * (1.0 - decay**2)
    p = prior(problem)[1]
    covs = np.empty((n_j + 1, m, m))
    gains = np.zeros((n_j, m, 6))
    covs[0] = p
    for j in range(n_j):
        p = kalman.propagate(p, phi[j], qd[j])
        if measured[j]:
            gains[j] = kalman.gain(p, h[j], r[j])
            p = kalman.update(p, h[j], r[j])
        covs[j + 1] = p
    jac = attitude_jacobian(problem)
    att = jac @ covs[:, :6, :6] @ jac.T
    jh = em.euler_error_jacobian(problem.attitude.mat_nb)[2]
    heading = np.sqrt(np.maximum(np.einsum("i,kij,j->k", jh, att, jh), 0.0))
    handover = None
    # Candidate handovers: the start of the fine alignment (before its first interval) and
    # every interval end after it.
    first = int(np.searchsorted(bounds, coarse_samples))
    for j in range(first, n_j + 1):
        if heading[j] <= HANDOVER_SIGMA:
            handover = j - 1
            break
    return Stage(names, h, measured, phi, qd, r, covs, gains, heading, handover, jac)


def estimate(stage, x, j, y):
    """Advance the stage's estimates over interval ``j`` with its measured means.

    Parameters
    ----------
    stage : Stage
    x : ndarray (m, R)
        Estimates of every run before the interval [SI: stage state units, see
        :func:`state_names`].
    j : int
        Interval index.
    y : ndarray (6, R)
        Mean angular rate [rad/s] and specific force [m/s^2] of every run over the interval
        (ignored where the interval carries no measurement).

    Returns
    -------
    ndarray (m, R)
        Estimates of every run after the interval [SI: stage state units].
    """
    x = stage.phi[j] @ x
    if stage.measured[j]:
        x = x + stage.gains[j] @ (y - stage.h[j] @ x)
    return x


def initial_estimate(problem):
    """Prior mean of the stage's states (m, 1) (:func:`prior`).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    ndarray (m, 1)
        Prior mean as a column, one run [SI].
    """
    return prior(problem)[0][:, None]


def handover_state(problem, x):
    """Attitude and sensor estimates at the handover from the stage's estimates.

    Parameters
    ----------
    problem : Problem
    x : ndarray (m, R)
        Stage estimates of every run [SI: stage state units, see :func:`state_names`].

    Returns
    -------
    dict
        ``mat_nb`` (R, 3, 3): estimated ``C_b^n`` of every run; ``eps``, ``nab`` (3, R):
        constant drift [rad/s] and bias [m/s^2]; ``ka`` (3, R) accelerometer scale factors
        [-] and ``bg``, ``ba`` (3, R) Gauss-Markov estimates where the stage has them.
    """
    _, _, sl = _layout(problem)
    out = {"mat_nb": attitude(problem, x[0:3].T, x[3:6].T)}
    for k, v in sl.items():
        if k not in ("u", "a"):
            out[k] = x[v]
    return out


def rotate_estimate(mat_nb, phi):
    """``C_b^n`` corrected by a misalignment estimate (package convention), batched.

    Parameters
    ----------
    mat_nb : ndarray (..., 3, 3)
        Computed attitude ``C_b^n`` [-].
    phi : array_like (..., 3)
        Estimated misalignment of ``mat_nb`` [rad].

    Returns
    -------
    ndarray (..., 3, 3)
        ``exp([phi x]) mat_nb``: the corrected attitude [-].
    """
    return mat_from_rotvec(np.asarray(phi)) @ mat_nb
