"""Stage `mi`: precompute the adjacency sequences (MI, L2, L) of every sample
(``python -m lcew.mi mi.window=40 'kernels=[mi,mi_displacement,l2,l]'``)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import stages
from lcew.config import from_mapping
from lcew.errors import ConfigError, require_upstream
from lcew.kernels.adjacency import KERNELS, MiConfig
from lcew.kernels.precompute import precompute_stage


def typed_configs(cfg: DictConfig) -> tuple[MiConfig, tuple[str, ...]]:
    plain = stages.resolved(cfg)
    kernels = tuple(plain["kernels"])
    unknown = [k for k in kernels if k not in KERNELS]
    if unknown or not kernels:
        raise ConfigError("kernels", f"unknown kernel(s) {unknown}; known: {', '.join(KERNELS)}")
    return from_mapping(MiConfig, plain["mi"], "mi"), kernels


def run(cfg: DictConfig) -> dict:
    mi_cfg, kernels = typed_configs(cfg)
    require_upstream(cfg.extracted_dir, "extract")
    return precompute_stage(
        Path(cfg.extracted_dir),
        Path(cfg.out_file),
        Path(cfg.summary_file),
        kernels,
        mi_cfg,
        n_jobs=cfg.n_jobs,
        progress=cfg.progress,
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, "mi"),
        params=stages.resolved(cfg),
        figure_samples=cfg.figures.samples,
        figure_seed=cfg.figures.seed,
    )


@stages.stage_main("mi")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
