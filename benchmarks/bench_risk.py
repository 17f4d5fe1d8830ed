"""Risk benchmarks (DESIGN.md §5), in one process, one thread:

* the vectorised OBB test against a per-pair shapely loop on seeded random box pairs
  (speed ratio, target >= 20x, and agreement of the verdicts);
* ``Warner.step`` latency for ROIs of 10/20/40 vehicles at F = 20 and 40, with the newest MI
  step, a batched STGCNN-MI forward pass (untrained weights: same cost) and all-pairs OBB
  (p50/p99; target p99 <= 10 ms at 40 vehicles, F = 40).

    python benchmarks/bench_risk.py [--pairs 100000] [--frames 60]
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import shapely  # noqa: E402
import torch  # noqa: E402

from lcew.models.module import TrajectoryPredictor  # noqa: E402
from lcew.risk.obb import obb_overlap  # noqa: E402
from lcew.risk.warner import Warner, WarnerConfig  # noqa: E402


def corners(c, psi, length, width):
    u = np.stack([np.cos(psi), np.sin(psi)], -1)
    n = np.stack([-u[:, 1], u[:, 0]], -1)
    return np.stack([c + sl * length[:, None] / 2 * u + sw * width[:, None] / 2 * n
                     for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))], axis=1)


def bench_obb(n: int) -> dict:
    rng = np.random.default_rng(0)
    ca, cb = rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2))
    pa, pb = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    la, lb, wa, wb = (rng.uniform(1, 6, n), rng.uniform(1, 6, n), rng.uniform(0.5, 3, n),
                      rng.uniform(0.5, 3, n))
    qa, qb = corners(ca, pa, la, wa), corners(cb, pb, lb, wb)
    t0 = time.perf_counter()
    ref = np.array([shapely.Polygon(qa[k]).intersects(shapely.Polygon(qb[k])) for k in range(n)])
    t_shapely = time.perf_counter() - t0
    obb_overlap(ca, pa, la, wa, cb, pb, lb, wb)
    t0 = time.perf_counter()
    ours = obb_overlap(ca, pa, la, wa, cb, pb, lb, wb)
    t_ours = time.perf_counter() - t0
    return {"pairs": n, "shapely_s": t_shapely, "vectorised_s": t_ours,
            "ratio": t_shapely / t_ours, "agreement": float((ours == ref).mean()),
            "collision_share": float(ref.mean())}


def congested_frame(n: int, t: int, rng) -> pd.DataFrame:
    lane = np.arange(n) % 3
    s = -200.0 + (np.arange(n) // 3) * 7.5 + 0.3 * t
    return pd.DataFrame({"track_id": np.arange(1, n + 1), "s": s + rng.normal(0, 0.05, n),
                         "d": -1.75 - 3.5 * lane + rng.normal(0, 0.05, n), "v_s": 3.0, "v_d": 0.0,
                         "psi_rel": 0.0, "length": 4.5, "width": 1.8, "lane": lane})


def bench_warner(n: int, horizon: int, repeats: int) -> dict:
    torch.set_num_threads(1)
    cfg = WarnerConfig(obs_frames=20, horizon=horizon, kernel="mi")
    model = TrajectoryPredictor(kernel="mi", obs_frames=20, horizon=horizon).eval()
    warner = Warner(cfg, predictor=lambda x, a, m: model(x, a, m))
    rng = np.random.default_rng(n)
    # track i + 1 drives in lane i % 3: the front vehicle of the middle lane sees all n
    ego = 1 + max(i for i in range(n) if i % 3 == 1)
    for t in range(cfg.obs_frames + cfg.mi.window):     # warm-up: fill history and MI cache
        warner.step(congested_frame(n, t, rng), egos=[ego])
    times, sizes = [], []
    for t in range(repeats):
        frame = congested_frame(n, 100 + t, rng)
        t0 = time.perf_counter()
        warner.step(frame, egos=[ego])
        times.append(time.perf_counter() - t0)
        sizes.append(len(warner.last_roi[ego]))
    return {"vehicles": n, "horizon": horizon, "roi_size": int(np.median(sizes)),
            "p50_ms": 1e3 * float(np.percentile(times, 50)),
            "p99_ms": 1e3 * float(np.percentile(times, 99))}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=60)
    args = parser.parse_args()
    out = {"obb": bench_obb(args.pairs),
           "warner_step": [bench_warner(n, h, args.repeats) for h in (20, 40) for n in (10, 20, 40)]}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
