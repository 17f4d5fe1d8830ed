"""Peaks over threshold (issue 26 item 1): the tail of the per-vehicle max DRAC beyond what a
few seeds can count.

A share of vehicles above 3 m/s² is 0 in most cells when the tail holds ~1 % of them; a
generalised Pareto distribution (GPD) fitted to the excesses over a lower threshold ``u``
extrapolates it: ``P(X > x) = n_u / n * S_GPD(x - u)`` (Pickands–Balkema–de Haan; Coles 2001,
ch. 4). Infinite values (a closing pair already overlapping) exceed every level and are counted,
not fitted. Intervals resample seeds (the cluster: vehicles of one run share its traffic), and
a comparison resamples the same seeds in both arms (they are paired by seed); under
``MIN_CLUSTERS`` seeds there is no interval and no verdict.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import optimize, special, stats

from lcew.simulation.inference import MIN_CLUSTERS

TAIL_COLUMNS = (
    "penetration",
    "warning",
    "seeds",
    "vehicles",
    "threshold",
    "exceedances",
    "shape",
    "scale",
    "level",
    "p_empirical",
    "p_pot",
    "p_pot_ci95_low",
    "p_pot_ci95_high",
    "note",
)


#: scipy's penalty per sample outside the support (``rv_continuous._nnlf_and_penalty``)
_OUTSIDE_PENALTY = np.log(np.finfo(float).max) * 100


def _gpd_penalized_nll(theta: np.ndarray, excesses: np.ndarray) -> float:
    """scipy's penalised negative log-likelihood of the GPD (location 0) at ``(shape, scale)``,
    the same value to the bit (``rv_continuous._penalized_nnlf`` with genpareto's logpdf and
    support), without the generic machinery around it that took 20 ms a fit: table3 fits a
    few thousand bootstrap resamples."""
    c, scale = theta
    if not np.isfinite(c) or scale <= 0:
        return np.inf
    z = excesses / scale
    upper = -1.0 / c if c < 0 else np.inf
    inside = (z >= 0) & (z <= upper)
    outside = len(z) - int(inside.sum())
    if outside:
        z = z[inside]
    logpdf = -special.xlog1py(c + 1.0, c * z) / c if c != 0 else -z
    finite = np.isfinite(logpdf)
    outside += len(logpdf) - int(finite.sum())
    if outside:
        return -np.sum(logpdf[finite]) + outside * _OUTSIDE_PENALTY + len(excesses) * np.log(scale)
    return -np.sum(logpdf) + len(excesses) * np.log(scale)


def gpd_fit(excesses: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood GPD (shape xi, scale sigma) of excesses over the threshold (location
    0): ``scipy.stats.genpareto.fit(excesses, floc=0)`` -- its start, its Nelder-Mead and its
    objective (:func:`_gpd_penalized_nll`), so the same fit (tests/test_tail.py holds it to scipy's)."""
    x = np.asarray(excesses, dtype=float)
    if not np.isfinite(x).all():
        raise ValueError("The data contains non-finite values.")
    shape0, _, scale0 = stats.genpareto._fitstart(x)
    shape, scale = optimize.fmin(_gpd_penalized_nll, [shape0, scale0], args=(x,), disp=0)
    return float(shape), float(scale)


def tail_estimates(values: np.ndarray, threshold: float, levels, min_exceedances: int) -> list[dict]:
    """P(X > level) of ``values`` per level from one GPD fitted to the finite excesses over
    ``threshold`` (NaN, with a note, when fewer than ``min_exceedances`` lie above it)."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    n = len(x)
    inf = np.isinf(x) & (x > 0)
    above = x[~inf & (x > threshold)]
    base = {"vehicles": n, "threshold": threshold, "exceedances": len(above) + int(inf.sum())}
    if len(above) < min_exceedances:
        note = f"{len(above)} finite exceedances of {threshold} (< {min_exceedances}): no fit"
        shape = scale = np.nan
    else:
        note = ""
        shape, scale = gpd_fit(above - threshold)
    out = []
    for level in levels:
        level = float(level)
        p_emp = float((x > level).mean()) if n else np.nan
        if note:
            p = np.nan
        elif level <= threshold:  # inside the data: the count
            p = p_emp
        else:
            survival = stats.genpareto.sf(level - threshold, shape, loc=0.0, scale=scale)
            p = float((len(above) * survival + inf.sum()) / n)
        out.append(
            base
            | {"level": level, "p_empirical": p_emp, "shape": shape, "scale": scale, "p_pot": p, "note": note}
        )
    return out


def tail_estimate(values: np.ndarray, threshold: float, level: float, min_exceedances: int) -> dict:
    """:func:`tail_estimates` at one level."""
    return tail_estimates(values, threshold, [level], min_exceedances)[0]


def _p_pot(arrays: list[np.ndarray], threshold, levels, min_exceedances) -> np.ndarray:
    pooled = np.concatenate(arrays) if arrays else np.zeros(0)
    return np.array([e["p_pot"] for e in tail_estimates(pooled, threshold, levels, min_exceedances)])


def _percentiles(draws: list[np.ndarray], resamples: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """2.5 / 97.5 % per level of the finite draws; NaN where over 10 % of the resamples had no
    fit (no honest interval)."""
    d = np.array(draws).reshape(-1, width)
    lo, hi = np.full(width, np.nan), np.full(width, np.nan)
    for k in range(width):
        ok = d[np.isfinite(d[:, k]), k]
        if len(ok) >= 0.9 * resamples:
            lo[k], hi[k] = np.percentile(ok, 2.5), np.percentile(ok, 97.5)
    return lo, hi


def pot_table(
    samples: dict[tuple[str, float], dict[int, np.ndarray]],
    threshold: float,
    levels,
    min_exceedances: int,
    resamples: int,
    seed: int,
) -> pd.DataFrame:
    """One row per (penetration, warning, level): the GPD tail estimate over the pooled seeds,
    with its cluster-bootstrap interval (seeds resampled). ``samples[(warning, pen)][seed]``:
    the per-vehicle values."""
    levels = [float(v) for v in levels]
    rows = []
    for (warning, pen), by_seed in sorted(samples.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        per_seed = [np.asarray(by_seed[s], dtype=float) for s in sorted(by_seed)]
        pooled = np.concatenate(per_seed) if per_seed else np.zeros(0)
        est = tail_estimates(pooled, threshold, levels, min_exceedances)
        lo = hi = np.full(len(levels), np.nan)
        if len(per_seed) >= MIN_CLUSTERS and np.isfinite(est[0]["p_pot"]):
            rng = np.random.default_rng([seed, int(round(1000 * pen))])
            k = len(per_seed)
            draws = [
                _p_pot([per_seed[i] for i in rng.integers(0, k, k)], threshold, levels, min_exceedances)
                for _ in range(resamples)
            ]
            lo, hi = _percentiles(draws, resamples, len(levels))
        for e, a, b in zip(est, lo, hi):
            rows.append(
                {"penetration": pen, "warning": warning, "seeds": len(per_seed), **e}
                | {"p_pot_ci95_low": a, "p_pot_ci95_high": b}
            )
    return pd.DataFrame(rows, columns=list(TAIL_COLUMNS))


def pot_comparison(
    samples: dict[tuple[str, float], dict[int, np.ndarray]],
    pair: tuple[str, str],
    threshold: float,
    levels,
    min_exceedances: int,
    resamples: int,
    seed: int,
) -> pd.DataFrame:
    """Per penetration and level: the GPD tail probability of arm a minus arm b, with an
    interval from resampling the seeds both ran (paired); NaN where either arm has no fit."""
    a, b = pair
    levels = [float(v) for v in levels]
    rows = []
    for pen in sorted({p for _, p in samples}):
        sa, sb = samples.get((a, pen), {}), samples.get((b, pen), {})
        seeds = sorted(set(sa) & set(sb))

        def diff_of(pick, sa=sa, sb=sb, seeds=seeds):
            return _p_pot([sa[seeds[i]] for i in pick], threshold, levels, min_exceedances) - _p_pot(
                [sb[seeds[i]] for i in pick], threshold, levels, min_exceedances
            )

        diff = diff_of(np.arange(len(seeds))) if seeds else np.full(len(levels), np.nan)
        lo = hi = np.full(len(levels), np.nan)
        if len(seeds) >= MIN_CLUSTERS and np.isfinite(diff).any():
            rng = np.random.default_rng([seed, int(round(1000 * pen)), 1])
            k = len(seeds)
            lo, hi = _percentiles(
                [diff_of(rng.integers(0, k, k)) for _ in range(resamples)], resamples, len(levels)
            )
        for level, d, low, high in zip(levels, diff, lo, hi):
            decided = np.isfinite(low) and (low > 0 or high < 0)
            rows.append(
                {
                    "penetration": pen,
                    "comparison": f"{a} - {b}",
                    "seeds": len(seeds),
                    "level": level,
                    "difference": d,
                    "ci95_low": low,
                    "ci95_high": high,
                    "verdict": ("higher" if low > 0 else "lower") if decided else "cannot tell",
                }
            )
    return pd.DataFrame(rows)
