"""Prediction errors of paper eq. 8-11 over the real (unpadded) vehicles of a batch.

Predictions and truth are ``(B, 2, F, N)`` with channel 0 longitudinal (s, the paper's x)
and channel 1 lateral (d, the paper's y); ``mask (B, N)``. Sums are returned so that errors
can be accumulated over batches and divided once (every vehicle weighs the same).
"""

from __future__ import annotations

import torch

METRICS = ("ade", "fde", "rmse_x", "rmse_y")


def error_sums(pred: torch.Tensor, truth: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
    m = mask.to(pred.dtype)  # (B, N)
    err = pred - truth
    dist = torch.linalg.vector_norm(err, dim=1)  # (B, F, N)
    horizon = pred.shape[2]
    return {
        "n_vehicles": m.sum(),
        "n_points": m.sum() * horizon,
        "sum_dist": (dist * m[:, None, :]).sum(),
        "sum_final_dist": (dist[:, -1, :] * m).sum(),
        "sum_sq_x": ((err[:, 0] ** 2) * m[:, None, :]).sum(),
        "sum_sq_y": ((err[:, 1] ** 2) * m[:, None, :]).sum(),
    }


def finalize(sums: dict[str, torch.Tensor]) -> dict[str, float]:
    """ADE, FDE, RMSE_x, RMSE_y (metres) from accumulated sums."""
    n_pts, n_veh = float(sums["n_points"]), float(sums["n_vehicles"])
    return {
        "ade": float(sums["sum_dist"]) / n_pts,
        "fde": float(sums["sum_final_dist"]) / n_veh,
        "rmse_x": (float(sums["sum_sq_x"]) / n_pts) ** 0.5,
        "rmse_y": (float(sums["sum_sq_y"]) / n_pts) ** 0.5,
    }


def accumulate(total: dict | None, sums: dict[str, torch.Tensor]) -> dict:
    if total is None:
        return {k: v.detach().clone() for k, v in sums.items()}
    return {k: total[k] + v.detach() for k, v in sums.items()}
