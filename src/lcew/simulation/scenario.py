"""The SUMO on-ramp merge scenario: network, vehicle types and demand, from config.

One module owns the scenario; the `record` stage and the closed-loop `simulate` stage
both build their runs with :func:`build_scenario`.

Layout (x = distance along the mainline, median border on y = 0, lanes to the right)::

    main_in   [-upstream, 0]              mainline_lanes   lead-in, not recorded
    main_up   [0, merge_start]            mainline_lanes
    ramp      joins at merge_start        ramp_lanes       solid line between its lanes
    merge     [merge_start, merge_end]    mainline + ramp  outer ramp lane has no successor
    main_down [merge_end, segment_length] downstream_lanes the rightmost merge lanes end there
    bottleneck, exit                      outside the segment; inert at mainline speed (the
                                          merge is the active bottleneck), slow if configured

Lane indices are SUMO's (0 = rightmost) inside SUMO; every lcew table uses the
*lane counted from the median* instead, which is the same number on every edge.
"""

from __future__ import annotations

import logging
import subprocess
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd

from lcew.errors import SimulationError
from lcew.simulation.config import ScenarioConfig

log = logging.getLogger(__name__)

#: Vehicle type ids: drivers without a warning, and after one (shorter W99 headway).
VTYPE_UNWARNED = "car"
VTYPE_WARNED = "car_warned"
#: Flow ids; SUMO names vehicles "<flow>.<n>", which is how a vehicle's origin is known.
FLOW_MAINLINE = "main"
FLOW_RAMP = "ramp"
#: Edges that lie inside the analysis segment.
SEGMENT_EDGES = ("main_up", "ramp", "merge", "main_down")


@dataclass(frozen=True)
class ScenarioFiles:
    net: Path
    routes: Path
    directory: Path
    #: the demand written to ``routes`` (:func:`demand_schedule`): what SumoRun applies at
    #: each departure (gap acceptance, a kept lane) and along the way (a requested change)
    schedule: pd.DataFrame | None = None


def _sumo_binary(name: str) -> str:
    # `import sumo` (eclipse-sumo) first, so SUMO_HOME points at the full tree (docs/decisions.md, "SUMO")
    import sumo  # noqa: F401
    import sumolib

    return sumolib.checkBinary(name)


def ramp_shape(cfg: ScenarioConfig) -> list[tuple[float, float]]:
    """Left border of the ramp: a straight approach that turns parallel before the merge."""
    y_join = -cfg.mainline_lanes * cfg.lane_width
    x_join = cfg.merge_start
    parallel = min(40.0, 0.3 * cfg.ramp_length)
    approach = cfg.ramp_length - parallel
    x0 = x_join - parallel - (approach**2 - cfg.ramp_offset**2) ** 0.5
    return [(x0, y_join - cfg.ramp_offset), (x_join - parallel, y_join), (x_join, y_join)]


def _nodes_xml(cfg: ScenarioConfig) -> str:
    ramp_start = ramp_shape(cfg)[0]
    bn_end = cfg.segment_length + cfg.bottleneck.length
    nodes = [
        ("main_in", -cfg.upstream_length, 0.0),
        ("seg_start", 0.0, 0.0),
        ("merge_start", cfg.merge_start, 0.0),
        ("merge_end", cfg.merge_end, 0.0),
        ("seg_end", cfg.segment_length, 0.0),
        ("bottleneck_end", bn_end, 0.0),
        ("net_end", bn_end + cfg.exit_length, 0.0),
        ("ramp_start", ramp_start[0], ramp_start[1]),
    ]
    rows = "\n".join(f'  <node id="{i}" x="{x:.3f}" y="{y:.3f}" type="priority"/>' for i, x, y in nodes)
    return f"<nodes>\n{rows}\n</nodes>\n"


def _edges_xml(cfg: ScenarioConfig) -> str:
    w = cfg.lane_width
    dl = cfg.downstream_lanes
    shape = " ".join(f"{x:.3f},{y:.3f}" for x, y in ramp_shape(cfg))

    def edge(eid, a, b, lanes, speed, extra="", body=""):
        return (
            f'  <edge id="{eid}" from="{a}" to="{b}" numLanes="{lanes}" speed="{speed:.3f}" '
            f'width="{w:.3f}" spreadType="right"{extra}>{body}</edge>'
        )

    # A solid line between the ramp lanes: passenger cars may not cross it (docs/decisions.md: without it
    # SL2015 moves every outer-lane vehicle over at insertion and nobody merges in the merge area).
    ramp_lanes = "".join(
        f'<lane index="{i}" changeLeft="authority" changeRight="authority"/>' for i in range(cfg.ramp_lanes)
    )
    rows = [
        edge("main_in", "main_in", "seg_start", cfg.mainline_lanes, cfg.mainline_speed),
        edge("main_up", "seg_start", "merge_start", cfg.mainline_lanes, cfg.mainline_speed),
        edge(
            "ramp",
            "ramp_start",
            "merge_start",
            cfg.ramp_lanes,
            cfg.ramp_speed,
            f' shape="{shape}"',
            ramp_lanes,
        ),
        edge("merge", "merge_start", "merge_end", cfg.merge_lanes, cfg.mainline_speed),
        edge("main_down", "merge_end", "seg_end", dl, cfg.mainline_speed),
        edge("bottleneck", "seg_end", "bottleneck_end", cfg.bottleneck.lanes, cfg.bottleneck.speed),
        edge("exit", "bottleneck_end", "net_end", cfg.bottleneck.lanes, cfg.mainline_speed),
    ]
    return "<edges>\n" + "\n".join(rows) + "\n</edges>\n"


def _connections_xml(cfg: ScenarioConfig) -> str:
    conns = []
    r, m, dl = cfg.ramp_lanes, cfg.mainline_lanes, cfg.downstream_lanes
    conns += [("main_in", i, "main_up", i) for i in range(m)]
    conns += [("main_up", i, "merge", r + i) for i in range(m)]
    conns += [("ramp", i, "merge", i) for i in range(r)]
    # the rightmost (merge_lanes - downstream_lanes) lanes end: mandatory merge
    drop = cfg.merge_lanes - dl
    conns += [("merge", drop + i, "main_down", i) for i in range(dl)]
    bl = cfg.bottleneck.lanes
    conns += [("main_down", dl - bl + i if dl >= bl else min(i, dl - 1), "bottleneck", i) for i in range(bl)]
    conns += [("bottleneck", i, "exit", i) for i in range(bl)]
    rows = "\n".join(
        f'  <connection from="{a}" to="{b}" fromLane="{fa}" toLane="{tb}"/>' for a, fa, b, tb in conns
    )
    return f"<connections>\n{rows}\n</connections>\n"


def _vtype_xml(cfg: ScenarioConfig, vtype_id: str, headway: float) -> str:
    d = cfg.drivers
    attrs = {
        "id": vtype_id,
        "vClass": "passenger",
        "length": d.length,
        "width": d.width,
        "minGap": d.min_gap,
        "accel": d.accel,
        "decel": d.decel,
        "emergencyDecel": d.emergency_decel,
        "maxSpeed": d.max_speed,
        "speedFactor": d.speed_factor,
        "carFollowModel": d.car_following,
        "laneChangeModel": d.lane_changing,
    }
    if d.car_following == "W99":
        attrs["cc1"] = headway
    else:  # other models read the headway from tau
        attrs["tau"] = headway
    attrs.update(d.vtype_attributes)
    body = " ".join(f"{k}={quoteattr(str(v))}" for k, v in attrs.items())
    return f"  <vType {body}/>"


def _draw_speed_factor(spec: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """SUMO's speedFactor spec (a number, or ``normc(mean, dev, min, max)``: a normal
    truncated by redrawing, as SUMO does) drawn for ``n`` vehicles."""
    spec = str(spec).replace(" ", "")
    if not spec.startswith("normc("):
        return np.full(n, float(spec))
    mean, dev, lo, hi = (float(v) for v in spec[len("normc(") : -1].split(","))
    out = rng.normal(mean, dev, n)
    bad = (out < lo) | (out > hi)
    while bad.any():
        out[bad] = rng.normal(mean, dev, int(bad.sum()))
        bad = (out < lo) | (out > hi)
    return out


#: a vehicle's part in the demand (the ``role`` column of :func:`demand_schedule`)
ROLE_FREE = "free"  # free demand: changes lanes at will
ROLE_MERGE = "merge"  # a ramp vehicle under an LC share: must merge
ROLE_CHANGE = "change"  # a mainline LC vehicle: asked to change lanes at lc_at_m
ROLE_KEEP = "keep"  # a mainline vehicle under an LC share that keeps its lane


def demand_schedule(cfg: ScenarioConfig, end_s: float, seed: int) -> pd.DataFrame:
    """Every vehicle to insert: ``vehicle, depart_s, edge, lane, speed_factor, lc_assertive,
    role, lc_at_m``, drawn from ``seed`` alone (numpy, not SUMO's RNG), so that every run of a
    seed — whatever its warner does — gets the same demand: the same vehicles, departure times,
    lanes and drivers. (SUMO's own flows draw from the simulation's RNG, whose stream shifts
    once reactions change the traffic: the insertions of two methods of one seed then diverge.)

    ``lc_assertive`` is the driver's gap acceptance (SL2015, :class:`DriverConfig`); ``role``
    and ``lc_at_m`` (the x where a mainline LC vehicle is asked to change, else NaN) the
    demand's composition (``demand.lc_share``)."""
    dem, d = cfg.demand, cfg.drivers
    mainline_veh_h, ramp_veh_h, change_share = dem.rates()
    rng = np.random.default_rng([seed, 0xDE3A])
    # the drivers' gap acceptance and the roles from a stream of their own: the arrivals
    # and speed factors of a seed stay what they are whatever these settings
    driver_rng = np.random.default_rng([seed, 0x1CA5])
    parts = []
    for prefix, edge, lanes, rate in (
        (FLOW_MAINLINE, "main_in", cfg.mainline_lanes, mainline_veh_h),
        (FLOW_RAMP, "ramp", cfg.ramp_lanes, ramp_veh_h),
    ):
        if rate <= 0:
            continue
        headway = 3600.0 / rate
        if dem.arrivals == "poisson":
            gaps = rng.exponential(headway, int(end_s / headway * 1.5) + 50)
            t = np.cumsum(gaps)
        else:
            t = np.arange(0.0, end_s, headway)
        t = t[t < end_s]
        n = len(t)
        assertive = d.lc_assertive_median * np.exp(d.lc_assertive_log_sd * driver_rng.standard_normal(n))
        lc_at = np.full(n, np.nan)
        if dem.lc_share is None:
            role = np.full(n, ROLE_FREE, dtype=object)
        elif prefix == FLOW_RAMP:
            role = np.full(n, ROLE_MERGE, dtype=object)
        else:
            changes = driver_rng.random(n) < change_share
            role = np.where(changes, ROLE_CHANGE, ROLE_KEEP).astype(object)
            lc_at[changes] = driver_rng.uniform(*dem.lc_window_m, int(changes.sum()))
        parts.append(
            pd.DataFrame(
                {
                    "vehicle": [f"{prefix}.{k}" for k in range(n)],
                    "depart_s": np.round(t, 1),
                    "edge": edge,
                    "lane": rng.integers(0, lanes, n),
                    "speed_factor": np.round(_draw_speed_factor(d.speed_factor, rng, n), 4),
                    "lc_assertive": np.round(assertive, 4),
                    "role": role,
                    "lc_at_m": np.round(lc_at, 1),
                }
            )
        )
    return pd.concat(parts, ignore_index=True).sort_values(["depart_s", "vehicle"], ignore_index=True)


def _routes_xml(cfg: ScenarioConfig, schedule: pd.DataFrame) -> str:
    rows = [
        _vtype_xml(cfg, VTYPE_UNWARNED, cfg.drivers.headway_unwarned),
        # under response=delay a warning shortens the reaction time, not the headway
        _vtype_xml(
            cfg,
            VTYPE_WARNED,
            cfg.drivers.headway_warned if cfg.drivers.response == "headway" else cfg.drivers.headway_unwarned,
        ),
    ]
    for v in schedule.itertuples():
        rows.append(
            f'  <trip id="{v.vehicle}" type="{VTYPE_UNWARNED}" depart="{v.depart_s:.1f}" '
            f'from="{v.edge}" to="exit" departLane="{v.lane}" departSpeed="max" '
            f'departPos="base" speedFactor="{v.speed_factor:.4f}"/>'
        )
    return "<routes>\n" + "\n".join(rows) + "\n</routes>\n"


def build_scenario(cfg: ScenarioConfig, directory: Path, *, end_s: float, seed: int) -> ScenarioFiles:
    """Write the plain XML, build the network with the wheel's netconvert, write the routes
    (the demand of ``seed``, :func:`demand_schedule`).

    ``end_s`` is when insertions stop (the run loop decides when to stop: `--end` is ignored
    under libsumo).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "merge.nod.xml").write_text(_nodes_xml(cfg))
    (directory / "merge.edg.xml").write_text(_edges_xml(cfg))
    (directory / "merge.con.xml").write_text(_connections_xml(cfg))
    net = directory / "merge.net.xml"
    cmd = [
        _sumo_binary("netconvert"),
        "--node-files",
        str(directory / "merge.nod.xml"),
        "--edge-files",
        str(directory / "merge.edg.xml"),
        "--connection-files",
        str(directory / "merge.con.xml"),
        "--output-file",
        str(net),
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",  # keep x = distance along the mainline
        "--geometry.avoid-overlap",
        "false",
        "--junctions.join",
        "false",
        "--no-warnings",
        "true",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0 or not net.exists():
        raise SimulationError(f"netconvert failed ({result.returncode}): {result.stderr.strip()}")
    routes = directory / "merge.rou.xml"
    schedule = demand_schedule(cfg, end_s, seed)
    routes.write_text(_routes_xml(cfg, schedule))
    log.info("built scenario network %s", net)
    return ScenarioFiles(net=net, routes=routes, directory=directory, schedule=schedule)
