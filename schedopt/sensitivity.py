"""Sensitivity of the predicted heading 1-sigma to the parameters the user does not know.

``d sigma / d p`` for every uncertain key of a problem (its ``[uncertainty]`` section, or keys
given), for a fixed schedule, by automatic differentiation of a CasADi expression that *is*
the analysis core's discrete recursion (:func:`schedopt.covariance.predict`): the core's grid
of measurement intervals and rotation sub-steps (:class:`schedopt.covariance.Grid`), the error
model of :mod:`schedopt.errormodel` and the Earth model of :mod:`schedopt.earth` evaluated on
symbols, the Van Loan discretisation :func:`schedopt.errormodel.discretize` and the Kalman
kernel :func:`schedopt.kalman.propagate` / :func:`schedopt.kalman.update` /
:func:`schedopt.kalman.attitude_variance` in the CasADi namespace, with the uncertain
parameters symbolic. At the nominal values it equals the core to rounding (tested to 1e-9);
every derivative is checked against central differences of the core itself
(:func:`heading_sensitivities` reports the check).

Structure. The core's transition over a measurement interval of length ``L`` is ``[[E(L),
sum_s E(tau_s) Gamma(h_s) B_s], [0, I]]`` with its noise ``Q_y,d(L)`` on the velocity and
attitude (``E = exp(A t)``, ``Gamma = int E``, ``h_s`` and ``tau_s`` a sub-step's length and
its time to the interval end, ``B_s`` the coupling of the sensor states at the sub-step's
IMU orientation); ``A``, ``Q_y`` and ``B_s`` are symbolic in the latitude, the white noises
and the attitude. A model with Gauss-Markov states has no such structure: every sub-step is
discretised in full and composed within its interval, as the core does.

What a parameter changes (each scenario of an ``[uncertainty]`` set is a matched filter, so
the filter assumes the changed value):

* ``imu.gyro.arw_dpsh``, ``imu.accel.vrw_ugpshz``: the white noise ``Q``;
* ``filter.velocity_noise_mps``: the measurement noise ``R``;
* ``imu.*.bias_*``, ``imu.*.bias_instability_*``, ``imu.*.scale_factor_ppm``: the prior ``P0``
  (the instability through the Gauss-Markov states' prior and noise when the filter carries
  them); a scale factor the state model does not carry changes nothing (``in_filter``
  false, derivative 0);
* ``site.latitude_deg``: Earth rate, gravity and radii, hence ``A`` and ``B_s``;
* ``attitude.*``: ``C_b^n``, hence ``B_s`` and the Euler-error Jacobian of the heading.

A key that sets 3 per-axis values (a bias) is differentiated along a common shift of the
three: ``d sigma / d delta`` with every axis at its nominal value plus ``delta``.
"""

import warnings
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from . import covariance, earth, kalman, units
from . import errormodel as em
from ._xp import casadi_namespace, rot, skew
from .keys import BY_PATH
from .problem import with_values
from .schedule import mat_bs_from_gimbal, rate_bs_s_from_gimbal

#: Keys a sensitivity can be taken to (those an ``[uncertainty]`` section may vary).
SENSITIVITY_KEYS = ("imu.gyro.bias_dph", "imu.gyro.arw_dpsh", "imu.gyro.bias_instability_dph",
                    "imu.gyro.scale_factor_ppm", "imu.accel.bias_ug", "imu.accel.vrw_ugpshz",
                    "imu.accel.bias_instability_ug", "imu.accel.scale_factor_ppm", "filter.velocity_noise_mps",
                    "site.latitude_deg", "attitude.pitch_deg", "attitude.roll_deg", "attitude.heading_deg")
#: Relative step of the central differences that check the derivatives [-].
FD_STEP = 1e-4
#: Relative agreement of a derivative with the core's differences [-].
FD_RTOL = 1e-4
#: Taylor order of the discretisation: the core's (:data:`schedopt.covariance.TAYLOR_ORDER`).
TAYLOR_ORDER = covariance.TAYLOR_ORDER


def _field(problem, key):
    obj = problem
    for part in BY_PATH[key].field.split("."):
        obj = getattr(obj, part)
    return obj


def nominal_value(problem, key):
    """Nominal value of a key in its engineering unit: the number, or the three per-axis values
    (ndarray (3,)) of a per-axis key.

    Parameters
    ----------
    problem : Problem
    key : str
        One of :data:`SENSITIVITY_KEYS`.

    Returns
    -------
    float or ndarray (3,)
        The value [engineering unit of the key, :attr:`schedopt.keys.Key.unit`].
    """
    v = _field(problem, key)
    return np.asarray(v, dtype=float) / BY_PATH[key].factor if np.ndim(v) else float(v) / BY_PATH[key].factor


def _shifted(problem, key, delta):
    """The problem with a key shifted by ``delta`` (engineering unit; every axis of a per-axis key)."""
    v = nominal_value(problem, key) + delta
    return with_values(problem, {key: v.tolist() if np.ndim(v) else float(v)}, "sensitivity")


# -- the symbolic core -------------------------------------------------------------------
class _Params:
    """The uncertain parameters as CasADi symbols: SI shifts ``delta`` from the nominal values."""

    def __init__(self, problem, keys, sym):
        self.problem, self.keys = problem, tuple(keys)
        self.theta = sym.sym("theta", len(self.keys))
        self._of = {k: self.theta[i] * BY_PATH[k].factor for i, k in enumerate(self.keys)}

    def shift(self, key):
        """SI shift of ``key`` (0 when the key is not a parameter)."""
        return self._of.get(key, 0.0)

    def constants(self, c):
        """Model constants with the symbolic latitude and white noises."""
        p = self.problem
        arw = c.arw + self.shift("imu.gyro.arw_dpsh")
        vrw = c.vrw + self.shift("imu.accel.vrw_ugpshz")
        out = replace(c, arw=arw, vrw=vrw)
        if "site.latitude_deg" in self._of:
            lat = p.site.latitude + self.shift("site.latitude_deg")
            h = p.site.height
            # earth.py's own formulas on a CasADi symbol (NumPy ufuncs dispatch to CasADi).
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FutureWarning)
                rate = earth.rate_n(lat)
                g = earth.gravity(lat, h)
                rm, rn = earth.principal_radii(lat)
                tan = np.tan(lat)
            out = replace(out, rate_ie_n=[rate[0], rate[1], rate[2]], force_n=[0.0, 0.0, g], r_m=rm + h,
                          r_n=rn + h, tan_lat=tan)
        if c.markov:
            gi = p.imu.gyro.bias_instability + self.shift("imu.gyro.bias_instability_dph")
            ai = p.imu.accel.bias_instability + self.shift("imu.accel.bias_instability_ug")
            out = replace(out, markov_sigma=[gi[0], gi[1], gi[2], ai[0], ai[1], ai[2]])
        return out

    def mat_nb(self):
        """``C_b^n`` with the symbolic attitude (:func:`schedopt.rotation.mat_from_euler`)."""
        a = self.problem.attitude
        xp = casadi_namespace()
        pitch = a.pitch + self.shift("attitude.pitch_deg")
        roll = a.roll + self.shift("attitude.roll_deg")
        heading = a.heading + self.shift("attitude.heading_deg")
        return rot("z", -heading, xp) @ rot("x", pitch, xp) @ rot("y", roll, xp)

    def attitude_symbolic(self):
        return any(k.startswith("attitude.") for k in self._of)

    def initial_covariance(self, c):
        """``P0`` with the symbolic priors (:func:`schedopt.errormodel.initial_covariance`)."""
        p = self.problem
        d = np.diag(em.initial_covariance(p, em.constants(p))).tolist()
        g, a = p.imu.gyro, p.imu.accel
        gb = g.bias + self.shift("imu.gyro.bias_dph")
        ab = a.bias + self.shift("imu.accel.bias_ug")
        gi = g.bias_instability + self.shift("imu.gyro.bias_instability_dph")
        ai = a.bias_instability + self.shift("imu.accel.bias_instability_ug")
        for i in range(3):
            # Constant bias and instability combined, or the constant alone beside Gauss-Markov states.
            d[6 + i] = gb[i] ** 2 + (0.0 if c.markov else gi[i] ** 2)
            d[9 + i] = ab[i] ** 2 + (0.0 if c.markov else ai[i] ** 2)
        if c.extended:
            gs = g.scale_factor + self.shift("imu.gyro.scale_factor_ppm")
            as_ = a.scale_factor + self.shift("imu.accel.scale_factor_ppm")
            for i in range(3):
                d[12 + i] = gs[i] ** 2
                d[15 + i] = as_[i] ** 2
        if c.markov:
            n = c.n_states
            for i in range(3):
                d[n - 6 + i] = gi[i] ** 2
                d[n - 3 + i] = ai[i] ** 2
        return ca.diag(ca.vertcat(*d))

    def measurement_noise(self):
        v = self.problem.alignment.velocity_noise + self.shift("filter.velocity_noise_mps")
        return ca.DM.eye(3) * v ** 2


def _euler_jacobian(mat_nb):
    """``d(pitch, roll, heading) / d phi`` (3, 3) of ``(I - [phi x]) C_b^n`` at ``phi = 0``:
    the formulas of :func:`schedopt.rotation.euler_from_mat` differentiated symbolically (the
    core takes central differences of them, :func:`schedopt.errormodel.euler_error_jacobian`).

    Parameters
    ----------
    mat_nb : (3, 3) NumPy, SX or MX
        Attitude ``C_b^n``.
    """
    xp = casadi_namespace()
    c = ca.SX.sym("c", 3, 3)
    phi = ca.SX.sym("phi", 3)
    m = (ca.SX.eye(3) - skew([phi[0], phi[1], phi[2]], xp)) @ c
    euler = ca.vertcat(ca.asin(m[2, 1]), ca.atan2(-m[2, 0], m[2, 2]), ca.atan2(m[0, 1], m[1, 1]))
    jac = ca.substitute(ca.jacobian(euler, phi), phi, ca.SX.zeros(3))
    return ca.Function("euler_jacobian", [c], [jac])(mat_nb)


def _times(schedule, dt):
    """Interval end times and update flags of :func:`schedopt.covariance.intervals`."""
    total = schedule.total
    n_meas = int(np.floor(total / dt + 1e-9))
    times = dt * np.arange(1, n_meas + 1)
    if total - (times[-1] if n_meas else 0.0) > 1e-9:
        times = np.append(times, total)
    return times, np.abs(times / dt - np.round(times / dt)) < 1e-9


def _squarings(lengths):
    """Squarings of the longest of ``lengths`` [s] (:func:`schedopt.covariance.taylor_squarings`)."""
    return int(covariance.taylor_squarings(np.max(lengths)))


def _van_loan(n, squarings):
    """SX Function ``(F, Q, L) -> (Phi, Qd)``: :func:`schedopt.errormodel.discretize` on symbols."""
    f = ca.SX.sym("f", n, n)
    q = ca.SX.sym("q", n, n)
    h = ca.SX.sym("h")
    phi, qd = em.discretize(f, q, h, casadi_namespace(), order=TAYLOR_ORDER, squarings=squarings)
    return ca.Function("van_loan", [f, q, h], [phi, 0.5 * (qd + qd.T)])


def _step_function(n, structured):
    """SX Function of one interval: propagate (:func:`schedopt.kalman.propagate`), then the
    measurement update of weight ``w`` (1 measured, 0 not; :func:`schedopt.kalman.update`)."""
    xp = casadi_namespace()
    p = ca.SX.sym("p", n, n)
    w = ca.SX.sym("w")
    r = ca.SX.sym("r", 3, 3)
    h = ca.horzcat(ca.DM.eye(3), ca.DM(3, n - 3))
    if structured:
        ny = em.IDX_PHI.stop
        e = ca.SX.sym("e", ny, ny)
        yb = ca.SX.sym("yb", ny, n - ny)
        qy = ca.SX.sym("qy", ny, ny)
        phi = ca.blockcat([[e, yb], [ca.SX(n - ny, ny), ca.SX.eye(n - ny)]])
        qd = ca.blockcat([[qy, ca.SX(ny, n - ny)], [ca.SX(n - ny, ny), ca.SX(n - ny, n - ny)]])
        args = [p, e, yb, qy, w, r]
    else:
        phi = ca.SX.sym("phi", n, n)
        qd = ca.SX.sym("qd", n, n)
        args = [p, phi, qd, w, r]
    out = kalman.update(kalman.propagate(p, phi, qd, xp), h, r, w, xp)
    return ca.Function("interval", args, [out])


def heading_variance_function(problem, schedule, keys):
    """The analysis core's final heading variance of a schedule as a CasADi Function of the keys.

    Parameters
    ----------
    problem : Problem
        The nominal problem.
    schedule : Schedule
    keys : sequence of str
        Keys of :data:`SENSITIVITY_KEYS`; the Function's input is their shifts from the
        nominal values, in the keys' engineering units (per-axis keys: a common shift).

    Returns
    -------
    casadi.Function
        ``theta (len(keys),) -> heading variance [rad^2]`` (MX graph).
    """
    for k in keys:
        if k not in SENSITIVITY_KEYS:
            raise KeyError(f"{k!r} is not one of {SENSITIVITY_KEYS}")
    c0 = em.constants(problem)
    n = c0.n_states
    par = _Params(problem, keys, ca.MX)
    dt = 1.0 / problem.alignment.measurement_rate
    times, update = _times(schedule, dt)
    grid = covariance.Grid(c0, schedule, times)
    k_count = len(times)
    xp = casadi_namespace()
    # The parameters' own SX copy for the per-sub-step Functions (mapped over the grid).
    ps = _Params(problem, keys, ca.SX)
    cs = ps.constants(c0)
    mat_nb_s = ps.mat_nb() if ps.attitude_symbolic() else ca.DM(np.asarray(problem.attitude.mat_nb))
    structured = not c0.markov
    lengths = np.diff(np.concatenate([[0.0], times]))
    sub_end = grid.sub_start + grid.sub_length
    tau = times[grid.sub_interval] - sub_end
    mats = mat_bs_from_gimbal(grid.gimbal)
    rates = rate_bs_s_from_gimbal(grid.gimbal, grid.gimbal_rate)
    c_bs = ca.SX.sym("c_bs", 3, 3)
    w_bs = ca.SX.sym("w_bs", 3)
    w_in = [w_bs[0], w_bs[1], w_bs[2]]
    if structured:
        # The turn rate acts only through scale factor and misalignment (the core's convention).
        f_s = em.system_matrix(cs, mat_nb_s @ c_bs, w_in if c0.extended else (0.0, 0.0, 0.0), xp)
        ny = em.IDX_PHI.stop
        coupling = ca.Function("coupling", [ps.theta, c_bs, w_bs], [f_s[:ny, ny:]])
        f0 = em.system_matrix(cs, ca.DM.eye(3), (0.0, 0.0, 0.0), xp)
        q0 = em.noise_matrix(cs, ca.DM.eye(3), xp)
        blocks = ca.Function("blocks", [ps.theta], [f0[:ny, :ny], q0[:ny, :ny]])
        a_y, q_y = blocks(par.theta)
        uniq, inv = np.unique(np.concatenate([lengths, grid.sub_length, tau]), return_inverse=True)
        i_len, i_h, i_tau = np.split(inv, [k_count, k_count + len(tau)])
        aug_f = ca.blockcat([[a_y, ca.MX.eye(ny)], [ca.MX(ny, ny), ca.MX(ny, ny)]])
        aug_q = ca.blockcat([[q_y, ca.MX(ny, ny)], [ca.MX(ny, ny), ca.MX(ny, ny)]])
        vl = _van_loan(2 * ny, _squarings(uniq)).map(len(uniq))
        # exp([[A, I], [0, 0]] t) = [[E(t), Gamma(t)], [0, I]]; its noise is Q_y,d(t).
        phi_u, qd_u = vl(aug_f, aug_q, ca.DM(uniq).T)

        def block(mat, cols, idx):
            # Columns of the mapped (ny, 2 ny U) output: block ``cols`` of entry ``idx[k]``, side by side.
            return mat[0:ny, [int(i) * 2 * ny + j for i in idx for j in range(cols.start, cols.stop)]]

        top, right = slice(0, ny), slice(ny, 2 * ny)
        e_len = block(phi_u, top, i_len)
        qy_len = block(qd_u, top, i_len)
        e_tau = block(phi_u, top, i_tau)
        g_h = block(phi_u, right, i_h)
        s_count = len(tau)
        b_all = coupling.map(s_count)(ca.repmat(par.theta, 1, s_count), ca.DM(np.hstack(list(mats))),
                                      ca.DM(rates.T))
        e_sym, g_sym, b_sym = ca.SX.sym("e", ny, ny), ca.SX.sym("g", ny, ny), ca.SX.sym("b", ny, n - ny)
        mul = ca.Function("product", [e_sym, g_sym, b_sym], [e_sym @ g_sym @ b_sym])
        contrib = mul.map(s_count)(e_tau, g_h, b_all)
        # Sum the sub-steps of every interval: (ny (n - ny), S) times the (S, K) owner matrix.
        owner = ca.DM(ca.Sparsity.triplet(s_count, k_count, list(range(s_count)), grid.sub_interval.tolist()),
                      1.0)
        flat = ca.reshape(contrib, ny * (n - ny), s_count) @ owner
        yb = ca.reshape(flat, ny, (n - ny) * k_count)
        step = _step_function(n, True)
        inputs = [e_len, yb, qy_len]
    else:
        f_s = em.system_matrix(cs, mat_nb_s @ c_bs, w_in, xp)
        sysfn = ca.Function("system", [ps.theta, c_bs, w_bs], [f_s])
        q0 = em.noise_matrix(cs, ca.DM.eye(3), xp)
        q_c = ca.Function("noise", [ps.theta], [q0])(par.theta)
        s_count = len(tau)
        f_all = sysfn.map(s_count)(ca.repmat(par.theta, 1, s_count), ca.DM(np.hstack(list(mats))), ca.DM(rates.T))
        vl = _van_loan(n, _squarings(grid.sub_length)).map(s_count)
        phi_s, q_s = vl(f_all, ca.repmat(q_c, 1, s_count), ca.DM(grid.sub_length).T)
        phis, qds = [], []
        for k in range(k_count):
            acc = ca.MX.eye(n)
            noise = ca.MX(n, n)
            for j in np.flatnonzero(grid.sub_interval == k):
                pj = phi_s[:, int(j) * n:(int(j) + 1) * n]
                acc = pj @ acc
                noise = pj @ noise @ pj.T + q_s[:, int(j) * n:(int(j) + 1) * n]
            phis.append(acc)
            qds.append(0.5 * (noise + noise.T))
        step = _step_function(n, False)
        inputs = [ca.horzcat(*phis), ca.horzcat(*qds)]
    r = par.measurement_noise()
    run = step.mapaccum("riccati", k_count)
    covs = run(par.initial_covariance(par.constants(c0)), *inputs, ca.DM(update.astype(float)).T,
               ca.repmat(r, 1, k_count))
    p_final = covs[:, (k_count - 1) * n:]
    jac = _euler_jacobian(par.mat_nb()) if par.attitude_symbolic() else \
        ca.DM(em.euler_error_jacobian(problem.attitude.mat_nb))
    var = kalman.attitude_variance(p_final, jac, xp)[2]
    return ca.Function("heading_variance", [par.theta], [var])


# -- the sensitivities -------------------------------------------------------------------
@dataclass
class Sensitivity:
    """The heading 1-sigma's sensitivity to one key.

    Parameters
    ----------
    key : str
        Problem key, one of :data:`SENSITIVITY_KEYS`.
    unit : str
        The key's engineering unit.
    label : str
        The key's label for figures and tables (:attr:`schedopt.keys.Key.label`).
    nominal : float
        Nominal value [unit] (the mean of the axes of a per-axis key).
    derivative : float
        ``d sigma / d p`` from CasADi [arcsec / unit].
    fd_derivative : float or None
        Central difference of the analysis core [arcsec / unit].
    fd_uncertainty : float or None
        Estimated error of the finite difference itself (two orders compared) [arcsec / unit].
    fd_relative_error : float or None
        ``|derivative - fd| / max(|fd|, |derivative|)`` [-] (0 / 0 for a parameter the
        filter does not carry: 0).
    low, high : float or None
        The range of the key in the uncertainty set [unit].
    sigma_low, sigma_high : float or None
        Core heading 1-sigma with this key alone at ``low`` / ``high`` [arcsec].
    linear_swing : float or None
        ``derivative * (high - low)`` [arcsec].
    in_filter : bool
        False when the filter model does not carry the parameter (a scale factor of the
        basic model): the heading sigma does not depend on it.
    fd_agrees : bool or None
        ``|derivative - fd| <= max(FD_RTOL |fd|, 3 fd_uncertainty)``: the derivative agrees
        with the core's differences to their own accuracy.
    """

    key: str
    unit: str
    label: str
    nominal: float
    derivative: float
    fd_derivative: float | None = None
    fd_uncertainty: float | None = None
    fd_relative_error: float | None = None
    low: float | None = None
    high: float | None = None
    sigma_low: float | None = None
    sigma_high: float | None = None
    linear_swing: float | None = None
    in_filter: bool = True
    fd_agrees: bool | None = None

    @property
    def swing(self):
        """``sigma_high - sigma_low`` [arcsec] (the tornado bar), or the linear swing."""
        if self.sigma_low is not None and self.sigma_high is not None:
            return self.sigma_high - self.sigma_low
        return self.linear_swing

    def to_dict(self):
        """JSON-ready dictionary of the fields and ``swing_arcsec``.

        Returns
        -------
        dict
            Every field by name, ``derivative_unit`` (``"arcsec/<unit>"``) and
            ``swing_arcsec`` (:attr:`swing`).
        """
        out = {k: getattr(self, k) for k in ("key", "unit", "label", "nominal", "derivative", "fd_derivative",
                                              "fd_uncertainty", "fd_relative_error", "low", "high", "sigma_low", "sigma_high",
                                              "linear_swing", "in_filter", "fd_agrees")}
        out["derivative_unit"] = f"arcsec/{self.unit}" if self.unit else "arcsec"
        out["swing_arcsec"] = self.swing
        return out


@dataclass
class SensitivityResult:
    """Sensitivities of one schedule's predicted heading 1-sigma.

    Parameters
    ----------
    sigma_arcsec : float
        The core's nominal heading 1-sigma [arcsec].
    casadi_sigma_arcsec : float
        The CasADi expression's [arcsec] (the same to rounding).
    items : list of Sensitivity
        Largest swing first.
    """

    sigma_arcsec: float
    casadi_sigma_arcsec: float
    items: list = field(default_factory=list)

    def to_dict(self):
        """JSON-ready: ``sigma_arcsec``, ``casadi_sigma_arcsec``, ``items``.

        Returns
        -------
        dict
            ``items`` as a list of :meth:`Sensitivity.to_dict`.
        """
        return {"sigma_arcsec": self.sigma_arcsec, "casadi_sigma_arcsec": self.casadi_sigma_arcsec,
                "items": [s.to_dict() for s in self.items]}


def _in_filter(problem, key):
    if key.endswith("scale_factor_ppm"):
        return problem.alignment.states in ("scale_factor", "misalignment")
    return True


def _ranges(problem):
    u = problem.uncertainty
    out = {}
    if u is None:
        return out
    for k, lo, hi in u.ranges:
        out[k] = (lo, hi)
    for k, vals in u.lists:
        out[k] = (min(vals), max(vals))
    for _, items in u.scenarios:
        for k, v in items:
            lo, hi = out.get(k, (v, v))
            out[k] = (min(lo, v), max(hi, v))
    return out


def _core_sigma(problem, schedule):
    return float(covariance.predict(problem, schedule).attitude_sigma[-1, 2])


def _fd(problem, schedule, key, h):
    """Finite-difference derivative of the core [rad / unit] and an estimate of its error.

    Central differences with steps ``h`` and ``2 h`` combined by Richardson extrapolation
    (one-sided second-order differences at the key's physical lower bound); the error
    estimate is the difference between the two orders.
    """
    k = BY_PATH[key]
    lo = k.lo if k.lo is not None else -np.inf

    def f(delta):
        return _core_sigma(_shifted(problem, key, delta) if delta else problem, schedule)

    if np.min(nominal_value(problem, key)) - 2 * h <= lo:
        f0, f1, f2 = f(0.0), f(h), f(2 * h)
        first = (f1 - f0) / h
        second = (-3 * f0 + 4 * f1 - f2) / (2 * h)
        return second, abs(second - first)
    up, dn, up2, dn2 = f(h), f(-h), f(2 * h), f(-2 * h)
    d1 = (up - dn) / (2 * h)
    d2 = (up2 - dn2) / (4 * h)
    rich = (4 * d1 - d2) / 3
    return rich, abs(rich - d1)


#: Steps of the differences of the attitude keys [deg], the one with the smallest error
#: estimate kept: the core's Euler-error Jacobian is itself a central difference (1e-10
#: relative), so a weak response to the attitude needs large steps to rise above it, a
#: strong one (a tilted base) small steps for its curvature.
ATTITUDE_STEPS_DEG = (0.02, 0.2, 2.0)


def heading_sensitivities(problem, schedule, keys=None, check=True, swings=True):
    """``d sigma / d p`` of a schedule's predicted heading 1-sigma for every uncertain key.

    Parameters
    ----------
    problem : Problem
        The nominal problem (its ``[uncertainty]`` gives the keys and their ranges).
    schedule : Schedule
    keys : sequence of str, optional
        Keys of :data:`SENSITIVITY_KEYS` (default: those of the uncertainty set).
    check : bool
        Also take central differences of the analysis core (``fd_derivative``).
    swings : bool
        Also evaluate the core with each key alone at the ends of its range (the tornado).

    Returns
    -------
    SensitivityResult
    """
    ranges = _ranges(problem)
    keys = list(keys) if keys is not None else [k for k in ranges if k in SENSITIVITY_KEYS]
    if not keys:
        raise ValueError("no uncertain key to take a sensitivity to (give keys or an [uncertainty] section)")
    base = problem.replace(uncertainty=None)
    fn = heading_variance_function(base, schedule, keys)
    theta = ca.MX.sym("t", len(keys))
    var = fn(theta)
    grad = ca.Function("grad", [theta], [ca.sqrt(var), ca.gradient(ca.sqrt(var), theta)])
    sig, d = grad(np.zeros(len(keys)))
    sig = float(sig)
    d = np.array(d).ravel()
    core = _core_sigma(base, schedule)
    items = []
    for i, key in enumerate(keys):
        k = BY_PATH[key]
        nom = nominal_value(base, key)
        item = Sensitivity(key=key, unit=k.unit, label=k.label, nominal=float(np.mean(nom)),
                           derivative=float(d[i] / units.ARCSEC), in_filter=_in_filter(base, key))
        if check:
            scale = float(np.max(np.abs(nom)))
            if scale == 0.0:
                scale = ranges[key][1] - ranges[key][0] if key in ranges and ranges[key][1] > ranges[key][0] else 1.0
            steps = ATTITUDE_STEPS_DEG if key.startswith("attitude.") else (FD_STEP * scale,)
            fd, err = min((_fd(base, schedule, key, h) for h in steps), key=lambda v: v[1])
            item.fd_derivative = float(fd / units.ARCSEC)
            item.fd_uncertainty = float(err / units.ARCSEC)
            gap = abs(item.derivative - item.fd_derivative)
            item.fd_relative_error = float(gap / max(abs(item.fd_derivative), abs(item.derivative), 1e-300))
            item.fd_agrees = bool(gap <= max(FD_RTOL * abs(item.fd_derivative), 3.0 * item.fd_uncertainty))
        if key in ranges:
            lo, hi = ranges[key]
            item.low, item.high = float(lo), float(hi)
            item.linear_swing = item.derivative * (hi - lo)
            if swings:
                item.sigma_low = _core_sigma(with_values(base, {key: lo}, "sensitivity"), schedule) / units.ARCSEC
                item.sigma_high = _core_sigma(with_values(base, {key: hi}, "sensitivity"), schedule) / units.ARCSEC
        items.append(item)
    items.sort(key=lambda s: -abs(s.swing if s.swing is not None else s.derivative))
    return SensitivityResult(core / units.ARCSEC, sig / units.ARCSEC, items)
