"""Warning generation (paper §2.2): the LCEW warner on predicted trajectories, the TTC-based
baseline and a null warner, behind one interface.

All positions are in the road frame (s along the road, d lateral, left +). A ROI is given
with the ego first (index 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcew.data.roi import risk_class
from lcew.errors import ConfigError, DataError
from lcew.frames import FRAME_S
from lcew.risk.compiled import obb_pair_hits
from lcew.risk.obb import extend_forward, heading_from_path, obb_overlap, ttc

DT = FRAME_S  # s per frame


@dataclass(frozen=True)
class RoiState:
    """Current states of a ROI's vehicles, the ego first."""

    ids: np.ndarray  # (N,) track ids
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
class WarningDecision:
    ego: int
    warn: bool
    location: str | None = None  # "front" | "rear"
    horizon: int | None = None  # frames the prediction covered
    first_frame: int | None = None  # 1-based predicted frame of the conflict onset
    pair: tuple[int, int] | None = None  # the vehicles of the earliest onset (track ids)
    direct: bool | None = None  # the ego is one of them (recorded, not signalled)
    source: str = "lcew"
    ongoing: int = 0  # pairs already in conflict (reported, not warned)


@dataclass(frozen=True)
class PairConflicts:
    """Conflicts of every ROI pair (i < j) over observed-then-predicted frames (see
    :func:`pair_conflicts`)."""

    pairs: np.ndarray  # (P, 2) row indices
    lateral: np.ndarray  # (P,) the pair is in a lateral interaction (gets the eq. 5 buffer)
    hit: np.ndarray  # (P, n_past + 1 + F) conflict per frame, t0 at column n_past
    ongoing: np.ndarray  # (P,) in conflict at t0 or in the observed look-back
    onset: np.ndarray  # (P,) first predicted frame (1..F) of a new conflict, 0 if none


def lane_changers(d_path: np.ndarray, min_move_m: float) -> np.ndarray:
    """Vehicles that change lane within the horizon: ``d_path (N, F + 1)`` (t0 first) moves
    laterally by at least ``min_move_m`` from its t0 offset at some frame."""
    return (np.abs(d_path - d_path[:, :1]) >= min_move_m).any(axis=1)


def pair_conflicts(
    paths: np.ndarray,
    n_past: int,
    length: np.ndarray,
    width: np.ndarray,
    psi0: np.ndarray,
    speed0: np.ndarray,
    lane0: np.ndarray,
    cfg: "WarningConfig",
    skip_unreachable: bool = True,
) -> PairConflicts:
    """The one definition of a *conflict* and its *onset* (docs/method.md, "Conflicts and warnings").

    ``paths (N, n_past + 1 + F, 2)``: (s, d) at the observed frames t0 - n_past .. t0, then
    F future (predicted or true) frames. A pair conflicts at a frame when the boxes overlap,
    the rear vehicle's box lengthened forward by ``speed0 x thw_buffer_s`` (eq. 5, its current
    speed at t0) — but only for pairs in a lateral interaction (different lanes at t0, or
    either vehicle changing lane within the horizon, :func:`lane_changers`); other pairs
    conflict on physical overlap only (``buffer_scope="all"`` buffers every pair, the literal
    reading). An *onset* is a conflict at a future frame of a pair not in conflict at t0 nor
    at the observed frames before it. Only pairs that can meet (:func:`reachable_pairs`) go
    through the OBB test (``skip_unreachable=False``: every pair, the same verdicts).
    """
    scene = (paths, length, width, psi0, speed0, lane0)
    return pair_conflicts_many([scene], n_past, cfg, skip_unreachable)[0]


def pair_conflicts_many(
    scenes: list[tuple],
    n_past: int,
    cfg: "WarningConfig",
    skip_unreachable: bool = True,
    ids: list[np.ndarray] | None = None,
) -> list[PairConflicts]:
    """:func:`pair_conflicts` of several ROIs at once (``scenes``: its ``paths, length, width,
    psi0, speed0, lane0`` per ROI, all with the same frames): one array pass and one OBB kernel
    call over the pairs of every ROI (the online Warner's egos of a step), the same result as
    one call per ROI.

    ``ids`` (each ROI's vehicle ids): where every vehicle has the same path and state in every
    ROI it is in (constant-velocity predictions: a vehicle's future is its own; not the graph
    model's, whose futures depend on the ROI), a pair that several egos' ROIs share is tested
    once -- the egos of a queue share most of their pairs. The result is the same."""
    sizes = np.array([len(s[0]) for s in scenes], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    cat = lambda k, dtype=np.float64: np.concatenate([np.asarray(s[k], dtype=dtype) for s in scenes])  # noqa: E731
    paths = np.ascontiguousarray(np.concatenate([s[0] for s in scenes]), dtype=np.float64)
    length, width, psi0, speed0 = cat(1), cat(2), cat(3), cat(4)
    lane0 = cat(5, None)
    local = [np.triu_indices(int(n), 1) for n in sizes]
    i = np.concatenate([a + o for (a, _), o in zip(local, offsets)]).astype(np.int64)
    j = np.concatenate([b + o for (_, b), o in zip(local, offsets)]).astype(np.int64)
    shared = _shared_vehicles(ids, paths, length, width, psi0, speed0, lane0) if ids is not None else None
    if shared is None:
        lateral, hit, ongoing, onset = _conflicts(
            paths, length, width, psi0, speed0, lane0, i, j, n_past, cfg, skip_unreachable
        )
    else:  # each distinct pair once, on the distinct vehicles
        first, inverse = shared
        a, b = np.minimum(inverse[i], inverse[j]), np.maximum(inverse[i], inverse[j])
        keys, pair_of = np.unique(a * len(first) + b, return_inverse=True)
        ui, uj = keys // len(first), keys % len(first)
        arrays = (paths[first], length[first], width[first], psi0[first], speed0[first], lane0[first])
        out = _conflicts(*arrays, ui, uj, n_past, cfg, skip_unreachable)
        lateral, hit, ongoing, onset = (x[pair_of] for x in out)
    out, lo = [], 0
    for a, b in local:
        hi = lo + len(a)
        out.append(
            PairConflicts(np.stack([a, b], axis=1), lateral[lo:hi], hit[lo:hi], ongoing[lo:hi], onset[lo:hi])
        )
        lo = hi
    return out


def _shared_vehicles(ids, paths, *states) -> tuple[np.ndarray, np.ndarray] | None:
    """(first row of each distinct vehicle, each row's distinct vehicle) when every vehicle has
    the same path and states in every ROI it is in; None otherwise (or when none repeats)."""
    flat = np.concatenate([np.asarray(x, dtype=np.int64) for x in ids])
    uniq, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    if len(uniq) == len(flat):
        return None
    rep = first[inverse]
    dup = np.flatnonzero(rep != np.arange(len(flat)))  # the repeated rows, against their first
    # the predicted end points first: the graph model's differ between ROIs, so its egos (every
    # step of an LCEW cell) leave here without comparing whole paths
    if not np.array_equal(paths[dup, -1], paths[rep[dup], -1]):
        return None
    if not np.array_equal(paths[dup], paths[rep[dup]]) or not all(
        np.array_equal(x[dup], x[rep[dup]]) for x in states
    ):
        return None
    return first, inverse


def _conflicts(paths, length, width, psi0, speed0, lane0, i, j, n_past, cfg, skip_unreachable):
    """lateral, hit, ongoing, onset of the pairs ``(i[p], j[p])`` of vehicles with these paths
    and states (the body of :func:`pair_conflicts_many`)."""
    n, frames, _ = paths.shape
    psi = np.empty((n, frames))
    psi[:, 0] = psi0
    if frames > 1:
        psi[:, 1:] = heading_from_path(
            paths, psi0, min_step=cfg.heading_min_step_m, chord=cfg.heading_chord_frames
        )
    psi[:, n_past] = psi0  # t0: the measured heading
    moving = lane_changers(paths[:, n_past:, 1], cfg.lateral_move_m)
    lateral = (lane0[i] != lane0[j]) | moving[i] | moving[j]
    buffered = lateral if cfg.buffer_scope == "lateral" else np.ones(len(i), dtype=bool)
    thw = np.where(buffered, cfg.thw_buffer_s, 0.0)
    if skip_unreachable:
        near = reachable_pairs(paths, length, width, speed0, thw, i, j)
    else:
        near = np.ones(len(i), dtype=bool)
    hit = np.zeros((len(i), frames), dtype=bool)
    ongoing = np.zeros(len(i), dtype=bool)
    onset = np.zeros(len(i), dtype=np.int64)
    if near.any():
        tested = obb_pair_hits(
            paths,
            psi,
            np.repeat(speed0[:, None], frames, axis=1),
            length,
            width,
            thw[near],
            i[near],
            j[near],
        )
        hit[near] = tested
        # onsets of the tested pairs only: the others never conflict
        was = tested[:, : n_past + 1].any(axis=1)
        future = tested[:, n_past + 1 :]
        new = ~was & future.any(axis=1)
        ongoing[near] = was
        if future.shape[1]:
            onset[near] = np.where(new, future.argmax(axis=1) + 1, 0)
    return lateral, hit, ongoing, onset


def reachable_pairs(
    paths: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    speed0: np.ndarray,
    thw: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
) -> np.ndarray:
    """Pairs ``(i[p], j[p])`` that can conflict at some frame of ``paths (N, frames, 2)``: their
    paths' bounding boxes, each grown by the vehicle's bounding-circle radius (the broad phase's
    ``hypot(L/2 + v THW, W/2)`` at the largest buffer of any pair), overlap in s and in d. A pair outside it
    is farther apart than the broad phase's radii at every frame, so the OBB test could not hit:
    skipping it leaves every verdict unchanged. In a 250 m ROI most pairs are tens of metres
    apart over a 2 s horizon, and this test is O(P) instead of the kernel's O(P x frames)."""
    # each vehicle's radius at the largest buffer of any pair (>= its radius in every pair):
    # per vehicle, not per pair, so the test costs a few comparisons a pair
    buffer = float(thw.max()) if len(thw) else 0.0
    r = np.hypot(0.5 * length + np.maximum(speed0, 0.0) * buffer, 0.5 * width) + 5e-7
    lo, hi = paths.min(axis=1), paths.max(axis=1)  # (N, 2) over all frames
    s_lo, s_hi, d_lo, d_hi = lo[:, 0] - r, hi[:, 0] + r, lo[:, 1] - r, hi[:, 1] + r
    # the 5e-7 a radius (1e-6 a pair) lies above the kernel's 1e-9: rounding stays safe
    return (s_lo[i] <= s_hi[j]) & (s_lo[j] <= s_hi[i]) & (d_lo[i] <= d_hi[j]) & (d_lo[j] <= d_hi[i])


def pair_classes(s0: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Table 1 class of each pair relative to the ego (row 0) at t0: direct (with the ego),
    indirect_forward (both ahead of it), indirect_rear (otherwise)."""
    a, b = pairs[:, 0], pairs[:, 1]
    return risk_class((a == 0) | (b == 0), (s0[a] > s0[0]) & (s0[b] > s0[0]))


def pair_hits_numpy(centre, psi, speed, length, width, thw, i, j) -> np.ndarray:
    """The numpy oracle of :func:`lcew.risk.compiled.obb_pair_hits` (same arguments)."""
    # broad phase: a box (lengthened or not) lies within hypot(L/2 + v*THW, W/2) of its
    # centre, so pairs farther apart than the sum of these radii cannot overlap; only the
    # (pair, frame) entries left get the separating-axis test
    ext = np.maximum(speed, 0.0)
    near = (
        np.linalg.norm(centre[i] - centre[j], axis=-1)
        <= np.hypot(0.5 * length[i, None] + ext[i] * thw[:, None], 0.5 * width[i, None])
        + np.hypot(0.5 * length[j, None] + ext[j] * thw[:, None], 0.5 * width[j, None])
        + 1e-9
    )  # (P, F)
    hit = np.zeros(near.shape, dtype=bool)
    p, k = np.nonzero(near)
    if len(p):
        a, b = i[p], j[p]
        a_rear = centre[a, k, 0] <= centre[b, k, 0]
        rear, front = np.where(a_rear, a, b), np.where(a_rear, b, a)
        c_rear, l_rear = extend_forward(centre[rear, k], psi[rear, k], length[rear], speed[rear, k], thw[p])
        hit[p, k] = obb_overlap(
            c_rear,
            psi[rear, k],
            l_rear,
            width[rear],
            centre[front, k],
            psi[front, k],
            length[front],
            width[front],
        )
    return hit


def lcew_warning(
    roi: RoiState, future: np.ndarray, cfg: "WarningConfig", past: np.ndarray | None = None
) -> WarningDecision:
    """Warning of the ego (index 0) from ``future (N, F, 2)`` positions (s, d): the earliest
    conflict onset over all ROI pairs (:func:`pair_conflicts`). ``past (N, P, 2)``: the observed
    positions of the ``P`` frames before t0 (ongoing conflicts there are no onsets)."""
    return lcew_warnings([roi], [future], cfg, [past])[0]


def lcew_warnings(
    rois: list[RoiState], futures: list[np.ndarray], cfg: "WarningConfig", pasts: list | None = None
) -> list[WarningDecision]:
    """:func:`lcew_warning` of several egos (the online Warner's egos of a step): their pairs
    through one :func:`pair_conflicts_many` call; every past must have as many frames."""
    pasts = pasts or [None] * len(rois)
    scenes, all_paths = [], []
    for roi, future, past in zip(rois, futures, pasts):
        now = np.stack([roi.s, roi.d], axis=-1)[:, None]
        past = np.zeros((len(roi.s), 0, 2)) if past is None else past
        paths = np.concatenate([past, now, future], axis=1)
        all_paths.append(paths)
        scenes.append((paths, roi.length, roi.width, roi.psi_rel, roi.v_s, roi.lane))
    if not rois:
        return []
    n_past = all_paths[0].shape[1] - 1 - futures[0].shape[1]
    out = []
    ids = [roi.ids for roi in rois]
    for roi, paths, c in zip(rois, all_paths, pair_conflicts_many(scenes, n_past, cfg, ids=ids)):
        horizon = paths.shape[1] - 1 - n_past
        ego = int(roi.ids[0])
        ongoing = int(c.ongoing.sum())
        if not c.onset.any():
            out.append(WarningDecision(ego, False, horizon=horizon, ongoing=ongoing))
            continue
        first = np.where(c.onset > 0, c.onset, horizon + 1)
        p = int(np.argmin(first))  # earliest onset (ties: first listed pair)
        k = int(first[p])
        a, b = c.pairs[p]
        at = n_past + k  # the onset's column in paths
        where = 0.5 * (paths[a, at, 0] + paths[b, at, 0])
        if a == 0 or b == 0:  # direct: where the other vehicle is
            where = paths[b if a == 0 else a, at, 0]
        location = "front" if where > paths[0, at, 0] else "rear"
        out.append(
            WarningDecision(
                ego,
                True,
                location,
                horizon,
                k,
                (int(roi.ids[a]), int(roi.ids[b])),
                bool(a == 0 or b == 0),
                ongoing=ongoing,
            )
        )
    return out


def placebo_warning(roi: RoiState, cfg: "WarningConfig", frame: int) -> WarningDecision:
    """Warns at random, ``placebo_rate`` per ego-step, front with ``placebo_front_share``:
    seeded by (placebo_seed, ego, frame), so independent of who else is asked."""
    ego = int(roi.ids[0])
    u = np.random.default_rng([cfg.placebo_seed, ego, frame]).random(2)
    if u[0] >= cfg.placebo_rate:
        return WarningDecision(ego, False, source="placebo")
    return WarningDecision(ego, True, "front" if u[1] < cfg.placebo_front_share else "rear", source="placebo")


def ttc_warning(roi: RoiState, threshold_s: float, v_lat_threshold: float) -> WarningDecision:
    """TTC baseline: the ego against its leader and follower in the current and target lane
    (:func:`min_ttc`); it warns when the smallest TTC is below ``threshold_s``. Location: front
    if a leader triggers it."""
    t, location, other = min_ttc(roi, v_lat_threshold)
    ego = int(roi.ids[0])
    if t < threshold_s:
        return WarningDecision(
            ego, True, location, pair=(ego, int(roi.ids[other])), direct=True, source="ttc"
        )
    return WarningDecision(ego, False, source="ttc")


def min_ttc(roi: RoiState, v_lat_threshold: float) -> tuple[float, str | None, int | None]:
    """The smallest TTC of the ego (row 0) with its leader and follower in the current and the
    target lane — the adjacent lane it moves towards (lateral velocity beyond
    ``v_lat_threshold``), else both adjacent lanes — with the location (front: a leader) and
    the other vehicle's row; ``(inf, None, None)`` when nobody closes in."""
    lane0 = int(roi.lane[0])
    if roi.v_d[0] < -v_lat_threshold:
        lanes = {lane0, lane0 + 1}  # moving right: lane index grows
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
                best = (t, location, int(other))
    return best


WARNING_KINDS = ("none", "ttc", "lcew", "placebo", "cv")
#: the warners that apply the conflict rule to predicted trajectories: lcew (the trained
#: predictor) and cv (constant-velocity predictions: does the learned predictor add anything?)
PREDICTIVE_KINDS = ("lcew", "cv")


@dataclass(frozen=True, kw_only=True)
class WarningConfig:
    """One warning definition for ``evaluate``, ``warn`` and ``simulate`` (conf/warning/)."""

    kind: str  # none | ttc | lcew | placebo | cv
    horizon: int  # frames predicted and checked (2 s, paper §4)
    thw_buffer_s: float  # eq. 5 (Lyu et al. 2022)
    buffer_scope: str  # lateral: the buffer only for laterally interacting pairs; all
    lateral_move_m: float  # moving this far sideways within the horizon = changing lane
    ongoing_lookback_s: float  # a conflict in this observed look-back is ongoing, no onset
    #: a box's heading along a path: the chord from this many frames earlier, kept while the
    #: chord is shorter than heading_min_step_m (position noise would turn a slow box at random)
    heading_chord_frames: int
    heading_min_step_m: float
    ttc_threshold_s: float
    v_lat_threshold: float
    placebo_rate: float  # placebo: warnings per ego-step (LCEW's measured rate)
    placebo_front_share: float
    placebo_seed: int

    def __post_init__(self) -> None:
        if self.kind not in WARNING_KINDS:
            raise ConfigError("warning.kind", f"must be one of {', '.join(WARNING_KINDS)}, got {self.kind!r}")
        if self.buffer_scope not in ("lateral", "all"):
            raise ConfigError(
                "warning.buffer_scope", f"must be 'lateral' or 'all', got {self.buffer_scope!r}"
            )
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ConfigError("warning.horizon", f"must be an integer >= 1, got {self.horizon!r}")
        if self.thw_buffer_s < 0:
            raise ConfigError("warning.thw_buffer_s", f"must be >= 0, got {self.thw_buffer_s}")
        if self.ttc_threshold_s <= 0:
            raise ConfigError("warning.ttc_threshold_s", f"must be > 0, got {self.ttc_threshold_s}")
        if self.lateral_move_m <= 0:
            raise ConfigError("warning.lateral_move_m", f"must be > 0, got {self.lateral_move_m}")
        if not isinstance(self.heading_chord_frames, int) or self.heading_chord_frames < 1:
            raise ConfigError(
                "warning.heading_chord_frames", f"must be an integer >= 1, got {self.heading_chord_frames!r}"
            )
        if self.heading_min_step_m < 0:
            raise ConfigError("warning.heading_min_step_m", f"must be >= 0, got {self.heading_min_step_m}")
        if self.ongoing_lookback_s < 0:
            raise ConfigError("warning.ongoing_lookback_s", f"must be >= 0, got {self.ongoing_lookback_s}")
        for name in ("placebo_rate", "placebo_front_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"warning.{name}", f"must lie in [0, 1], got {getattr(self, name)}")

    @property
    def lookback_frames(self) -> int:
        return int(round(self.ongoing_lookback_s / DT))


def decide(
    cfg: WarningConfig,
    roi: RoiState,
    future: np.ndarray | None,
    past: np.ndarray | None = None,
    frame: int = 0,
) -> WarningDecision:
    """The configured warner's decision for one ego."""
    if cfg.kind == "none":
        return WarningDecision(int(roi.ids[0]), False, source="none")
    if cfg.kind == "ttc":
        return ttc_warning(roi, cfg.ttc_threshold_s, cfg.v_lat_threshold)
    if cfg.kind == "placebo":
        return placebo_warning(roi, cfg, frame)
    if future is None:
        raise ConfigError("warning.kind", f"the {cfg.kind} warner needs predicted trajectories")
    return lcew_warning(roi, future, cfg, past)  # lcew and cv: one conflict rule


def decide_many(cfg: WarningConfig, rois: list[RoiState], futures: list, pasts: list, frame: int = 0) -> list:
    """:func:`decide` for the egos of one step; the predictive warners batch their conflict test."""
    if cfg.kind in PREDICTIVE_KINDS:
        if any(f is None for f in futures):
            raise ConfigError("warning.kind", f"the {cfg.kind} warner needs predicted trajectories")
        return lcew_warnings(rois, futures, cfg, pasts)
    return [decide(cfg, roi, None, None, frame) for roi in rois]
