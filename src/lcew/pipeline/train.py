"""Stage `train`: one model x horizon x seed cell, tracked in MLflow through Lightning's
MLFlowLogger.

``lcew-train model=stgcnn_l horizon=30`` or, for the whole grid,
``lcew-train --multirun model=stgcnn,stgcnn_l,stgcnn_mi horizon=15,20,30,40``
(``hydra/launcher=joblib`` runs the jobs in parallel; each job is its own MLflow run).

Cell folder (``out_dir``)::

    best.ckpt            the checkpoint with the lowest validation loss (weights_only-loadable)
    checkpoints/last.ckpt  for resuming an interrupted run
    config.json          the cell's identity (config, code, inputs: stages.cell_identity);
                         resume only if equal
    train_summary.json   best validation metrics, epochs, wall time, MLflow run id
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from lcew.config import check_int
from lcew.data.extraction import read_extraction_meta
from lcew.errors import ConfigError, DataError, LcewError, require_upstream
from lcew.io import write_json
from lcew.models.module import check_model_config
from lcew.models.training import CtrlCBetweenBatches, EpochStatus, TrainingError, cell_module_and_data
from lcew.pipeline import stages
from lcew.pipeline.tracking import (
    clear_interruption,
    ensure_experiment,
    experiment_artifacts,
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
from lcew.progress import one_handler_for_lightning

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Cell:
    """What one training cell is: the model, horizon, seed and data it fits, where it goes."""

    model_cfg: dict
    horizon: int
    seed: int
    batch_size: int
    trainer_cfg: dict
    extracted_dir: Path
    adjacency_file: Path
    out_dir: Path
    resume: bool = True
    progress: bool = False
    threads: int = 0  # torch threads (0: torch's default)

    @property
    def name(self) -> str:
        return f"{self.model_cfg['name']} h={self.horizon} seed={self.seed}"


@dataclass(frozen=True)
class CellRun:
    """How a cell is tracked: its MLflow experiment and run, and what makes a stored cell the
    same one (``identity``, :func:`lcew.pipeline.stages.cell_identity`)."""

    store_dir: str
    experiment: str
    params: dict
    identity: dict
    tags: dict = field(default_factory=dict)
    run_name: str | None = None
    callbacks: tuple = ()  # extra Lightning callbacks (tune's pruning)


def validate(cfg: DictConfig) -> dict:
    """Every value training uses, checked before a folder or an MLflow run is touched."""

    plain = stages.resolved(cfg)
    check_model_config(plain["model"])
    values = {
        "horizon": check_int("horizon", plain["horizon"], minimum=1),
        "seed": check_int("seed", plain["seed"], minimum=0),
        "batch_size": check_int("batch_size", plain["batch_size"], minimum=1),
        "threads": check_int("threads", plain["threads"], minimum=0),
    }
    check_trainer_keys(plain["trainer"])
    check_int("trainer.max_epochs", plain["trainer"].get("max_epochs", 1), minimum=1)
    meta = read_extraction_meta(require_upstream(cfg.extracted_dir, "extract"))
    if values["horizon"] > meta.future_frames:
        raise ConfigError(
            "horizon",
            f"{values['horizon']} frames is longer than the extracted "
            f"futures ({meta.future_frames} frames, samples.future_frames)",
        )
    require_upstream(cfg.adjacency_file, "mi")
    check_training_split(Path(cfg.extracted_dir), meta)
    return values


def check_trainer_keys(trainer_cfg: dict) -> None:
    """``trainer.*`` goes to Lightning's Trainer as keyword arguments: a name it does not take
    (``+trainer.max_epoch=3``) is refused naming the nearest ones, before a run is made."""
    import difflib
    import inspect

    import lightning.pytorch as pl

    known = sorted(set(inspect.signature(pl.Trainer.__init__).parameters) - {"self", "logger", "callbacks"})
    for key in trainer_cfg:
        if key not in known:
            near = difflib.get_close_matches(key, known, n=3)
            hint = (
                f"did you mean {', '.join(near)}?"
                if near
                else f"Lightning's Trainer takes {', '.join(known)}"
            )
            raise ConfigError(f"trainer.{key}", f"not an argument of Lightning's Trainer; {hint}")


def check_training_split(extracted_dir: Path, meta) -> None:
    """Training needs train and validation samples: data extracted only for evaluation
    (``samples.test_share=1``) is refused with one line."""
    import pandas as pd

    split = pd.read_parquet(extracted_dir / "samples.parquet", columns=["split"])["split"]
    for name in ("train", "val"):
        if not (split == name).any():
            raise DataError(
                f"no {name} samples to train on ({len(split)} samples: samples.test_share="
                f"{meta.test_share:g}, samples.val_share={meta.val_share:g}); extract the data with a "
                "test share below 1 to train on it",
                file=str(extracted_dir / "samples.parquet"),
                field="samples.test_share",
            )


def run(
    cfg: DictConfig,
    callbacks: list | None = None,
    experiment_stage: str = "train",
    tags: dict[str, str] | None = None,
    run_name: str | None = None,
) -> dict:
    values = validate(cfg)
    plain = stages.resolved(cfg)
    cell = Cell(
        model_cfg=plain["model"],
        horizon=values["horizon"],
        seed=values["seed"],
        batch_size=values["batch_size"],
        trainer_cfg=plain["trainer"],
        extracted_dir=Path(cfg.extracted_dir),
        adjacency_file=Path(cfg.adjacency_file),
        out_dir=Path(cfg.out_dir),
        resume=bool(cfg.resume),
        progress=bool(cfg.progress),
        threads=values["threads"],
    )
    tracked = CellRun(
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, experiment_stage),
        params=plain,
        identity=stages.cell_identity(
            plain, entry="lcew.pipeline.train", inputs=(cell.extracted_dir, cell.adjacency_file)
        ),
        tags=dict(tags or {}),
        run_name=run_name,
        callbacks=tuple(callbacks or ()),
    )
    return train_cell(cell, tracked)


def train_cell(cell: Cell, tracked: CellRun) -> dict[str, Any]:
    """Fit one cell; returns its summary (best val metrics). A finished cell of the same
    identity is returned as it is, an interrupted one resumes."""
    import lightning.pytorch as pl
    from lightning.pytorch.callbacks import ModelCheckpoint

    one_handler_for_lightning()
    final_dir, identity, store_dir = cell.out_dir, tracked.identity, tracked.store_dir
    done = _finished(final_dir, identity, cell.resume)
    if done is not None:
        log.info("%s is complete; not retrained", cell.name)
        return done
    with cell_lock(final_dir, cell.name):
        # another run of this cell may have finished it while this one waited for nothing
        done = _finished(final_dir, identity, cell.resume)
        if done is not None:
            log.info("%s is complete; not retrained", cell.name)
            return done
        if cell.threads > 0:
            torch.set_num_threads(cell.threads)
        module, datamodule = cell_module_and_data(
            cell.model_cfg, cell.horizon, cell.seed, cell.batch_size, cell.extracted_dir, cell.adjacency_file
        )
        work, resume_from = _work_folder(final_dir, identity, cell.resume)
        logger = _cell_logger(work, resume_from, cell, tracked)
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
            status_lines = [] if cell.progress else [EpochStatus(cell.name)]
            trainer = pl.Trainer(
                logger=logger,
                callbacks=[CtrlCBetweenBatches(), checkpoint, last, *status_lines, *tracked.callbacks],
                enable_progress_bar=cell.progress,
                enable_model_summary=False,
                default_root_dir=str(work),
                **cell.trainer_cfg,
            )
        t0 = time.perf_counter()
        _fit(trainer, module, datamodule, resume_from, logger.run_id, store_dir)
        wall = time.perf_counter() - t0
        summary = _finish(
            trainer, checkpoint, work, cell, logger.run_id, store_dir, wall, resume_from is not None
        )
        log.info(
            "%s: best val loss %.4f after %d epochs in %.0f s",
            cell.name,
            summary["best_val_loss"],
            summary["epochs"],
            wall,
        )
        return summary


def _same_config(out_dir: Path, config: dict) -> bool:
    path = out_dir / "config.json"
    return path.exists() and json.loads(path.read_text()) == json.loads(json.dumps(config))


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


def _cell_logger(work: Path, resume_from: str | None, cell: Cell, tracked: CellRun):
    """The cell's MLflow run (the interrupted one again when resuming): provenance tags, the
    resolved config as params, the inputs as datasets."""
    from lightning.pytorch.loggers import MLFlowLogger

    store_dir, experiment, identity = tracked.store_dir, tracked.experiment, tracked.identity
    ensure_experiment(store_dir, experiment)
    run_id = None
    if resume_from and (work / "mlflow_run_id").exists():
        run_id = (work / "mlflow_run_id").read_text().strip()
    data_hash = (identity.get("inputs") or "") if isinstance(identity, dict) else ""
    logger = MLFlowLogger(
        experiment_name=experiment,
        tracking_uri=tracking_uri(store_dir),
        artifact_location=experiment_artifacts(store_dir, experiment),
        run_name=tracked.run_name or f"{cell.model_cfg['name']}-h{cell.horizon}-seed{cell.seed}",
        run_id=run_id,
        tags={
            "lcew.stage": "train",
            "git.commit": git_commit(),
            "dvc.lock": lock_state(),
            "dvc.stage": os.environ.get("DVC_STAGE", "train"),
            "data.hash": data_hash,
            **parent_tags(),
            "model": cell.model_cfg["name"],
            "horizon": str(cell.horizon),
            "seed": str(cell.seed),
            "kernel": cell.model_cfg["kernel"],
            **tracked.tags,
        },
    )
    (work / "mlflow_run_id").write_text(logger.run_id)
    if run_id is None:
        inputs = {"samples": (cell.extracted_dir, "training"), "adjacency": (cell.adjacency_file, "training")}
        log_datasets(logger.run_id, inputs, store_dir)
        params = flatten(tracked.params)
        logger.log_hyperparams({k: ("" if v is None else str(v))[:6000] for k, v in params.items()})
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
    trainer, checkpoint, work: Path, cell: Cell, run_id: str, store_dir, wall: float, resumed: bool
) -> dict:
    """Check the best validation loss, write ``best.ckpt`` and the summary, swap the work folder
    in as the cell, and log the checkpoint to the run."""
    import mlflow

    client = mlflow.MlflowClient(tracking_uri(store_dir))
    score = checkpoint.best_model_score
    if score is None or not torch.isfinite(score):
        client.set_terminated(run_id, "FAILED")
        raise TrainingError(
            f"{cell.name}: the validation loss is not finite ({score}); training diverged (lower model.lr?)"
        )
    best = (
        Path(checkpoint.best_model_path) if checkpoint.best_model_path else work / "checkpoints" / "last.ckpt"
    )
    shutil.copy(best, work / "best.ckpt")
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    summary = {
        "model": cell.model_cfg["name"],
        "kernel": cell.model_cfg["kernel"],
        "horizon": cell.horizon,
        "seed": cell.seed,
        "epochs": trainer.current_epoch,
        "best_val_loss": float(score),
        "wall_time_s": round(wall, 1),
        "resumed": resumed,
        "mlflow_run_id": run_id,
        **{f"last_{k}": v for k, v in metrics.items()},
    }
    write_json(work / "train_summary.json", summary)
    _replace(cell.out_dir, work)
    client.log_artifact(run_id, str(cell.out_dir / "best.ckpt"))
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


def _replace(target: Path, new: Path) -> None:
    """``new`` takes ``target``'s place (the old one is removed only after the swap)."""
    import os

    old = target.parent / f".{target.name}.old-{os.getpid()}"
    if target.exists():
        os.replace(target, old)
    os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)


@stages.stage_main("train")
def main(cfg: DictConfig) -> float:
    summary = run(cfg)
    return summary["best_val_loss"]


if __name__ == "__main__":
    main()
