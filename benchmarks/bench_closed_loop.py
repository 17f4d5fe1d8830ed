"""Closed-loop overhead benchmark (docs/decisions.md, "Targets": LCEW at 25 % penetration <= 1.5x
the wall time of the same SUMO run without warnings), in one process: the same seed and
scenario run without a warner, with the TTC warner and with the LCEW warner (the trained
STGCNN-MI at 2 s), and the ratio of each run's wall time to the no-warning run's. Also splits
the time into SUMO stepping and the warning loop (states, ROI, MI, inference, OBB, reactions),
counts ego-steps, and per warner step (all egos of a step in one batch) its latency (p50 / p99),
its egos and the ROI sizes the scenario produces (largest, p99): the size bench_risk.py times.

    python benchmarks/bench_closed_loop.py [--measured-min 15] [--penetration 0.25]   # ~4 min

Needs the pipeline's checkpoint (``dvc repro train@stgcnn_mi-20-0``) and extraction.
"""

from __future__ import annotations

import harness  # first: one thread for every numeric library (benchmarks/harness.py)

# isort: split

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.stats  # noqa: F401 (the reactions' truncnorm: else the LCEW run's first reaction imports it, 0.6 s in its timing)
import torch
from hydra import compose, initialize_config_dir

from lcew.config import from_mapping
from lcew.data.extraction import read_extraction_meta
from lcew.pipeline import stages
from lcew.pipeline.online_warner import warner_from_config
from lcew.simulation.closed_loop import ClosedLoopConfig, run_closed_loop
from lcew.simulation.config import ScenarioConfig, SimConfig

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup-min", type=float, default=5.0)
    ap.add_argument("--measured-min", type=float, default=15.0)
    ap.add_argument("--penetration", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warners", default="none,ttc,lcew")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/closed_loop.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    os.chdir(ROOT)
    rows = {}
    for kind in args.warners.split(","):
        with initialize_config_dir(config_dir=stages.CONF_DIR, version_base=stages.HYDRA_VERSION):
            cfg = compose(
                "simulate",
                [
                    f"warning={kind}",
                    f"penetration={args.penetration}",
                    f"seed={args.seed}",
                    f"sim.warmup_min={args.warmup_min}",
                    f"closed_loop.measured_min={args.measured_min}",
                ],
            )
        plain = stages.resolved(cfg)
        scenario = from_mapping(ScenarioConfig, plain["scenario"], "scenario")
        sim = from_mapping(SimConfig, plain["sim"], "sim")
        cl = from_mapping(ClosedLoopConfig, plain["closed_loop"], "closed_loop")
        meta = read_extraction_meta(Path(cfg.extracted_dir))
        warner = (
            None
            if kind == "none"
            else warner_from_config(
                stages.resolved(cfg), obs_frames=meta.obs_frames, store_dir=cfg.tracking.store_dir
            )
        )
        steps = []  # per warner step: seconds, egos, largest ROI
        if warner is not None:
            step = warner.step

            def timed(states, egos, step=step, warner=warner, steps=steps):
                t0 = time.perf_counter()
                out = step(states, egos)
                sizes = [len(warner.last_roi[e]) for e in out]
                steps.append((time.perf_counter() - t0, len(out), max(sizes, default=0)))
                return out

            warner.step = timed
        with tempfile.TemporaryDirectory() as work:
            t0 = time.perf_counter()
            r = run_closed_loop(scenario, sim, dataclasses.replace(cl), warner, Path(work), progress=False)
            wall = time.perf_counter() - t0
        s = r.summary
        rows[kind] = {
            "wall_s": round(wall, 2),
            "sumo_s": s["wall_sumo_s"],
            "warner_s": s["wall_warner_s"],
            "ego_steps": s["ego_steps"],
            "ego_steps_warned": s["ego_steps_warned"],
            "reactions": s["reactions"],
            "throughput": s["throughput"],
            "warner_ms_per_ego_step": round(1e3 * s["wall_warner_s"] / max(s["ego_steps"], 1), 3),
        }
        busy = [x for x in steps if x[1]]  # steps with an ego asked about
        if busy:
            sec, egos, roi = (np.array(c, dtype=float) for c in zip(*busy))
            rows[kind].update(
                warner_step_ms_p50=round(1e3 * float(np.percentile(sec, 50)), 3),
                warner_step_ms_p99=round(1e3 * float(np.percentile(sec, 99)), 3),
                egos_per_step_mean=round(float(egos.mean()), 2),
                egos_per_step_max=int(egos.max()),
                roi_size_max=int(roi.max()),
                roi_size_p99=float(np.percentile(roi, 99)),
            )
    base = rows["none"]["wall_s"] if "none" in rows else None
    for row in rows.values():
        row["ratio_to_none"] = round(row["wall_s"] / base, 3) if base else None
    out = {
        "warmup_min": args.warmup_min,
        "measured_min": args.measured_min,
        "penetration": args.penetration,
        "seed": args.seed,
        "runs": rows,
        "target_ratio": 1.5,
    }
    harness.write_results(out, args.out)


if __name__ == "__main__":
    main()
