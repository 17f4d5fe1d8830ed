"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows,
paired verdicts) and the offline warning table, one MLflow run, the predictors published.
The stage joins the predictors (:mod:`lcew.models.prediction_errors`) and the warnings
(:mod:`lcew.risk.warning_scores`): its orchestration lives here, above both."""

from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from lcew.config import check_int, from_mapping
from lcew.errors import DataError, require_upstream
from lcew.io import atomic_dir, write_json
from lcew.models.prediction_errors import (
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
from lcew.pipeline import headline, stages
from lcew.pipeline.registry import publish_predictors
from lcew.pipeline.tracking import hash_paths, stage_run
from lcew.risk.warning_scores import evaluate_warnings, pr_figure
from lcew.risk.warnings import WarningConfig

log = logging.getLogger(__name__)


def warning_table(
    cells: pd.DataFrame,
    extracted_dir: Path,
    adjacency_file: Path,
    warning_cfg: WarningConfig,
    scoring: dict,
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
        match_tolerance_frames=int(scoring["match_tolerance_frames"]),
        pr_thw_buffers=tuple(scoring["pr_thw_buffers"]),
        pr_ttc_thresholds=tuple(scoring["pr_ttc_thresholds"]),
        batch_size=batch_size,
    )


def run(cfg: DictConfig) -> dict:
    """Table 2 over every trained cell and the offline warning table at ``warning.horizon``, one
    MLflow run with both, the predictors published; returns Table 2 flattened."""
    plain = stages.resolved(cfg)
    warning_cfg = from_mapping(WarningConfig, plain["warning"], "warning")
    batch_size = check_int("batch_size", plain["batch_size"], minimum=1)
    extracted_dir = require_upstream(cfg.extracted_dir, "extract")
    adjacency_file = require_upstream(cfg.adjacency_file, "mi")
    models_dir = require_upstream(cfg.models_dir, "train")
    cells = find_cells(models_dir)
    if cells.empty:
        raise DataError(
            "no trained cells (models/<model>/h<horizon>/seed<seed>/best.ckpt)", file=str(models_dir)
        )
    check_test_split(extracted_dir)
    cells = applicable_cells(cells, extracted_dir, adjacency_file)
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "evaluate"),
        stage="evaluate",
        params=plain,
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
        t2, verdicts = table2(long), paired_verdicts(long)
        scored = None
        if warning_cfg.horizon in set(cells["horizon"]):
            scored = warning_table(
                cells, extracted_dir, adjacency_file, warning_cfg, plain["warnings"], batch_size
            )
        with atomic_dir(Path(cfg.out_dir)) as tmp:
            write_tables(tmp, long, t2, verdicts, scored)
        flat = {f"{r.model}/h{r.horizon}/{r.vehicles}/{r.metric}": float(r.mean) for r in t2.itertuples()}
        write_json(cfg.summary_file, flat)
        warn_flat = {} if scored is None else log_warnings(scored, warning_cfg, plain["warnings"])
        log_table2(flat, t2, verdicts, Path(cfg.out_dir))
        if cfg.figures.samples and cfg.figures.model in set(cells["model"]):
            log_prediction_figure(
                cells, extracted_dir, adjacency_file, cfg.figures.model, cfg.figures.samples
            )
        log.info("Table 2 over %d cells:\n%s", len(cells), markdown_table2(t2, "all"))
    if cfg.registry.enabled:
        # the trained predictors as MLflow models of their training runs; the warner's registered
        publish_predictors(
            models_dir,
            extracted_dir,
            adjacency_file,
            store_dir=cfg.tracking.store_dir,
            register_model=cfg.registry.model,
            register_horizon=warning_cfg.horizon,
            name=cfg.registry.name,
            alias=cfg.registry.alias,
        )
    write_json(cfg.metrics_file, headline.evaluation(flat, warn_flat, warner=cfg.registry.model))
    return flat


def write_tables(folder: Path, long, t2, verdicts, scored) -> None:
    """Table 2 (CSV and Markdown with the verdicts), the per-cell errors and, with ``scored``,
    the warning tables into ``folder``."""
    if scored is not None:
        warn_pairs, warn_egos, warn_table, curves = scored
        warn_pairs.to_parquet(folder / "warnings_pairs.parquet", index=False)
        warn_egos.to_csv(folder / "warnings_per_sample.csv", index=False)
        warn_table.to_csv(folder / "warnings.csv", index=False)
        (folder / "warnings.md").write_text(warn_table.to_markdown(index=False, floatfmt=".3f"))
        curves.to_csv(folder / "warning_pr.csv", index=False)
    long.to_csv(folder / "errors_long.csv", index=False)
    t2.to_csv(folder / "table2.csv", index=False)
    verdicts.to_csv(folder / "verdicts.csv", index=False)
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
    (folder / "table2.md").write_text(md)


#: the columns of the warning table that go to the summary and to MLflow
WARNING_MEASURES = (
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


def log_warnings(scored, warning_cfg: WarningConfig, scoring: dict) -> dict:
    """The warning table flattened into its summary file, the curves file, MLflow metrics and
    the PR figure; returns the flat summary."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    _, _, warn_table, curves = scored
    mlflow.log_table(warn_table, artifact_file="warnings.json")
    warn_flat = {
        f"{r['warner']}/{r['level']}/{r['stratum']}/{k}": (None if pd.isna(r[k]) else float(r[k]))
        for r in warn_table.to_dict("records")
        for k in WARNING_MEASURES
    }
    write_json(Path(scoring["summary_file"]), warn_flat)
    curves_file = Path(scoring["curves_file"])
    curves_file.parent.mkdir(parents=True, exist_ok=True)
    curves.to_csv(curves_file, index=False)
    mlflow.log_metrics(
        {f"warn_{k.replace('/', '_')}": v for k, v in warn_flat.items() if v is not None and "/all/" in k}
    )
    mlflow.log_figure(pr_figure(curves), "warning_pr.png")
    log.info(
        "offline warnings at h=%d:\n%s",
        warning_cfg.horizon,
        warn_table[warn_table["stratum"] == "all"].to_string(index=False),
    )
    return warn_flat


def log_table2(flat: dict, t2, verdicts, out_dir: Path) -> None:
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    mlflow.log_metrics({k.replace("/", "_"): v for k, v in flat.items()})
    mlflow.log_table(t2, artifact_file="table2.json")
    mlflow.log_table(verdicts, artifact_file="verdicts.json")
    decided = verdicts.loc[verdicts["vehicles"] == "all", "verdict"].str.split(" ").str[0]
    mlflow.log_metrics({f"verdicts_{k}": int(v) for k, v in decided.value_counts().items()})
    mlflow.log_artifacts(str(out_dir))


def log_prediction_figure(cells, extracted_dir: Path, adjacency_file: Path, model: str, samples: int) -> None:
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    h = int(cells[cells["model"] == model]["horizon"].min())
    mlflow.log_figure(
        prediction_figure(cells, extracted_dir, adjacency_file, model, h, samples),
        f"predictions_{model}_h{h}.png",
    )


@stages.stage_main("evaluate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
