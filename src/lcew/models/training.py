"""Training one model x horizon x seed cell, tracked in MLflow through Lightning's MLFlowLogger.

Cell folder (``out_dir``)::

    best.ckpt            the checkpoint with the lowest validation loss (weights_only-loadable)
    checkpoints/last.ckpt  for resuming an interrupted run
    config.json          the cell's identity (config, code, inputs: stages.cell_identity);
                         resume only if equal
    train_summary.json   best validation metrics, epochs, wall time, MLflow run id
"""

from __future__ import annotations

import inspect
import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import torch

from lcew.errors import LcewError
from lcew.models.data import load_samples, make_datamodule

log = logging.getLogger(__name__)


class TrainingError(LcewError, RuntimeError):
    """Training produced no usable model."""


def _same_config(out_dir: Path, config: dict) -> bool:
    path = out_dir / "config.json"
    return path.exists() and json.loads(path.read_text()) == json.loads(json.dumps(config))


def train_cell(
    *,
    model_cfg: dict,
    horizon: int,
    seed: int,
    batch_size: int,
    trainer_cfg: dict,
    extracted_dir: Path,
    adjacency_file: Path,
    out_dir: Path,
    resume: bool,
    progress: bool,
    store_dir,
    experiment: str,
    params: dict,
    callbacks: list | None = None,
    tags: dict[str, str] | None = None,
    run_name: str | None = None,
    threads: int = 0,
    identity: dict | None = None,
) -> dict[str, Any]:
    """Fit one cell; returns its summary (best val metrics). ``params`` is the resolved config;
    ``identity`` (:func:`lcew.stages.cell_identity`, default ``params``) what makes a stored
    cell the same one: a finished cell of the same identity is returned as it is, an
    interrupted one resumes."""
    identity = params if identity is None else identity
    import lightning.pytorch as pl

    from lcew.progress import one_handler_for_lightning

    one_handler_for_lightning()
    import mlflow
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import MLFlowLogger

    from lcew.data.extraction import read_extraction_meta
    from lcew.io import write_json
    from lcew.tracking import (
        artifact_root,
        ensure_experiment,
        flatten,
        git_commit,
        lock_state,
        log_datasets,
        parent_tags,
        record_failure,
        tracking_uri,
    )

    out_dir = Path(out_dir)
    done = out_dir / "train_summary.json"
    if resume and done.exists() and (out_dir / "best.ckpt").exists() and _same_config(out_dir, identity):
        # a finished cell of this very config: training it again (Lightning would repeat its
        # last epoch) could only change it
        log.info("%s h=%d seed=%d is complete; not retrained", model_cfg["name"], horizon, seed)
        return json.loads(done.read_text())
    if threads > 0:
        torch.set_num_threads(threads)
    meta = read_extraction_meta(extracted_dir)
    sets = load_samples(extracted_dir, adjacency_file, model_cfg["kernel"], horizon)
    pl.seed_everything(seed, workers=True)
    datamodule = make_datamodule(sets, batch_size, seed)
    module = instantiate(
        {k: v for k, v in model_cfg.items() if k != "name"}, obs_frames=meta.obs_frames, horizon=horizon
    )

    # train in a work folder beside the cell; it replaces the cell only when training has
    # finished, so a failed run (a bad override, a crash) never loses a trained model, and an
    # interrupted one resumes from the work folder's last checkpoint
    final_dir, out_dir = out_dir, out_dir.parent / f".{out_dir.name}.training"
    ckpt_dir = out_dir / "checkpoints"
    last = ckpt_dir / "last.ckpt"
    resume_from = str(last) if resume and last.exists() and _same_config(out_dir, identity) else None
    if resume_from is None and out_dir.exists():
        shutil.rmtree(out_dir)  # a partial run of another config: start over
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.json").write_text(json.dumps(identity, indent=2, sort_keys=True))

    ensure_experiment(store_dir, experiment)
    run_id = None
    if resume_from and (out_dir / "mlflow_run_id").exists():
        run_id = (out_dir / "mlflow_run_id").read_text().strip()
    logger = MLFlowLogger(
        experiment_name=experiment,
        tracking_uri=tracking_uri(store_dir),
        artifact_location=f"{artifact_root(store_dir)}/{experiment}",
        run_name=run_name or f"{model_cfg['name']}-h{horizon}-seed{seed}",
        run_id=run_id,
        tags={
            "model": model_cfg["name"],
            "horizon": str(horizon),
            "seed": str(seed),
            "kernel": model_cfg["kernel"],
            "lcew.stage": "train",
            "git.commit": git_commit(),
            "dvc.lock": lock_state(),
            "dvc.stage": os.environ.get("DVC_STAGE", "train"),
            "data.hash": ((identity.get("inputs") or "") if isinstance(identity, dict) else ""),
            **parent_tags(),
            **(tags or {}),
        },
    )
    (out_dir / "mlflow_run_id").write_text(logger.run_id)
    if run_id is None:
        log_datasets(
            logger.run_id,
            {"samples": (extracted_dir, "training"), "adjacency": (adjacency_file, "training")},
            store_dir,
        )
        logger.log_hyperparams({k: ("" if v is None else str(v))[:6000] for k, v in flatten(params).items()})
    checkpoint = ModelCheckpoint(
        dirpath=ckpt_dir, filename="best", monitor="val_loss", mode="min", save_top_k=1, save_last=True
    )
    status = [] if progress else [EpochStatus(f"{model_cfg['name']} h={horizon} seed={seed}")]
    trainer = pl.Trainer(
        logger=logger,
        callbacks=[checkpoint, *status, *(callbacks or [])],
        enable_progress_bar=progress,
        enable_model_summary=False,
        default_root_dir=str(out_dir),
        **trainer_cfg,
    )
    t0 = time.perf_counter()
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=resume_from)
    except BaseException as exc:
        # an Optuna-pruned trial was stopped on purpose; anything else is a failure
        status = "KILLED" if _is_pruned(exc) else "FAILED"
        client = mlflow.MlflowClient(tracking_uri(store_dir))
        if status == "FAILED":
            record_failure(client, logger.run_id, exc)
        client.set_terminated(logger.run_id, status)
        raise
    wall = time.perf_counter() - t0
    score = checkpoint.best_model_score
    if score is None or not torch.isfinite(score):
        mlflow.MlflowClient(tracking_uri(store_dir)).set_terminated(logger.run_id, "FAILED")
        raise TrainingError(
            f"{model_cfg['name']} h={horizon} seed={seed}: the validation loss "
            f"is not finite ({score}); training diverged (lower model.lr?)"
        )
    best = Path(checkpoint.best_model_path) if checkpoint.best_model_path else last
    shutil.copy(best, out_dir / "best.ckpt")
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    summary = {
        "model": model_cfg["name"],
        "kernel": model_cfg["kernel"],
        "horizon": horizon,
        "seed": seed,
        "epochs": trainer.current_epoch,
        "best_val_loss": float(score),
        "wall_time_s": round(wall, 1),
        "resumed": resume_from is not None,
        "mlflow_run_id": logger.run_id,
        **{f"last_{k}": v for k, v in metrics.items()},
    }
    write_json(out_dir / "train_summary.json", summary)
    _replace(final_dir, out_dir)
    out_dir = final_dir
    client = mlflow.MlflowClient(tracking_uri(store_dir))
    client.log_artifact(logger.run_id, str(out_dir / "best.ckpt"))
    client.log_metric(logger.run_id, "wall_time_s", wall)
    log.info(
        "%s h=%d seed=%d: best val loss %.4f after %d epochs in %.0f s",
        model_cfg["name"],
        horizon,
        seed,
        summary["best_val_loss"] or float("nan"),
        summary["epochs"],
        wall,
    )
    return summary


def _is_pruned(exc: BaseException) -> bool:
    """An Optuna trial stopped by its pruner (optuna is only imported where it is installed)."""
    try:
        from optuna import TrialPruned
    except ImportError:  # pragma: no cover - optuna is a dependency
        return False
    return isinstance(exc, TrialPruned)


def EpochStatus(cell: str, every_s: float = 60.0):
    """Lightning callback: without a progress bar, one line per minute (epoch, losses)."""
    import lightning.pytorch as pl

    from lcew.progress import StatusLine

    class _EpochStatus(pl.Callback):
        def __init__(self) -> None:
            self.status = StatusLine(log, every_s)

        def on_validation_epoch_end(self, trainer, module) -> None:
            if trainer.sanity_checking:
                return
            m = trainer.callback_metrics
            self.status(
                "%s: epoch %d of %d, train loss %.4f, val loss %.4f",
                cell,
                trainer.current_epoch + 1,
                trainer.max_epochs,
                float(m.get("train_loss", float("nan"))),
                float(m.get("val_loss", float("nan"))),
            )

    return _EpochStatus()


def _replace(target: Path, new: Path) -> None:
    """``new`` takes ``target``'s place (the old one is removed only after the swap)."""
    import os

    old = target.parent / f".{target.name}.old-{os.getpid()}"
    if target.exists():
        os.replace(target, old)
    os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)


def load_predictor(checkpoint: Path):
    """A trained predictor from a checkpoint, loaded with ``weights_only=True``."""
    from lcew.models.module import TrajectoryPredictor

    blob = torch.load(checkpoint, map_location="cpu", weights_only=True)
    # checkpoints from before the optimiser became config carry its settings as hparams
    known = set(inspect.signature(TrajectoryPredictor.__init__).parameters)
    model = TrajectoryPredictor(**{k: v for k, v in blob["hyper_parameters"].items() if k in known})
    model.load_state_dict(blob["state_dict"])
    return model.eval()
