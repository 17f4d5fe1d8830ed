"""Closed-loop evaluation of a warner in SUMO (paper §4): the recording's scenario with an
evaluation seed, a share of equipped vehicles, warnings during their lane changes and the
drivers' reactions.

Pairing: whether a vehicle is equipped is drawn from (seed, vehicle id) alone, so the same seed
equips the same vehicles under every warner, and penetration 0 never touches SUMO (identical
to no warning). Reactions are drawn from (seed, vehicle id, warning count).

Reactions (drawn uniformly, DESIGN.md §4): a speed adjustment — accelerate for a rear
warning, decelerate for a front one, magnitude from truncated normals — or the shorter
response time, i.e. the vType with W99 ``cc1`` = ``headway_warned`` (``setType``; cc1 cannot
change at run time, STACK.md).
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from lcew.data.lane_changes import lane_crossings
from lcew.errors import ConfigError
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.metrics import per_vehicle_metrics, throughput
from lcew.simulation.recorder import lane_from_median
from lcew.simulation.runner import SumoRun
from lcew.simulation.scenario import VTYPE_WARNED, build_scenario

log = logging.getLogger(__name__)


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


@dataclass(frozen=True)
class ClosedLoopConfig:
    measured_min: float = 15.0
    lc_v_lat_threshold: float = 0.2      # |lateral speed| above this: in a lane-change process
    lc_hold_s: float = 1.0               # the process lasts this long after the motion stops
    speed_reaction_share: float = 0.5    # uniform choice between the two reactions
    reaction_duration_s: float = 1.0
    accel: TruncNormal = field(default_factory=lambda: TruncNormal(0.6, 0.4, 0.05, 2.0))
    decel: TruncNormal = field(default_factory=lambda: TruncNormal(0.8, 0.5, 0.05, 3.0))
    jerk_window_s: float = 1.0

    def __post_init__(self) -> None:
        if self.measured_min <= 0:
            raise ConfigError("simulate.measured_min", "must be > 0")
        if not 0 <= self.speed_reaction_share <= 1:
            raise ConfigError("simulate.speed_reaction_share", "must lie in [0, 1]")


def _draw(seed: int, vid: str, *salt: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(vid.encode()), *salt])


def run_closed_loop(scenario: ScenarioConfig, sim: SimConfig, cfg: ClosedLoopConfig, warner,
                    workdir, *, progress: bool = True) -> tuple[dict, pd.DataFrame]:
    """One run; ``warner`` is a :class:`lcew.risk.warner.Warner` or None (no warning)."""
    from tqdm import tqdm

    step = sim.step_length
    warm, measured = round(sim.warmup_min * 60 / step), round(cfg.measured_min * 60 / step)
    files = build_scenario(scenario, workdir, end_s=(warm + measured) * step)
    equipped: dict[str, bool] = {}
    lc_until: dict[str, float] = {}
    reacting_until: dict[str, float] = {}
    n_warn: dict[str, int] = {}
    reactions = {"speed": 0, "response_time": 0}
    int_id: dict[str, int] = {}
    name_of: dict[int, str] = {}
    rows = []
    with SumoRun(files, scenario, sim) as run:
        traci = run.traci
        for k in tqdm(range(warm + measured), desc="closed loop", disable=not progress, mininterval=2):
            st = run.step()
            t = st.time
            for vid in st.ids:
                if vid not in equipped:
                    equipped[vid] = bool(sim.penetration > 0 and
                                         _draw(sim.seed, vid).random() < sim.penetration)
            inside = (st.x >= 0) & (st.x <= scenario.segment_length)
            lane = lane_from_median(st.y, scenario.lane_width, scenario.merge_lanes)
            v_d = st.speed * np.sin(st.psi)
            ids = np.array(st.ids, dtype=object)
            for vid in ids[inside & (np.abs(v_d) > cfg.lc_v_lat_threshold)]:
                lc_until[vid] = t + cfg.lc_hold_s
            if k >= warm:
                rows.append(pd.DataFrame({"time": t, "vehicle": ids[inside], "x": st.x[inside],
                                          "y": st.y[inside], "speed": st.speed[inside],
                                          "accel": st.accel[inside], "length": st.length[inside],
                                          "width": st.width[inside], "lane": lane[inside],
                                          "equipped": [equipped[v] for v in ids[inside]]}))
            if warner is None:
                continue
            on_road = inside & (lane >= 0)
            states = pd.DataFrame({
                "track_id": 0, "s": st.x[on_road], "d": st.y[on_road],
                "v_s": (st.speed * np.cos(st.psi))[on_road], "v_d": v_d[on_road],
                "psi_rel": st.psi[on_road], "length": st.length[on_road],
                "width": st.width[on_road], "lane": lane[on_road]})
            # the Warner keys vehicles by integer: SUMO ids get one for the whole run
            for vid in ids[on_road]:
                if vid not in int_id:
                    int_id[vid] = len(int_id) + 1
                    name_of[int_id[vid]] = vid
            states["track_id"] = [int_id[v] for v in ids[on_road]]
            egos = [int_id[v] for v in ids[on_road] if equipped[v] and lc_until.get(v, -1) >= t]
            out = warner.step(states, egos)
            for ego, w in out.items():
                vid = name_of[ego]
                if not w.warn or reacting_until.get(vid, -1) >= t:
                    continue
                n_warn[vid] = n_warn.get(vid, 0) + 1
                rng = _draw(sim.seed, vid, n_warn[vid])
                if rng.random() < cfg.speed_reaction_share:
                    a = cfg.accel.draw(rng) if w.location == "rear" else -cfg.decel.draw(rng)
                    traci.vehicle.setSpeedMode(vid, 30)      # keep the accel limits (STACK.md)
                    traci.vehicle.setAcceleration(vid, a, cfg.reaction_duration_s)
                    reactions["speed"] += 1
                else:
                    traci.vehicle.setType(vid, VTYPE_WARNED)
                    reactions["response_time"] += 1
                reacting_until[vid] = t + cfg.reaction_duration_s
        counters = run.counters.as_dict()
    states = pd.concat(rows, ignore_index=True)
    return summarize_run(states, counters, scenario, sim, cfg, n_warn, reactions, warm * step)


def summarize_run(states: pd.DataFrame, counters: dict, scenario: ScenarioConfig, sim: SimConfig,
                  cfg: ClosedLoopConfig, n_warn: dict, reactions: dict, t_start: float):
    states = states.sort_values(["vehicle", "time"], ignore_index=True)
    key = pd.factorize(states["vehicle"])[0]
    cross = lane_crossings(key, states["lane"].to_numpy(), round(1.0 / sim.step_length))
    lc_vehicles = np.unique(states["vehicle"].to_numpy()[cross["row"].to_numpy()])
    per_vehicle = per_vehicle_metrics(states, lc_vehicles, sim.step_length, cfg.jerk_window_s)
    eq = states.groupby("vehicle")["equipped"].first()
    per_vehicle["equipped"] = per_vehicle["vehicle"].map(eq)
    per_vehicle["warnings"] = per_vehicle["vehicle"].map(n_warn).fillna(0).astype(int)
    t_end = t_start + cfg.measured_min * 60
    n_vehicles = states["vehicle"].nunique()
    summary = {
        "throughput": throughput(states, scenario.segment_length, t_start, t_end),
        "vehicles": int(n_vehicles), "lc_vehicles": int(len(lc_vehicles)),
        "equipped_lc_share": float(per_vehicle["equipped"].sum() / max(n_vehicles, 1)),
        "warnings": int(sum(n_warn.values())), "reactions_speed": reactions["speed"],
        "reactions_response_time": reactions["response_time"],
        "max_drac_mean": float(per_vehicle["max_drac"].mean()),
        "max_drac_share_above_2_4": float((per_vehicle["max_drac"] > 2.4).mean()),
        "max_drac_share_above_3": float((per_vehicle["max_drac"] > 3.0).mean()),
        "max_jerk_mean": float(per_vehicle["max_jerk"].mean()),
        "max_decel_mean": float(per_vehicle["max_decel"].mean()),
        **counters, "seed": sim.seed, "penetration": sim.penetration,
    }
    return summary, per_vehicle
