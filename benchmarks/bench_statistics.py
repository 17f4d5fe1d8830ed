"""The resampled statistics of evaluate and table3 (docs/benchmarks.md), each against the
library call it replaced, in one process on synthetic data of the default run's size:

- the event bootstrap's ROC AUC and PR AUC: scikit-learn per resample vs
  :func:`lcew.risk.warning_scores.ranking_scores` over all resamples at once;
- the DRAC tail's GPD fits: ``scipy.stats.genpareto.fit(floc=0)`` vs
  :func:`lcew.simulation.tail.gpd_fit` (scipy's start and Nelder-Mead on a leaner objective).

Both results are compared value for value.

    python benchmarks/bench_statistics.py [--samples 800] [--resamples 500] [--fits 300]   # ~1 min
"""

from __future__ import annotations

import harness  # first: one thread for every numeric library (benchmarks/harness.py)

# isort: split

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import stats
from sklearn.metrics import average_precision_score, roc_auc_score

from lcew.risk.warning_scores import ranking_scores
from lcew.simulation.tail import gpd_fit

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=800, help="ego samples (the default test set: ~800)")
    ap.add_argument("--resamples", type=int, default=500, help="conf/evaluate.yaml scoring.bootstrap")
    ap.add_argument("--fits", type=int, default=300, help="GPD fits (table3: a few thousand)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/statistics.json")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.samples
    true = rng.random(n) < 0.3
    score = np.round(rng.normal(size=n) + true, 2)  # rounded: ties, as a warner's scores have
    weights = rng.multinomial(n, np.full(n, 1 / n), size=args.resamples).astype(float)

    t0 = time.perf_counter()
    library = np.array(
        [
            (
                roc_auc_score(true, score, sample_weight=w),
                average_precision_score(true, score, sample_weight=w),
            )
            for w in weights
        ]
    )
    t_library = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = ranking_scores(true, score, weights)
    t_ours = time.perf_counter() - t0

    samples = []
    for k in range(args.fits):
        x = stats.genpareto.rvs(
            rng.uniform(-0.3, 0.5),
            scale=rng.uniform(0.2, 1.5),
            size=int(rng.integers(20, 200)),
            random_state=rng,
        )
        samples.append(np.round(x, 2) if k % 2 else x)
    t0 = time.perf_counter()
    scipy_fits = [stats.genpareto.fit(x, floc=0.0) for x in samples]
    t_scipy = time.perf_counter() - t0
    t0 = time.perf_counter()
    our_fits = [gpd_fit(x) for x in samples]
    t_fit = time.perf_counter() - t0
    same = sum((c, s) == f for (c, _, s), f in zip(scipy_fits, our_fits))

    harness.write_results(
        {
            "ranking": {
                "samples": n,
                "resamples": args.resamples,
                "sklearn_s": round(t_library, 3),
                "ranking_scores_s": round(t_ours, 4),
                "speedup": round(t_library / t_ours, 1),
                "max_abs_difference": float(np.abs(library - ours).max()),
            },
            "gpd": {
                "fits": args.fits,
                "scipy_fit_s": round(t_scipy, 3),
                "gpd_fit_s": round(t_fit, 3),
                "speedup": round(t_scipy / t_fit, 2),
                "identical_fits": same,
            },
        },
        args.out,
    )


if __name__ == "__main__":
    main()
