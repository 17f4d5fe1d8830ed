"""Real INTERACTION formats on fixtures the tests generate: lat/lon maps through lanelet2's
projection, several carriageways, seams into tapers, off-map tracks, competition cases."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from conftest import run_stage
from lcew.data.lane_changes import LaneChangeConfig, extract_lane_changes
from lcew.data.lanelet2 import read_lanelet2
from lcew.data.road import RoadModel, road_for_tracks
from lcew.errors import DataError
from lcew.pipeline.defaults import default
from lcew.simulation.recorder import MAP_FILE
from synthetic import W, case_file, straight_two_lane_map, taper_map, track_rows, two_carriageway_map


def test_a_lat_lon_only_map_projects_back_onto_the_recorders_xy(short_recording, tmp_path):
    """INTERACTION's .osm nodes carry lat/lon only: read through UtmProjector(Origin(0, 0)),
    the project's own map lands on the x/y the recorder wrote (local_x/local_y), within 1 cm."""
    tree = ET.parse(short_recording / MAP_FILE)
    xy = {}
    for node in tree.getroot().iter("node"):
        tags = {t.get("k"): t for t in node.findall("tag")}
        xy[(float(tags["local_x"].get("v")), float(tags["local_y"].get("v")))] = True
        for t in tags.values():
            node.remove(t)
    tree.write(tmp_path / "latlon.osm")
    assert "local_x" not in (tmp_path / "latlon.osm").read_text()
    m = read_lanelet2(tmp_path / "latlon.osm")
    pts = np.vstack([np.vstack([ll.left, ll.right]) for ll in m.lanelets.values()])
    known = np.array(list(xy))
    nearest = np.min(np.abs(pts[:, None, :] - known[None, :, :]).max(axis=2), axis=1)
    assert nearest.max() < 0.01
    # with another origin the same file lands elsewhere: the projection is really used
    far = read_lanelet2(tmp_path / "latlon.osm", origin=(0.001, 0.0))
    shift = next(iter(far.lanelets.values())).left[0] - next(iter(m.lanelets.values())).left[0]
    assert np.hypot(*shift) > 50
    road = RoadModel(m)
    assert sorted(set(road.lane_of.values())) == [0, 1, 2, 3]


def test_the_reference_is_the_carriageway_the_tracks_drive_along(tmp_path):
    """Traffic on the shorter of two carriageways: the longest left border (the old rule)
    would put every row on lane -1, driving against the reference."""
    m = read_lanelet2(two_carriageway_map(tmp_path / "two.osm"))
    frames = np.arange(1, 101)
    rows = pd.concat(
        [
            track_rows(
                i, frames, 330.0 - 8.0 * i - 1.2 * frames, np.full(100, 2.0 + (i % 2 + 0.5) * W), -12.0, 0.0
            )
            for i in range(1, 9)
        ]
    )
    road, fit = road_for_tracks(m, rows[["x", "y"]].to_numpy(), rows[["vx", "vy"]].to_numpy())
    assert fit.along == pytest.approx(1.0) and fit.against == 0.0 and fit.offroad == 0.0
    frame = road.to_road_frame(rows)
    assert (frame["lane"] >= 0).all() and (frame["v_s"] > 11.9).all()
    assert set(frame["lane"]) == {0, 1}
    # naming the other carriageway is refused: no row drives along it
    other = [
        lid for lid in m.lanelets if lid not in road.reference_lanelets and lid not in road.right_of.values()
    ]
    ref_other = [lid for lid in other if lid not in m.left_of][:1]
    with pytest.raises(DataError, match="only 0% of the track rows drive along") as err:
        road_for_tracks(
            m, rows[["x", "y"]].to_numpy(), rows[["vx", "vy"]].to_numpy(), reference_lanelets=ref_other
        )
    assert err.value.field == "data.reference_lanelets"


def _taper_tracks():
    frames = np.arange(1, 151)
    x = 5.0 + 1.0 * frames  # 10 m/s
    # the ramp's centre line rises from y = -11.75 at x = 0 to -8.75 at x = 100
    ramp_y = np.where(x < 100, -11.75 + 3.0 * x / 100.0, -8.75)
    stays = np.where(x < 100, ramp_y, -8.75 + 0.5 * (x - 100) * 1.75 / 60.0)  # in the taper
    merges = np.where(x < 110, ramp_y, np.minimum(-8.75 + (x - 110) * 0.1, -5.25))  # into lane 1
    vy_s = np.gradient(stays) * 10.0
    vy_m = np.gradient(merges) * 10.0
    keep = x < 155  # the staying car leaves the record before the taper closes
    a = track_rows(1, frames[keep], x[keep], stays[keep], np.full(keep.sum(), 10.0), vy_s[keep])
    b = track_rows(2, frames, x, merges, np.full(150, 10.0), vy_m)
    return pd.concat([a, b]).assign(scene="s")


def test_a_seam_into_a_taper_keeps_the_lane_and_the_merge_crosses_once(tmp_path):
    m = read_lanelet2(taper_map(tmp_path / "taper.osm"))
    road = RoadModel(m)
    ramp, taper = (
        next(lid for lid, ll in m.lanelets.items() if abs(ll.left[0][0] - x0) < 1e-3 and ll.left[0][1] < -6.9)
        for x0 in (0.0, 100.0)
    )
    assert road.lane_of[ramp] == road.lane_of[taper] == 2  # one physical lane through the seam
    assert road.kind_of[ramp] == "ramp" and road.kind_of[taper] == "mainline"
    lo, hi = road.merge_area()
    assert lo <= 100.5 and hi >= 159.5  # the taper, where the merges happen, is in it
    tracks = road.to_road_frame(_taper_tracks().drop(columns="scene")).assign(scene="s")
    tracks = tracks.sort_values(["scene", "track_id", "frame_id"], ignore_index=True)
    assert (tracks[tracks["track_id"] == 1]["lane"] == 2).all()
    events = extract_lane_changes(
        tracks,
        default(LaneChangeConfig, crossing_s_range=None, kinds=("mainline", "ramp"), complete_only=False),
    )
    assert list(events["track_id"]) == [2]  # no crossing for the car that stays
    ev = events.iloc[0]
    assert (ev["from_lane"], ev["to_lane"]) == (2, 1)
    b = tracks[tracks["track_id"] == 2].set_index("frame_id")
    passes = int(b.index[np.flatnonzero(b["y"].to_numpy() > -2 * W)[0]])
    assert abs(int(ev["crossing_frame"]) - passes) <= 1  # where the car passes the boundary


def _extract_args(tmp_path, data_path, *extra):
    return [
        f"data.path={data_path}",
        f"out_dir={tmp_path / 'extracted'}",
        f"summary_file={tmp_path / 'summary.json'}",
        f"table1_file={tmp_path / 'table1.csv'}",
        f"metrics_file={tmp_path / 'extract.json'}",
        f"tracking.store_dir={tmp_path / 'mlruns'}",
        *extra,
    ]


def test_an_off_map_trackfile_stops_with_one_line(tmp_path):
    data = tmp_path / "raw"
    data.mkdir()
    straight_two_lane_map(data / "map.osm")
    frames = np.arange(1, 81)
    rows = pd.concat(
        [track_rows(i, frames, 10.0 * i + frames, np.full(80, 80.0), 10.0, 0.0) for i in range(1, 6)]
    )
    rows.to_csv(data / "vehicle_tracks_000.csv", index=False)
    done = run_stage("extract", "data=interaction", *_extract_args(tmp_path, data))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert "100% of the track rows lie more than 2 m from every lanelet" in lines[0] and "map.osm" in lines[0]
    assert not (tmp_path / "extracted").exists()
    # the documented switch shows the traceback behind the line
    shown = run_stage(
        "extract", "data=interaction", *_extract_args(tmp_path, data), env={"LCEW_TRACEBACK": "1"}
    )
    assert shown.returncode != 0 and "Traceback" in shown.stderr and "DataError" in shown.stderr


def test_readme_competition_commands_as_typed(tmp_path):
    """README's case-set commands, run in a fresh folder with their default paths: extract (one
    sample per LC vehicle and case, 10 observed frames), mi (window 10), a short training at
    T_obs = 10, and evaluate on the case set."""
    data, maps = tmp_path / "val", tmp_path / "maps"
    data.mkdir()
    maps.mkdir()
    straight_two_lane_map(maps / "DR_Synthetic.osm_xy", xy_attributes=True)
    case_file(data / "DR_Synthetic_val.csv", n_cases=5)
    run = lambda module, *args: run_stage(module, *args, cwd=tmp_path)  # noqa: E731
    done = run(
        "extract",
        "data=interaction_cases",
        f"data.path={data}",
        "data.tracks_glob=DR_Synthetic_val.csv",
        f"data.map_file={maps / 'DR_Synthetic.osm_xy'}",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    extracted = tmp_path / "data" / "extracted" / "interaction_cases"
    every = pd.read_parquet(extracted / "samples.parquet")
    samples = every[every["split"] != "plain"]  # and one plain-driving window per test LC event
    assert len(samples) == 5 and samples["scene"].nunique() == 5
    assert (samples["t0"] == 10).all() and (samples["ego_track_id"] == 1).all()  # 10 observed frames
    events = pd.read_parquet(extracted / "events.parquet")
    plain = every[every["split"] == "plain"]
    assert len(plain) == (events["split"] == "test").sum() and (plain["ego_track_id"] != 1).all()
    assert (~events["complete"]).all() and set(events["from_lane"]) == {0}
    done = run("mi", "data=interaction_cases")
    assert done.returncode == 0, done.stderr[-2000:]
    from lcew.kernels.precompute import load

    adj = load(tmp_path / "data" / "adjacency" / "interaction_cases" / "adjacency.pt")
    assert adj.obs_frames == 10 and all(a.shape[0] == 10 for a in adj.values["mi"])
    assert max(a[-1].max() for a in adj.values["mi"]) > 0  # the last observed step has MI
    done = run("train", "data=interaction_cases", "horizon=20", "trainer.max_epochs=2", "progress=false")
    assert done.returncode == 0, done.stderr[-2000:]
    done = run(
        "evaluate",
        "data=interaction_cases",
        "models_dir=models",
        "warning.horizon=20",
        "registry.enabled=false",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    t2 = pd.read_csv(tmp_path / "reports" / "interaction_cases" / "table2" / "table2.csv")
    assert set(t2["model"]) == {"stgcnn_mi", "cv", "ca"} and set(t2["horizon"]) == {20}
    assert (t2["mean"] > 0).all()


def test_cases_with_the_recorded_lengths_say_what_the_data_has(tmp_path):
    data = tmp_path / "cases"
    data.mkdir()
    straight_two_lane_map(data / "map.osm")
    case_file(data / "Synthetic_val.csv", n_cases=2)
    done = run_stage("extract", "data=interaction", "lc.complete_only=false", *_extract_args(tmp_path, data))
    assert done.returncode == 2, done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert "20 observed + 40 future frames" in line and "span at most 40 frames" in line
    assert "data=interaction_cases" in line


def test_evaluate_on_another_data_set_keeps_fitting_horizons_and_refuses_another_history(tmp_path):
    """SUMO-trained cells on a case set (10 + 30 frames): horizon 40 is left out, and a model
    that observes 20 frames is refused naming both lengths."""
    import json

    import torch

    from lcew.errors import ConfigError
    from lcew.models.prediction_errors import applicable_cells

    ex = tmp_path / "extracted"
    ex.mkdir()
    meta = {
        "obs_frames": 10,
        "future_frames": 30,
        "stride": 1,
        "test_share": 0.2,
        "val_share": 0.4,
        "seed": 0,
    }
    (ex / "meta.json").write_text(json.dumps(meta))
    rows = []
    for horizon, obs in ((20, 10), (40, 10)):
        ckpt = tmp_path / f"h{horizon}.ckpt"
        torch.save({"hyper_parameters": {"obs_frames": obs}}, ckpt)
        rows.append({"model": "stgcnn_mi", "horizon": horizon, "seed": 0, "checkpoint": ckpt})
    kept = applicable_cells(pd.DataFrame(rows), ex)
    assert list(kept["horizon"]) == [20]
    torch.save({"hyper_parameters": {"obs_frames": 20}}, rows[0]["checkpoint"])
    with pytest.raises(ConfigError, match="observes 20 frames, the samples .* hold 10"):
        applicable_cells(pd.DataFrame(rows), ex)


def test_readme_recorded_trackfiles_with_either_map_variant(tmp_path):
    """README: `lcew-extract data=interaction data.path=DIR data.map_file=MAP.osm`
    (and `.osm_xy`): the same lanes, events and samples from both."""
    from synthetic import lane_change_track

    data, maps = tmp_path / "recorded", tmp_path / "maps"
    data.mkdir()
    maps.mkdir()
    straight_two_lane_map(maps / "m.osm")
    straight_two_lane_map(maps / "m.osm_xy", xy_attributes=True)
    ego, *_ = lane_change_track(track_id=1, n_frames=160, start=50)
    others = [
        track_rows(
            i, np.arange(1, 161), dx + 1.0 * np.arange(160), np.full(160, -(lane + 0.5) * W), 10.0, 0.0
        )
        for i, (dx, lane) in enumerate([(-20.0, 0), (25.0, 0), (-15.0, 1), (30.0, 1)], start=2)
    ]
    pd.concat([ego, *others]).to_csv(data / "vehicle_tracks_000.csv", index=False)
    out = {}
    for variant in ("m.osm", "m.osm_xy"):
        folder = tmp_path / variant.replace(".", "_")
        done = run_stage(
            "extract", "data=interaction", *_extract_args(folder, data, f"data.map_file={maps / variant}")
        )
        assert done.returncode == 0, done.stderr[-2000:]
        out[variant] = {
            name: pd.read_parquet(folder / "extracted" / f"{name}.parquet")
            for name in ("tracks", "events", "samples")
        }
    a, b = out["m.osm"], out["m.osm_xy"]
    np.testing.assert_allclose(a["tracks"][["s", "d"]], b["tracks"][["s", "d"]], atol=1e-6)
    assert (a["tracks"]["lane"] == b["tracks"]["lane"]).all()
    assert len(a["events"]) == len(b["events"]) == 1 and len(a["samples"]) == len(b["samples"]) > 0
    assert a["events"]["to_lane"].iloc[0] == 1


def test_a_process_never_spans_frames_off_the_road():
    """An ego that leaves the map 1 s after its crossing (real tracks do): the incomplete
    process ends at its last frame on the road, so ROI and samples never meet an off-map ego."""
    n = 60
    frames = np.arange(1, n + 1)
    lane = np.r_[np.zeros(20, int), np.ones(20, int), np.full(20, -1)]  # off the map from frame 41
    tracks = pd.DataFrame(
        {
            "scene": "s",
            "track_id": 1,
            "frame_id": frames,
            "lane": lane,
            "road_kind": "mainline",
            "v_d": -0.5,  # never calm: no start, no end inside the track
            "d": -1.75 - 0.05 * frames,
            "d_lane_centre": np.where(lane == 0, -1.75, -5.25),
            "s": 10.0 * frames,
        }
    )
    ev = extract_lane_changes(tracks, default(LaneChangeConfig, complete_only=False, crossing_s_range=None))
    assert len(ev) == 1 and not ev["complete"].iloc[0]
    assert ev["crossing_frame"].iloc[0] == 21 and ev["start_frame"].iloc[0] == 1
    assert ev["end_frame"].iloc[0] == 40  # the last frame on the road, not the track's last (60)
