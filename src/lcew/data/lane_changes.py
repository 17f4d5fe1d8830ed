"""Complete lane-change processes (paper §3.1, docs/decisions.md, "LC process").

A process runs from the first sign of intent, through the crossing of the lane boundary, to
stability in the new lane:

* crossing ``t_c``: the lane index changes and the new lane is then held >= ``persist_s``;
* start: the last frame before ``t_c`` with |lateral velocity| < ``v_lat_threshold``,
  looking back at most ``max_lookback_s``;
* end: the first frame after ``t_c`` with |lateral velocity| < threshold *and* the vehicle
  within ``centre_tol_m`` of its new lane's centre, looking ahead at most ``max_lookahead_s``.

A process whose start or end is not found in the window (or outside the track) is not
complete and is dropped by default (it is counted in the stage summary). With
``complete_only=false`` it is kept (``complete`` false, ``duration_s`` NaN) and spans what the
track has within the look-back / look-ahead — e.g. a crossing in a 4 s competition case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lcew.data.road import MAINLINE, RAMP
from lcew.errors import ConfigError
from lcew.frames import FPS


@dataclass(frozen=True, kw_only=True)
class LaneChangeConfig:
    persist_s: float
    v_lat_threshold: float  # m/s
    max_lookback_s: float
    max_lookahead_s: float
    centre_tol_m: float
    #: which vehicles' lane changes: "mainline" (discretionary, the paper's focus), "ramp"
    kinds: tuple[str, ...]
    #: only crossings with s in [lo, hi]; "auto" = the merge area found in the map
    #: (see RoadModel.merge_area); None = anywhere on the road
    crossing_s_range: tuple[float, float] | str | None
    #: centred moving average of the lateral velocity, frames (1 = none)
    v_lat_smoothing_frames: int
    complete_only: bool

    def __post_init__(self) -> None:
        for name in ("persist_s", "v_lat_threshold", "max_lookback_s", "max_lookahead_s", "centre_tol_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"lc.{name}", f"must be > 0, got {getattr(self, name)}")
        bad = set(self.kinds) - {MAINLINE, RAMP}
        if bad or not self.kinds:
            raise ConfigError(
                "lc.kinds", f"must be a non-empty subset of [mainline, ramp], got {list(self.kinds)}"
            )
        r = self.crossing_s_range
        if r is not None and r != "auto" and (isinstance(r, str) or len(r) != 2 or r[0] >= r[1]):
            raise ConfigError(
                "lc.crossing_s_range", f"must be null, 'auto' or [lo, hi] with lo < hi, got {r!r}"
            )
        if self.v_lat_smoothing_frames < 1:
            raise ConfigError("lc.v_lat_smoothing_frames", "must be >= 1")


def lane_crossings(track_key: np.ndarray, lane: np.ndarray, persist_frames: int) -> pd.DataFrame:
    """Lane changes in tracks sorted by (track, frame): positions where the lane changes and
    the new lane is held for ``persist_frames`` (shorter excursions are dithering, not changes).

    Frames with lane < 0 (off the indexed road) are skipped. Returns ``row`` (index of the first
    frame in the new lane), ``from_lane`` and ``to_lane``.
    """
    valid = np.flatnonzero(lane >= 0)
    key, ln = track_key[valid], lane[valid]
    # run-length encode (track, lane)
    new_run = np.ones(len(valid), dtype=bool)
    new_run[1:] = (key[1:] != key[:-1]) | (ln[1:] != ln[:-1])
    starts = np.flatnonzero(new_run)
    lengths = np.diff(np.append(starts, len(valid)))
    run_key, run_lane = key[starts], ln[starts]
    first = np.ones(len(starts), dtype=bool)
    first[1:] = run_key[1:] != run_key[:-1]
    kept = np.flatnonzero((lengths >= persist_frames) | first)
    k_key, k_lane, k_start = run_key[kept], run_lane[kept], starts[kept]
    change = np.flatnonzero((k_key[1:] == k_key[:-1]) & (k_lane[1:] != k_lane[:-1])) + 1
    return pd.DataFrame(
        {"row": valid[k_start[change]], "from_lane": k_lane[change - 1], "to_lane": k_lane[change]}
    )


def track_key(tracks: pd.DataFrame) -> np.ndarray:
    """One integer per (scene, track_id), in order of appearance (tracks sorted by vehicle)."""
    return tracks.groupby(["scene", "track_id"], sort=False).ngroup().to_numpy()


def _smooth(v: np.ndarray, key: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return v
    s = pd.Series(v).groupby(key).transform(lambda x: x.rolling(window, center=True, min_periods=1).mean())
    return s.to_numpy()


def extract_lane_changes(road_tracks: pd.DataFrame, cfg: LaneChangeConfig) -> pd.DataFrame:
    """LC processes from tracks in the road frame (sorted by scene, track_id, frame_id).

    Returns one row per process: ``event_id, scene, track_id, kind, start_frame,
    crossing_frame, end_frame, from_lane, to_lane, direction, s_crossing, duration_s,
    complete``.
    """
    t = road_tracks
    key = track_key(t)
    frame = t["frame_id"].to_numpy()
    lane = t["lane"].to_numpy()
    persist = max(1, round(cfg.persist_s * FPS))
    cross = lane_crossings(key, lane, persist)
    origin = t.groupby(["scene", "track_id"], sort=False)["road_kind"].transform("first").to_numpy()
    v_lat = np.abs(_smooth(t["v_d"].to_numpy(dtype=float), key, cfg.v_lat_smoothing_frames))
    off_centre = np.abs(t["d"].to_numpy(dtype=float) - t["d_lane_centre"].to_numpy(dtype=float))
    calm = v_lat < cfg.v_lat_threshold
    settled = calm & (off_centre < cfg.centre_tol_m)
    back, ahead = round(cfg.max_lookback_s * FPS), round(cfg.max_lookahead_s * FPS)
    # for each row, the first and last row of its stretch on the indexed road (the track, cut
    # where it leaves the road or the map): a process never spans frames off the road
    on_road = lane >= 0
    breaks = np.r_[0, np.flatnonzero((np.diff(key) != 0) | (np.diff(on_road.astype(np.int8)) != 0)) + 1]
    sizes = np.diff(np.r_[breaks, len(key)])
    track_first = np.repeat(breaks, sizes)
    track_last = np.repeat(np.r_[breaks[1:], len(key)] - 1, sizes)

    rows = []
    for r, fl, tl in cross[["row", "from_lane", "to_lane"]].itertuples(index=False):
        lo = max(track_first[r], r - back)
        before = np.flatnonzero(calm[lo:r])
        start = lo + before[-1] if len(before) else None
        hi = min(track_last[r], r + ahead)
        after = np.flatnonzero(settled[r : hi + 1])
        end = r + after[0] if len(after) else None
        rows.append((r, fl, tl, start, end))
    ev = pd.DataFrame(rows, columns=["row", "from_lane", "to_lane", "start_row", "end_row"])
    if ev.empty:
        return pd.DataFrame(
            columns=[
                "event_id",
                "scene",
                "track_id",
                "kind",
                "start_frame",
                "crossing_frame",
                "end_frame",
                "from_lane",
                "to_lane",
                "direction",
                "s_crossing",
                "duration_s",
                "complete",
            ]
        )
    complete = ev["start_row"].notna() & ev["end_row"].notna()
    r = ev["row"].to_numpy()
    # an incomplete process (its start or end outside the track, e.g. a 4 s case) spans what
    # the track has within the look-back / look-ahead: its samples need no whole process
    lo = np.maximum(track_first[r], r - back)
    hi = np.minimum(track_last[r], r + ahead)
    start_row = ev["start_row"].fillna(-1).astype(np.int64).to_numpy()
    end_row = ev["end_row"].fillna(-1).astype(np.int64).to_numpy()
    start_row = np.where(start_row >= 0, start_row, lo)
    end_row = np.where(end_row >= 0, end_row, hi)
    out = pd.DataFrame(
        {
            "scene": t["scene"].to_numpy()[r],
            "track_id": t["track_id"].to_numpy()[r],
            "kind": origin[r],
            "start_frame": frame[start_row],
            "crossing_frame": frame[r],
            "end_frame": frame[end_row],
            "from_lane": ev["from_lane"].to_numpy(),
            "to_lane": ev["to_lane"].to_numpy(),
            "s_crossing": t["s"].to_numpy()[r],
            "complete": complete.to_numpy(),
        }
    )
    out["direction"] = np.where(out["to_lane"] < out["from_lane"], "left", "right")
    out["duration_s"] = np.where(out["complete"], (out["end_frame"] - out["start_frame"]) / FPS, np.nan)
    keep = out["kind"].isin(cfg.kinds)
    if cfg.crossing_s_range == "auto":
        raise ConfigError("lc.crossing_s_range", "'auto' must be resolved from the map first")
    if cfg.crossing_s_range is not None:
        lo, hi = cfg.crossing_s_range
        keep &= out["s_crossing"].between(lo, hi)
    if cfg.complete_only:
        keep &= out["complete"]
    out = out[keep].reset_index(drop=True)
    out.insert(0, "event_id", np.arange(len(out), dtype=np.int64))
    return out
