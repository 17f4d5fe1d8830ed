"""Typed, validated configuration of the SUMO on-ramp scenario and of a simulation run.

The YAML files in ``conf/scenario`` and ``conf/sim`` are the source of truth; these
dataclasses give them types and check them *before* SUMO starts, so that a bad value
fails in milliseconds with a message naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from lcew.errors import ConfigError

#: Car-following models of SUMO the scenario accepts (names as SUMO spells them).
CAR_FOLLOWING_MODELS = ("W99", "IDM", "Krauss", "EIDM", "ACC", "CACC", "Wiedemann")
LANE_CHANGE_MODELS = ("SL2015", "LC2013")
#: how the paper's response time is carried out (DriverConfig)
RESPONSE_MODELS = ("delay", "headway")


def _positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    if value is None or value != value or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(name, f"must be {bound}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class BottleneckConfig:
    """The edge past the analysis segment: at mainline speed inert (the merge is the active
    bottleneck), slower a downstream bottleneck."""

    length: float
    speed: float
    lanes: int

    def __post_init__(self) -> None:
        _positive("scenario.bottleneck.length", self.length)
        _positive("scenario.bottleneck.speed", self.speed)
        _positive("scenario.bottleneck.lanes", self.lanes)


@dataclass(frozen=True, kw_only=True)
class DemandConfig:
    mainline_veh_h: float
    ramp_veh_h: float
    #: "poisson" (exponential headways, seeded) or "uniform" (fixed headways)
    arrivals: str
    #: the demand's composition. None: free -- the two flows above, every driver changes lanes
    #: at will (the recording). A share p: the paper's penetration as demand (Table 3's footnote:
    #: equipped LC vehicles / all vehicles), LC vehicles being ramp merges and mainline drivers
    #: asked to change to the other mainline lane at a drawn point of ``lc_window_m``; every
    #: other mainline driver keeps its lane (:mod:`lcew.simulation.lc_demand`). How p sets the
    #: LC vehicles, ``lc_ramp_fraction``:
    #:
    #: * None: both flows at their demand, mainline LC vehicles a share p of *all* vehicles (at
    #:   most the whole mainline) -- the ramp merges as it does at the site in every row, LC
    #:   demand rises with p, and a share p / (LC share) of the LC vehicles carries the warner
    #:   (equipped / all = p);
    #: * a fraction f: the same total veh/h, of which a share p are LC vehicles, f of them ramp
    #:   merges -- every LC vehicle carries the warner, and at 5 % the ramp carries 5 % x f of
    #:   the demand (docs/decisions.md, "The penetration rows' composition")
    lc_share: float | None
    lc_ramp_fraction: float | None
    lc_window_m: tuple[float, float]  # x range where a mainline LC vehicle is asked to change
    lc_request_s: float  # how long that request stands (SUMO changes when the gap allows)

    def __post_init__(self) -> None:
        _positive("scenario.demand.mainline_veh_h", self.mainline_veh_h, allow_zero=True)
        _positive("scenario.demand.ramp_veh_h", self.ramp_veh_h, allow_zero=True)
        if self.mainline_veh_h + self.ramp_veh_h <= 0:
            raise ConfigError("scenario.demand", "total demand must be > 0 veh/h")
        s = self.lc_share
        if s is not None and (s != s or not 0.0 <= s <= 1.0):
            raise ConfigError("scenario.demand.lc_share", f"must be null or lie in [0, 1], got {s!r}")
        f = self.lc_ramp_fraction
        if f is not None and (f != f or not 0.0 <= f <= 1.0):
            raise ConfigError("scenario.demand.lc_ramp_fraction", f"must be null or lie in [0, 1], got {f!r}")
        lo_hi = tuple(self.lc_window_m)
        if len(lo_hi) != 2 or not 0.0 <= lo_hi[0] <= lo_hi[1]:
            raise ConfigError(
                "scenario.demand.lc_window_m", f"must be [low, high] with 0 <= low <= high, got {list(lo_hi)}"
            )
        _positive("scenario.demand.lc_request_s", self.lc_request_s)
        # (this check once sat after rates()'s return, unreachable: a misspelt value ran as
        # uniform arrivals, demand_schedule's else branch)
        if self.arrivals not in ("poisson", "uniform"):
            raise ConfigError(
                "scenario.demand.arrivals", f"must be 'poisson' or 'uniform', got {self.arrivals!r}"
            )

    def rates(self) -> tuple[float, float, float]:
        """(mainline veh/h, ramp veh/h, share of mainline vehicles that are LC vehicles)."""
        if self.lc_share is None:
            return self.mainline_veh_h, self.ramp_veh_h, float("nan")
        total = self.mainline_veh_h + self.ramp_veh_h
        if self.lc_ramp_fraction is None:
            # p of all vehicles; beyond the mainline's share of the demand, all of the mainline
            main = self.mainline_veh_h
            return main, self.ramp_veh_h, (min(1.0, self.lc_share * total / main) if main > 0 else 0.0)
        lc = self.lc_share * total
        ramp = lc * self.lc_ramp_fraction
        main = total - ramp
        return main, ramp, ((lc - ramp) / main if main > 0 else 0.0)

    def lc_share_of_all(self) -> float:
        """The expected share of LC vehicles (ramp merges and mainline changers) among all
        vehicles under an LC share; NaN under free demand."""
        if self.lc_share is None:
            return float("nan")
        main, ramp, change = self.rates()
        return (ramp + change * main) / (main + ramp)


@dataclass(frozen=True, kw_only=True)
class DriverConfig:
    """One passenger-car population and how the paper's *response time* (1.7 s without a
    warning, 1.3 s with one) is carried out, ``response``:

    * ``delay`` (default): a perception–reaction time, :mod:`lcew.simulation.reaction_time` —
      after a stimulus (the leader brakes, a vehicle cuts in) a driver goes on as before for
      ``reaction_time_unwarned`` s, a warned one for ``reaction_time_warned`` s;
    * ``headway``: the earlier reading, a warned driver's vType with the W99 desired time gap
      ``cc1 = headway_warned`` instead of ``headway_unwarned`` — a capacity knob, not a faster
      reaction (docs/decisions.md, "Reaction time"); kept to compare with.

    ``headway_unwarned`` is every driver's W99 ``cc1`` under ``delay``.
    """

    car_following: str
    lane_changing: str
    length: float
    width: float
    min_gap: float  # W99 cc0 (standstill distance)
    accel: float
    decel: float
    emergency_decel: float
    max_speed: float
    speed_factor: str
    headway_unwarned: float  # W99 cc1 [s]
    headway_warned: float  # the warned vType's cc1 under response=headway
    response: str  # delay | headway
    reaction_time_unwarned: float  # s, response=delay
    reaction_time_warned: float
    reaction_stimulus_decel: float  # m/s^2: a leader braking harder than this is a stimulus
    reaction_look_ahead_m: float  # leaders farther away are no stimulus
    reaction_release_ttc_s: float  # a looming collision (TTC below this, or gap < min_gap) ends a delay
    #: gap acceptance with error (SL2015 divides the gaps it requires by lcAssertive): each
    #: driver's lcAssertive is drawn lognormal, median ``lc_assertive_median``, log-sd
    #: ``lc_assertive_log_sd`` (0: every driver the median) -- some accept gaps too small,
    #: some wait for too large ones; lcImpatience / lcTimeToImpatience in vtype_attributes
    #: let a blocked driver's acceptance grow while it waits
    lc_assertive_median: float
    lc_assertive_log_sd: float
    #: further vType attributes passed to SUMO verbatim (W99 cc2..cc9, lcSpeedGain, ...)
    vtype_attributes: Mapping[str, Any]

    def __post_init__(self) -> None:
        if self.car_following not in CAR_FOLLOWING_MODELS:
            raise ConfigError(
                "scenario.drivers.car_following",
                f"unknown car-following model {self.car_following!r}; "
                f"known: {', '.join(CAR_FOLLOWING_MODELS)}",
            )
        if self.lane_changing not in LANE_CHANGE_MODELS:
            raise ConfigError(
                "scenario.drivers.lane_changing",
                f"unknown lane-change model {self.lane_changing!r}; known: {', '.join(LANE_CHANGE_MODELS)}",
            )
        for name in (
            "length",
            "width",
            "accel",
            "decel",
            "emergency_decel",
            "max_speed",
            "headway_unwarned",
            "headway_warned",
            "reaction_time_unwarned",
            "reaction_time_warned",
            "reaction_stimulus_decel",
            "reaction_look_ahead_m",
            "reaction_release_ttc_s",
            "lc_assertive_median",
        ):
            _positive(f"scenario.drivers.{name}", getattr(self, name))
        _positive("scenario.drivers.min_gap", self.min_gap, allow_zero=True)
        _positive("scenario.drivers.lc_assertive_log_sd", self.lc_assertive_log_sd, allow_zero=True)
        if "lcAssertive" in self.vtype_attributes:
            raise ConfigError(
                "scenario.drivers.vtype_attributes.lcAssertive",
                "is drawn per driver: set lc_assertive_median (and lc_assertive_log_sd 0 for one value)",
            )
        if self.response not in RESPONSE_MODELS:
            raise ConfigError(
                "scenario.drivers.response",
                f"must be one of {', '.join(RESPONSE_MODELS)}, got {self.response!r}",
            )
        if self.emergency_decel < self.decel:
            raise ConfigError("scenario.drivers.emergency_decel", "must be >= decel")


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    """Geometry of the on-ramp merge (docs/decisions.md, "SUMO").

    Mainline along +x, its left (median) border on y = 0; lanes spread to the right.
    The analysis segment is x in [0, segment_length]; a lead-in upstream and the
    bottleneck downstream lie outside it and are never recorded.
    """

    name: str
    lane_width: float
    upstream_length: float
    mainline_lanes: int
    ramp_lanes: int
    downstream_lanes: int
    merge_start: float
    merge_end: float
    segment_length: float
    ramp_length: float
    ramp_offset: float  # lateral distance of the ramp's start from the mainline
    exit_length: float
    mainline_speed: float
    ramp_speed: float
    bottleneck: BottleneckConfig
    demand: DemandConfig
    drivers: DriverConfig

    def __post_init__(self) -> None:
        if self.demand.lc_window_m[1] > self.segment_length:
            raise ConfigError(
                "scenario.demand.lc_window_m", "must lie within the segment [0, segment_length]"
            )
        for name in (
            "lane_width",
            "upstream_length",
            "merge_start",
            "segment_length",
            "ramp_length",
            "ramp_offset",
            "exit_length",
            "mainline_speed",
            "ramp_speed",
        ):
            _positive(f"scenario.{name}", getattr(self, name))
        for name in ("mainline_lanes", "ramp_lanes", "downstream_lanes"):
            _positive(f"scenario.{name}", getattr(self, name))
        if not self.merge_start < self.merge_end < self.segment_length:
            raise ConfigError(
                "scenario.merge_end",
                "need merge_start < merge_end < segment_length, got "
                f"{self.merge_start}, {self.merge_end}, {self.segment_length}",
            )
        if self.downstream_lanes > self.mainline_lanes + self.ramp_lanes:
            raise ConfigError("scenario.downstream_lanes", "cannot exceed mainline_lanes + ramp_lanes")
        if self.downstream_lanes < self.mainline_lanes:
            raise ConfigError("scenario.downstream_lanes", "cannot be below mainline_lanes")

    @property
    def merge_lanes(self) -> int:
        return self.mainline_lanes + self.ramp_lanes


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """How one SUMO run is stepped (shared by `record` and `simulate`)."""

    seed: int
    step_length: float
    lateral_resolution: float  # SL2015 needs a sublane resolution
    warmup_min: float
    time_to_teleport: float
    #: 0 counts only physical overlap as a collision (SUMO's default 1 counts minGap too)
    collision_mingap_factor: float
    #: share of vehicles carrying the warner (0 for the naturalistic recording)
    penetration: float

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("sim.seed", f"must be a non-negative integer, got {self.seed!r}")
        _positive("sim.step_length", self.step_length)
        _positive("sim.lateral_resolution", self.lateral_resolution)
        _positive("sim.warmup_min", self.warmup_min, allow_zero=True)
        _positive("sim.time_to_teleport", self.time_to_teleport, allow_zero=True)
        _positive("sim.collision_mingap_factor", self.collision_mingap_factor, allow_zero=True)
        p = self.penetration
        if p is None or p != p or not 0.0 <= p <= 1.0:
            raise ConfigError("sim.penetration", f"must lie in [0, 1], got {p!r}")
