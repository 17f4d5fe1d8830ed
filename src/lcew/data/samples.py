"""Training samples: anchor frames inside LC processes, the ROI members at the anchor, and
the event-level split (docs/decisions.md, "Samples").

A sample is an anchor frame ``t0`` of an LC process (every ``stride`` frames): its agents are
the ROI members at ``t0`` (the ego first) that have every frame from ``t0 - obs_frames + 1`` to
``t0 + future_frames``. Splits are by LC event, never by window: ``test_share`` of the events is
test, ``val_share`` of the rest validation (paper §3.3), seeded; ``test_share = 1`` makes every
event test (a data set only for evaluating models trained elsewhere).

Plain driving (split ``plain``): segments of vehicles that keep one lane, with no lane-change
process of theirs anywhere near, sampled the same way — anchors every ``stride`` frames of a
segment as long as the median LC process — so that a warner's silence outside lane changes is
scored too. ``plain_per_test_event`` segments per test LC event, drawn at random (seeded); each
segment is a pseudo-event with a negative ``event_id`` (its own bootstrap cluster). They are
never trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lcew.errors import ConfigError, DataError


@dataclass(frozen=True, kw_only=True)
class SampleConfig:
    obs_frames: int  # T_obs (not given in the paper: 2 s, swept)
    future_frames: int  # the longest horizon of the grid
    stride: int
    test_share: float
    val_share: float
    seed: int
    #: plain-driving segments per test LC event (0: none)
    plain_per_test_event: float

    def __post_init__(self) -> None:
        for name in ("obs_frames", "future_frames", "stride"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"samples.{name}", f"must be >= 1, got {getattr(self, name)}")
        # test_share 1: every event is test (data only for evaluating trained models)
        if not 0.0 <= self.test_share <= 1.0:
            raise ConfigError("samples.test_share", f"must lie in [0, 1], got {self.test_share}")
        if not 0.0 <= self.val_share < 1.0:
            raise ConfigError("samples.val_share", f"must lie in [0, 1), got {self.val_share}")
        if not self.plain_per_test_event >= 0:
            raise ConfigError(
                "samples.plain_per_test_event", f"must be >= 0, got {self.plain_per_test_event}"
            )


#: the split of the plain-driving samples (scored by the offline warnings only)
PLAIN = "plain"


def split_events(event_ids: np.ndarray, cfg: SampleConfig) -> pd.Series:
    """``train`` / ``val`` / ``test`` per event, seeded."""
    ids = np.sort(np.asarray(event_ids))
    rng = np.random.default_rng(cfg.seed)
    order = rng.permutation(len(ids))
    n_test = int(round(cfg.test_share * len(ids)))
    n_val = int(round(cfg.val_share * (len(ids) - n_test)))
    split = np.empty(len(ids), dtype=object)
    split[order[:n_test]] = "test"
    split[order[n_test : n_test + n_val]] = "val"
    split[order[n_test + n_val :]] = "train"
    return pd.Series(split, index=ids, name="split")


def build_samples(
    road_tracks: pd.DataFrame, events: pd.DataFrame, roi: pd.DataFrame, cfg: SampleConfig
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Returns ``samples`` (sample_id, event_id, scene, ego_track_id, t0, split, n_agents) and
    ``agents`` (sample_id, agent, track_id, is_ego; agent 0 is the ego)."""
    if events.empty:
        raise DataError("no LC events to build samples from (check the lc.* config)")
    spans = road_tracks.groupby(["scene", "track_id"])["frame_id"].agg(["min", "max"]).reset_index()
    anchors = roi[roi["is_ego"]][["event_id", "frame_id"]]
    ev = events.set_index("event_id")
    offset = anchors["frame_id"] - ev.loc[anchors["event_id"], "start_frame"].to_numpy()
    anchors = anchors[(offset % cfg.stride) == 0]
    members = roi.merge(anchors, on=["event_id", "frame_id"])
    members = members.merge(ev[["scene"]], left_on="event_id", right_index=True).merge(
        spans, on=["scene", "track_id"]
    )
    need_lo = members["frame_id"] - cfg.obs_frames + 1
    need_hi = members["frame_id"] + cfg.future_frames
    members = members[(members["min"] <= need_lo) & (members["max"] >= need_hi)]
    # the ego must qualify, else the anchor is no sample
    has_ego = members.groupby(["event_id", "frame_id"])["is_ego"].transform("any")
    members = members[has_ego].sort_values(
        ["event_id", "frame_id", "is_ego", "ds"], ascending=[True, True, False, True], ignore_index=True
    )
    key = members.groupby(["event_id", "frame_id"], sort=False).ngroup().to_numpy()
    members["sample_id"] = key
    members["agent"] = members.groupby("sample_id").cumcount()
    split = split_events(events["event_id"].to_numpy(), cfg)
    samples = (
        members.groupby("sample_id")
        .agg(
            event_id=("event_id", "first"),
            scene=("scene", "first"),
            t0=("frame_id", "first"),
            n_agents=("track_id", "size"),
        )
        .reset_index()
    )
    samples["ego_track_id"] = (
        members[members["is_ego"]].set_index("sample_id").loc[samples["sample_id"], "track_id"].to_numpy()
    )
    samples["split"] = split.loc[samples["event_id"]].to_numpy()
    agents = members[["sample_id", "agent", "track_id", "is_ego"]]
    return samples[
        ["sample_id", "event_id", "scene", "ego_track_id", "t0", "split", "n_agents"]
    ], agents.reset_index(drop=True)


def plain_segments(
    road_tracks: pd.DataFrame,
    processes: pd.DataFrame,
    n_segments: int,
    segment_frames: int,
    cfg: SampleConfig,
    s_range: tuple[float, float] | None = None,
) -> pd.DataFrame:
    """``n_segments`` plain-driving segments drawn at random (seeded) as pseudo-events
    ``event_id (< 0), scene, track_id, start_frame, end_frame``.

    A frame ``t0`` of a vehicle is plain when its whole window ``t0 - obs_frames + 1 ..
    t0 + future_frames`` lies in the track, in one mainline lane, and in none of the vehicle's
    ``processes`` (every lane crossing's process, incomplete or of any kind); with ``s_range``,
    ``s`` at ``t0`` lies in it (the area the LC processes are taken from). Runs of plain frames
    are cut into segments of ``segment_frames``."""
    columns = ["event_id", "scene", "track_id", "start_frame", "end_frame"]
    if n_segments < 1:
        return pd.DataFrame(columns=columns)
    t = road_tracks[["scene", "track_id", "frame_id", "lane", "road_kind", "s"]]
    t = t.sort_values(["scene", "track_id", "frame_id"], ignore_index=True)
    key = t.groupby(["scene", "track_id"], sort=False).ngroup().to_numpy()
    frame, lane = t["frame_id"].to_numpy(), t["lane"].to_numpy()
    on_lane = (lane >= 0) & (t["road_kind"].to_numpy() == "mainline")
    # blocked: frames whose window overlaps a process of the vehicle (a difference array)
    blocked = np.zeros(len(t) + 1, dtype=np.int64)
    if len(processes):
        p = processes.merge(TrackIndex.build(t, ("s",)).starts, on=["scene", "track_id"])
        lo = np.clip(
            p["start_frame"].to_numpy() - cfg.future_frames - p["frame0"].to_numpy(), 0, p["n"].to_numpy()
        )
        hi = np.clip(
            p["end_frame"].to_numpy() + cfg.obs_frames - p["frame0"].to_numpy(), 0, p["n"].to_numpy()
        )
        np.add.at(blocked, p["row0"].to_numpy() + lo, 1)
        np.add.at(blocked, p["row0"].to_numpy() + hi, -1)
    blocked = np.cumsum(blocked)[:-1] > 0
    # runs of one vehicle in one mainline lane: a window fits when its run covers it
    new_run = np.ones(len(t), dtype=bool)
    new_run[1:] = (key[1:] != key[:-1]) | (lane[1:] != lane[:-1]) | (on_lane[1:] != on_lane[:-1])
    run = np.cumsum(new_run) - 1
    run_start = np.flatnonzero(new_run)
    run_end = np.append(run_start[1:], len(t)) - 1
    rows = np.arange(len(t))
    fits = (rows - run_start[run] >= cfg.obs_frames - 1) & (run_end[run] - rows >= cfg.future_frames)
    plain = on_lane & fits & ~blocked
    if s_range is not None:
        plain &= (t["s"].to_numpy() >= s_range[0]) & (t["s"].to_numpy() <= s_range[1])
    # runs of plain frames (consecutive rows of one vehicle), cut into segments
    idx = np.flatnonzero(plain)
    if not len(idx):
        return pd.DataFrame(columns=columns)
    brk = np.ones(len(idx), dtype=bool)
    brk[1:] = (np.diff(idx) != 1) | (key[idx[1:]] != key[idx[:-1]])
    run_id = np.cumsum(brk) - 1
    pos = np.arange(len(idx)) - np.flatnonzero(brk)[run_id]
    seg_start = brk | (pos % max(segment_frames, 1) == 0)
    starts = idx[seg_start]
    ends = idx[np.append(np.flatnonzero(seg_start)[1:], len(idx)) - 1]
    chosen = np.sort(
        np.random.default_rng([cfg.seed, 1]).permutation(len(starts))[: min(n_segments, len(starts))]
    )
    return pd.DataFrame(
        {
            "event_id": -(np.arange(len(chosen)) + 1),
            "scene": t["scene"].to_numpy()[starts[chosen]],
            "track_id": t["track_id"].to_numpy()[starts[chosen]],
            "start_frame": frame[starts[chosen]],
            "end_frame": frame[ends[chosen]],
        }
    )


@dataclass
class Windows:
    """Per-agent frame windows of many samples, flat over agents (rows) and padded in time.

    Row ``r`` is agent ``agents.agent[r]`` of sample ``agents.sample_id[r]``; samples occupy
    contiguous rows ``offsets[k]:offsets[k+1]`` in the order of ``sample_ids``. Frame column
    ``c`` is ``t0 - before + c``. ``values`` holds the requested track columns.
    """

    sample_ids: np.ndarray
    offsets: np.ndarray
    values: np.ndarray  # (R, L, C)
    valid: np.ndarray  # (R, L)
    columns: tuple[str, ...]
    before: int

    def sample(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.offsets[k], self.offsets[k + 1]
        return self.values[lo:hi], self.valid[lo:hi]


@dataclass
class TrackIndex:
    """Where each track's rows start in a tracks table, and the table's value columns as one
    float array: built once, reused by every :func:`sample_windows` call over the same table."""

    starts: pd.DataFrame  # scene, track_id, row0, frame0, n
    table: np.ndarray  # (rows, C) float64
    columns: tuple[str, ...]

    @classmethod
    def build(cls, tracks: pd.DataFrame, columns: tuple[str, ...] = ("s", "d")) -> "TrackIndex":
        order = tracks.groupby(["scene", "track_id"], sort=False)
        first_row = order.cumcount().to_numpy() == 0
        starts = pd.DataFrame(
            {
                "scene": tracks["scene"].to_numpy()[first_row],
                "track_id": tracks["track_id"].to_numpy()[first_row],
                "row0": np.flatnonzero(first_row),
                "frame0": tracks["frame_id"].to_numpy()[first_row],
            }
        )
        starts["n"] = np.diff(np.append(starts["row0"].to_numpy(), len(tracks)))
        return cls(starts, tracks[list(columns)].to_numpy(dtype=np.float64), tuple(columns))


def sample_windows(
    tracks: pd.DataFrame | None,
    samples: pd.DataFrame,
    agents: pd.DataFrame,
    before: int,
    after: int,
    columns: tuple[str, ...] = ("s", "d"),
    index: TrackIndex | None = None,
) -> Windows:
    """Gather ``columns`` of each sample agent over frames ``t0 - before .. t0 + after``.

    Vectorised: tracks are contiguous in frames (the reader rejects gaps), so the row of
    frame f of a track is its first row plus ``f - first_frame``. Pass ``index`` (built once
    from the same tracks) when calling many times.
    """
    index = index if index is not None else TrackIndex.build(tracks, columns)
    columns = index.columns
    starts = index.starts
    ag = (
        agents.sort_values(["sample_id", "agent"])
        .merge(samples[["sample_id", "scene", "t0"]], on="sample_id")
        .merge(starts, on=["scene", "track_id"], how="left")
    )
    if ag["row0"].isna().any():
        bad = ag[ag["row0"].isna()].iloc[0]
        raise DataError(
            f"sample {bad['sample_id']} names track {bad['track_id']} that is not in the tracks table",
            field="track_id",
        )
    offsets_frames = np.arange(-before, after + 1)
    rel = ag["t0"].to_numpy()[:, None] + offsets_frames[None, :] - ag["frame0"].to_numpy()[:, None]  # (R, L)
    valid = (rel >= 0) & (rel < ag["n"].to_numpy()[:, None])
    rows = ag["row0"].to_numpy().astype(np.int64)[:, None] + np.clip(rel, 0, None)
    rows = np.minimum(rows, len(index.table) - 1)
    values = np.where(valid[..., None], index.table[rows], np.nan)
    sample_ids, counts = np.unique(ag["sample_id"].to_numpy(), return_counts=True)
    return Windows(
        sample_ids=sample_ids,
        offsets=np.concatenate([[0], np.cumsum(counts)]),
        values=values,
        valid=valid,
        columns=tuple(columns),
        before=before,
    )
