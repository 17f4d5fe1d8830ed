"""Real INTERACTION files as they are (maps written by ``interaction_format``, not by the
project's writer): the ``<osm_xy>`` root, a taper that ends in the lane it merges into, a
kinked reference, stacked trackfiles, non-highway maps, evaluation-only data and the MI
settings a model was trained with."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pytest

from conftest import run_stage
from interaction_format import CURB, DASHED, converging_merge, kinked_curve, seg, write_map
from lcew.data.lane_changes import LaneChangeConfig, extract_lane_changes
from lcew.data.lanelet2 import read_lanelet2
from lcew.data.road import RoadModel, road_for_tracks
from lcew.errors import DataError
from lcew.pipeline.defaults import default
from synthetic import W, case_file, lane_change_track, straight_two_lane_map, track_rows


def _frame(road, rows):
    out = road.to_road_frame(rows).assign(scene="s")
    return out.sort_values(["scene", "track_id", "frame_id"], ignore_index=True)


def _extract(data, into, *extra, data_set="interaction"):
    """`lcew-extract data=<data_set> data.path=<data>` with every output in ``into``."""
    return run_stage(
        "extract",
        f"data={data_set}",
        f"data.path={data}",
        f"out_dir={into / 'extracted'}",
        f"summary_file={into / 'summary.json'}",
        f"table1_file={into / 'table1.csv'}",
        f"metrics_file={into / 'extract.json'}",
        f"tracking.store_dir={into / 'mlruns'}",
        *extra,
    )


# ----------------------------------------------------------------------------- maps


def test_an_osm_xy_map_with_its_real_root_reads_like_the_osm(tmp_path):
    """INTERACTION's .osm_xy files have the root <osm_xy>; lanelet2 finds nothing under it
    unless it is read as <osm>. Same lanelets and coordinates as the lat/lon .osm."""
    ways, lanelets, _ = converging_merge()
    xy = read_lanelet2(write_map(tmp_path / "m.osm_xy", ways, lanelets, flavour="osm_xy"))
    ll = read_lanelet2(write_map(tmp_path / "m.osm", ways, lanelets, flavour="osm"))
    assert (tmp_path / "m.osm_xy").read_text().count("<osm_xy") == 1
    assert sorted(xy.lanelets) == sorted(ll.lanelets) and len(xy.lanelets) == 5
    for lid in xy.lanelets:
        np.testing.assert_allclose(xy.lanelets[lid].left, ll.lanelets[lid].left, atol=1e-4)
        np.testing.assert_allclose(xy.lanelets[lid].right, ll.lanelets[lid].right, atol=1e-4)
    assert xy.successors == ll.successors and xy.right_of == ll.right_of


def test_a_map_whose_way_points_to_a_missing_node_names_the_way_and_node(tmp_path):
    ways, lanelets, _ = converging_merge()
    path = write_map(tmp_path / "m.osm_xy", ways, lanelets, flavour="osm_xy")
    text = path.read_text().replace('<nd ref="1000" />', '<nd ref="999999" />', 1)
    path.write_text(text)
    with pytest.raises(DataError, match="way 101 refers to node 999999"):
        read_lanelet2(path)


def test_a_taper_ending_in_the_lane_it_merges_into_keeps_its_own_lane(tmp_path):
    """The taper continues lane 1 (its predecessor) and converges onto lane 0's downstream
    lanelet (its successor in lanelet2). It is lane 1: a car driving through the seam changes
    no lane, a car merging is recorded where it crosses the border, not at the seam, and a car
    on lane 0 where the taper's polygon overlaps it stays in lane 0."""
    ways, lanelets, ids = converging_merge()
    m = read_lanelet2(write_map(tmp_path / "m.osm_xy", ways, lanelets, flavour="osm_xy"))
    assert m.successors[ids["taper"]] == [ids["lane0"][2]]  # lanelet2's relation: into lane 0
    road = RoadModel(m)
    assert road.reference_lanelets == ids["lane0"]
    assert road.lane_of[ids["upstream"]] == road.lane_of[ids["taper"]] == 1
    assert road.kind_of[ids["taper"]] == "mainline"
    frames = np.arange(1, 171)
    x = 20.0 + 1.0 * (frames - 1)  # 10 m/s, through the seam at x = 100 (frame 81)
    keep = x < 165  # the car in the taper leaves the record before the taper closes
    stays = track_rows(1, frames[keep], x[keep], np.full(keep.sum(), -1.5 * W), 10.0, 0.0)
    # the merging car crosses y = -3.5 at x = 150 (frame 131) with 1 m/s lateral speed
    y = np.where(x < 148.25, -1.5 * W, np.minimum(-1.5 * W + (x - 148.25) * 0.1, -0.5 * W))
    merges = track_rows(2, frames, x, y, 10.0, np.gradient(y) * 10.0)
    # on lane 0's centre through 170-200 m, where the converging taper's polygon reaches over it
    lane0 = track_rows(3, frames, x + 30.0, np.full(len(frames), -0.5 * W), 10.0, 0.0)
    tracks = _frame(road, pd.concat([stays, merges, lane0]))
    assert (tracks.loc[tracks["track_id"] == 3, "lane"] == 0).all()
    cfg = default(LaneChangeConfig, crossing_s_range=None, kinds=("mainline",), complete_only=False)
    events = extract_lane_changes(tracks, cfg)
    assert list(events["track_id"]) == [2]  # no lane change at the seam
    ev = events.iloc[0]
    assert (ev["from_lane"], ev["to_lane"]) == (1, 0)
    passes = int(frames[np.flatnonzero(y > -W)[0]])
    assert abs(int(ev["crossing_frame"]) - passes) <= 1


def test_lateral_velocity_has_no_jump_at_the_kinks_of_a_few_vertex_reference(tmp_path):
    """A real lanelet border bends in kinks (here 4.6 degrees every 20 m); a car following its
    lane's smooth arc at 15 m/s has no lateral motion. With the segment heading v_d jumped by
    ~1.2 m/s at every vertex (6x the 0.2 m/s LC threshold); the frame's heading is continuous."""
    ways, lanelets, centre = kinked_curve()
    road = RoadModel(read_lanelet2(write_map(tmp_path / "c.osm_xy", ways, lanelets, flavour="osm_xy")))
    frames = np.arange(1, 181)
    s = 15.0 * 0.1 * frames  # 15 m/s along the arc of lane 0's centre
    xy, heading = centre(0, s)
    v = 15.0 * np.column_stack([np.cos(heading), np.sin(heading)])
    tracks = _frame(road, track_rows(1, frames, xy[:, 0], xy[:, 1], v[:, 0], v[:, 1]))
    v_d = tracks["v_d"].to_numpy()
    assert np.abs(np.diff(v_d)).max() < 0.05
    assert np.abs(v_d).max() < 0.1  # calm everywhere: never an LC start or end by mistake
    assert (tracks["lane"] == 0).all()
    assert np.abs(np.diff(tracks["psi_rel"].to_numpy())).max() < 0.005


def _roundabout(radius=25.0, n=12, w=3.5):
    """One-lane ring (n lanelets) with an entry and an exit arm, drawn with curbstones."""
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    inner = np.column_stack([radius * np.cos(th), radius * np.sin(th)])
    outer = np.column_stack([(radius + w) * np.cos(th), (radius + w) * np.sin(th)])
    ways, lanelets = {}, []
    for k in range(n):  # counter-clockwise: inner border on the left
        ways[300 + k] = (inner[k : k + 2], CURB)
        ways[400 + k] = (outer[k : k + 2], DASHED)
        lanelets.append((300 + k, 400 + k))
    return ways, lanelets, inner, outer


def test_a_roundabout_is_refused_as_not_a_carriageway(tmp_path):
    """Cars circling a roundabout: no highway carriageway; the old road frame indexed the
    ring through its successors and found lane changes tens of metres from its reference."""
    ways, lanelets, *_ = _roundabout()
    data = tmp_path / "raw"
    data.mkdir()
    write_map(data / "DR_Roundabout.osm_xy", ways, lanelets, flavour="osm_xy")
    frames = np.arange(1, 201)
    rows = []
    for i in range(1, 7):
        th = 0.25 * i + 0.3 * 0.1 * frames  # 8 m/s on a 26.75 m circle
        r = 25.0 + 1.75
        rows.append(track_rows(i, frames, r * np.cos(th), r * np.sin(th), -8 * np.sin(th), 8 * np.cos(th)))
    pd.concat(rows).to_csv(data / "vehicle_tracks_000.csv", index=False)
    done = _extract(data, tmp_path, "lc.crossing_s_range=null")
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a highway carriageway" in lines[0] and "DR_Roundabout" in lines[0]
    assert not (tmp_path / "extracted").exists()


def test_an_intersection_is_refused_with_its_crossing_traffic():
    """A four-arm crossing: the east-west road is the reference; half the traffic crosses it."""
    from lcew.data.lanelet2 import Lanelet, LaneletMap

    def lanelet(lid, left, right):
        return Lanelet(lid, np.asarray(left, float), np.asarray(right, float))

    lls = {
        1: lanelet(1, seg(-100, 0, 0, 0), seg(-100, -W, 0, -W)),  # eastbound
        2: lanelet(2, seg(0, 0, 100, 0), seg(0, -W, 100, -W)),
        3: lanelet(3, seg(0, -100, 0, 0), seg(W, -100, W, 0)),  # northbound
        4: lanelet(4, seg(0, 0, 0, 100), seg(W, 0, W, 100)),
        # a right turn joining north- to eastbound: the reference's successor graph reaches it
        5: lanelet(5, [[0, -W], [W, -W]], [[W, -W - 0.01], [W, -W]]),
    }
    m = LaneletMap(lls, successors={1: [2], 3: [4, 5], 5: [2]}, predecessors={2: [1, 5], 4: [3], 5: [3]})
    frames = np.arange(1, 101)
    rows = pd.concat(
        [track_rows(i, frames, -90 + 1.8 * frames + 5 * i, np.full(100, -W / 2), 18.0, 0.0) for i in range(3)]
        + [
            track_rows(10 + i, frames, np.full(100, W / 2), -90 + 1.8 * frames + 5 * i, 0.0, 18.0)
            for i in range(3)
        ]
    )
    with pytest.raises(DataError, match="head more than 45 degrees off its reference line"):
        road_for_tracks(
            m, rows[["x", "y"]].to_numpy(), rows[["vx", "vy"]].to_numpy(), reference_lanelets=[1, 2]
        )


def test_a_reference_that_bends_round_a_corner_is_refused():
    from lcew.data.lanelet2 import Lanelet, LaneletMap

    th = np.linspace(0, np.pi, 20)  # a half circle: 180 degrees
    left = np.column_stack([60 * np.sin(th), 60 - 60 * np.cos(th)])
    right = np.column_stack([63.5 * np.sin(th), 60 - 63.5 * np.cos(th)])
    m = LaneletMap({1: Lanelet(1, left, right)})
    frames = np.arange(1, 11)
    rows = track_rows(1, frames, 1.0 * frames, np.full(10, -1.75), 10.0, 0.0)
    with pytest.raises(DataError, match="turns by 180 degrees"):
        road_for_tracks(m, rows[["x", "y"]].to_numpy(), rows[["vx", "vy"]].to_numpy())


def test_rows_of_another_carriageway_dropping_out_are_a_warning(tmp_path, caplog):
    from synthetic import two_carriageway_map

    m = read_lanelet2(two_carriageway_map(tmp_path / "two.osm"))
    frames = np.arange(1, 101)
    main = [
        track_rows(i, frames, 20 + 1.2 * frames + 8 * i, np.full(100, -1.75), 12.0, 0.0) for i in range(6)
    ]
    other = [
        track_rows(50 + i, frames, 330.0 - 1.2 * frames - 8 * i, np.full(100, 3.75), -12.0, 0.0)
        for i in range(2)
    ]
    rows = pd.concat(main + other)
    with caplog.at_level(logging.INFO, logger="lcew.data.road"):
        road_for_tracks(m, rows[["x", "y"]].to_numpy(), rows[["vx", "vy"]].to_numpy())
    warned = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and "25% of the rows on the map are not driving along" in warned[0].getMessage()


# ----------------------------------------------------------------------------- trackfiles


def test_stacked_trackfiles_stop_with_one_line_naming_the_second_header(tmp_path):
    """`cat a.csv b.csv`: the second header is a data row; one line naming it, exit 2."""
    data = tmp_path / "raw"
    data.mkdir()
    straight_two_lane_map(data / "map.osm")
    ego, *_ = lane_change_track(track_id=1, n_frames=160, start=50)
    other = track_rows(2, np.arange(1, 161), 30 + np.arange(160.0), np.full(160, -1.75), 10.0, 0.0)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    ego.to_csv(a, index=False)
    other.to_csv(b, index=False)
    (data / "vehicle_tracks_000.csv").write_text(a.read_text() + b.read_text())
    done = _extract(data, tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert "row 161" in lines[0] and "repeats the header" in lines[0] and "vehicle_tracks_000.csv" in lines[0]
    assert not (tmp_path / "extracted").exists()


def test_a_file_of_observed_frames_only_says_its_tracks_are_too_short(tmp_path):
    """A competition test file holds only the 10 observed frames of each case."""
    data = tmp_path / "test"
    data.mkdir()
    straight_two_lane_map(data / "map.osm")
    cases = pd.read_csv(case_file(tmp_path / "full.csv", n_cases=3))
    cases[cases["frame_id"] <= 10].to_csv(data / "DR_Synthetic_obs.csv", index=False)
    done = _extract(data, tmp_path, data_set="interaction_cases")
    assert done.returncode == 2, done.stderr[-2000:]
    line = done.stderr.strip().splitlines()[-1]
    assert "the tracks are too short" in line and "longest spans 10 frames" in line


def test_no_events_says_how_many_crossings_fell_outside_the_s_range():
    from lcew.data.extraction import no_events_message

    ego, _, crossing, _ = lane_change_track(track_id=1, n_frames=160, start=50)
    tracks = ego.assign(
        scene="s",
        s=ego["x"],
        d=ego["y"],
        v_d=ego["vy"],
        lane=np.where(ego["y"] > -W, 0, 1),
        road_kind="mainline",
        d_lane_centre=np.where(ego["y"] > -W, -0.5 * W, -1.5 * W),
    )
    lc = default(LaneChangeConfig, crossing_s_range=(500.0, 600.0))
    assert extract_lane_changes(tracks, lc).empty
    msg = no_events_message(tracks, lc, 1)
    assert "1 lane crossing(s) in all, 0 of other kinds" in msg and "1 outside the s range" in msg
    assert "too short" not in msg


def test_table1_without_any_hazardous_pair_has_no_shares():
    """No pair below the TTC threshold: the shares are undefined (n/a), not 0 %."""
    from lcew.data.roi import RoiConfig, risk_table

    calm = pd.DataFrame({"ttc_s": [9.0, np.inf], "risk_class": ["direct", "indirect_rear"]})
    table = risk_table(calm, default(RoiConfig))
    assert (table["frequency"] == 0).all() and table["proportion"].isna().all()
    some = risk_table(calm.assign(ttc_s=[1.0, 2.0]), default(RoiConfig))
    assert some["proportion"].sum() == pytest.approx(1.0)


# ----------------------------------------------------------------------------- models


@pytest.mark.slow  # ~2.5 min: two extractions, two MI stages, a training and an evaluation
def test_evaluation_only_data_and_a_model_that_knows_its_mi_window(tmp_path):
    """README's recipe for data that is only for evaluation, as typed: a model trained on one
    case set (MI window 10) evaluated on a one-case set. An empty test split is refused with the
    switch that fills it (samples.test_share=1); adjacency of another MI window is refused by
    evaluate and warn, naming both values; with the model's window it runs."""
    import json

    data, maps = tmp_path / "val", tmp_path / "maps"
    one = tmp_path / "one"
    for folder in (data, maps, one):
        folder.mkdir()
    straight_two_lane_map(maps / "DR_Synthetic.osm_xy", xy_attributes=True)
    case_file(data / "DR_Synthetic_val.csv", n_cases=5)
    case_file(one / "DR_Synthetic_one.csv", n_cases=1)
    run = lambda module, *args: run_stage(module, *args, cwd=tmp_path)  # noqa: E731
    m = f"data.map_file={maps / 'DR_Synthetic.osm_xy'}"

    def ok(done):
        assert done.returncode == 0, done.stderr[-2000:]

    def refused(done, *words):
        assert done.returncode == 2, done.stderr[-2000:]
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr[-2000:]
        for w in words:
            assert w in lines[0], lines[0]

    ok(run("extract", "data=interaction_cases", f"data.path={data}", m))
    ok(run("mi", "data=interaction_cases"))
    ok(run("train", "data=interaction_cases", "horizon=20", "trainer.max_epochs=1", "progress=false"))
    ckpt = tmp_path / "models" / "stgcnn_mi" / "h20" / "seed0" / "best.ckpt"
    import torch

    stored = torch.load(ckpt, map_location="cpu", weights_only=True)["hyper_parameters"]["mi_settings"]
    assert stored["window"] == 10 and stored["k"] == 3
    evaluate = ("evaluate", "data=interaction_cases", "data.name=one_case", "models_dir=models")
    evaluate += ("warning.horizon=20", "registry.enabled=false")
    one_case = ("data=interaction_cases", "data.name=one_case")
    ok(run("extract", *one_case, f"data.path={one}", m))
    ok(run("mi", *one_case))
    refused(run(*evaluate), "test split is empty", "samples.test_share=1")
    ok(run("extract", *one_case, f"data.path={one}", m, "samples.test_share=1"))
    ok(run("mi", *one_case))
    ok(run(*evaluate))
    t2 = json.loads((tmp_path / "metrics" / "one_case" / "table2.json").read_text())
    assert t2["stgcnn_mi/h20/all/ade"] > 0
    # the adjacency of another MI window: refused by evaluate and by the online Warner
    ok(run("mi", *one_case, "mi.window=8"))
    refused(run(*evaluate), "mi.window 10 vs 8")
    warn = ("warn", *one_case, f"checkpoint={ckpt}", "warning.horizon=20")
    refused(run(*warn, "progress=false", "mi.window=8"), "mi.window 10 vs 8")
    shown = run(*warn)
    ok(shown)
    assert "frames of the LC processes" in shown.stderr  # one bar over all, not one per block
    import mlflow

    from lcew.pipeline.tracking import tracking_uri

    client = mlflow.MlflowClient(tracking_uri(tmp_path / "mlruns"))
    (warned,) = client.search_runs([client.get_experiment_by_name("lcew/warn").experiment_id])
    assert warned.info.status == "FINISHED" and warned.data.metrics["ego_frames"] > 0
    # and training on evaluation-only data says why it cannot
    refused(run("train", *one_case, "horizon=20", "trainer.max_epochs=1"), "no train samples")


def test_gzip_trackfiles_are_read_whether_named_csv_gz_or_csv(tmp_path):
    """A `.csv.gz` was "no trackfiles"; gzip data named `.csv` a raw utf-8 decode error."""
    import gzip

    ego, *_ = lane_change_track(track_id=1, n_frames=160, start=50)
    others = [
        track_rows(
            i, np.arange(1, 161), dx + 1.0 * np.arange(160), np.full(160, -(lane + 0.5) * W), 10.0, 0.0
        )
        for i, (dx, lane) in enumerate([(-20.0, 0), (25.0, 0), (-15.0, 1)], start=2)
    ]
    text = pd.concat([ego, *others]).to_csv(index=False).encode()
    out = {}
    for name in ("vehicle_tracks_000.csv", "vehicle_tracks_000.csv.gz", "gzip_named.csv"):
        data = tmp_path / name.replace(".", "_")
        data.mkdir()
        straight_two_lane_map(data / "map.osm")
        (data / name).write_bytes(
            text if name.endswith(".csv") and "gzip" not in name else gzip.compress(text)
        )
        done = _extract(data, data)
        assert done.returncode == 0, done.stderr[-2000:]
        out[name] = pd.read_parquet(data / "extracted" / "tracks.parquet")
    plain = out["vehicle_tracks_000.csv"]
    pd.testing.assert_frame_equal(plain, out["vehicle_tracks_000.csv.gz"])
    assert set(plain["scene"]) == {"vehicle_tracks_000"}
    named = out["gzip_named.csv"]
    assert set(named["scene"]) == {"gzip_named"}
    np.testing.assert_array_equal(named[["s", "d", "lane"]].to_numpy(), plain[["s", "d", "lane"]].to_numpy())
