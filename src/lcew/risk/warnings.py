"""Warning generation (paper §2.2): the LCEW warner on predicted trajectories, the TTC-based
baseline and a null warner, behind one interface.

All positions are in the road frame (s along the road, d lateral, left +). A ROI is given
with the ego first (index 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcew.errors import ConfigError, DataError
from lcew.risk.obb import extend_forward, heading_from_path, obb_overlap, ttc

DT = 0.1  # s per frame (10 Hz)


@dataclass(frozen=True)
class RoiState:
    """Current states of a ROI's vehicles, the ego first."""

    ids: np.ndarray        # (N,) track ids
    s: np.ndarray
    d: np.ndarray
    v_s: np.ndarray
    v_d: np.ndarray
    psi_rel: np.ndarray
    length: np.ndarray
    width: np.ndarray
    lane: np.ndarray

    def __post_init__(self) -> None:
        for name in ("s", "d", "v_s", "v_d", "psi_rel", "length", "width"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.isfinite(v).all():
                i = int(np.flatnonzero(~np.isfinite(v))[0])
                raise DataError(f"vehicle {self.ids[i]} has a non-finite {name} ({v[i]})", field=name)
        for name in ("length", "width"):
            v = np.asarray(getattr(self, name), dtype=float)
            if (v <= 0).any():
                i = int(np.flatnonzero(v <= 0)[0])
                raise DataError(f"vehicle {self.ids[i]} has {name} {v[i]}: must be > 0", field=name)


@dataclass(frozen=True)
class Warning:
    ego: int
    warn: bool
    location: str | None = None          # "front" | "rear"
    horizon: int | None = None           # frames the prediction covered
    first_frame: int | None = None       # 1-based predicted frame of the first collision
    pair: tuple[int, int] | None = None  # the colliding vehicles (track ids)
    direct: bool | None = None           # the ego is one of them (recorded, not signalled)
    source: str = "lcew"


def pairwise_collisions(paths: np.ndarray, length: np.ndarray, width: np.ndarray,
                        psi0: np.ndarray, thw_buffer: float = 0.6,
                        backend: str = "numba") -> tuple[np.ndarray, np.ndarray]:
    """OBB collisions of every vehicle pair at every predicted frame.

    ``paths (N, F + 1, 2)``: the last observed position, then F predicted ones. The rear vehicle
    of a pair (smaller s at that frame) gets its box lengthened forward by speed x THW_buffer
    (eq. 5). Returns ``pairs (P, 2)`` (i < j) and ``collide (P, F)``. ``backend``: ``numba``
    (:func:`lcew.risk.compiled.obb_pair_hits`) or ``numpy`` (its oracle); identical verdicts.
    """
    n, f1, _ = paths.shape
    i, j = np.triu_indices(n, 1)
    if len(i) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros((0, f1 - 1), dtype=bool)
    psi = heading_from_path(paths, psi0)                                   # (N, F)
    speed = np.linalg.norm(np.diff(paths, axis=1), axis=-1) / DT           # (N, F)
    centre = np.ascontiguousarray(paths[:, 1:], dtype=np.float64)          # (N, F, 2)
    thw = np.full(len(i), float(thw_buffer))
    length = np.asarray(length, dtype=np.float64)
    width = np.asarray(width, dtype=np.float64)
    if backend == "numba":
        from lcew.risk.compiled import obb_pair_hits

        hit = obb_pair_hits(centre, np.ascontiguousarray(psi, dtype=np.float64),
                            np.ascontiguousarray(speed), length, width, thw,
                            i.astype(np.int64), j.astype(np.int64))
    else:
        hit = pair_hits_numpy(centre, psi, speed, length, width, thw, i, j)
    return np.stack([i, j], axis=1), hit


def pair_hits_numpy(centre, psi, speed, length, width, thw, i, j) -> np.ndarray:
    """The numpy oracle of :func:`lcew.risk.compiled.obb_pair_hits` (same arguments)."""
    # broad phase: a box (lengthened or not) lies within hypot(L/2 + v*THW, W/2) of its
    # centre, so pairs farther apart than the sum of these radii cannot overlap; only the
    # (pair, frame) entries left get the separating-axis test
    ext = np.maximum(speed, 0.0)
    near = (np.linalg.norm(centre[i] - centre[j], axis=-1)
            <= np.hypot(0.5 * length[i, None] + ext[i] * thw[:, None], 0.5 * width[i, None])
            + np.hypot(0.5 * length[j, None] + ext[j] * thw[:, None], 0.5 * width[j, None])
            + 1e-9)                                                         # (P, F)
    hit = np.zeros(near.shape, dtype=bool)
    p, k = np.nonzero(near)
    if len(p):
        a, b = i[p], j[p]
        a_rear = centre[a, k, 0] <= centre[b, k, 0]
        rear, front = np.where(a_rear, a, b), np.where(a_rear, b, a)
        c_rear, l_rear = extend_forward(centre[rear, k], psi[rear, k], length[rear],
                                        speed[rear, k], thw[p])
        hit[p, k] = obb_overlap(c_rear, psi[rear, k], l_rear, width[rear],
                                centre[front, k], psi[front, k], length[front], width[front])
    return hit


def lcew_warning(roi: RoiState, future: np.ndarray, thw_buffer: float = 0.6) -> Warning:
    """Warning of the ego (index 0) from predicted ``future (N, F, 2)`` positions (s, d)."""
    paths = np.concatenate([np.stack([roi.s, roi.d], axis=-1)[:, None], future], axis=1)
    pairs, hit = pairwise_collisions(paths, np.asarray(roi.length, float),
                                     np.asarray(roi.width, float), np.asarray(roi.psi_rel, float),
                                     thw_buffer)
    horizon = future.shape[1]
    ego = int(roi.ids[0])
    if not hit.any():
        return Warning(ego, False, horizon=horizon)
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), horizon)
    p = int(np.argmin(first))                       # earliest colliding pair (ties: first listed)
    k = int(first[p])
    a, b = pairs[p]
    where = 0.5 * (paths[a, k + 1, 0] + paths[b, k + 1, 0])
    if a == 0 or b == 0:                            # direct: where the other vehicle is
        other = b if a == 0 else a
        where = paths[other, k + 1, 0]
    location = "front" if where > paths[0, k + 1, 0] else "rear"
    return Warning(ego, True, location, horizon, k + 1, (int(roi.ids[a]), int(roi.ids[b])),
                   bool(a == 0 or b == 0))


def ttc_warning(roi: RoiState, threshold_s: float = 3.0, v_lat_threshold: float = 0.2) -> Warning:
    """TTC baseline: the ego against its leader and follower in the current and target lane.

    The target lane is the adjacent lane the ego moves towards (lateral velocity beyond
    ``v_lat_threshold``), else both adjacent lanes. Location: front if a leader triggers it.
    """
    ego = int(roi.ids[0])
    lane0 = int(roi.lane[0])
    if roi.v_d[0] < -v_lat_threshold:
        lanes = {lane0, lane0 + 1}                  # moving right: lane index grows
    elif roi.v_d[0] > v_lat_threshold:
        lanes = {lane0, lane0 - 1}
    else:
        lanes = {lane0 - 1, lane0, lane0 + 1}
    best = (np.inf, None, None)
    for lane in lanes:
        others = np.flatnonzero((roi.lane == lane) & (np.arange(len(roi.ids)) > 0))
        if not len(others):
            continue
        ds = roi.s[others] - roi.s[0]
        ahead, behind = others[ds > 0], others[ds <= 0]
        candidates = []
        if len(ahead):
            lead = ahead[np.argmin(roi.s[ahead])]
            candidates.append(("front", lead, roi.s[lead] - roi.s[0], roi.v_s[0], roi.v_s[lead]))
        if len(behind):
            fol = behind[np.argmax(roi.s[behind])]
            candidates.append(("rear", fol, roi.s[0] - roi.s[fol], roi.v_s[fol], roi.v_s[0]))
        for location, other, ds_centre, v_f, v_l in candidates:
            gap = ds_centre - 0.5 * (roi.length[other] + roi.length[0])
            t = float(ttc(gap, v_f, v_l))
            if t < best[0]:
                best = (t, location, other)
    t, location, other = best
    if t < threshold_s:
        return Warning(ego, True, location, pair=(ego, int(roi.ids[other])), direct=True, source="ttc")
    return Warning(ego, False, source="ttc")


@dataclass(frozen=True)
class WarningConfig:
    kind: str = "lcew"            # none | ttc | lcew
    thw_buffer_s: float = 0.6     # eq. 5 (Lyu et al. 2022)
    ttc_threshold_s: float = 3.0
    v_lat_threshold: float = 0.2

    def __post_init__(self) -> None:
        if self.kind not in ("none", "ttc", "lcew"):
            raise ConfigError("warning.kind", f"must be none, ttc or lcew, got {self.kind!r}")
        if self.thw_buffer_s < 0 or self.ttc_threshold_s <= 0:
            raise ConfigError("warning", "thw_buffer_s must be >= 0 and ttc_threshold_s > 0")


def decide(cfg: WarningConfig, roi: RoiState, future: np.ndarray | None) -> Warning:
    """The configured warner's decision for one ego."""
    if cfg.kind == "none":
        return Warning(int(roi.ids[0]), False, source="none")
    if cfg.kind == "ttc":
        return ttc_warning(roi, cfg.ttc_threshold_s, cfg.v_lat_threshold)
    if future is None:
        raise ConfigError("warning.kind", "the lcew warner needs predicted trajectories")
    return lcew_warning(roi, future, cfg.thw_buffer_s)
