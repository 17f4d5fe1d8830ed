"""Social-STGCNN backbone (Mohamed et al., CVPR 2020) for padded, masked graph batches.

Shapes: features ``x (B, C, T, N)``, adjacency ``a (B, T, N, N)`` (already normalised, eq. 3),
node mask ``mask (B, N)``. Padded nodes carry zeros, have zero adjacency rows/columns, and
are excluded from batch-norm statistics, so a sample's prediction does not depend on what it
is batched with beyond BN's running statistics.

Departure from the reference code: its TXP-CNN convolves 3 x 3 over (feature, vehicle),
mixing vehicles by their index — not permutation-equivariant. Here its kernels are 3 x 1
(features only), so permuting the vehicles of a sample permutes the predictions the same way.
"""

from __future__ import annotations

import torch
from torch import nn


class MaskedBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm over (B, T, N) that ignores padded nodes (mask over B, N)."""

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        m = mask[:, None, None, :].to(x.dtype)  # (B, 1, 1, N)
        if self.training:
            count = m.sum() * x.shape[2]
            mean = (x * m).sum(dim=(0, 2, 3)) / count
            var = (((x - mean[None, :, None, None]) ** 2) * m).sum(dim=(0, 2, 3)) / count
            with torch.no_grad():
                n = float(count)
                self.running_mean.mul_(1 - self.momentum).add_(self.momentum * mean)
                self.running_var.mul_(1 - self.momentum).add_(self.momentum * var * n / max(n - 1, 1))
                self.num_batches_tracked += 1
        else:
            mean, var = self.running_mean, self.running_var
        y = (x - mean[None, :, None, None]) / torch.sqrt(var[None, :, None, None] + self.eps)
        y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y * m


class STGCNLayer(nn.Module):
    """Graph conv with per-step adjacency (eq. 3), then a temporal conv; residual; PReLU."""

    def __init__(self, c_in: int, c_out: int, kernel_t: int = 3, dropout: float = 0.0):
        super().__init__()
        self.gcn = nn.Conv2d(c_in, c_out, kernel_size=1)
        self.bn1 = MaskedBatchNorm2d(c_out)
        self.act1 = nn.PReLU()
        self.tcn = nn.Conv2d(c_out, c_out, kernel_size=(kernel_t, 1), padding=(kernel_t // 2, 0))
        self.bn2 = MaskedBatchNorm2d(c_out)
        self.drop = nn.Dropout(dropout)
        self.res = nn.Conv2d(c_in, c_out, kernel_size=1) if c_in != c_out else None
        self.res_bn = MaskedBatchNorm2d(c_out) if c_in != c_out else None
        self.act = nn.PReLU()

    def forward(self, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        res = x if self.res is None else self.res_bn(self.res(x), mask)
        h = torch.einsum("bctv,btvw->bctw", self.gcn(x), a)
        h = self.act1(self.bn1(h, mask))
        h = self.drop(self.bn2(self.tcn(h), mask))
        m = mask[:, None, None, :].to(x.dtype)
        return self.act(h + res) * m


class SocialSTGCNN(nn.Module):
    """ST-GCNN layers then TXP-CNN mapping ``obs_frames`` steps to ``horizon`` steps."""

    def __init__(
        self,
        obs_frames: int,
        horizon: int,
        in_channels: int = 2,
        out_channels: int = 2,
        hidden: int = 16,
        n_stgcnn: int = 1,
        n_txpcnn: int = 5,
        kernel_t: int = 3,
        dropout: float = 0.0,
    ):
        super().__init__()
        chans = [in_channels] + [hidden] * n_stgcnn
        self.st = nn.ModuleList(
            STGCNLayer(chans[i], chans[i + 1], kernel_t, dropout) for i in range(n_stgcnn)
        )
        self.head = nn.Conv2d(hidden, out_channels, kernel_size=1)
        self.txp = nn.ModuleList(
            [nn.Conv2d(obs_frames, horizon, (3, 1), padding=(1, 0))]
            + [nn.Conv2d(horizon, horizon, (3, 1), padding=(1, 0)) for _ in range(n_txpcnn - 1)]
        )
        self.txp_act = nn.ModuleList(nn.PReLU() for _ in range(n_txpcnn))
        self.out = nn.Conv2d(horizon, horizon, (3, 1), padding=(1, 0))

    def forward(self, x: torch.Tensor, a: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``x (B, C, T, N)`` -> future ``(B, C_out, F, N)``."""
        for layer in self.st:
            x = layer(x, a, mask)
        h = self.head(x).permute(0, 2, 1, 3)  # (B, T, C_out, N): time as channels
        h = self.txp_act[0](self.txp[0](h))
        for conv, act in zip(self.txp[1:], self.txp_act[1:]):
            h = act(conv(h)) + h
        y = self.out(h).permute(0, 2, 1, 3)  # (B, C_out, F, N)
        return y * mask[:, None, None, :].to(y.dtype)
