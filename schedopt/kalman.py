"""The Kalman covariance kernel: propagation, gain, measurement updates, Riccati runs.

One set of pure array functions for the covariance prediction
(:mod:`schedopt.covariance`), the observability analysis, the simulator's filters
(:mod:`schedopt.sim.kalman`) and the designer's CasADi recursion. NumPy inputs may carry
leading batch dimensions (runs, time steps) that broadcast as in ``numpy.matmul``;
:func:`propagate`, :func:`update` and :func:`attitude_variance` also take the CasADi
namespace of :mod:`schedopt._xp` (``xp=casadi_namespace()``), so that a symbolic
recursion evaluates the same expressions. :func:`riccati` and
:func:`transition_products` run their loops compiled by numba: compiled once per
environment and cached on disk (the first call after an installation takes some
seconds, in a child process under a command's interrupt handlers: ``schedopt._jit``),
then about 2 us (the Riccati step) and 0.7 us (the product) per 12-state interval.

Forms
    propagation ``P- = Phi P Phi^T + Qd``;
    gain ``K = P H^T S^-1`` with ``S = H P H^T + R``;
    standard (symmetric) update ``P+ = P - (H P)^T S^-1 (H P)``;
    Joseph update ``P+ = (I - K H) P (I - K H)^T + K R K^T``, valid for any gain;
    information-weighted update ``P+ = P - w P H^T (w H P H^T + R)^-1 H P``: the
    information of ``w`` independent measurements with covariance ``R`` (``w = 1`` is
    the standard update), equal to ``(P^-1 + w H^T R^-1 H)^-1``.
    Every result is symmetrised, ``(X + X^T) / 2``, so rounding cannot make it drift
    from symmetry over a long run.

Known states
    A state whose prior variance is zero (an error source declared absent) has zero
    rows and columns in ``P``. None of the forms divides by a state variance, so such a
    state keeps exactly zero variance and receives exactly zero gain wherever it is a
    random constant (its row of ``Phi`` the unit row, its row of ``Qd`` zero, as the
    analysis core builds them) and ``S`` is invertible (``R > 0``).

Units: ``P`` and ``Qd`` in the squared SI units of the states, ``R`` in those of the
measurement, ``Phi`` and ``H`` in the ratio of the units they map.
"""

import numpy as np

from . import _jit
from ._xp import NP
from .errormodel import IDX_PHI


def _sym(x, xp):
    return 0.5 * (x + xp.transpose(x))


def propagate(p, phi, qd, xp=NP):
    """Covariance propagation ``Phi P Phi^T + Qd``.

    Parameters
    ----------
    p : array (..., n, n)
        Covariance at the start of the interval [SI^2].
    phi : array (..., n, n)
        Transition matrix over the interval [-].
    qd : array (..., n, n)
        Discrete process-noise covariance of the interval [SI^2].
    xp : namespace
        :data:`schedopt._xp.NP` (batched) or the CasADi namespace (symbols allowed).

    Returns
    -------
    array (..., n, n)
        Covariance at the end of the interval, before any update [SI^2].
    """
    return _sym(phi @ p @ xp.transpose(phi) + qd, xp)


def gain(p, h, r, xp=NP):
    """Kalman gain ``K = P H^T (H P H^T + R)^-1``.

    Parameters
    ----------
    p : array (..., n, n)
        Covariance before the update [SI^2].
    h : array (m, n) or (..., m, n)
        Measurement matrix [measurement units per state unit].
    r : array (m, m) or (..., m, m)
        Measurement-noise covariance [SI^2 of the measurement].
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    array (..., n, m)
        The gain [state units per measurement unit].
    """
    hp = h @ p
    return xp.transpose(xp.solve(hp @ xp.transpose(h) + r, hp))


def update(p, h, r, weight=1.0, xp=NP):
    """Measurement update in the standard (symmetric) form, optionally information-weighted.

    ``P+ = P - w (H P)^T (w H P H^T + R)^-1 (H P)``: ``w = 1`` is one measurement, a
    whole number ``w`` equals ``w`` updates with the same measurement model and no
    propagation between them, and ``w = rate * h`` gives the information collected
    over a step of ``h`` seconds at ``rate`` measurements per second (the designer's
    recursion).

    Parameters
    ----------
    p : array (..., n, n)
        Covariance before the update [SI^2].
    h : array (m, n) or (..., m, n)
        Measurement matrix [measurement units per state unit].
    r : array (m, m) or (..., m, m)
        Covariance of one measurement's noise [SI^2 of the measurement].
    weight : float, array (...) or symbol
        Number of measurements ``w >= 0`` [-]; NumPy arrays broadcast against the
        batch dimensions of ``p``.
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    array (..., n, n)
        Covariance after the update [SI^2].
    """
    if xp is NP:
        weight = np.asarray(weight, dtype=float)[..., None, None]
    hp = h @ p
    s = weight * (hp @ xp.transpose(h)) + r
    return _sym(p - weight * (xp.transpose(hp) @ xp.solve(s, hp)), xp)


def update_joseph(p, k, h, r, xp=NP):
    """Measurement update in Joseph form, ``(I - K H) P (I - K H)^T + K R K^T``.

    Equal to :func:`update` for the optimal gain (:func:`gain`), and a valid covariance
    (symmetric, positive semi-definite) for any other gain.

    Parameters
    ----------
    p : array (..., n, n)
        Covariance before the update [SI^2].
    k : array (..., n, m)
        Gain applied [state units per measurement unit].
    h : array (m, n) or (..., m, n)
        Measurement matrix [measurement units per state unit].
    r : array (m, m) or (..., m, m)
        Measurement-noise covariance [SI^2 of the measurement].
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    array (..., n, n)
        Covariance after the update [SI^2].
    """
    n = p.shape[-1]
    ikh = xp.eye(n) - k @ h
    return _sym(ikh @ p @ xp.transpose(ikh) + k @ r @ xp.transpose(k), xp)


def _riccati_loop(p0, phi, qd, h, r, measured, joseph, covs, gains):
    """The Riccati recursion over ``K`` intervals for a batch of ``B`` runs, in place.

    ``p0`` (B, n, n); ``phi``, ``qd`` (1 or B, K, n, n); ``covs`` (B, K + 1, n, n) and
    ``gains`` (B, K, n, m) are filled. The operations are those of :func:`propagate`,
    :func:`gain`, :func:`update` and :func:`update_joseph`, written into preallocated
    buffers: the body runs as NumPy code and, compiled by numba, without the
    interpreter's and the allocator's cost per interval. The gain solves with the
    innovation covariance ``S = H P H^T + R`` through its Cholesky factor, written out
    for the small ``m`` of a measurement (a LAPACK call costs more than the arithmetic);
    an ``S`` that is not positive definite raises ``ValueError``.
    """
    n, m = p0.shape[1], h.shape[0]
    ht = np.ascontiguousarray(h.T)
    eye = np.eye(n)
    p, t, x, ikh = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    hp, s, kk, kr = np.empty((m, n)), np.empty((m, m)), np.empty((n, m)), np.empty((n, m))
    lo, kt = np.zeros((m, m)), np.empty((m, n))
    for b in range(p0.shape[0]):
        bf = b if phi.shape[0] > 1 else 0
        bq = b if qd.shape[0] > 1 else 0
        p[:] = p0[b]
        covs[b, 0] = p
        for k in range(phi.shape[1]):
            f = phi[bf, k]
            np.dot(f, p, t)
            np.dot(t, f.T, x)
            x += qd[bq, k]
            np.add(x, x.T, p)
            p *= 0.5
            if measured[k]:
                np.dot(h, p, hp)
                np.dot(hp, ht, s)
                s += r
                # K^T = S^-1 H P (m, n): S = L L^T, then L Y = H P and L^T K^T = Y.
                for j in range(m):
                    d = s[j, j]
                    for i in range(j):
                        d -= lo[j, i] * lo[j, i]
                    if not d > 0.0:
                        raise ValueError("the innovation covariance H P H^T + R is not positive definite")
                    lo[j, j] = np.sqrt(d)
                    for i in range(j + 1, m):
                        e = s[i, j]
                        for q in range(j):
                            e -= lo[i, q] * lo[j, q]
                        lo[i, j] = e / lo[j, j]
                for col in range(n):
                    for i in range(m):
                        e = hp[i, col]
                        for q in range(i):
                            e -= lo[i, q] * kt[q, col]
                        kt[i, col] = e / lo[i, i]
                    for i in range(m - 1, -1, -1):
                        e = kt[i, col]
                        for q in range(i + 1, m):
                            e -= lo[q, i] * kt[q, col]
                        kt[i, col] = e / lo[i, i]
                kk[:] = kt.T
                if joseph:
                    np.dot(kk, h, ikh)
                    np.subtract(eye, ikh, ikh)
                    np.dot(ikh, p, t)
                    np.dot(t, ikh.T, x)
                    np.dot(kk, r, kr)
                    np.dot(kr, kt, t)
                    x += t
                else:
                    np.dot(hp.T, kt, t)
                    np.subtract(p, t, x)
                np.add(x, x.T, p)
                p *= 0.5
                gains[b, k] = kk
            covs[b, k + 1] = p


#: The loops of this module compiled by numba, by function (:func:`_compiled`).
_COMPILED = {}


def _compiled(loop):
    """``loop`` compiled by numba (cached on disk), or ``loop`` itself without numba."""
    if loop not in _COMPILED:
        try:
            import numba
        except ImportError:                       # the same loop, interpreted
            _COMPILED[loop] = loop
        else:
            _COMPILED[loop] = numba.njit(cache=True, nogil=True)(loop)
    return _COMPILED[loop]


def _compiled_loop():
    """The numba-compiled :func:`_riccati_loop` (:func:`_compiled`)."""
    return _compiled(_riccati_loop)


def warm():
    """Compile :func:`_riccati_loop` (or load it from the cache) with the argument types
    that :func:`riccati` passes, on a one-state, one-interval run."""
    one = np.ones((1, 1, 1, 1))
    _compiled_loop()(np.ones((1, 1, 1)), one, one, np.ones((1, 1)), np.ones((1, 1)), np.ones(1, dtype=bool),
                     False, np.empty((1, 2, 1, 1)), np.zeros((1, 1, 1, 1)))


def riccati(p0, phi, qd, h, r, measured=None, joseph=False):
    """Covariance history of a Kalman filter over a sequence of intervals.

    Interval ``k`` propagates with ``phi[k]``, ``qd[k]`` (:func:`propagate`) and, where
    ``measured[k]``, ends with an update by ``h``, ``r``: the standard form of
    :func:`update` or, with ``joseph``, :func:`update_joseph` with the optimal gain.

    Parameters
    ----------
    p0 : array (..., n, n)
        Initial covariance [SI^2].
    phi : array (..., K, n, n)
        Transition matrices of the intervals [-].
    qd : array (..., K, n, n)
        Discrete process-noise covariances [SI^2].
    h : array (m, n)
        Measurement matrix [measurement units per state unit].
    r : array (m, m)
        Measurement-noise covariance [SI^2 of the measurement].
    measured : array (K,) of bool, optional
        Whether interval ``k`` ends with a measurement (default all) [-].
    joseph : bool
        Update in Joseph form instead of the standard form.

    Returns
    -------
    covariances : ndarray (..., K + 1, n, n)
        ``p0``, then the covariance at the end of every interval, after its update [SI^2].
    gains : ndarray (..., K, n, m)
        Gain of every interval, zero where there is no measurement [state units per
        measurement unit].
    """
    p0 = np.asarray(p0, dtype=float)
    phi = np.asarray(phi, dtype=float)
    qd = np.asarray(qd, dtype=float)
    n, n_k = p0.shape[-1], phi.shape[-3]
    measured = np.ones(n_k, dtype=bool) if measured is None else np.asarray(measured, dtype=bool)
    if measured.shape != (n_k,) or qd.shape[-3] != n_k:
        raise ValueError(f"phi, qd and measured must describe the same {n_k} intervals")
    batch = np.broadcast_shapes(p0.shape[:-2], phi.shape[:-3], qd.shape[:-3])
    b = int(np.prod(batch))

    def plain(a, dtype=float):
        # One array type for the compiled loop (C order, writeable), so that it is compiled once.
        return np.require(a, dtype, ("C", "W"))

    def runs(a, tail):
        # Shared matrices stay one copy; per-run ones are laid out run by run.
        if int(np.prod(a.shape[:-len(tail)])) == 1:
            return plain(a.reshape((1,) + tail))
        return plain(np.broadcast_to(a, batch + tail).reshape((b,) + tail))

    p0b = plain(np.broadcast_to(p0, batch + (n, n)).reshape(b, n, n))
    h = plain(h)
    covs = np.empty((b, n_k + 1, n, n))
    gains = np.zeros((b, n_k, n, h.shape[0]))
    _jit.prepare("riccati")            # compile (or load) with signals free: it may take seconds
    _compiled_loop()(p0b, runs(phi, (n_k, n, n)), runs(qd, (n_k, n, n)), h, plain(r), plain(measured, bool),
                     bool(joseph), covs, gains)
    return covs.reshape(batch + covs.shape[1:]), gains.reshape(batch + gains.shape[1:])


#: Shortest run of identical consecutive intervals that :func:`riccati_final` composes by
#: doubling; shorter stretches step through :func:`riccati` (one composition costs about
#: fifteen steps of the compiled recursion).
DOUBLING_RUN = 256


def _lft_compose(m1, m2):
    """``T2 o T1`` of the maps ``T_i(P) = Q_i + A_i P (I + G_i P)^-1 A_i^T``, as ``(A, G, Q)``.

    A Kalman interval is such a map: propagation is ``(Phi, 0, Qd)``, an update
    ``(I, H^T R^-1 H, 0)`` (``P (I + G P)^-1 = (P^-1 + G)^-1``). The composition is
    ``A = A2 (I + Q1 G2)^-1 A1``, ``G = G1 + A1^T G2 (I + Q1 G2)^-1 A1``,
    ``Q = Q2 + A2 Q1 (I + G2 Q1)^-1 A2^T`` (the step of the doubling algorithm).
    """
    a1, g1, q1 = m1
    a2, g2, q2 = m2
    eye = np.eye(a1.shape[0])
    w = np.linalg.solve(eye + q1 @ g2, a1)
    v = np.linalg.solve(eye + g2 @ q1, a2.T)
    g = g1 + a1.T @ g2 @ w
    q = q2 + a2 @ q1 @ v
    return a2 @ w, 0.5 * (g + g.T), 0.5 * (q + q.T)


def _lft_apply(m, p):
    """``Q + A P (I + G P)^-1 A^T`` for a symmetric ``P``."""
    a, g, q = m
    # P (I + G P)^-1 = ((I + P G)^-1 P)^T for symmetric P and G.
    x = q + a @ np.linalg.solve(np.eye(len(p)) + p @ g, p).T @ a.T
    return 0.5 * (x + x.T)


def _lft_power(m, count):
    """The map ``m`` applied ``count`` times, by repeated doubling."""
    out = None
    while True:
        if count & 1:
            out = m if out is None else _lft_compose(out, m)
        count >>= 1
        if not count:
            return out
        m = _lft_compose(m, m)


#: Consecutive intervals whose matrices differ by at most this fraction of their largest
#: entry are the same interval to :func:`riccati_final`. Equal lengths computed from
#: different times, ``t_k - t_(k-1)``, differ by the rounding of ``t``: 1e-14 s at a few
#: hundred seconds, 1e-12 of a 20 ms interval [-].
SAME_RTOL = 1e-10


def _alike(a, b):
    """Whether ``a[k]`` and ``b[k]`` (K, ...) agree to :data:`SAME_RTOL` of ``b[k]``'s largest entry."""
    a, b = a.reshape(len(a), -1), b.reshape(len(b), -1)
    d = a - b
    # Largest magnitudes from max and min (no temporary for the absolute values).
    return np.maximum(d.max(axis=1), -d.min(axis=1)) <= SAME_RTOL * np.maximum(b.max(axis=1), -b.min(axis=1))


def run_bounds(same, shortest=DOUBLING_RUN, offset=0):
    """Runs of consecutive intervals that are the same, from whether each is its predecessor.

    Parameters
    ----------
    same : array (K,) of bool
        Whether interval ``k`` is the same as interval ``k - 1`` (``same[0]`` is ignored) [-].
    shortest : int
        Shortest run returned [intervals].
    offset : int
        Added to the indices (``same`` describes intervals from ``offset`` on) [intervals].

    Returns
    -------
    list of (int, int)
        ``(first, end)`` interval indices of each run, ``end`` exclusive.
    """
    first = np.flatnonzero(np.concatenate([[True], ~np.asarray(same, dtype=bool)[1:]]))
    end = np.append(first[1:], len(same))
    keep = end - first >= shortest
    return [(int(a) + offset, int(b) + offset) for a, b in zip(first[keep], end[keep])]


def compress(runs, n_k):
    """The intervals that stand for a sequence of ``n_k`` with ``runs`` of identical ones.

    Parameters
    ----------
    runs : list of (int, int)
        ``(first, end)`` of each run (:func:`run_bounds`).
    n_k : int
        Number of intervals [intervals].

    Returns
    -------
    index : ndarray of int
        The intervals kept: all but the second and later of each run [-].
    repeat : ndarray of int
        How many intervals each kept one stands for (the argument ``repeat`` of
        :func:`riccati_final`) [intervals].
    """
    keep, repeat = np.ones(n_k, dtype=bool), np.ones(n_k, dtype=int)
    for a, b in runs:
        keep[a + 1:b], repeat[a] = False, b - a
    index = np.flatnonzero(keep)
    return index, repeat[index]


def _long_runs(phi, qd, measured):
    """Runs of alike consecutive intervals (:func:`_alike`) at least :data:`DOUBLING_RUN` long.

    A sample of the entries (every seventh) finds the candidates, where the whole
    matrices are then compared: a pair that differs in the sample differs, so the
    comparison of every entry is spent only where a run can come of it.
    """
    n_k = len(phi)
    if n_k < DOUBLING_RUN:
        return []
    fp, fq = phi.reshape(n_k, -1)[:, ::7], qd.reshape(n_k, -1)[:, ::7]
    same = np.zeros(n_k, dtype=bool)
    same[1:] = _alike(fp[1:], fp[:-1]) & _alike(fq[1:], fq[:-1]) & (measured[1:] == measured[:-1])
    out = []
    for a, b in run_bounds(same):
        whole = np.zeros(b - a, dtype=bool)
        whole[1:] = _alike(phi[a + 1:b], phi[a:b - 1]) & _alike(qd[a + 1:b], qd[a:b - 1])
        out += run_bounds(whole, offset=a)
    return out


def riccati_final(p0, phi, qd, h, r, measured=None, repeat=None):
    """The last covariance of :func:`riccati` (standard form), without the history.

    Interval ``k`` stands for ``repeat[k]`` identical consecutive intervals; one that
    repeats is the interval's map composed with itself by doubling
    (:func:`_lft_compose`), ``2 log2 L`` compositions instead of ``L`` steps. Without
    ``repeat``, runs of at least :data:`DOUBLING_RUN` consecutive intervals that agree to
    :data:`SAME_RTOL` (a dwell at a fast measurement rate) are found by comparing the
    matrices. The rest steps through :func:`riccati`. Agrees with the last covariance of
    :func:`riccati` over the intervals written out to rounding (1e-11 relative over
    12 000 intervals; ``tests/test_kalman.py``).

    Parameters
    ----------
    p0 : array (n, n)
        Initial covariance [SI^2].
    phi : array (K, n, n)
        Transition matrices of the intervals [-].
    qd : array (K, n, n)
        Discrete process-noise covariances [SI^2].
    h : array (m, n)
        Measurement matrix [measurement units per state unit].
    r : array (m, m)
        Measurement-noise covariance, positive definite [SI^2 of the measurement].
    measured : array (K,) of bool, optional
        Whether interval ``k`` ends with a measurement (default all) [-].
    repeat : array (K,) of int, optional
        How many times interval ``k`` is applied in turn (default: 1, with the runs found
        by comparison) [-].

    Returns
    -------
    ndarray (n, n)
        Covariance at the end of the last interval, after its update [SI^2].
    """
    p = np.array(p0, dtype=float)
    phi = np.asarray(phi, dtype=float)
    qd = np.asarray(qd, dtype=float)
    n_k = phi.shape[0]
    measured = np.ones(n_k, dtype=bool) if measured is None else np.asarray(measured, dtype=bool)
    if phi.ndim != 3 or qd.shape != phi.shape or measured.shape != (n_k,) or p.shape != phi.shape[1:]:
        raise ValueError(f"p0 (n, n), phi and qd (K, n, n) and measured (K,) must describe the same {n_k} "
                         f"intervals of one run")
    if repeat is None:
        index, repeat = compress(_long_runs(phi, qd, measured), n_k)
        if len(index) < n_k:
            phi, qd, measured = phi[index], qd[index], measured[index]
    else:
        repeat = np.asarray(repeat, dtype=int)
        if repeat.shape != (n_k,) or np.any(repeat < 1):
            raise ValueError(f"repeat must give a count of at least 1 for each of the {n_k} intervals")
    info = h.T @ np.linalg.solve(r, h)
    zero, eye = np.zeros_like(p), np.eye(len(p))
    # A state without prior and without noise that no other state drives (an error
    # source declared absent) keeps a zero row and column, which the doubling's solves
    # would fill with rounding.
    fixed = np.flatnonzero(np.diag(p) == 0.0)
    if len(fixed):
        driven = (phi[:, fixed, :] != 0.0) & (eye[fixed] == 0.0)
        fixed = fixed[np.all(qd[:, fixed, fixed] == 0.0, axis=0) & ~np.any(driven, axis=(0, 2))]
    done = 0
    for a in np.flatnonzero(repeat > 1):
        if done < a:
            p = riccati(p, phi[done:a], qd[done:a], h, r, measured[done:a])[0][-1]
        step = _lft_compose((phi[a], zero, qd[a]), (eye, info if measured[a] else zero, zero))
        p = _lft_apply(_lft_power(step, int(repeat[a])), p)
        done = a + 1
    if done < len(repeat):
        p = riccati(p, phi[done:], qd[done:], h, r, measured[done:])[0][-1]
    p[fixed, :] = 0.0
    p[:, fixed] = 0.0
    return p


def _products_loop(phi, out):
    """``out[k] = phi[k] @ out[k - 1]`` from ``out[-1] = I``, in place (compiled by numba)."""
    carry = np.eye(phi.shape[1])
    for k in range(phi.shape[0]):
        np.dot(phi[k], carry, out[k])
        carry = out[k]


def _compiled_products():
    """The numba-compiled :func:`_products_loop` (:func:`_compiled`)."""
    return _compiled(_products_loop)


def warm_products():
    """Compile :func:`_products_loop` (or load it from the cache) with the argument types
    that :func:`transition_products` passes."""
    _compiled_products()(np.ones((1, 1, 1)), np.empty((1, 1, 1)))


def transition_products(phi):
    """Transitions from the start, ``Phi(t_k, 0) = phi[k] ... phi[0]``.

    One matrix product per interval, in a compiled loop (a 4-minute alignment at 50 Hz
    has 12 000 intervals; the interpreter's cost per product is several times the product's).

    Parameters
    ----------
    phi : array (K, n, n)
        Transition matrices of consecutive intervals [-].

    Returns
    -------
    ndarray (K, n, n)
        Product of the first ``k + 1`` transitions at index ``k`` [-].
    """
    phi = np.require(np.asarray(phi, dtype=float), np.float64, ("C", "A"))
    out = np.empty_like(phi)
    if len(phi):
        _jit.prepare("products")
        _compiled_products()(phi, out)
    return out


def attitude_variance(p, jacobian, xp=NP):
    """Variances of the (pitch, roll, heading) errors from the misalignment covariance.

    ``diag(J P_phi J^T)`` with ``P_phi`` the ``phi`` block of ``p`` (package state
    order) and ``J`` the Euler-error Jacobian
    (:func:`schedopt.errormodel.euler_error_jacobian`).

    Parameters
    ----------
    p : array (..., n, n)
        State covariance [SI^2].
    jacobian : array (3, 3)
        ``d(pitch, roll, heading) / d phi`` [-].
    xp : namespace
        :data:`schedopt._xp.NP` or the CasADi namespace.

    Returns
    -------
    ndarray (..., 3) or CasADi column (3, 1)
        Variances [rad^2].
    """
    att = jacobian @ xp.sub(p, IDX_PHI, IDX_PHI) @ xp.transpose(jacobian)
    if xp is NP:
        return np.diagonal(att, axis1=-2, axis2=-1)
    return xp.matrix([[xp.entry(att, i, i)] for i in range(3)])


def attitude_sigma(p, jacobian):
    """1-sigma of the (pitch, roll, heading) errors [rad], shape (..., 3).

    Parameters
    ----------
    p : array (..., n, n)
        State covariance [SI^2].
    jacobian : array (3, 3)
        Euler-error Jacobian (:func:`schedopt.errormodel.euler_error_jacobian`) [-].

    Returns
    -------
    ndarray (..., 3)
        Square roots of the diagonal of ``J P_phi J^T`` (negative rounding clipped to 0) [rad].
    """
    # Rounding can leave a variance of an exactly known angle a hair below zero.
    return np.sqrt(np.maximum(attitude_variance(np.asarray(p), np.asarray(jacobian)), 0.0))
