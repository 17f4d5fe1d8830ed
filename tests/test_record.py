"""Short real SUMO recordings: schema, determinism, lane changes, map; the stage end to end."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time

import mlflow
import numpy as np
import pandas as pd
import pytest
from shapely import Point
from shapely.geometry import Polygon
from shapely.ops import unary_union

from lcew.data.lanelet2 import read_lanelet2
from lcew.pipeline.defaults import default
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.recorder import (
    MAP_FILE,
    TRACK_COLUMNS,
    TRACKS_FILE,
    RecordConfig,
    count_lane_changes,
    run_recording,
    summarize,
)

#: every test here runs SUMO or several processes (left out of `make test-fast`)
pytestmark = pytest.mark.integration


SHORT = dict(warmup_min=1.0)
REC = default(RecordConfig, duration_min=2.0)


def _record(tmp_path_factory, seed: int):
    out = tmp_path_factory.mktemp(f"rec{seed}")
    scenario, sim = default(ScenarioConfig), default(SimConfig, seed=seed, **SHORT)
    tracks, counters = run_recording(scenario, sim, REC, out, progress=False)
    return out, tracks, counters


@pytest.fixture(scope="module")
def rec_a(tmp_path_factory):
    return _record(tmp_path_factory, 7)


@pytest.fixture(scope="module")
def rec_a_again(tmp_path_factory):
    return _record(tmp_path_factory, 7)


@pytest.fixture(scope="module")
def rec_b(tmp_path_factory):
    return _record(tmp_path_factory, 8)


def test_trackfile_is_in_the_interaction_schema(rec_a):
    out, _, _ = rec_a
    df = pd.read_parquet(out / TRACKS_FILE)
    assert list(df.columns) == TRACK_COLUMNS
    assert df["track_id"].dtype.kind == "i" and df["frame_id"].dtype.kind == "i"
    assert (df["timestamp_ms"] == df["frame_id"] * 100).all()  # 10 Hz
    assert set(df["agent_type"]) == {"car"}
    assert not df.duplicated(["track_id", "frame_id"]).any()
    assert np.isfinite(df[["x", "y", "vx", "vy", "psi_rad", "length", "width"]].to_numpy()).all()
    # every track is contiguous in frames (vehicles leave the segment once)
    span = df.groupby("track_id")["frame_id"].agg(["min", "max", "size"])
    assert (span["max"] - span["min"] + 1 == span["size"]).all()
    # only the analysis segment, after the warm-up: 2 min = 1200 frames
    assert df["frame_id"].min() == 1 and df["frame_id"].max() == 1200
    noise_margin = 1.0
    assert df["x"].between(-noise_margin, default(ScenarioConfig).segment_length + noise_margin).all()
    # velocity agrees with the heading
    speed = np.hypot(df["vx"], df["vy"])
    moving = speed > 1.0
    psi_v = np.arctan2(df["vy"], df["vx"])
    assert np.allclose(np.angle(np.exp(1j * (psi_v - df["psi_rad"])))[moving], 0, atol=0.01)


def test_same_seed_same_recording_other_seed_differs(rec_a, rec_a_again, rec_b):
    a = pd.read_parquet(rec_a[0] / TRACKS_FILE)
    a2 = pd.read_parquet(rec_a_again[0] / TRACKS_FILE)
    b = pd.read_parquet(rec_b[0] / TRACKS_FILE)
    pd.testing.assert_frame_equal(a, a2)
    for name in (TRACKS_FILE, MAP_FILE):  # byte-identical outputs
        assert (rec_a[0] / name).read_bytes() == (rec_a_again[0] / name).read_bytes()
    assert len(a) != len(b) or not np.allclose(a["x"], b["x"])


def test_recording_contains_lane_changes_and_merges(rec_a):
    _, tracks, counters = rec_a
    summary, per_min, lcs = summarize(
        tracks, counters, default(ScenarioConfig), default(SimConfig, **SHORT), REC
    )
    assert summary["lane_changes_mainline"] > 0
    assert summary["lane_changes_ramp_vehicles"] > 0
    # a ramp vehicle's lane changes go from the ramp lanes towards the median
    ramp = lcs[lcs["origin"] == "ramp"]
    assert (ramp["to_lane"] < ramp["from_lane"]).mean() > 0.8
    assert summary["collisions"] == counters["collisions"]
    assert len(per_min) == 2 and (per_min["mean_speed_mps"] > 0).all()


def test_a_teleported_vehicle_comes_back_as_a_new_track_without_frame_gaps(tmp_path):
    """SUMO teleports a car stuck for time_to_teleport and puts it back further on; with 5 s
    (not 300) it does so often in the merge queue. Every track of the trackfile is gap-free
    (extract refuses a gap): a car that came back is another track."""
    scenario, sim = default(ScenarioConfig), default(SimConfig, seed=7, time_to_teleport=5.0, **SHORT)
    tracks, counters = run_recording(scenario, sim, REC, tmp_path, progress=False)
    assert counters["teleports"] > 0
    written = pd.read_parquet(tmp_path / TRACKS_FILE).sort_values(["track_id", "frame_id"])
    steps = written.groupby("track_id")["frame_id"].diff().dropna()
    assert (steps == 1).all(), steps[steps != 1].head()


def test_map_parses_and_covers_the_recorded_positions(rec_a):
    out, _, _ = rec_a
    lanelet_map = read_lanelet2(out / MAP_FILE)
    cfg = default(ScenarioConfig)
    assert len(lanelet_map.lanelets) == (
        cfg.mainline_lanes + cfg.ramp_lanes + cfg.merge_lanes + cfg.downstream_lanes
    )
    # neighbouring lanes share one boundary way: lanelet2's routing graph finds them all
    assert len(lanelet_map.right_of) == sum(
        n - 1 for n in (cfg.mainline_lanes, cfg.ramp_lanes, cfg.merge_lanes, cfg.downstream_lanes)
    )
    road = unary_union(
        [Polygon(np.vstack([ll.left, ll.right[::-1]])) for ll in lanelet_map.lanelets.values()]
    ).buffer(0.5)
    df = pd.read_parquet(out / TRACKS_FILE).sample(2000, random_state=0)
    inside = np.mean([road.contains(Point(x, y)) for x, y in zip(df["x"], df["y"])])
    assert inside > 0.99


def test_lane_change_needs_the_new_lane_held():
    frames = np.arange(1, 41)
    lane = np.array([1] * 10 + [0] * 3 + [1] * 10 + [0] * 17)  # a 3-frame flicker, then a change
    tracks = pd.DataFrame(
        {"track_id": 1, "frame_id": frames, "lane": lane, "origin": "mainline", "x": frames * 1.0}
    )
    lcs = count_lane_changes(tracks, persist_frames=10, region=(0, 1000))
    assert lcs[["frame_id", "from_lane", "to_lane"]].values.tolist() == [[24, 1, 0]]


def test_bad_config_fails_before_sumo_starts(tmp_path):
    out = tmp_path / "raw"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lcew.pipeline.record",
            "scenario.demand.ramp_veh_h=-5",
            f"out_dir={out}",
            f"tracking.store_dir={tmp_path / 'mlruns'}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode != 0
    assert "config field 'scenario.demand.ramp_veh_h': must be >= 0" in proc.stderr
    assert not out.exists() and not (tmp_path / "mlruns").exists()
    assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize(
    "override, field",
    [
        ("scenario.drivers.car_following=Gipps", "scenario.drivers.car_following"),
        ("sim.penetration=1.2", "sim.penetration"),
        ("record.duration_min=0", "record.duration_min"),
    ],
)
def test_bad_config_from_the_command_line_names_the_field(compose, override, field):
    from lcew.errors import ConfigError
    from lcew.pipeline.record import typed_configs

    with pytest.raises(ConfigError) as err:
        typed_configs(compose("record", [override]))
    assert err.value.field == field


def test_record_stage_writes_outputs_and_one_mlflow_run(compose, mlflow_store, tmp_path):
    from lcew.pipeline.record import run

    cfg = compose(
        "record",
        [
            "record.duration_min=1",
            "sim.warmup_min=0.5",
            "progress=false",
            f"out_dir={tmp_path / 'raw'}",
            f"summary_file={tmp_path / 'summary.json'}",
            f"per_minute_file={tmp_path / 'per_minute.csv'}",
            f"metrics_file={tmp_path / 'record.json'}",
            f"tracking.store_dir={mlflow_store}",
            "tracking.experiment_prefix=test-record",
        ],
    )
    summary = run(cfg)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    assert {
        "vehicles",
        "lane_changes_mainline",
        "ramp_merges",
        "mean_speed_merge_area_mps",
        "collisions",
        "teleports",
        "emergency_brakes",
    } <= set(on_disk)
    headline = json.loads((tmp_path / "record.json").read_text())  # dvc's few numbers
    assert headline == {"lane_changes": summary["lane_changes_mainline"]}
    assert sorted(p.name for p in (tmp_path / "raw").iterdir()) == [MAP_FILE, TRACKS_FILE]
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    runs = mlflow.search_runs(experiment_names=["test-record/record"], output_format="list")
    assert len(runs) == 1
    r = runs[0]
    assert r.info.status == "FINISHED"
    assert r.data.metrics["vehicles"] == summary["vehicles"]
    assert r.data.params["scenario.drivers.car_following"] == "W99"
    assert r.data.tags["lcew.stage"] == "record" and "data.hash" in r.data.tags
    artifacts = {a.path for a in mlflow.MlflowClient().list_artifacts(r.info.run_id)}
    assert {"speed_density.png", "record_per_minute.json", "summary.json", MAP_FILE} <= artifacts


def test_crashed_stage_is_failed_in_mlflow_and_leaves_no_output(compose, mlflow_store, tmp_path):
    from lcew.pipeline.record import run

    cfg = compose(
        "record",
        [
            # 0.2 s steps are valid for SUMO but not 10 Hz frames: the recorder refuses them
            "sim.step_length=0.2",
            "progress=false",
            f"out_dir={tmp_path / 'raw'}",
            f"summary_file={tmp_path / 's.json'}",
            f"metrics_file={tmp_path / 'record.json'}",
            f"tracking.store_dir={mlflow_store}",
            "tracking.experiment_prefix=test-crash",
        ],
    )
    with pytest.raises(Exception, match="10 Hz"):
        run(cfg)
    runs = mlflow.search_runs(experiment_names=["test-crash/record"], output_format="list")
    assert [r.info.status for r in runs] == ["FAILED"]
    assert not (tmp_path / "raw").exists() and not (tmp_path / "s.json").exists()
    assert not (tmp_path / "record.json").exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_a_demand_above_the_entrys_capacity_is_left_unserved_and_the_default_is_served(
    rec_a, tmp_path_factory
):
    """The recording counts the scheduled vehicles SUMO could not insert (no track shows them):
    at twice the default demand the entry's queue holds a large share of it, at the default
    nearly none (calibration's ``unserved`` penalty reads these counters)."""
    _, _, served = rec_a
    scenario = default(ScenarioConfig)
    heavy = dataclasses.replace(
        scenario, demand=dataclasses.replace(scenario.demand, mainline_veh_h=3400.0, ramp_veh_h=1300.0)
    )
    out = tmp_path_factory.mktemp("overload")
    _, counters = run_recording(heavy, default(SimConfig, seed=7, **SHORT), REC, out, progress=False)
    # 3 min of demand (seed 7, measured): 103 vehicles due at the default, 0 unserved; 241 at
    # the heavy one, 36 unserved -- a queue that grows by ~12 vehicles a minute
    assert 80 < served["demand_due"] < 140 and counters["demand_due"] > 180
    assert served["demand_unserved"] / served["demand_due"] < 0.05
    assert counters["demand_unserved"] / counters["demand_due"] > 0.1


def test_held_back_counts_the_vehicles_late_at_the_segment_or_not_there_yet():
    from lcew.simulation.recorder import held_back

    schedule = pd.DataFrame({"vehicle": ["a", "b", "c", "d", "e"], "depart_s": [0.0, 0.0, 50.0, 20.0, 40.0]})
    # at t = 100 with 60 s: c (departed at 50) is not due yet; b reached the segment 70 s after
    # its departure and d not at all: late; a (10 s) and e (exactly 60 s) in time
    reached = {"a": 10.0, "b": 70.0, "e": 100.0}
    assert held_back(schedule, reached, 100.0, 60.0) == (4, 2)
    assert held_back(None, reached, 100.0, 60.0) == (0, 0)


def test_a_surplus_queued_before_the_segment_is_held_back_though_sumo_inserted_it(tmp_path_factory):
    """The demand and car following the recovery check picked when only SUMO's insertion queue
    counted (1309 + 1289 veh/h, cc1 1.78 s, cc2 4.63 m, against the true 1200 + 900), at the
    default cc0: at seed 7 SUMO inserted all but 6 of its 345 vehicles, and the surplus stood on
    the lead-in and the ramp before the segment. Measured (3 + 5 min): 60 of the 311 vehicles due
    a minute before the end reached the segment over 60 s late or not at all; at the default
    demand, none."""
    base = default(ScenarioConfig)
    drivers = dataclasses.replace(
        base.drivers, headway_unwarned=1.78, vtype_attributes={**base.drivers.vtype_attributes, "cc2": 4.63}
    )
    surplus = dataclasses.replace(
        base,
        demand=dataclasses.replace(base.demand, mainline_veh_h=1309.0, ramp_veh_h=1289.0),
        drivers=drivers,
    )
    rec = default(RecordConfig, duration_min=5.0, held_back_s=60.0)
    sim = default(SimConfig, seed=7, warmup_min=3.0)
    shares = {}
    for name, scenario in (("default", base), ("surplus", surplus)):
        _, c = run_recording(scenario, sim, rec, tmp_path_factory.mktemp(name), progress=False)
        shares[name] = (
            c["demand_unserved"] / c["demand_due"],
            c["demand_held_back"] / c["demand_held_back_due"],
        )
    assert shares["default"][0] == 0 and shares["default"][1] < 0.01
    not_inserted, late = shares["surplus"]
    assert not_inserted < 0.05 < 0.1 < late  # the insertion queue alone passed it
