"""Closed-loop evaluation of a warner in SUMO (paper §4): the recording's scenario with an
evaluation seed, a share of equipped vehicles, warnings during their lane changes and the
drivers' reactions (:mod:`lcew.simulation.reactions`).

Penetration (``penetration_as``): the paper's, as demand (``lc_demand``, the default) — the
cell's demand has an LC share p (``scenario.demand.lc_share``: mainline drivers asked to change
beside the ramp's merges) and equipped LC vehicles are p of all vehicles (:func:`equipment_draw`)
— or a share p of all vehicles equipped at the scenario's free demand (``equipped_share``).
Either way the same seed and penetration equip the same vehicles under every warner, and
penetration 0 never touches SUMO (identical to no warning). Reactions are drawn from (seed,
vehicle id, warning count).

A vehicle is in its lane-change process while its lateral speed exceeds
``lc_v_lat_threshold`` and for ``lc_hold_s`` after; equipped vehicles in that process are the
egos the warner is asked about, all of a step in one batched call.

The warner is switched on just before the measured period (its history length earlier), not
during the warm-up: every method then starts the measured 15 min from the same traffic state
of a seed, which makes the paired comparison tighter, and the warm-up costs no warner time.
"""

from __future__ import annotations

import dataclasses
import logging
import time as wallclock
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from lcew.data.lane_changes import lane_crossings
from lcew.errors import ConfigError
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.metrics import (
    conflict_onsets,
    drac_cross_check,
    lane_change_pet,
    leader_drac,
    longest_standstill,
    per_vehicle_metrics,
    ssm_follower_drac,
    threshold_key,
    throughput,
    warning_episodes,
    warning_leads,
)
from lcew.simulation.placebo import episode_table
from lcew.simulation.reactions import (
    Reaction,
    TruncNormal,
    apply_reaction,
    defer_lane_change,
    draw_reaction,
    end_deferral,
    end_speed_reaction,
)
from lcew.simulation.runner import SumoRun
from lcew.simulation.scenario import FLOW_RAMP, ROLE_CHANGE, ROLE_MERGE, build_scenario
from lcew.simulation.traffic import lane_from_median, merge_area_traffic

log = logging.getLogger(__name__)

#: SUMO's signal bits of the right and the left blinker (VEH_SIGNAL_BLINKER_RIGHT | _LEFT)
BLINKERS = 0b11
#: ClosedLoopConfig.penetration_as
PENETRATION_MEANINGS = ("lc_demand", "equipped_share")
#: how long a warned driver keeps the shortened response time (closed_loop.response_time_scope)
RESPONSE_TIME_SCOPES = ("warning", "lc", "trip")


@dataclass(frozen=True, kw_only=True)
class ClosedLoopConfig:
    measured_min: float
    lc_v_lat_threshold: float  # |lateral speed| above this: in a lane-change process
    #: when an LC process starts: "intent" at SUMO's blinker (the LC model's wish, before the
    #: vehicle moves sideways: a warning can act on the decision) or lateral motion; "lateral"
    #: at the lateral motion alone
    ego_from: str
    lc_hold_s: float  # the process lasts this long after the motion stops
    speed_reaction_share: float  # uniform choice between the two reactions
    reaction_duration_s: float
    #: besides its reaction, a warned ego in its LC intent (blinker on, not moving sideways yet)
    #: defers while warned: no discretionary lane change, and the merge only into larger gaps
    #: (SL2015 lcAssertive times this); 1: never
    defer_assertive_factor: float
    #: the reaction distributions; `simulate` replaces these placeholders by the truncated
    #: normals fitted to the data's LC accelerations (Fig. 13), within the bounds below
    accel: TruncNormal = field(default_factory=lambda: TruncNormal(0.6, 0.4, 0.05, 2.0))
    decel: TruncNormal = field(default_factory=lambda: TruncNormal(0.8, 0.5, 0.05, 3.0))
    reaction_min_magnitude: float  # m/s^2: the fits' lower bound
    reaction_max_accel: float  # m/s^2: upper bound of the acceleration fit
    reaction_max_decel: float  # m/s^2: upper bound of the deceleration fit
    leader_look_ahead_m: float  # an accelerating reaction is capped by a leader this close
    jerk_window_s: float
    exit_margin_m: float  # states kept past the segment end: throughput crossings
    #: how long the shortened response time lasts: "warning" while the driver is warned and
    #: reaction_duration_s after, "lc" until the LC process ends, "trip" for the rest of the trip
    response_time_scope: str
    #: the LC kinds whose vehicles are egos (those the predictor was trained on)
    ego_kinds: tuple[str, ...]
    #: DRAC: a leader overlaps the follower laterally by at least this (m)
    min_lateral_overlap_m: float
    ssm_drac_threshold: float  # the SSM device logs conflicts above this (cross-check)
    #: DRAC levels (m/s^2) whose exceedance shares a cell's summary reports
    drac_thresholds: tuple[float, ...]
    #: TTC levels (s): a cell's summary reports the share of LC vehicles whose min TTC falls below
    #: each; the first is the conflict whose warning lead time the summary reports
    ttc_levels_s: tuple[float, ...]
    #: a warning episode that began at most this long before an ego's conflict warned of it
    warning_lead_window_s: float
    #: MDRAC's perception-reaction time (s): the DRAC of a driver braking only after it
    mdrac_prt_s: float
    #: PET levels (s): the summary's shares of LC vehicles whose lane change left a shorter one
    pet_levels_s: tuple[float, ...]
    #: what the penetration p means. "lc_demand" (the paper's, Table 3's footnote: LC vehicles
    #: with the warner / all vehicles): the run's demand gets an LC share p (scenario.demand.
    #: lc_share: more LC demand at a higher p, in every arm), and of its LC vehicles -- ramp
    #: merges and mainline drivers asked to change -- so many carry the warner that they are p
    #: of all vehicles. "equipped_share": a share p of all vehicles carries it, at the
    #: scenario's own (free) demand
    penetration_as: str

    def __post_init__(self) -> None:
        if self.measured_min <= 0:
            raise ConfigError("closed_loop.measured_min", "must be > 0")
        if not 0 <= self.speed_reaction_share <= 1:
            raise ConfigError("closed_loop.speed_reaction_share", "must lie in [0, 1]")
        if not 0 < self.defer_assertive_factor <= 1:
            raise ConfigError("closed_loop.defer_assertive_factor", "must lie in (0, 1]")
        if self.reaction_duration_s <= 0:
            raise ConfigError("closed_loop.reaction_duration_s", "must be > 0")
        if not self.drac_thresholds or min(self.drac_thresholds) <= 0:
            raise ConfigError(
                "closed_loop.drac_thresholds", f"must be positive numbers, got {list(self.drac_thresholds)}"
            )
        if self.penetration_as not in PENETRATION_MEANINGS:
            raise ConfigError(
                "closed_loop.penetration_as",
                f"must be one of {', '.join(PENETRATION_MEANINGS)}, got {self.penetration_as!r}",
            )
        if self.ego_from not in ("intent", "lateral"):
            raise ConfigError("closed_loop.ego_from", f"must be 'intent' or 'lateral', got {self.ego_from!r}")
        if self.response_time_scope not in RESPONSE_TIME_SCOPES:
            raise ConfigError(
                "closed_loop.response_time_scope",
                f"must be one of {', '.join(RESPONSE_TIME_SCOPES)}, got {self.response_time_scope!r}",
            )
        if not self.ego_kinds or set(self.ego_kinds) - {"mainline", "ramp"}:
            raise ConfigError(
                "closed_loop.ego_kinds",
                f"must be a non-empty subset of [mainline, ramp], got {list(self.ego_kinds)}",
            )


@dataclass
class ClosedLoopResult:
    """``summary`` (JSON-able), per LC vehicle metrics, congestion per measured minute, every
    reaction, and the SSM cross-check when it was asked for."""

    summary: dict
    per_vehicle: pd.DataFrame  # the LC vehicles of this run
    per_minute: pd.DataFrame
    reactions: pd.DataFrame
    ssm_check: dict | None = None
    every: pd.DataFrame | None = None  # every vehicle on the segment (lc, equip_draw flags)
    insertions: pd.DataFrame | None = None
    #: per vehicle its first min-TTC conflict (below closed_loop.ttc_levels_s[0]) when measured
    conflict_onsets: pd.Series | None = None
    #: the warning episodes with each vehicle's LC window (:func:`lcew.simulation.placebo.episode_table`)
    warnings: pd.DataFrame | None = None


def origin_kind(vid: str) -> str:
    """'ramp' for a vehicle of the ramp flow, else 'mainline' (SUMO flow ids are the prefix)."""
    return "ramp" if vid.split(".", 1)[0] == FLOW_RAMP else "mainline"


def _draw(seed: int, vid: str, *salt: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(vid.encode()), *salt])


def equipment_draw(seed: int, vid: str, lc_by_design: bool | None, lc_share_of_all: float) -> float:
    """A vehicle is equipped at penetration p iff this < p. A uniform draw from (seed, vehicle
    id) -- under ``penetration_as: lc_demand`` (``lc_by_design`` not None) scaled by the LC
    vehicles' share of all vehicles for an LC vehicle by design, so that a share p / (that share)
    of them and p of all vehicles is equipped (every one of them when the share is p itself),
    and 1 for a lane keeper (never equipped)."""
    u = float(_draw(seed, vid).random())
    if lc_by_design is None:
        return u
    return u * lc_share_of_all if lc_by_design else 1.0


def ssm_args(ssm_file: Path, threshold: float) -> list[str]:
    """SUMO options that give every vehicle an SSM device logging DRAC (deterministic
    equipment, so the run's dynamics stay those of the same seed without it)."""
    return [
        "--device.ssm.probability",
        "1",
        "--device.ssm.deterministic",
        "true",
        "--device.ssm.measures",
        "DRAC",
        "--device.ssm.thresholds",
        f"{threshold}",
        "--device.ssm.trajectories",
        "false",
        "--device.ssm.file",
        str(ssm_file),
    ]


@dataclass
class _StepView:
    """What the loop derives from one step's states (rows aligned with ``StepStates.ids``)."""

    t: float
    ids: np.ndarray
    inside: np.ndarray  # on the analysis segment
    lane: np.ndarray
    v_d: np.ndarray  # lateral speed
    equipped: np.ndarray


class _ClosedLoop:
    """The per-run bookkeeping of :func:`run_closed_loop`, one method per job: who is equipped,
    who is in an LC process, the measured states, ending reactions, the warner's inputs, and
    carrying warnings out as reactions."""

    def __init__(
        self, scenario: ScenarioConfig, sim: SimConfig, cfg: ClosedLoopConfig, run: SumoRun, schedule
    ):
        self.scenario, self.sim, self.cfg, self.traci = scenario, sim, cfg, run.traci
        #: under an LC-share demand only the LC vehicles by design can carry the warner, the
        #: lane keepers never; else a uniform draw per vehicle
        self.lc_by_design = (
            {v: r in (ROLE_MERGE, ROLE_CHANGE) for v, r in zip(schedule["vehicle"], schedule["role"])}
            if cfg.penetration_as == "lc_demand"
            else None
        )
        #: ... a share p / (their share of all vehicles) of them, so that equipped / all = p:
        #: all of them when the LC share is p itself (scenario.demand.lc_ramp_fraction a number)
        self.lc_share_of_all = (
            scenario.demand.lc_share_of_all() if self.lc_by_design is not None else float("nan")
        )
        self.delays = run.delays  # the drivers' reaction times (None: response=headway)
        self.busy = run.busy  # under a commanded speed reaction: no reaction delay starts
        d = scenario.drivers  # a warned driver's desired time gap (the leader cap's)
        self._warned_headway = d.headway_warned if d.response == "headway" else d.headway_unwarned
        self.equipped: dict[str, bool] = {}
        self.equip_draw: dict[str, float] = {}  # equipped at penetration p iff draw < p
        self.ego_kind_ok: dict[str, bool] = {}
        self.lc_until: dict[str, float] = {}
        self.reacting_until: dict[str, float] = {}
        self.alert_until: dict[str, float] = {}  # the last warned step + reaction_duration_s
        self.speed_reacting: dict[str, float] = {}
        self.short_type: dict[str, str] = {}  # vehicles under the warned vType -> their own type
        self.deferring: dict[str, tuple[float, tuple]] = {}  # vid -> (until, its own LC settings)
        self.moving: set[str] = set()  # on the segment and moving sideways in this step
        self.n_warn: dict[str, int] = {}
        self.reactions: list[Reaction] = []
        #: every warned ego-step (time, vehicle, location) and ego-step (time, vehicle) since
        #: the warner is on: the cell's warning episodes and LC windows
        self.warned_steps: list[tuple[float, str, str]] = []
        self.ego_steps: list[tuple[float, str]] = []
        self.int_id: dict[str, int] = {}
        self.name_of: dict[int, str] = {}
        self.rows: list[tuple] = []
        self.counts = {
            "ego_steps": 0,
            "ego_steps_warned": 0,
            "ego_steps_warned_front": 0,
            "short_type_vehicle_s": 0.0,
            "deferrals": 0,
        }
        self.x_keep = scenario.segment_length + cfg.exit_margin_m

    def equipment_draw(self, vid: str) -> float:
        lc = None if self.lc_by_design is None else self.lc_by_design.get(vid, False)
        return equipment_draw(self.sim.seed, vid, lc, self.lc_share_of_all)

    def observe(self, st) -> _StepView:
        """Equipment of vehicles seen for the first time (drawn from seed and id); LC processes
        (a blinker on or lateral speed above the threshold on the segment, held ``lc_hold_s``)."""
        cfg, sim = self.cfg, self.sim
        for vid in st.ids:
            if vid not in self.equipped:
                self.equip_draw[vid] = self.equipment_draw(vid)
                self.equipped[vid] = bool(sim.penetration > 0 and self.equip_draw[vid] < sim.penetration)
                self.ego_kind_ok[vid] = origin_kind(vid) in cfg.ego_kinds
        inside = (st.x >= 0) & (st.x <= self.scenario.segment_length)
        lane = lane_from_median(st.y, self.scenario.lane_width, self.scenario.merge_lanes)
        v_d = st.speed * np.sin(st.psi)
        ids = np.array(st.ids, dtype=object)
        # SUMO's lateral speed within the lane: the ramp's curve and its angled junction
        # with the merge area move a car sideways in x, y without any lane change
        moving = np.abs(st.speed_lat) > cfg.lc_v_lat_threshold
        self.moving = set(ids[inside & moving])
        in_lc = moving.copy()
        if cfg.ego_from == "intent":
            in_lc |= (st.signals & BLINKERS) != 0
        for vid in ids[inside & in_lc]:
            self.lc_until[vid] = st.time + cfg.lc_hold_s
        eq = np.fromiter((self.equipped[v] for v in st.ids), dtype=bool, count=len(st.ids))
        return _StepView(st.time, ids, inside, lane, v_d, eq)

    def record(self, st, view: _StepView) -> None:
        """The measured states of the vehicles on the segment (and just past its end)."""
        keep = (st.x >= 0) & (st.x <= self.x_keep)
        self.rows.append(
            (
                np.full(int(keep.sum()), view.t),
                view.ids[keep],
                st.x[keep],
                st.y[keep],
                st.speed[keep],
                st.accel[keep],
                st.length[keep],
                st.width[keep],
                view.lane[keep],
                view.inside[keep],
                view.equipped[keep],
            )
        )

    def end_reactions(self, st, view: _StepView, measured: bool) -> None:
        """Speed reactions whose time is up; the shortened response time after the warning
        (scope warning) or the LC process (scope lc) -- not while a speed reaction is still
        held: a vType change cancels it in SUMO."""
        t, traci, present = view.t, self.traci, set(st.ids)
        for vid, until in list(self.speed_reacting.items()):
            if until < t:
                del self.speed_reacting[vid]
                if vid in present:
                    end_speed_reaction(traci, vid)
        for vid in [v for v in self.busy if self.reacting_until.get(v, -1) < t]:
            self.busy.discard(vid)
        for vid, (until, own) in list(self.deferring.items()):
            if until < t:
                del self.deferring[vid]
                if vid in present:
                    end_deferral(traci, vid, own)
        scope = self.cfg.response_time_scope
        lasts = self.lc_until if scope == "lc" else self.alert_until
        for vid in list(self.short_type):
            if vid not in present:
                del self.short_type[vid]
            elif scope != "trip" and lasts.get(vid, -1) < t and self.reacting_until.get(vid, -1) < t:
                own_type = self.short_type.pop(vid)
                if self.delays is not None:
                    self.delays.warned.discard(vid)
                else:
                    traci.vehicle.setType(vid, own_type)
        if measured:
            self.counts["short_type_vehicle_s"] += self.sim.step_length * len(self.short_type)

    def warner_inputs(self, st, view: _StepView) -> tuple[dict, list[int]]:
        """The road vehicles' states for the Warner (keyed by an integer per SUMO id, fixed for
        the run) and the egos: equipped vehicles of the ego kinds in an LC process."""
        on_road = view.inside & (view.lane >= 0)
        road_ids = view.ids[on_road]
        for vid in road_ids:
            if vid not in self.int_id:
                self.int_id[vid] = len(self.int_id) + 1
                self.name_of[self.int_id[vid]] = vid
        states = {
            "track_id": np.fromiter((self.int_id[v] for v in road_ids), dtype=np.int64, count=len(road_ids)),
            "s": st.x[on_road],
            "d": st.y[on_road],
            "v_s": (st.speed * np.cos(st.psi))[on_road],
            "v_d": view.v_d[on_road],
            "psi_rel": st.psi[on_road],
            "length": st.length[on_road],
            "width": st.width[on_road],
            "lane": view.lane[on_road],
        }
        egos = [
            self.int_id[v]
            for v in road_ids
            if self.equipped[v] and self.ego_kind_ok[v] and self.lc_until.get(v, -1) >= view.t
        ]
        return states, egos

    def react(self, decisions: dict, t: float, measured: bool) -> None:
        """Count the warnings; a warned driver not already reacting draws a reaction (from
        seed, id and warning count) and SUMO carries it out."""
        cfg, counts = self.cfg, self.counts
        if measured:
            counts["ego_steps"] += len(decisions)
        for ego, w in decisions.items():
            vid = self.name_of[ego]
            self.ego_steps.append((t, vid))
            if not w.warn:
                continue
            self.warned_steps.append((t, vid, w.location))
            self.alert_until[vid] = t + cfg.reaction_duration_s
            if measured:
                counts["ego_steps_warned"] += 1
                counts["ego_steps_warned_front"] += w.location == "front"
            self.defer(vid, t, measured)
            if self.reacting_until.get(vid, -1) >= t:
                continue
            self.n_warn[vid] = self.n_warn.get(vid, 0) + 1
            kind, accel = draw_reaction(
                _draw(self.sim.seed, vid, self.n_warn[vid]),
                w.location,
                cfg.speed_reaction_share,
                cfg.accel,
                cfg.decel,
            )
            if kind == "response_time" and vid not in self.short_type:
                self.short_type[vid] = self.traci.vehicle.getTypeID(vid)
            if kind == "response_time" and self.delays is not None:
                self.delays.warned.add(vid)  # its next reactions take reaction_time_warned
                applied = float("nan")
            else:
                if kind == "speed" and self.delays is not None:
                    self.delays.cancel(self.traci, vid)  # the warning's reaction replaces the delay
                    self.busy.add(vid)
                applied = apply_reaction(
                    self.traci,
                    vid,
                    kind,
                    accel,
                    cfg.reaction_duration_s,
                    self._warned_headway,
                    look_ahead_m=cfg.leader_look_ahead_m,
                )
            self.reactions.append(Reaction(t, vid, w.location, kind, accel, applied, vid in self.deferring))
            self.reacting_until[vid] = t + cfg.reaction_duration_s
            if kind == "speed" and applied > 0:  # only accelerations leave the safe speed
                self.speed_reacting[vid] = t + cfg.reaction_duration_s

    def defer(self, vid: str, t: float, measured: bool) -> None:
        """A warned ego still at its intent (not moving sideways) demands larger gaps while the
        warning lasts (and ``reaction_duration_s`` after); one deferral counted per start."""
        factor, until = self.cfg.defer_assertive_factor, t + self.cfg.reaction_duration_s
        if factor >= 1:
            return
        if vid in self.deferring:
            self.deferring[vid] = (until, self.deferring[vid][1])
        elif vid not in self.moving:
            self.deferring[vid] = (until, defer_lane_change(self.traci, vid, factor))
            self.counts["deferrals"] += int(measured)

    def states_table(self) -> pd.DataFrame:
        columns = (
            "time",
            "vehicle",
            "x",
            "y",
            "speed",
            "accel",
            "length",
            "width",
            "lane",
            "inside",
            "equipped",
        )
        return pd.DataFrame({c: np.concatenate([r[n] for r in self.rows]) for n, c in enumerate(columns)})


def run_scenario(scenario: ScenarioConfig, sim: SimConfig, cfg: ClosedLoopConfig) -> ScenarioConfig:
    """The scenario a cell runs: under ``penetration_as: lc_demand`` its demand with the LC
    share of the cell's penetration (every arm of a penetration and seed gets the same)."""
    if cfg.penetration_as != "lc_demand":
        return scenario
    return dataclasses.replace(
        scenario, demand=dataclasses.replace(scenario.demand, lc_share=sim.penetration)
    )


def run_closed_loop(
    scenario: ScenarioConfig,
    sim: SimConfig,
    cfg: ClosedLoopConfig,
    warner,
    workdir,
    *,
    progress: bool = True,
    ssm_check: bool = False,
    probe: Callable | None = None,
) -> ClosedLoopResult:
    """One run; ``warner`` is a :class:`lcew.risk.warner.Warner` or None (no warning).

    ``probe(traci, time)``, if given, is called after every step (diagnostics, tests).
    """
    from tqdm import tqdm

    step = sim.step_length
    warm, measured = round(sim.warmup_min * 60 / step), round(cfg.measured_min * 60 / step)
    scenario = run_scenario(scenario, sim, cfg)
    files = build_scenario(scenario, workdir, end_s=(warm + measured) * step, seed=sim.seed)
    ssm_file = Path(workdir) / "ssm.xml"
    extra = ssm_args(ssm_file, cfg.ssm_drac_threshold) if ssm_check else None
    wall = {"sumo_s": 0.0, "warner_s": 0.0}
    warner_on = warm - (warner.history_frames if warner is not None else 0)
    with SumoRun(files, scenario, sim, extra_args=extra) as run:
        loop = _ClosedLoop(scenario, sim, cfg, run, files.schedule)
        if hasattr(warner, "bind"):  # a DosePlacebo plans by vehicle
            warner.bind(loop.name_of, start_s=(warner_on + 1) * step)  # a step ends at (k + 1) * step
        every = round(300 / step)  # without a bar: a line per 5 simulated min
        for k in tqdm(range(warm + measured), desc="closed loop", disable=not progress, mininterval=2):
            t0 = wallclock.perf_counter()
            st = run.step()
            if not progress and k and k % every == 0:
                log.info(
                    "seed %d p%s: %.0f of %.0f min simulated",
                    sim.seed,
                    sim.penetration,
                    k * step / 60,
                    (warm + measured) * step / 60,
                )
            wall["sumo_s"] += wallclock.perf_counter() - t0
            if probe is not None:
                probe(run.traci, st.time)
            view = loop.observe(st)
            if k >= warm:
                loop.record(st, view)
            if warner is None or k < warner_on:
                continue
            t0 = wallclock.perf_counter()
            loop.end_reactions(st, view, measured=k >= warm)
            states, egos = loop.warner_inputs(st, view)
            loop.react(warner.step(states, egos), view.t, measured=k >= warm)
            wall["warner_s"] += wallclock.perf_counter() - t0
        counters = run.counters.as_dict()
        delay_counts = reaction_delay_counts(run.delays, warm * step)
    reaction_table = pd.DataFrame(
        [r.__dict__ for r in loop.reactions], columns=list(Reaction.__dataclass_fields__)
    )
    result = summarize_run(
        loop.states_table(),
        counters,
        scenario,
        sim,
        cfg,
        loop.n_warn,
        reaction_table,
        warm * step,
        loop.equip_draw,
    )
    counts = loop.counts
    result.summary.update(counts)
    warned = pd.DataFrame(loop.warned_steps, columns=["time", "vehicle", "location"])
    ego_steps = pd.DataFrame(loop.ego_steps, columns=["time", "vehicle"])
    result.warnings = episode_table(warned, ego_steps, step)
    in_period = warm * step - 1e-9
    result.summary.update(
        closed_loop_warning_measures(
            warned.loc[warned["time"] >= in_period, ["time", "vehicle"]],
            set(ego_steps.loc[ego_steps["time"] >= in_period, "vehicle"]),
            result.conflict_onsets,
            step,
            cfg.warning_lead_window_s,
        )
    )
    schedule = files.schedule
    # the equipment of every scheduled vehicle (also those never seen): Table 3's population
    # is drawn from the schedule, identical in every arm of a seed and penetration
    result.insertions = schedule.assign(
        inserted_s=schedule["vehicle"].map(run.inserted),
        equip_draw=[loop.equipment_draw(v) for v in schedule["vehicle"]],
    )
    requested = {v for v, t in run.roles.requested.items() if t >= warm * step}
    every = result.every
    changed = set(every.loc[every["lc"], "vehicle"])
    result.summary.update(
        {
            "lc_share_demand": scenario.demand.lc_share,  # None: free demand
            # mainline LC vehicles asked to change in the measured period, and how many did
            "lc_requests": len(requested),
            "lc_requests_changed": len(requested & changed),
        }
    )
    result.summary["warn_rate_per_ego_step"] = (
        counts["ego_steps_warned"] / counts["ego_steps"] if counts["ego_steps"] else 0.0
    )
    result.summary["warn_front_share"] = (
        counts["ego_steps_warned_front"] / counts["ego_steps_warned"] if counts["ego_steps_warned"] else 0.5
    )
    result.summary.update(delay_counts)
    result.summary.update({f"wall_{k}": round(v, 2) for k, v in wall.items()})
    if ssm_check:
        result.ssm_check = drac_cross_check(
            result.per_vehicle, ssm_follower_drac(ssm_file, t_start=warm * step), cfg.ssm_drac_threshold
        )
    return result


#: reaction times of the paper (s): the shares of warned conflicts with at least this lead
REACTION_TIMES_S = (1.3, 1.7)


def closed_loop_warning_measures(
    warned: pd.DataFrame, egos: set, onsets: pd.Series, step_s: float, window_s: float
) -> dict:
    """The cell's warnings as the offline table scores them (issue 27 item 7): warning
    episodes (consecutive warned ego-steps) per warned ego — flicker —, and for the egos' own
    conflicts (first min-TTC onset in the measured period) whether a warning episode began in
    the ``window_s`` before, and how long before (lead). A share or median of nothing is None
    (JSON null: strict JSON has no NaN, and NaN != NaN breaks a rerun's comparison)."""
    episodes = warning_episodes(warned, step_s)
    leads = warning_leads(episodes, onsets, egos, window_s)
    warned_egos = episodes["vehicle"].nunique()
    lead = leads["lead_s"].dropna()
    out = {
        "egos": len(egos),
        "warned_egos": int(warned_egos),
        "warning_episodes": len(episodes),
        "warning_episodes_per_warned_ego": len(episodes) / warned_egos if warned_egos else 0.0,
        "ego_conflicts": len(leads),
        "ego_conflicts_warned_share": float(leads["lead_s"].notna().mean()) if len(leads) else None,
        "warning_lead_s_median": float(lead.median()) if len(lead) else None,
    }
    for r in REACTION_TIMES_S:
        key = f"warning_lead_share_ge_{threshold_key(r)}s"
        out[key] = float((lead >= r).mean()) if len(lead) else None
    return out


def reaction_delay_counts(delays, t_start: float) -> dict[str, int]:
    """The measured reaction delays by stimulus, how many took the warned reaction time, and how
    many a looming collision ended early."""
    if delays is None:
        return {
            "reaction_delays_brake": 0,
            "reaction_delays_cut_in": 0,
            "reaction_delays_warned": 0,
            "reaction_delays_released": 0,
        }
    measured = [o for o in delays.onsets if o[0] >= t_start]
    return {
        "reaction_delays_brake": sum(o[2] == "brake" for o in measured),
        "reaction_delays_cut_in": sum(o[2] == "cut_in" for o in measured),
        "reaction_delays_warned": sum(o[3] == delays.warned_s for o in measured),
        "reaction_delays_released": sum(t >= t_start for t in delays.releases),
    }


def summarize_run(
    states: pd.DataFrame,
    counters: dict,
    scenario: ScenarioConfig,
    sim: SimConfig,
    cfg: ClosedLoopConfig,
    n_warn: dict,
    reactions: pd.DataFrame,
    t_start: float,
    equip_draw: dict,
) -> ClosedLoopResult:
    """Metrics of one run from its measured states (``inside``: within the analysis segment)."""
    t_end = t_start + cfg.measured_min * 60
    flow = throughput(states, scenario.segment_length, t_start, t_end)
    states = states[states["inside"]].sort_values(["vehicle", "time"], ignore_index=True)
    key = pd.factorize(states["vehicle"])[0]
    cross = lane_crossings(key, states["lane"].to_numpy(), round(1.0 / sim.step_length))
    lc_vehicles = np.unique(states["vehicle"].to_numpy()[cross["row"].to_numpy()])
    # every vehicle on the segment: Table 3's primary population is fixed before treatment
    # (from the no-warning run) and measured in every method's run, LC or not there
    leaders = leader_drac(states, cfg.min_lateral_overlap_m, cfg.mdrac_prt_s)
    every = per_vehicle_metrics(
        states, None, sim.step_length, cfg.jerk_window_s, cfg.min_lateral_overlap_m, leaders=leaders
    )
    every["min_pet"] = every["vehicle"].map(lane_change_pet(states, cross))  # NaN: no lane change
    eq = states.groupby("vehicle")["equipped"].first()
    every["equipped"] = every["vehicle"].map(eq)
    every["lc"] = every["vehicle"].isin(lc_vehicles)
    every["origin"] = every["vehicle"].map(origin_kind)
    # the equipment draw: equipped at penetration p iff equip_draw < p (any p, same seed)
    every["equip_draw"] = every["vehicle"].map(equip_draw)
    every["reactions"] = every["vehicle"].map(n_warn).fillna(0).astype(int)
    per_vehicle = every[every["lc"]]
    per_minute = merge_area_traffic(
        states.assign(
            track_id=key, frame_id=np.round((states["time"] - t_start) / sim.step_length).astype(int)
        ),
        scenario,
    )
    n_vehicles = states["vehicle"].nunique()
    summary = {
        "throughput": flow,
        "vehicles": int(n_vehicles),
        "lc_vehicles": int(len(lc_vehicles)),
        "equipped_share": float(eq.mean()) if len(eq) else 0.0,
        # the paper's penetration: equipped LC vehicles among all vehicles
        "equipped_lc_share": float(per_vehicle["equipped"].sum() / max(n_vehicles, 1)),
        "reactions": int(sum(n_warn.values())),
        "warned_vehicles": int(len(n_warn)),
        "reactions_speed": int((reactions["kind"] == "speed").sum()),
        "reactions_response_time": int((reactions["kind"] == "response_time").sum()),
        # rear warnings whose acceleration found no room ahead (capped to 0, nothing commanded)
        "reactions_accel_no_room": int(((reactions["accel_drawn"] > 0) & (reactions["accel"] <= 0)).sum()),
        "max_drac_mean": float(per_vehicle["max_drac"].mean()),
        **{
            f"max_drac{role}_share_above_{threshold_key(thr)}": float((per_vehicle[col] > thr).mean())
            for role, col in (("", "max_drac"), ("_as_leader", "max_drac_as_leader"))
            for thr in cfg.drac_thresholds
        },
        # the conflict tail per LC vehicle: min TTC (as follower or as leader) below each level
        **{
            f"min_ttc_share_below_{threshold_key(level)}": float(
                (np.minimum(per_vehicle["min_ttc"], per_vehicle["min_ttc_as_leader"]) < level).mean()
            )
            for level in cfg.ttc_levels_s
        },
        **{
            f"max_mdrac_share_above_{threshold_key(thr)}": float(
                (np.maximum(per_vehicle["max_mdrac"], per_vehicle["max_mdrac_as_leader"]) > thr).mean()
            )
            for thr in cfg.drac_thresholds
        },
        **{
            f"min_pet_share_below_{threshold_key(level)}": float((per_vehicle["min_pet"] < level).mean())
            for level in cfg.pet_levels_s
        },
        "box_overlap_vehicles": int((per_vehicle["box_overlap_steps"] > 0).sum()),
        "max_jerk_mean": float(per_vehicle["max_jerk"].mean()),
        "max_decel_mean": float(per_vehicle["max_decel"].mean()),
        "mean_speed_merge_area_mps": float(per_minute["mean_speed_mps"].mean()),
        "max_minute_speed_merge_area_mps": float(per_minute["mean_speed_mps"].max()),
        "mean_density_merge_area_veh_per_km_lane": float(per_minute["density_veh_per_km_lane"].mean()),
        # a deadlock's trace: a queue stands for tens of seconds, a deadlock until a teleport
        "longest_standstill_s": longest_standstill(states, sim.step_length),
        **counters,
        "seed": sim.seed,
        "penetration": sim.penetration,
        "measured_min": float(cfg.measured_min),  # the period throughput counts (Table 3's header)
        "measured_from_s": float(t_start),
    }
    onsets = conflict_onsets(leaders, cfg.ttc_levels_s[0], t_start)
    return ClosedLoopResult(summary, per_vehicle, per_minute, reactions, every=every, conflict_onsets=onsets)
