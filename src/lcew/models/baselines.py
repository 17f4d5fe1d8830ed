"""Kinematic baselines on the same windows: constant velocity and constant acceleration.

Inputs are the model's: observed positions relative to the last observed one ``x (B, 2, T, N)``
at 10 Hz; outputs future positions relative to it, ``(B, 2, F, N)``. Velocity (and
acceleration) are the derivatives at the last frame of a least-squares polynomial over the last
``fit_frames`` frames: differencing two noisy positions (drone data, ~0.1 m) would give the
baselines a velocity error of ~1.4 m/s, an unfair strawman.
"""

from __future__ import annotations

import functools

import torch


@functools.lru_cache(maxsize=16)
def _projection(degree: int, n: int, dtype: torch.dtype) -> torch.Tensor:
    """The least-squares fit of a degree-``degree`` polynomial to ``n`` frames (the last at 0):
    the same matrix at every call, so computed once (the online Warner calls it every step)."""
    tau = torch.arange(-(n - 1), 1, dtype=torch.float64)
    vander = torch.stack([tau**k for k in range(degree + 1)], dim=1)  # (n, degree+1)
    return torch.linalg.pinv(vander).to(dtype)  # (degree+1, n)


def _derivatives(x: torch.Tensor, degree: int, fit_frames: int) -> torch.Tensor:
    """Per-step derivatives (velocity, acceleration, ...) at the last frame: (B, 2, degree, N)."""
    n = min(fit_frames, x.shape[2])
    proj = _projection(degree, n, x.dtype)
    coef = torch.einsum("kn,bcnv->bckv", proj, x[:, :, -n:, :])
    factorial = torch.tensor([1.0, 1.0, 2.0, 6.0][: degree + 1], dtype=x.dtype)
    return (coef * factorial[None, None, :, None])[:, :, 1:]  # d^k p / d tau^k


def constant_velocity(x: torch.Tensor, horizon: int, fit_frames: int = 10) -> torch.Tensor:
    v = _derivatives(x, 1, fit_frames)[:, :, 0]
    k = torch.arange(1, horizon + 1, dtype=x.dtype)[None, None, :, None]
    return v[:, :, None, :] * k


def constant_acceleration(x: torch.Tensor, horizon: int, fit_frames: int = 10) -> torch.Tensor:
    d = _derivatives(x, 2, fit_frames)
    v, acc = d[:, :, 0], d[:, :, 1]
    k = torch.arange(1, horizon + 1, dtype=x.dtype)[None, None, :, None]
    return v[:, :, None, :] * k + 0.5 * acc[:, :, None, :] * k**2
