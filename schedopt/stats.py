"""Confidence intervals of Monte Carlo error statistics, and when two plans differ.

A Monte Carlo run of an alignment gives ``n`` final errors ``e_1 .. e_n``
(computed minus true, one per run). Every interval here takes them as independent
draws of one Gaussian ``N(mu, sigma^2)`` and is equal-tailed at the confidence
``1 - alpha`` (95 % by default). With 50 runs the RMS is known to about +-20 %,
which is why a ranking by Monte Carlo numbers needs its intervals.

Mean ``m = sum(e) / n`` (:func:`mean_interval`)
    Student t interval ``m -+ t(1 - alpha/2; n - 1) s / sqrt(n)``, ``s`` the sample
    standard deviation: exact for any ``sigma``.
RMS about the truth ``sqrt(S / n)``, ``S = sum(e^2)`` (:func:`rms_interval`)
    It estimates ``r = sqrt(E e^2) = sqrt(mu^2 + sigma^2)``, the 1-sigma heading
    error the user meets. Chi-square interval
    ``sqrt(S / chi2(1 - alpha/2; n)) <= r <= sqrt(S / chi2(alpha/2; n))``: exact for
    an unbiased error (``mu = 0``), where ``S / r^2`` is chi-square with ``n``
    degrees of freedom (``n``, not ``n - 1``: the errors are taken about the truth,
    no mean is estimated). A bias keeps the mean ``n`` of ``S / r^2`` but lowers
    its variance from ``2 n`` to ``2 n (1 - mu^4 / r^4)``, so the interval is then
    conservative (wider than needed).
The paper's 1-sigma ``sqrt(S / (n - 1))`` (:func:`one_sigma_interval`)
    Estimates the same ``r`` from the same ``S`` (it is the RMS times
    ``sqrt(n / (n - 1))``), so its interval for ``r`` is the RMS interval; the two
    point values differ by 1 % at 50 runs, a twentieth of the interval.
Standard deviation about the sample mean (:func:`std_interval`)
    ``sqrt(S_m / chi2(.; n - 1))`` with ``S_m = sum((e - m)^2)``: the spread alone,
    exact whatever the bias. This is where the ``n - 1`` belongs.

Not distinguishable (:func:`mean_square_test`, :func:`distinguishable`)
    Two plans ``a`` and ``b`` with mean squares ``S_a / n_a`` and ``S_b / n_b``
    differ at confidence ``1 - alpha`` when the two-sided F test of
    ``r_a = r_b`` rejects: under that hypothesis (unbiased, independent errors)
    ``F = (S_a / n_a) / (S_b / n_b)`` follows the F distribution with
    ``(n_a, n_b)`` degrees of freedom, and the plans are *not distinguishable*
    when ``F`` lies in its central ``1 - alpha`` (p-value ``>= alpha``).
    Non-overlapping RMS intervals always imply a difference by this rule, while
    overlapping ones need not mean "no difference": asking for disjoint 95 %
    intervals would test at a level below 1 % (for 5 to 100 runs) instead of 5 %. Plans simulated with the same seed share their
    random draws; for jointly Gaussian errors the squares are then correlated by
    ``rho^2 >= 0``, which narrows the spread of ``F``: the test then rejects less
    often than ``alpha`` and errs towards "not distinguishable", never towards a
    difference that is not there.

All functions take errors in any one unit and return that unit; statistics run
along ``axis`` of an array, so many samples are treated at once.
"""

import numpy as np
from scipy import stats as _sps

#: Confidence level of the intervals and of the test in reports and comparison rows [-].
CONFIDENCE = 0.95


def _alpha(confidence):
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and 1, got {confidence!r}")
    return 1.0 - c


def _as_samples(errors, axis, min_n, what):
    e = np.moveaxis(np.asarray(errors, dtype=float), axis, 0)
    n = e.shape[0]
    if n < min_n:
        raise ValueError(f"{what} needs at least {min_n} errors, got {n}")
    if not np.all(np.isfinite(e)):
        raise ValueError(f"{what} needs finite errors")
    return e, n


def _out(lo, hi):
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def chi2_scale_interval(sum_squares, dof, confidence=CONFIDENCE):
    """Interval of a scale ``sigma`` when ``sum_squares / sigma^2`` is chi-square with ``dof``.

    Parameters
    ----------
    sum_squares : float or array_like
        Sum of squared errors [unit^2], >= 0.
    dof : int
        Degrees of freedom [-], >= 1.
    confidence : float
        Confidence level [-], in (0, 1).

    Returns
    -------
    low, high : float or ndarray
        ``sqrt(sum_squares / chi2(1 - alpha/2; dof))`` and
        ``sqrt(sum_squares / chi2(alpha/2; dof))`` [unit].
    """
    a = _alpha(confidence)
    if int(dof) != dof or dof < 1:
        raise ValueError(f"dof must be a positive integer, got {dof!r}")
    s = np.asarray(sum_squares, dtype=float)
    if np.any(s < 0.0):
        raise ValueError("sum_squares must be >= 0")
    q_hi, q_lo = _sps.chi2.ppf([1.0 - 0.5 * a, 0.5 * a], dof)
    return _out(np.sqrt(s / q_hi), np.sqrt(s / q_lo))


def mean_interval(errors, confidence=CONFIDENCE, axis=0):
    """Student t interval of the mean error.

    Parameters
    ----------
    errors : array_like, shape (n,) or (n, k)
        Errors [unit]; statistics along ``axis``; ``n >= 2``.
    confidence : float
        Confidence level [-].
    axis : int
        Axis of the runs.

    Returns
    -------
    low, high : float or ndarray (k,)
        ``mean -+ t(1 - alpha/2; n - 1) std / sqrt(n)`` [unit].
    """
    a = _alpha(confidence)
    e, n = _as_samples(errors, axis, 2, "mean_interval")
    m = np.mean(e, axis=0)
    half = _sps.t.ppf(1.0 - 0.5 * a, n - 1) * np.std(e, axis=0, ddof=1) / np.sqrt(n)
    return _out(m - half, m + half)


def rms_interval(errors, confidence=CONFIDENCE, axis=0):
    """Chi-square interval of the RMS error about the truth, ``sqrt(E e^2)``.

    Parameters
    ----------
    errors : array_like, shape (n,) or (n, k)
        Errors relative to the truth [unit]; ``n >= 1``.
    confidence : float
        Confidence level [-].
    axis : int
        Axis of the runs.

    Returns
    -------
    low, high : float or ndarray (k,)
        [unit]; exact for unbiased Gaussian errors, conservative for biased ones
        (see the module docstring).
    """
    e, n = _as_samples(errors, axis, 1, "rms_interval")
    return chi2_scale_interval(np.sum(e * e, axis=0), n, confidence)


def one_sigma_interval(errors, confidence=CONFIDENCE, axis=0):
    """Interval of the 1-sigma error that the paper's ``sqrt(sum e^2 / (n - 1))`` estimates.

    The paper's statistic and the RMS estimate the same ``sqrt(E e^2)`` from the
    same sum of squares, so this is :func:`rms_interval`; it only asks for the two
    errors the statistic itself needs.

    Parameters
    ----------
    errors : array_like, shape (n,) or (n, k)
        Errors relative to the truth [unit]; ``n >= 2``.
    confidence : float
        Confidence level [-].
    axis : int
        Axis of the runs.

    Returns
    -------
    low, high : float or ndarray (k,)
        [unit].
    """
    _as_samples(errors, axis, 2, "one_sigma_interval")
    return rms_interval(errors, confidence, axis)


def std_interval(errors, confidence=CONFIDENCE, axis=0):
    """Chi-square interval of the standard deviation about the (unknown) mean.

    Parameters
    ----------
    errors : array_like, shape (n,) or (n, k)
        Errors [unit]; ``n >= 2``.
    confidence : float
        Confidence level [-].
    axis : int
        Axis of the runs.

    Returns
    -------
    low, high : float or ndarray (k,)
        [unit]; exact for Gaussian errors of any mean (``n - 1`` degrees of freedom).
    """
    e, n = _as_samples(errors, axis, 2, "std_interval")
    d = e - np.mean(e, axis=0)
    return chi2_scale_interval(np.sum(d * d, axis=0), n - 1, confidence)


def mean_square_test(mean_square_a, n_a, mean_square_b, n_b):
    """Two-sided F test of equal RMS errors about the truth.

    Parameters
    ----------
    mean_square_a, mean_square_b : float or array_like
        ``sum(e^2) / n`` of each sample, i.e. the RMS squared [unit^2], finite and >= 0;
        arrays broadcast.
    n_a, n_b : int
        Runs of each sample [-], >= 1.

    Returns
    -------
    float or ndarray
        p-value [-] of ``F = mean_square_a / mean_square_b`` against
        ``F(n_a, n_b)``: ``min(1, 2 min(P(F' <= F), P(F' >= F)))``. Two samples that
        are both exactly zero have p = 1; one zero against a non-zero one, p = 0.
    """
    for n in (n_a, n_b):
        if int(n) != n or n < 1:
            raise ValueError(f"runs must be positive integers, got {n!r}")
    ma, mb = np.broadcast_arrays(np.asarray(mean_square_a, dtype=float), np.asarray(mean_square_b, dtype=float))
    if not (np.all(np.isfinite(ma)) and np.all(np.isfinite(mb))) or np.any(ma < 0.0) or np.any(mb < 0.0):
        raise ValueError("mean squares must be finite and >= 0")
    both = (ma > 0.0) & (mb > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(both, ma / np.where(both, mb, 1.0), 1.0)
    p = np.minimum(1.0, 2.0 * np.minimum(_sps.f.cdf(f, n_a, n_b), _sps.f.sf(f, n_a, n_b)))
    # A zero mean square is no sample of a scale: equal only to another zero.
    p = np.where(both, p, np.where(ma == mb, 1.0, 0.0))
    return float(p) if p.ndim == 0 else p


def distinguishable(mean_square_a, n_a, mean_square_b, n_b, confidence=CONFIDENCE):
    """Whether two RMS errors differ at ``confidence`` by the F test (see the module docstring).

    Parameters
    ----------
    mean_square_a, mean_square_b : float or array_like
        RMS squared of each sample [unit^2].
    n_a, n_b : int
        Runs of each sample [-].
    confidence : float
        Confidence level [-].

    Returns
    -------
    bool or ndarray of bool
        True when the p-value of :func:`mean_square_test` is below ``1 - confidence`` [-].
    """
    out = np.asarray(mean_square_test(mean_square_a, n_a, mean_square_b, n_b)) < _alpha(confidence)
    return bool(out) if out.ndim == 0 else out
