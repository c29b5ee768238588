"""Error-state model of static-base alignment with the IMU turning through a schedule.

One model, written once over the array namespace of :mod:`schedopt._xp`, serves the
observability analysis, the covariance prediction, the CasADi designer and the
Kalman filter of the simulator.

States (package convention)::

    basic:         dV_E dV_N dV_U | phi_E phi_N phi_U | eps_x eps_y eps_z | nab_x nab_y nab_z
    scale_factor:  basic + kg_x kg_y kg_z | ka_x ka_y ka_z
    misalignment:  scale_factor + mg_xy mg_xz mg_yx mg_yz mg_zx mg_zy
                                + ma_xy ma_xz ma_yx ma_yz ma_zx ma_zy

with drifts, biases, scale factors and misalignments in the IMU frame ``s``. The
misalignment element ``m_ij`` (``i != j``) couples the rate or force along axis ``j``
into the output of axis ``i`` (the off-diagonal of :attr:`schedopt.spec.Sensor.misalignment_matrix`,
``dM_g``, ``dM_a``). On the static base
(velocity zero, navigation rate ``w_in^n = w_ie^n``):

* ``phi' = -[w_ie x] phi + dw_in - C_s^n (eps + diag(w_is^s) kg + dM_g w_is^s) - C_s^n w_g``
  with ``dw_in = [-dV_N / (R_M + h), dV_E / (R_N + h), dV_E tan L / (R_N + h)]``;
* ``dV'  = [f^n x] phi - [2 w_ie x] dV + C_s^n (nab + diag(f^s) ka + dM_a f^s) + C_s^n w_a``;
* biases, scale factors and misalignments are random constants;
* with ``filter.markov_states`` the model appends first-order Gauss-Markov biases
  ``b_g`` (gyro) and ``b_a`` (accelerometer), ``b' = -b / tau + w_b`` with
  ``E[w_b w_b^T] = 2 sigma^2 / tau`` (stationary 1-sigma ``sigma``), which add to the
  constant drift and bias: ``phi'`` gains ``-C_s^n b_g`` and ``dV'`` gains ``C_s^n b_a``.

``w_g`` and ``w_a`` are white with root PSD ARW [rad/sqrt(s)] and VRW [m/s/sqrt(s)].
The measurement is the velocity, ``z = H x + v``, ``H = [I3 0 ...]``.
"""

from dataclasses import dataclass

import numpy as np

from . import earth, units
from ._xp import NP, skew

BASIC_STATES = ("dV_E", "dV_N", "dV_U", "phi_E", "phi_N", "phi_U",
                "eps_x", "eps_y", "eps_z", "nabla_x", "nabla_y", "nabla_z")
SCALE_FACTOR_STATES = ("kg_x", "kg_y", "kg_z", "ka_x", "ka_y", "ka_z")
#: Gauss-Markov bias states appended with ``filter.markov_states`` (gyro, then accelerometer).
MARKOV_STATES = ("bg_x", "bg_y", "bg_z", "ba_x", "ba_y", "ba_z")
#: Off-diagonal misalignment elements ``(i, j)``, in the order of
#: :attr:`schedopt.spec.Sensor.misalignment`.
MISALIGNMENT_PAIRS = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
_AXES = "xyz"
MISALIGNMENT_STATES = tuple(f"{k}_{_AXES[i]}{_AXES[j]}" for k in ("mg", "ma") for i, j in MISALIGNMENT_PAIRS)
#: State names of every model of :data:`schedopt.spec.STATE_MODELS`.
MODEL_STATES = {"basic": BASIC_STATES,
                "scale_factor": BASIC_STATES + SCALE_FACTOR_STATES,
                "misalignment": BASIC_STATES + SCALE_FACTOR_STATES + MISALIGNMENT_STATES}
IDX_VEL = slice(0, 3)
IDX_PHI = slice(3, 6)
IDX_EPS = slice(6, 9)
IDX_NABLA = slice(9, 12)
IDX_KG = slice(12, 15)
IDX_KA = slice(15, 18)
IDX_MG = slice(18, 24)
IDX_MA = slice(24, 30)


@dataclass(frozen=True)
class ModelConstants:
    """Site constants of the error model (SI).

    Parameters
    ----------
    rate_ie_n : ndarray (3,)
        Earth rate in n [rad/s].
    force_n : ndarray (3,)
        Specific force in n on the static base, ``[0, 0, g]`` [m/s^2].
    r_m, r_n : float
        Meridian and prime-vertical radii plus height [m].
    tan_lat : float
        tan(latitude) [-].
    arw, vrw : float
        Gyro and accelerometer white-noise root PSD [rad/sqrt(s)], [m/s/sqrt(s)].
    states : tuple of str
        State names.
    model : str
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"``.
    markov_tau : ndarray (6,) or None
        Correlation times of the Gauss-Markov bias states (gyro x, y, z, accel x, y, z) [s];
        None without them.
    markov_sigma : ndarray (6,) or None
        Their stationary 1-sigma [rad/s], [m/s^2].
    """

    rate_ie_n: np.ndarray
    force_n: np.ndarray
    r_m: float
    r_n: float
    tan_lat: float
    arw: float
    vrw: float
    states: tuple
    model: str = "basic"
    markov_tau: np.ndarray | None = None
    markov_sigma: np.ndarray | None = None

    @property
    def n_states(self):
        """Number of states ``n`` of the model [-]."""
        return len(self.states)

    @property
    def extended(self):
        """True if the model carries scale-factor states (and possibly more)."""
        return self.model in ("scale_factor", "misalignment")

    @property
    def misalignment(self):
        """True if the model carries the 12 misalignment states."""
        return self.model == "misalignment"

    @property
    def markov(self):
        """True if the model carries the 6 Gauss-Markov bias states (the last 6)."""
        return self.markov_tau is not None


def state_slices(c):
    """Where each group of states sits in the model's state vector.

    Parameters
    ----------
    c : ModelConstants

    Returns
    -------
    dict
        ``{"velocity", "attitude", "drift", "bias"}`` always, ``"gyro_scale"``,
        ``"accel_scale"`` with scale factors, ``"gyro_misalignment"``,
        ``"accel_misalignment"`` with misalignments, ``"gyro_markov"``, ``"accel_markov"``
        with Gauss-Markov states: slices into the state vector.
    """
    out = {"velocity": IDX_VEL, "attitude": IDX_PHI, "drift": IDX_EPS, "bias": IDX_NABLA}
    if c.extended:
        out.update(gyro_scale=IDX_KG, accel_scale=IDX_KA)
    if c.misalignment:
        out.update(gyro_misalignment=IDX_MG, accel_misalignment=IDX_MA)
    if c.markov:
        n = c.n_states
        out.update(gyro_markov=slice(n - 6, n - 3), accel_markov=slice(n - 3, n))
    return out


def constants(problem, states=None, markov=None):
    """:class:`ModelConstants` of a problem.

    Parameters
    ----------
    problem : Problem
    states : str, optional
        One of :data:`MODEL_STATES` (default the problem's ``alignment.states``).
    markov : bool, optional
        Append the Gauss-Markov bias states (default the problem's
        ``alignment.markov_states``).

    Returns
    -------
    ModelConstants
        Earth rate, specific force and radii at the problem's site, the sensor white-noise
        root PSD, the state names and, with ``markov``, the Gauss-Markov correlation times
        and stationary sigmas.

    Raises
    ------
    SpecError
        If ``states`` is not a model of :data:`MODEL_STATES`.
    """
    kind = states or problem.alignment.states
    if kind not in MODEL_STATES:
        from .spec import SpecError
        raise SpecError("filter.states", f"{kind!r} is not one of {list(MODEL_STATES)}")
    markov = problem.alignment.markov_states if markov is None else bool(markov)
    lat, h = problem.site.latitude, problem.site.height
    rm, rn = earth.principal_radii(lat)
    names = MODEL_STATES[kind]
    g, a = problem.imu.gyro, problem.imu.accel
    tau = sigma = None
    if markov:
        names = names + MARKOV_STATES
        tau = np.array([g.bias_instability_tau] * 3 + [a.bias_instability_tau] * 3)
        sigma = np.concatenate([g.bias_instability, a.bias_instability])
    return ModelConstants(rate_ie_n=earth.rate_n(lat), force_n=-earth.gravity_n(lat, h),
                          r_m=float(rm + h), r_n=float(rn + h), tan_lat=float(np.tan(lat)),
                          arw=g.noise, vrw=a.noise, states=names, model=kind, markov_tau=tau, markov_sigma=sigma)


def system_matrix(c, mat_ns, rate_bs_s=(0.0, 0.0, 0.0), xp=NP):
    """Continuous system matrix ``F`` (n, n) for IMU orientation ``C_s^n``.

    Parameters
    ----------
    c : ModelConstants
    mat_ns : (..., 3, 3) array or CasADi matrix
        ``C_s^n`` [-]; NumPy input may carry batch dimensions.
    rate_bs_s : 3-sequence
        Rotation rate of s relative to b, in s [rad/s] (enters the gyro scale
        factor and misalignment); entries may be arrays matching the batch.
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    ndarray (..., n, n) or CasADi matrix (n, n)
        ``F`` [SI: state units per s per state unit, see :data:`BASIC_STATES`], in the state
        order of ``c.states``.
    """
    z3 = xp.zeros(3, 3)
    w = c.rate_ie_n
    f = c.force_n
    f_vv = -2.0 * skew(w, xp)
    f_vp = skew(f, xp)
    f_pv = xp.matrix([[0, -1.0 / c.r_m, 0], [1.0 / c.r_n, 0, 0], [c.tan_lat / c.r_n, 0, 0]])
    f_pp = -skew(w, xp)
    rows = [[f_vv, f_vp, z3, mat_ns], [f_pv, f_pp, -mat_ns, z3], [z3, z3, z3, z3], [z3, z3, z3, z3]]
    if not c.extended:
        return _with_markov(c, rows, [3, 3, 3, 3], mat_ns, xp)
    mat_sn = xp.transpose(mat_ns)
    w_s = mat_sn @ xp.matrix([[w[0]], [w[1]], [w[2]]])
    f_s = mat_sn @ xp.matrix([[f[0]], [f[1]], [f[2]]])
    w_is = [xp.entry(w_s, i, 0) + rate_bs_s[i] for i in range(3)]
    d_w = xp.diag(w_is)
    d_f = xp.diag([xp.entry(f_s, i, 0) for i in range(3)])
    rows[0] += [z3, mat_ns @ d_f]
    rows[1] += [-(mat_ns @ d_w), z3]
    rows[2] += [z3, z3]
    rows[3] += [z3, z3]
    rows += [[z3] * 6, [z3] * 6]
    if not c.misalignment:
        return _with_markov(c, rows, [3] * 6, mat_ns, xp)
    # Column of m_ij: C_s^n e_i times the j-th input component, i.e. C_s^n S with S (3, 6)
    # holding the input component at row i.
    f_is = [xp.entry(f_s, i, 0) for i in range(3)]

    def spread(v):
        return xp.matrix([[v[j] if r == i else 0.0 for i, j in MISALIGNMENT_PAIRS] for r in range(3)])

    z6 = xp.zeros(3, 6)
    rows[0] += [z6, mat_ns @ spread(f_is)]
    rows[1] += [-(mat_ns @ spread(w_is)), z6]
    for r in rows[2:]:
        r += [z6, z6]
    z63 = xp.zeros(6, 3)
    rows += [[z63] * 6 + [xp.zeros(6, 6)] * 2] * 2
    return _with_markov(c, rows, [3] * 6 + [6, 6], mat_ns, xp)


def _with_markov(c, rows, heights, mat_ns, xp):
    """Append the Gauss-Markov bias columns and rows (when the model has them) and assemble."""
    if not c.markov:
        return xp.block(rows)
    z3 = xp.zeros(3, 3)
    # Velocity rows gain C_s^n b_a, attitude rows -C_s^n b_g; the other rows nothing.
    rows[0] += [z3, mat_ns]
    rows[1] += [-mat_ns, z3]
    for r, h in zip(rows[2:], heights[2:]):
        r += [xp.zeros(h, 3), xp.zeros(h, 3)]
    zl = [xp.zeros(3, h) for h in heights]
    inv = [-1.0 / t for t in c.markov_tau]
    rows.append(zl + [xp.diag(inv[:3]), z3])
    rows.append(zl + [z3, xp.diag(inv[3:])])
    return xp.block(rows)


def noise_matrix(c, mat_ns, xp=NP):
    """Continuous process-noise intensity ``G Q G^T`` (n, n) [SI^2/s].

    Parameters
    ----------
    c : ModelConstants
    mat_ns : (..., 3, 3) array or CasADi matrix
        IMU orientation ``C_s^n`` [-].
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    ndarray (..., n, n) or CasADi matrix (n, n)
        ``VRW^2 C_s^n C_n^s`` on the velocity block [m^2/s^3], ``ARW^2 C_s^n C_n^s`` on the
        attitude block [rad^2/s], ``2 sigma^2 / tau`` on the diagonal of the Gauss-Markov
        states when the model has them, zero elsewhere.
    """
    n = c.n_states
    z3 = xp.zeros(3, 3)
    qa = c.vrw**2 * (mat_ns @ xp.transpose(mat_ns))
    qg = c.arw**2 * (mat_ns @ xp.transpose(mat_ns))
    top = xp.block([[qa, z3], [z3, qg]])
    if not c.markov:
        return xp.block([[top, xp.zeros(6, n - 6)], [xp.zeros(n - 6, 6), xp.zeros(n - 6, n - 6)]])
    m = n - 12
    qb = xp.diag([2.0 * s * s / t for s, t in zip(c.markov_sigma, c.markov_tau)])
    return xp.block([[top, xp.zeros(6, n - 6)], [xp.zeros(m, 6), xp.zeros(m, n - 6)],
                     [xp.zeros(6, 6), xp.zeros(6, m), qb]])


def measurement_matrix(c):
    """``H = [I3 0 ...]``, shape (3, n).

    Parameters
    ----------
    c : ModelConstants

    Returns
    -------
    ndarray (3, n)
        Measurement matrix of the velocity measurement [-].
    """
    h = np.zeros((3, c.n_states))
    h[:, :3] = np.eye(3)
    return h


def initial_covariance(problem, c=None):
    """Initial filter covariance ``P0`` (n, n) after coarse alignment (SI^2).

    Diagonal: the coarse-alignment velocity and attitude sigmas, the bias sigmas
    (constant and instability combined, or the constant part alone when the
    Gauss-Markov states carry the instability), then the problem's scale-factor and
    misalignment 1-sigma, then the stationary Gauss-Markov 1-sigma. A sensor error the problem declares zero has zero prior
    variance: the state is known exactly, the filter carries it with zero variance
    (it is never corrected, and the Riccati recursion keeps its row and column zero)
    and the observability analysis leaves it out (:func:`estimated`).

    Parameters
    ----------
    problem : Problem
    c : ModelConstants, optional
        Model constants; None builds them from the problem (:func:`constants`).

    Returns
    -------
    ndarray (n, n)
        Diagonal prior covariance [SI^2], in the state order of ``c.states``.
    """
    c = c or constants(problem)
    al = problem.alignment
    g, a = problem.imu.gyro, problem.imu.accel
    if c.markov:
        # The instability has states of its own (stationary prior); the constant states keep the rest.
        eps, nab = g.bias, a.bias
    else:
        eps, nab = np.sqrt(g.bias**2 + g.bias_instability**2), np.sqrt(a.bias**2 + a.bias_instability**2)
    d = np.concatenate([np.full(3, al.initial_velocity_sigma),
                        [al.initial_level_sigma, al.initial_level_sigma, al.initial_heading_sigma], eps, nab])
    if c.extended:
        d = np.concatenate([d, g.scale_factor, a.scale_factor])
    if c.misalignment:
        d = np.concatenate([d, g.misalignment, a.misalignment])
    if c.markov:
        d = np.concatenate([d, c.markov_sigma])
    return np.diag(d**2)


def estimated(p0):
    """Mask (n,) of the states the filter estimates: those with a positive prior variance.

    Parameters
    ----------
    p0 : ndarray (n, n)
        Prior covariance [state units^2].

    Returns
    -------
    ndarray (n,) of bool
        True where the diagonal of ``p0`` is positive [-].
    """
    return np.diag(np.asarray(p0)) > 0.0


def measurement_noise(problem):
    """Discrete measurement covariance ``R`` (3, 3) [m^2/s^2] at the measurement rate.

    Parameters
    ----------
    problem : Problem
        Its ``alignment.velocity_noise`` [m/s] is the 1-sigma of each velocity component.

    Returns
    -------
    ndarray (3, 3)
        ``velocity_noise^2 I3`` [m^2/s^2].
    """
    return np.eye(3) * problem.alignment.velocity_noise**2


def discretize(f, q, dt, xp=NP, order=10, squarings=4):
    """Van Loan discretisation by a scaled Taylor series, in any namespace.

    The exponential of the Van Loan matrix ``[[-F, Q], [0, F^T]] h`` is block upper
    triangular, and only two of its blocks are needed: ``exp(F h)`` and the integral
    ``X(h) = int_0^h exp(-F s) Q exp(F^T s) ds``, with ``Qd(h) = exp(F h) X(h)``. The
    series of both is summed block by block, the powers of ``-F h`` serving both
    (three ``n x n`` products per term, where the ``2n x 2n`` matrix costs eight);
    the squarings double the step with the identities ``Phi(2h) = Phi(h)^2`` and
    ``Qd(2h) = Phi(h) Qd(h) Phi(h)^T + Qd(h)`` (three products each). The result is
    that of the full Van Loan exponential to rounding.

    Parameters
    ----------
    f : (n, n)
        Continuous system matrix [state units per s per state unit].
    q : (n, n)
        Continuous noise intensity ``G Q G^T`` [state units^2/s].
    dt : float, array or symbol
        Step [s]; NumPy arrays broadcast against batched ``f`` and ``q`` (shape
        ``(..., 1, 1)`` for one step per matrix).
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.
    order, squarings : int
        Taylor order and number of squarings of ``exp(A dt / 2^s)``. The defaults
        reach machine precision for alignment models with ``dt`` up to a few tens of
        seconds (the model's fastest mode is the Schuler rate, 1.2e-3 rad/s).

    Returns
    -------
    phi : (n, n)
        Transition matrix ``exp(F dt)`` [state units per state unit].
    qd : (n, n)
        Discrete noise covariance ``int_0^dt exp(F s) Q exp(F s)^T ds`` [state units^2].
    """
    n = f.shape[-1]
    h = dt / 2.0**squarings
    fh, qh = f * h, q * h
    fh_t = xp.transpose(fh)
    # Term k of the series: U_k = (-F h)^k / k! and S_k, the upper-right block of the
    # k-th power over k!; exp(F h) sums (-1)^k U_k.
    u, s = xp.eye(n), None
    phi, x = xp.eye(n), None
    for k in range(1, order + 1):
        s_next = u @ qh if s is None else u @ qh + s @ fh_t
        u = u @ fh * (-1.0 / k)
        s = s_next * (1.0 / k)
        phi = phi + u if k % 2 == 0 else phi - u
        x = s if x is None else x + s
    qd = phi @ x
    for _ in range(squarings):
        qd = phi @ qd @ xp.transpose(phi) + qd
        phi = phi @ phi
    return phi, qd


def triangular(f, q, ny):
    """Whether ``f`` and ``q`` have the block form :func:`discretize_triangular` relies on.

    Parameters
    ----------
    f : ndarray (..., n, n)
        Continuous system matrices [state units per s per state unit].
    q : ndarray (..., n, n)
        Continuous noise intensities [state units^2/s].
    ny : int
        Number of navigation states (the leading block) [-].

    Returns
    -------
    bool
        True when no sensor state is driven by a navigation state (``F[ny:, :ny] = 0``),
        the sensor dynamics and their noise are diagonal, and the noise does not
        correlate the two blocks.
    """
    fs, qs = f[..., ny:, ny:], q[..., ny:, ny:]
    m = fs.shape[-1]
    off = ~np.eye(m, dtype=bool)
    return not (np.any(f[..., ny:, :ny]) or np.any(fs[..., off]) or np.any(q[..., :ny, ny:])
                or np.any(q[..., ny:, :ny]) or np.any(qs[..., off]))


def discretize_triangular(f, q, dt, ny, order=10, squarings=4):
    """:func:`discretize` of a model whose sensor block is decoupled and diagonal (NumPy).

    With ``F = [[A, B], [0, diag(d)]]`` and ``Q = [[Q_y, 0], [0, diag(q_s)]]``
    (:func:`triangular`; e.g. Gauss-Markov sensor states, each driven by its own
    noise), every term of the series is block upper triangular with a diagonal sensor
    block, and so are ``Phi``, the squarings' products and the sensor block of ``Qd``:
    the series runs on the ``(ny, ny)``, ``(ny, m)`` and ``(m, ny)`` blocks and on
    vectors, where :func:`discretize` multiplies whole ``n x n`` matrices. The terms,
    their order and the squarings are those of :func:`discretize`, so the result equals
    it to rounding (the products skip only exact zeros).

    Parameters
    ----------
    f : ndarray (..., n, n)
        Continuous system matrix [state units per s per state unit].
    q : ndarray (..., n, n)
        Continuous noise intensity ``G Q G^T`` [state units^2/s].
    dt : float or ndarray
        Step [s], broadcast as in :func:`discretize` (shape ``(..., 1, 1)`` for one step
        per matrix).
    ny : int
        Number of navigation states (the leading block) [-].
    order, squarings : int
        As in :func:`discretize`.

    Returns
    -------
    phi : ndarray (..., n, n)
        Transition matrix ``exp(F dt)`` [state units per state unit].
    qd : ndarray (..., n, n)
        Discrete noise covariance [state units^2].
    """
    f, q = np.asarray(f, dtype=float), np.asarray(q, dtype=float)
    n = f.shape[-1]
    h = np.asarray(dt, dtype=float) / 2.0**squarings
    fh, qh = f * h, q * h
    a, b = fh[..., :ny, :ny], fh[..., :ny, ny:]
    d = np.diagonal(fh[..., ny:, ny:], axis1=-2, axis2=-1)
    qy = qh[..., :ny, :ny]
    qs = np.diagonal(qh[..., ny:, ny:], axis1=-2, axis2=-1)
    a_t, b_t = np.swapaxes(a, -1, -2), np.swapaxes(b, -1, -2)
    eye = np.eye(ny)
    # U_k = (-F h)^k / k! = [[u11, u12], [0, diag(u22)]]; S_k = [[s11, s12], [s21, diag(s22)]].
    u11, u12, u22 = eye, np.zeros(b.shape), np.ones(d.shape)
    p11, p12, p22 = eye, np.zeros(b.shape), np.ones(d.shape)
    s11 = s12 = s21 = s22 = None
    for k in range(1, order + 1):
        # S_next = U Q h + S (F h)^T
        n11, n12, n22 = u11 @ qy, u12 * qs[..., None, :], u22 * qs
        if s11 is None:
            n21 = np.zeros(b_t.shape)
        else:
            n11 = n11 + (s11 @ a_t + s12 @ b_t)
            n12 = n12 + s12 * d[..., None, :]
            n21 = s21 @ a_t + s22[..., :, None] * b_t
            n22 = n22 + s22 * d
        # U (F h) (-1 / k)
        u11, u12 = (u11 @ a) * (-1.0 / k), (u11 @ b + u12 * d[..., None, :]) * (-1.0 / k)
        u22 = u22 * d * (-1.0 / k)
        n11, n12, n21, n22 = n11 * (1.0 / k), n12 * (1.0 / k), n21 * (1.0 / k), n22 * (1.0 / k)
        sign = 1.0 if k % 2 == 0 else -1.0
        p11, p12, p22 = p11 + sign * u11, p12 + sign * u12, p22 + sign * u22
        if s11 is None:
            x11, x12, x21, x22 = n11, n12, n21, n22
        else:
            x11, x12, x21, x22 = x11 + n11, x12 + n12, x21 + n21, x22 + n22
        s11, s12, s21, s22 = n11, n12, n21, n22
    # Qd = Phi X
    q11 = p11 @ x11 + p12 @ x21
    q12 = p11 @ x12 + p12 * x22[..., None, :]
    q21 = p22[..., :, None] * x21
    q22 = p22 * x22
    for _ in range(squarings):
        # Qd <- Phi Qd Phi^T + Qd, then Phi <- Phi Phi
        t11 = p11 @ q11 + p12 @ q21
        t12 = p11 @ q12 + p12 * q22[..., None, :]
        t21 = p22[..., :, None] * q21
        t22 = p22 * q22
        p11_t, p12_t = np.swapaxes(p11, -1, -2), np.swapaxes(p12, -1, -2)
        q11, q12, q21, q22 = (t11 @ p11_t + t12 @ p12_t + q11, t12 * p22[..., None, :] + q12,
                              t21 @ p11_t + t22[..., :, None] * p12_t + q21, t22 * p22 + q22)
        p11, p12, p22 = p11 @ p11, p11 @ p12 + p12 * p22[..., None, :], p22 * p22
    shape = np.broadcast_shapes(p11.shape[:-2], p12.shape[:-2], q11.shape[:-2], q12.shape[:-2])
    phi = np.zeros(shape + (n, n))
    phi[..., :ny, :ny], phi[..., :ny, ny:] = p11, p12
    idx = np.arange(ny, n)
    phi[..., idx, idx] = p22
    qd = np.zeros(shape + (n, n))
    qd[..., :ny, :ny], qd[..., :ny, ny:], qd[..., ny:, :ny] = q11, q12, q21
    qd[..., idx, idx] = q22
    return phi, qd


def discretize_exact(f, q, dt):
    """Van Loan discretisation with ``scipy.linalg.expm`` (NumPy only).

    Parameters
    ----------
    f : ndarray (n, n)
        Continuous system matrix [state units per s per state unit].
    q : ndarray (n, n)
        Continuous noise intensity ``G Q G^T`` [state units^2/s].
    dt : float
        Step [s].

    Returns
    -------
    phi : ndarray (n, n)
        Transition matrix ``exp(F dt)`` [state units per state unit].
    qd : ndarray (n, n)
        Discrete noise covariance ``int_0^dt exp(F s) Q exp(F s)^T ds``, symmetrised
        [state units^2].
    """
    from scipy.linalg import expm
    n = f.shape[0]
    a = np.block([[-f, q], [np.zeros((n, n)), f.T]]) * dt
    e = expm(a)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return phi, 0.5 * (qd + qd.T)


def euler_error_jacobian(mat_nb):
    """Jacobian (3, 3) of (pitch, roll, heading) errors w.r.t. the misalignment phi.

    Computed by central differences of the exact Euler angles of
    ``(I - [phi x]) C_b^n``; accurate to about 1e-10 relative.

    Parameters
    ----------
    mat_nb : ndarray (3, 3)
        Attitude ``C_b^n`` [-].

    Returns
    -------
    ndarray (3, 3)
        ``d(theta, gamma, psi) / d(phi_E, phi_N, phi_U)`` [rad/rad]; rows pitch, roll,
        heading.
    """
    from .rotation import euler_from_mat, mat_from_rotvec
    h = 1e-6
    jac = np.zeros((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        up = np.array(euler_from_mat(mat_from_rotvec(-e) @ mat_nb))
        dn = np.array(euler_from_mat(mat_from_rotvec(e) @ mat_nb))
        d = up - dn
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        jac[:, i] = d / (2 * h)
    return jac
