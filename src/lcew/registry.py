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
            from lcew.models.training import load_predictor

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

    from lcew.models.training import load_predictor
    from lcew.tracking import tracking_uri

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

    from lcew.errors import ConfigError
    from lcew.tracking import tracking_uri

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
