"""Training one model x horizon x seed cell, tracked in MLflow through Lightning's MLFlowLogger.

Cell folder (``out_dir``)::

    best.ckpt            the checkpoint with the lowest validation loss (weights_only-loadable)
    checkpoints/last.ckpt  for resuming an interrupted run
    config.json          the cell's identity (config, code, inputs: stages.cell_identity);
                         resume only if equal
    train_summary.json   best validation metrics, epochs, wall time, MLflow run id
"""

from __future__ import annotations

import contextlib
import inspect
import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from lcew.data.extraction import read_extraction_meta
from lcew.errors import LcewError
from lcew.io import write_json
from lcew.kernels.adjacency import MI_KERNELS
from lcew.kernels.precompute import read_mi_settings
from lcew.models.data import load_samples, make_datamodule
from lcew.models.module import TrajectoryPredictor
from lcew.progress import StatusLine, one_handler_for_lightning
from lcew.tracking import (
    artifact_root,
    clear_interruption,
    ensure_experiment,
    flatten,
    git_commit,
    interruption,
    lock_state,
    log_datasets,
    parent_tags,
    record_failure,
    record_interruption,
    tracking_uri,
)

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
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import ModelCheckpoint

    one_handler_for_lightning()
    cell = f"{model_cfg['name']} h={horizon} seed={seed}"
    final_dir = Path(out_dir)
    done = _finished(final_dir, identity, resume)
    if done is not None:
        log.info("%s is complete; not retrained", cell)
        return done
    with cell_lock(final_dir, cell):
        # another run of this cell may have finished it while this one waited for nothing
        done = _finished(final_dir, identity, resume)
        if done is not None:
            log.info("%s is complete; not retrained", cell)
            return done
        if threads > 0:
            torch.set_num_threads(threads)
        meta = read_extraction_meta(extracted_dir)
        sets = load_samples(extracted_dir, adjacency_file, model_cfg["kernel"], horizon)
        pl.seed_everything(seed, workers=True)
        datamodule = make_datamodule(sets, batch_size, seed)
        module = instantiate(
            {k: v for k, v in model_cfg.items() if k != "name"},
            obs_frames=meta.obs_frames,
            horizon=horizon,
            # the checkpoint records the MI the model learnt on: evaluate / warn / simulate check it
            mi_settings=read_mi_settings(adjacency_file) if model_cfg["kernel"] in MI_KERNELS else None,
        )
        work, resume_from = _work_folder(final_dir, identity, resume)
        logger = _cell_logger(
            work,
            resume_from,
            store_dir=store_dir,
            experiment=experiment,
            params=params,
            run_name=run_name or f"{model_cfg['name']}-h{horizon}-seed{seed}",
            tags={
                "model": model_cfg["name"],
                "horizon": str(horizon),
                "seed": str(seed),
                "kernel": model_cfg["kernel"],
                **(tags or {}),
            },
            identity=identity,
            inputs={"samples": (extracted_dir, "training"), "adjacency": (adjacency_file, "training")},
        )
        with _run_ends_on_error(logger.run_id, store_dir):  # the run exists: a crash must end it
            checkpoint = ModelCheckpoint(
                dirpath=work / "checkpoints", filename="best", monitor="val_loss", mode="min", save_top_k=1
            )
            # at every epoch's end, not only on improvement (Lightning's save_last), and after the
            # epoch, not at its validation (a resume from there replays the epoch): a resume goes
            # on from the last finished epoch with the weights an uninterrupted run had there
            last = ModelCheckpoint(
                dirpath=work / "checkpoints",
                filename="last",
                monitor=None,
                save_top_k=1,
                save_on_train_epoch_end=True,
                enable_version_counter=False,
            )
            status_lines = [] if progress else [EpochStatus(cell)]
            trainer = pl.Trainer(
                logger=logger,
                callbacks=[checkpoint, last, *status_lines, *(callbacks or [])],
                enable_progress_bar=progress,
                enable_model_summary=False,
                default_root_dir=str(work),
                **trainer_cfg,
            )
        t0 = time.perf_counter()
        _fit(trainer, module, datamodule, resume_from, logger.run_id, store_dir)
        wall = time.perf_counter() - t0
        summary = _finish(
            trainer,
            checkpoint,
            work,
            final_dir,
            logger.run_id,
            store_dir,
            cell=cell,
            model_cfg=model_cfg,
            horizon=horizon,
            seed=seed,
            wall=wall,
            resumed=resume_from is not None,
        )
        log.info(
            "%s: best val loss %.4f after %d epochs in %.0f s",
            cell,
            summary["best_val_loss"],
            summary["epochs"],
            wall,
        )
        return summary


class CellBusy(LcewError):
    """Another process is training the same cell."""


@contextlib.contextmanager
def cell_lock(cell_dir: Path, cell: str):
    """The cell to this process while it trains: a second run of the same cell (two identical
    commands at once) is refused in one line instead of both swapping in a folder and one
    losing its config.json and run id. An OS lock (``flock``) that dies with the process, on a
    file in the temporary directory named by the cell's path (not beside the cell: the models
    folder is a DVC output)."""
    import fcntl
    import hashlib
    import tempfile

    folder = Path(tempfile.gettempdir()) / "lcew-cell-locks"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / (hashlib.sha1(str(cell_dir.resolve()).encode()).hexdigest()[:20] + ".lock")
    fh = open(path, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise CellBusy(
                f"{cell} ({cell_dir}) is being trained by {holder}: wait for it to finish (its result "
                "is then reused) or stop it"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"process {os.getpid()}")
        fh.flush()
        yield
    finally:
        fh.close()


def _finished(cell_dir: Path, identity: dict, resume: bool) -> dict | None:
    """The summary of a finished cell of this very identity (training it again — Lightning
    would repeat its last epoch — could only change it)."""
    done = cell_dir / "train_summary.json"
    if resume and done.exists() and (cell_dir / "best.ckpt").exists() and _same_config(cell_dir, identity):
        return json.loads(done.read_text())
    return None


def _work_folder(cell_dir: Path, identity: dict, resume: bool) -> tuple[Path, str | None]:
    """The folder training writes (beside the cell; it replaces the cell only when training
    has finished, so a failed run never loses a trained model) and the checkpoint an
    interrupted run of the same identity resumes from."""
    work = cell_dir.parent / f".{cell_dir.name}.training"
    last = work / "checkpoints" / "last.ckpt"
    resume_from = str(last) if resume and last.exists() and _same_config(work, identity) else None
    if resume_from is None and work.exists():
        shutil.rmtree(work)  # a partial run of another config: start over
    work.mkdir(parents=True, exist_ok=True)
    (work / "config.json").write_text(json.dumps(identity, indent=2, sort_keys=True))
    return work, resume_from


def _cell_logger(
    work: Path,
    resume_from: str | None,
    *,
    store_dir,
    experiment: str,
    params: dict,
    run_name: str,
    tags: dict,
    identity,
    inputs: dict,
):
    """The cell's MLflow run (the interrupted one again when resuming): provenance tags, the
    resolved config as params, the inputs as datasets."""
    from lightning.pytorch.loggers import MLFlowLogger

    ensure_experiment(store_dir, experiment)
    run_id = None
    if resume_from and (work / "mlflow_run_id").exists():
        run_id = (work / "mlflow_run_id").read_text().strip()
    data_hash = (identity.get("inputs") or "") if isinstance(identity, dict) else ""
    logger = MLFlowLogger(
        experiment_name=experiment,
        tracking_uri=tracking_uri(store_dir),
        artifact_location=f"{artifact_root(store_dir)}/{experiment}",
        run_name=run_name,
        run_id=run_id,
        tags={
            "lcew.stage": "train",
            "git.commit": git_commit(),
            "dvc.lock": lock_state(),
            "dvc.stage": os.environ.get("DVC_STAGE", "train"),
            "data.hash": data_hash,
            **parent_tags(),
            **tags,
        },
    )
    (work / "mlflow_run_id").write_text(logger.run_id)
    if run_id is None:
        log_datasets(logger.run_id, inputs, store_dir)
        logger.log_hyperparams({k: ("" if v is None else str(v))[:6000] for k, v in flatten(params).items()})
    return logger


@contextlib.contextmanager
def _run_ends_on_error(run_id: str, store_dir, trainer=None):
    """Whatever stops the block ends the cell's MLflow run with a status and a reason: FAILED
    with the error, KILLED for a signal ("interrupted by SIGINT at epoch 18 of 100") or an
    Optuna-pruned trial (stopped on purpose); never a run left RUNNING."""
    import mlflow

    try:
        yield
    except BaseException as exc:
        client = mlflow.MlflowClient(tracking_uri(store_dir))
        stopped = interruption(exc, trainer)
        if stopped is not None:
            if trainer is not None and not stopped.where:
                stopped.where = f"at epoch {trainer.current_epoch + 1} of {trainer.max_epochs}"
            record_interruption(client, run_id, stopped)
            client.set_terminated(run_id, "KILLED")
            raise stopped from None
        status = "KILLED" if _is_pruned(exc) else "FAILED"
        if status == "FAILED":
            record_failure(client, run_id, exc)
        client.set_terminated(run_id, status)
        raise


def _fit(trainer, module, datamodule, resume_from: str | None, run_id: str, store_dir) -> None:
    """``trainer.fit``; whatever stops it ends the run with a status and a reason."""
    with _run_ends_on_error(run_id, store_dir, trainer):
        trainer.fit(module, datamodule=datamodule, ckpt_path=resume_from)


def _finish(
    trainer,
    checkpoint,
    work: Path,
    cell_dir: Path,
    run_id: str,
    store_dir,
    *,
    cell: str,
    model_cfg: dict,
    horizon: int,
    seed: int,
    wall: float,
    resumed: bool,
) -> dict:
    """Check the best validation loss, write ``best.ckpt`` and the summary, swap the work folder
    in as the cell, and log the checkpoint to the run."""
    import mlflow

    client = mlflow.MlflowClient(tracking_uri(store_dir))
    score = checkpoint.best_model_score
    if score is None or not torch.isfinite(score):
        client.set_terminated(run_id, "FAILED")
        raise TrainingError(
            f"{cell}: the validation loss is not finite ({score}); training diverged (lower model.lr?)"
        )
    best = (
        Path(checkpoint.best_model_path) if checkpoint.best_model_path else work / "checkpoints" / "last.ckpt"
    )
    shutil.copy(best, work / "best.ckpt")
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    summary = {
        "model": model_cfg["name"],
        "kernel": model_cfg["kernel"],
        "horizon": horizon,
        "seed": seed,
        "epochs": trainer.current_epoch,
        "best_val_loss": float(score),
        "wall_time_s": round(wall, 1),
        "resumed": resumed,
        "mlflow_run_id": run_id,
        **{f"last_{k}": v for k, v in metrics.items()},
    }
    write_json(work / "train_summary.json", summary)
    _replace(cell_dir, work)
    client.log_artifact(run_id, str(cell_dir / "best.ckpt"))
    client.log_metric(run_id, "wall_time_s", wall)
    if resumed:
        clear_interruption(client, run_id)  # finished now: the interruption is history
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

    blob = torch.load(checkpoint, map_location="cpu", weights_only=True)
    # checkpoints from before the optimiser became config carry its settings as hparams
    known = set(inspect.signature(TrajectoryPredictor.__init__).parameters)
    model = TrajectoryPredictor(**{k: v for k, v in blob["hyper_parameters"].items() if k in known})
    model.load_state_dict(blob["state_dict"])
    return model.eval()


def find_cells(models_dir: Path) -> pd.DataFrame:
    """Trained cells: models/<model>/h<horizon>/seed<seed>/best.ckpt."""
    rows = []
    for ckpt in sorted(Path(models_dir).glob("*/h*/seed*/best.ckpt")):
        seed_dir, h_dir, m_dir = ckpt.parent, ckpt.parent.parent, ckpt.parent.parent.parent
        rows.append(
            {
                "model": m_dir.name,
                "horizon": int(h_dir.name[1:]),
                "seed": int(seed_dir.name[4:]),
                "checkpoint": ckpt,
            }
        )
    return pd.DataFrame(rows, columns=["model", "horizon", "seed", "checkpoint"])
