"""Weighted adjacency sequences ``A_1..A_T`` of a ROI (paper eq. 1-2, 6, 7) and eq. 3.

Inputs are road-frame positions of the ROI's N vehicles, ``pos (N, L, 2)`` = (s, d) over
L frames, with a validity mask ``valid (N, L)`` (a track may start inside the look-back).

* ``mi``: a_ij(t) = max over the 4 pairs of (s_i, d_i) x (s_j, d_j) of the MI over the
  ``window`` frames ending at t; estimator KSG (k-NN) or histogram; signal positions
  (the paper) or per-step displacements. a_ii = 0; too few samples or a constant
  series -> 0, never NaN.
* ``l2``: 1 / ||p_i - p_j|| at t (0 where the distance is 0 or a position is missing).
* ``l``: 1 / |s_i - s_j| at t (likewise).

All pairs and all steps are computed in batched array operations; the online warner calls
:func:`mi_adjacency_step` for the newest step only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcew.errors import ConfigError
from lcew.kernels.mi import _scaled, histogram_mi, ksg_from_distances

KERNELS = ("mi", "l2", "l")


@dataclass(frozen=True)
class MiConfig:
    window: int = 30              # look-back samples of each MI estimate
    estimator: str = "ksg"        # ksg | histogram
    k: int = 3                    # KSG neighbours
    bins: int = 5                 # histogram bins per axis
    signal: str = "position"      # position (paper) | displacement
    min_samples: int = 10         # fewer valid samples in the window -> weight 0
    #: pair-combinations per batch (bounds memory: batch x window^2 floats)
    batch: int = 2048

    def __post_init__(self) -> None:
        if self.estimator not in ("ksg", "histogram"):
            raise ConfigError("mi.estimator", f"must be 'ksg' or 'histogram', got {self.estimator!r}")
        if self.signal not in ("position", "displacement"):
            raise ConfigError("mi.signal", f"must be 'position' or 'displacement', got {self.signal!r}")
        if self.window < 2:
            raise ConfigError("mi.window", "must be >= 2")
        if self.k < 1 or self.k >= self.window:
            raise ConfigError("mi.k", f"must lie in [1, window), got {self.k}")
        if self.min_samples <= self.k:
            raise ConfigError("mi.min_samples", "must exceed mi.k")
        if self.batch < 1:
            raise ConfigError("mi.batch", "must be >= 1")


def _signal(pos: np.ndarray, valid: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind == "position":
        return pos, valid
    disp = np.zeros_like(pos)
    disp[:, 1:] = pos[:, 1:] - pos[:, :-1]
    v = np.zeros_like(valid)
    v[:, 1:] = valid[:, 1:] & valid[:, :-1]
    return disp, v


def mi_adjacency(pos: np.ndarray, valid: np.ndarray, steps: np.ndarray, cfg: MiConfig,
                 need: np.ndarray | None = None) -> np.ndarray:
    """MI adjacency at frame indices ``steps`` (each the last frame of its window).

    Returns ``(len(steps), N, N)``, symmetric with a zero diagonal. ``need (T, N, N)``, if
    given, limits the work to the (step, i, j) entries that are true (others stay 0).
    """
    pos = np.asarray(pos, dtype=np.float64)
    sig, sig_valid = _signal(pos, np.asarray(valid, dtype=bool), cfg.signal)
    n_veh = pos.shape[0]
    steps = np.asarray(steps)
    out = np.zeros((len(steps), n_veh, n_veh))
    if n_veh < 2 or len(steps) == 0:
        return out
    w = cfg.window
    # windows: (T, N, 2, w) series and (T, N, w) validity; frames before 0 are missing
    idx = steps[:, None] - w + 1 + np.arange(w)[None, :]                 # (T, w)
    inside = idx >= 0
    idx_c = np.clip(idx, 0, None)
    series = np.transpose(sig[:, idx_c, :], (1, 0, 3, 2))               # (T, N, 2, w)
    ok = np.transpose(sig_valid[:, idx_c], (1, 0, 2)) & inside[:, None, :]  # (T, N, w)
    # scale each series over its own valid samples (what sklearn does per variable)
    t_, n_, _, _ = series.shape
    flat = series.reshape(t_ * n_ * 2, w)
    flat_ok = np.repeat(ok.reshape(t_ * n_, w), 2, axis=0)
    scaled, nonconst = _scaled(flat, flat_ok)
    # marginal distance matrices, once per series: (T, N, 2, w, w), float32 (ample for ranks)
    scaled = scaled.reshape(t_, n_, 2, w).astype(np.float32)
    dist = np.abs(scaled[..., :, None] - scaled[..., None, :])
    nonconst = nonconst.reshape(t_, n_, 2)
    # every (step, i < j, a, b) combination of variables
    upper = np.triu(np.ones((n_veh, n_veh), dtype=bool), 1)[None].repeat(len(steps), 0)
    if need is not None:
        upper &= need | np.transpose(need, (0, 2, 1))
    ti, ii, jj = np.nonzero(upper)
    combos_t, combos_i, combos_j = np.repeat(ti, 4), np.repeat(ii, 4), np.repeat(jj, 4)
    va = np.tile([0, 0, 1, 1], len(ti))      # s_i, s_i, d_i, d_i
    vb = np.tile([0, 1, 0, 1], len(ti))      # s_j, d_j, s_j, d_j
    pair_ok = ok[combos_t, combos_i] & ok[combos_t, combos_j]
    usable = ((pair_ok.sum(axis=1) >= cfg.min_samples)
              & nonconst[combos_t, combos_i, va] & nonconst[combos_t, combos_j, vb])
    mi = np.zeros(len(combos_t))
    todo = np.flatnonzero(usable)
    for lo in range(0, len(todo), cfg.batch):
        sel = todo[lo:lo + cfg.batch]
        v = pair_ok[sel]
        if cfg.estimator == "ksg":
            dx = dist[combos_t[sel], combos_i[sel], va[sel]]
            dy = dist[combos_t[sel], combos_j[sel], vb[sel]]
            mi[sel] = ksg_from_distances(dx, dy, v, cfg.k)
        else:
            x = scaled[combos_t[sel], combos_i[sel], va[sel]]
            y = scaled[combos_t[sel], combos_j[sel], vb[sel]]
            mi[sel] = histogram_mi(x, y, v, bins=cfg.bins, min_samples=cfg.min_samples)
    best = mi.reshape(-1, 4).max(axis=1)
    out[ti, ii, jj] = best
    out[ti, jj, ii] = best
    return out


def mi_adjacency_step(pos: np.ndarray, valid: np.ndarray, cfg: MiConfig) -> np.ndarray:
    """The newest A_t only: MI over the last ``window`` frames of a cached ROI history."""
    last = np.array([pos.shape[1] - 1])
    return mi_adjacency(pos, valid, last, cfg)[0]


def inverse_distance(diff: np.ndarray) -> np.ndarray:
    """1 / |diff| elementwise with 0 where the distance is 0 or undefined."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / diff
    return np.where(np.isfinite(inv) & (diff > 0), inv, 0.0)


def l2_adjacency(pos: np.ndarray, valid: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Eq. 6 at each of ``steps``: ``(T, N, N)``."""
    p = np.transpose(pos[:, steps, :], (1, 0, 2))                         # (T, N, 2)
    v = np.transpose(valid[:, steps], (1, 0))
    dist = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    a = inverse_distance(dist)
    return np.where(v[:, :, None] & v[:, None, :], a, 0.0)


def l_adjacency(pos: np.ndarray, valid: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Eq. 7 at each of ``steps``: longitudinal gap only."""
    s = pos[:, steps, 0].T                                                # (T, N)
    v = valid[:, steps].T
    a = inverse_distance(np.abs(s[:, :, None] - s[:, None, :]))
    return np.where(v[:, :, None] & v[:, None, :], a, 0.0)


def adjacency(kernel: str, pos: np.ndarray, valid: np.ndarray, steps: np.ndarray,
              mi_cfg: MiConfig | None = None) -> np.ndarray:
    if kernel == "mi":
        return mi_adjacency(pos, valid, steps, mi_cfg or MiConfig())
    if kernel == "l2":
        return l2_adjacency(pos, valid, steps)
    if kernel == "l":
        return l_adjacency(pos, valid, steps)
    raise ConfigError("kernel", f"unknown kernel {kernel!r}; known: {', '.join(KERNELS)}")


def normalize(a: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Eq. 3: ``Λ^{-1/2} (A + I) Λ^{-1/2}`` with Λ the degree matrix of A + I, per step.

    ``a`` is ``(..., N, N)``; ``mask (..., N)`` marks real (not padded) vehicles: padded rows
    and columns stay 0.
    """
    a = np.asarray(a, dtype=np.float64)
    n = a.shape[-1]
    eye = np.eye(n)
    if mask is not None:
        m = mask[..., :, None] & mask[..., None, :]
        a_hat = np.where(m, a + eye, 0.0)
    else:
        a_hat = a + eye
    deg = a_hat.sum(axis=-1)
    inv_sqrt = np.where(deg > 0, 1.0 / np.sqrt(np.where(deg > 0, deg, 1.0)), 0.0)
    return inv_sqrt[..., :, None] * a_hat * inv_sqrt[..., None, :]
