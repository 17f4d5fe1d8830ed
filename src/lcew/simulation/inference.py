"""The statistics of Table 3, fixed before the run (conf/table3.yaml ``endpoints``).

Every comparison of two methods is paired: by seed (a seed fixes the demand) and, for the
per-vehicle outcomes, by vehicle id within a seed.

* per-seed differences: mean, 95 % t interval, the paired t test's p, the sign test's p (how
  many seeds favour each method, ties dropped) and the minimum detectable difference (two-sided
  5 %, power 80 %) at the seeds used;
* LC-event level: the per-vehicle differences pooled over seeds, with a cluster bootstrap that
  resamples whole seeds (the vehicles of one seed share its traffic: they are no independent
  draws) for a 95 % percentile interval;
* Holm's step-down adjustment within a family of tests (the primary endpoints; the secondary
  comparisons);
* a claimed effect tested as the null (:func:`claim_test`): "cannot tell" against 0 does not
  say whether the data could have shown the claim; rejecting "the difference is the claim" does.
"""

from __future__ import annotations

import numpy as np


def mean_ci(x) -> tuple[float, float]:
    """Mean and the half-width of its 95 % t interval (NaN below two values)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return (float(x.mean()) if len(x) else np.nan), np.nan
    return float(x.mean()), float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))


def min_detectable(x) -> float:
    """Smallest true mean difference a paired t test on these values detects with power 80 %
    at two-sided 5 % (their spread, their number)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return np.nan
    n = len(x)
    return float((stats.t.ppf(0.975, n - 1) + stats.t.ppf(0.8, n - 1)) * x.std(ddof=1) / np.sqrt(n))


def sign_test(d) -> tuple[int, int, float]:
    """(seeds with a positive difference, with a negative one, two-sided binomial p)."""
    from scipy import stats

    d = np.asarray(d, dtype=float)
    d = d[np.isfinite(d)]
    pos, neg = int((d > 0).sum()), int((d < 0).sum())
    p = float(stats.binomtest(pos, pos + neg, 0.5).pvalue) if pos + neg else 1.0
    return pos, neg, p


def paired_seed_test(d) -> dict:
    """The per-seed differences ``d`` summarised: mean, ci95, p (paired t), sign test, MDE."""
    from scipy import stats

    d = np.asarray(d, dtype=float)
    d = d[np.isfinite(d)]
    mean, ci = mean_ci(d)
    pos, neg, p_sign = sign_test(d)
    if len(d) >= 2 and d.std(ddof=1) > 0:
        p = float(stats.ttest_1samp(d, 0.0).pvalue)
    else:
        # one seed, or every seed the same difference (counts often are: two seeds of -1
        # emergency brake each): the t test is undefined, and p = 0 there once gave a "lower"
        # verdict from 2 seeds. The sign test's exact p says how often the seeds agree by chance
        p = np.nan if len(d) < 2 else p_sign
    return {
        "seeds": len(d),
        "difference": mean,
        "ci95": ci,
        "p": p,
        "seeds_up": pos,
        "seeds_down": neg,
        "p_sign": p_sign,
        "mde": min_detectable(d),
        "sd": float(d.std(ddof=1)) if len(d) >= 2 else np.nan,
    }


#: a cluster bootstrap over fewer clusters (seeds) has too few distinct resamples for a 95 %
#: interval — 2 seeds: 3, 3: 10, 4: 35, 5: 126 — and gave "intervals" that excluded 0 from two
#: seeds: below this, no interval
MIN_CLUSTERS = 5


def cluster_bootstrap(clusters: list[np.ndarray], resamples: int, seed: int) -> tuple[float, float, float]:
    """Pooled mean of the per-event differences and its 95 % percentile interval from
    resampling whole clusters (seeds) with replacement; no interval (NaN) under
    :data:`MIN_CLUSTERS` non-empty clusters."""
    clusters = [np.asarray(c, dtype=float)[np.isfinite(c)] for c in clusters]
    clusters = [c for c in clusters if len(c)]
    if not clusters:
        return np.nan, np.nan, np.nan
    sums = np.array([c.sum() for c in clusters])
    counts = np.array([len(c) for c in clusters], dtype=float)
    mean = float(sums.sum() / counts.sum())
    if len(clusters) < MIN_CLUSTERS:
        return mean, np.nan, np.nan
    pick = np.random.default_rng(seed).integers(0, len(clusters), size=(resamples, len(clusters)))
    boot = sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return mean, float(lo), float(hi)


def claim_test(d, claim: float) -> float:
    """One-sided p of the per-seed differences ``d`` against a claimed effect: H0 "the true mean
    difference is ``claim``", H1 "it is smaller in the claim's direction" (nearer 0 or beyond
    it). A small p rules the claim out at these seeds (the paired t test; without a spread the
    exact sign test of the seeds on the claim's far side, as :func:`paired_seed_test` does).
    NaN without a claim or under two seeds."""
    from scipy import stats

    d = np.asarray(d, dtype=float)
    d = d[np.isfinite(d)]
    if not (np.isfinite(claim) and claim != 0) or len(d) < 2:
        return np.nan
    short = "less" if claim > 0 else "greater"  # H1: the difference falls short of the claim
    if d.std(ddof=1) > 0:
        return float(stats.ttest_1samp(d, claim, alternative=short).pvalue)
    above, below, _ = sign_test(d - claim)
    behind, beyond = (below, above) if claim > 0 else (above, below)
    if not behind + beyond:
        return 1.0
    return float(stats.binomtest(behind, behind + beyond, 0.5, alternative="greater").pvalue)


def claim_verdict(p_adjusted: float, alpha: float = 0.05) -> str:
    """ "ruled out" when the adjusted claim test rejects at ``alpha``; "not ruled out"; "" with
    no claim to test."""
    if not np.isfinite(p_adjusted):
        return ""
    return "ruled out" if p_adjusted < alpha else "not ruled out"


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p values (NaN stays NaN and is not counted in the family)."""
    p = np.asarray(p, dtype=float)
    out = np.full(len(p), np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    if not len(ok):
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    m = len(order)
    adjusted = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p[order]))
    out[order] = adjusted
    return out


def verdict(difference: float, p_adjusted: float, alpha: float = 0.05) -> str:
    """ "higher" / "lower" when the adjusted test rejects at ``alpha``, else "cannot tell"."""
    if not np.isfinite(p_adjusted) or p_adjusted >= alpha:
        return "cannot tell"
    return "higher" if difference > 0 else "lower"


def seeds_for_power(sd: float, effect: float, power: float = 0.8, alpha: float = 0.05, most: int = 10_000):
    """The fewest paired seeds whose t test detects a true mean difference ``effect`` with
    ``power`` at two-sided ``alpha``, given the per-seed differences' standard deviation ``sd``
    (the normal-approximation power of the paired t test); NaN without a spread to go on."""
    from scipy import stats

    if not (np.isfinite(sd) and sd > 0 and np.isfinite(effect) and effect != 0):
        return np.nan
    for n in range(2, most + 1):
        if (stats.t.ppf(1 - alpha / 2, n - 1) + stats.t.ppf(power, n - 1)) * sd / np.sqrt(n) <= abs(effect):
            return n
    return np.nan
