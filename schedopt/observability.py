"""Observability of the alignment error model along a schedule.

Four views of the same question, all in *scaled* state coordinates ``y = D^-1 x``
with ``D = diag(sqrt(diag(P0)))`` the prior 1-sigma after coarse alignment, so
that a unit in every coordinate means "one prior sigma" and states of very
different magnitude (velocity in m/s, drift in rad/s) become comparable:

1. **Piece-wise constant observability matrices** (Goshen-Meskin & Bar-Itzhack,
   1992). Every dwell ``j`` is a segment with constant ``F_j`` and duration
   ``tau_j``; its local matrix is ``O_j = [H; H F_j; ...; H F_j^(n-1)]``. The total
   matrix stacks ``O_j Phi_(j-1) ... Phi_1`` (TOM), the stripped matrix stacks the
   bare ``O_j`` (SOM). ``Phi_j`` is the exact transition from the start of segment
   ``j`` to the start of segment ``j + 1``, rotation included (midpoint sub-steps
   of at most :data:`schedopt.covariance.ROTATION_STEP`). By default
   (``rotations="segment"``) every rotation is also a short segment of its own,
   with ``F`` frozen at mid-rotation (orientation and rate), so that the velocity
   measured while turning counts; with ``rotations="transition"`` a rotation adds
   no rows and acts only through its transition matrix. The default agrees with the
   rank of the sampled Gramian (item 3) on every schedule of the test suite; the
   other choice can miss directions that only the rotation rate excites (gyro
   scale factor along the rotation axis), which then appear some 1e-13 s_max weak.

   Row block ``k`` of segment ``j`` is multiplied by ``tau_j^k / (k! sigma_v)``
   (``sigma_v``: velocity measurement 1-sigma), so the rows are the Taylor terms of
   the velocity signature built up over the segment, in units of measurement sigma.
   With both scalings a singular value reads "measurement sigmas of velocity
   signature per prior sigma of state", independent of the state units.

   Rank tolerance: a singular value counts when it exceeds ``RANK_RTOL * s_max``.
   Round-off puts exactly unobservable directions below about ``1e-16 s_max``
   (every entry carries a relative error of a few eps); the weakest physically
   observable directions of static alignment (the drift along the rotation axis
   seen through the Earth rate, the third derivative of velocity; scale factors
   excited by a rotation) sit above ``1e-7 s_max`` for the schedules of interest.
   ``RANK_RTOL = 1e-12`` lies between, with four orders of margin on either side.

2. **SVD observability degree** (Cheng, Wan & Zhong, 1997) of the TOM:
   singular values ``s_i``, right-singular vectors ``v_i`` (columns), the state
   that dominates each ``v_i`` (largest ``|v_i|`` component), and per state ``k``
   the degree ``s_i(k) / s_max`` where ``i(k)`` is the singular vector in which
   state ``k`` has its largest component. Degrees lie in [0, 1]: 1 for the best
   observed direction, 0 (to round-off) for an unobservable state.

3. **Observability Gramian / Fisher information** over the measurement times
   ``t_k`` of the fine alignment (process noise ignored), in scaled coordinates::

       I = I_prior + sum_k D Phi(t_k, 0)^T H^T R^-1 H Phi(t_k, 0) D,   I_prior = 1

   with its log-determinant and eigen-decomposition. It is the information about
   the *initial* state ``x(0)``; without process noise the Riccati covariance at the
   end is ``Phi(T, 0) D I^-1 D Phi(T, 0)^T``. The Gramian's rank is taken from the
   SVD of its square root with the same tolerance as the TOM: the stacked rows, folded
   by orthogonal factorisations into a triangular factor (:func:`information_root`;
   the measurements of a long dwell at a fast rate are folded by doubling).

4. **Covariance degree** (Ham & Brown, 1983) from the Riccati prediction of
   :func:`schedopt.covariance.predict`: the normalised covariance
   ``P~ = D^-1 P D^-1``, its eigenvalues, and per state ``1 - P~_kk`` (the fraction
   of the prior variance removed by the alignment, clipped to [0, 1]).

Rank says whether a direction is observable at all, not whether the alignment
learns it: the drift along a rotation axis is observable in theory (through the
Earth rate, at the third derivative of velocity) yet keeps almost all its prior
uncertainty in minutes. A state whose predicted 1-sigma falls by less than
:data:`PRACTICAL_FRACTION` of its prior 1-sigma over the alignment is reported as
*practically unobservable*.

Estimated states: a state whose prior variance is zero (an error source the problem
declares absent) is known exactly and is left out of every matrix here; it is
listed in ``not_estimated``.
"""

from dataclasses import dataclass, field
import numpy as np

from . import covariance as cov
from . import errormodel as em
from . import kalman
from .schedule import mat_bs_from_gimbal, rate_bs_s_from_gimbal
from .spec import SpecError

#: Relative rank tolerance of the scaled observability matrices (see module docstring).
RANK_RTOL = 1e-12
#: Coefficients below this (relative to the largest) are dropped from the reported
#: unobservable directions.
DIRECTION_CUTOFF = 1e-3
ROTATION_MODES = ("segment", "transition")
#: A state whose predicted 1-sigma at the end of the alignment is above ``1 - PRACTICAL_FRACTION``
#: of its prior 1-sigma is practically unobservable (the alignment removes less than 10 %).
PRACTICAL_FRACTION = 0.1


@dataclass
class FisherInformation:
    """Fisher information (observability Gramian plus prior) in scaled coordinates.

    ``n`` counts the estimated states (:func:`schedopt.errormodel.estimated`).

    Parameters
    ----------
    matrix : ndarray (n, n)
        ``I`` [1 / prior-sigma^2].
    eigenvalues : ndarray (n,)
        Ascending eigenvalues of ``I``, ``1 + s_i^2`` with ``s_i`` the
        ``gramian_singular_values`` [1 / prior-sigma^2].
    eigenvectors : ndarray (n, n)
        Matching unit eigenvectors (columns): the right-singular vectors of the
        Gramian's square root [-].
    logdet : float
        ``log det I = sum log(1 + s_i^2)`` [-]; 0 when the measurements add nothing to
        the prior.
    states : tuple of str
        Names of the estimated states, in the order of the rows.
    gramian_singular_values : ndarray (n,)
        Singular values of the square root of the Gramian (the stacked scaled rows
        ``sigma_v^-1 H Phi(t_k, 0) D``), descending [1 / prior-sigma]; their squares are
        the Gramian's eigenvalues.
    transition : ndarray (n, n)
        ``Phi(T, 0)`` over the whole schedule [SI: state units per state unit], to carry
        the information about ``x(0)`` to the end: ``P(T) = Phi D I^-1 D Phi'`` without
        process noise.
        Over all the model's states, estimated or not.
    """

    matrix: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    logdet: float
    states: tuple
    gramian_singular_values: np.ndarray = None
    transition: np.ndarray = field(default=None, repr=False)

    @property
    def gramian_rank(self):
        """Numerical rank of the Gramian with the tolerance of :data:`RANK_RTOL`."""
        s = self.gramian_singular_values
        return int(np.sum(s > RANK_RTOL * s[0])) if s[0] > 0 else 0

    @property
    def posterior_sigma(self):
        """Noise-free posterior 1-sigma of every initial state in prior sigmas, ``sqrt(diag(I^-1))``, (n,)."""
        return np.sqrt((self.eigenvectors ** 2) @ (1.0 / self.eigenvalues))

    def to_dict(self):
        """JSON-ready summary.

        Returns
        -------
        dict
            ``logdet``, ``eigenvalues``, ``gramian_rank`` and ``posterior_sigma_scaled``
            (``{state: sigma}`` in prior sigmas).
        """
        return {"logdet": float(self.logdet), "eigenvalues": [float(x) for x in self.eigenvalues],
                "gramian_rank": self.gramian_rank,
                "posterior_sigma_scaled": {s: float(v) for s, v in zip(self.states, self.posterior_sigma)}}


@dataclass
class ObservabilityResult:
    """Observability of one schedule (scaled coordinates, see the module docstring).

    Parameters
    ----------
    rank : int
        Numerical rank of the total observability matrix (TOM).
    stripped_rank : int
        Numerical rank of the stripped observability matrix (SOM).
    n_states : int
        Number ``n`` of estimated states (the model's states less ``not_estimated``).
    states : tuple of str
        Names of the estimated states.
    degrees : ndarray (n,)
        SVD observability degree of every state in [0, 1] (Cheng et al.) [-].
    singular_values : ndarray (n,)
        Singular values of the scaled TOM, descending [measurement sigma per prior sigma].
    right_vectors : ndarray (n, n)
        Right-singular vectors as columns, matching ``singular_values`` [-].
    dominant_state : list of str
        The state with the largest component in each right-singular vector.
    unobservable : list of dict
        Basis of the null space of the TOM, one ``{state: coefficient}`` per
        direction in scaled coordinates: each direction has coefficient 1 on its
        own pivot state and 0 on the pivots of the others; coefficients below
        :data:`DIRECTION_CUTOFF` are omitted.
    tolerance : float
        Absolute singular-value threshold used for the rank [measurement sigma per prior sigma].
    scale : ndarray (n,)
        Prior 1-sigma ``D`` of every state [SI].
    rotations : str
        How rotations enter the TOM (``"segment"`` or ``"transition"``).
    fisher : FisherInformation or None
        The Fisher information (None when not computed).
    covariance_degrees : ndarray (n,) or None
        Ham & Brown degree ``1 - P~_kk`` of every state in [0, 1] [-] (None without the
        covariance prediction).
    normalized_covariance_eigenvalues : ndarray (n,) or None
        Ascending eigenvalues of ``P~`` at the end of the alignment [-] (prior variances).
    practically_unobservable : list of str or None
        States whose predicted 1-sigma falls by less than :data:`PRACTICAL_FRACTION`
        of the prior over the alignment (None without the covariance prediction).
    not_estimated : tuple of str
        States of the model with zero prior variance, left out of the analysis.
    """

    rank: int
    stripped_rank: int
    n_states: int
    states: tuple
    degrees: np.ndarray
    singular_values: np.ndarray
    right_vectors: np.ndarray
    dominant_state: list
    unobservable: list
    tolerance: float
    scale: np.ndarray
    rotations: str = "segment"
    fisher: FisherInformation | None = None
    covariance_degrees: np.ndarray | None = None
    normalized_covariance_eigenvalues: np.ndarray | None = field(default=None, repr=False)
    practically_unobservable: list | None = None
    not_estimated: tuple = ()

    @property
    def observable(self):
        """True if the TOM has full rank."""
        return self.rank == self.n_states

    @property
    def min_degree(self):
        """Weakest SVD degree over all states [-]."""
        return float(np.min(self.degrees))

    def to_dict(self):
        """JSON-ready dictionary (plain floats, ints, strings).

        Returns
        -------
        dict
            Ranks, ``observable``, ``tolerance``, ``states`` (one ``{name, degree,
            prior_sigma_si}`` each, with ``covariance_degree`` when computed), singular
            values and vectors, ``dominant_state``, ``unobservable``, ``min_degree``,
            ``not_estimated``, and the covariance and Fisher results when present.
        """
        out = {
            "rank": int(self.rank), "stripped_rank": int(self.stripped_rank), "n_states": int(self.n_states),
            "observable": bool(self.observable), "rotations": self.rotations,
            "tolerance": float(self.tolerance),
            "states": [{"name": s, "degree": float(d), "prior_sigma_si": float(sc)}
                       for s, d, sc in zip(self.states, self.degrees, self.scale)],
            "singular_values": [float(x) for x in self.singular_values],
            "dominant_state": list(self.dominant_state),
            "right_vectors": [[float(x) for x in row] for row in self.right_vectors],
            "unobservable": [{k: float(v) for k, v in d.items()} for d in self.unobservable],
            "min_degree": self.min_degree,
            "not_estimated": list(self.not_estimated),
        }
        if self.practically_unobservable is not None:
            out["practically_unobservable"] = list(self.practically_unobservable)
            out["practical_fraction"] = PRACTICAL_FRACTION
        if self.covariance_degrees is not None:
            for item, d in zip(out["states"], self.covariance_degrees):
                item["covariance_degree"] = float(d)
            out["normalized_covariance_eigenvalues"] = [float(x) for x in self.normalized_covariance_eigenvalues]
        if self.fisher is not None:
            out["fisher"] = self.fisher.to_dict()
        return out


# -- segments -----------------------------------------------------------------------
def _spans(schedule):
    """Dwells and whole rotations as ``[kind, start [s], end [s], phases]`` from the phases."""
    spans = []
    for ph in schedule.phases():
        prev = spans[-1] if spans else None
        if ph.rotation and prev is not None and prev[0] == "rotation" and prev[3][-1].index == ph.index:
            prev[2] = ph.end
            prev[3].append(ph)
        else:
            spans.append(["rotation" if ph.rotation else "dwell", ph.start, ph.end, [ph]])
    return spans


def segments(problem, schedule, states=None, rotations="segment", rotation_step=cov.ROTATION_STEP):
    """The schedule as piece-wise constant segments.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"``.
    rotations : str
        ``"segment"`` (rotations are segments too, ``F`` at mid-rotation) or
        ``"transition"`` (rotations only propagate).
    rotation_step : float
        Largest sub-step of the rotation transition matrices [s].

    Returns
    -------
    list of (F (n, n) [1/s], tau [s], Phi (n, n), observed: bool)
        ``Phi`` carries the state from the start of the segment to the start of
        the next (the analysis core's discretisation, :func:`schedopt.covariance.intervals`,
        with the segment ends as interval ends); ``observed`` marks segments that
        contribute rows.
    """
    if rotations not in ROTATION_MODES:
        raise ValueError(f"rotations must be one of {ROTATION_MODES}, got {rotations!r}")
    spans = _spans(schedule)
    if not spans:
        return []
    c = em.constants(problem, states)
    mat_nb = problem.attitude.mat_nb
    steps = cov.intervals(c, schedule, mat_nb, None, rotation_step, times=[s[2] for s in spans])
    out = []
    for (kind, t0, t1, phases), phi in zip(spans, steps.phi):
        if kind == "dwell":
            f = em.system_matrix(c, mat_nb @ mat_bs_from_gimbal(phases[0].gimbal))
        else:
            mid = 0.5 * (t0 + t1)
            ph = next(p for p in phases if p.end >= mid)
            g, w = ph.gimbal_at(mid), ph.gimbal_rate_at(mid)
            f = em.system_matrix(c, mat_nb @ mat_bs_from_gimbal(g), rate_bs_s_from_gimbal(g, w))
        out.append((f, t1 - t0, phi, kind == "dwell" or rotations == "segment"))
    return out


def _local_block(f, tau, h, sigma_v, scale):
    """Scaled ``O_j`` (3 n, n): rows ``tau^k/k! H F^k / sigma_v``, columns times ``scale``."""
    n = f.shape[0]
    blocks = []
    m = np.eye(n)
    for k in range(n):
        if k:
            m = m @ f * (tau / k)
        blocks.append(h @ m)
    return np.vstack(blocks) * scale / sigma_v


def observability_matrices(problem, schedule, states=None, rotations="segment"):
    """Scaled total and stripped observability matrices.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"``, ``"scale_factor"`` or ``"misalignment"`` (default the problem's).
    rotations : str
        ``"segment"`` or ``"transition"`` (:func:`segments`).

    Returns
    -------
    tom, som : ndarray (3 n J, m)
        Total and stripped matrices of the ``J`` observed segments, in scaled
        coordinates (see the module docstring), over the ``m`` estimated states
        (:func:`schedopt.errormodel.estimated`) [measurement sigma per prior sigma].
    scale : ndarray (m,)
        Prior 1-sigma of the estimated states [SI].

    Raises
    ------
    SpecError
        If no segment of positive duration is observed.
    """
    c = em.constants(problem, states)
    p0 = em.initial_covariance(problem, c)
    keep = em.estimated(p0)
    scale = np.sqrt(np.diag(p0))
    h = em.measurement_matrix(c)
    sigma_v = problem.alignment.velocity_noise
    tom, som = [], []
    carry = np.eye(c.n_states)
    for f, tau, phi, observed in segments(problem, schedule, states, rotations):
        if observed:
            o = _local_block(f, tau, h, sigma_v, scale)
            som.append(o)
            # x(0) = D y(0): the scaled block is O_j Phi_(j-1) ... Phi_1 D.
            tom.append(_local_block(f, tau, h, sigma_v, 1.0) @ carry * scale)
        carry = phi @ carry
    if not tom:
        raise SpecError("dwells", "the schedule has no segment of positive duration to observe; "
                                  "give at least one dwell > 0 s")
    return np.vstack(tom)[:, keep], np.vstack(som)[:, keep], scale[keep]


def _rank(s):
    tol = RANK_RTOL * s[0] if s.size else 0.0
    return int(np.sum(s > tol)), tol


def _null_directions(vectors, names):
    """Readable basis of a null space given as columns (n, k)."""
    if vectors.shape[1] == 0:
        return []
    from scipy.linalg import qr
    basis = vectors.T  # (k, n)
    _, _, piv = qr(basis, pivoting=True, mode="economic")
    piv = piv[:basis.shape[0]]
    # Express each direction with unit weight on its own pivot state and none on
    # the other pivots: a canonical, sign-fixed basis independent of the SVD's choice.
    canon = np.linalg.solve(basis[:, piv], basis)
    out = []
    for row in canon:
        big = np.max(np.abs(row))
        items = sorted(((names[i], float(v)) for i, v in enumerate(row) if abs(v) >= DIRECTION_CUTOFF * big),
                       key=lambda kv: -abs(kv[1]))
        out.append(dict(items))
    return out


def _triangular(a):
    """The triangular factor ``R`` of ``a = Q R`` (``R' R = a' a``), (min(rows, n), n)."""
    return np.linalg.qr(a, mode="r")


def _run_root(phi, rows, length):
    """Root of the rows of ``length`` identical intervals, and their transition.

    The rows of the run are ``rows Phi^j`` for ``j = 1 .. length``; their triangular
    factor is built by doubling: the factor ``T_p`` of ``p`` intervals gives that of
    ``2 p`` as the factor of ``[T_p; T_p Phi^p]``, and the binary digits of ``length``
    join such blocks (``[T_a; T_p Phi^a]``). ``2 log2(length)`` factorisations of
    ``2 n x n`` matrices instead of ``length`` row blocks; the factor's product with
    itself is the rows' Gramian to rounding, and its singular values theirs (the
    factorisations are orthogonal: nothing is squared).

    Returns
    -------
    t : ndarray (<= n, n)
        ``T' T = sum_j Phi^j' rows' rows Phi^j``.
    power : ndarray (n, n)
        ``Phi^length``.
    """
    acc_t, acc_p = None, None
    cur_t, cur_p = _triangular(rows @ phi), phi
    k = int(length)
    while True:
        if k & 1:
            if acc_t is None:
                acc_t, acc_p = cur_t, cur_p
            else:
                acc_t, acc_p = _triangular(np.vstack([acc_t, cur_t @ acc_p])), cur_p @ acc_p
        k >>= 1
        if not k:
            return acc_t, acc_p
        cur_t, cur_p = _triangular(np.vstack([cur_t, cur_t @ cur_p])), cur_p @ cur_p


#: Stacked rows at which :func:`information_root` folds them into its triangular factor.
_FOLD_ROWS = 4096


def information_root(steps, rows):
    """Triangular square root of the information of measurements along a schedule.

    ``R' R = sum_k Phi(t_k, 0)' rows' rows Phi(t_k, 0)`` over the intervals ``k`` that end
    with a measurement, with ``Phi(t_k, 0)`` the transition from the start. Intervals
    given once stand for themselves, their transitions from the start multiplied out in
    one compiled loop (:func:`schedopt.kalman.transition_products`); a run of identical
    intervals (``steps.repeat``, :func:`schedopt.covariance.final_intervals`) by doubling
    (:func:`_run_root`). The rows are folded into ``R`` by orthogonal factorisations, so
    that the singular values of ``R`` are those of the stacked rows.

    Parameters
    ----------
    steps : Intervals
        :func:`schedopt.covariance.measurement_intervals` or
        :func:`schedopt.covariance.final_intervals` of a schedule.
    rows : ndarray (p, n)
        Measurement rows of one measurement (e.g. ``H``) [measurement units per state unit].

    Returns
    -------
    r : ndarray (<= n, n)
        The factor [measurement units per state unit at t = 0]; no rows when nothing is
        measured.
    transition : ndarray (n, n)
        ``Phi(T, 0)`` over all the intervals [state units per state unit].
    """
    n = rows.shape[1]
    k_all = len(steps.phi)
    repeat = np.ones(k_all, dtype=int) if steps.repeat is None else np.asarray(steps.repeat, dtype=int)
    update = np.asarray(steps.update, dtype=bool)
    carry = np.eye(n)
    r, blocks, count = np.zeros((0, n)), [], 0
    # Pieces: a stretch of intervals given once, or one run.
    runs = np.flatnonzero(repeat != 1)
    cuts = np.unique(np.concatenate([[0, k_all], runs, runs + 1]))
    for a, b in zip(cuts[:-1], cuts[1:]):
        if repeat[a] == 1:
            carries = kalman.transition_products(steps.phi[a:b]) @ carry
            block = (rows @ carries[update[a:b]]).reshape(-1, n)
            carry = carries[-1]
        elif update[a]:
            t, power = _run_root(steps.phi[a], rows, repeat[a])
            block, carry = t @ carry, power @ carry
        else:
            block, carry = None, np.linalg.matrix_power(steps.phi[a], int(repeat[a])) @ carry
        if block is not None and len(block):
            blocks.append(block)
            count += len(block)
        if count >= _FOLD_ROWS:
            r, blocks, count = _triangular(np.vstack([r] + blocks)), [], 0
    if blocks:
        r = _triangular(np.vstack([r] + blocks))
    return r, carry


def fisher_information(problem, schedule, states=None, rotation_step=cov.ROTATION_STEP, steps=None):
    """Fisher information of the velocity measurements plus the prior (scaled).

    The Gramian is formed from its triangular square root (:func:`information_root`).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
    rotation_step : float
        Largest sub-step inside rotations [s].
    steps : Intervals, optional
        :func:`schedopt.covariance.final_intervals` (or
        :func:`schedopt.covariance.measurement_intervals`, the same information to
        rounding) of the same problem, schedule, states and ``rotation_step``, made
        already (default: :func:`~schedopt.covariance.final_intervals`, made here).

    Returns
    -------
    FisherInformation
    """
    c = em.constants(problem, states)
    p0 = em.initial_covariance(problem, c)
    keep = em.estimated(p0)
    m = int(keep.sum())
    scale = np.sqrt(np.diag(p0))[keep]
    w = 1.0 / problem.alignment.velocity_noise ** 2
    if steps is None:
        steps = cov.final_intervals(problem, schedule, states, rotation_step)
    factor, transition = information_root(steps, em.measurement_matrix(c))
    root = factor[:, keep] * (scale * np.sqrt(w))
    info = np.eye(m) + root.T @ root
    info = 0.5 * (info + info.T)
    # The spectrum from the SVD of the square root, root = U S V^T: the Gramian is
    # V S^2 V^T and I = V (1 + S^2) V^T. Decomposing the formed matrices instead squares
    # the condition number: the Gramian's directions weaker than ~1e-8 s_max drown, and
    # the eigenvalues of I near the prior's 1 are off by about eps * s_max^2.
    if len(root):
        _, s, vt = np.linalg.svd(root, full_matrices=True)
    else:
        s, vt = np.zeros(0), np.eye(m)
    s = np.concatenate([s, np.zeros(m - s.size)])
    ev, evec = (1.0 + s ** 2)[::-1], vt[::-1].T
    names = tuple(n for n, k in zip(c.states, keep) if k)
    return FisherInformation(info, ev, evec, float(np.sum(np.log1p(s ** 2))), names, s, transition)


def _svd_degrees(s, v):
    """Per-state degree ``s_i(k) / s_max`` and the dominant state index per vector."""
    a = np.abs(v)
    per_state = np.argmax(a, axis=1)
    s_max = s[0] if s[0] > 0 else 1.0
    degrees = np.clip(s[per_state] / s_max, 0.0, 1.0)
    return degrees, np.argmax(a, axis=0)


def analyze(problem, schedule, states=None, *, rotations="segment", fisher=True, covariance=True,
            history=None, steps=None):
    """Observability analysis of a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    states : str, optional
        ``"basic"`` (12 states), ``"scale_factor"`` (18) or ``"misalignment"`` (30), default the problem's.
    rotations : str
        ``"segment"`` or ``"transition"`` (see the module docstring).
    fisher : bool
        Also compute the Fisher information.
    covariance : bool
        Also compute the Ham & Brown covariance degrees (uses the end of ``history`` if
        given, else of :func:`schedopt.covariance.predict` on ``steps``, or final-only
        without them).
    history : CovarianceHistory, optional
        A prediction already made for the same problem, schedule and states.
    steps : Intervals, optional
        :func:`schedopt.covariance.final_intervals` (or
        :func:`~schedopt.covariance.measurement_intervals`) of the same problem, schedule
        and states, made already, for the Fisher information (default: made there).

    Returns
    -------
    ObservabilityResult
    """
    c = em.constants(problem, states)
    keep = em.estimated(em.initial_covariance(problem, c))
    names = tuple(n for n, k in zip(c.states, keep) if k)
    tom, som, scale = observability_matrices(problem, schedule, states, rotations)
    _, s, vt = np.linalg.svd(tom, full_matrices=False)
    v = vt.T
    rank, tol = _rank(s)
    s_som = np.linalg.svd(som, compute_uv=False)
    srank, _ = _rank(s_som)
    degrees, dom = _svd_degrees(s, v)
    unobs = _null_directions(v[:, rank:], names)
    res = ObservabilityResult(rank=rank, stripped_rank=srank, n_states=len(names), states=names,
                              degrees=degrees, singular_values=s, right_vectors=v,
                              dominant_state=[names[i] for i in dom], unobservable=unobs,
                              tolerance=tol, scale=scale, rotations=rotations,
                              not_estimated=tuple(n for n, k in zip(c.states, keep) if not k))
    if fisher:
        res.fisher = fisher_information(problem, schedule, states, steps=steps)
    if covariance:
        if history is None:
            # Only its end is used: on the intervals given, else the final-only prediction.
            history = cov.predict(problem, schedule, states, final_only=steps is None, steps=steps)
        pn = history.final[np.ix_(keep, keep)] / np.outer(scale, scale)
        res.covariance_degrees = np.clip(1.0 - np.diag(pn), 0.0, 1.0)
        res.normalized_covariance_eigenvalues = np.linalg.eigvalsh(0.5 * (pn + pn.T))
        ratio = np.sqrt(np.maximum(np.diag(pn), 0.0))
        res.practically_unobservable = [n for n, r in zip(names, ratio) if r > 1.0 - PRACTICAL_FRACTION]
    return res
