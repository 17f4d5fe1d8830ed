"""INTERACTION trackfile and lanelet2 map readers: both file kinds, both map kinds, bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lcew.data.interaction import read_trackfile, read_tracks
from lcew.data.lanelet2 import read_lanelet2
from lcew.errors import DataError
from synthetic import curved_two_lane_map, lane_change_track, straight_two_lane_map, track_rows


@pytest.fixture
def good_tracks():
    a, *_ = lane_change_track(track_id=1)
    b = track_rows(2, np.arange(1, 31), np.linspace(0, 30, 30), -1.75, 10.0, 0.0)
    return pd.concat([a, b], ignore_index=True)


def test_recorded_csv_and_parquet_read_alike(tmp_path, good_tracks):
    good_tracks.to_csv(tmp_path / "vehicle_tracks_000.csv", index=False)
    good_tracks.to_parquet(tmp_path / "vehicle_tracks_001.parquet", index=False)
    a = read_trackfile(tmp_path / "vehicle_tracks_000.csv")
    b = read_trackfile(tmp_path / "vehicle_tracks_001.parquet")
    assert set(a["scene"]) == {"vehicle_tracks_000"}
    pd.testing.assert_frame_equal(a.drop(columns="scene"), b.drop(columns="scene"), check_dtype=False)
    both = read_tracks([tmp_path / "vehicle_tracks_000.csv", tmp_path / "vehicle_tracks_001.parquet"])
    # the same track id in two recordings is two vehicles
    assert both.groupby(["scene", "track_id"]).ngroups == 4


def test_competition_file_with_two_cases_gives_two_scenes(tmp_path, good_tracks):
    case1 = good_tracks.assign(case_id=1)
    case2 = good_tracks.assign(case_id=2)  # same track and frame ids: different scenes
    comp = pd.concat([case1, case2])[["case_id", *good_tracks.columns]]
    comp.to_csv(tmp_path / "DR_CHN_Merging_ZS_train.csv", index=False)
    df = read_trackfile(tmp_path / "DR_CHN_Merging_ZS_train.csv")
    assert sorted(df["scene"].unique()) == ["DR_CHN_Merging_ZS_train#1", "DR_CHN_Merging_ZS_train#2"]
    assert len(df) == 2 * len(good_tracks)


def test_other_agent_types_are_dropped_before_validation(tmp_path, good_tracks):
    ped = track_rows(9, [1, 2], [0, 1], [5, 5], [1, 1], [0, 0]).assign(
        agent_type="pedestrian/bicycle", length=np.nan, width=np.nan, psi_rad=np.nan
    )
    pd.concat([good_tracks, ped]).to_csv(tmp_path / "t.csv", index=False)
    df = read_trackfile(tmp_path / "t.csv")
    assert 9 not in set(df["track_id"])


def _corrupt(df, kind):
    df = df.copy()
    if kind == "missing":
        return df.drop(columns="vy"), "missing column(s) vy", None, "vy"
    if kind == "nan":
        df.loc[7, "x"] = np.nan
        return df, "not a finite number", 8, "x"
    if kind == "inf":
        df.loc[3, "psi_rad"] = np.inf
        return df, "not a finite number", 4, "psi_rad"
    if kind == "duplicate":
        df = pd.concat([df.iloc[:5], df.iloc[4:5], df.iloc[5:]], ignore_index=True)
        return df, "duplicate (track_id, frame_id) = (1, 5)", 6, "frame_id"
    if kind == "gap":
        df = df.drop(index=[20, 21]).reset_index(drop=True)
        return df, "frame gap in track 1: frame 20 is followed by 23", 21, "frame_id"
    if kind == "rate":
        df["timestamp_ms"] = df["frame_id"] * 40  # 25 Hz
        return df, "frame rate is not 10 Hz", 2, "timestamp_ms"
    if kind == "size":
        df.loc[2, "width"] = 0.0
        return df, "vehicle size must be > 0", 3, "width"
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["missing", "nan", "inf", "duplicate", "gap", "rate", "size"])
def test_bad_trackfile_names_file_row_and_field(tmp_path, kind):
    rows, *_ = lane_change_track(track_id=1)
    bad, message, row, field = _corrupt(rows, kind)
    path = tmp_path / "vehicle_tracks_000.csv"
    bad.to_csv(path, index=False)
    with pytest.raises(DataError) as err:
        read_trackfile(path)
    text = str(err.value)
    assert message in text and str(path) in text
    assert err.value.field == field
    assert err.value.row == row
    if row is not None:
        assert f"row {row}" in text


def test_map_without_lanelets_is_rejected(tmp_path):
    path = tmp_path / "empty.osm"
    path.write_text(
        "<?xml version='1.0'?><osm version='0.6'><node id='1' lat='0' lon='0'>"
        "<tag k='local_x' v='0'/><tag k='local_y' v='0'/></node></osm>"
    )
    with pytest.raises(DataError, match="no lanelets") as err:
        read_lanelet2(path)
    assert str(path) in str(err.value)


def test_osm_and_osm_xy_maps_read_the_same(tmp_path):
    a = read_lanelet2(curved_two_lane_map(tmp_path / "m.osm"))
    b = read_lanelet2(curved_two_lane_map(tmp_path / "m.osm_xy", xy_attributes=True))
    assert a.lanelets.keys() == b.lanelets.keys()
    for lid in a.lanelets:
        np.testing.assert_allclose(a.lanelets[lid].left, b.lanelets[lid].left, atol=1e-6)
        np.testing.assert_allclose(a.lanelets[lid].right, b.lanelets[lid].right, atol=1e-6)
    assert a.right_of == b.right_of and a.right_of  # the routing graph's neighbours


def test_written_map_round_trips(tmp_path):
    m = read_lanelet2(straight_two_lane_map(tmp_path / "s.osm"))
    assert len(m.lanelets) == 2
    (l0, l1) = sorted(m.lanelets.values(), key=lambda lanelet: lanelet.id)
    assert m.right_of == {l0.id: l1.id} and m.left_of == {l1.id: l0.id}  # a shared boundary way
    np.testing.assert_allclose(l0.left[:, 1], 0.0, atol=1e-6)
