"""Stage `mi`: precompute the adjacency sequences (MI, L2, L) of every sample
(``lcew-mi mi.window=40 'kernels=[mi,mi_displacement,l2,l]'``)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import DictConfig

from lcew.config import from_mapping
from lcew.data.extraction import read_extraction_meta
from lcew.errors import ConfigError, require_upstream
from lcew.io import atomic_file, write_json
from lcew.kernels.adjacency import KERNELS, MiConfig
from lcew.kernels.precompute import heatmap_figure, kernel_spread, precompute, save, strongest_partners
from lcew.pipeline import stages
from lcew.pipeline.tracking import hash_paths, stage_run

log = logging.getLogger(__name__)


def typed_configs(cfg: DictConfig) -> tuple[MiConfig, tuple[str, ...]]:
    plain = stages.resolved(cfg)
    kernels = tuple(plain["kernels"])
    unknown = [k for k in kernels if k not in KERNELS]
    if unknown or not kernels:
        raise ConfigError("kernels", f"unknown kernel(s) {unknown}; known: {', '.join(KERNELS)}")
    return from_mapping(MiConfig, plain["mi"], "mi"), kernels


def run(cfg: DictConfig) -> dict:
    """The adjacency file, the summary and one MLflow run with heatmaps of a few samples."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    mi_cfg, kernels = typed_configs(cfg)
    extracted_dir = require_upstream(cfg.extracted_dir, "extract")
    meta = read_extraction_meta(extracted_dir)
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "mi"),
        stage="mi",
        params=stages.resolved(cfg),
        run_name="mi",
        tags={"data.hash": hash_paths(extracted_dir)},
    ):
        tracks = pd.read_parquet(
            extracted_dir / "tracks.parquet", columns=["scene", "track_id", "frame_id", "s", "d"]
        )
        samples = pd.read_parquet(extracted_dir / "samples.parquet")
        agents = pd.read_parquet(extracted_dir / "sample_agents.parquet")
        t0 = time.perf_counter()
        adj = precompute(
            tracks,
            samples,
            agents,
            meta.obs_frames,
            kernels,
            mi_cfg,
            n_jobs=cfg.n_jobs,
            progress=cfg.progress,
        )
        wall = time.perf_counter() - t0
        with atomic_file(Path(cfg.out_file)) as tmp:
            save(adj, tmp)
        n = adj.n_agents
        pair_steps = int((adj.obs_frames * n * (n - 1) // 2).sum())
        summary = {
            "samples": int(len(n)),
            "agents_mean": float(n.mean()),
            "agents_max": int(n.max()),
            "pair_steps": pair_steps,
            "wall_time_s": round(wall, 1),
            "ms_per_sample": round(1000 * wall / len(n), 2),
            "n_jobs": cfg.n_jobs,
        }
        for k, per in adj.values.items():
            flat = np.concatenate([a.ravel() for a in per])
            summary[f"{k}_mean"] = float(flat.mean())
            summary[f"{k}_nonzero_share"] = float((flat > 0).mean())
        spread = kernel_spread(adj, dict(zip(samples["sample_id"].astype(int), samples["split"])))
        for r in spread.itertuples():
            summary[f"{r.kernel}_within_sample_cv_{r.split}"] = round(r.within_cv, 4)
            summary[f"{r.kernel}_within_sample_std_{r.split}"] = round(r.within_std, 5)
        write_json(cfg.summary_file, summary)
        mlflow.log_metrics({k: float(v) for k, v in summary.items()})
        mlflow.log_table(spread, artifact_file="kernel_spread.json")
        if cfg.figures.samples > 0:
            rng = np.random.default_rng(cfg.figures.seed)
            pos = sorted(rng.choice(len(n), size=min(cfg.figures.samples, len(n)), replace=False).tolist())
            sids = [int(adj.sample_id[p]) for p in pos]
            mlflow.log_figure(heatmap_figure(adj, pos, sids), "adjacency_heatmaps.png")
            mlflow.log_dict(
                {str(s): strongest_partners(adj, p) for p, s in zip(pos, sids)}, "strongest_partners.json"
            )
        log.info(
            "adjacency of %d samples (%d pair-steps) for %s in %.0f s (%.1f ms/sample)",
            len(n),
            pair_steps,
            ", ".join(kernels),
            wall,
            summary["ms_per_sample"],
        )
    return summary


@stages.stage_main("mi")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
