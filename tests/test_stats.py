"""Intervals of Monte Carlo statistics and the not-distinguishable rule (schedopt.stats)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats as sps

from schedopt import stats as S

#: Samples of the coverage simulations: the binomial 1-sigma of a 95 % coverage is 0.0011.
REPS = 40_000
COVERAGE_TOL = 0.005


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(20240611)


# -- against scipy.stats and tables ----------------------------------------------------------
@pytest.mark.parametrize("n", [2, 7, 50])
def test_mean_and_std_intervals_match_scipy(n):
    e = np.random.default_rng(n).normal(3.0, 2.0, size=n)
    mean, _, std = sps.bayes_mvs(e, alpha=0.95)    # Jeffreys posterior: the classical t / chi2(n-1) intervals
    assert_allclose(S.mean_interval(e), mean.minmax, rtol=1e-12, atol=1e-12)
    assert_allclose(S.mean_interval(e), sps.t.interval(0.95, n - 1, loc=np.mean(e), scale=sps.sem(e)),
                    rtol=1e-12, atol=1e-12)
    assert_allclose(S.std_interval(e), std.minmax, rtol=1e-12, atol=0)
    mean90, _, std90 = sps.bayes_mvs(e, alpha=0.90)
    assert_allclose(S.mean_interval(e, 0.90), mean90.minmax, rtol=1e-12, atol=1e-12)
    assert_allclose(S.std_interval(e, 0.90), std90.minmax, rtol=1e-12, atol=0)


@pytest.mark.parametrize("n", [1, 4, 50])
def test_rms_interval_inverts_the_chi_square_test(n):
    e = np.random.default_rng(100 + n).normal(0.0, 5.0, size=n)
    lo, hi = S.rms_interval(e)
    s = np.sum(e**2)
    # At the ends the observed sum of squares sits exactly 2.5 % into either tail of chi2(n).
    assert_allclose(sps.chi2.sf(s / lo**2, n), 0.025, rtol=1e-10, atol=0)
    assert_allclose(sps.chi2.cdf(s / hi**2, n), 0.025, rtol=1e-10, atol=0)
    assert lo < np.sqrt(np.mean(e**2)) < hi


def test_rms_interval_against_table_values():
    # chi2(0.975; 50) = 71.4202, chi2(0.025; 50) = 32.3574 (printed tables, 4 decimals).
    e = np.ones(50)
    assert_allclose(S.rms_interval(e), (np.sqrt(50 / 71.4202), np.sqrt(50 / 32.3574)), rtol=2e-6, atol=0)
    # t(0.975; 49) = 2.0096: mean 0 and std 1 give +-2.0096 / sqrt(50).
    e = np.tile([-1.0, 1.0], 25) * np.sqrt(49 / 50)
    assert_allclose(S.mean_interval(e), (-2.0096 / np.sqrt(50), 2.0096 / np.sqrt(50)), rtol=3e-5, atol=0)


def test_one_sigma_interval_is_the_rms_interval_and_needs_two_runs():
    e = np.random.default_rng(3).normal(0.0, 1.0, size=12)
    assert S.one_sigma_interval(e) == S.rms_interval(e)
    # The paper's statistic lies inside it, like the RMS.
    lo, hi = S.one_sigma_interval(e)
    assert lo < np.sqrt(np.sum(e**2) / 11) < hi
    with pytest.raises(ValueError, match="at least 2"):
        S.one_sigma_interval([1.0])
    with pytest.raises(ValueError, match="at least 2"):
        S.mean_interval([1.0])
    assert S.rms_interval([2.0]) == S.chi2_scale_interval(4.0, 1)


def test_intervals_run_along_an_axis():
    e = np.random.default_rng(4).normal(size=(30, 5))
    for f in (S.mean_interval, S.rms_interval, S.one_sigma_interval, S.std_interval):
        lo, hi = f(e)
        assert lo.shape == hi.shape == (5,)
        for k in range(5):
            assert_allclose((lo[k], hi[k]), f(e[:, k]), rtol=1e-13, atol=1e-15)
        assert_allclose(f(e.T, axis=1), (lo, hi), rtol=1e-13, atol=1e-15)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="confidence"):
        S.rms_interval([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match="confidence"):
        S.mean_interval([1.0, 2.0], confidence=0.0)
    with pytest.raises(ValueError, match="finite"):
        S.rms_interval([1.0, np.nan])
    with pytest.raises(ValueError, match="dof"):
        S.chi2_scale_interval(1.0, 0)
    with pytest.raises(ValueError, match=">= 0"):
        S.chi2_scale_interval(-1.0, 3)
    with pytest.raises(ValueError, match="runs"):
        S.mean_square_test(1.0, 0, 1.0, 5)
    with pytest.raises(ValueError, match="mean squares"):
        S.mean_square_test(-1.0, 5, 1.0, 5)


# -- coverage by seeded simulation ------------------------------------------------------------
@pytest.mark.parametrize("n", [5, 50])
def test_coverage_of_unbiased_errors_is_nominal(rng, n):
    sigma = 2.0
    e = rng.normal(0.0, sigma, size=(n, REPS))
    for f in (S.rms_interval, S.one_sigma_interval, S.std_interval):
        lo, hi = f(e)
        assert_allclose(np.mean((lo <= sigma) & (sigma <= hi)), 0.95, rtol=0, atol=COVERAGE_TOL)
    lo, hi = S.mean_interval(e)
    assert_allclose(np.mean((lo <= 0.0) & (0.0 <= hi)), 0.95, rtol=0, atol=COVERAGE_TOL)


@pytest.mark.parametrize("n", [5, 50])
def test_coverage_of_biased_errors(rng, n):
    mu, sigma = 1.5, 1.0
    e = rng.normal(mu, sigma, size=(n, REPS))
    # Mean and spread stay exact whatever the bias ...
    lo, hi = S.mean_interval(e)
    assert_allclose(np.mean((lo <= mu) & (mu <= hi)), 0.95, rtol=0, atol=COVERAGE_TOL)
    lo, hi = S.std_interval(e)
    assert_allclose(np.mean((lo <= sigma) & (sigma <= hi)), 0.95, rtol=0, atol=COVERAGE_TOL)
    # ... while the RMS interval about the truth becomes conservative for r = sqrt(mu^2 + sigma^2).
    r = np.hypot(mu, sigma)
    lo, hi = S.rms_interval(e)
    assert np.mean((lo <= r) & (r <= hi)) > 0.95 + COVERAGE_TOL


# -- the not-distinguishable rule ---------------------------------------------------------------
def test_f_test_p_values_match_scipy():
    for ma, na, mb, nb in ((1.3, 50, 1.0, 50), (0.7, 20, 1.1, 35), (4.0, 3, 1.0, 8)):
        f = ma / mb
        expected = 2 * min(sps.f.cdf(f, na, nb), sps.f.sf(f, na, nb))
        assert_allclose(S.mean_square_test(ma, na, mb, nb), expected, rtol=1e-12, atol=0)
    # Symmetric for equal runs, 1 for equal mean squares.
    assert_allclose(S.mean_square_test(2.0, 40, 1.0, 40), S.mean_square_test(1.0, 40, 2.0, 40), rtol=1e-12, atol=0)
    assert_allclose(S.mean_square_test(1.7, 40, 1.7, 40), 1.0, rtol=0, atol=1e-12)
    assert S.mean_square_test(0.0, 40, 0.0, 40) == 1.0 and S.mean_square_test(0.0, 40, 1.0, 40) == 0.0


@pytest.mark.parametrize("n", [10, 50, 100])
def test_rule_at_the_critical_ratio(n):
    """Plans differ exactly when the ratio of mean squares leaves the central 95 % of F(n, n)."""
    crit = sps.f.ppf(0.975, n, n)
    assert not S.distinguishable(crit * (1 - 1e-9), n, 1.0, n)
    assert S.distinguishable(crit * (1 + 1e-9), n, 1.0, n)
    assert S.distinguishable(1.0, n, crit * (1 + 1e-9), n)
    assert_allclose(S.mean_square_test(crit, n, 1.0, n), 0.05, rtol=1e-9, atol=0)
    # At 50 runs a 10 % difference in RMS (21 % in mean square) is not a difference.
    if n == 50:
        assert not S.distinguishable(1.1**2, n, 1.0, n) and S.distinguishable(1.5**2, n, 1.0, n)


def test_disjoint_intervals_imply_distinguishable(rng):
    n = 50
    a = rng.normal(0.0, 1.0, size=(n, REPS))
    b = rng.normal(0.0, 1.6, size=(n, REPS))
    la, ha = S.rms_interval(a)
    lb, hb = S.rms_interval(b)
    disjoint = (ha < lb) | (hb < la)
    diff = S.distinguishable(np.mean(a**2, 0), n, np.mean(b**2, 0), n)
    assert disjoint.any() and np.all(diff[disjoint])
    # The converse fails: the rule finds more differences than disjoint intervals do.
    assert np.mean(diff) > np.mean(disjoint) + 0.1


def test_level_and_power_of_the_rule(rng):
    n = 50
    z = rng.normal(size=(n, REPS))
    w = rng.normal(size=(n, REPS))

    def rate(a, b):
        return np.mean(S.distinguishable(np.mean(a**2, 0), n, np.mean(b**2, 0), n))

    # Equal RMS, independent samples: 5 % false differences.
    assert_allclose(rate(z, w), 0.05, rtol=0, atol=COVERAGE_TOL)
    # Equal RMS, samples sharing their draws (same seed): fewer false differences.
    shared = 0.8 * z + 0.6 * w
    assert rate(z, shared) < 0.05 - COVERAGE_TOL
    # A 50 % larger RMS is found most of the time.
    assert rate(z, 1.5 * w) > 0.75
