"""Record a naturalistic SUMO run (no warnings) in the INTERACTION trackfile schema.

Output directory (written atomically)::

    vehicle_tracks_000.parquet   one row per (track, frame); schema TRACK_SCHEMA below
    map.osm                      lanelet2 map of the analysis segment (local_x/local_y tags)

(the SUMO network and routes are rebuilt from the config by ``lcew.simulation.scenario``)

``TRACK_SCHEMA`` is the INTERACTION recorded-trackfile schema: ``track_id`` (int, distinct
per vehicle), ``frame_id`` (int, 10 Hz, from 1), ``timestamp_ms`` (= 100 x frame_id),
``agent_type`` ("car"), ``x``, ``y`` (centre, metres, map frame), ``vx``, ``vy`` (m/s),
``psi_rad`` (heading, CCW from +x), ``length``, ``width`` (metres). Parquet instead of CSV
because 45 min at 10 Hz is ~10^6 rows; the reader in ``lcew.data`` takes both.
Only vehicles whose centre lies in the analysis segment (0 <= x <= segment_length) are written,
and only after the warm-up. Positions carry seeded Gaussian noise (drone-like, config).
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.data.interaction import TRACK_COLUMNS  # the INTERACTION trackfile columns
from lcew.data.lane_changes import lane_crossings
from lcew.errors import ConfigError
from lcew.frames import FRAME_MS
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.map_export import export_lanelet2_map
from lcew.simulation.runner import SumoRun, departed_by
from lcew.simulation.scenario import FLOW_RAMP, SEGMENT_EDGES, build_scenario
from lcew.simulation.traffic import lane_from_median, merge_area_traffic

log = logging.getLogger(__name__)

TRACKS_FILE = "vehicle_tracks_000.parquet"
MAP_FILE = "map.osm"


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    duration_min: float
    position_noise_std: float  # metres, Gaussian on x and y
    #: a new lane must be held this long to count as a lane change (docs/decisions.md, "LC process": 1 s)
    lane_change_persist_s: float
    #: a vehicle that reaches the segment this long after its scheduled departure, or not at
    #: all, was held back at the entry (``demand_held_back``); None: not counted
    held_back_s: float | None = None

    def __post_init__(self) -> None:
        if not self.duration_min or self.duration_min <= 0:
            raise ConfigError("record.duration_min", f"must be > 0, got {self.duration_min!r}")
        if self.position_noise_std < 0:
            raise ConfigError("record.position_noise_std", "must be >= 0")
        if self.lane_change_persist_s < 0:
            raise ConfigError("record.lane_change_persist_s", "must be >= 0")
        if self.held_back_s is not None and not self.held_back_s > 0:
            raise ConfigError("record.held_back_s", f"must be > 0 or null, got {self.held_back_s!r}")


def run_recording(
    scenario: ScenarioConfig,
    sim: SimConfig,
    rec: RecordConfig,
    out_dir: Path,
    *,
    progress: bool = True,
    on_minute=None,
) -> tuple[pd.DataFrame, dict]:
    """Run SUMO and write trackfile + map into ``out_dir`` (an empty, temporary directory).

    Returns the noiseless tracks (with ``lane`` and ``origin`` columns for summaries)
    and the SUMO counters: safety events, and the vehicles the schedule departed by the end
    (``demand_due``) of which SUMO had not inserted ``demand_unserved`` (a full entry). With
    ``rec.held_back_s``: of the vehicles due that long before the end (``demand_held_back_due``),
    those that reached the segment later than that after their departure, or not at all
    (``demand_held_back``): a queue on the lead-in or the ramp before the segment holds a
    surplus that SUMO did insert, and no recording of the segment shows it either.
    ``on_minute(minute, chunks)``, if given, is called after each recorded minute with the
    noiseless rows so far (it may raise to stop the run: calibration prunes trials this way).
    """
    if abs(sim.step_length * 1000 - FRAME_MS) > 1e-9:
        raise ConfigError(
            "sim.step_length", f"recording needs 0.1 s steps (10 Hz frames), got {sim.step_length}"
        )
    warmup_steps = round(sim.warmup_min * 60 / sim.step_length)
    record_steps = round(rec.duration_min * 60 / sim.step_length)
    end_s = (warmup_steps + record_steps) * sim.step_length
    # SUMO's own files (network, routes, log) carry temporary paths and dates: they are built
    # beside the output, not in it, so the same seed gives byte-identical outputs
    with tempfile.TemporaryDirectory(prefix="lcew-sumo-") as work:
        return _record_in(
            scenario, sim, rec, out_dir, Path(work), warmup_steps, record_steps, end_s, progress, on_minute
        )


def _record_in(
    scenario, sim, rec, out_dir, work, warmup_steps, record_steps, end_s, progress, on_minute=None
):
    """The recording proper, with SUMO's files in ``work``."""
    files = build_scenario(scenario, work, end_s=end_s, seed=sim.seed)
    n_lanes = export_lanelet2_map(files.net, out_dir / MAP_FILE, SEGMENT_EDGES)
    log.info("map: %d lanelets", n_lanes)

    chunks = []
    ids: dict[str, int] = {}  # SUMO id -> the track id of its current stay on the segment
    last_frame: dict[str, int] = {}
    next_track = 1
    from tqdm import tqdm

    reached: dict[str, float] = {}  # SUMO id -> when it first reached the segment (x >= 0)

    def note_reached(st) -> None:
        if rec.held_back_s is None:  # not counted: no per-step bookkeeping (the record stage)
            return
        for i in np.flatnonzero(st.x >= 0.0):
            reached.setdefault(st.ids[i], st.time)

    with SumoRun(files, scenario, sim) as run:
        for _ in tqdm(range(warmup_steps), desc="warm-up", disable=not progress, mininterval=2):
            note_reached(run.step())
        every = round(300 / sim.step_length)  # without a bar: a line per 5 simulated min
        per_minute = round(60 / sim.step_length)
        for frame in tqdm(range(1, record_steps + 1), desc="recording", disable=not progress, mininterval=2):
            st = run.step()
            note_reached(st)
            if not progress and frame % every == 0:
                log.info(
                    "recording: %.0f of %.0f min, %d vehicles so far",
                    frame * sim.step_length / 60,
                    record_steps * sim.step_length / 60,
                    len(ids),
                )
            if on_minute is not None and frame % per_minute == 0 and chunks:
                on_minute(frame // per_minute, chunks)
            inside = np.flatnonzero((st.x >= 0.0) & (st.x <= scenario.segment_length))
            if not len(inside):
                continue
            vids = [st.ids[i] for i in inside]
            for v in vids:
                # a vehicle SUMO teleported (stuck for time_to_teleport) and put back later is
                # a new track: a trackfile's track has no frame gaps
                if v not in ids or last_frame[v] != frame - 1:
                    ids[v] = next_track
                    next_track += 1
                last_frame[v] = frame
            chunks.append(
                pd.DataFrame(
                    {
                        "track_id": np.array([ids[v] for v in vids], dtype=np.int64),
                        "frame_id": np.full(len(inside), frame, dtype=np.int64),
                        "x": st.x[inside],
                        "y": st.y[inside],
                        "speed": st.speed[inside],
                        "psi_rad": st.psi[inside],
                        "accel": st.accel[inside],
                        "length": st.length[inside],
                        "width": st.width[inside],
                        "origin": ["ramp" if v.startswith(FLOW_RAMP + ".") else "mainline" for v in vids],
                    }
                )
            )
        counters = run.counters.as_dict()
        counters["demand_due"], counters["demand_unserved"] = run.unserved_demand()
        if rec.held_back_s is not None:
            counters["demand_held_back_due"], counters["demand_held_back"] = held_back(
                run.files.schedule, reached, run.time, rec.held_back_s
            )
    tracks = pd.concat(chunks, ignore_index=True).sort_values(["track_id", "frame_id"], ignore_index=True)
    tracks["lane"] = lane_from_median(tracks["y"].to_numpy(), scenario.lane_width, scenario.merge_lanes)
    write_trackfile(tracks, out_dir / TRACKS_FILE, noise_std=rec.position_noise_std, seed=sim.seed)
    return tracks, counters


def held_back(
    schedule: pd.DataFrame | None, reached: dict[str, float], now: float, delay_s: float
) -> tuple[int, int]:
    """(vehicles the schedule departed at least ``delay_s`` before ``now``, those of them that
    reached the segment more than ``delay_s`` after their departure or not yet): the demand
    held back at the entry, in SUMO's insertion queue or in a queue before the segment."""
    if schedule is None:
        return 0, 0
    due = departed_by(schedule, now - delay_s)
    at = due["vehicle"].map(reached).to_numpy(dtype=float)  # NaN: not reached
    late = ~(at - due["depart_s"].to_numpy(dtype=float) <= delay_s + 1e-9)
    return len(due), int(late.sum())


def write_trackfile(tracks: pd.DataFrame, path: Path, *, noise_std: float, seed: int) -> None:
    """Write ``tracks`` in the INTERACTION schema, with seeded Gaussian position noise."""
    rng = np.random.default_rng([seed, 0xD20E])  # noise stream independent of SUMO's seed use
    n = len(tracks)
    out = pd.DataFrame(
        {
            "track_id": tracks["track_id"].to_numpy(),
            "frame_id": tracks["frame_id"].to_numpy(),
            "timestamp_ms": tracks["frame_id"].to_numpy() * FRAME_MS,
            "agent_type": "car",
            "x": tracks["x"].to_numpy() + rng.normal(0.0, noise_std, n) if noise_std else tracks["x"],
            "y": tracks["y"].to_numpy() + rng.normal(0.0, noise_std, n) if noise_std else tracks["y"],
            "vx": tracks["speed"].to_numpy() * np.cos(tracks["psi_rad"].to_numpy()),
            "vy": tracks["speed"].to_numpy() * np.sin(tracks["psi_rad"].to_numpy()),
            "psi_rad": tracks["psi_rad"].to_numpy(),
            "length": tracks["length"].to_numpy(),
            "width": tracks["width"].to_numpy(),
        }
    )
    for col in ("x", "y", "vx", "vy", "psi_rad"):
        out[col] = out[col].round(3)
    out[TRACK_COLUMNS].to_parquet(path, index=False, compression="zstd")


# ----------------------------------------------------------------------------- summaries


def count_lane_changes(
    tracks: pd.DataFrame, persist_frames: int, region: tuple[float, float]
) -> pd.DataFrame:
    """Lane changes per track (see :func:`lcew.data.lane_changes.lane_crossings`), counted
    only where ``region[0] <= x <= region[1]``. One row per change: track, frame, from, to,
    origin, x."""
    df = tracks[(tracks["x"] >= region[0]) & (tracks["x"] <= region[1])].reset_index(drop=True)
    cross = lane_crossings(df["track_id"].to_numpy(), df["lane"].to_numpy(), persist_frames)
    at = cross["row"].to_numpy()
    return pd.DataFrame(
        {
            "track_id": df["track_id"].to_numpy()[at],
            "frame_id": df["frame_id"].to_numpy()[at],
            "from_lane": cross["from_lane"].to_numpy(),
            "to_lane": cross["to_lane"].to_numpy(),
            "origin": df["origin"].to_numpy()[at],
            "x": df["x"].to_numpy()[at],
        }
    )


def summarize(
    tracks: pd.DataFrame, counters: dict, scenario: ScenarioConfig, sim: SimConfig, rec: RecordConfig
) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    persist = max(1, round(rec.lane_change_persist_s * 1000 / FRAME_MS))
    lcs = count_lane_changes(tracks, persist, (0.0, scenario.segment_length))
    per_min = merge_area_traffic(tracks, scenario)
    in_merge = (lcs["x"] >= scenario.merge_start) & (lcs["x"] <= scenario.merge_end)
    main = lcs["origin"] == "mainline"
    ramp_tracks = tracks[tracks["origin"] == "ramp"]
    on_mainline = ramp_tracks["lane"].between(0, scenario.mainline_lanes - 1)
    ramp_merged = on_mainline.groupby(ramp_tracks["track_id"]).any()
    summary = {
        "vehicles": int(tracks["track_id"].nunique()),
        "mainline_vehicles": int(tracks.loc[tracks["origin"] == "mainline", "track_id"].nunique()),
        "ramp_vehicles": int(ramp_tracks["track_id"].nunique()),
        "rows": int(len(tracks)),
        "duration_min": rec.duration_min,
        "warmup_min": sim.warmup_min,
        "lane_changes_mainline": int(main.sum()),
        "lane_changes_mainline_in_merge_area": int((main & in_merge).sum()),
        "lane_changes_ramp_vehicles": int((~main).sum()),
        "ramp_merges": int(ramp_merged.sum()),
        "mean_speed_merge_area_mps": float(per_min["mean_speed_mps"].mean()),
        "min_minute_speed_merge_area_mps": float(per_min["mean_speed_mps"].min()),
        "max_minute_speed_merge_area_mps": float(per_min["mean_speed_mps"].max()),
        "mean_density_merge_area_veh_per_km": float(per_min["density_veh_per_km"].mean()),
        "mean_outflow_veh_per_h": float(per_min["outflow_veh_per_h"].mean()),
        **counters,
        "seed": sim.seed,
    }
    return summary, per_min, lcs


def speed_density_figure(per_min: pd.DataFrame):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    sc = a.scatter(
        per_min["density_veh_per_km_lane"], per_min["mean_speed_mps"], c=per_min["minute"], cmap="viridis"
    )
    a.set_xlabel("density in merge area [veh/km/lane]")
    a.set_ylabel("mean speed [m/s]")
    a.set_title("speed-density, one point per minute")
    fig.colorbar(sc, ax=a, label="minute after warm-up")
    b.plot(per_min["minute"], per_min["mean_speed_mps"], marker="o")
    b.set_xlabel("minute after warm-up")
    b.set_ylabel("mean speed in merge area [m/s]")
    b.set_title("congestion over time")
    fig.tight_layout()
    return fig
