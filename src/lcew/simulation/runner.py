"""Stepping one SUMO run in-process through libsumo, with per-step vehicle states as arrays.

One libsumo instance lives per process (docs/decisions.md, "SUMO"); parallel runs need processes.
:class:`SumoRun` owns start/stop, subscriptions and the safety counters (collisions,
teleports, emergency brakes) that no run may leave unreported.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.errors import SimulationError
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.lc_demand import DemandRoles
from lcew.simulation.reaction_time import ReactionDelays, leader_of
from lcew.simulation.scenario import ScenarioFiles
from lcew.simulation.traffic import lane_from_median

log = logging.getLogger(__name__)


@dataclass
class StepStates:
    """States of every vehicle in the network after one step (rows aligned with ``ids``).

    ``x``, ``y`` are the vehicle *centre* (SUMO reports the front bumper); ``psi`` is the
    heading in radians, counter-clockwise from +x (SUMO: degrees clockwise from north).
    """

    time: float
    ids: list[str]
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    psi: np.ndarray
    accel: np.ndarray
    length: np.ndarray
    width: np.ndarray
    leaders: list[tuple[str, float]]  # (leader id or "", gap in m) within the look-ahead
    signals: np.ndarray  # SUMO's signal bits (1: right blinker, 2: left blinker, 8: brake light)
    speed_lat: np.ndarray  # lateral speed relative to the lane (SL2015), m/s


@dataclass
class SafetyCounters:
    collisions: int = 0  # distinct colliding pairs
    teleports: int = 0
    emergency_brakes: int = 0  # onsets of braking at emergencyDecel (SUMO's warning)
    hard_brakes: int = 0  # onsets of braking beyond the comfortable `decel`
    _colliding_pairs: set = field(default_factory=set, repr=False)
    _braking_emergency: set = field(default_factory=set, repr=False)
    _braking_hard: set = field(default_factory=set, repr=False)

    def as_dict(self) -> dict[str, int]:
        return {
            "collisions": self.collisions,
            "teleports": self.teleports,
            "emergency_brakes": self.emergency_brakes,
            "hard_brakes": self.hard_brakes,
        }


def sumo_command(files: ScenarioFiles, sim: SimConfig, *, extra: list[str] | None = None) -> list[str]:
    return [
        "sumo",
        "-n",
        str(files.net),
        "-r",
        str(files.routes),
        "--step-length",
        f"{sim.step_length}",
        "--lateral-resolution",
        f"{sim.lateral_resolution}",
        "--seed",
        str(sim.seed),
        "--time-to-teleport",
        f"{sim.time_to_teleport}",
        "--collision.action",
        "warn",
        "--collision.mingap-factor",
        f"{sim.collision_mingap_factor}",
        "--collision.check-junctions",
        "true",
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
        "--duration-log.disable",
        "true",
        "--log",
        str(Path(files.directory) / "sumo.log"),
        *(extra or []),
    ]


def departed_by(schedule: pd.DataFrame, t: float) -> pd.DataFrame:
    """The rows of a demand schedule whose departure is at or before ``t`` (s; a step's float
    time: 1e-9 of slack), the demand "due" by then."""
    return schedule.loc[schedule["depart_s"] <= t + 1e-9]


class SumoRun:
    """Context manager around one libsumo simulation.

    >>> with SumoRun(files, scenario, sim) as run:          # doctest: +SKIP
    ...     while run.time < end_s:
    ...         states = run.step()
    """

    _VARS = None  # subscription variable ids, filled on first use

    def __init__(
        self,
        files: ScenarioFiles,
        scenario: ScenarioConfig,
        sim: SimConfig,
        extra_args: list[str] | None = None,
    ):
        self.files, self.scenario, self.sim = files, scenario, sim
        self.extra_args = extra_args
        self.counters = SafetyCounters()
        #: when each vehicle was actually inserted (later than scheduled when its lane was full)
        self.inserted: dict[str, float] = {}
        self._dims: dict[str, tuple[float, float]] = {}
        self._decel = scenario.drivers.decel
        self._emergency_decel = scenario.drivers.emergency_decel
        d = scenario.drivers
        #: the drivers' reaction times (response=delay), None under response=headway
        self.delays = (
            ReactionDelays(
                unwarned_s=d.reaction_time_unwarned,
                warned_s=d.reaction_time_warned,
                stimulus_decel=d.reaction_stimulus_decel,
                look_ahead_m=d.reaction_look_ahead_m,
                release_ttc_s=d.reaction_release_ttc_s,
                release_gap_m=d.min_gap,
            )
            if d.response == "delay"
            else None
        )
        #: vehicles under a commanded warning reaction (no reaction delay is started for them)
        self.busy: set[str] = set()
        #: the demand's gap acceptance and lane-change roles (None: a schedule-less route file)
        self.roles = (
            DemandRoles(
                files.schedule,
                mainline_lanes=scenario.mainline_lanes,
                request_s=scenario.demand.lc_request_s,
            )
            if files.schedule is not None
            else None
        )

    def __enter__(self) -> "SumoRun":
        import libsumo
        import sumo  # noqa: F401  (full SUMO_HOME first, docs/decisions.md)
        import traci.constants as tc

        self.traci = libsumo
        self._vars = (
            tc.VAR_POSITION,
            tc.VAR_SPEED,
            tc.VAR_ANGLE,
            tc.VAR_ACCELERATION,
            tc.VAR_LEADER,
            tc.VAR_SIGNALS,
            tc.VAR_SPEED_LAT,
        )
        self._leader_param = {tc.VAR_LEADER: self.scenario.drivers.reaction_look_ahead_m}
        try:
            libsumo.start(sumo_command(self.files, self.sim, extra=self.extra_args))
        except Exception as exc:  # libsumo raises its own TraCIException
            raise SimulationError(f"SUMO failed to start: {exc}") from exc
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.traci.close()
        except Exception:  # already closed after a SUMO error
            pass

    @property
    def time(self) -> float:
        return self.traci.simulation.getTime()

    def step(self) -> StepStates:
        sumo = self.traci
        try:
            sumo.simulationStep()
        except Exception as exc:
            raise SimulationError(f"SUMO step failed at t={self.time:.1f}s: {exc}") from exc
        now = None
        for vid in sumo.simulation.getDepartedIDList():
            sumo.vehicle.subscribe(vid, self._vars, 0, 2**31, self._leader_param)
            self._dims[vid] = (sumo.vehicle.getLength(vid), sumo.vehicle.getWidth(vid))
            now = self.time if now is None else now
            self.inserted[vid] = round(now, 3)
            if self.roles is not None:
                self.roles.on_depart(sumo, vid)
        for vid in sumo.simulation.getArrivedIDList():
            self._dims.pop(vid, None)
        self._count_safety_events()
        states = self._collect()
        lanes = lane_from_median(states.y, self.scenario.lane_width, self.scenario.merge_lanes)
        if self.roles is not None:
            self.roles.step(sumo, states.time, states.ids, states.x, lanes)
        if self.delays is not None:
            self.delays.step(
                sumo, states.time, states.ids, states.accel, states.leaders, lanes, states.speed, self.busy
            )
        return states

    def unserved_demand(self) -> tuple[int, int]:
        """(vehicles the schedule departs up to now, those of them SUMO has not inserted yet):
        the entry's queue, which no recording of the road shows."""
        if self.files.schedule is None:
            return 0, 0
        due = departed_by(self.files.schedule, self.time)["vehicle"]
        return len(due), int((~due.isin(self.inserted.keys())).sum())

    def _count_safety_events(self) -> None:
        sumo, c = self.traci, self.counters
        c.teleports += sumo.simulation.getStartingTeleportNumber()
        for col in sumo.simulation.getCollisions():
            pair = (col.collider, col.victim)
            if pair not in c._colliding_pairs:
                c._colliding_pairs.add(pair)
                c.collisions += 1

    def _collect(self) -> StepStates:
        import traci.constants as tc

        results = self.traci.vehicle.getAllSubscriptionResults()
        ids = list(results)
        n = len(ids)
        pos = np.empty((n, 2))
        speed = np.empty(n)
        angle = np.empty(n)
        accel = np.empty(n)
        dims = np.empty((n, 2))
        signals = np.empty(n, dtype=np.int64)
        speed_lat = np.empty(n)
        leaders = []
        for i, vid in enumerate(ids):
            r = results[vid]
            pos[i] = r[tc.VAR_POSITION]
            speed[i] = r[tc.VAR_SPEED]
            angle[i] = r[tc.VAR_ANGLE]
            accel[i] = r[tc.VAR_ACCELERATION]
            signals[i] = r[tc.VAR_SIGNALS]
            speed_lat[i] = r[tc.VAR_SPEED_LAT]
            leaders.append(leader_of(r, tc.VAR_LEADER))
            dims[i] = self._dims[vid]
        psi = np.radians(90.0 - angle)
        psi = (psi + math.pi) % (2 * math.pi) - math.pi
        # front bumper -> centre
        cx = pos[:, 0] - np.cos(psi) * dims[:, 0] / 2
        cy = pos[:, 1] - np.sin(psi) * dims[:, 0] / 2
        self._count_brakes(ids, accel)
        return StepStates(
            self.time, ids, cx, cy, speed, psi, accel, dims[:, 0], dims[:, 1], leaders, signals, speed_lat
        )

    def _count_brakes(self, ids: list[str], accel: np.ndarray) -> None:
        c = self.counters
        for limit, active, attr in (
            (self._emergency_decel - 1e-3, c._braking_emergency, "emergency_brakes"),
            (self._decel + 1e-3, c._braking_hard, "hard_brakes"),
        ):
            now = {ids[i] for i in np.flatnonzero(accel <= -limit)}
            setattr(c, attr, getattr(c, attr) + len(now - active))
            active.clear()
            active.update(now)
