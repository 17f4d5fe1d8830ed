"""The LC region of interest (paper §3.2, Fig. 7) and the empirical risk table (Table 1).

ROI of an ego at a frame: the vehicles in the ego's lane and ``adjacent_lanes`` lanes on each
side that are (forward area) ahead with a bumper-to-bumper gap <= ``front_thw_s`` x ego speed,
or (rear area) behind within ``rear_range_m`` (sensor range). Recomputed every frame, so its
size varies.

Table 1 pairs: within each ROI lane, consecutive vehicles ordered by ``s`` form
follower-leader pairs; the ego is placed in every ROI lane (its projection) so that its
leader and follower in the current and adjacent lanes pair with it. A pair with TTC below
``ttc_threshold_s`` is a hazardous event, classed *direct* (the pair includes the ego),
*indirect_forward* (both ahead of the ego) or *indirect_rear* (both behind). Pairs that
overlap longitudinally (a car alongside the ego's projection) have no TTC (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lcew.errors import ConfigError, DataError

RISK_CLASSES = ("direct", "indirect_forward", "indirect_rear")


def risk_class(direct: np.ndarray, both_ahead: np.ndarray) -> np.ndarray:
    """Table 1 class of pairs: direct (the ego is in the pair), indirect_forward (both ahead of
    the ego), indirect_rear (otherwise). One rule for Table 1 and the warning strata."""
    return np.where(direct, "direct", np.where(both_ahead, "indirect_forward", "indirect_rear"))


@dataclass(frozen=True, kw_only=True)
class RoiConfig:
    front_thw_s: float
    rear_range_m: float
    adjacent_lanes: int
    ttc_threshold_s: float
    #: events per chunk in the vectorised join (bounds memory)
    chunk_events: int

    def __post_init__(self) -> None:
        for name in ("front_thw_s", "rear_range_m", "ttc_threshold_s"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"roi.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.adjacent_lanes < 0:
            raise ConfigError("roi.adjacent_lanes", "must be >= 0")
        if self.chunk_events < 1:
            raise ConfigError("roi.chunk_events", "must be >= 1")


_STATE = ["s", "d", "v_s", "length", "lane"]


def in_roi(
    ds: np.ndarray,
    lane_rel: np.ndarray,
    length: np.ndarray,
    length_ego: np.ndarray,
    v_ego: np.ndarray,
    cfg: RoiConfig,
) -> np.ndarray:
    """The ROI rule on arrays (ego excluded by the caller): ``ds`` = s - s_ego, ``lane_rel`` =
    lane - lane_ego; ahead while the bumper gap <= THW x ego speed, behind within the range."""
    gap_front = ds - 0.5 * (length + length_ego)
    front_reach = cfg.front_thw_s * np.maximum(v_ego, 0.0)
    return (
        (np.abs(lane_rel) <= cfg.adjacent_lanes)
        & (ds >= -cfg.rear_range_m)
        & ((ds <= 0) | (gap_front <= front_reach))
    )


def roi_membership(road_tracks: pd.DataFrame, events: pd.DataFrame, cfg: RoiConfig) -> pd.DataFrame:
    """ROI members of every frame of every LC process (the ego included, ``is_ego``).

    Returns ``event_id, frame_id, track_id, is_ego, ds, lane_rel, area`` with ``ds`` the
    member's s minus the ego's, ``lane_rel`` its lane minus the ego's, ``area`` front/rear/ego.
    """
    cols = ["scene", "track_id", "frame_id", *_STATE]
    t = road_tracks[cols]
    t = t[t["lane"] >= 0]
    out = []
    for lo in range(0, len(events), cfg.chunk_events):
        chunk = events.iloc[lo : lo + cfg.chunk_events]
        ego = _ego_frames(t, chunk)
        pairs = ego.merge(t, on=["scene", "frame_id"], suffixes=("_ego", ""))
        ds = pairs["s"].to_numpy() - pairs["s_ego"].to_numpy()
        lane_rel = pairs["lane"].to_numpy() - pairs["lane_ego"].to_numpy()
        is_ego = pairs["track_id"].to_numpy() == pairs["track_id_ego"].to_numpy()
        inside = is_ego | in_roi(
            ds,
            lane_rel,
            pairs["length"].to_numpy(),
            pairs["length_ego"].to_numpy(),
            pairs["v_s_ego"].to_numpy(),
            cfg,
        )
        sel = pairs[inside]
        ds_sel = ds[inside]
        area = np.where(is_ego[inside], "ego", np.where(ds_sel > 0, "front", "rear"))
        out.append(
            pd.DataFrame(
                {
                    "event_id": sel["event_id"].to_numpy(),
                    "frame_id": sel["frame_id"].to_numpy(),
                    "track_id": sel["track_id"].to_numpy(),
                    "is_ego": is_ego[inside],
                    "ds": ds_sel,
                    "lane_rel": lane_rel[inside],
                    "area": area,
                }
            )
        )
    if not out:
        return pd.DataFrame(columns=["event_id", "frame_id", "track_id", "is_ego", "ds", "lane_rel", "area"])
    roi = pd.concat(out, ignore_index=True).sort_values(["event_id", "frame_id", "ds"], ignore_index=True)
    return roi


def _ego_frames(t: pd.DataFrame, events: pd.DataFrame) -> pd.DataFrame:
    """Ego state at every frame of each event's process."""
    span = events[["event_id", "scene", "track_id", "start_frame", "end_frame"]]
    n = (span["end_frame"] - span["start_frame"] + 1).to_numpy()
    if (n <= 0).any():
        bad = span.iloc[int(np.flatnonzero(n <= 0)[0])]
        raise DataError(
            f"event {bad['event_id']} has no frames (start {bad['start_frame']}, end {bad['end_frame']})",
            field="start_frame",
        )
    rep = span.loc[span.index.repeat(n)].reset_index(drop=True)
    rep["frame_id"] = rep["start_frame"].to_numpy() + np.concatenate([np.arange(k) for k in n])
    ego = rep[["event_id", "scene", "track_id", "frame_id"]].merge(
        t, on=["scene", "track_id", "frame_id"], how="left"
    )
    if ego["s"].isna().any():
        bad = ego[ego["s"].isna()].iloc[0]
        raise DataError(
            f"ego of event {bad['event_id']} has no state at frame {bad['frame_id']} (off the indexed road)",
            field="frame_id",
        )
    return ego.rename(columns={"track_id": "track_id_ego", **{c: f"{c}_ego" for c in _STATE}})


def risk_pairs(
    road_tracks: pd.DataFrame, roi: pd.DataFrame, events: pd.DataFrame, cfg: RoiConfig
) -> pd.DataFrame:
    """Follower-leader pairs in the ROIs with their TTC and risk class (see module doc)."""
    state = road_tracks[["scene", "track_id", "frame_id", "v_s", "length"]]
    m = roi.merge(events[["event_id", "scene"]], on="event_id").merge(
        state, on=["scene", "track_id", "frame_id"]
    )
    ego = m[m["is_ego"]]
    others = m[~m["is_ego"]]
    # the ego joins every ROI lane (lane_rel = -k..k) so its leader/follower there pair with it
    lanes = range(-cfg.adjacent_lanes, cfg.adjacent_lanes + 1)
    ego_all = pd.concat([ego.assign(lane_rel=k) for k in lanes], ignore_index=True)
    rows = pd.concat([others, ego_all], ignore_index=True).sort_values(
        ["event_id", "frame_id", "lane_rel", "ds"], ignore_index=True
    )
    grp = rows[["event_id", "frame_id", "lane_rel"]].to_numpy()
    same = (grp[1:] == grp[:-1]).all(axis=1)
    f, lead = np.flatnonzero(same), np.flatnonzero(same) + 1  # follower behind leader
    gap = (
        rows["ds"].to_numpy()[lead]
        - rows["ds"].to_numpy()[f]
        - 0.5 * (rows["length"].to_numpy()[lead] + rows["length"].to_numpy()[f])
    )
    closing = rows["v_s"].to_numpy()[f] - rows["v_s"].to_numpy()[lead]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0, gap / closing, np.inf)
        # longitudinally overlapping (side by side: the ego's projection into an adjacent lane)
        # is no follower-leader configuration and has no TTC
        ttc = np.where(gap <= 0, np.nan, ttc)
    ego_f, ego_l = rows["is_ego"].to_numpy()[f], rows["is_ego"].to_numpy()[lead]
    ds_f, ds_l = rows["ds"].to_numpy()[f], rows["ds"].to_numpy()[lead]
    cls = risk_class(ego_f | ego_l, (ds_f > 0) & (ds_l > 0))
    return pd.DataFrame(
        {
            "event_id": rows["event_id"].to_numpy()[f],
            "frame_id": rows["frame_id"].to_numpy()[f],
            "lane_rel": rows["lane_rel"].to_numpy()[f],
            "follower": rows["track_id"].to_numpy()[f],
            "leader": rows["track_id"].to_numpy()[lead],
            "gap_m": gap,
            "ttc_s": ttc,
            "risk_class": cls,
        }
    )


def roi_counts(roi: pd.DataFrame) -> pd.DataFrame:
    """Per LC frame (index event_id, frame_id): the ROI's ``size`` (the ego counted) and its
    members in the ``front`` and ``rear`` areas, from :func:`roi_membership`'s rows."""
    area = roi["area"].to_numpy()
    return (
        pd.DataFrame({"size": 1, "front": area == "front", "rear": area == "rear"})
        .groupby([roi["event_id"].to_numpy(), roi["frame_id"].to_numpy()])
        .sum()
    )


def risk_table(pairs: pd.DataFrame, cfg: RoiConfig) -> pd.DataFrame:
    """Table 1: frequency and share of hazardous events (TTC < threshold) per risk class; with
    no hazardous event at all the shares are undefined (NaN, shown as n/a), not 0."""
    hazardous = pairs[pairs["ttc_s"] < cfg.ttc_threshold_s]
    freq = hazardous["risk_class"].value_counts().reindex(list(RISK_CLASSES), fill_value=0)
    total = int(freq.sum())
    return pd.DataFrame(
        {
            "risk_type": list(RISK_CLASSES),
            "frequency": freq.to_numpy(),
            "proportion": freq.to_numpy() / total if total else np.full(len(freq), np.nan),
        }
    )
