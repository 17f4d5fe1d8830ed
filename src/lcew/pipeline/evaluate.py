"""Stage `evaluate`: Table 2 (ADE, FDE, RMSE_x, RMSE_y per model and horizon, CV/CA rows,
paired verdicts) and the offline warning table, one MLflow run, the predictors published.
The stage joins the predictors (:mod:`lcew.models.prediction_errors`) and the warnings
(:mod:`lcew.risk.warning_scores`): its orchestration lives here, above both."""

from __future__ import annotations

import logging
from dataclasses import replace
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
from lcew.models.predictor import find_cells, load_predictor
from lcew.pipeline import headline, stages
from lcew.pipeline.registry import publish_predictors
from lcew.pipeline.tracking import hash_paths, stage_run
from lcew.risk.warning_scores import (
    EGO_SUMMARY_COLUMNS,
    WarningEvaluation,
    WarningScoring,
    evaluate_warnings,
    pr_figure,
    roc_figure,
)
from lcew.risk.warnings import WarningConfig

log = logging.getLogger(__name__)


def warning_tables(
    cells: pd.DataFrame,
    extracted_dir: Path,
    adjacency_file: Path,
    warning_cfg: WarningConfig,
    scoring: WarningScoring,
    batch_size: int,
    random_rate_of: str,
) -> dict[int, WarningEvaluation]:
    """Offline warnings at ``warning.horizon`` and at each of ``warnings.horizons`` that models
    were trained at: every model trained there (first seed), CV, TTC and the trivial warners."""
    trained = set(cells["horizon"])
    horizons = sorted(({warning_cfg.horizon} | set(scoring.horizons)) & trained)
    out = {}
    for horizon in horizons:
        here = cells[cells["horizon"] == horizon].sort_values(["model", "seed"])
        at_h = here.groupby("model").first()
        predictors, first_seeds, other_seeds = {}, {}, {}
        for model_name, row in at_h.iterrows():
            model = load_predictor(row["checkpoint"])
            predictors[model_name] = (model, model.hparams.kernel)
            first_seeds[model_name] = int(row["seed"])
            rest = here[(here["model"] == model_name) & (here["seed"] != row["seed"])]
            if len(rest):  # the other training seeds: the seed table only
                other_seeds[model_name] = [
                    (int(r.seed), load_predictor(r.checkpoint)) for r in rest.itertuples()
                ]
        predictors["cv"] = (None, "l2")
        out[horizon] = evaluate_warnings(
            predictors,
            extracted_dir,
            adjacency_file,
            replace(warning_cfg, horizon=horizon),
            scoring,
            random_rate_of=random_rate_of if random_rate_of in predictors else "cv",
            batch_size=batch_size,
            other_seeds=other_seeds,
            first_seeds=first_seeds,
        )
    return out


def run(cfg: DictConfig) -> dict:
    """Table 2 over every trained cell and the offline warning table at ``warning.horizon``, one
    MLflow run with both, the predictors published; returns Table 2 flattened."""
    plain = stages.resolved(cfg)
    warning_cfg = from_mapping(WarningConfig, plain["warning"], "warning")
    scoring = from_mapping(WarningScoring, plain["warnings"], "warnings")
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
            scored = warning_tables(
                cells,
                extracted_dir,
                adjacency_file,
                warning_cfg,
                scoring,
                batch_size,
                random_rate_of=cfg.registry.model,
            )
        with atomic_dir(Path(cfg.out_dir)) as tmp:
            write_tables(tmp, long, t2, verdicts, scored)
        flat = {f"{r.model}/h{r.horizon}/{r.vehicles}/{r.metric}": float(r.mean) for r in t2.itertuples()}
        write_json(cfg.summary_file, flat)
        files = Path(cfg.warnings_file), Path(cfg.warning_curves_file)
        warn_flat = {} if scored is None else log_warnings(scored, warning_cfg, *files)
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
    summary = headline.evaluation(flat, warn_flat, warner=cfg.registry.model, horizon=warning_cfg.horizon)
    write_json(cfg.metrics_file, summary)
    return flat


def write_tables(folder: Path, long, t2, verdicts, scored: dict[int, WarningEvaluation] | None) -> None:
    """Table 2 (CSV and Markdown with the verdicts), the per-cell errors and, with ``scored``,
    the warning tables into ``folder`` (every horizon, a ``horizon`` column first)."""
    if scored is not None:
        table = by_horizon(scored, "table")
        table.to_csv(folder / "warnings.csv", index=False)
        (folder / "warnings.md").write_text(
            warnings_markdown(
                table, by_horizon(scored, "comparisons"), by_horizon(scored, "seed_comparisons")
            )
        )
        by_horizon(scored, "egos").to_csv(folder / "warnings_per_sample.csv", index=False)
        by_horizon(scored, "comparisons").to_csv(folder / "warnings_comparisons.csv", index=False)
        by_horizon(scored, "seeds").to_csv(folder / "warnings_seeds.csv", index=False)
        seed_cmp = by_horizon(scored, "seed_comparisons")
        seed_cmp.to_csv(folder / "warnings_seed_comparisons.csv", index=False)
        by_horizon(scored, "episodes").to_csv(folder / "warnings_episodes.csv", index=False)
        by_horizon(scored, "plain_egos").to_csv(folder / "warnings_plain_per_sample.csv", index=False)
        by_horizon(scored, "curves").to_csv(folder / "warning_pr.csv", index=False)
        by_horizon(scored, "pairs").to_parquet(folder / "warnings_pairs.parquet", index=False)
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


def by_horizon(scored: dict[int, WarningEvaluation], part: str) -> pd.DataFrame:
    """One part of every horizon's evaluation in one frame, its ``horizon`` column first."""
    frames = [getattr(e, part).assign(horizon=h) for h, e in scored.items()]
    out = pd.concat(frames, ignore_index=True)
    return out[["horizon", *[c for c in out.columns if c != "horizon"]]]


#: the columns of the warning table that go to the summary and to MLflow (MCC the headline:
#: always, never and random warning cannot win it; F1 secondary): the compared ones, their
#: other intervals and quantiles, and the confusion counts
WARNING_MEASURES = (
    *(c for c in EGO_SUMMARY_COLUMNS if c not in ("warner", "n")),
    "roc_auc_lo",
    "roc_auc_hi",
    "pr_auc_lo",
    "pr_auc_hi",
    "recall_at_far_0_2",
    "lead_time_s_mean",
    "lead_time_s_q25",
    "lead_time_s_q75",
    "timing_error_s_mean",
    "conflict_episodes_per_lc",
    "false_alarms_per_lc",
    "plain_segments",
    "plain_hours",
    "plain_conflict_share",
    "plain_false_alarms_per_hour",
    "plain_false_alarm_episodes_per_segment",
    "plain_direct_warned_share",
    "plain_direct_conflict_share",
    "plain_direct_false_alarms_per_hour",
    "tp",
    "fp",
    "fn",
    "tn",
)


def warnings_markdown(table: pd.DataFrame, comparisons: pd.DataFrame, seed_comparisons=None) -> str:
    """The ego-level table per horizon (all strata pooled), sorted by MCC, the paired
    comparisons with the reference warner, and those over the training seeds."""
    parts = []
    for h, g in table[(table["level"] == "ego") & (table["stratum"] == "all")].groupby("horizon"):
        g = g.sort_values("mcc", ascending=False)[[c for c in EGO_SUMMARY_COLUMNS if c in g.columns]]
        parts.append(
            f"## Offline warnings at F = {h} (ego level; MCC with a 95 % interval over LC-event "
            "resamples)\n\n" + g.to_markdown(index=False, floatfmt=".3f")
        )
    if len(comparisons):
        parts.append(
            "## Each warner minus the reference (paired on the same event resamples)\n\n"
            + comparisons.to_markdown(index=False, floatfmt=".3f")
        )
    if seed_comparisons is not None and len(seed_comparisons):
        parts.append(
            "## The reference minus each warner over the training seeds (`_seed_`: t interval "
            "over the seeds, with 2 or more; `mcc_event_`: LC events resampled, the same "
            "resample for every seed)\n\n" + seed_comparisons.to_markdown(index=False, floatfmt=".3f")
        )
    return "\n\n".join(parts) + "\n"


def log_warnings(
    scored: dict[int, WarningEvaluation], warning_cfg: WarningConfig, summary_file: Path, curves_file: Path
) -> dict:
    """The warning tables flattened into their summary file (``h<F>/<warner>/<level>/<stratum>/
    <measure>``), the curves file, MLflow metrics (ego level, all strata) and the ROC and PR
    figures of the configured horizon; returns the flat summary."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    table = by_horizon(scored, "table")
    mlflow.log_table(table, artifact_file="warnings.json")
    warn_flat = {
        f"h{r['horizon']}/{r['warner']}/{r['level']}/{r['stratum']}/{k}": (
            None if pd.isna(r[k]) else float(r[k])
        )
        for r in table.to_dict("records")
        for k in WARNING_MEASURES
        if k in r
    }
    write_json(summary_file, warn_flat)
    curves_file.parent.mkdir(parents=True, exist_ok=True)
    by_horizon(scored, "curves").to_csv(curves_file, index=False)
    mlflow.log_metrics(
        {f"warn_{k.replace('/', '_')}": v for k, v in warn_flat.items() if v is not None and "/ego/all/" in k}
    )
    main = scored[warning_cfg.horizon]
    mlflow.log_figure(pr_figure(main.curves), "warning_pr.png")
    mlflow.log_figure(roc_figure(main.egos), "warning_roc.png")
    for h, e in scored.items():
        ego = e.table[(e.table["level"] == "ego") & (e.table["stratum"] == "all")]
        log.info(
            "offline warnings at h=%d (ego level, by MCC):\n%s",
            h,
            ego.sort_values("mcc", ascending=False)[[c for c in EGO_SUMMARY_COLUMNS if c in ego]].to_string(
                index=False
            ),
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
