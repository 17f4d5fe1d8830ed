"""The extraction as a library call: trackfiles + map -> road-frame tracks, LC processes,
ROI membership, Table 1, samples and split.

Output folder (written atomically), one Parquet file per table:

``tracks.parquet``        every input row in the road frame: scene, track_id, frame_id, x, y,
                          vx, vy, psi_rad, length, width (as read), s, d (m, reference line,
                          left +), psi_rel (rad, heading minus the reference line's), v_s, v_d
                          (m/s along / across the road), lane (0 = leftmost mainline lane,
                          -1 off the indexed road), lanelet (map id), road_kind (mainline/ramp/other),
                          d_lane_centre (m, d of the centre of the lanelet the vehicle is in)
``events.parquet``        one row per LC process: event_id, scene, track_id, kind, start_frame,
                          crossing_frame, end_frame, from_lane, to_lane, direction (left/right),
                          s_crossing, duration_s, complete, split
``roi.parquet``           event_id, frame_id, track_id, is_ego, ds (m, member s - ego s),
                          lane_rel (member lane - ego lane), area (ego/front/rear)
``samples.parquet``       sample_id, event_id, scene, ego_track_id, t0 (anchor frame), split,
                          n_agents; split ``plain``: plain-driving windows (event_id < 0, a
                          segment each; lcew.data.samples), scored by the offline warnings only
``sample_agents.parquet`` sample_id, agent (0 = ego), track_id, is_ego
``table1.csv``            risk_type, frequency, proportion (paper Table 1)
``meta.json``             the sample config the tables were built with (obs_frames, future_frames,
                          stride, ...), so that later stages read T_obs from the data they use
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.data.interaction import NUMERIC_COLUMNS, find_trackfiles, read_tracks
from lcew.data.lane_changes import LaneChangeConfig, extract_lane_changes
from lcew.data.lanelet2 import MAP_SUFFIXES, read_lanelet2
from lcew.data.road import MAINLINE, RAMP, road_for_tracks
from lcew.data.roi import RoiConfig, risk_pairs, risk_table, roi_counts, roi_membership
from lcew.data.samples import PLAIN, SampleConfig, build_samples, plain_segments
from lcew.errors import ConfigError, DataError, MissingUpstreamError
from lcew.frames import FPS

log = logging.getLogger(__name__)

RECORDED_SOURCE = "sumo_merge"  # the data set the record stage writes (conf/data/sumo_merge.yaml)
#: the extraction's tracks: the trackfile's keys and states, then the road frame
TRACK_OUT_COLUMNS = [
    "scene",
    "track_id",
    "frame_id",
    *NUMERIC_COLUMNS,
    "s",
    "d",
    "psi_rel",
    "v_s",
    "v_d",
    "lane",
    "lanelet",
    "road_kind",
    "d_lane_centre",
]


@dataclass(frozen=True, kw_only=True)
class DataSourceConfig:
    """Where the trackfiles and the map are (recorded SUMO data or real INTERACTION files)."""

    name: str
    path: str | None  # None: refused (required for real data)
    #: the lanelet2 map; None = the one .osm / .osm_xy file in ``path``
    map_file: str | None
    #: trackfile names to read (glob, relative to ``path``); None = every .csv / .parquet
    tracks_glob: str | None
    agent_types: tuple[str, ...]
    #: lanelet ids of the mainline's left border, in driving order; None = the left border
    #: of the carriageway most tracks drive along
    reference_lanelets: tuple[int, ...] | None
    #: (lat, lon) at which lanelet2's UtmProjector projects an .osm map (INTERACTION: 0, 0)
    map_origin: tuple[float, float]
    #: rows farther than this from every lanelet are off the map (excluded; most -> error)
    max_distance_m: float

    def __post_init__(self) -> None:
        if not self.path:
            raise ConfigError("data.path", "is required: data.path=DIR, the folder of the trackfiles")
        if len(self.map_origin) != 2:
            raise ConfigError("data.map_origin", f"must be [lat, lon], got {list(self.map_origin)}")
        if not self.max_distance_m > 0:
            raise ConfigError("data.max_distance_m", f"must be > 0, got {self.max_distance_m}")


@dataclass
class Extraction:
    tracks: pd.DataFrame
    events: pd.DataFrame
    roi: pd.DataFrame
    pairs: pd.DataFrame
    table1: pd.DataFrame
    samples: pd.DataFrame
    agents: pd.DataFrame
    candidates: pd.DataFrame = field(repr=False)  # all detected crossings, complete or not
    sample_config: SampleConfig = field(default_factory=SampleConfig)
    #: the road frame used: reference lanelets, merge area (s range), lanes, off-map share
    road_info: dict = field(default_factory=dict)


def resolve_inputs(src: DataSourceConfig) -> tuple[list[Path], Path]:
    folder = Path(src.path)
    if not folder.exists() and src.name == RECORDED_SOURCE:
        raise MissingUpstreamError(folder, "record")
    if src.tracks_glob:
        files = sorted(folder.glob(src.tracks_glob))
        if not files:
            raise DataError(f"no trackfiles match '{src.tracks_glob}'", file=str(folder))
    else:
        files = find_trackfiles(folder)
    if src.map_file:
        map_file = Path(src.map_file)
        if not map_file.exists():
            raise DataError("map file does not exist", file=str(map_file), field="data.map_file")
    else:
        maps = sorted(p for p in folder.iterdir() if p.suffix in MAP_SUFFIXES)
        if len(maps) != 1:
            raise DataError(
                f"expected one lanelet2 map ({', '.join(MAP_SUFFIXES)}) in the folder, "
                f"found {len(maps)}; set data.map_file",
                file=str(folder),
                field="data.map_file",
            )
        map_file = maps[0]
    return files, map_file


def extract(
    src: DataSourceConfig, lc: LaneChangeConfig, roi_cfg: RoiConfig, sample_cfg: SampleConfig
) -> Extraction:
    files, map_file = resolve_inputs(src)
    lanelet_map = read_lanelet2(map_file, origin=tuple(src.map_origin))
    raw = read_tracks(files, agent_types=src.agent_types)
    road, fit = road_for_tracks(
        lanelet_map,
        raw[["x", "y"]].to_numpy(),
        raw[["vx", "vy"]].to_numpy(),
        reference_lanelets=src.reference_lanelets,
        max_distance_m=src.max_distance_m,
    )
    log.info(
        "map %s: %d lanelets, reference line %.0f m (lanelets %s)",
        map_file,
        len(lanelet_map.lanelets),
        road.reference.length,
        road.reference_lanelets,
    )
    if lc.crossing_s_range == "auto":
        area = road.merge_area()
        log.info("merge area from the map: %s", area)
        lc = replace(lc, crossing_s_range=area)
    tracks = road.to_road_frame(raw)[TRACK_OUT_COLUMNS]
    offroad = int((tracks["lanelet"] < 0).sum())
    if offroad:
        log.warning(
            "%d of %d rows (%.1f%%) lie more than %g m from every lanelet: off the map, excluded "
            "from lanes, LC processes and ROIs",
            offroad,
            len(tracks),
            100 * offroad / len(tracks),
            src.max_distance_m,
        )
    log.info(
        "%d rows, %d vehicles in %d scene(s)",
        len(tracks),
        tracks.groupby(["scene", "track_id"]).ngroups,
        tracks["scene"].nunique(),
    )
    candidates = extract_lane_changes(tracks, replace(lc, complete_only=False))
    events = extract_lane_changes(tracks, lc)
    if events.empty:
        raise DataError(no_events_message(tracks, lc, len(files)))
    roi = roi_membership(tracks, events, roi_cfg)
    pairs = risk_pairs(tracks, roi, events, roi_cfg)
    table1 = risk_table(pairs, roi_cfg)
    samples, agents = build_samples(tracks, events, roi, sample_cfg)
    split = samples.groupby("event_id")["split"].first()
    events = events.assign(split=events["event_id"].map(split).fillna("none"))
    samples, agents = with_plain_driving(tracks, events, samples, agents, lc, roi_cfg, sample_cfg)
    area = road.merge_area()
    road_info = {
        "map_file": str(map_file),
        "reference_lanelets": [int(i) for i in road.reference_lanelets],
        "merge_area_s": None if area is None else [float(area[0]), float(area[1])],
        "lanes": int(max(road.lane_of.values()) + 1),
        "offroad_share": round(offroad / max(len(tracks), 1), 6),
    }
    return Extraction(tracks, events, roi, pairs, table1, samples, agents, candidates, sample_cfg, road_info)


def with_plain_driving(tracks, events, samples, agents, lc: LaneChangeConfig, roi_cfg: RoiConfig, sample_cfg):
    """The LC samples followed by plain-driving samples (split ``plain``, negative event ids;
    :func:`lcew.data.samples.plain_segments`): segments as long as the median LC process, away
    from every lane crossing's process (any kind, incomplete ones too)."""
    n = round(sample_cfg.plain_per_test_event * int((events["split"] == "test").sum()))
    every = extract_lane_changes(
        tracks, replace(lc, kinds=(MAINLINE, RAMP), crossing_s_range=None, complete_only=False)
    )
    s_range = lc.crossing_s_range if isinstance(lc.crossing_s_range, (tuple, list)) else None
    length = int(np.median(events["end_frame"] - events["start_frame"] + 1))
    plain = plain_segments(tracks, every, n, length, sample_cfg, s_range=s_range)
    if plain.empty:
        return samples, agents
    p_samples, p_agents = build_samples(tracks, plain, roi_membership(tracks, plain, roi_cfg), sample_cfg)
    offset = int(samples["sample_id"].max()) + 1 if len(samples) else 0
    p_samples = p_samples.assign(sample_id=p_samples["sample_id"] + offset, split=PLAIN)
    p_agents = p_agents.assign(sample_id=p_agents["sample_id"] + offset)
    log.info("%d plain-driving samples in %d segments of %d frames", len(p_samples), len(plain), length)
    return pd.concat([samples, p_samples], ignore_index=True), pd.concat(
        [agents, p_agents], ignore_index=True
    )


def no_events_message(tracks: pd.DataFrame, lc: LaneChangeConfig, n_files: int) -> str:
    """Why no LC process was found: the crossings that the kinds, the s range or completeness
    left out, or tracks too short to hold a lane change at all."""
    every = extract_lane_changes(
        tracks, replace(lc, kinds=(MAINLINE, RAMP), crossing_s_range=None, complete_only=False)
    )
    of_kind = every["kind"].isin(lc.kinds)
    in_range = pd.Series(True, index=every.index)
    where = ""
    if lc.crossing_s_range is not None:
        lo, hi = lc.crossing_s_range
        in_range = every["s_crossing"].between(lo, hi)
        where = f" crossing at s in [{lo:.0f}, {hi:.0f}] m (lc.crossing_s_range)"
    parts = [
        f"no LC processes of kinds {list(lc.kinds)}{where} found in {n_files} trackfile(s): "
        f"{len(every)} lane crossing(s) in all, {int((~of_kind).sum())} of other kinds (lc.kinds)"
    ]
    if lc.crossing_s_range is not None:
        parts.append(f"{int((of_kind & ~in_range).sum())} outside the s range")
    if lc.complete_only:
        parts.append(f"{int((of_kind & in_range & ~every['complete']).sum())} incomplete (lc.complete_only)")
    message = ", ".join(parts)
    span = tracks.groupby(["scene", "track_id"])["frame_id"].agg(lambda f: f.max() - f.min() + 1)
    persist = max(1, round(lc.persist_s * FPS))
    if len(span) and int(span.max()) <= persist:
        message += (
            f"; the tracks are too short for any: the longest spans {int(span.max())} frames, and a "
            f"crossing counts once the new lane is held {persist} frames (lc.persist_s) — a "
            "competition test file holds only the 10 observed frames of each case"
        )
    return message


def write_extraction(result: Extraction, out_dir: Path) -> None:
    result.tracks.to_parquet(out_dir / "tracks.parquet", index=False)
    result.events.to_parquet(out_dir / "events.parquet", index=False)
    result.roi.to_parquet(out_dir / "roi.parquet", index=False)
    result.samples.to_parquet(out_dir / "samples.parquet", index=False)
    result.agents.to_parquet(out_dir / "sample_agents.parquet", index=False)
    result.table1.to_csv(out_dir / "table1.csv", index=False)
    (out_dir / "meta.json").write_text(json.dumps(asdict(result.sample_config), indent=2) + "\n")
    (out_dir / "road.json").write_text(json.dumps(result.road_info, indent=2) + "\n")


def read_extraction_meta(folder: Path) -> SampleConfig:
    path = Path(folder) / "meta.json"
    if not path.exists():
        raise DataError("extraction has no meta.json (rerun the extract stage)", file=str(path))
    # an extraction from before plain-driving samples has none (and no such key)
    return SampleConfig(**{"plain_per_test_event": 0.0, **json.loads(path.read_text())})


def _roi_reach(result: Extraction) -> dict:
    """The ROI's two areas per LC frame, and the ego speed that sets the forward one's reach
    (THW x speed): Table 1's forward / rear split follows from them, so a recording in a slower
    queue than the paper's site has fewer forward pairs whatever its lane changes."""
    roi = result.roi
    per_frame = roi_counts(roi)
    ego = roi.loc[roi["is_ego"], ["event_id", "frame_id", "track_id"]].merge(
        result.events[["event_id", "scene"]], on="event_id"
    )
    keys = ["scene", "track_id", "frame_id"]
    speed = ego.merge(result.tracks[[*keys, "v_s"]], on=keys)
    return {
        "roi_front_mean": float(per_frame["front"].mean()) if len(per_frame) else 0.0,
        "roi_rear_mean": float(per_frame["rear"].mean()) if len(per_frame) else 0.0,
        "lc_ego_speed_median_mps": float(speed["v_s"].median()) if len(speed) else None,
    }


def summarize(result: Extraction) -> dict:
    ev, cand = result.events, result.candidates
    dur = ev["duration_s"]
    roi_size = roi_counts(result.roi)["size"]
    out = {
        "lane_crossings": int(len(cand)),
        "lane_crossings_complete": int(cand["complete"].sum()),
        "lc_events": int(len(ev)),
        "lc_events_left": int((ev["direction"] == "left").sum()),
        "lc_events_right": int((ev["direction"] == "right").sum()),
        "lc_duration_s_mean": float(dur.mean()),
        "lc_duration_s_p10": float(dur.quantile(0.1)),
        "lc_duration_s_median": float(dur.median()),
        "lc_duration_s_p90": float(dur.quantile(0.9)),
        "roi_size_mean": float(roi_size.mean()),
        "roi_size_max": int(roi_size.max()),
        **_roi_reach(result),
        "samples": int(len(result.samples)),
        "agents_per_sample_mean": float(result.samples["n_agents"].mean()),
    }
    for split in ("train", "val", "test", PLAIN):
        s = result.samples[result.samples["split"] == split]
        out[f"samples_{split}"] = int(len(s))
        out[f"events_{split}"] = int(s["event_id"].nunique())
    for row in result.table1.itertuples():
        out[f"table1_{row.risk_type}_frequency"] = int(row.frequency)
        # no hazardous pair at all: the share is undefined (null), not 0
        out[f"table1_{row.risk_type}_proportion"] = None if pd.isna(row.proportion) else float(row.proportion)
    return out


def event_figure(result: Extraction, event_ids: list[int]):
    """Per event: trajectories in the road frame, start / crossing / end of the ego marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(event_ids)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.6 * n), squeeze=False)
    tr = result.tracks
    for ax, eid in zip(axes[:, 0], event_ids):
        e = result.events.set_index("event_id").loc[eid]
        frames = (tr["scene"] == e["scene"]) & tr["frame_id"].between(e["start_frame"], e["end_frame"])
        members = result.roi[
            (result.roi["event_id"] == eid) & (result.roi["frame_id"] == e["crossing_frame"])
        ]
        for tid in members["track_id"]:
            path = tr[frames & (tr["track_id"] == tid)]
            ego = tid == e["track_id"]
            ax.plot(
                path["s"],
                path["d"],
                lw=2.5 if ego else 1,
                color="k" if ego else None,
                alpha=1 if ego else 0.7,
                label="ego" if ego else None,
            )
        path = tr[frames & (tr["track_id"] == e["track_id"])].set_index("frame_id")
        for f, mk, lab in (
            (e["start_frame"], "o", "start"),
            (e["crossing_frame"], "X", "crossing"),
            (e["end_frame"], "s", "end"),
        ):
            ax.plot(path.loc[f, "s"], path.loc[f, "d"], mk, ms=9, color="crimson", label=lab)
        ax.set_title(
            f"event {eid}: track {e['track_id']}, lane {e['from_lane']} -> {e['to_lane']}, "
            f"{e['duration_s']:.1f} s, ROI of {len(members)} at the crossing",
            fontsize=9,
        )
        ax.set_ylabel("d [m]")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("s along the mainline [m]")
    fig.tight_layout()
    return fig


def choose_events(events: pd.DataFrame, n: int, seed: int) -> list[int]:
    rng = np.random.default_rng(seed)
    ids = events["event_id"].to_numpy()
    return sorted(rng.choice(ids, size=min(n, len(ids)), replace=False).tolist())
