"""Drivers' reactions to a warning (paper §4, Fig. 13; docs/method.md, closed loop).

One of two reactions, drawn uniformly:

* a speed adjustment — accelerate for a rear warning, decelerate for a front one — whose
  magnitude comes from a truncated normal fitted to the recorded accelerations of vehicles in
  their lane changes, held for ``duration_s``. A driver brakes at least that hard (harder if
  car following must: SUMO's safe speed stays on), and accelerates only into the room ahead:
  the drawn acceleration is capped so that after ``duration_s`` the gap to the leader still
  holds the warned headway (:func:`leader_capped_accel`). Overriding the safe speed for
  either let a mild brake replace a needed hard one, and an acceleration run into the leader:
  collisions that came from the reaction model, not from the warnings;
* the shorter response time: under ``drivers.response=delay`` (default) the driver's
  perception–reaction time becomes ``reaction_time_warned`` (1.3 s instead of 1.7 s,
  :mod:`lcew.simulation.reaction_time`); under ``response=headway`` the vType whose W99
  ``cc1`` is ``headway_warned``, switched with ``setType`` since cc1 cannot change at run time
  (docs/decisions.md, "SUMO"). It lasts while the driver is warned and ``reaction_duration_s``
  after (``response_time_scope=warning``), for the LC process (``lc``) or the rest of the
  trip (``trip``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.errors import ConfigError
from lcew.frames import FPS
from lcew.simulation.lc_demand import DISCRETIONARY_LC_BITS, LC_ASSERTIVE
from lcew.simulation.reaction_time import SPEED_MODE_DEFAULT, SPEED_MODE_IGNORE_LEADER
from lcew.simulation.scenario import VTYPE_WARNED

# SUMO speed modes: while an acceleration reaction lasts, the acceleration limits stay but
# W99's speed does not bound the command (else W99 caps any acceleration, docs/decisions.md; the
# leader cap takes the safe speed's place); afterwards the default (all checks) comes back.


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
    tracks = pd.read_parquet(
        Path(extracted_dir) / "tracks.parquet", columns=["scene", "track_id", "frame_id", "v_s"]
    )
    events = pd.read_parquet(Path(extracted_dir) / "events.parquet")
    tracks = tracks.sort_values(["scene", "track_id", "frame_id"])
    acc = tracks.groupby(["scene", "track_id"])["v_s"].diff() * FPS  # per frame -> per second
    tracks = tracks.assign(acc=acc)
    m = tracks.merge(events[["scene", "track_id", "start_frame", "end_frame"]], on=["scene", "track_id"])
    m = m[(m["frame_id"] > m["start_frame"]) & (m["frame_id"] <= m["end_frame"])]
    return m["acc"].dropna().to_numpy()


def fit_reactions(
    extracted_dir: Path, high_accel: float = 3.0, high_decel: float = 4.5, min_magnitude: float = 0.05
) -> tuple[TruncNormal, TruncNormal]:
    """Fig. 13's truncated normals of the LC accelerations (positive) and decelerations.

    Cached per process on the extraction's files and their modification times: the joblib
    workers of a simulate grid run many cells on the same extraction, and reading its tracks
    costs 2-3 s a cell."""
    folder = Path(extracted_dir).resolve()
    stamp = tuple(
        (f.name, f.stat().st_mtime_ns, f.stat().st_size)
        for f in (folder / "tracks.parquet", folder / "events.parquet")
        if f.exists()
    )
    return _fit_reactions_cached(str(folder), stamp, high_accel, high_decel, min_magnitude)


@functools.lru_cache(maxsize=4)
def _fit_reactions_cached(
    folder: str, stamp: tuple, high_accel: float, high_decel: float, min_magnitude: float
) -> tuple[TruncNormal, TruncNormal]:
    acc = lc_accelerations(Path(folder))
    return (
        fit_truncnorm(acc[acc > 0], min_magnitude, high_accel),
        fit_truncnorm(-acc[acc < 0], min_magnitude, high_decel),
    )


@dataclass(frozen=True)
class Reaction:
    """What a warned driver did: ``kind`` speed | response_time; ``accel_drawn`` the drawn
    acceleration of a speed adjustment (m/s^2, negative = braking), ``accel`` the one commanded
    (an acceleration after the leader cap; 0: no room, nothing commanded)."""

    time: float
    vehicle: str
    location: str
    kind: str
    accel_drawn: float = float("nan")
    accel: float = float("nan")
    deferred: bool = False  # warned in its LC intent: it demanded larger gaps (lcAssertive lowered)


def draw_reaction(
    rng: np.random.Generator, location: str, speed_share: float, accel: TruncNormal, decel: TruncNormal
) -> tuple[str, float]:
    """(kind, acceleration) of one reaction: speed with probability ``speed_share``."""
    if rng.random() < speed_share:
        return "speed", accel.draw(rng) if location == "rear" else -decel.draw(rng)
    return "response_time", float("nan")


def leader_capped_accel(
    accel: float, speed: float, leader_speed: float, gap: float, duration_s: float, headway_s: float
) -> float:
    """The largest acceleration <= ``accel`` after which, ``duration_s`` later and with the
    leader at constant speed, the gap still holds ``headway_s`` at the new speed:
    ``gap + (v_l - v) d - v d - a d^2 / 2 >= (v + a d) headway``, i.e.
    ``a <= (gap + (v_l - v) d - v headway) / (d^2 / 2 + d headway)``; at least 0."""
    d = duration_s
    cap = (gap + (leader_speed - speed) * d - speed * headway_s) / (0.5 * d * d + d * headway_s)
    return float(max(0.0, min(accel, cap)))


def apply_reaction(
    traci, vid: str, kind: str, accel: float, duration_s: float, headway_s: float, look_ahead_m: float = 100.0
) -> float:
    """Carry a drawn reaction out in SUMO (from the next step); returns the commanded
    acceleration of a speed reaction (NaN for the response-time one)."""
    if kind == "response_time":
        traci.vehicle.setType(vid, VTYPE_WARNED)
        return float("nan")
    if kind != "speed":
        raise ConfigError("reaction", f"unknown reaction {kind!r}")
    if accel < 0:  # braking: the safe speed stays on (W99 may brake harder)
        traci.vehicle.setAcceleration(vid, accel, duration_s)
        return accel
    speed = traci.vehicle.getSpeed(vid)
    leader = traci.vehicle.getLeader(vid, look_ahead_m)
    if leader and leader[0]:
        accel = leader_capped_accel(
            accel, speed, traci.vehicle.getSpeed(leader[0]), leader[1], duration_s, headway_s
        )
    lane_end = room_to_lane_end(traci, vid)
    if lane_end < look_ahead_m:  # a merging car waiting at its lane's end: the end is a standing leader
        accel = leader_capped_accel(accel, speed, 0.0, lane_end, duration_s, headway_s)
    if accel > 0:
        traci.vehicle.setSpeedMode(vid, SPEED_MODE_IGNORE_LEADER)
        traci.vehicle.setAcceleration(vid, accel, duration_s)
    return accel


def room_to_lane_end(traci, vid: str) -> float:
    """Metres the vehicle can drive on in its lane (and the lanes that continue it on its
    route) before the lane ends, e.g. the ramp lanes in the merge area (SUMO's best lanes)."""
    lane = traci.vehicle.getLaneID(vid)
    for best in traci.vehicle.getBestLanes(vid):
        if best[0] == lane:
            return max(0.0, float(best[1]) - traci.vehicle.getLanePosition(vid))
    return float("inf")


def defer_lane_change(traci, vid: str, factor: float) -> tuple[float, int]:
    """The warned ego defers: no discretionary lane change, and a strategic one (the merge)
    only into larger gaps (its ``lcAssertive`` times ``factor`` < 1). Returns what
    :func:`end_deferral` restores."""
    own = float(traci.vehicle.getParameter(vid, LC_ASSERTIVE)), traci.vehicle.getLaneChangeMode(vid)
    traci.vehicle.setParameter(vid, LC_ASSERTIVE, str(own[0] * factor))
    traci.vehicle.setLaneChangeMode(vid, own[1] & ~DISCRETIONARY_LC_BITS)
    return own


def end_deferral(traci, vid: str, own: tuple[float, int]) -> None:
    traci.vehicle.setParameter(vid, LC_ASSERTIVE, str(own[0]))
    traci.vehicle.setLaneChangeMode(vid, own[1])


def end_speed_reaction(traci, vid: str) -> None:
    traci.vehicle.setSpeedMode(vid, SPEED_MODE_DEFAULT)
