"""Training of one model x horizon x seed cell as library calls: the module and data of a cell,
a status line per minute (loading and finding trained predictors: :mod:`lcew.models.predictor`).

The cell's folder, its resume and its MLflow run are the train stage's
(:mod:`lcew.pipeline.train`).
"""

from __future__ import annotations

import logging
from pathlib import Path

from lcew.data.extraction import read_extraction_meta
from lcew.errors import LcewError
from lcew.kernels.adjacency import MI_KERNELS
from lcew.kernels.precompute import read_mi_settings
from lcew.models.data import load_samples, make_datamodule
from lcew.progress import StatusLine

log = logging.getLogger(__name__)


class TrainingError(LcewError, RuntimeError):
    """Training produced no usable model."""


def cell_module_and_data(
    model_cfg: dict, horizon: int, seed: int, batch_size: int, extracted_dir: Path, adjacency_file: Path
):
    """The Lightning module and datamodule of one cell, seeded (``model_cfg``: conf/model/, its
    ``_target_`` instantiated with the data's T_obs, the horizon and the MI settings the
    adjacency was computed with, which the checkpoint records for evaluate / warn / simulate)."""
    import lightning.pytorch as pl
    from hydra.utils import instantiate

    meta = read_extraction_meta(extracted_dir)
    sets = load_samples(extracted_dir, adjacency_file, model_cfg["kernel"], horizon)
    pl.seed_everything(seed, workers=True)
    datamodule = make_datamodule(sets, batch_size, seed)
    module = instantiate(
        {k: v for k, v in model_cfg.items() if k != "name"},
        obs_frames=meta.obs_frames,
        horizon=horizon,
        mi_settings=read_mi_settings(adjacency_file) if model_cfg["kernel"] in MI_KERNELS else None,
    )
    return module, datamodule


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


def CtrlCBetweenBatches():
    """Lightning callback: Ctrl-C during ``fit`` stops the run at the next batch boundary, not
    wherever the main thread happens to be. Raised inside an MLflow write (the logger's metrics,
    every batch) the KeyboardInterrupt left SQLite's write lock with the interrupted connection,
    and every later write of the run (its KILLED status too) waited out the store's 20 s busy
    timeout; raised inside ``torch.save`` it would leave a torn ``last.ckpt``. A second Ctrl-C
    stops at once. (Lightning already defers SIGTERM this way: ``trainer.received_sigterm``.)"""
    import signal
    import threading

    import lightning.pytorch as pl

    class _CtrlCBetweenBatches(pl.Callback):
        def __init__(self) -> None:
            self.requested = False
            self._previous = None

        def _on_sigint(self, signum, frame) -> None:
            if self.requested:
                raise KeyboardInterrupt
            self.requested = True

        def _stop_if_requested(self, *_) -> None:
            if self.requested:
                raise KeyboardInterrupt

        def on_fit_start(self, trainer, module) -> None:
            self.requested = False
            if threading.current_thread() is threading.main_thread():  # handlers: main thread only
                self._previous = signal.signal(signal.SIGINT, self._on_sigint)

        def _restore(self, *_) -> None:
            if self._previous is not None:
                signal.signal(signal.SIGINT, self._previous)
                self._previous = None

        # before a batch: no store write or checkpoint save is in progress there
        on_train_batch_start = on_validation_batch_start = _stop_if_requested

        def on_fit_end(self, trainer, module) -> None:
            self._restore()
            self._stop_if_requested()  # asked for during the last epoch's end: still a stop

        on_exception = _restore

    return _CtrlCBetweenBatches()
