"""Calibrate the SUMO scenario to an extracted data set (paper Fig. 12) with Optuna.

A trial is a short recording of the scenario with the trial's parameters (demand, bottleneck
speed, W99 and SL2015 driver parameters; any dotted path into ``ScenarioConfig``), extracted
exactly as the target was (same road frame, LC, ROI and Table 1 code). Its distance to the
target is a weighted sum over features of the 1-D Wasserstein distance between the simulated
and the target distribution, each divided by the target's standard deviation (scale-free):

* ``speed``: per-minute mean speed in the merge area;
* ``density``: per-minute mean density in the merge area (vehicles per km, all lanes);
* ``ttc``: TTC of the LC vehicles with their leaders and followers (Table 1's direct pairs,
  finite and below ``ttc_max_s``);
* ``throughput``: vehicles leaving the observed road per 15 min, as a relative error over
  ``throughput_tolerance``;
* ``inflow``: vehicles entering the observed road per 15 min from each origin (mainline,
  ramp: the map's kind of the lanelet a track starts on), the summed absolute error relative to
  the target's total inflow over ``inflow_tolerance`` -- the counts a traffic engineer takes
  the demand from. Speeds, densities and the outflow at the merge's capacity are the same for
  every mainline / ramp split that fills it, so without the counts the split is left to seed
  noise (the recovery check fitted 1289 veh/h on the ramp for a true 900, 2026-12-24);
* ``headway``: net time headways of vehicles following another in their lane (moving, at most
  ``headway_max_s``), the Wasserstein distance in seconds over ``headway_tolerance_s``. W99's
  desired time gap (cc1) and following band (cc2) compensate in speeds, densities and flows --
  a 40-trial recovery study fitted cc1 2.45 s, cc2 3.1 m for a true 1.7 s, 8 m as well as the
  truth -- but not in the headways: 0.32-0.41 target sds off there against the truth's
  0.04-0.16 at other seeds (docs/decisions.md, "Headways");
* ``table1``: the shares of Table 1's risk classes, the summed absolute error over
  ``share_tolerance``;
* ``unserved``: the share of the trial's demand held back at the entry -- vehicles that reached
  the segment more than ``held_back_s`` after their scheduled departure, or not at all: SUMO's
  insertion queue and a queue on the lead-in or the ramp before the segment alike -- over
  ``unserved_tolerance``. No recording shows it -- a site's tracks are the traffic that was
  served -- so it is a penalty with the target 0, not a distance: near the merge's capacity
  every demand above it gives the same speeds, densities and outflow, and without it the
  recovery check picked 3247 veh/h for a true 1200 (2026-12-24). The insertion queue alone
  misses a surplus SUMO inserts that queues before the segment: at 1309 + 1289 veh/h (cc1 1.78
  s, cc2 4.63 m, cc0 1.5 m), seed 7, 49 vehicles stood at x < 0 against 3-5 at the true
  parameters, with 6 of 345 not inserted (docs/decisions.md, "Held back before the segment").

The target is an extraction (a recording: the user's, or the default data set's for the
parameter-recovery check) or the paper's site (``paper_features``: Table 1's shares and the
≈ 410 vehicles in 15 min of its 5 % row; Fig. 12's speed–density values are not in the text).
A trial records each of its SUMO seeds and averages the distances (one seed's noise would
otherwise pick the winner); the same parameters simulated at other seeds give the noise floor.

Speed and density are known minute by minute while SUMO runs: where they are the step's
whole objective, the trial reports their distance so far after each simulated minute and
Optuna's pruner may stop it (the distance of the first minutes is an unbiased, noisier
estimate of the final one); a step that fits other features too runs every trial to its
end. Trials run in parallel processes (one libsumo each) that share the study's sqlite
storage.
"""

from __future__ import annotations

import copy
import logging
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from lcew.config import from_mapping
from lcew.data.extraction import DataSourceConfig, extract
from lcew.data.lane_changes import LaneChangeConfig
from lcew.data.road import MAINLINE, RAMP
from lcew.data.roi import RISK_CLASSES, RoiConfig, risk_pairs, risk_table
from lcew.data.samples import SampleConfig
from lcew.errors import ConfigError, DataError
from lcew.frames import FPS
from lcew.io import atomic_file, prepare_storage
from lcew.simulation.config import ScenarioConfig
from lcew.simulation.recorder import RecordConfig, run_recording

log = logging.getLogger(__name__)

FEATURES = ("speed", "density", "ttc", "throughput", "inflow", "headway", "table1", "unserved")
#: the features known minute by minute while a trial runs (its partial distance, for pruning)
MINUTE_FEATURES = ("speed", "density")
#: the origins whose inflow the ``inflow`` feature counts (lcew.data.road's lanelet kinds)
ORIGINS = (MAINLINE, RAMP)
TARGET_KINDS = ("extraction", "paper")
#: a feature of a trial that simulated nothing of it (no LC event, no vehicle out)
MISSING_DISTANCE = 10.0


@dataclass(frozen=True)
class Parameter:
    path: str  # dotted path into the scenario config, e.g. "drivers.headway_unwarned"
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not self.low < self.high:
            raise ConfigError(f"calibrate.space.{self.path}", f"need low < high, got {self.low}, {self.high}")


@dataclass(frozen=True, kw_only=True)
class CalibrationConfig:
    space: dict[str, Parameter]
    trial_minutes: float  # simulated minutes recorded per trial (after sim.warmup_min)
    ttc_max_s: float
    min_minutes: int  # minutes before a trial may be pruned
    #: a trial is pruned when its partial distance is worse than this percentile of the
    #: completed trials' at the same minute (50: the median pruner; higher: prunes less)
    prune_percentile: float
    throughput_tolerance: float  # relative: an error of this much counts 1
    share_tolerance: float  # Table 1's shares: a summed absolute error of this much counts 1
    unserved_tolerance: float  # a share of the demand held back at the entry this large counts 1
    exit_margin_m: float  # a track ending this close to the road's downstream end left it
    #: a track beginning this close to its origin's upstream edge entered there (``inflow``)
    entry_margin_m: float
    #: a vehicle reaching the segment this long after its scheduled departure (or not at all)
    #: was held back at the entry (the ``unserved`` feature)
    held_back_s: float
    #: the inflows' summed error, relative to the target's total inflow, that counts 1
    inflow_tolerance: float
    headway_tolerance_s: float  # a Wasserstein distance of the headways this large counts 1
    headway_min_speed_mps: float  # headways of followers faster than this (not a standing queue)
    headway_max_s: float  # ... and at most this long (car following, not free flow)
    #: feature -> weight of the step being run (set per step, conf/calibrate.yaml steps)
    weights: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = set(self.weights) - set(FEATURES)
        if unknown:
            raise ConfigError("calibrate.weights", f"unknown feature(s) {sorted(unknown)}; known: {FEATURES}")
        if not 0 < self.prune_percentile <= 100:
            raise ConfigError(
                "calibrate.prune_percentile", f"must lie in (0, 100], got {self.prune_percentile}"
            )
        if not self.trial_minutes >= 1:
            raise ConfigError("calibrate.trial_minutes", f"must be >= 1, got {self.trial_minutes}")
        if not self.held_back_s > 0:
            raise ConfigError("calibrate.held_back_s", f"must be > 0, got {self.held_back_s}")
        for name in ("headway_tolerance_s", "headway_max_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"calibrate.{name}", f"must be > 0, got {getattr(self, name)}")
        if not self.headway_min_speed_mps >= 0:
            raise ConfigError(
                "calibrate.headway_min_speed_mps", f"must be >= 0, got {self.headway_min_speed_mps}"
            )

    def tolerances(self) -> tuple[float, float, float, float, float]:
        """The tolerances :func:`distances` takes after its weights, in its order."""
        return (
            self.throughput_tolerance,
            self.share_tolerance,
            self.unserved_tolerance,
            self.inflow_tolerance,
            self.headway_tolerance_s,
        )


# ----------------------------------------------------------------------------- features


def region_traffic(
    s: np.ndarray, v: np.ndarray, frame: np.ndarray, region: tuple[float, float]
) -> pd.DataFrame:
    """Mean speed (m/s) and density (veh/km, all lanes) in ``region`` of s, per minute."""
    lo, hi = region
    inside = (s >= lo) & (s <= hi)
    minute = (frame[inside] - 1) // (60 * FPS)
    df = pd.DataFrame({"minute": minute, "frame": frame[inside], "v": v[inside]})
    g = df.groupby("minute")
    out = pd.DataFrame(
        {
            "speed": g["v"].mean(),
            "density": g.size() / g["frame"].nunique() / ((hi - lo) / 1000.0),
        }
    )
    return out.reset_index()


def ttc_values(pairs: pd.DataFrame, ttc_max_s: float) -> np.ndarray:
    """TTC of the LC vehicles with their leaders and followers (finite, <= ttc_max_s)."""
    ttc = pairs.loc[pairs["risk_class"] == "direct", "ttc_s"].to_numpy(dtype=float)
    return ttc[np.isfinite(ttc) & (ttc <= ttc_max_s)]


@dataclass
class Features:
    traffic: pd.DataFrame  # minute, speed, density
    ttc: np.ndarray
    throughput: float = float("nan")  # vehicles leaving the road per 15 min
    table1: np.ndarray | None = None  # shares of RISK_CLASSES (NaN: no hazardous event)
    #: share of the demand due so far that was never inserted (a simulation's only)
    unserved: float = float("nan")
    #: vehicles entering the road per 15 min from each of ORIGINS (None: not counted)
    inflow: np.ndarray | None = None
    #: net time headways (s) of the followers (:func:`time_headways`; None: not measured)
    headway: np.ndarray | None = None

    def values(self, name: str) -> np.ndarray:
        if name == "headway":
            return np.zeros(0) if self.headway is None else self.headway
        return self.ttc if name == "ttc" else self.traffic[name].to_numpy(dtype=float)


def _scenes(tracks: pd.DataFrame):
    """Per scene (the whole table without a ``scene`` column): its rows, first and last frame."""
    for _, g in tracks.groupby("scene") if "scene" in tracks else [(0, tracks)]:
        yield g, int(g["frame_id"].min()), int(g["frame_id"].max())


def _per_15min(count, frames: int):
    """A count over ``frames`` frames as a rate per 15 min (NaN over no frame)."""
    return 15.0 * count / (frames / (60 * FPS)) if frames else np.full(np.shape(count), np.nan)[()]


def time_headways(tracks: pd.DataFrame, min_speed_mps: float, max_headway_s: float) -> np.ndarray:
    """Net time headways (s) of the vehicles following another in their lane: per scene, frame
    and lane (``lane`` >= 0), the gap to the next vehicle ahead (bumper to bumper: centres less
    half of both lengths) over the follower's speed ``v_s``, where it drives faster than
    ``min_speed_mps`` and the headway is at most ``max_headway_s`` (car following, not free
    flow). W99's desired time gap (cc1) and its following band (cc2) shape this distribution,
    where speeds, densities and flows compensate one with the other."""
    on = tracks["lane"].to_numpy() >= 0
    cols = ["scene", "frame_id", "lane", "s"] if "scene" in tracks else ["frame_id", "lane", "s"]
    df = tracks.loc[on, [*cols, "v_s", "length"]].sort_values(cols, kind="stable")
    keys = [df[c].to_numpy() for c in cols[:-1]]
    same = np.ones(max(len(df) - 1, 0), dtype=bool)
    for k in keys:
        same &= k[1:] == k[:-1]
    s, v, length = (df[c].to_numpy(dtype=float) for c in ("s", "v_s", "length"))
    gap = s[1:] - s[:-1] - (length[1:] + length[:-1]) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        headway = gap / v[:-1]
    keep = same & (v[:-1] > min_speed_mps) & (gap > 0) & (headway <= max_headway_s)
    return headway[keep]


def exit_rate(tracks: pd.DataFrame, margin_m: float) -> float:
    """Vehicles leaving the observed road per 15 min: per scene, the tracks whose last position
    lies within ``margin_m`` of the farthest s any vehicle reached and that end before the
    scene's last frame, over the scenes' minutes."""
    exits, frames = 0, 0
    for g, start, end in _scenes(tracks):
        last = g.sort_values("frame_id", kind="stable").groupby("track_id").tail(1)
        end_s = float(g["s"].max())
        exits += int(((last["s"] >= end_s - margin_m) & (last["frame_id"] < end)).sum())
        frames += end - start + 1
    return float(_per_15min(exits, frames))


def entry_rates(tracks: pd.DataFrame, margin_m: float) -> np.ndarray:
    """Vehicles entering the observed road per 15 min from each of ORIGINS: per scene, the
    tracks that begin after the scene's first frame (those there from its start entered
    before it), by the ``road_kind`` of their first row, over the scenes' minutes -- if that
    row lies within ``margin_m`` of the smallest s any row of that kind has in the scene (the
    origin's upstream edge of the recorded area). A track first seen farther downstream (after
    an occlusion, or on a lane that begins mid-road) did not enter there. Tracks starting off
    the indexed road (``other``, ``offroad``) count for no origin."""
    counts, frames = np.zeros(len(ORIGINS)), 0
    for g, start, end in _scenes(tracks):
        first = g.sort_values("frame_id", kind="stable").groupby("track_id").head(1)
        edge = g.groupby("road_kind")["s"].min()
        entered = first[(first["frame_id"] > start) & (first["s"] <= first["road_kind"].map(edge) + margin_m)]
        counts += [(entered["road_kind"] == origin).sum() for origin in ORIGINS]
        frames += end - start + 1
    return _per_15min(counts, frames)


def table1_shares(table1: pd.DataFrame) -> np.ndarray:
    """Table 1's proportions in RISK_CLASSES order (NaN where it has no hazardous event)."""
    return table1.set_index("risk_type").reindex(list(RISK_CLASSES))["proportion"].to_numpy(dtype=float)


def paper_features(throughput_per_15min: float, table1: dict[str, float]) -> Features:
    """The paper's site as a target: its Table 1 shares and its 15-min throughput (§3.2, §4)."""
    missing = [c for c in RISK_CLASSES if c not in table1]
    if missing:
        raise ConfigError(f"paper_site.table1.{missing[0]}", "the paper's share of this class is needed")
    return Features(
        pd.DataFrame({"speed": [], "density": []}),
        np.zeros(0),
        float(throughput_per_15min),
        np.array([float(table1[c]) for c in RISK_CLASSES]),
    )


def _finite_mean(values, axis=None):
    """The mean of the finite values along ``axis``, NaN where there is none (a trial's seeds
    that all simulated no vehicle out: no "Mean of empty slice" warning per trial)."""
    x = np.asarray(values, dtype=float)
    ok = np.isfinite(x)
    n = ok.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, x, 0.0).sum(axis=axis) / n, np.nan)[()]


def pooled(features: list[Features]) -> Features:
    """One trial's seeds as one sample: their minutes and TTCs pooled, the rates averaged."""
    tables = [f.table1 for f in features if f.table1 is not None]
    inflows = [f.inflow for f in features if f.inflow is not None]
    headways = [f.headway for f in features if f.headway is not None]
    return Features(
        pd.concat([f.traffic for f in features], ignore_index=True),
        np.concatenate([f.ttc for f in features]),
        float(_finite_mean([f.throughput for f in features])),
        _finite_mean(np.stack(tables), axis=0) if tables else None,
        float(_finite_mean([f.unserved for f in features])),
        np.mean(np.stack(inflows), axis=0) if inflows else None,
        np.concatenate(headways) if headways else None,
    )


def scene_traffic(tracks: pd.DataFrame, region: tuple[float, float]) -> pd.DataFrame:
    """:func:`region_traffic` of road-frame tracks, scene by scene (minutes of all scenes)."""
    parts = [
        region_traffic(g["s"].to_numpy(), g["v_s"].to_numpy(), g["frame_id"].to_numpy(), region)
        for _, g in tracks.groupby("scene")
    ]
    return pd.concat(parts, ignore_index=True)


def track_features(tracks, pairs, table1, region: tuple[float, float], cfg: CalibrationConfig) -> Features:
    """Features of road-frame tracks, their ROI pairs and Table 1 (a target or a trial)."""
    return Features(
        scene_traffic(tracks, region),
        ttc_values(pairs, cfg.ttc_max_s),
        exit_rate(tracks, cfg.exit_margin_m),
        table1_shares(table1),
        inflow=entry_rates(tracks, cfg.entry_margin_m),
        headway=time_headways(tracks, cfg.headway_min_speed_mps, cfg.headway_max_s),
    )


def check_target(target: Features, weights, *, file: str | None = None, step: str | None = None) -> None:
    """Raise a :class:`DataError` naming the first feature of ``weights`` that ``target`` does
    not carry (``file``: the target's source, ``step``: the calibration step that fits it). The
    stage checks every step's weights before its first trial: a target without counts once
    failed inside the first trial, after its study was created."""
    for name in weights:
        _check_feature(target, name, file, f"step {step}: " if step else "")


def _check_feature(target: Features, name: str, file: str | None, context: str) -> None:
    def fail(message: str):
        raise DataError(context + message, file=file, field=name)

    if name == "throughput" and not np.isfinite(target.throughput):
        fail("the target has no throughput (no vehicle left the road)")
    if name == "inflow" and not has_counts(target):
        fail("the target has no inflow counts (no vehicle entered the road)")
    if name == "table1" and (target.table1 is None or not np.isfinite(target.table1).all()):
        fail("the target has no Table 1 shares (no hazardous event)")
    if name == "headway" and len(target.values(name)) == 0:
        fail("the target has no time headways (no vehicle followed another in its lane)")
    if name in ("speed", "density", "ttc") and len(target.values(name)) == 0:
        fail(f"the target has no '{name}' values (too short, or no LC events)")


def distances(
    target: Features,
    sim: Features,
    weights: dict[str, float],
    throughput_tolerance: float = 0.05,
    share_tolerance: float = 0.05,
    unserved_tolerance: float = 0.05,
    inflow_tolerance: float = 0.05,
    headway_tolerance_s: float = 0.1,
) -> dict[str, float]:
    """Per feature: Wasserstein distance / target std for the distributions, the relative
    throughput error / its tolerance, the origins' summed inflow error relative to the target's
    total inflow / its tolerance, the headways' Wasserstein distance (s) / its tolerance, the
    summed share error of Table 1 / its tolerance, the
    simulation's unserved demand share / its tolerance (whatever the target); ``total``: their
    weighted sum. A feature the target lacks: :func:`check_target`'s error."""
    from scipy.stats import wasserstein_distance

    check_target(target, weights)
    out = {}
    for name in weights:
        if name == "unserved":
            ok = np.isfinite(sim.unserved)
            out[name] = float(sim.unserved / unserved_tolerance) if ok else MISSING_DISTANCE
        elif name == "throughput":
            err = abs(sim.throughput - target.throughput) / (throughput_tolerance * target.throughput)
            out[name] = float(err) if np.isfinite(sim.throughput) else MISSING_DISTANCE
        elif name == "inflow":
            ok = sim.inflow is not None and np.isfinite(sim.inflow).all()
            err = (
                np.abs(sim.inflow - target.inflow).sum() / (inflow_tolerance * target.inflow.sum())
                if ok
                else None
            )
            out[name] = MISSING_DISTANCE if err is None else float(err)
        elif name == "headway":
            a, b = target.values(name), sim.values(name)
            out[name] = (
                float(wasserstein_distance(a, b) / headway_tolerance_s) if len(b) else MISSING_DISTANCE
            )
        elif name == "table1":
            ok = sim.table1 is not None and np.isfinite(sim.table1).all()
            err = np.abs(sim.table1 - target.table1).sum() / share_tolerance if ok else None
            out[name] = MISSING_DISTANCE if err is None else float(err)
        else:
            a, b = target.values(name), sim.values(name)
            scale = float(np.std(a)) or 1.0
            out[name] = float(wasserstein_distance(a, b) / scale) if len(b) else MISSING_DISTANCE
    out["total"] = float(sum(weights[k] * out[k] for k in weights))
    return out


# ----------------------------------------------------------------------------- scenarios


def set_path(tree: dict, path: str, value) -> None:
    keys = path.split(".")
    node = tree
    for k in keys[:-1]:
        if not isinstance(node.get(k), dict):
            raise ConfigError(f"calibrate.space.{path}", f"'{k}' is not a config group of the scenario")
        node = node[k]
    if keys[-1] not in node and keys[-2:-1] != ["vtype_attributes"]:
        raise ConfigError(f"calibrate.space.{path}", "not a scenario parameter")
    node[keys[-1]] = value


def get_path(tree: dict, path: str):
    node = tree
    for k in path.split("."):
        node = node[k]
    return node


#: the scenario's demand per origin (veh/h), which a target's entry counts measure
DEMAND_PATHS = {MAINLINE: "demand.mainline_veh_h", RAMP: "demand.ramp_veh_h"}


def has_counts(features: Features) -> bool:
    """The features carry entry counts per origin, and some vehicle entered."""
    inflow = features.inflow
    return inflow is not None and bool(np.isfinite(inflow).all()) and inflow.sum() > 0


def demand_from_counts(target: Features, space: dict[str, Parameter]) -> dict[str, float]:
    """The demand parameters of ``space`` read from the target's entries per origin: name ->
    veh/h (entries per 15 min x 4); empty when the target has no counts (the paper's site). What
    a traffic engineer does before fitting the drivers (demand from counts, then capacity and
    speeds): a search would spend trials on what a count measures to Poisson noise."""
    if not has_counts(target):
        return {}
    by_path = {DEMAND_PATHS[origin]: 4.0 * float(rate) for origin, rate in zip(ORIGINS, target.inflow)}
    return {name: by_path[p.path] for name, p in space.items() if p.path in by_path}


def scenario_with(base: dict, params: dict[str, float], space: dict[str, Parameter]) -> dict:
    out = copy.deepcopy(base)
    for name, value in params.items():
        set_path(out, space[name].path, float(value))
    return out


# ----------------------------------------------------------------------------- trials


def run_trial(
    scenario_tree: dict,
    sim,
    cfg: CalibrationConfig,
    target: Features,
    trial_setup: TrialSetup,
    report=None,
    seeds: tuple[int, ...] | None = None,
) -> tuple[dict[str, float], Features | None]:
    """Record ``cfg.trial_minutes`` of the scenario at each of ``seeds`` (default: ``sim.seed``),
    extract each as the target was; return the distances averaged over the seeds (with
    ``total_sd``, their spread) and the seeds' pooled features. ``report(minute,
    partial_distance)`` is called after every simulated minute of the first seed (it may raise
    ``optuna.TrialPruned``)."""
    seeds = tuple(seeds) if seeds else (sim.seed,)
    per_seed, feats = [], []
    for k, seed in enumerate(seeds):
        d, f = _one_recording(scenario_tree, replace(sim, seed=int(seed)), cfg, target, trial_setup,
                              report if k == 0 else None)  # fmt: skip
        per_seed.append(d)
        if f is not None:
            feats.append(f)
    out = {name: float(np.mean([d[name] for d in per_seed])) for name in per_seed[0]}
    out["total_sd"] = float(np.std([d["total"] for d in per_seed], ddof=1)) if len(seeds) > 1 else 0.0
    return out, (pooled(feats) if feats else None)


def _one_recording(scenario_tree, sim, cfg, target, trial_setup, report):
    scenario = from_mapping(ScenarioConfig, scenario_tree, "scenario")
    region = (scenario.merge_start, scenario.merge_end)
    # a trial's partial distance ranks it only when it holds the step's whole objective: the
    # recovery check's traffic step (speed, density besides throughput, inflow, unserved)
    # pruned 3 of its 8 trials on speed and density, which the reference parameters at other
    # seeds missed by as much as every trial did -- among them the one nearest the true demand
    # (1298 + 1055 veh/h for 1200 + 900), while the start trial won (2026-12-24)
    partial_weights = {k: w for k, w in cfg.weights.items() if k in MINUTE_FEATURES}
    if set(partial_weights) != set(cfg.weights):
        partial_weights = {}
    tolerances = cfg.tolerances()

    def on_minute(minute: int, chunks: list[pd.DataFrame]) -> None:
        if report is None or minute < cfg.min_minutes or not partial_weights:
            return
        df = pd.concat(chunks, ignore_index=True)
        sofar = Features(
            region_traffic(df["x"].to_numpy(), df["speed"].to_numpy(), df["frame_id"].to_numpy(), region),
            np.zeros(0),
        )
        report(minute, distances(target, sofar, partial_weights, *tolerances)["total"])

    with tempfile.TemporaryDirectory(prefix="lcew-calibrate-") as tmp:
        _, counters = run_recording(
            scenario,
            sim,
            replace(trial_setup.record, duration_min=cfg.trial_minutes, held_back_s=cfg.held_back_s),
            Path(tmp),
            progress=False,
            on_minute=on_minute,
        )
        try:
            source = replace(trial_setup.source, name="trial", path=tmp)
            result = extract(source, trial_setup.lc, trial_setup.roi, trial_setup.samples)
        except DataError as exc:  # e.g. no LC process at all: the scenario is far off
            log.info("trial recording gave no extraction (%s)", exc)
            missing = {k: MISSING_DISTANCE for k in cfg.weights}
            return {**missing, "total": MISSING_DISTANCE * sum(cfg.weights.values())}, None
    area = result.road_info["merge_area_s"] or region
    feats = track_features(result.tracks, result.pairs, result.table1, area, cfg)
    feats.unserved = counters["demand_held_back"] / max(counters["demand_held_back_due"], 1)
    return distances(target, feats, cfg.weights, *tolerances), feats


def identifiability(
    trials: pd.DataFrame,
    space: dict[str, Parameter],
    top_share: float = 0.25,
    min_trials: int = 8,
    permutations: int = 2000,
    seed: int = 0,
    reference: dict[str, float] | None = None,
) -> pd.DataFrame:
    """Per parameter: the range the best ``top_share`` of the completed trials span, as a share
    of the search range, and how often as many trials picked at random span no more
    (``span_p``, a permutation test). A few trials span little by chance — the best 4 of 16
    cover under half of a flat parameter's range in a third of the studies, 3 of 9 in half — so a
    parameter counts as identified ("yes") only when ``span_p`` < 0.05: the objective's best
    trials cluster in it more tightly than a random pick would; "no" otherwise; fewer than
    ``min_trials`` completed trials: "too few trials".

    ``reference``: the values of a point that fits as well as the best trial (the caller judges
    that against the noise floor: the recovery check's true parameters), counted in the top
    span and in every random pick. The sampler's trials cluster where it searched: at 40 trials a
    study put its best 10 at cc1 2.1-2.5 s and labelled cc1 identified, while the true 1.7 s
    (cc2 8 m against their 2.3-5.8) fitted as well at other seeds — the objective does not
    tell them apart, so neither may the verdict."""
    done = trials.dropna(subset=["value"]).sort_values("value")
    k = max(2, int(np.ceil(top_share * len(done))))
    top = done.head(k)
    rng = np.random.default_rng(seed)
    rows = []
    for name, p in space.items():
        col = f"params_{name}"
        values = done[col].to_numpy(dtype=float)
        extra = [] if reference is None or reference.get(name) is None else [float(reference[name])]
        top_values = np.concatenate([top[col].to_numpy(dtype=float), extra])
        span = float((top_values.max() - top_values.min()) / (p.high - p.low))
        if len(done) < min_trials:
            rows.append(
                {"parameter": name, "top_span_share": span, "span_p": np.nan, "identified": "too few trials"}
            )
            continue
        picks = values[np.argsort(rng.random((permutations, len(values))), axis=1)[:, :k]]
        if extra:
            picks = np.column_stack([picks, np.full(permutations, extra[0])])
        spans = (picks.max(axis=1) - picks.min(axis=1)) / (p.high - p.low)
        p_value = float((np.sum(spans <= span + 1e-12) + 1) / (permutations + 1))
        rows.append(
            {
                "parameter": name,
                "top_span_share": span,
                "span_p": p_value,
                "identified": "yes" if p_value < 0.05 else "no",
            }
        )
    return pd.DataFrame(rows)


def fig12(target: Features, best: Features | None, start: Features | None):
    """Paper Fig. 12: speed-density scatter and TTC histograms, simulated against the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    series = [("target", target, "k"), ("start", start, "C3"), ("calibrated", best, "C0")]
    for label, f, color in series:
        if f is None:
            continue
        a.scatter(f.traffic["density"], f.traffic["speed"], s=12, color=color, label=label, alpha=0.7)
        if len(f.ttc):
            b.hist(
                f.ttc, bins=np.linspace(0, 10, 21), histtype="step", density=True, color=color, label=label
            )
    a.set_xlabel("density in the merge area [veh/km]")
    a.set_ylabel("mean speed [m/s]")
    a.set_title("speed-density, one point per minute", fontsize=9)
    b.set_xlabel("TTC of LC vehicles with leaders / followers [s]")
    b.set_ylabel("density")
    b.set_title("TTC distribution", fontsize=9)
    for ax in (a, b):
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- the study

#: SUMO's defaults of vType attributes a scenario may leave out (the "true" value in a
#: parameter-recovery check when the recording did not set them)
SUMO_DEFAULTS = {
    "drivers.vtype_attributes.cc2": 8.0,  # not VISSIM's 4.0 (tests/test_sumo_defaults.py runs SUMO)
    "drivers.vtype_attributes.lcAssertive": 1.0,
    "drivers.vtype_attributes.lcCooperative": 1.0,
    "drivers.vtype_attributes.lcSpeedGain": 1.0,
}


def base_value(tree: dict, path: str) -> float | None:
    try:
        return float(get_path(tree, path))
    except (KeyError, TypeError):
        return SUMO_DEFAULTS.get(path)


def _distributions(space: dict[str, Parameter]):
    from optuna.distributions import FloatDistribution

    return {n: FloatDistribution(p.low, p.high, log=p.log) for n, p in space.items()}


def _pruner(cfg: CalibrationConfig, n_startup_trials: int):
    import optuna

    return optuna.pruners.PercentilePruner(
        cfg.prune_percentile, n_startup_trials=n_startup_trials, n_warmup_steps=cfg.min_minutes
    )


def _trial_worker(
    storage,
    study_name,
    trial_id,
    params,
    scenario_tree,
    sim,
    cfg,
    target,
    trial_setup,
    n_startup_trials,
    seeds,
):
    """One trial in its own process (its own libsumo): intermediate distances go to the
    study's storage, the pruner decides there; returns (state, distances, features)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=study_name, storage=storage, pruner=_pruner(cfg, n_startup_trials))
    trial = optuna.trial.Trial(study, trial_id)

    def report(minute: int, value: float) -> None:
        trial.report(value, minute)
        if trial.should_prune():
            raise optuna.TrialPruned(f"pruned after {minute} simulated minutes ({value:.3f})")

    tree = scenario_with(scenario_tree, params, cfg.space)
    try:
        dist, feats = run_trial(tree, sim, cfg, target, trial_setup, report=report, seeds=seeds)
    except optuna.TrialPruned:
        return "PRUNED", None, None
    return "COMPLETE", dist, feats


@dataclass(frozen=True)
class TrialSetup:
    """How a trial's recording is made and extracted: as the record stage records (but for its
    length, ``trial_minutes``) and as the target was extracted."""

    record: RecordConfig
    source: DataSourceConfig  # the recorder's format (data=sumo_merge); name and path per trial
    lc: LaneChangeConfig
    roi: RoiConfig
    samples: SampleConfig


@dataclass(frozen=True)
class StudySettings:
    """Where the Optuna study lives and how it runs."""

    storage: str  # e.g. sqlite:///optuna/calibrate.db (resumes)
    name: str
    n_trials: int  # finished trials to reach
    n_jobs: int = 1  # trials at a time, each in its own process
    seed: int = 0  # TPE sampler
    n_startup_trials: int = 4  # random trials before TPE, and before the pruner acts
    trial_seeds: tuple[int, ...] = (7,)  # SUMO seeds each trial records (distances averaged)


def calibrate_study(
    study_cfg: StudySettings,
    *,
    scenario_tree: dict,
    sim,
    cfg: CalibrationConfig,
    target: Features,
    trial_setup: TrialSetup,
    start: dict[str, float] | None = None,
    on_trial=None,
):
    """Run (or resume) the study to ``n_trials`` finished trials, ``n_jobs`` at a time in
    processes. Batches are synchronous (ask ``n_jobs``, run them, tell them), so the seeded
    sampler and the pruner see the same history whatever the timing: same seed, same study.
    ``start`` (values by name; the others at the scenario's own) is the first trial.
    ``on_trial(frozen_trial, distances)`` is called after each. Returns the study and the
    features of every completed trial by number."""
    import optuna
    from joblib import Parallel, delayed

    storage, n_trials, n_jobs = study_cfg.storage, study_cfg.n_trials, study_cfg.n_jobs
    n_startup_trials = study_cfg.n_startup_trials
    prepare_storage(storage)
    study = optuna.create_study(
        study_name=study_cfg.name,
        storage=storage,
        load_if_exists=True,
        direction="minimize",
        sampler=optuna.samplers.TPESampler(seed=study_cfg.seed, n_startup_trials=n_startup_trials),
        pruner=_pruner(cfg, n_startup_trials),
    )
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)  # left by an interrupted run
    if start and not study.trials:
        full = {n: base_value(scenario_tree, p.path) for n, p in cfg.space.items()}
        full.update(start)
        study.enqueue_trial({n: v for n, v in full.items() if v is not None})
    dists = _distributions(cfg.space)
    features: dict[int, Features] = {}
    finished = lambda: sum(t.state.is_finished() for t in study.trials)  # noqa: E731
    with Parallel(n_jobs=n_jobs, backend="loky") as pool:
        while finished() < n_trials:
            batch = [study.ask(dists) for _ in range(min(n_jobs, n_trials - finished()))]
            results = pool(
                delayed(_trial_worker)(
                    storage,
                    study_cfg.name,
                    t._trial_id,
                    t.params,
                    scenario_tree,
                    sim,
                    cfg,
                    target,
                    trial_setup,
                    n_startup_trials,
                    study_cfg.trial_seeds,
                )
                for t in batch
            )
            for t, (state, dist, feats) in zip(batch, results):
                if state == "PRUNED":
                    study.tell(t, state=optuna.trial.TrialState.PRUNED)
                else:
                    for k, v in dist.items():
                        t.set_user_attr(f"distance_{k}", v)
                    study.tell(t, dist["total"])
                    if feats is not None:
                        features[t.number] = feats
                if on_trial is not None:
                    on_trial(study.trials[t.number], dist)
    return study, features


def target_features(
    extracted_dir: Path, roi_cfg, cfg: CalibrationConfig
) -> tuple[Features, tuple[float, float]]:
    """Features of an extracted data set (the ``extract`` stage's folder) and its merge area."""
    import json

    extracted_dir = Path(extracted_dir)
    road_file = extracted_dir / "road.json"
    if not road_file.exists():
        raise DataError("the extraction has no road.json (rerun the extract stage)", file=str(road_file))
    road = json.loads(road_file.read_text())
    if road.get("merge_area_s") is None:
        raise DataError(
            "the data's map has no merge area (no ramp lanelet leads into the mainline): nothing "
            "to calibrate the merge against",
            file=str(road_file),
            field="merge_area_s",
        )
    region = tuple(road["merge_area_s"])
    cols = ["scene", "track_id", "frame_id", "s", "v_s", "length", "lane", "road_kind"]
    tracks = pd.read_parquet(extracted_dir / "tracks.parquet", columns=cols)
    roi = pd.read_parquet(extracted_dir / "roi.parquet")
    events = pd.read_parquet(extracted_dir / "events.parquet")
    pairs = risk_pairs(tracks, roi, events, roi_cfg)
    return track_features(tracks, pairs, risk_table(pairs, roi_cfg), region, cfg), region


def recovery_table(
    study, scenario_tree: dict, space: dict[str, Parameter], start: dict, reference_fits: bool = False
) -> pd.DataFrame:
    """Per parameter: the scenario's own value ("true" when the target is its recording), the
    start, the recovered (best trial) value, the error as a share of the search range, and
    whether the objective identifies it (:func:`identifiability`; ``reference_fits``: the
    scenario's own values fit as well as the best trial, and count as one of the best)."""
    trials = study.trials_dataframe(attrs=("number", "value", "params", "state"))
    trials = trials[trials["state"] == "COMPLETE"]
    reference = {n: base_value(scenario_tree, p.path) for n, p in space.items()} if reference_fits else None
    ident = identifiability(trials, space, reference=reference).set_index("parameter")
    best = study.best_params
    rows = []
    for name, p in space.items():
        true = base_value(scenario_tree, p.path)
        rows.append(
            {
                "parameter": name,
                "path": p.path,
                "true": true,
                "start": start.get(name, true),
                "recovered": best[name],
                "error_share_of_range": None if true is None else abs(best[name] - true) / (p.high - p.low),
                "top_span_share": ident.loc[name, "top_span_share"],
                "span_p": ident.loc[name, "span_p"],
                "identified": ident.loc[name, "identified"],
            }
        )
    return pd.DataFrame(rows)


def measured_rows(
    measured: dict[str, float], scenario_tree: dict, space: dict[str, Parameter]
) -> pd.DataFrame:
    """Recovery-table rows of the parameters set from the target's counts (``measured``: name ->
    value), not searched: their error, and "measured" where a study's verdict would stand."""
    rows = []
    for name, value in measured.items():
        p = space[name]
        true = base_value(scenario_tree, p.path)
        rows.append(
            {
                "parameter": name,
                "path": p.path,
                "true": true,
                "start": None,
                "recovered": value,
                "error_share_of_range": None if true is None else abs(value - true) / (p.high - p.low),
                "top_span_share": None,
                "span_p": None,
                "identified": "measured",
                "step": "counts",
                "truth_counted": False,
            }
        )
    return pd.DataFrame(rows)


def write_scenario(path: Path, tree: dict, name: str, source: str) -> None:
    """The calibrated scenario as a config of conf/scenario/ (``simulate scenario=<name>``)."""
    import yaml

    body = yaml.safe_dump({**tree, "name": name}, sort_keys=False)
    with atomic_file(path) as tmp:
        Path(tmp).write_text(
            f"# Written by `lcew-calibrate` ({source}); `simulate scenario={name}` runs it.\n" + body
        )
