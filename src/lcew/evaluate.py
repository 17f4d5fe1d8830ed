"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import headline, stages
from lcew.config import check_int, from_mapping
from lcew.errors import require_upstream
from lcew.models.evaluation import evaluate_stage
from lcew.models.publish import publish_predictors
from lcew.risk.warnings import WarningConfig


def run(cfg: DictConfig) -> dict:
    plain = stages.resolved(cfg)
    warning_cfg = from_mapping(WarningConfig, plain["warning"], "warning")
    for path, stage in (
        (cfg.extracted_dir, "extract"),
        (cfg.adjacency_file, "mi"),
        (cfg.models_dir, "train"),
    ):
        require_upstream(path, stage)
    flat, warnings = evaluate_stage(
        Path(cfg.models_dir),
        Path(cfg.extracted_dir),
        Path(cfg.adjacency_file),
        Path(cfg.out_dir),
        Path(cfg.summary_file),
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, "evaluate"),
        params=stages.resolved(cfg),
        figure_model=cfg.figures.model,
        figure_samples=cfg.figures.samples,
        warning_cfg=warning_cfg,
        warnings_cfg=plain["warnings"],
        batch_size=check_int("batch_size", plain["batch_size"], minimum=1),
    )
    if cfg.registry.enabled:
        # the trained predictors as MLflow models of their training runs; the warner's registered
        publish_predictors(
            Path(cfg.models_dir),
            Path(cfg.extracted_dir),
            Path(cfg.adjacency_file),
            store_dir=cfg.tracking.store_dir,
            register_model=cfg.registry.model,
            register_horizon=warning_cfg.horizon,
            name=cfg.registry.name,
            alias=cfg.registry.alias,
        )
    headline.write(cfg.metrics_file, headline.evaluation(flat, warnings, warner=cfg.registry.model))
    return flat


@stages.stage_main("evaluate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
