"""Mutual-information estimators, vectorised over a batch of series pairs (the numpy oracle of
the compiled kernels in :mod:`lcew.kernels.compiled`).

KSG (Kraskov, Stögbauer, Grassberger 2004, estimator 1), exactly as scikit-learn's
``mutual_info_regression(x[:, None], y, n_neighbors=k, random_state=0)`` computes it for one
pair:

* each series is divided by its standard deviation (ddof 0) over the pair's common samples;
* tiny noise breaks exact ties, as Kraskov et al. advise and scikit-learn does:
  ``1e-10 * max(1, mean|x / std|) * z`` with ``z`` the first ``n`` standard normals of
  ``RandomState(0)`` for x and the next ``n`` for y (so stopped cars and rounded positions,
  which hold many exact duplicates, get scikit-learn's value, not a degenerate count);
* max-norm in the joint space, ``eps_i`` the distance to the k-th neighbour, ``n_x(i)`` the
  points strictly closer than ``eps_i`` in x (scikit-learn: radius ``nextafter(eps, 0)``; with
  ``eps = 0`` that counts exact duplicates, never -1), and

    I = psi(n) + psi(k) - < psi(n_x + 1) + psi(n_y + 1) >,   clipped at 0, in nats.

Series are centred (in float64) before anything else: MI is translation invariant, and
positions s ~ 1000 m with centimetre spread lose their information in any later cast.
Rows of ``(B, n)`` arrays come with a validity mask: a pair uses the steps where both are
valid; fewer than ``min_samples`` valid steps, or a constant series, give 0 — never NaN.
(Departure from scikit-learn: it would estimate MI of a constant series from the tie-breaking
noise alone; a car standing still the whole window carries no information, so 0.)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import digamma

#: noise amplitude relative to max(1, mean |scaled series|) (scikit-learn's choice)
NOISE_SCALE = 1e-10


@lru_cache(maxsize=None)
def tie_noise(n_max: int) -> np.ndarray:
    """The standard normals scikit-learn's ``random_state=0`` adds: ``2 * n_max`` values."""
    z = np.random.RandomState(0).standard_normal(2 * n_max)
    z.setflags(write=False)
    return z


@lru_cache(maxsize=None)
def digamma_table(n: int) -> np.ndarray:
    """``table[m] = digamma(m)`` for m = 1 .. n + 1 (``table[0]`` unused)."""
    t = np.zeros(n + 2)
    t[1:] = digamma(np.arange(1, n + 2, dtype=np.float64))
    t.setflags(write=False)
    return t


def _standardised(x: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row centred and divided by its std over its valid entries, with scikit-learn's
    tie-breaking noise added at the valid entries (their rank among the row's valid ones picks
    the noise value); invalid entries are 0. Returns the series and a not-constant flag."""
    cnt = valid.sum(axis=1)
    safe = np.maximum(cnt, 1)
    mean = np.where(valid, x, 0.0).sum(axis=1) / safe
    centred = np.where(valid, x - mean[:, None], 0.0)
    std = np.sqrt((centred**2).sum(axis=1) / safe)
    ok = std > 1e-12 * np.maximum(1.0, np.abs(mean))
    std = np.where(ok, std, 1.0)
    # scikit-learn's amplitude uses the *uncentred* scaled magnitude
    amp = NOISE_SCALE * np.maximum(1.0, (np.abs(np.where(valid, x, 0.0)).sum(axis=1) / safe) / std)
    return centred / std[:, None], ok, amp, cnt


def ksg_mi(
    x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None, *, k: int = 3, min_samples: int = 10
) -> np.ndarray:
    """KSG mutual information of each row pair ``(x[b], y[b])``; returns ``(B,)`` nats."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    valid = np.ones(x.shape, dtype=bool) if valid is None else np.atleast_2d(valid)
    valid = valid & np.isfinite(x) & np.isfinite(y)
    x = np.where(valid, x, 0.0)
    y = np.where(valid, y, 0.0)
    xs, okx, ampx, n_valid = _standardised(x, valid)
    ys, oky, ampy, _ = _standardised(y, valid)
    usable = (n_valid >= max(min_samples, k + 1)) & okx & oky
    out = np.zeros(len(x))
    if not usable.any():
        return out
    xs, ys, v, n = xs[usable], ys[usable], valid[usable], n_valid[usable]
    w = x.shape[1]
    z = tie_noise(w)
    rank = np.cumsum(v, axis=1) - 1  # rank among valid
    xs = np.where(v, xs + ampx[usable, None] * z[np.clip(rank, 0, None)], 0.0)
    ys = np.where(v, ys + ampy[usable, None] * z[np.clip(n[:, None] + rank, 0, 2 * w - 1)], 0.0)
    dx = np.abs(xs[:, :, None] - xs[:, None, :])
    dy = np.abs(ys[:, :, None] - ys[:, None, :])
    pair_ok = v[:, :, None] & v[:, None, :] & ~np.eye(w, dtype=bool)[None]
    dz = np.where(pair_ok, np.maximum(dx, dy), np.inf)  # not its own neighbour
    eps = np.partition(dz, k - 1, axis=2)[:, :, k - 1 : k]  # k-th joint neighbour
    # strictly closer than eps (radius nextafter(eps, 0)); eps = 0 counts exact duplicates
    nx = np.count_nonzero(pair_ok & ((dx < eps) | (dx == 0)), axis=2)
    ny = np.count_nonzero(pair_ok & ((dy < eps) | (dy == 0)), axis=2)
    table = digamma_table(w)
    terms = np.where(v, table[nx + 1] + table[ny + 1], 0.0).sum(axis=1)
    out[usable] = np.maximum(table[n] + table[k] - terms / n, 0.0)
    return out


def histogram_mi(
    x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None, *, bins: int = 8, min_samples: int = 10
) -> np.ndarray:
    """Plug-in MI of equal-width histograms (``bins`` per axis) per row pair, nats."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    valid = np.ones(x.shape, dtype=bool) if valid is None else np.atleast_2d(valid)
    valid = valid & np.isfinite(x) & np.isfinite(y)
    n = valid.sum(axis=1)

    def binned(v):
        lo = np.where(valid, v, np.inf).min(axis=1, keepdims=True)
        hi = np.where(valid, v, -np.inf).max(axis=1, keepdims=True)
        width = np.where(hi > lo, hi - lo, 1.0)
        return np.clip(((v - lo) / width * bins).astype(np.int64), 0, bins - 1), (hi > lo)[:, 0]

    bx, okx = binned(np.where(valid, x, 0.0))
    by, oky = binned(np.where(valid, y, 0.0))
    usable = (n >= min_samples) & okx & oky
    cell = np.where(valid, bx * bins + by, bins * bins)  # invalid -> overflow cell
    rows = np.repeat(np.arange(len(x)), x.shape[1])
    joint = np.zeros((len(x), bins * bins + 1))
    np.add.at(joint, (rows, cell.ravel()), 1.0)
    joint = joint[:, :-1].reshape(len(x), bins, bins) / np.maximum(n, 1)[:, None, None]
    px, py = joint.sum(axis=2), joint.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = joint / (px[:, :, None] * py[:, None, :])
        terms = np.where(joint > 0, joint * np.log(ratio), 0.0)
    return np.where(usable, np.maximum(terms.sum(axis=(1, 2)), 0.0), 0.0)
