"""The pipeline's trained cells published as MLflow models (the `evaluate` stage): each cell's
checkpoint logged on its training run, the warner's predictor registered under a name and an
alias (:mod:`lcew.registry` holds the model flavour and the loading by ``models:/`` URI)."""

from __future__ import annotations

import logging
from pathlib import Path

from lcew.registry import DEFAULT_ALIAS, DEFAULT_NAME, example_batch, log_predictor

log = logging.getLogger(__name__)


def publish_predictors(
    models_dir: Path,
    extracted_dir: Path,
    adjacency_file: Path,
    *,
    store_dir,
    register_model: str,
    register_horizon: int,
    name: str = DEFAULT_NAME,
    alias: str = DEFAULT_ALIAS,
) -> dict[str, str]:
    """Every trained cell's checkpoint as an MLflow model of its training run (once per
    checkpoint content: the run's ``lcew.logged_model`` tag holds its hash); the
    ``register_model`` cell at ``register_horizon`` (first seed) registered as ``name@alias``.
    Returns cell -> model URI."""
    import json

    import mlflow

    from lcew.models.data import bucketed_batches, load_samples
    from lcew.models.evaluation import find_cells
    from lcew.tracking import hash_paths, tracking_uri

    client = mlflow.MlflowClient(tracking_uri(store_dir))
    cells = find_cells(models_dir).sort_values(["model", "horizon", "seed"])
    to_register = cells[(cells["model"] == register_model) & (cells["horizon"] == register_horizon)]
    register_ckpt = to_register["checkpoint"].iloc[0] if len(to_register) else None
    examples: dict[tuple[str, int], dict] = {}
    uris = {}
    for cell in cells.itertuples():
        summary_file = Path(cell.checkpoint).parent / "train_summary.json"
        if not summary_file.exists():
            continue
        run_id = json.loads(summary_file.read_text())["mlflow_run_id"]
        digest = hash_paths(cell.checkpoint)
        key = f"{cell.model}-h{cell.horizon}-seed{cell.seed}"
        registering = cell.checkpoint == register_ckpt
        try:
            run = client.get_run(run_id)
        except Exception:  # the cell was trained against another store
            log.warning("%s: training run %s is not in this store; not logged", key, run_id)
            continue
        if run.data.tags.get("lcew.logged_model") == digest and not registering:
            continue
        with_kernel = (str(run.data.params.get("model.kernel", "mi")), int(cell.horizon))
        if with_kernel not in examples:
            test = load_samples(
                extracted_dir, adjacency_file, with_kernel[0], with_kernel[1], splits=("test",)
            )["test"]
            examples[with_kernel] = example_batch(bucketed_batches(test, 2, seed=0)[0])
        uris[key] = log_predictor(
            Path(cell.checkpoint),
            examples[with_kernel],
            store_dir=store_dir,
            run_id=run_id,
            registered_name=name if registering else None,
            alias=alias if registering else None,
        )
        client.set_tag(run_id, "lcew.logged_model", digest)
        # logging reopened the training run: give it back its own status and end time, so that
        # the UI shows the training's duration, not the time until evaluate ran
        if run.info.end_time:
            client.set_terminated(run_id, run.info.status, end_time=run.info.end_time)
    return uris
