"""Closed-loop overhead benchmark (DESIGN.md §5: with warnings <= 3x the wall time of the
same SUMO run without them), in one process: the same seed and scenario run without a warner,
with the TTC warner and with the LCEW warner (the trained STGCNN-MI at 2 s), and the ratio of
each run's wall time to the no-warning run's. Also splits the time into SUMO stepping and the
warning loop (states, ROI, MI, inference, OBB, reactions).

    python benchmarks/bench_closed_loop.py [--measured-min 15] [--penetration 0.25]   # ~8 min

Needs the pipeline's checkpoint (``dvc repro simulate_lcew`` or the train stage).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from lcew import stages  # noqa: E402
from lcew.simulation.closed_loop import ClosedLoopConfig, run_closed_loop  # noqa: E402
from lcew.simulation.config import ScenarioConfig, SimConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup-min", type=float, default=5.0)
    ap.add_argument("--measured-min", type=float, default=15.0)
    ap.add_argument("--penetration", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--checkpoint", default=str(ROOT / "models/stgcnn_mi/h20/seed0/best.ckpt"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    sim_cfg = OmegaConf.load(ROOT / "conf/simulate.yaml")
    warner_params = {k: v for k, v in OmegaConf.to_container(sim_cfg.warner).items() if k != "horizon"}
    scenario = ScenarioConfig()
    sim = SimConfig(seed=args.seed, warmup_min=args.warmup_min, penetration=args.penetration)
    cl = ClosedLoopConfig(measured_min=args.measured_min)
    rows = {}
    for kind in ("none", "ttc", "lcew"):
        warner = None if kind == "none" else stages.make_warner(
            kind, warner_params, checkpoint=args.checkpoint,
            mi_config_file=str(ROOT / "conf/mi.yaml"), obs_frames=20, horizon=20)
        with tempfile.TemporaryDirectory() as work:
            t0 = time.perf_counter()
            r = run_closed_loop(scenario, sim, cl, warner, Path(work), progress=False)
            wall = time.perf_counter() - t0
        rows[kind] = {"wall_s": round(wall, 2), "sumo_s": r.summary["wall_sumo_s"],
                      "warner_s": r.summary["wall_warner_s"], "warnings": r.summary["warnings"],
                      "throughput": r.summary["throughput"]}
    base = rows["none"]["wall_s"]
    for kind, row in rows.items():
        row["ratio_to_none"] = round(row["wall_s"] / base, 2)
    print(json.dumps({"warmup_min": args.warmup_min, "measured_min": args.measured_min,
                      "penetration": args.penetration, "seed": args.seed, "runs": rows,
                      "target_ratio": 3.0}, indent=2))


if __name__ == "__main__":
    main()
