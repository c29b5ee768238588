"""Truth of the simulated turntable test: exact ideal IMU increments and the IMU error model.

Time origin
    Every time of the base motion is counted from the start of the coarse alignment,
    ``t = 0``; the fine alignment (the schedule) starts at ``t = Timeline.coarse_time``
    (the coarse duration rounded to whole samples), and alignment sample ``j`` spans
    ``[j dt, (j + 1) dt]`` (:meth:`Timeline.times`). Schedule times (gimbal angles) are
    counted from the fine start, as everywhere else.

Motion
    The body sits at the problem's site; the IMU sits at position 1 for the coarse
    alignment, then turns through the schedule (trapezoidal rest-to-rest rotations, or
    steps for an ideal mechanism). The simulated world (``problem.world``) may move the
    base:

    * angular sway about the body axes, ``C_b^n(t) = C_b^n(0) exp([theta(t) x])`` with
      ``theta_i(t) = A_i sin(2 pi t / T_i + p_i)`` (``world.sway``). ``C_b^n(0)`` is the
      problem's attitude ``problem.attitude.mat_nb``, the centre of the sway; the body
      holds it at ``t = 0`` only if ``theta(0) = 0`` (all phases 0 or pi);
    * linear vibration of the IMU's position along E, N, U,
      ``p_i(t) = A_i sin(2 pi t / T_i + p_i)`` (``world.vibration``), so that the velocity
      relative to the Earth is ``v = dp/dt`` and its rate ``dv/dt = d^2p/dt^2`` (``v`` is
      not zero at ``t = 0`` unless every phase is +-pi/2).

    The true IMU orientation is ``C_s^n(t) = C_b^n(t) C_s^b(t)`` and the navigation frame
    turns with the Earth, so the IMU senses

    * ``w_is^s = C_n^s w_ie^n + C_b^s w_nb^b + w_bs^s``,
    * ``f^s    = C_n^s (dv/dt + 2 w_ie^n x v - g^n)``, ``-g^n = [0, 0, g]`` being normal
      gravity (it holds the centripetal part of the Earth rate at the site).

Body rate of the sway
    Differentiating ``C_b^n(0) exp([theta x])`` gives ``C_b^n(t) [w_nb^b x]`` with
    ``exp(-[theta x]) d/dt exp([theta x]) = [(J_r(theta) dtheta/dt) x]``, so

        ``w_nb^b = J_r(theta) dtheta/dt``,
        ``J_r(theta) = I - (1 - cos a)/a^2 [theta x] + (a - sin a)/a^3 [theta x]^2``,
        ``a = |theta|``,

    the right Jacobian of SO(3) (expand ``exp([theta x])`` to first order in a change of
    ``theta`` and collect the terms on the right). For sway about one axis ``theta`` and
    its rate are parallel and ``w_nb^b = dtheta/dt``; about several axes the
    ``[theta x]`` terms are the coning of the sway.

Terms kept and dropped
    The position is held fixed (the vibration moves it by at most ``A``, at most 1 m): the
    Coriolis term ``2 w_ie^n x v`` is kept, because it is what the strapdown mechanisation
    (and a real one at a fixed position) integrates, so that error-free increments
    reproduce the true velocity (over a vibration period it averages out, but within one it
    is ``2 w_ie |v|``, 1.5e-6 m/s^2 at 1 cm/s); the transport rate ``w_en = v / R`` (its
    angle is ``|p| / R``, at most 1.6e-7 rad for 1 m and 1.6e-10 rad for 1 mm), the change
    of gravity with height (``3.1e-6 s^-2 |p|``) and the centripetal term
    ``w_ie x (w_ie x p)`` (``5.3e-9 s^-2 |p|``) are dropped, as the simulator's navigation
    equations drop them. The IMU sits at the centre of its gimbals (no lever arm).

Ideal increments
    A gyro outputs the integral of its rate over the sample, ``dtheta_k = int w_is^s dt``,
    and an accelerometer ``dv_k = int f^s dt``; both are computed exactly, not by
    differencing a path. Every sample is cut at the phase boundaries of the rotations
    (where the gimbal acceleration jumps) and each piece into equal sub-pieces, on each of
    which the smooth integrand is integrated by Gauss-Legendre quadrature. The gimbal part
    ``int w_bs^s dt`` is the exact angle change of the one gimbal that moves on the piece
    times its (constant) axis in ``s``. Where the gimbals rest, ``C_b^s`` is constant over
    the piece and is applied after integrating in ``b``.

Quadrature nodes
    The m-point rule on a sub-piece over which the integrand's fastest phase advances by
    ``x`` rad errs by at most ``c_m x^(2m)`` relative, ``c_m = (m!)^4 / ((2m + 1)
    ((2m)!)^3)`` (the remainder with ``|f^(2m)| <= (x / h)^(2m) max|f|`` for a band
    limited integrand). ``x`` is bounded by the gimbal rate plus, with base motion, the
    angular frequency ``2 pi / T_i`` of every swaying axis (times ``max(1, A_i)``; the
    allowed amplitudes keep this 1) and of the fastest vibration axis (frequencies of a
    product add).

    * Static base: 4 points and ``x <= _MAX_PIECE_ANGLE = 0.05`` (``c_4 x^8 = 2e-20``).
    * Base motion: the order m of :data:`_GL_ORDERS` and the number of sub-pieces with the
      fewest nodes per sample for which ``c_m (2 x)^(2m) <= 1e-17``; the factor 2 covers
      the harmonics of ``exp([theta x])`` (a sinusoid inside a rotation) and keeps the
      rule exact to rounding. Sway and vibration with periods of a second or more take
      4 to 6 nodes per sample at 100 Hz, 20 ms periods 32 (16 points on 2 sub-pieces) at
      100 Hz and 4 to 6 at 10 kHz.

    The phases are evaluated from the exact ``fmod(t_k, T_i)`` at the sample start
    ``t_k`` plus the small offset inside the sample (joined by the angle-addition
    formulas), so a phase keeps full precision late in a long run at short periods
    (``2 pi t / T`` alone would carry ``1e-16 t / T`` cycles of rounding). With base
    motion the nodes are evaluated in chunks of about :data:`_NODE_CHUNK`, so memory
    stays bounded at any rate.

Static base
    Without sway and vibration (None or zero amplitude) the increments are computed by the
    static path: the numbers do not depend on whether a ``[truth]`` world is given, and
    the coarse samples are all equal (one sample broadcast).

Instantaneous rotations
    With an ideal mechanism the gimbal steps at a sample edge and the whole step lands in
    the increment of the sample it closes. A strapdown algorithm cannot tell a step from a
    rotation spread over the sample, so it errs by about ``|step| |w| dt / 2``, ``w`` the
    rest of the sensed rate: 0.2 arcsec for 180 deg at 100 Hz on a static base (``w =
    w_ie``), but 1e-3 rad on a base swaying at 0.07 rad/s; finite rotation rates have no
    such error.

IMU errors (per run)
    ``dtheta~ = (I + dKg + dG) dtheta + (eps + b_g) dt + ARW sqrt(dt) n`` and likewise for
    the accelerometers, with constant drift/bias ``eps``, ``nabla``, scale factors ``dK``
    and misalignment ``dG`` drawn once per run from the problem's 1-sigma values; ``b``
    a first-order Gauss-Markov bias (stationary start, held constant over each sample);
    white noise of the problem's root PSD; optional quantisation of the output with the
    remainder carried to the next sample.

Randomness
    Every run owns four streams, ``SeedSequence(seed, spawn_key=(run, p))``: constants
    (p = 0), white noise (1), Gauss-Markov driving noise (2), measurement noise (3). A
    run's numbers therefore depend on ``seed`` and its index only, not on how the runs
    are chunked or spread over processes. A stream's normals are used in a fixed order
    (six per sample: gyro x, y, z, then accelerometer x, y, z), so a run's noise does
    not depend on how it is drawn: :class:`ImuSource` draws blocks of
    :data:`NOISE_BLOCK` samples, the compiled kernel (:mod:`schedopt.sim._compiled`)
    one sample at a time from the same generators, and both get the same numbers.

Array layout
    Arrays that carry the run axis put it last and the component first, ``(3, K, R)``;
    see :mod:`schedopt.sim`.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..rotation import mat_from_rotvec
from ..schedule import mat_bs_from_gimbal, rate_bs_s_from_gimbal

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
#: Largest gimbal turn inside one quadrature sub-piece on a static base [rad].
_MAX_PIECE_ANGLE = 0.05
#: Break points closer than this to a sample edge are merged into the edge [s].
_SNAP = 1e-9
#: Gauss-Legendre orders the base-motion path chooses from, and the bound it keeps the
#: rule's relative error below (see the module docstring, "Quadrature nodes").
_GL_ORDERS = (4, 6, 8, 12, 16)
_GL_TOLERANCE = 1e-17
#: Quadrature nodes evaluated at once with base motion (bounds the memory at high rates).
_NODE_CHUNK = 1 << 16
#: Samples drawn per noise block (fixed, so the numbers never depend on segmenting).
NOISE_BLOCK = 1000
#: Number of standard normals drawn per run for its constants (fixed order, see draw_errors).
N_CONSTANTS = 36


@dataclass(frozen=True)
class Timeline:
    """Sampling of the simulated alignment.

    Parameters
    ----------
    sample_rate : float
        IMU output rate [Hz].
    n_coarse, n_fine : int
        Samples of the coarse alignment (static at position 1) and of the schedule.
    """

    sample_rate: float
    n_coarse: int
    n_fine: int

    @property
    def dt(self):
        """Sample interval [s]."""
        return 1.0 / self.sample_rate

    @property
    def n_total(self):
        """Samples of the whole alignment."""
        return self.n_coarse + self.n_fine

    @property
    def coarse_time(self):
        """Simulated coarse-alignment duration [s], the fine start from the coarse start."""
        return self.n_coarse / self.sample_rate

    @property
    def fine_time(self):
        """Simulated fine-alignment duration [s]."""
        return self.n_fine / self.sample_rate

    def fine_times(self):
        """Sample instants of the fine alignment, ``(n_fine + 1,)`` [s] from its start.

        Returns
        -------
        ndarray (n_fine + 1,)
            ``k / sample_rate`` for ``k = 0 ... n_fine`` [s].
        """
        return np.arange(self.n_fine + 1) / self.sample_rate

    def times(self):
        """Sample instants of the whole alignment, ``(n_total + 1,)`` [s] from the coarse
        start (the time of the base motion); the fine ones are ``times()[n_coarse:]``.

        Returns
        -------
        ndarray (n_total + 1,)
            ``j / sample_rate`` for ``j = 0 ... n_total`` [s].
        """
        return np.arange(self.n_total + 1) / self.sample_rate


def timeline(problem, schedule, sample_rate=None):
    """Samples of the coarse alignment (``alignment.coarse_time``) and of the schedule
    (``schedule.total``), each rounded to a whole number of samples.

    Parameters
    ----------
    problem : Problem
        Alignment timing (``alignment.coarse_time`` [s]) and IMU rate.
    schedule : Schedule
        Fine-alignment schedule (``schedule.total`` [s]).
    sample_rate : float, optional
        IMU rate [Hz] (default ``problem.imu.sample_rate``).

    Returns
    -------
    Timeline
        At least one sample in each period.
    """
    fs = float(sample_rate or problem.imu.sample_rate)
    n_c = max(1, int(round(problem.alignment.coarse_time * fs)))
    n_f = max(1, int(round(schedule.total * fs)))
    return Timeline(fs, n_c, n_f)


@dataclass(frozen=True)
class IdealIncrements:
    """Error-free IMU output over the whole alignment, and the truth it was made from.

    Times: sample ``j`` of the alignment spans ``[j dt, (j + 1) dt]`` from the coarse
    start (``timeline.times()``); fine-alignment instant ``k`` is alignment instant
    ``n_coarse + k``, i.e. ``timeline.fine_times()[k]`` after the fine start.

    Parameters
    ----------
    timeline : Timeline
        Sample rate and the samples of the coarse and fine periods (``N = timeline.n_total``).
    dtheta : ndarray, shape (N, 3)
        Angle increments ``int w_is^s dt`` [rad], coarse samples first.
    dvel : ndarray, shape (N, 3)
        Velocity increments ``int f^s dt`` [m/s].
    mat_ns_fine : ndarray, shape (n_fine + 1, 3, 3)
        True ``C_s^n = C_b^n C_s^b`` at the fine-alignment sample instants (sway included) [-].
    mat_bs_fine : ndarray, shape (n_fine + 1, 3, 3)
        Gimbal orientation ``C_s^b`` at the same instants [-].
    mat_nb_fine : ndarray, shape (n_fine + 1, 3, 3)
        True body attitude ``C_b^n(t) = C_b^n(0) exp([theta(t) x])`` at the same instants
        (``problem.attitude.mat_nb`` on a static base) [-].
    velocity_fine : ndarray, shape (n_fine + 1, 3)
        True velocity relative to the Earth in n at the same instants [m/s] (zero without
        vibration).
    """

    timeline: Timeline
    dtheta: np.ndarray
    dvel: np.ndarray
    mat_ns_fine: np.ndarray
    mat_bs_fine: np.ndarray
    mat_nb_fine: np.ndarray
    velocity_fine: np.ndarray


@dataclass(frozen=True)
class BaseMotion:
    """State of the moving base at given times (see :func:`base_motion`).

    Parameters
    ----------
    mat_nb : ndarray, shape (..., 3, 3)
        Body attitude ``C_b^n(t)`` [-].
    rate_nb_b : ndarray, shape (..., 3)
        Body rate relative to n in b, ``w_nb^b = J_r(theta) dtheta/dt`` [rad/s].
    velocity : ndarray, shape (..., 3)
        Velocity relative to the Earth in n [m/s].
    acceleration : ndarray, shape (..., 3)
        Its rate ``dv/dt`` in n [m/s^2].
    """

    mat_nb: np.ndarray
    rate_nb_b: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _active(osc):
    return osc if osc is not None and osc.active else None


def _oscillate(osc, t):
    """``A sin(phi)`` and its first and second time derivatives, each (..., 3), at times
    ``t`` (...) [s] from the coarse start.

    ``fmod(t, T)`` is exact, so the phase keeps full precision however many periods have
    passed."""
    t = np.asarray(t, dtype=float)[..., None]
    omega = 2.0 * np.pi / osc.period
    phi = omega * np.fmod(t, osc.period) + osc.phase
    s, c = np.sin(phi), np.cos(phi)
    a = osc.amplitude
    return a * s, (a * omega) * c, -(a * omega * omega) * s


def _oscillate_nodes(osc, t_start, u_a, h, frac):
    """:func:`_oscillate` at quadrature nodes ``t_start + u_a + h frac``, (P, n_sub, order, 3).

    The phase at a node is the phase at its piece's start (``t_start`` (P,) the sample
    start, ``u_a`` (P,) the piece start inside it) plus ``omega h frac``; the second part's
    sine and cosine are evaluated once per distinct piece length ``h`` (P,) (nearly all
    pieces are whole samples) and joined by the angle-addition formulas."""
    omega = 2.0 * np.pi / osc.period
    start = omega * (np.fmod(t_start[:, None], osc.period) + u_a[:, None]) + osc.phase  # (P, 3)
    s0 = np.sin(start)[:, None, None]
    c0 = np.cos(start)[:, None, None]
    lengths, which = np.unique(h, return_inverse=True)
    step = omega * lengths[:, None, None, None] * frac[None, :, :, None]             # (U, n_sub, order, 3)
    s1, c1 = np.sin(step)[which], np.cos(step)[which]
    s = s0 * c1 + c0 * s1
    c = c0 * c1 - s0 * s1
    a = osc.amplitude
    return a * s, (a * omega) * c, -(a * omega * omega) * s


def _cross(a, b):
    """``a x b`` over the last axis (cheaper than numpy.cross for many small vectors)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _so3_coefficients(theta):
    """``a^2``, ``(1 - cos a) / a^2`` and ``(a - sin a) / a^3`` of rotation vectors
    ``theta`` (..., 3) with ``a = |theta|``, each (..., 1)."""
    a2 = np.sum(theta * theta, -1, keepdims=True)
    # The truth writes its own coefficients (not the strapdown module's) so that the
    # mechanisation it validates shares no code with it. Series below a = 0.02 rad
    # (truncation < 1e-20; the closed forms cancel digits there).
    c1 = 0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0 - a2 / 40320.0))
    c2 = 1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0 - a2 / 362880.0))
    big = a2[..., 0] >= 4e-4
    if np.any(big):
        a = np.sqrt(a2[big])
        c1[big] = 2.0 * np.sin(0.5 * a) ** 2 / a2[big]
        c2[big] = (a - np.sin(a)) / (a * a2[big])
    return a2, c1, c2


def _right_jacobian_times(theta, x, coefficients=None):
    """``J_r(theta) x = x - c1 theta x x + c2 theta x (theta x x)`` (..., 3)."""
    _, c1, c2 = coefficients or _so3_coefficients(theta)
    tx = _cross(theta, x)
    return x - c1 * tx + c2 * _cross(theta, tx)


def _rotate_back(theta, x, coefficients=None):
    """``exp(-[theta x]) x = x - (sin a / a) theta x x + c1 theta x (theta x x)`` (..., 3)."""
    a2, c1, c2 = coefficients or _so3_coefficients(theta)
    tx = _cross(theta, x)
    return x - (1.0 - a2 * c2) * tx + c1 * _cross(theta, tx)


def _base_motion(problem, t):
    """:class:`BaseMotion` at times ``t`` (...) [s] from the coarse start; parts that do
    not move are broadcast constants."""
    world = problem.world
    sway, vib = _active(world.sway), _active(world.vibration)
    shape = np.shape(t)
    mat_nb = problem.attitude.mat_nb
    if sway is not None:
        theta, theta_dot, _ = _oscillate(sway, t)
        mat_nb = mat_nb @ mat_from_rotvec(theta)
        rate = _right_jacobian_times(theta, theta_dot)
    else:
        mat_nb = np.broadcast_to(mat_nb, shape + (3, 3))
        rate = np.zeros(shape + (3,))
    if vib is not None:
        _, vel, acc = _oscillate(vib, t)
    else:
        vel = acc = np.zeros(shape + (3,))
    return BaseMotion(mat_nb=mat_nb, rate_nb_b=rate, velocity=vel, acceleration=acc)


def base_motion(problem, times):
    """The true motion of the base (``problem.world.sway`` and ``.vibration``).

    Parameters
    ----------
    problem : Problem
        Body attitude ``C_b^n(0)`` and the simulated world.
    times : array_like, shape (...)
        Times from the start of the coarse alignment [s].

    Returns
    -------
    BaseMotion
        Attitude, body rate, velocity and acceleration at ``times``.
    """
    return _base_motion(problem, np.asarray(times, dtype=float))


def _frequency_bound(problem):
    """Bound [rad/s] on how fast the phases of the sensed rates advance: the gimbal rate
    plus every swaying axis's angular frequency (times ``max(1, A)``) plus the fastest
    vibration axis's (the frequencies of a product add)."""
    rate = problem.mechanism.max_rate
    world = problem.world
    sway, vib = _active(world.sway), _active(world.vibration)
    if sway is not None:
        on = sway.amplitude > 0
        rate = rate + float(np.sum(2.0 * np.pi / sway.period[on] * np.maximum(1.0, sway.amplitude[on])))
    if vib is not None:
        on = vib.amplitude > 0
        rate = rate + float(np.max(2.0 * np.pi / vib.period[on]))
    return rate


def _largest_sub_piece_phase(order):
    """Largest phase advance [rad] of a sub-piece on which the ``order``-point rule keeps
    ``c_m (2 x)^(2m) <= _GL_TOLERANCE``."""
    c = math.factorial(order) ** 4 / ((2 * order + 1) * math.factorial(2 * order) ** 3)
    return 0.5 * (_GL_TOLERANCE / c) ** (1.0 / (2 * order))


def quadrature_rule(problem, sample_rate=None):
    """Gauss-Legendre rule of :func:`ideal_increments` on every piece of a sample.

    Parameters
    ----------
    problem : Problem
        Mechanism (largest gimbal rate) and simulated world (base motion).
    sample_rate : float, optional
        IMU rate [Hz] (default ``problem.imu.sample_rate``).

    Returns
    -------
    n_sub : int
        Equal sub-pieces of every piece of a sample.
    order : int
        Nodes per sub-piece.
    """
    fs = float(sample_rate or problem.imu.sample_rate)
    world = problem.world
    if _active(world.sway) is None and _active(world.vibration) is None:
        return max(1, int(np.ceil(problem.mechanism.max_rate / fs / _MAX_PIECE_ANGLE))), 4
    x = _frequency_bound(problem) / fs
    # The fewest nodes per sample; on a tie the lower order.
    rules = [(max(1, math.ceil(x / _largest_sub_piece_phase(m))), m) for m in _GL_ORDERS]
    return min(rules, key=lambda r: (r[0] * r[1], r[1]))


def _breakpoints(schedule):
    """Times [s] where a gimbal angle, rate or acceleration may jump: the bounds of the
    schedule's phases, with the zero-length phases of instantaneous rotations (the step
    itself) kept."""
    bounds = [(ph.start, ph.end) for ph in schedule.phases(empty=True)]
    return np.unique(np.array(bounds, dtype=float).ravel())


@dataclass(frozen=True)
class _Pieces:
    """The fine samples cut at the schedule's break points.

    ``a``, ``b``: piece bounds [s] from the fine start; ``owner``: the sample of each
    piece; ``first``: the first piece of each sample; ``u_a``, ``u_b``: the bounds as
    offsets inside their sample [s]."""

    edges: np.ndarray
    a: np.ndarray
    b: np.ndarray
    owner: np.ndarray
    first: np.ndarray
    u_a: np.ndarray
    u_b: np.ndarray


def _pieces(schedule, tl):
    fs = tl.sample_rate
    edges = np.arange(tl.n_fine + 1) / fs
    brk = _breakpoints(schedule)
    brk = brk[(brk > edges[0] + _SNAP) & (brk < edges[-1] - _SNAP)]
    near = np.abs(edges[np.clip(np.rint(brk * fs).astype(int), 0, tl.n_fine)] - brk) < _SNAP
    pts = np.union1d(edges, brk[~near])
    a, b = pts[:-1], pts[1:]
    owner = np.searchsorted(edges, a, side="right") - 1
    first = np.searchsorted(owner, np.arange(tl.n_fine))
    dt = 1.0 / fs
    # Piece bounds as offsets inside their sample, the last one ending at dt exactly: a
    # difference of absolute times would lose about 1e-12 of the sample length late in the run.
    u_a = np.where(a == edges[owner], 0.0, a - edges[owner])
    u_b = np.where(b == edges[owner + 1], dt, b - edges[owner])
    return _Pieces(edges, a, b, owner, first, u_a, u_b)


def _gimbal_turn(schedule, pc):
    """``int w_bs^s dt`` of every fine sample (n_fine, 3) [rad]."""
    d_gimbal = schedule.gimbal(pc.b) - schedule.gimbal(pc.a)
    # One gimbal turns at a time and its axis in s is fixed meanwhile, so the turn
    # integrates exactly to that axis times the angle change (linear in the rates).
    turn = rate_bs_s_from_gimbal(schedule.gimbal(0.5 * (pc.a + pc.b)), d_gimbal)
    return np.add.reduceat(turn, pc.first, axis=0)


def ideal_increments(problem, schedule, sample_rate=None):
    """Exact error-free angle and velocity increments of the simulated alignment.

    Parameters
    ----------
    problem : Problem
        Site (Earth rate, gravity), body attitude ``C_b^n(0)`` and the simulated world
        ``problem.world`` (its sway and vibration move the base).
    schedule : Schedule
        Positions and rotations of the fine alignment.
    sample_rate : float, optional
        IMU rate [Hz] (default the problem's).

    Returns
    -------
    IdealIncrements
        Increments of the ``timeline(problem, schedule, sample_rate)`` samples, coarse
        period first, and the true attitude and velocity at the fine-alignment instants.
    """
    tl = timeline(problem, schedule, sample_rate)
    pc = _pieces(schedule, tl)
    world = problem.world
    if _active(world.sway) is None and _active(world.vibration) is None:
        return _static_increments(problem, schedule, tl, pc)
    return _moving_increments(problem, schedule, tl, pc)


def _static_increments(problem, schedule, tl, pc):
    fs = tl.sample_rate
    dt = 1.0 / fs
    mat_nb = problem.attitude.mat_nb
    w_n = problem.site.rate_n
    f_n = -problem.site.gravity_n
    n_sub, _ = quadrature_rule(problem, fs)
    frac = (np.arange(n_sub)[:, None] + 0.5 * (_GL_X[None, :] + 1.0)) / n_sub   # (n_sub, 4)
    h = (pc.u_b - pc.u_a)[:, None, None]
    nodes = (pc.edges[pc.owner] + pc.u_a)[:, None, None] + h * frac[None]       # (I, n_sub, 4)
    weights = (h / n_sub) * 0.5 * _GL_W[None, None, :]
    mat_sn = np.swapaxes(mat_nb @ schedule.mat_bs(nodes), -1, -2)                # (I, n_sub, 4, 3, 3)
    m_piece = np.einsum("iqg,iqgjk->ijk", weights, mat_sn)                        # int C_n^s dt

    m_sample = np.add.reduceat(m_piece, pc.first, axis=0)
    dth_fine = m_sample @ w_n + _gimbal_turn(schedule, pc)
    dv_fine = m_sample @ f_n

    mat_sn0 = (mat_nb @ schedule.mat_bs(0.0)).T
    dth_coarse = np.broadcast_to(mat_sn0 @ w_n * dt, (tl.n_coarse, 3))
    dv_coarse = np.broadcast_to(mat_sn0 @ f_n * dt, (tl.n_coarse, 3))
    mat_bs_fine = schedule.mat_bs(pc.edges)
    return IdealIncrements(
        timeline=tl,
        dtheta=np.concatenate([dth_coarse, dth_fine]),
        dvel=np.concatenate([dv_coarse, dv_fine]),
        mat_ns_fine=mat_nb @ mat_bs_fine,
        mat_bs_fine=mat_bs_fine,
        mat_nb_fine=np.repeat(mat_nb[None], tl.n_fine + 1, axis=0),
        velocity_fine=np.zeros((tl.n_fine + 1, 3)))


def _moving_increments(problem, schedule, tl, pc):
    fs = tl.sample_rate
    dt = 1.0 / fs
    n_c = tl.n_coarse
    n_sub, order = quadrature_rule(problem, fs)
    x, w = np.polynomial.legendre.leggauss(order)
    frac = (np.arange(n_sub)[:, None] + 0.5 * (x[None, :] + 1.0)) / n_sub      # (n_sub, order)
    weight = np.broadcast_to(0.5 * w / n_sub, frac.shape)                       # per unit length
    # Coarse samples are one piece each (the gimbals rest at position 1), then the fine pieces.
    sample = np.concatenate([np.arange(n_c), n_c + pc.owner])
    u_a = np.concatenate([np.zeros(n_c), pc.u_a])
    u_b = np.concatenate([np.full(n_c, dt), pc.u_b])
    first = np.concatenate([np.arange(n_c), n_c + pc.first])
    t_edge = tl.times()                                    # sample edges from the coarse start
    # Each sample ends exactly where the next begins, t_edge[j + 1] (which is not t_edge[j]
    # + dt in floating point): a sway rate of 10 rad/s would otherwise make ~1e-15 rad of
    # each increment depend on how k / fs rounds.
    u_b[np.append(first[1:], len(sample)) - 1] = np.diff(t_edge)
    # Schedule time of each sample start; coarse ones are negative, where the gimbals hold
    # position 1. For fine samples (n_c + k - n_c) / fs is the static path's k / fs exactly.
    tau_edge = (np.arange(tl.n_total) - n_c) / fs
    # Pieces lie in one phase each (they are cut at the phase bounds): a gimbal turns on a
    # piece exactly when its rate at the midpoint is not zero.
    moving = np.concatenate([np.zeros(n_c, bool),
                             np.any(schedule.gimbal_rate(0.5 * (pc.a + pc.b)) != 0.0, axis=-1)])
    # C_s^b of the pieces, one matrix per run of pieces at the same gimbal angles (a dwell is
    # one run; on turning pieces the per-node matrices are used instead).
    g_mid = schedule.gimbal(tau_edge[sample] + 0.5 * (u_a + u_b))
    new_run = np.ones(len(sample), bool)
    new_run[1:] = np.any(g_mid[1:] != g_mid[:-1], axis=-1)
    run = np.cumsum(new_run) - 1
    mat_bs_run = mat_bs_from_gimbal(g_mid[new_run])

    dtheta = np.empty((tl.n_total, 3))
    dvel = np.empty((tl.n_total, 3))
    n_pieces = len(sample)
    # Whole samples per chunk (each sample's sum is formed in one place), about
    # _NODE_CHUNK nodes each.
    per_sample = int(np.max(np.diff(np.append(first, n_pieces))))
    chunk = max(1, _NODE_CHUNK // (frac.size * per_sample))
    for s0 in range(0, tl.n_total, chunk):
        s1 = min(tl.n_total, s0 + chunk)
        p0, p1 = first[s0], (first[s1] if s1 < tl.n_total else n_pieces)
        dtheta[s0:s1], dvel[s0:s1] = _sensed_sums(
            problem, schedule, frac, weight, t_edge[sample[p0:p1]], tau_edge[sample[p0:p1]],
            u_a[p0:p1], u_b[p0:p1], moving[p0:p1], mat_bs_run[run[p0:p1]], first[s0:s1] - p0)
    dtheta[n_c:] += _gimbal_turn(schedule, pc)

    motion = _base_motion(problem, t_edge[n_c:])
    mat_bs_fine = schedule.mat_bs(pc.edges)
    return IdealIncrements(
        timeline=tl, dtheta=dtheta, dvel=dvel,
        mat_ns_fine=motion.mat_nb @ mat_bs_fine,
        mat_bs_fine=mat_bs_fine,
        mat_nb_fine=np.ascontiguousarray(motion.mat_nb),
        velocity_fine=np.ascontiguousarray(motion.velocity))


def _sensed_sums(problem, schedule, frac, weight, t_start, tau_start, u_a, u_b, moving, mat_bs, first):
    """``int w_is^s dt`` without the gimbal part, and ``int f^s dt``, of whole samples (S, 3).

    Pieces (P,) run from ``u_a`` to ``u_b`` [s] inside samples that start at ``t_start``
    (from the coarse start) and ``tau_start`` (schedule time) [s]; ``moving`` (P,) marks
    the pieces where a gimbal turns, ``mat_bs`` (P, 3, 3) is ``C_s^b`` of the others;
    ``first`` (S,) is each sample's first piece."""
    world = problem.world
    sway, vib = _active(world.sway), _active(world.vibration)
    mat_bn0 = problem.attitude.mat_nb.T
    w_n = problem.site.rate_n
    h = u_b - u_a
    weights = h[:, None, None] * weight                                         # (P, n_sub, order)
    shape = weights.shape + (3,)
    f_n = -problem.site.gravity_n
    if vib is not None:
        _, vel, acc = _oscillate_nodes(vib, t_start, u_a, h, frac)
        f_n = f_n + acc + 2.0 * _cross(w_n, vel)
    # Earth rate and specific force in the sway's centre frame b0, then in b(t) = b0 exp([theta x]).
    rate_b = np.broadcast_to(mat_bn0 @ w_n, shape)
    force_b = np.broadcast_to(np.einsum("ij,...j->...i", mat_bn0, f_n), shape)
    if sway is not None:
        theta, theta_dot, _ = _oscillate_nodes(sway, t_start, u_a, h, frac)
        co = _so3_coefficients(theta)
        rate_b = _rotate_back(theta, rate_b, co) + _right_jacobian_times(theta, theta_dot, co)
        force_b = _rotate_back(theta, force_b, co)
    gyro = np.empty((len(u_a), 3))
    accel = np.empty((len(u_a), 3))
    still = ~moving
    # Where the gimbals rest C_b^s is constant over the piece: integrate in b, then turn.
    c_bs = mat_bs[still]
    gyro[still] = np.einsum("pji,pj->pi", c_bs, np.einsum("pqg,pqgi->pi", weights[still], rate_b[still]))
    accel[still] = np.einsum("pji,pj->pi", c_bs, np.einsum("pqg,pqgi->pi", weights[still], force_b[still]))
    if np.any(moving):
        u = u_a[moving, None, None] + h[moving, None, None] * frac
        c_bs = schedule.mat_bs(tau_start[moving, None, None] + u)
        gyro[moving] = np.einsum("pqg,pqgji,pqgj->pi", weights[moving], c_bs, rate_b[moving])
        accel[moving] = np.einsum("pqg,pqgji,pqgj->pi", weights[moving], c_bs, force_b[moving])
    return np.add.reduceat(gyro, first, axis=0), np.add.reduceat(accel, first, axis=0)


def rotation_vector_increments(problem, schedule, times, start=None):
    """Rotation vectors of ``C_s^i(t_k)^T C_s^i(t_{k+1})`` between consecutive ``times``.

    An independent check of :func:`ideal_increments`: on a static base during dwells both
    agree exactly; during rotations, and whenever the base sways, they differ by the coning
    of the sensed rate (about ``(w x dw/dt) dt^3 / 12`` per sample).

    Parameters
    ----------
    problem : Problem
        Site (Earth rate), initial attitude and the simulated world (sway).
    schedule : Schedule
        The IMU motion.
    times : array_like, shape (K + 1,)
        Fine-alignment times [s].
    start : float, optional
        Time of the fine start from the coarse start [s], which sets the sway phase
        (default ``timeline(problem, schedule).coarse_time``).

    Returns
    -------
    ndarray, shape (K, 3)
        Rotation vector of every interval ``[t_k, t_{k+1}]``, resolved in ``s`` at ``t_k`` [rad].
    """
    from ..rotation import rotvec_from_mat
    t = np.asarray(times, dtype=float)
    if _active(problem.world.sway) is None:
        c_ns = problem.attitude.mat_nb @ schedule.mat_bs(t)
    else:
        t0 = timeline(problem, schedule).coarse_time if start is None else float(start)
        c_ns = base_motion(problem, t0 + t).mat_nb @ schedule.mat_bs(t)
    w_n = problem.site.rate_n
    earth = mat_from_rotvec(w_n[None, :] * np.diff(t)[:, None])       # C_{n(k+1)}^{n(k)} seen from i
    rel = np.swapaxes(c_ns[:-1], -1, -2) @ earth @ c_ns[1:]
    return rotvec_from_mat(rel)


# -- IMU error model --------------------------------------------------------------------

def run_streams(seed, run):
    """The four generators of run ``run`` (constants, white noise, Gauss-Markov, measurement).

    Parameters
    ----------
    seed : int
        Seed of the simulation.
    run : int
        Run index.

    Returns
    -------
    list of numpy.random.Generator
        Four generators, stream ``p`` from ``SeedSequence(seed, spawn_key=(run, p))``.
    """
    return [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), p)))
            for p in range(4)]


@dataclass
class RunErrors:
    """IMU errors and initial conditions drawn for a chunk of ``R`` runs (SI).

    Parameters
    ----------
    gyro_bias, accel_bias : ndarray (3, R)
        Constant drift [rad/s] and bias [m/s^2] in ``s``.
    gyro_scale, accel_scale : ndarray (3, R)
        Scale-factor errors [-].
    gyro_matrix, accel_matrix : ndarray (3, 3, R)
        ``dK + dG``: scale factors on the diagonal, misalignment off it [-].
    gyro_markov, accel_markov : ndarray (3, R)
        Gauss-Markov bias at the start of the alignment [rad/s], [m/s^2].
    initial_phi : ndarray (3, R)
        Standard normals for a sampled initial misalignment [-].
    initial_velocity : ndarray (3, R)
        Standard normals for a sampled initial velocity error [-].
    """

    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gyro_scale: np.ndarray
    accel_scale: np.ndarray
    gyro_matrix: np.ndarray
    accel_matrix: np.ndarray
    gyro_markov: np.ndarray
    accel_markov: np.ndarray
    initial_phi: np.ndarray
    initial_velocity: np.ndarray


_OFF_DIAG = ([0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1])


def draw_errors(problem, const_rngs, enabled=True):
    """Draw the per-run constants from the problem's 1-sigma values.

    Every run draws :data:`N_CONSTANTS` standard normals in a fixed order (gyro bias,
    accel bias, gyro scale, accel scale, gyro misalignment (6), accel misalignment (6),
    gyro and accel Gauss-Markov start, initial misalignment, initial velocity), whatever
    the problem, so adding an error source never shifts the others.

    Parameters
    ----------
    problem : Problem
        IMU model: 1-sigma bias [rad/s], [m/s^2], scale factor [-], misalignment [rad]
        and Gauss-Markov bias of the gyros and accelerometers.
    const_rngs : sequence of numpy.random.Generator
        One per run (stream 0 of :func:`run_streams`).
    enabled : bool
        False gives an error-free IMU (all constants zero; the initial-condition normals
        are still drawn).

    Returns
    -------
    RunErrors
        The constants of the ``R = len(const_rngs)`` runs.
    """
    z = np.stack([g.standard_normal(N_CONSTANTS) for g in const_rngs], -1)     # (36, R)
    g, a = problem.imu.gyro, problem.imu.accel
    on = 1.0 if enabled else 0.0
    r = z.shape[1]

    def matrix(scale, mis, normals):
        m = np.zeros((3, 3, r))
        m[[0, 1, 2], [0, 1, 2]] = scale
        m[_OFF_DIAG[0], _OFF_DIAG[1]] = mis[:, None] * normals * on
        return m

    gs = g.scale_factor[:, None] * z[6:9] * on
    as_ = a.scale_factor[:, None] * z[9:12] * on
    return RunErrors(
        gyro_bias=g.bias[:, None] * z[0:3] * on,
        accel_bias=a.bias[:, None] * z[3:6] * on,
        gyro_scale=gs, accel_scale=as_,
        gyro_matrix=matrix(gs, g.misalignment, z[12:18]),
        accel_matrix=matrix(as_, a.misalignment, z[18:24]),
        gyro_markov=g.bias_instability[:, None] * z[24:27] * on,
        accel_markov=a.bias_instability[:, None] * z[27:30] * on,
        initial_phi=z[30:33], initial_velocity=z[33:36])


class ImuSource:
    """Sequential IMU output (with errors) of a chunk of runs.

    Parameters
    ----------
    problem : Problem
        IMU model: noise root PSD, Gauss-Markov bias and its time constant, quantisation.
    ideal : IdealIncrements
        Error-free increments of the whole alignment.
    errors : RunErrors
        Constants of the ``R`` runs (:func:`draw_errors`).
    white_rngs, markov_rngs : sequence of numpy.random.Generator
        One per run (streams 1 and 2 of :func:`run_streams`).
    enabled : bool
        False: error-free output (no noise, no quantisation).

    Attributes
    ----------
    runs : int
        Number of runs ``R``.
    dt : float
        Sample interval [s].
    pos : int
        Alignment samples output so far.
    markov : ndarray (6, R)
        Gauss-Markov biases of the last sample output (before the first: the drawn
        start values), gyro [rad/s] then accel [m/s^2].
    residual : ndarray (6, R)
        Quantisation remainders carried to the next sample [rad], [m/s].
    """

    def __init__(self, problem, ideal, errors, white_rngs, markov_rngs, enabled=True):
        self.ideal_dtheta = np.ascontiguousarray(ideal.dtheta.T)       # (3, N)
        self.ideal_dvel = np.ascontiguousarray(ideal.dvel.T)
        self.dt = ideal.timeline.dt
        self.e = errors
        self.runs = errors.gyro_bias.shape[1]
        g, a = problem.imu.gyro, problem.imu.accel
        self.enabled = enabled
        self.noise_sd = np.array([g.noise] * 3 + [a.noise] * 3) * np.sqrt(self.dt) * enabled
        self.markov_sd = np.concatenate([g.bias_instability, a.bias_instability]) * enabled
        tau = np.array([g.bias_instability_tau] * 3 + [a.bias_instability_tau] * 3)
        self.markov_phi = np.exp(-self.dt / tau)
        self.quantum = (g.quantization * enabled, a.quantization * enabled)
        self.white_rngs = list(white_rngs)
        self.markov_rngs = list(markov_rngs)
        self.use_white = bool(np.any(self.noise_sd > 0))
        self.use_markov = bool(np.any(self.markov_sd > 0))
        self.use_gyro_matrix = bool(np.any(errors.gyro_matrix != 0))
        self.use_accel_matrix = bool(np.any(errors.accel_matrix != 0))
        self.markov = np.concatenate([errors.gyro_markov, errors.accel_markov])   # (6, R)
        self.residual = np.zeros((6, self.runs))
        self.pos = 0
        self._white = (None, 0)
        self._drive = (None, 0)

    def _take(self, name, rngs, n):
        """Next ``n`` normals of every run from the stream ``name``, as (6, n, R).

        Blocks are drawn run by run in the generator's natural layout (R, block, 6) and
        only the slice handed out is transposed (cache friendly)."""
        buf, off = getattr(self, name)
        parts = []
        while n > 0:
            if buf is None or off == NOISE_BLOCK:
                buf = np.empty((self.runs, NOISE_BLOCK, 6))
                for r, rng in enumerate(rngs):
                    rng.standard_normal(out=buf[r])
                off = 0
            m = min(n, NOISE_BLOCK - off)
            parts.append(buf[:, off:off + m])
            off += m
            n -= m
        setattr(self, name, (buf, off))
        out = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        return np.ascontiguousarray(np.transpose(out, (2, 1, 0)))

    @property
    def markov_now(self):
        """Gauss-Markov biases of the last sample output, (6, R): gyro then accel."""
        return self.markov

    def next(self, n):
        """The next ``n`` samples of every run.

        Parameters
        ----------
        n : int
            Samples [-]; the source must hold that many more.

        Returns
        -------
        dtheta, dvel : ndarray, shape (3, n, R)
            Angle [rad] and velocity [m/s] increments as output by the IMU.
        """
        k0, k1 = self.pos, self.pos + n
        if k1 > self.ideal_dtheta.shape[1]:
            raise ValueError("the IMU source ran past the end of the alignment")
        self.pos = k1
        ith = self.ideal_dtheta[:, k0:k1, None]                  # (3, n, 1)
        ivl = self.ideal_dvel[:, k0:k1, None]
        e = self.e
        dt = self.dt
        dth = ith + e.gyro_bias[:, None, :] * dt
        dv = ivl + e.accel_bias[:, None, :] * dt
        if self.use_gyro_matrix:
            dth = dth + _apply(e.gyro_matrix, ith)
        if self.use_accel_matrix:
            dv = dv + _apply(e.accel_matrix, ivl)
        if self.use_white:
            w = self._take("_white", self.white_rngs, n)
            dth = dth + self.noise_sd[:3, None, None] * w[:3]
            dv = dv + self.noise_sd[3:, None, None] * w[3:]
        if self.use_markov:
            from scipy.signal import lfilter
            drive = self._take("_drive", self.markov_rngs, n)
            c = self.markov_sd * np.sqrt(1.0 - self.markov_phi**2)
            gm = np.empty((6, n, self.runs))
            for i in range(6):
                # b_k = phi b_{k-1} + c w_k, started from the carried state: one linear filter per axis.
                gm[i], _ = lfilter([c[i]], [1.0, -self.markov_phi[i]], drive[i], axis=0,
                                   zi=(self.markov_phi[i] * self.markov[i])[None, :])
            dth = dth + gm[:3] * dt
            dv = dv + gm[3:] * dt
            self.markov = gm[:, -1].copy()
        if self.quantum[0] > 0:
            dth = self._quantise(dth, self.quantum[0], slice(0, 3))
        if self.quantum[1] > 0:
            dv = self._quantise(dv, self.quantum[1], slice(3, 6))
        return np.ascontiguousarray(np.broadcast_to(dth, (3, n, self.runs))), \
            np.ascontiguousarray(np.broadcast_to(dv, (3, n, self.runs)))

    def _quantise(self, x, q, rows):
        # Integer quanta of the running sum: what the counter has accumulated and not yet output
        # (|residual| <= q/2) is carried into the next sample.
        s = self.residual[rows, None, :] + np.cumsum(x, axis=1)
        levels = q * np.round(s / q)
        out = np.diff(levels, axis=1, prepend=0.0)
        self.residual[rows] = s[:, -1] - levels[:, -1]
        return out


def _apply(m, v):
    """``m @ v`` for m (3, 3, R) and v (3, n, 1 or R), written out so that each run's
    arithmetic is the same whatever the chunk size."""
    return np.stack([m[i, 0, None, :] * v[0] + m[i, 1, None, :] * v[1] + m[i, 2, None, :] * v[2]
                     for i in range(3)])
