"""Drivers' reactions to a warning (paper §4, Fig. 13; DESIGN.md §4).

One of two reactions, drawn uniformly:

* a speed adjustment — accelerate for a rear warning, decelerate for a front one — whose
  magnitude comes from a truncated normal fitted to the recorded accelerations of vehicles in
  their lane changes, held for ``duration_s``;
* the shorter response time: the vType whose W99 ``cc1`` is ``headway_warned`` (1.3 s instead
  of 1.7 s), switched with ``setType`` since cc1 cannot change at run time (STACK.md). The
  driver keeps it for the rest of the trip: the paper gives equipped, warned drivers 1.3 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.errors import ConfigError
from lcew.simulation.scenario import VTYPE_WARNED

#: SUMO speed modes: while a speed reaction lasts, the acceleration limits stay but the car-
#: following safe speed does not bound the command (else W99 caps an acceleration, STACK.md);
#: afterwards the default (all checks) comes back.
SPEED_MODE_REACTING = 30
SPEED_MODE_DEFAULT = 31


@dataclass(frozen=True)
class TruncNormal:
    mean: float
    std: float
    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        from scipy.stats import truncnorm

        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        return float(truncnorm.rvs(a, b, loc=self.mean, scale=self.std, random_state=rng))


def fit_truncnorm(values: np.ndarray, low: float, high: float) -> TruncNormal:
    """Maximum-likelihood truncated normal on [low, high] (paper Fig. 13)."""
    from scipy.stats import truncnorm

    v = np.asarray(values, dtype=float)
    v = v[(v >= low) & (v <= high)]
    if len(v) < 10:
        raise ConfigError("reaction", f"only {len(v)} accelerations in [{low}, {high}] to fit")
    m, s = float(v.mean()), float(v.std() or 0.1)
    a, b = (low - m) / s, (high - m) / s
    _, _, loc, scale = truncnorm.fit(v, a, b, loc=m, scale=s, fa=a, fb=b)
    return TruncNormal(float(loc), float(scale), low, high)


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


@dataclass(frozen=True)
class Reaction:
    """What a warned driver did: ``kind`` speed | response_time; ``accel`` the commanded
    acceleration of a speed adjustment (m/s^2, negative = braking)."""

    time: float
    vehicle: str
    location: str
    kind: str
    accel: float = float("nan")


def draw_reaction(rng: np.random.Generator, location: str, speed_share: float,
                  accel: TruncNormal, decel: TruncNormal) -> tuple[str, float]:
    """(kind, acceleration) of one reaction: speed with probability ``speed_share``."""
    if rng.random() < speed_share:
        return "speed", accel.draw(rng) if location == "rear" else -decel.draw(rng)
    return "response_time", float("nan")


def apply_reaction(traci, vid: str, kind: str, accel: float, duration_s: float) -> None:
    """Carry a drawn reaction out in SUMO (takes effect at the next step)."""
    if kind == "speed":
        traci.vehicle.setSpeedMode(vid, SPEED_MODE_REACTING)
        traci.vehicle.setAcceleration(vid, accel, duration_s)
    elif kind == "response_time":
        traci.vehicle.setType(vid, VTYPE_WARNED)
    else:
        raise ConfigError("reaction", f"unknown reaction {kind!r}")


def end_speed_reaction(traci, vid: str) -> None:
    traci.vehicle.setSpeedMode(vid, SPEED_MODE_DEFAULT)
