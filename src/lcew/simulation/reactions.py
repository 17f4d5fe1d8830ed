"""Reaction magnitudes fitted to the recorded data (paper Fig. 13): truncated normals of the
accelerations and decelerations of vehicles during their lane changes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lcew.simulation.closed_loop import TruncNormal, fit_truncnorm


def lc_accelerations(extracted_dir: Path) -> np.ndarray:
    """Longitudinal accelerations (m/s^2, from v_s at 10 Hz) of the egos over their LC processes."""
    tracks = pd.read_parquet(Path(extracted_dir) / "tracks.parquet",
                             columns=["scene", "track_id", "frame_id", "v_s"])
    events = pd.read_parquet(Path(extracted_dir) / "events.parquet")
    tracks = tracks.sort_values(["scene", "track_id", "frame_id"])
    acc = tracks.groupby(["scene", "track_id"])["v_s"].diff() * 10.0
    tracks = tracks.assign(acc=acc)
    m = tracks.merge(events[["scene", "track_id", "start_frame", "end_frame"]], on=["scene", "track_id"])
    m = m[(m["frame_id"] > m["start_frame"]) & (m["frame_id"] <= m["end_frame"])]
    return m["acc"].dropna().to_numpy()


def fit_reactions(extracted_dir: Path, high_accel: float = 3.0, high_decel: float = 4.5,
                  min_magnitude: float = 0.05) -> tuple[TruncNormal, TruncNormal]:
    acc = lc_accelerations(extracted_dir)
    return (fit_truncnorm(acc[acc > 0], min_magnitude, high_accel),
            fit_truncnorm(-acc[acc < 0], min_magnitude, high_decel))
