"""A trained predictor for inference, without Lightning: the backbone of a checkpoint and its
hyper-parameters, and the trained cells on disk.

evaluate, warn, simulate and report only run trained networks; importing Lightning (its fabric
pulls torch._dynamo and torchmetrics) costs them ~5 s per process, more than a closed-loop cell's
predictions. :class:`lcew.models.module.TrajectoryPredictor` trains the same backbone with the
same :func:`predict` — its checkpoints load here, key for key.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from pathlib import Path

import pandas as pd
import torch
from torch import nn

from lcew.models.stgcnn import SocialSTGCNN

#: checkpoint hyper-parameters the backbone is built from (the rest — lr, mi_settings — is
#: kept in ``hparams`` for the callers that check them)
BACKBONE_PARAMS = ("obs_frames", "horizon", "hidden", "n_stgcnn", "n_txpcnn", "kernel_t", "dropout", "inputs")


class HyperParameters(dict):
    """A checkpoint's hyper-parameters, read as ``hparams.kernel`` or ``hparams.get(...)`` as on
    a LightningModule."""

    def __getattr__(self, name: str):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


def backbone(obs_frames, horizon, hidden, n_stgcnn, n_txpcnn, kernel_t, dropout, inputs) -> SocialSTGCNN:
    """The Social-STGCNN of a model config: 4 input channels for positions and displacements."""
    return SocialSTGCNN(
        obs_frames,
        horizon,
        in_channels=4 if inputs == "both" else 2,
        hidden=hidden,
        n_stgcnn=n_stgcnn,
        n_txpcnn=n_txpcnn,
        kernel_t=kernel_t,
        dropout=dropout,
    )


def features(x: torch.Tensor, inputs: str) -> torch.Tensor:
    """Translation-invariant inputs from positions relative to the last observed one: those
    positions, the per-step displacements (Social-STGCNN's input), or both."""
    disp = torch.diff(x, dim=2, prepend=x[:, :, :1])
    if inputs == "position":
        return x
    if inputs == "displacement":
        return disp
    return torch.cat([x, disp], dim=1)


def predict(
    net: nn.Module, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor, inputs: str, position_scale: float
) -> torch.Tensor:
    """Future positions relative to the last observed one, in metres: ``(B, 2, F, N)``."""
    return net(features(x, inputs) / position_scale, a, mask) * position_scale


class Predictor(nn.Module):
    """A trained network for inference (``net`` as in the training module, so its state dict
    loads unchanged)."""

    def __init__(self, hparams: dict):
        super().__init__()
        self.hparams = HyperParameters(hparams)
        self.net = backbone(**{k: hparams[k] for k in BACKBONE_PARAMS})

    def forward(self, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return predict(self.net, x, a, mask, self.hparams.inputs, self.hparams.position_scale)

    @classmethod
    def of_module(cls, module: nn.Module) -> "Predictor":
        """The inference predictor of a training module (its hyper-parameters and weights, as
        its checkpoint would load), in eval mode."""
        model = cls(dict(module.hparams))
        model.load_state_dict(module.state_dict())
        return model.eval()


def load_predictor(checkpoint: Path) -> Predictor:
    """A trained predictor from a checkpoint, loaded with ``weights_only=True``."""
    blob = torch.load(checkpoint, map_location="cpu", weights_only=True)
    model = Predictor(dict(blob["hyper_parameters"]))
    model.load_state_dict(blob["state_dict"])
    return model.eval()


@contextmanager
def _without_onednn():
    """oneDNN off for the block: it builds a primitive per input shape, and the online warner's
    shapes change every step (egos, ROI sizes), so its tiny convolutions pay that each time
    (torch's own kernels: a 41-vehicle, 3-ego step 0.32 against 0.52 ms, traced).
    ``torch.backends.mkldnn.flags()`` would do the same but warns on every call."""
    was = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = False
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = was


class TracedPredictor:
    """A predictor traced and frozen for inference (TorchScript): the module calls, their Python
    and the autograd bookkeeping gone from a call, with the same arithmetic; shapes stay free
    (any batch and vehicle count: nothing in the forward pass branches on them, and a test
    holds it to the eager model at shapes other than the traced ones). On the online warner's
    batches 2.6x faster than the eager model."""

    def __init__(self, model: nn.Module, obs_frames: int):
        example = (torch.zeros(2, 2, obs_frames, 3), torch.zeros(2, obs_frames, 3, 3), torch.ones(2, 3))
        # torch 2.13 deprecates TorchScript for torch.compile, which needs a C++ toolchain and
        # compiles anew for new shapes (every step here): no help to short closed-loop cells
        with warnings.catch_warnings(), torch.inference_mode(), _without_onednn():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch.jit")
            self._module = torch.jit.freeze(torch.jit.trace(model.eval(), example))

    def __call__(self, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode(), _without_onednn():
            return self._module(x, a, mask)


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
