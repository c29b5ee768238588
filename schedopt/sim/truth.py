"""Truth of the simulated turntable test: exact ideal IMU increments and the IMU error model.

Motion
    A static base at the problem's site. The body keeps the attitude ``C_b^n`` of the
    problem; the IMU sits at position 1 for the coarse alignment, then turns through the
    schedule (trapezoidal rest-to-rest rotations, or steps for an ideal mechanism). The
    true IMU orientation is ``C_s^n(t) = C_b^n C_s^b(t)`` and the navigation frame turns
    with the Earth, so the IMU senses

    * ``w_is^s(t) = C_n^s(t) w_ie^n + w_bs^s(t)``,
    * ``f^s(t)    = C_n^s(t) f^n`` with ``f^n = -g^n = [0, 0, g]`` (normal gravity, which
      already holds the centripetal part).

Ideal increments
    A gyro outputs the integral of its rate over the sample, ``dtheta_k = int w_is^s dt``,
    and an accelerometer ``dv_k = int f^s dt``; both are computed exactly, not by
    differencing a path. Every sample is cut at the phase boundaries of the rotations
    (where the gimbal acceleration jumps); on each piece ``int C_n^s dt`` is evaluated by
    4-point Gauss-Legendre quadrature (the integrand is smooth there and turns by at most
    :data:`_MAX_PIECE_ANGLE`, so the rule is exact to rounding), and the gimbal part
    ``int w_bs^s dt`` is the exact angle change of the one gimbal that moves on the piece
    times its (constant) axis in ``s``.

Instantaneous rotations
    With an ideal mechanism the gimbal steps at a sample edge and the whole step lands in
    the increment of the sample it closes. A strapdown algorithm cannot tell a step from a
    rotation spread over the sample, so it errs by about ``|step| |w_ie| dt / 2`` (0.2
    arcsec for 180 deg at 100 Hz); finite rotation rates have no such error.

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

from dataclasses import dataclass

import numpy as np

from ..rotation import mat_from_rotvec
from ..schedule import rate_bs_s_from_gimbal

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
#: Largest gimbal turn inside one quadrature piece [rad].
_MAX_PIECE_ANGLE = 0.05
#: Break points closer than this to a sample edge are merged into the edge [s].
_SNAP = 1e-9
#: Samples drawn per noise block (fixed, so the numbers never depend on segmenting).
NOISE_BLOCK = 1000
#: Number of standard normals drawn per run for its constants (fixed order, see draw_errors).
N_CONSTANTS = 36


@dataclass(frozen=True)
class Timeline:
    """Sampling of the simulated alignment.

    Attributes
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
        """Simulated coarse-alignment duration [s]."""
        return self.n_coarse / self.sample_rate

    @property
    def fine_time(self):
        """Simulated fine-alignment duration [s]."""
        return self.n_fine / self.sample_rate

    def fine_times(self):
        """Sample instants of the fine alignment, ``(n_fine + 1,)`` [s] from its start."""
        return np.arange(self.n_fine + 1) / self.sample_rate


def timeline(problem, schedule, sample_rate=None):
    """Samples of the coarse alignment (``alignment.coarse_time``) and of the schedule
    (``schedule.total``), each rounded to a whole number of samples.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    sample_rate : float, optional
        IMU rate [Hz] (default ``problem.imu.sample_rate``).
    """
    fs = float(sample_rate or problem.imu.sample_rate)
    n_c = max(1, int(round(problem.alignment.coarse_time * fs)))
    n_f = max(1, int(round(schedule.total * fs)))
    return Timeline(fs, n_c, n_f)


@dataclass(frozen=True)
class IdealIncrements:
    """Error-free IMU output over the whole alignment.

    Attributes
    ----------
    timeline : Timeline
    dtheta : ndarray, shape (N, 3)
        Angle increments ``int w_is^s dt`` [rad], coarse samples first.
    dvel : ndarray, shape (N, 3)
        Velocity increments ``int f^s dt`` [m/s].
    mat_ns_fine : ndarray, shape (n_fine + 1, 3, 3)
        True ``C_s^n`` at the fine-alignment sample instants.
    mat_bs_fine : ndarray, shape (n_fine + 1, 3, 3)
        Gimbal orientation ``C_s^b`` at the same instants.
    """

    timeline: Timeline
    dtheta: np.ndarray
    dvel: np.ndarray
    mat_ns_fine: np.ndarray
    mat_bs_fine: np.ndarray


def _breakpoints(schedule):
    """Times [s] where a gimbal angle, rate or acceleration may jump: the bounds of the
    schedule's phases, with the zero-length phases of instantaneous rotations (the step
    itself) kept."""
    bounds = [(ph.start, ph.end) for ph in schedule.phases(empty=True)]
    return np.unique(np.array(bounds, dtype=float).ravel())


def ideal_increments(problem, schedule, sample_rate=None):
    """Exact error-free angle and velocity increments of the simulated alignment.

    Parameters
    ----------
    problem : Problem
        Site (Earth rate, gravity) and body attitude ``C_b^n``.
    schedule : Schedule
        Positions and rotations of the fine alignment.
    sample_rate : float, optional
        IMU rate [Hz] (default the problem's).

    Returns
    -------
    IdealIncrements
    """
    tl = timeline(problem, schedule, sample_rate)
    fs = tl.sample_rate
    mat_nb = problem.attitude.mat_nb
    w_n = problem.site.rate_n
    f_n = -problem.site.gravity_n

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
    n_sub = max(1, int(np.ceil(problem.mechanism.max_rate / fs / _MAX_PIECE_ANGLE)))
    frac = (np.arange(n_sub)[:, None] + 0.5 * (_GL_X[None, :] + 1.0)) / n_sub   # (n_sub, 4)
    h = (u_b - u_a)[:, None, None]
    nodes = (edges[owner] + u_a)[:, None, None] + h * frac[None]                 # (I, n_sub, 4)
    weights = (h / n_sub) * 0.5 * _GL_W[None, None, :]
    mat_sn = np.swapaxes(mat_nb @ schedule.mat_bs(nodes), -1, -2)                # (I, n_sub, 4, 3, 3)
    m_piece = np.einsum("iqg,iqgjk->ijk", weights, mat_sn)                        # int C_n^s dt
    d_gimbal = schedule.gimbal(b) - schedule.gimbal(a)
    # One gimbal turns at a time and its axis in s is fixed meanwhile, so the turn
    # integrates exactly to that axis times the angle change (linear in the rates).
    turn = rate_bs_s_from_gimbal(schedule.gimbal(0.5 * (a + b)), d_gimbal)

    m_sample = np.add.reduceat(m_piece, first, axis=0)
    dth_fine = m_sample @ w_n + np.add.reduceat(turn, first, axis=0)
    dv_fine = m_sample @ f_n

    mat_sn0 = (mat_nb @ schedule.mat_bs(0.0)).T
    dth_coarse = np.broadcast_to(mat_sn0 @ w_n * dt, (tl.n_coarse, 3))
    dv_coarse = np.broadcast_to(mat_sn0 @ f_n * dt, (tl.n_coarse, 3))
    mat_bs_fine = schedule.mat_bs(edges)
    return IdealIncrements(
        timeline=tl,
        dtheta=np.concatenate([dth_coarse, dth_fine]),
        dvel=np.concatenate([dv_coarse, dv_fine]),
        mat_ns_fine=mat_nb @ mat_bs_fine,
        mat_bs_fine=mat_bs_fine)


def rotation_vector_increments(problem, schedule, times):
    """Rotation vectors of ``C_s^i(t_k)^T C_s^i(t_{k+1})`` between consecutive ``times``.

    An independent check of :func:`ideal_increments`: during dwells both agree exactly,
    during rotations they differ by the (tiny) coning of the sensed rate.

    Parameters
    ----------
    problem : Problem
        Site (Earth rate) and initial attitude.
    schedule : Schedule
        The IMU motion.
    times : array_like, shape (K + 1,)
        Fine-alignment times [s].

    Returns
    -------
    ndarray, shape (K, 3)
        [rad]
    """
    from ..rotation import rotvec_from_mat
    t = np.asarray(times, dtype=float)
    c_ns = problem.attitude.mat_nb @ schedule.mat_bs(t)
    w_n = problem.site.rate_n
    earth = mat_from_rotvec(w_n[None, :] * np.diff(t)[:, None])       # C_{n(k+1)}^{n(k)} seen from i
    rel = np.swapaxes(c_ns[:-1], -1, -2) @ earth @ c_ns[1:]
    return rotvec_from_mat(rel)


# -- IMU error model --------------------------------------------------------------------

def run_streams(seed, run):
    """The four generators of run ``run`` (constants, white noise, Gauss-Markov, measurement)."""
    return [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), p)))
            for p in range(4)]


@dataclass
class RunErrors:
    """IMU errors and initial conditions drawn for a chunk of ``R`` runs (SI).

    Attributes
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
    const_rngs : sequence of numpy.random.Generator
        One per run.
    enabled : bool
        False gives an error-free IMU (all constants zero; the initial-condition normals
        are still drawn).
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
    ideal : IdealIncrements
    errors : RunErrors
    white_rngs, markov_rngs : sequence of numpy.random.Generator
        One per run.
    enabled : bool
        False: error-free output (no noise, no quantisation).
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
