"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows)."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from lcew import stages
from lcew.models.evaluation import evaluate_stage


def run(cfg: DictConfig) -> dict:
    return evaluate_stage(Path(cfg.models_dir), Path(cfg.extracted_dir), Path(cfg.adjacency_file),
                          Path(cfg.out_dir), Path(cfg.metrics_file), store_dir=cfg.tracking.store_dir,
                          experiment=stages.experiment_name(cfg, "evaluate"),
                          params=stages.resolved(cfg), figure_model=cfg.figures.model,
                          figure_samples=cfg.figures.samples)


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="evaluate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
