"""Kalman covariance (Riccati) prediction along a schedule.

The filter measures the velocity at ``alignment.measurement_rate``. The schedule's
time line (:meth:`schedopt.schedule.Schedule.phases`: dwells and the
constant-acceleration phases of every rotation) is cut at every measurement time and
phase boundary; a piece inside a rotation phase is cut further into equal sub-steps
of at most ``rotation_step`` seconds, on each of which ``F`` is frozen at the
sub-step's midpoint (local error third order in the sub-step); a dwell piece is one
sub-step with the dwell's own, constant ``F``, exact.

Structure used (checked on every matrix built). In every model of
:mod:`schedopt.errormodel` the sensor states are random constants and the white
noise drives only the velocity and attitude ``y``::

    F = [[A, B(t)], [0, 0]],   G Q G^T = [[Q_y, 0], [0, 0]],

with ``A`` and ``Q_y`` constant (the Earth-rate, gravity and transport terms; ARW and
VRW, since ``C_s^n C_s^n^T = I``) and only the coupling ``B`` into the sensor states
varying with the IMU orientation and rate. The transition over an interval of length
``L`` is then ``[[E(L), sum_s E(tau_s) Gamma(h_s) B_s], [0, I]]`` and its noise
``[[Q_y,d(L), 0], [0, 0]]``, where ``E(t) = exp(A t)``, ``Gamma(t) = int_0^t E``,
``h_s`` is the length of sub-step ``s`` and ``tau_s`` the time from its end to the
end of the interval: identical intervals share everything but ``B``, and one Van Loan
discretisation (:func:`schedopt.errormodel.discretize`, scaled Taylor form, equal to
the ``expm`` form :func:`schedopt.errormodel.discretize_exact` to rounding) per
distinct length serves the whole schedule.

The Riccati run (:func:`schedopt.kalman.riccati`) updates in the symmetric form
``P+ = P- - (H P-)^T S^-1 (H P-)``. Ideal (instantaneous) rotations have no
sub-steps: the IMU orientation jumps between two intervals.
"""

from dataclasses import dataclass

import numpy as np

from . import errormodel as em
from . import kalman
from .schedule import Phase, mat_bs_from_gimbal, rate_bs_s_from_gimbal
from .spec import SpecError

#: Largest sub-step inside rotations [s].
ROTATION_STEP = 0.05
#: Entries of the system matrices built at once for a batch of attitudes.
_F_BUDGET = 1 << 22


@dataclass
class CovarianceHistory:
    """Predicted filter covariance over the fine alignment.

    Parameters
    ----------
    times : ndarray (K,)
        Times after the start of the fine alignment [s]; ``times[0] == 0``.
    covariance : ndarray (K, n, n)
        Covariance after the update at each time [state units^2].
    states : tuple of str
        State names, in the order of the covariance rows.
    attitude_sigma : ndarray (K, 3)
        1-sigma of pitch, roll, heading errors [rad].
    """

    times: np.ndarray
    covariance: np.ndarray
    states: tuple
    attitude_sigma: np.ndarray

    @property
    def final(self):
        """Covariance at the end of the fine alignment (n, n) [SI^2]."""
        return self.covariance[-1]

    @property
    def sigma(self):
        """1-sigma of every state over time (K, n) [SI]."""
        return np.sqrt(np.maximum(np.diagonal(self.covariance, axis1=1, axis2=2), 0.0))

    @property
    def heading_sigma(self):
        """1-sigma of the heading error over time (K,) [rad]."""
        return self.attitude_sigma[:, 2]

    def normalized(self, p0=None):
        """Normalised covariance ``P0^-1/2 P P0^-1/2`` over time (K, n, n) [-] (Ham & Brown).

        ``p0`` defaults to ``covariance[0]``; only its diagonal is used. A state of zero
        prior variance is known exactly and keeps zero covariance; its entries are 0.

        Parameters
        ----------
        p0 : ndarray (n, n), optional
            Prior covariance [state units^2].

        Returns
        -------
        ndarray (K, n, n)
            ``P_ij / sqrt(P0_ii P0_jj)`` at every time [-].
        """
        d = np.sqrt(np.diag(self.covariance[0] if p0 is None else p0))
        inv = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
        return self.covariance * np.outer(inv, inv)


@dataclass
class Intervals:
    """Discretised measurement intervals of a schedule.

    Parameters
    ----------
    times : ndarray (K,)
        End time of every interval [s] (the start of the first is 0).
    phi : ndarray (K, n, n)
        Transition matrix over each interval [state units per state unit].
    qd : ndarray (K, n, n)
        Discrete process-noise covariance of each interval [state units^2].
    update : ndarray (K,) of bool
        True where a measurement is taken at the end of the interval (false only for
        a final partial interval) [-].
    repeat : ndarray (K,) of int, optional
        How many identical consecutive intervals each one stands for (None: one each);
        ``times`` then holds the end of each entry's last interval (:func:`final_intervals`)
        [intervals].
    """

    times: np.ndarray
    phi: np.ndarray
    qd: np.ndarray
    update: np.ndarray
    repeat: np.ndarray = None


#: Order of the Taylor series of :func:`errormodel.discretize` at the Taylor steps of
#: :func:`taylor_squarings` (at most 1/16 s). The model's large entries (``g`` from tilt into
#: velocity, the turn rate into the scale-factor and misalignment couplings) form a
#: nilpotent chain, and what feeds back (Earth rate, Schuler rate, Gauss-Markov
#: correlation times of seconds and more) is slow: on the models of every shipped problem
#: the 5th-order series already equals ``expm`` to rounding at 1/16 s, the 4th is 1e-11
#: off (checked against :func:`errormodel.discretize_exact` in the tests). The 6th costs
#: 18 matrix products per sub-step where the 10th costs 30.
TAYLOR_ORDER = 6


def taylor_squarings(h):
    """Squarings that keep the Taylor step of :func:`errormodel.discretize` at most 1/16 s
    (where the series of order :data:`TAYLOR_ORDER` is exact to rounding).

    Parameters
    ----------
    h : array_like
        Step lengths [s].

    Returns
    -------
    ndarray of int
        Squarings of each step [-].
    """
    return np.maximum(0, np.ceil(np.log2(np.maximum(h, 1e-300) * 16.0))).astype(int)


_MEMO = {}


def _memo(key, make):
    """``make()`` once per key: model blocks and Jacobians depend only on the site and IMU,
    which a designer or a study evaluates for many schedules."""
    if key not in _MEMO:
        if len(_MEMO) > 256:
            _MEMO.clear()
        value = make()
        for a in value if isinstance(value, tuple) else (value,):
            if isinstance(a, np.ndarray):
                a.setflags(write=False)       # shared by every caller
        _MEMO[key] = value
    return _MEMO[key]


def _structure(c):
    """Constant blocks ``A`` (ny, ny), ``Q_y`` (ny, ny) and ``ny`` of the model (module docstring);
    ``None`` for a model whose sensor states have dynamics or noise (Gauss-Markov states)."""
    def make():
        ny = em.IDX_PHI.stop
        f = em.system_matrix(c, np.eye(3))
        q = em.noise_matrix(c, np.eye(3))
        if np.any(f[ny:]) or np.any(q[ny:]) or np.any(q[:, ny:]):
            return None
        return f[:ny, :ny], q[:ny, :ny], ny
    key = ("structure", c.states, c.rate_ie_n.tobytes(), c.force_n.tobytes(), c.r_m, c.r_n, c.tan_lat,
           c.arw, c.vrw)
    return _memo(key, make)


def _euler_jacobian(mat_nb):
    mat_nb = np.asarray(mat_nb, dtype=float)
    return _memo(("jacobian", mat_nb.tobytes()), lambda: em.euler_error_jacobian(mat_nb))


def _unique_lengths(values, rtol=1e-14):
    """Distinct values (ascending) and the index of each value's representative.

    Lengths that differ only by rounding (``k dt - (k - 1) dt``) share one
    discretisation; ``Gamma(h)`` is proportional to ``h``, so the representative must
    agree to a relative ``rtol``, not to an absolute time.
    """
    order = np.argsort(values, kind="stable")
    v = values[order]
    new = np.concatenate([[True], np.diff(v) > rtol * v[1:]])
    group = np.cumsum(new) - 1
    inv = np.empty(len(values), dtype=int)
    inv[order] = group
    return v[new], inv


class Grid:
    """The time line cut into frozen-``F`` sub-steps for a set of interval end times.

    Parameters
    ----------
    c : ModelConstants
    schedule : Schedule
    times : array_like (K,)
        Strictly increasing interval end times [s] (the first interval starts at 0);
        past the schedule's end the last position holds.
    rotation_step : float
        Largest sub-step inside rotations [s].

    Attributes
    ----------
    times : ndarray (K,)
        Interval end times [s].
    sub_interval : ndarray (S,) of int
        Interval of every sub-step (non-decreasing: sub-steps are in time order).
    sub_start, sub_length : ndarray (S,)
        Start [s] and length [s] of every sub-step.
    sub_rotation : ndarray (S,) of bool
        True for the sub-steps inside a rotation phase.
    gimbal, gimbal_rate : ndarray (S, 3)
        Gimbal angles [rad] and rates [rad/s] at which ``F`` is frozen on each sub-step
        (the midpoint; a dwell's own angles).
    """

    def __init__(self, c, schedule, times, rotation_step=ROTATION_STEP):
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or not len(times) or times[0] <= 1e-9 or np.any(np.diff(times) <= 1e-9):
            raise ValueError("interval end times must be positive and strictly increasing (by more than 1 ns)")
        phases = schedule.phases()
        if not phases:
            raise SpecError("dwells", "the schedule has zero duration; give at least one dwell > 0 s")
        last = schedule.positions[-1]
        phases.append(Phase("dwell", schedule.n_positions - 1, schedule.total, np.inf, last.axis,
                            schedule.gimbal_angles[-1].copy(), 0.0, 0.0))
        ends = np.array([ph.end for ph in phases])
        t_end = float(times[-1])
        # Phase boundaries within rounding of a measurement time are that time.
        inner = ends[:-1][ends[:-1] < t_end - 1e-9]
        if len(inner):
            inner = inner[np.min(np.abs(inner[:, None] - times[None, :]), axis=1) > 1e-9]
        cuts = np.unique(np.concatenate([[0.0], times, inner]))
        cuts = cuts[np.concatenate([[True], np.diff(cuts) > 1e-9])]
        a, b = cuts[:-1], cuts[1:]
        phase = np.searchsorted(ends, 0.5 * (a + b))
        rot = np.array([ph.rotation for ph in phases], dtype=bool)[phase]
        m = np.where(rot, np.maximum(1, np.ceil((b - a) / rotation_step - 1e-9)), 1).astype(int)
        piece = np.repeat(np.arange(len(a)), m)
        j = np.arange(piece.size) - np.repeat(np.cumsum(m) - m, m)
        h = ((b - a) / m)[piece]
        owner = np.searchsorted(times, b - 1e-9)
        self.times = times
        self.sub_interval = owner[piece]
        self.sub_start = a[piece] + j * h
        self.sub_length = h
        self.sub_rotation = rot[piece]
        # Sub-step s of piece p reaches the interval end after m_p - 1 - j_s further
        # sub-steps and the remainder r_p from the piece's end.
        self._piece = piece
        self._power = m[piece] - 1 - j
        self._piece_length = (b - a) / m
        self._piece_rest = times[owner] - b
        mid = self.sub_start + 0.5 * h
        sub_phase = phase[piece]
        self.gimbal = np.empty((piece.size, 3))
        self.gimbal_rate = np.zeros((piece.size, 3))
        for i in np.unique(sub_phase):
            sel = sub_phase == i
            ph = phases[i]
            if ph.rotation:
                self.gimbal[sel] = ph.gimbal_at(mid[sel])
                self.gimbal_rate[sel] = ph.gimbal_rate_at(mid[sel])
            else:
                self.gimbal[sel] = ph.gimbal
        # Sub-steps of one dwell share their coupling: one row of F per dwell.
        key = np.where(self.sub_rotation, np.arange(piece.size) + len(phases), sub_phase)
        _, first, self._row = np.unique(key, return_index=True, return_inverse=True)
        self._row_sub = first
        self._offsets = np.searchsorted(self.sub_interval, np.arange(len(times)))
        self._tables(c)

    def _tables(self, c):
        """The factors of ``E(r_p) E(h_p)^i Gamma(h_p)`` per sub-step; ``E(L)``, ``Q_y,d(L)`` per interval."""
        self.c = c
        structure = _structure(c)
        self._general = structure is None
        if self._general:
            return
        self._a, q_y, ny = structure
        self._ny = ny
        lengths = np.diff(np.concatenate([[0.0], self.times]))
        values = np.concatenate([self._piece_length, np.maximum(self._piece_rest, 0.0), lengths])
        uniq, inv = _unique_lengths(values)
        f_aug = np.zeros((2 * ny, 2 * ny))
        f_aug[:ny, :ny] = self._a
        f_aug[:ny, ny:] = np.eye(ny)
        q_aug = np.zeros((2 * ny, 2 * ny))
        q_aug[:ny, :ny] = q_y
        e = np.empty((len(uniq), ny, ny))
        gam = np.empty((len(uniq), ny, ny))
        qyd = np.empty((len(uniq), ny, ny))
        # exp([[A, I], [0, 0]] t) = [[E(t), Gamma(t)], [0, I]]; its noise is Q_y,d(t). All
        # lengths in one batch, with the squarings of the longest: a shorter one's Taylor
        # step is then shorter than it need be, which costs less than a batch of its own.
        p_aug, q_d = em.discretize(f_aug, q_aug, uniq[:, None, None], order=TAYLOR_ORDER,
                                   squarings=int(taylor_squarings(uniq).max()))
        e[:], gam[:], qyd[:] = p_aug[:, :ny, :ny], p_aug[:, :ny, ny:], q_d[:, :ny, :ny]
        n_p = len(self._piece_length)
        i_h, i_rest, i_len = inv[:n_p], inv[n_p:2 * n_p], inv[2 * n_p:]
        # E(h)^i Gamma(h) for every sub-step length h and power i the pieces need.
        hs, i_hp = np.unique(i_h, return_inverse=True)
        powers = np.empty((len(hs), int(self._power.max()) + 1, ny, ny))
        powers[:, 0] = gam[hs]
        step, done = e[hs], 1            # E(h)^done; the powers below `done` are filled
        while done < powers.shape[1]:
            more = min(done, powers.shape[1] - done)
            powers[:, done:done + more] = step[:, None] @ powers[:, :more]
            step, done = step @ step, done + more
        # The matrices of a sub-step (E(r_p) E(h_p)^i Gamma(h_p)) and of an interval (E(L),
        # Q_y,d(L)) are taken from these tables when it is asked for (transitions): the
        # final-only prediction asks for a few intervals of many.
        self._e_tab, self._powers, self._rest, self._hp, self._len = e, powers, i_rest, i_hp, i_len
        self._qd_tab = 0.5 * (qyd + np.swapaxes(qyd, -1, -2))

    def _select(self, interval):
        """Intervals ``ks``, their sub-steps (time order) and where each one's start among them."""
        if interval is None:
            return np.arange(len(self.times)), slice(None), self._offsets
        ks = np.atleast_1d(np.asarray(interval, dtype=int))
        ends = np.append(self._offsets[1:], len(self.sub_length))
        counts = ends[ks] - self._offsets[ks]
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return ks, np.repeat(self._offsets[ks] - starts, counts) + np.arange(counts.sum()), starts

    def alike_runs(self, update, shortest=1):
        """Runs of consecutive intervals that are the same interval, to the rounding of time.

        Intervals of one dwell that each hold one sub-step of equal length (to
        :data:`schedopt.kalman.SAME_RTOL`; ``t_k - t_(k-1)`` rounds differently at
        different ``t``) and end alike (``update``) have the same transition and noise.

        Parameters
        ----------
        update : array (K,) of bool
            Whether each interval ends with a measurement [-].
        shortest : int
            Shortest run returned [intervals].

        Returns
        -------
        list of (int, int)
            ``(first, end)`` interval indices of each run, ``end`` exclusive.
        """
        k = len(self.times)
        count = np.diff(np.append(self._offsets, len(self.sub_length)))
        row = self._row[np.minimum(self._offsets, len(self.sub_length) - 1)]
        lengths = np.diff(np.concatenate([[0.0], self.times]))
        update = np.asarray(update, dtype=bool)
        same = np.zeros(k, dtype=bool)
        same[1:] = ((count[1:] == 1) & (count[:-1] == 1) & (row[1:] == row[:-1]) & (update[1:] == update[:-1])
                    & (np.abs(lengths[1:] - lengths[:-1]) <= kalman.SAME_RTOL * lengths[1:]))
        return kalman.run_bounds(same, shortest)

    def transitions(self, mat_nb, interval=None):
        """Transition and noise matrices of the intervals for a body attitude.

        Parameters
        ----------
        mat_nb : array (..., 3, 3)
            Attitude ``C_b^n``; batch dimensions (runs) give one transition each [-].
        interval : int or array of int, optional
            Only this interval, or these (increasing) intervals (default: all) [-].

        Returns
        -------
        phi : ndarray (..., K, n, n)
            Transition matrices (``K = 1`` for one interval) [state units per state unit].
        qd : ndarray (K, n, n)
            Discrete process-noise covariances [SI^2] (independent of the attitude).
        """
        if self._general:
            return self._general_transitions(mat_nb, interval)
        c, ny, n = self.c, self._ny, self.c.n_states
        ks, subs, starts = self._select(interval)
        rows, local = np.unique(self._row[subs], return_inverse=True)
        g = self._row_sub[rows]
        mat_bs = mat_bs_from_gimbal(self.gimbal[g])
        if c.extended:
            w = rate_bs_s_from_gimbal(self.gimbal[g], self.gimbal_rate[g])
            w = (w[:, 0], w[:, 1], w[:, 2])
        else:
            w = (0.0, 0.0, 0.0)       # the turn rate acts only through scale factor and misalignment
        piece = self._piece[subs]
        m_sub = self._e_tab[self._rest[piece]] @ self._powers[self._hp[piece], self._power[subs]]
        mat_nb = np.asarray(mat_nb, dtype=float)
        batch = mat_nb.shape[:-2]
        runs = mat_nb.reshape((-1, 3, 3))
        # Runs in groups, so that F of every run and sub-step row stays within ~32 MB.
        group = max(1, _F_BUDGET // (len(rows) * n * n))
        yb = np.empty((len(runs), len(ks), ny, n - ny))
        for r0 in range(0, len(runs), group):
            f = em.system_matrix(c, runs[r0:r0 + group, None] @ mat_bs, w)
            if np.any(f[..., ny:, :]) or np.any(f[..., :ny, :ny] != self._a):
                raise ValueError("the system matrix does not have the structure the discretisation relies on")
            yb[r0:r0 + group] = np.add.reduceat(m_sub @ f[:, local, :ny, ny:], starts, axis=1)
        yb = yb.reshape(batch + yb.shape[1:])
        phi = np.zeros(yb.shape[:-2] + (n, n))
        phi[..., :ny, :ny] = self._e_tab[self._len[ks]]
        phi[..., :ny, ny:] = yb
        phi[..., ny:, ny:] = np.eye(n - ny)
        qd = np.zeros((len(ks), n, n))
        qd[:, :ny, :ny] = self._qd_tab[self._len[ks]]
        return phi, qd


    def _general_transitions(self, mat_nb, interval=None):
        """Transitions of a model without the block structure (sensor states with dynamics and
        noise, e.g. Gauss-Markov biases): a Van Loan discretisation of every distinct
        sub-step (on the blocks where the model is triangular,
        :func:`schedopt.errormodel.discretize_triangular`), composed in time order within
        each interval."""
        c, n = self.c, self.c.n_states
        ks, subs, _ = self._select(interval)
        if interval is None:
            subs = np.arange(len(self.sub_length))
        mat_nb = np.asarray(mat_nb, dtype=float)
        batch = mat_nb.shape[:-2]
        # The sub-steps of one dwell share F and Q (one row, self._row); those of equal
        # length share their discretisation, which is computed once.
        _, first, same = np.unique(np.stack([self._row[subs], self.sub_length[subs]], axis=1), axis=0,
                                   return_index=True, return_inverse=True)
        uni = subs[first]
        c_ns = mat_nb.reshape((-1, 1, 3, 3)) @ mat_bs_from_gimbal(self.gimbal[uni])
        w = rate_bs_s_from_gimbal(self.gimbal[uni], self.gimbal_rate[uni])
        f = em.system_matrix(c, c_ns, (w[:, 0], w[:, 1], w[:, 2]))
        q = em.noise_matrix(c, c_ns[0])
        h = self.sub_length[uni][:, None, None]
        sq = taylor_squarings(self.sub_length[uni])
        p_u = np.empty(f.shape)
        q_u = np.empty(f.shape[1:])
        # Gauss-Markov sensor states keep the model block triangular with a diagonal
        # sensor block: the series then runs on the blocks (the same terms, to rounding).
        ny = em.IDX_PHI.stop
        if em.triangular(f, q, ny):
            def series(f_k, q_k, h_k, squarings):
                return em.discretize_triangular(f_k, q_k, h_k, ny, order=TAYLOR_ORDER, squarings=squarings)
        else:
            def series(f_k, q_k, h_k, squarings):
                return em.discretize(f_k, q_k, h_k, order=TAYLOR_ORDER, squarings=squarings)
        for k in np.unique(sq):
            sel = sq == k
            p_u[:, sel], qd = series(f[:, sel], q[sel], h[sel], int(k))
            q_u[sel] = qd[0] if qd.ndim == 4 else qd
        same = same.ravel()
        # Sub-steps run in time order, so interval k owns the contiguous ones from start[k];
        # the m-th sub-step of every interval that has one is applied in one batched step.
        owner = self.sub_interval[subs]
        start = np.searchsorted(owner, ks)
        count = np.searchsorted(owner, ks, side="right") - start
        # Every interval has at least one sub-step; the first starts from the identity and
        # from zero noise, so it is taken as it is (the products with I and 0 are exact).
        j = same[start]
        acc = p_u[:, j]
        noise = q_u[j]
        for m in range(1, int(count.max(initial=0))):
            live = np.flatnonzero(count > m)
            j = same[start[live] + m]
            p_j = p_u[:, j]
            acc[:, live] = p_j @ acc[:, live]
            # The noise is that of the first attitude of the batch: through the coupling of
            # noisy sensor states it depends on the attitude, here by the small differences
            # between the runs' navigated attitudes only.
            noise[live] = p_j[0] @ noise[live] @ np.swapaxes(p_j[0], -1, -2) + q_u[j]
        phi = acc
        qd = 0.5 * (noise + np.swapaxes(noise, -1, -2))
        return phi.reshape(batch + phi.shape[1:]), qd


def _measurement_times(schedule, dt):
    """Interval ends ``dt, 2 dt, ...`` and the schedule's end, and whether each is measured."""
    total = schedule.total
    if total <= 0:
        raise SpecError("dwells", "the schedule has zero duration; give at least one dwell > 0 s")
    n_meas = int(np.floor(total / dt + 1e-9))
    times = dt * np.arange(1, n_meas + 1)
    if total - (times[-1] if n_meas else 0.0) > 1e-9:
        times = np.append(times, total)
    return times, np.abs(times / dt - np.round(times / dt)) < 1e-9


def intervals(c, schedule, mat_nb, dt, rotation_step=ROTATION_STEP, times=None, update=None):
    """Discretise a schedule into measurement intervals.

    Parameters
    ----------
    c : ModelConstants
    schedule : Schedule
    mat_nb : ndarray (3, 3)
        Attitude ``C_b^n`` [-].
    dt : float
        Measurement interval [s]: intervals end at ``dt, 2 dt, ...`` and at the end of
        the schedule. Ignored when ``times`` is given.
    rotation_step : float
        Largest sub-step inside rotations [s].
    times : array_like (K,), optional
        Explicit increasing interval end times [s] (e.g. measurements on the IMU
        sample grid); past the schedule's end the last position holds.
    update : array_like (K,) of bool, optional
        Whether each explicit interval ends with a measurement (default all) [-].

    Returns
    -------
    Intervals
    """
    if times is None:
        times, update = _measurement_times(schedule, dt)
    else:
        times = np.asarray(times, dtype=float)
        update = np.ones(len(times), dtype=bool) if update is None else np.asarray(update, dtype=bool)
    phi, qd = Grid(c, schedule, times, rotation_step).transitions(mat_nb)
    return Intervals(times, phi, qd, update)


def measurement_intervals(problem, schedule, states=None, rotation_step=ROTATION_STEP):
    """The schedule discretised at the problem's measurement rate, as the filter sees it.

    The discretisation of the full prediction (:func:`predict`); the final covariance
    and the Fisher information (:func:`schedopt.observability.fisher_information`) are
    made of :func:`final_intervals`, which gives each run of identical intervals once.

    Parameters
    ----------
    problem : Problem
        Its error model, attitude and ``alignment.measurement_rate`` [Hz].
    schedule : Schedule
        The schedule.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    rotation_step : float
        Largest sub-step inside rotations [s].

    Returns
    -------
    Intervals
        Intervals ending at ``dt, 2 dt, ...`` (``dt = 1 / measurement_rate``) and at the
        schedule's end.
    """
    c = em.constants(problem, states)
    return intervals(c, schedule, problem.attitude.mat_nb, 1.0 / problem.alignment.measurement_rate, rotation_step)


def final_intervals(problem, schedule, states=None, rotation_step=ROTATION_STEP):
    """The measurement intervals of :func:`measurement_intervals` with each run of identical
    ones given once, with its length.

    Runs of at least :data:`schedopt.kalman.DOUBLING_RUN` consecutive intervals that are
    the same to the rounding of time (:meth:`Grid.alike_runs`: the intervals of a dwell at
    a fast measurement rate) are discretised once; the rest (rotations, short dwells) one
    by one. What the final covariance (:func:`predict` with ``final_only``) and the Fisher
    information (:func:`schedopt.observability.fisher_information`) are made of, at a
    cost that grows with the number of runs, not of measurements.

    Parameters
    ----------
    problem : Problem
        Its error model, attitude and ``alignment.measurement_rate`` [Hz].
    schedule : Schedule
        The schedule.
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    rotation_step : float
        Largest sub-step inside rotations [s].

    Returns
    -------
    Intervals
        With ``repeat``: entry ``i`` is ``repeat[i]`` intervals, ending at ``times[i]``.
    """
    c = em.constants(problem, states)
    ends, update = _measurement_times(schedule, 1.0 / problem.alignment.measurement_rate)
    grid = Grid(c, schedule, ends, rotation_step)
    idx, repeat = kalman.compress(grid.alike_runs(update, kalman.DOUBLING_RUN), len(ends))
    phi, qd = grid.transitions(problem.attitude.mat_nb, interval=None if len(idx) == len(ends) else idx)
    return Intervals(ends[idx + repeat - 1], phi, qd, update[idx], repeat)


def predict(problem, schedule, states=None, rotation_step=ROTATION_STEP, p0=None, final_only=False, steps=None):
    """Propagate the filter covariance along a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).
    rotation_step : float
        Largest sub-step inside rotations [s].
    p0 : ndarray (n, n), optional
        Initial covariance (default :func:`schedopt.errormodel.initial_covariance`) [state units^2].
    final_only : bool
        Only the start and the end: the history holds ``t = 0`` and the schedule's end,
        computed by :func:`schedopt.kalman.riccati_final` on :func:`final_intervals`
        (long dwells at a fast measurement rate by doubling; the same final covariance
        to rounding).
    steps : Intervals, optional
        :func:`measurement_intervals` (the full history) or :func:`final_intervals`
        (only the start and the end, as ``final_only``) of the same problem, schedule,
        states and ``rotation_step``, made already (default: made here).

    Returns
    -------
    CovarianceHistory
    """
    c = em.constants(problem, states)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c) if p0 is None else np.array(p0, dtype=float)
    r = em.measurement_noise(problem)
    h = em.measurement_matrix(c)
    if steps is None:
        steps = (final_intervals if final_only else measurement_intervals)(problem, schedule, states, rotation_step)
    elif final_only and steps.repeat is None:
        raise ValueError("steps are the full discretisation; final_only takes final_intervals")
    if steps.repeat is not None:
        times = np.array([0.0, steps.times[-1]])
        covs = np.stack([p, kalman.riccati_final(p, steps.phi, steps.qd, h, r, steps.update, repeat=steps.repeat)])
    else:
        times = np.concatenate([[0.0], steps.times])
        covs, _ = kalman.riccati(p, steps.phi, steps.qd, h, r, steps.update)
    sig = kalman.attitude_sigma(covs, _euler_jacobian(mat_nb))
    return CovarianceHistory(times, covs, c.states, sig)


def predicted_attitude_sigma(problem, schedule, states=None):
    """Final predicted 1-sigma of (pitch, roll, heading) [rad], shape (3,).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default: the problem's).

    Returns
    -------
    ndarray (3,)
        1-sigma of the pitch, roll and heading errors at the end of the schedule [rad]
        (:func:`predict`).
    """
    return predict(problem, schedule, states, final_only=True).attitude_sigma[-1]
