"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows)."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from lcew import stages
from lcew.config import from_mapping
from lcew.models.evaluation import evaluate_stage
from lcew.risk.warnings import WarningConfig


def run(cfg: DictConfig) -> dict:
    plain = stages.resolved(cfg)
    warning_cfg = from_mapping(WarningConfig, plain["warning"], "warning")
    return evaluate_stage(Path(cfg.models_dir), Path(cfg.extracted_dir), Path(cfg.adjacency_file),
                          Path(cfg.out_dir), Path(cfg.metrics_file), store_dir=cfg.tracking.store_dir,
                          experiment=stages.experiment_name(cfg, "evaluate"),
                          params=stages.resolved(cfg), figure_model=cfg.figures.model,
                          figure_samples=cfg.figures.samples, warning_cfg=warning_cfg,
                          warnings_cfg=plain["warnings"])


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="evaluate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
