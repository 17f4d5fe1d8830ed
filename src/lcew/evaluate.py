"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows,
paired verdicts) and the offline warning table, one MLflow run, the predictors published.
The stage joins the predictors (:mod:`lcew.models.evaluation`) and the warnings
(:mod:`lcew.risk.evaluation`): its orchestration lives here, above both."""

from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from lcew import headline, stages
from lcew.config import check_int, from_mapping
from lcew.errors import DataError, require_upstream
from lcew.io import atomic_dir, write_json
from lcew.models.evaluation import (
    DETERMINISTIC,
    applicable_cells,
    check_test_split,
    evaluate_cells,
    markdown_table2,
    markdown_verdicts,
    paired_verdicts,
    prediction_figure,
    table2,
)
from lcew.models.training import find_cells, load_predictor
from lcew.registry import publish_predictors
from lcew.risk.evaluation import evaluate_warnings, pr_figure
from lcew.risk.warnings import WarningConfig
from lcew.tracking import hash_paths, stage_run

log = logging.getLogger(__name__)


def warning_table(
    cells: pd.DataFrame,
    extracted_dir: Path,
    adjacency_file: Path,
    warning_cfg,
    options: dict,
    batch_size: int = 32,
):
    """Offline warnings of each model trained at the warning horizon (first seed), CV and TTC."""
    horizon = warning_cfg.horizon
    at_h = cells[cells["horizon"] == horizon].sort_values(["model", "seed"]).groupby("model").first()
    predictors = {}
    for model_name, row in at_h.iterrows():
        model = load_predictor(row["checkpoint"])
        predictors[model_name] = (model, model.hparams.kernel)
    predictors["cv"] = (None, "l2")
    return evaluate_warnings(
        predictors,
        extracted_dir,
        adjacency_file,
        warning_cfg,
        match_tolerance_frames=int(options["match_tolerance_frames"]),
        pr_thw_buffers=tuple(options["pr_thw_buffers"]),
        pr_ttc_thresholds=tuple(options["pr_ttc_thresholds"]),
        batch_size=batch_size,
    )


def evaluate_stage(
    models_dir: Path,
    extracted_dir: Path,
    adjacency_file: Path,
    out_dir: Path,
    summary_file: Path,
    store_dir,
    experiment: str,
    params: dict,
    figure_model: str = "stgcnn_mi",
    figure_samples: int = 2,
    warning_cfg=None,
    warnings_cfg: dict | None = None,
    batch_size: int = 32,
) -> tuple[dict, dict]:
    """Table 2 and the offline warning table; returns both flattened ({} without warnings)."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    cells = find_cells(models_dir)
    if cells.empty:
        raise DataError(
            "no trained cells (models/<model>/h<horizon>/seed<seed>/best.ckpt)", file=str(models_dir)
        )
    check_test_split(extracted_dir)
    cells = applicable_cells(cells, extracted_dir, adjacency_file)
    with stage_run(
        store_dir,
        experiment,
        stage="evaluate",
        params=params,
        run_name="table2",
        tags={"data.hash": hash_paths(extracted_dir, adjacency_file)},
        datasets={
            "samples": (extracted_dir, "evaluation"),
            "adjacency": (adjacency_file, "evaluation"),
            "models": (models_dir, "evaluation"),
        },
    ):
        # inference only: the batch size changes speed, not results (eval-mode batch norm, masks)
        long = evaluate_cells(cells, extracted_dir, adjacency_file, batch_size)
        t2 = table2(long)
        verdicts = paired_verdicts(long)
        warn_table = curves = None
        warn_flat = {}
        if warning_cfg is not None and warning_cfg.horizon in set(cells["horizon"]):
            warn_pairs, warn_egos, warn_table, curves = warning_table(
                cells, extracted_dir, adjacency_file, warning_cfg, warnings_cfg, batch_size
            )
        with atomic_dir(out_dir) as tmp:
            if warn_table is not None:
                warn_pairs.to_parquet(tmp / "warnings_pairs.parquet", index=False)
                warn_egos.to_csv(tmp / "warnings_per_sample.csv", index=False)
                warn_table.to_csv(tmp / "warnings.csv", index=False)
                (tmp / "warnings.md").write_text(warn_table.to_markdown(index=False, floatfmt=".3f"))
                curves.to_csv(tmp / "warning_pr.csv", index=False)
            long.to_csv(tmp / "errors_long.csv", index=False)
            t2.to_csv(tmp / "table2.csv", index=False)
            verdicts.to_csv(tmp / "verdicts.csv", index=False)
            n_seeds = int(long.loc[~long["model"].isin(DETERMINISTIC), "seed"].nunique())
            md = (
                "## Table 2 - all ROI vehicles (mean ± 95 % interval over seeds; bold: lowest)\n\n"
                + markdown_table2(t2, "all")
                + "\n## Ego vehicle only\n\n"
                + markdown_table2(t2, "ego")
                + f"\n## Verdicts - all ROI vehicles ({n_seeds} training seed(s))\n\n"
                "Paired differences in metres (model − reference, seed by seed on the same test\n"
                "windows; negative: the model errs less), 95 % t interval over seeds, and the verdict.\n\n"
                + markdown_verdicts(verdicts, "all")
                + "\n## Verdicts - ego vehicle only\n\n"
                + markdown_verdicts(verdicts, "ego")
            )
            (tmp / "table2.md").write_text(md)
        flat = {f"{r.model}/h{r.horizon}/{r.vehicles}/{r.metric}": float(r.mean) for r in t2.itertuples()}
        write_json(summary_file, flat)
        if warn_table is not None:
            mlflow.log_table(warn_table, artifact_file="warnings.json")
            warn_flat = {
                f"{r['warner']}/{r['level']}/{r['stratum']}/{k}": (None if pd.isna(r[k]) else float(r[k]))
                for r in warn_table.to_dict("records")
                for k in (
                    "prevalence",
                    "precision",
                    "recall",
                    "f1",
                    "lead_time_s_mean",
                    "timing_error_s_mean",
                    "location_match",
                    "tp",
                    "fp",
                    "fn",
                    "tn",
                )
            }
            write_json(Path(warnings_cfg["summary_file"]), warn_flat)
            curves_file = Path(warnings_cfg["curves_file"])
            curves_file.parent.mkdir(parents=True, exist_ok=True)
            curves.to_csv(curves_file, index=False)
            mlflow.log_metrics(
                {
                    f"warn_{k.replace('/', '_')}": v
                    for k, v in warn_flat.items()
                    if v is not None and "/all/" in k
                }
            )
            mlflow.log_figure(pr_figure(curves), "warning_pr.png")
            log.info(
                "offline warnings at h=%d:\n%s",
                warning_cfg.horizon,
                warn_table[warn_table["stratum"] == "all"].to_string(index=False),
            )
        mlflow.log_metrics({k.replace("/", "_"): v for k, v in flat.items()})
        mlflow.log_table(t2, artifact_file="table2.json")
        mlflow.log_table(verdicts, artifact_file="verdicts.json")
        decided = verdicts.loc[verdicts["vehicles"] == "all", "verdict"].str.split(" ").str[0]
        mlflow.log_metrics({f"verdicts_{k}": int(v) for k, v in decided.value_counts().items()})
        mlflow.log_artifacts(str(out_dir))
        if figure_samples and figure_model in set(cells["model"]):
            h = int(cells[cells["model"] == figure_model]["horizon"].min())
            mlflow.log_figure(
                prediction_figure(cells, extracted_dir, adjacency_file, figure_model, h, figure_samples),
                f"predictions_{figure_model}_h{h}.png",
            )
        log.info("Table 2 over %d cells:\n%s", len(cells), markdown_table2(t2, "all"))
    return flat, warn_flat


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
    write_json(cfg.metrics_file, headline.evaluation(flat, warnings, warner=cfg.registry.model))
    return flat


@stages.stage_main("evaluate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
