"""One LightningModule for STGCNN, STGCNN-L and STGCNN-MI: the same backbone, the kernel a
config choice (``model=stgcnn|stgcnn_l|stgcnn_mi``). Loss: MSE on positions (the paper's
choice, not Social-STGCNN's bivariate loss). Optimiser: SGD, lr 0.01, 0.002 after epoch 50.
"""

from __future__ import annotations

from typing import Callable

import lightning.pytorch as pl
import torch

from lcew.config import check_int, check_number, checked_value
from lcew.errors import ConfigError
from lcew.models.metrics import accumulate, error_sums, finalize
from lcew.models.predictor import backbone, predict

#: hyper-parameters that come from the training data, not from conf/model/: the history and
#: horizon lengths, and the MI settings of the adjacency (a model knows its own MI window)
FROM_THE_DATA = ("obs_frames", "horizon", "mi_settings")


def check_model_config(model_cfg: dict, prefix: str = "model") -> None:
    """Types and ranges of a model config (conf/model/) before anything is built or written:
    ``model.lr=abc`` is refused naming the field, not inside torch's SGD."""
    import inspect
    import typing

    hints = typing.get_type_hints(TrajectoryPredictor.__init__)
    known = set(inspect.signature(TrajectoryPredictor.__init__).parameters) - {"self"}
    for key, value in model_cfg.items():
        if key in ("_target_", "name"):
            continue
        if key not in known or key in FROM_THE_DATA:
            raise ConfigError(
                f"{prefix}.{key}",
                f"unknown model parameter; known: {', '.join(sorted(known - set(FROM_THE_DATA)))}",
            )
        checked_value(f"{prefix}.{key}", value, hints.get(key))
    get = lambda k, d: model_cfg.get(k, d)  # noqa: E731
    for key in ("hidden", "n_stgcnn", "n_txpcnn", "kernel_t"):
        check_int(f"{prefix}.{key}", get(key, 1), minimum=1)
    for key in ("lr", "position_scale"):
        check_number(f"{prefix}.{key}", get(key, 1.0), low=0.0, low_open=True)
    check_number(f"{prefix}.dropout", get("dropout", 0.0), low=0.0, high=0.99)
    for key in ("optimizer", "scheduler"):
        spec = model_cfg.get(key)
        if spec is not None and not (isinstance(spec, dict) and "_target_" in spec):
            raise ConfigError(f"{prefix}.{key}", "must be a Hydra target (_target_, _partial_: true) or null")
    opt = model_cfg.get("optimizer") or {}
    for key in ("lr", "momentum", "weight_decay"):
        if key in opt:
            check_number(f"{prefix}.optimizer.{key}", opt[key], low=0.0, low_open=key == "lr")
    if get("inputs", "both") not in ("position", "displacement", "both"):
        raise ConfigError(
            f"{prefix}.inputs", f"must be position, displacement or both, got {get('inputs', 'both')!r}"
        )


class TrajectoryPredictor(pl.LightningModule):
    def __init__(
        self,
        kernel: str,
        obs_frames: int,
        horizon: int,
        hidden: int,
        n_stgcnn: int,
        n_txpcnn: int,
        kernel_t: int,
        dropout: float,
        lr: float,
        position_scale: float,
        inputs: str,
        # None: a predictor loaded for inference (the factories are config, not checkpoint
        # content); a model to train gets conf/model/'s (conf/ holds every value)
        optimizer: Callable | None = None,
        scheduler: Callable | None = None,
        mi_settings: dict | None = None,
    ):
        super().__init__()
        if inputs not in ("position", "displacement", "both"):
            raise ValueError(f"model.inputs must be position, displacement or both, got {inputs!r}")
        # plain values (Hydra hands a DictConfig), so that the checkpoint loads weights_only
        mi_settings = None if mi_settings is None else {str(k): v for k, v in mi_settings.items()}
        # not to the logger: the stage logs the resolved config (model.* included) once; the
        # optimiser and scheduler factories are config, not checkpoint content
        self.save_hyperparameters(logger=False, ignore=["optimizer", "scheduler"])
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.net = backbone(obs_frames, horizon, hidden, n_stgcnn, n_txpcnn, kernel_t, dropout, inputs)
        self._val_sums = None

    def forward(self, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Future positions relative to the last observed one, in metres: ``(B, 2, F, N)``."""
        return predict(self.net, x, a, mask, self.hparams.inputs, self.hparams.position_scale)

    def _loss(self, batch, pred: torch.Tensor | None = None) -> torch.Tensor:
        if pred is None:
            pred = self(batch["x"], batch["a"], batch["mask"])
        m = batch["mask"][:, None, None, :].to(pred.dtype)
        scale = self.hparams.position_scale
        sq = (((pred - batch["y"]) / scale) ** 2) * m
        return sq.sum() / (m.sum() * pred.shape[1] * pred.shape[2])

    def training_step(self, batch, batch_idx):
        loss = self._loss(batch)
        self.log("train_loss", loss, on_epoch=True, on_step=False, batch_size=int(batch["mask"].sum()))
        return loss

    def validation_step(self, batch, batch_idx):
        pred = self(batch["x"], batch["a"], batch["mask"])  # one forward for loss and metrics
        loss = self._loss(batch, pred)
        self.log("val_loss", loss, on_epoch=True, batch_size=int(batch["mask"].sum()), prog_bar=True)
        self._val_sums = accumulate(self._val_sums, error_sums(pred, batch["y"], batch["mask"]))

    def on_validation_epoch_end(self) -> None:
        if self._val_sums is not None:
            for k, v in finalize(self._val_sums).items():
                self.log(f"val_{k}", v)
        self._val_sums = None

    def configure_optimizers(self):
        """The optimiser and LR scheduler of the model config (``model.optimizer``,
        ``model.scheduler``: Hydra ``_partial_`` targets, as lightning-hydra-template; a null
        scheduler: none). The scheduler steps once per epoch."""
        if self.optimizer_factory is None:
            raise ValueError("no optimiser: a model to train is built from conf/model/ (model.optimizer)")
        opt = self.optimizer_factory(self.parameters())
        if self.scheduler_factory is None:
            return opt
        sched = self.scheduler_factory(opt)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
