"""The MI adjacency as landed before the compiled kernels (commit de698ad), kept here only as
the speed baseline of ``bench_mi.py``: per-series float32 distance matrices shared by all
pairs, ``np.partition`` for the k-th neighbour. It has the two defects the current code fixes
(exact ties give eps = 0 and a count of -1; uncentred series cast to float32), so its values
are not compared, only its time."""

from __future__ import annotations

import numpy as np
from scipy.special import digamma


def _scaled(x, valid):
    cnt = np.maximum(valid.sum(axis=1), 1)
    xm = np.where(valid, x, 0.0)
    mean = xm.sum(axis=1) / cnt
    std = np.sqrt(np.where(valid, (x - mean[:, None]) ** 2, 0.0).sum(axis=1) / cnt)
    ok = std > 1e-12 * np.maximum(1.0, np.abs(mean))
    return xm / np.where(ok, std, 1.0)[:, None], ok


def _ksg(dx, dy, valid, k):
    n = dx.shape[1]
    dz = np.maximum(dx, dy) + np.where(np.eye(n, dtype=bool), np.inf, 0.0).astype(dx.dtype)
    eps = np.partition(dz, k - 1, axis=2)[:, :, k - 1 : k]
    nx = np.count_nonzero(dx < eps, axis=2) - 1
    ny = np.count_nonzero(dy < eps, axis=2) - 1
    table = digamma(np.arange(1, n + 2, dtype=np.float64))
    terms = table[nx] + table[ny]
    return np.maximum(table[n - 1] + digamma(k) - terms.sum(axis=1) / n, 0.0)


def legacy_mi_adjacency(pos, valid, steps, window=30, k=3, min_samples=10, batch=256):
    n_veh = pos.shape[0]
    idx = steps[:, None] - window + 1 + np.arange(window)[None, :]
    inside = idx >= 0
    idx_c = np.clip(idx, 0, None)
    series = np.transpose(pos[:, idx_c, :], (1, 0, 3, 2))
    ok = np.transpose(valid[:, idx_c], (1, 0, 2)) & inside[:, None, :]
    t_, n_, _, _ = series.shape
    scaled, nonconst = _scaled(series.reshape(-1, window), np.repeat(ok.reshape(-1, window), 2, 0))
    scaled = scaled.reshape(t_, n_, 2, window).astype(np.float32)
    dist = np.abs(scaled[..., :, None] - scaled[..., None, :])
    nonconst = nonconst.reshape(t_, n_, 2)
    ti, ii, jj = np.nonzero(np.triu(np.ones((n_veh, n_veh), dtype=bool), 1)[None].repeat(len(steps), 0))
    ct, ci, cj = np.repeat(ti, 4), np.repeat(ii, 4), np.repeat(jj, 4)
    va, vb = np.tile([0, 0, 1, 1], len(ti)), np.tile([0, 1, 0, 1], len(ti))
    pair_ok = ok[ct, ci] & ok[ct, cj]
    usable = (pair_ok.sum(axis=1) >= min_samples) & nonconst[ct, ci, va] & nonconst[ct, cj, vb]
    mi = np.zeros(len(ct))
    todo = np.flatnonzero(usable)
    for lo in range(0, len(todo), batch):
        sel = todo[lo : lo + batch]
        mi[sel] = _ksg(dist[ct[sel], ci[sel], va[sel]], dist[ct[sel], cj[sel], vb[sel]], pair_ok[sel], k)
    out = np.zeros((len(steps), n_veh, n_veh))
    best = mi.reshape(-1, 4).max(axis=1)
    out[ti, ii, jj] = best
    out[ti, jj, ii] = best
    return out
