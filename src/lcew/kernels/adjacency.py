"""Weighted adjacency sequences ``A_1..A_T`` of a ROI (paper eq. 1-2, 6, 7) and eq. 3.

Inputs are road-frame positions of the ROI's N vehicles, ``pos (N, L, 2)`` = (s, d) over
L frames, with a validity mask ``valid (N, L)`` (a track may start inside the look-back).

* ``mi``: a_ij(t) = max over the 4 pairs of (s_i, d_i) x (s_j, d_j) of the MI over the
  ``window`` frames ending at t; estimator KSG (k-NN) or histogram; computed on positions
  (the paper). a_ii = 0; too few samples or a constant series -> 0, never NaN.
* ``mi_displacement``: the same on per-step displacements (the signal ablation: two
  monotone position series of any two moving cars share much MI whatever they do).
* ``l2``: 1 / ||p_i - p_j|| at t (0 where the distance is 0 or a position is missing).
* ``l``: 1 / |s_i - s_j| at t (likewise).

All pairs and all steps are computed in batched array operations; the online warner calls
:func:`mi_adjacency_step` for the newest step only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcew.errors import ConfigError
from lcew.kernels.compiled import ksg_adjacency_entries
from lcew.kernels.mutual_information import digamma_table, histogram_mi, ksg_mi, tie_noise

#: MI kernels and the signal each computes MI on: the signal is part of the kernel's name, so
#: that both can be precomputed into one adjacency file and trained side by side
MI_KERNELS = {"mi": "position", "mi_displacement": "displacement"}
KERNELS = (*MI_KERNELS, "l2", "l")


@dataclass(frozen=True, kw_only=True)
class MiConfig:
    window: int  # look-back samples of each MI estimate
    estimator: str  # ksg | histogram
    k: int  # KSG neighbours
    bins: int  # histogram bins per axis
    #: position (paper) | displacement; set from the kernel by :func:`mi_config_for`
    signal: str = "position"
    min_samples: int  # fewer valid samples in the window -> weight 0
    #: (step, pair) entries per batch of the numpy path (bounds memory: batch x window^2)
    batch: int
    #: numba (compiled) | numpy (the oracle); results do not depend on it
    backend: str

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
        if self.backend not in ("numba", "numpy"):
            raise ConfigError("mi.backend", f"must be 'numba' or 'numpy', got {self.backend!r}")
        if self.batch < 1:
            raise ConfigError("mi.batch", "must be >= 1")


def mi_config_for(kernel: str, cfg: MiConfig) -> MiConfig:
    """The MI settings of an MI kernel: ``cfg`` with the kernel's signal."""
    from dataclasses import replace

    if kernel not in MI_KERNELS:
        raise ConfigError("kernel", f"{kernel!r} is not an MI kernel ({', '.join(MI_KERNELS)})")
    return replace(cfg, signal=MI_KERNELS[kernel])


#: the MI settings that change the values (not batch or backend: speed only)
MI_VALUE_SETTINGS = ("estimator", "window", "k", "bins", "min_samples")


def mi_settings(cfg: MiConfig) -> dict:
    """What an MI adjacency was computed with, stored beside it and in the checkpoints of
    models trained on it (the signal follows from the kernel's name)."""
    return {key: getattr(cfg, key) for key in MI_VALUE_SETTINGS}


def check_mi_settings(expected: dict | None, found: dict | None, expected_from: str, found_from: str) -> None:
    """Refuse MI computed otherwise than a model was trained with, naming both values;
    unrecorded settings (files from before they were stored) cannot be checked."""
    if not expected or not found:
        return
    differ = [k for k in MI_VALUE_SETTINGS if k in expected and k in found and expected[k] != found[k]]
    if differ:
        listing = ", ".join(f"mi.{k} {expected[k]!r} vs {found[k]!r}" for k in differ)
        raise ConfigError(
            f"mi.{differ[0]}",
            f"{expected_from} was trained on MI computed with other settings than {found_from}: {listing}; "
            "use the model's settings (e.g. lcew-mi "
            + " ".join(f"mi.{k}={expected[k]}" for k in differ)
            + ") or train on these",
        )


def mi_lookback(cfg: MiConfig) -> int:
    """Frames before a step that the MI kernels read: ``window - 1`` for positions, one more
    for displacements (the window's first displacement needs the frame before it), so that a
    window holds ``window`` values wherever the tracks reach back that far. Histories keep the
    longer of the two; the position kernel ignores the extra frame."""
    return cfg.window


def mi_signal(pos: np.ndarray, valid: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The series MI is estimated on (``MiConfig.signal``): the positions as they are, or the
    per-step displacements (valid where both steps are)."""
    if kind == "position":
        return pos, valid
    disp = np.zeros_like(pos)
    disp[:, 1:] = pos[:, 1:] - pos[:, :-1]
    v = np.zeros_like(valid)
    v[:, 1:] = valid[:, 1:] & valid[:, :-1]
    return disp, v


def mi_adjacency(
    pos: np.ndarray,
    valid: np.ndarray,
    steps: np.ndarray,
    cfg: MiConfig,
    need: np.ndarray | None = None,
    keys: np.ndarray | None = None,
) -> np.ndarray:
    """MI adjacency at frame indices ``steps`` (each the last frame of its window).

    Returns ``(len(steps), N, N)``, symmetric with a zero diagonal. ``need (T, N, N)``, if
    given, limits the work to the (step, i, j) entries that are true (others stay 0).
    ``keys (N,)`` (track ids; default the row order) fix which vehicle of a pair takes which
    tie-breaking noise, so that entries do not depend on the order of the rows.
    """
    pos = np.asarray(pos, dtype=np.float64)
    sig, sig_valid = mi_signal(pos, np.asarray(valid, dtype=bool), cfg.signal)
    n_veh = pos.shape[0]
    steps = np.asarray(steps, dtype=np.int64)
    out = np.zeros((len(steps), n_veh, n_veh))
    if n_veh < 2 or len(steps) == 0:
        return out
    upper = np.triu(np.ones((n_veh, n_veh), dtype=bool), 1)[None]
    if need is not None:
        upper = upper & (need | np.transpose(need, (0, 2, 1)))
    else:
        upper = np.broadcast_to(upper, (len(steps), n_veh, n_veh))
    ti, ii, jj = np.nonzero(upper)
    keys = np.arange(n_veh) if keys is None else np.asarray(keys)
    best = mi_entries(sig, sig_valid, steps, ti, ii, jj, cfg, keys)
    out[ti, ii, jj] = best
    out[ti, jj, ii] = best
    return out


def mi_entries(
    sig: np.ndarray,
    sig_valid: np.ndarray,
    steps: np.ndarray,
    ti: np.ndarray,
    ii: np.ndarray,
    jj: np.ndarray,
    cfg: MiConfig,
    keys: np.ndarray,
) -> np.ndarray:
    """a_ij of each (step index, i, j) triple: the max over the 4 (s, d) x (s, d) MI estimates
    over the pair's common valid frames of the window ending at ``steps[ti]``; of a pair, the
    vehicle with the smaller key is scikit-learn's x (see :mod:`lcew.kernels.mutual_information`)."""
    if cfg.estimator == "ksg" and cfg.backend == "numba":
        w = cfg.window
        return ksg_adjacency_entries(
            np.ascontiguousarray(sig, dtype=np.float64),
            np.ascontiguousarray(sig_valid),
            steps.astype(np.int64),
            ti.astype(np.int64),
            ii.astype(np.int64),
            jj.astype(np.int64),
            np.asarray(keys, dtype=np.int64),
            w,
            cfg.k,
            cfg.min_samples,
            tie_noise(w),
            digamma_table(w),
        )
    return _mi_entries_numpy(sig, sig_valid, steps, ti, ii, jj, cfg, keys)


def _mi_entries_numpy(sig, sig_valid, steps, ti, ii, jj, cfg: MiConfig, keys) -> np.ndarray:
    """The numpy oracle of :func:`mi_entries` (batched over triples)."""
    w = cfg.window
    swap = keys[jj] < keys[ii]
    ii, jj = np.where(swap, jj, ii), np.where(swap, ii, jj)
    best = np.zeros(len(ti))
    for lo in range(0, len(ti), cfg.batch):
        t, i, j = ti[lo : lo + cfg.batch], ii[lo : lo + cfg.batch], jj[lo : lo + cfg.batch]
        idx = steps[t][:, None] - w + 1 + np.arange(w)[None, :]  # (P, w)
        inside = idx >= 0
        idx = np.clip(idx, 0, None)
        xi, xj = sig[i[:, None], idx], sig[j[:, None], idx]  # (P, w, 2)
        ok = inside & sig_valid[i[:, None], idx] & sig_valid[j[:, None], idx]
        for a in (0, 1):
            for b in (0, 1):
                if cfg.estimator == "ksg":
                    mi = ksg_mi(xi[..., a], xj[..., b], ok, k=cfg.k, min_samples=cfg.min_samples)
                else:
                    mi = histogram_mi(xi[..., a], xj[..., b], ok, bins=cfg.bins, min_samples=cfg.min_samples)
                best[lo : lo + cfg.batch] = np.maximum(best[lo : lo + cfg.batch], mi)
    return best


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
    p = np.transpose(pos[:, steps, :], (1, 0, 2))  # (T, N, 2)
    v = np.transpose(valid[:, steps], (1, 0))
    dist = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    a = inverse_distance(dist)
    return np.where(v[:, :, None] & v[:, None, :], a, 0.0)


def l_adjacency(pos: np.ndarray, valid: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Eq. 7 at each of ``steps``: longitudinal gap only."""
    s = pos[:, steps, 0].T  # (T, N)
    v = valid[:, steps].T
    a = inverse_distance(np.abs(s[:, :, None] - s[:, None, :]))
    return np.where(v[:, :, None] & v[:, None, :], a, 0.0)


def adjacency(
    kernel: str, pos: np.ndarray, valid: np.ndarray, steps: np.ndarray, mi_cfg: MiConfig | None = None
) -> np.ndarray:
    if kernel in MI_KERNELS:
        if mi_cfg is None:
            raise ValueError(f"the {kernel} kernel needs the MI settings (mi_cfg)")
        return mi_adjacency(pos, valid, steps, mi_config_for(kernel, mi_cfg))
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
