"""Traffic measures of the SUMO scenario's own tracks (x along the mainline, y from its median),
shared by the recording and the closed loop: one lane numbering, one per-minute summary."""

from __future__ import annotations

import numpy as np
import pandas as pd

from lcew.frames import FRAME_MS
from lcew.simulation.config import ScenarioConfig


def lane_from_median(y: np.ndarray, lane_width: float, n_lanes: int) -> np.ndarray:
    """Lane counted from the median (0 = leftmost): the same number on every edge of the
    mainline, since all its edges share the median border y = 0. -1 off the mainline
    (the ramp's approach, which has lanes of its own)."""
    lane = np.floor(-np.asarray(y) / lane_width).astype(np.int64)
    lane[(lane < 0) | (lane >= n_lanes)] = -1
    return lane


def merge_area_traffic(tracks: pd.DataFrame, scenario: ScenarioConfig) -> pd.DataFrame:
    """Mean speed and density in the merge area, and outflow at the segment end, per minute."""
    frames_per_min = 60_000 // FRAME_MS
    area = tracks[(tracks["x"] >= scenario.merge_start) & (tracks["x"] <= scenario.merge_end)]
    minute = (area["frame_id"] - 1) // frames_per_min
    length_km = (scenario.merge_end - scenario.merge_start) / 1000.0
    g = area.groupby(minute)
    n_frames = g["frame_id"].nunique()
    out = pd.DataFrame(
        {
            "mean_speed_mps": g["speed"].mean(),
            # vehicle-frames / frames = mean number of vehicles present
            "density_veh_per_km": g.size() / n_frames / length_km,
        }
    )
    out["density_veh_per_km_lane"] = out["density_veh_per_km"] / scenario.merge_lanes
    last = tracks.groupby("track_id").agg(x=("x", "max"), frame=("frame_id", "max"))
    exits = last[last["x"] >= scenario.segment_length - 2.0]
    out["outflow_veh_per_h"] = ((exits["frame"] - 1) // frames_per_min).value_counts().reindex(
        out.index, fill_value=0
    ) * 60
    out.index.name = "minute"
    return out.reset_index()
