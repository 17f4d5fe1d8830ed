"""Stage `report`: ``python -m lcew.report`` writes ``reports/index.html`` — Tables 1-3, the
warning evaluation, the safety tables and the figures on one self-contained page (images
embedded, no network) — and logs it to MLflow."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcew import stages
from lcew.config import from_mapping
from lcew.reporting.build import ReportInputs, build_report
from lcew.tracking import stage_run


def run(cfg: DictConfig) -> dict:
    import mlflow

    plain = stages.resolved(cfg)
    inputs = from_mapping(
        ReportInputs, {k: (v if k == "data_name" else Path(v)) for k, v in plain["inputs"].items()}, "inputs"
    )
    out_file = Path(cfg.out_file)
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "report"),
        stage="report",
        params=plain,
        run_name=f"report-{cfg.data.name}",
    ):
        result = build_report(
            inputs,
            out_file,
            store_dir=cfg.tracking.store_dir,
            figure_model=cfg.figures.model,
            figure_samples=cfg.figures.samples,
            heatmap_samples=cfg.figures.heatmap_samples,
            seed=cfg.figures.seed,
        )
        mlflow.log_metrics(
            {
                "sections_complete": sum(result["sections"].values()),
                "figures": result["figures"],
                "tables": result["tables"],
            }
        )
        mlflow.log_artifact(str(out_file))
    return result


@stages.stage_main("report")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
