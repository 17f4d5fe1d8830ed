"""Mutual-information estimators, vectorised over a batch of series pairs.

KSG (Kraskov, Stögbauer, Grassberger 2004, estimator 1), as scikit-learn's
``mutual_info_regression`` computes it for one pair: max-norm in the joint space, ``eps_i`` the
distance to the k-th neighbour, ``n_x(i)`` the points strictly closer than ``eps_i`` in x, and

    I = psi(n) + psi(k) - < psi(n_x + 1) + psi(n_y + 1) >,   clipped at 0, in nats.

Each series is scaled by its standard deviation first (scikit-learn does the same, so the
max-norm weighs both variables alike). Series are rows of ``(B, n)`` arrays with a validity
mask: a pair uses the time steps where both are valid; fewer than ``min_samples`` valid steps,
or a constant series, give 0 — never NaN.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import digamma


def _scaled(x: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Divide each row by its std over its valid entries (ddof 0, like sklearn's scale)."""
    cnt = valid.sum(axis=1)
    safe = np.maximum(cnt, 1)
    xm = np.where(valid, x, 0.0)
    mean = xm.sum(axis=1) / safe
    var = (np.where(valid, (x - mean[:, None]) ** 2, 0.0)).sum(axis=1) / safe
    std = np.sqrt(var)
    ok = std > 1e-12 * np.maximum(1.0, np.abs(mean))
    return xm / np.where(ok, std, 1.0)[:, None], ok


def ksg_from_distances(dx: np.ndarray, dy: np.ndarray, valid: np.ndarray, k: int) -> np.ndarray:
    """KSG estimate from marginal distance matrices ``(B, n, n)`` of scaled series.

    ``valid`` ``(B, n)`` marks the time steps both series have; callers ensure >= k + 1 of them.
    """
    n = dx.shape[1]
    dz = np.maximum(dx, dy)
    dz += _self_mask(n, dz.dtype)                       # a point is not its own neighbour
    full = bool(valid.all())
    if not full:  # missing steps are nobody's neighbours and count for nothing
        pair_ok = valid[:, :, None] & valid[:, None, :]
        dz[~pair_ok] = np.inf
    eps = np.partition(dz, k - 1, axis=2)[:, :, k - 1:k]          # k-th joint neighbour
    # points strictly closer than eps in each marginal (sklearn: radius nextafter(eps, 0)),
    # the point itself (distance 0) included here and subtracted below
    cx, cy = dx < eps, dy < eps
    if not full:
        cx &= pair_ok
        cy &= pair_ok
    nx = np.count_nonzero(cx, axis=2) - 1
    ny = np.count_nonzero(cy, axis=2) - 1
    terms = _digamma_int(nx + 1, n) + _digamma_int(ny + 1, n)
    n_valid = np.full(len(dx), n) if full else valid.sum(axis=1)
    if not full:
        terms = np.where(valid, terms, 0.0)
    mi = _digamma_int(n_valid, n) + digamma(k) - terms.sum(axis=1) / n_valid
    return np.maximum(mi, 0.0)


@lru_cache(maxsize=None)
def _digamma_table(n: int) -> np.ndarray:
    return digamma(np.arange(1, n + 2, dtype=np.float64))


def _digamma_int(m: np.ndarray, n: int) -> np.ndarray:
    """digamma of positive integers <= n + 1, by table lookup (exact, and much faster)."""
    return _digamma_table(n)[m - 1]


@lru_cache(maxsize=None)
def _self_mask(n: int, dtype) -> np.ndarray:
    return np.where(np.eye(n, dtype=bool), np.inf, 0.0).astype(dtype)


def ksg_mi(x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None, *, k: int = 3,
           min_samples: int = 10, scale: bool = True) -> np.ndarray:
    """KSG mutual information of each row pair ``(x[b], y[b])``; returns ``(B,)`` nats."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    valid = np.ones(x.shape, dtype=bool) if valid is None else np.atleast_2d(valid)
    valid = valid & np.isfinite(x) & np.isfinite(y)
    if scale:
        x, okx = _scaled(x, valid)
        y, oky = _scaled(y, valid)
    else:
        okx = oky = np.ones(len(x), dtype=bool)
    usable = (valid.sum(axis=1) >= max(min_samples, k + 1)) & okx & oky
    out = np.zeros(len(x))
    if usable.any():
        xu, yu = x[usable], y[usable]
        dx = np.abs(xu[:, :, None] - xu[:, None, :])
        dy = np.abs(yu[:, :, None] - yu[:, None, :])
        out[usable] = ksg_from_distances(dx, dy, valid[usable], k)
    return out


def histogram_mi(x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None, *,
                 bins: int = 8, min_samples: int = 10) -> np.ndarray:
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
    cell = np.where(valid, bx * bins + by, bins * bins)         # invalid -> overflow cell
    rows = np.repeat(np.arange(len(x)), x.shape[1])
    joint = np.zeros((len(x), bins * bins + 1))
    np.add.at(joint, (rows, cell.ravel()), 1.0)
    joint = joint[:, :-1].reshape(len(x), bins, bins) / np.maximum(n, 1)[:, None, None]
    px, py = joint.sum(axis=2), joint.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = joint / (px[:, :, None] * py[:, None, :])
        terms = np.where(joint > 0, joint * np.log(ratio), 0.0)
    return np.where(usable, np.maximum(terms.sum(axis=(1, 2)), 0.0), 0.0)
