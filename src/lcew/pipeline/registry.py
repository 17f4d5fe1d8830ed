"""Trained predictors as MLflow models: logged with a signature and an input example, the one
the warner uses registered under a name and an alias, and loadable back by ``models:/`` URI.

A logged predictor is a pyfunc model whose artifact is the cell's checkpoint; its input is the
batch the network takes (``x (B, 2, T, N)`` positions relative to the last observed one,
``a (B, T, N, N)`` the normalised adjacency, ``mask (B, N)``), its output the predicted future
positions ``(B, 2, F, N)``. ``simulate`` and ``warn`` accept ``checkpoint=models:/<name>@<alias>``
beside a file path.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from lcew.errors import ConfigError
from lcew.models.data import bucketed_batches, load_samples
from lcew.models.predictor import find_cells, load_predictor
from lcew.pipeline.tracking import hash_paths, tracking_uri

log = logging.getLogger(__name__)

#: what `evaluate` registers: the warner's predictor (conf/evaluate.yaml registry.*)
DEFAULT_NAME = "lcew-stgcnn-mi"
DEFAULT_ALIAS = "warning"

try:
    from mlflow.pyfunc import PythonModel as _PythonModel
except ImportError:  # pragma: no cover - mlflow is a dependency
    _PythonModel = object


# MLflow checks a PythonModel's `predict` for type hints when the class is made and warns (in a
# filter context of its own, so a filter cannot silence it) on every command that imports this
# module; this model's signature is given explicitly (tensors, _signature): record it away.
with warnings.catch_warnings(record=True):

    class PredictorModel(_PythonModel):
        """pyfunc wrapper around a checkpoint (loaded with ``weights_only=True``)."""

        def load_context(self, context) -> None:

            self.model = load_predictor(Path(context.artifacts["checkpoint"]))

        def predict(self, context, model_input, params=None):
            import torch

            with torch.no_grad():
                out = self.model(
                    *(
                        torch.as_tensor(np.asarray(model_input[k]), dtype=torch.float32)
                        for k in ("x", "a", "mask")
                    )
                )
            return out.numpy()


def predictor_requirements() -> list[str]:
    """What loading a logged predictor needs: this project (``lcew``, its checkpoint loader)
    and the versions of the libraries that wrote it."""
    from importlib.metadata import version

    return [f"{name}=={version(name)}" for name in ("lcew", "torch", "lightning", "mlflow", "numpy")]


def example_batch(batch: dict) -> dict[str, np.ndarray]:
    """The network's inputs of one batch as numpy (the input example of a logged model)."""
    return {k: batch[k].detach().numpy().astype(np.float32)[:2] for k in ("x", "a", "mask")}


def _signature(example: dict[str, np.ndarray], output: np.ndarray):
    """Batch size and vehicle count vary (-1); channels and time steps are the model's."""
    from mlflow.models import ModelSignature
    from mlflow.types.schema import Schema, TensorSpec

    t = example["x"].shape[2]
    f32 = np.dtype(np.float32)
    inputs = Schema(
        [
            TensorSpec(f32, (-1, example["x"].shape[1], t, -1), "x"),
            TensorSpec(f32, (-1, t, -1, -1), "a"),
            TensorSpec(f32, (-1, -1), "mask"),
        ]
    )
    outputs = Schema([TensorSpec(f32, (-1, output.shape[1], output.shape[2], -1))])
    return ModelSignature(inputs=inputs, outputs=outputs)


def log_predictor(
    checkpoint: Path,
    example: dict[str, np.ndarray],
    *,
    store_dir,
    run_id: str,
    name: str = "predictor",
    registered_name: str | None = None,
    alias: str | None = None,
) -> str:
    """Log ``checkpoint`` as an MLflow model of run ``run_id`` (signature inferred from
    ``example``); with ``registered_name``, register it and point ``alias`` at the new version.
    Returns the model's URI."""
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(store_dir))
    model = load_predictor(Path(checkpoint))
    import torch

    with torch.no_grad():
        output = model(*(torch.as_tensor(example[k]) for k in ("x", "a", "mask"))).numpy()
    signature = _signature(example, output)
    with mlflow.start_run(run_id=run_id, nested=mlflow.active_run() is not None):
        info = mlflow.pyfunc.log_model(
            name=name,
            python_model=PredictorModel(),
            artifacts={"checkpoint": str(checkpoint)},
            signature=signature,
            input_example=example,
            registered_model_name=registered_name,
            # the environment it needs, stated: MLflow would otherwise infer it by loading the
            # model in a subprocess (~7 s a model, most of `evaluate`'s time)
            pip_requirements=predictor_requirements(),
        )
    if registered_name and alias:
        client = mlflow.MlflowClient(tracking_uri(store_dir))
        versions = client.search_model_versions(f"name='{registered_name}'")
        latest = max(versions, key=lambda v: int(v.version))
        client.set_registered_model_alias(registered_name, alias, latest.version)
        log.info("registered %s version %s as %s@%s", checkpoint, latest.version, registered_name, alias)
    return info.model_uri


def resolve_checkpoint(ref: str | Path, store_dir) -> Path:
    """A checkpoint file from a path or a ``models:/<name>@<alias>`` (or ``/<version>``) URI of
    the project's store (the registered model's checkpoint artifact, downloaded once)."""
    ref = str(ref)
    if not ref.startswith("models:/"):
        return Path(ref)
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(store_dir))
    try:
        local = mlflow.artifacts.download_artifacts(artifact_uri=ref)
    except Exception as exc:  # MLflow raises its own exception for an unknown name / alias
        raise ConfigError(
            "checkpoint", f"cannot load {ref} from the store {store_dir}: {str(exc).splitlines()[0]}"
        ) from None
    found = sorted(Path(local).rglob("*.ckpt"))
    if not found:
        raise ConfigError("checkpoint", f"{ref} holds no checkpoint (not an lcew predictor)")
    return found[0]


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
