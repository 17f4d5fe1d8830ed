"""Stage `report`: ``lcew-report`` writes ``reports/index.html`` — Tables 1-3, the
warning evaluation, the safety tables and the figures on one self-contained page (images
embedded, no network) — and logs it to MLflow."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from lcew.config import from_mapping
from lcew.pipeline import stages
from lcew.pipeline.tracking import git_commit, hash_paths, server_uri, stage_run, tracking_uri
from lcew.reporting.build import ReportInputs, build_report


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
            provenance=provenance(inputs, cfg.tracking.store_dir),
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


def provenance(inp: ReportInputs, store_dir: str | Path | None) -> dict[str, Any]:
    """Git commit, the content hash of every input the page was built from (as it is on this
    machine — the committed dvc.lock holds the hashes of the machine that last ran the
    pipeline, outputs that need not exist here), MLflow run ids."""
    inputs = []
    for f in fields(inp):
        path = getattr(inp, f.name)
        if isinstance(path, Path):
            inputs.append((str(path), hash_paths(path) if path.exists() else "not present"))
    runs = []
    if store_dir is not None and (server_uri() or (Path(store_dir) / "mlflow.db").exists()):
        import mlflow  # heavy (seconds): only when the stage runs, not for --help

        client = mlflow.MlflowClient(tracking_uri(store_dir))
        ids = [e.experiment_id for e in client.search_experiments()]
        if ids:
            for stage in ("record", "extract", "mi", "train", "evaluate", "simulate", "table3"):
                found = client.search_runs(
                    ids,
                    f"tags.`lcew.stage` = '{stage}' and attributes.status = 'FINISHED'",
                    order_by=["attributes.start_time DESC"],
                    max_results=500,
                )
                if found:
                    runs.append((stage, len(found), found[0].info.run_id))
    return {"git_commit": git_commit(), "inputs": inputs, "runs": runs}


@stages.stage_main("report")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
