"""MI precompute benchmark (DESIGN.md §5): vectorised KSG adjacency vs a per-pair
scikit-learn loop at the same estimator settings, in one process, on the same data.

    python benchmarks/bench_mi.py [--vehicles 20] [--repeats 50]

Prints pair-steps per second of both, their ratio (target >= 50x), the largest difference of
the values, and the latency of one newest-A_t update for ROIs of 10/20/40 vehicles (p50/p99).
Runs on one thread.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from sklearn.feature_selection import mutual_info_regression  # noqa: E402

from lcew.kernels.adjacency import MiConfig, mi_adjacency, mi_adjacency_step  # noqa: E402


def roi_history(n_vehicles: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Congested-traffic-like (s, d) histories: slow drift, stop-and-go noise, lane offsets."""
    rng = np.random.default_rng(seed)
    speed = 3.0 + np.cumsum(rng.normal(0, 0.05, size=(n_vehicles, frames)), axis=1)
    s = np.cumsum(0.1 * speed, axis=1) + rng.uniform(-150, 30, size=(n_vehicles, 1))
    d = -1.75 - 3.5 * rng.integers(0, 3, size=(n_vehicles, 1)) + np.cumsum(
        rng.normal(0, 0.02, size=(n_vehicles, frames)), axis=1)
    return np.stack([s, d], axis=-1), np.ones((n_vehicles, frames), dtype=bool)


def sklearn_adjacency(pos: np.ndarray, cfg: MiConfig) -> np.ndarray:
    """The per-pair reference: 4 `mutual_info_regression` calls per pair, max of them."""
    n = pos.shape[0]
    w = pos[:, -cfg.window:, :]
    a = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            a[i, j] = a[j, i] = max(
                mutual_info_regression(w[i, :, u].reshape(-1, 1), w[j, :, v],
                                       n_neighbors=cfg.k, random_state=0)[0]
                for u in (0, 1) for v in (0, 1))
    return a


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicles", type=int, default=20)
    parser.add_argument("--steps", type=int, default=3, help="steps timed in the sklearn loop")
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    cfg = MiConfig()
    pos, valid = roi_history(args.vehicles, cfg.window + args.steps, seed=0)
    pairs = args.vehicles * (args.vehicles - 1) // 2

    t0 = time.perf_counter()
    ref = [sklearn_adjacency(pos[:, :cfg.window + t], cfg) for t in range(1, args.steps + 1)]
    t_sklearn = time.perf_counter() - t0
    steps = np.arange(cfg.window, cfg.window + args.steps)
    mi_adjacency(pos, valid, steps, cfg)          # warm-up
    t0 = time.perf_counter()
    for _ in range(5):
        ours = mi_adjacency(pos, valid, steps, cfg)
    t_ours = (time.perf_counter() - t0) / 5
    diff = float(max(np.abs(o - r).max() for o, r in zip(ours, ref)))

    latency = {}
    for n in (10, 20, 40):
        p, v = roi_history(n, cfg.window, seed=n)
        mi_adjacency_step(p, v, cfg)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            mi_adjacency_step(p, v, cfg)
            times.append(time.perf_counter() - t0)
        latency[n] = {"p50_ms": 1e3 * float(np.percentile(times, 50)),
                      "p99_ms": 1e3 * float(np.percentile(times, 99))}

    result = {
        "vehicles": args.vehicles, "window": cfg.window, "k": cfg.k,
        "sklearn_pair_steps_per_s": pairs * args.steps / t_sklearn,
        "vectorised_pair_steps_per_s": pairs * args.steps / t_ours,
        "ratio": t_sklearn / t_ours,
        "max_abs_difference_nats": diff,
        "newest_step_latency": latency,
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
