"""`calibrate`: features and distances by hand, identifiability, and the stage end to end on
the short recording (real SUMO trials in parallel processes, pruning, resume)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import REPO, run_stage
from lcew.errors import ConfigError
from lcew.simulation.calibration import (
    MISSING_DISTANCE,
    Features,
    Parameter,
    distances,
    identifiability,
    pooled,
    region_traffic,
    scenario_with,
)


def test_per_minute_speed_and_density_by_hand():
    """Two cars in a 100 m region for 2 minutes (one at 10 m/s, one at 20): density
    2 / 0.1 km = 20 veh/km, mean speed 15 m/s; rows outside the region do not count."""
    frames = np.arange(1, 1201)
    s = np.concatenate([np.full(1200, 150.0), np.full(1200, 160.0), np.full(1200, 500.0)])
    v = np.concatenate([np.full(1200, 10.0), np.full(1200, 20.0), np.full(1200, 30.0)])
    f = np.tile(frames, 3)
    out = region_traffic(s, v, f, (100.0, 200.0))
    assert list(out["minute"]) == [0, 1]
    np.testing.assert_allclose(out["density"], 20.0)
    np.testing.assert_allclose(out["speed"], 15.0)


def _features(speed, density, ttc):
    return Features(pd.DataFrame({"speed": speed, "density": density}), np.asarray(ttc, dtype=float))


def test_distance_is_zero_for_the_target_and_counts_target_standard_deviations():
    rng = np.random.default_rng(0)
    target = _features(rng.normal(5, 2, 200), rng.normal(40, 5, 200), rng.uniform(0, 10, 300))
    w = {"speed": 1.0, "density": 2.0, "ttc": 1.0}
    assert distances(target, target, w)["total"] == 0.0
    shifted = _features(
        target.traffic["speed"] + 2.0 * np.std(target.traffic["speed"]), target.traffic["density"], target.ttc
    )
    d = distances(target, shifted, w)
    assert d["speed"] == pytest.approx(2.0) and d["density"] == 0.0 and d["total"] == pytest.approx(2.0)


def test_identifiability_tells_a_flat_parameter_from_one_the_objective_pins():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, 1, 40), rng.uniform(0, 1, 40)
    trials = pd.DataFrame({"value": (a - 0.3) ** 2, "params_a": a, "params_b": b})
    space = {"a": Parameter("x.a", 0.0, 1.0), "b": Parameter("x.b", 0.0, 1.0)}
    ident = identifiability(trials, space).set_index("parameter")
    assert ident.loc["a", "identified"] == "yes" and ident.loc["b", "identified"] == "no"
    assert ident.loc["a", "span_p"] < 0.01 < ident.loc["b", "span_p"]
    assert identifiability(trials.head(5), space)["identified"].eq("too few trials").all()


def test_a_reference_that_fits_as_well_unlabels_a_parameter_the_sampler_only_searched_at_one_end():
    """Two parameters that compensate (the objective is flat along a + c = 1, as W99's cc1 and
    cc2 were along the desired gap), a sampler that found the ridge at a = 0.7-0.9 and spent its
    trials there: the best trials cluster in a, and the verdict without a reference says "yes".
    The truth (a = 0.3, c = 0.7) lies on the ridge and fits as well: counted among the best, a
    is not identified. The clustered a is still "yes" where the reference does fit close by."""
    rng = np.random.default_rng(3)
    wide = rng.uniform(0, 1, (200, 2))
    wide = wide[np.abs(wide.sum(axis=1) - 1) > 0.2][:16]  # the other trials: none met the ridge
    a = np.concatenate([rng.uniform(0.75, 0.9, 24), wide[:, 0]])
    c = np.concatenate([1 - a[:24] + rng.normal(0, 0.02, 24), wide[:, 1]])
    trials = pd.DataFrame({"value": (a + c - 1) ** 2, "params_a": a, "params_c": c})
    space = {"a": Parameter("x.a", 0.0, 1.0), "c": Parameter("x.c", 0.0, 1.0)}
    alone = identifiability(trials, space).set_index("parameter")
    assert alone.loc["a", "identified"] == "yes"  # the sampler's cluster, not the objective's
    truth = identifiability(trials, space, reference={"a": 0.3, "c": 0.7}).set_index("parameter")
    assert truth.loc["a", "identified"] == "no" and truth.loc["a", "top_span_share"] > 0.55
    near = identifiability(trials, space, reference={"a": 0.8, "c": 0.2}).set_index("parameter")
    assert near.loc["a", "identified"] == "yes"


def test_a_flat_objective_identifies_nothing_in_a_small_study():
    """16 trials, the best 4 judged: their span of a parameter the objective ignores is under half
    its range in a third of the studies (P = 4 / 8 - 3 / 16: the old rule's false "yes"; with
    pruning and 3 of 9 trials judged it is a half); the permutation rule says "yes" in about 5 %
    of them, as a 5 % test should."""
    rng = np.random.default_rng(2)
    space = {"a": Parameter("x.a", 0.0, 1.0)}
    spans, verdicts = [], []
    for study in range(100):
        trials = pd.DataFrame({"value": rng.random(16), "params_a": rng.uniform(0, 1, 16)})
        row = identifiability(trials, space, permutations=400, seed=study).iloc[0]
        spans.append(row["top_span_share"])
        verdicts.append(row["identified"])
    assert np.mean(np.array(spans) < 0.5) > 0.2
    assert np.mean(np.array(verdicts) == "yes") <= 0.12


def test_throughput_and_table1_distances_by_hand():
    target = Features(
        pd.DataFrame({"speed": [], "density": []}), np.zeros(0), 400.0, np.array([0.5, 0.3, 0.2])
    )
    sim = Features(pd.DataFrame({"speed": [], "density": []}), np.zeros(0), 440.0, np.array([0.6, 0.3, 0.1]))
    d = distances(target, sim, {"throughput": 1.0, "table1": 2.0}, 0.05, 0.05)
    # 10 % too many over a 5 % tolerance: 2; shares off by 0.1 + 0 + 0.1 over 0.05: 4
    assert d["throughput"] == pytest.approx(2.0) and d["table1"] == pytest.approx(4.0)
    assert d["total"] == pytest.approx(2.0 + 2 * 4.0)
    nothing = Features(pd.DataFrame({"speed": [], "density": []}), np.zeros(0))
    assert distances(target, nothing, {"throughput": 1.0, "table1": 1.0})["total"] == 20.0


def test_unserved_demand_is_a_penalty_on_the_simulation_whatever_the_target():
    """No target carries an entry queue: the distance is the trial's own unserved share over
    its tolerance (the least demand that fits wins); a trial without the count gets the
    missing-feature distance."""
    empty = pd.DataFrame({"speed": [], "density": []})
    target = Features(empty, np.zeros(0), 400.0)
    sim = Features(empty, np.zeros(0), 400.0, unserved=0.12)
    d = distances(target, sim, {"unserved": 1.0, "throughput": 1.0}, 0.05, 0.05, 0.04)
    assert d["unserved"] == pytest.approx(3.0) and d["throughput"] == 0.0 and d["total"] == pytest.approx(3.0)
    assert distances(target, Features(empty, np.zeros(0), 400.0), {"unserved": 1.0})["unserved"] == 10.0
    assert pooled([sim, Features(empty, np.zeros(0), 400.0, unserved=0.02)]).unserved == pytest.approx(0.07)


def test_inflow_is_the_origins_summed_error_over_the_targets_total_inflow():
    """Target 300 + 200 vehicles per 15 min, trial 330 + 180: (30 + 20) / (0.05 x 500) = 2; the
    same total split otherwise (200 + 300) is off by 200 / (0.1 x 500) = 4 at a 10 % tolerance
    while its throughput matches; a trial without counts gets the missing-feature distance; a
    target without them is refused."""
    from lcew.errors import DataError

    empty = pd.DataFrame({"speed": [], "density": []})
    target = Features(empty, np.zeros(0), 450.0, inflow=np.array([300.0, 200.0]))
    sim = Features(empty, np.zeros(0), 450.0, inflow=np.array([330.0, 180.0]))
    assert distances(target, sim, {"inflow": 1.0})["inflow"] == pytest.approx(2.0)
    swapped = Features(empty, np.zeros(0), 450.0, inflow=np.array([200.0, 300.0]))
    d = distances(target, swapped, {"inflow": 1.0, "throughput": 1.0}, 0.05, 0.05, 0.05, 0.1)
    assert d["inflow"] == pytest.approx(200 / (0.1 * 500)) and d["throughput"] == 0.0
    uncounted = Features(empty, np.zeros(0), 450.0)
    assert distances(target, uncounted, {"inflow": 1.0})["inflow"] == MISSING_DISTANCE
    with pytest.raises(DataError, match="no inflow counts"):
        distances(uncounted, sim, {"inflow": 1.0})
    with warnings.catch_warnings():  # seeds that all lack a rate: NaN, not a warning per trial
        warnings.simplefilter("error")
        both = pooled([sim, swapped])
    assert both.inflow == pytest.approx([265.0, 240.0]) and np.isnan(both.unserved)
    assert both.table1 is None and both.throughput == 450.0


def test_a_target_lacking_a_steps_feature_is_refused_by_name_before_any_study(tmp_path):
    """The paper's site gives no minute speeds: a traffic step told to fit them exits 2 with one
    line naming the step and the feature, before a study, an MLflow run or an output exists (it
    failed inside the first trial, after its study was created)."""
    out = {
        "storage": f"sqlite:///{tmp_path / 'studies.db'}",
        "out_scenario": tmp_path / "cal.yaml",
        "out_dir": tmp_path / "out",
        "summary_file": tmp_path / "calibrate.json",
        "tracking.store_dir": tmp_path / "mlruns",
    }
    args = ["target=paper", "++steps.traffic.weights.paper.speed=1.0", "progress=false"]
    done = run_stage("calibrate", *args, *(f"{k}={v}" for k, v in out.items()))
    assert done.returncode == 2, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "step traffic" in lines[0] and "field 'speed'" in lines[0], lines
    assert "Traceback" not in done.stderr
    assert not any(
        (tmp_path / name).exists() for name in ("studies.db", "cal.yaml", "out", "calibrate.json", "mlruns")
    )


def test_time_headways_are_bumper_to_bumper_gaps_over_the_followers_speed_by_hand():
    """Followers in their own lane, scene and frame only: 25 m at 10 m/s (2.5 s) and 24 m at
    8 m/s (3.0 s) count; a 6.5-s headway (free flow), a follower at 1 m/s (a standing queue),
    overlapping boxes, a row off the road and a "leader" in another scene do not."""
    from lcew.simulation.calibration import time_headways

    rows = [  # scene, frame, lane, s, v_s, length
        (0, 1, 0, 0.0, 10.0, 5.0),
        (0, 1, 0, 30.0, 10.0, 5.0),  # 30 - 0 - 5 = 25 m behind it: 2.5 s
        (0, 1, 0, 100.0, 10.0, 5.0),  # 65 m ahead of the one before: 6.5 s, free flow
        (0, 1, 1, 10.0, 1.0, 5.0),  # too slow to follow
        (0, 1, 1, 18.0, 10.0, 5.0),
        (0, 1, -1, 5.0, 10.0, 5.0),  # off the road
        (0, 1, 2, 40.0, 10.0, 5.0),
        (0, 1, 2, 42.0, 10.0, 5.0),  # boxes overlap (a lane change's two lanes)
        (0, 2, 0, 31.0, 8.0, 4.0),
        (0, 2, 0, 59.0, 8.0, 4.0),  # 59 - 31 - 4 = 24 m at 8 m/s: 3.0 s
        (0, 5, 0, 0.0, 10.0, 5.0),
        (1, 5, 0, 30.0, 10.0, 5.0),  # another scene's vehicle
    ]
    df = pd.DataFrame(rows, columns=["scene", "frame_id", "lane", "s", "v_s", "length"])
    df = df.sample(frac=1.0, random_state=1)
    np.testing.assert_allclose(np.sort(time_headways(df, min_speed_mps=2.0, max_headway_s=6.0)), [2.5, 3.0])
    no_traffic = pd.DataFrame({"speed": [], "density": []})
    target = Features(no_traffic, np.zeros(0), headway=np.array([2.0, 3.0]))
    shifted = Features(no_traffic, np.zeros(0), headway=np.array([2.2, 3.2]))
    # every headway 0.2 s longer: 2 frames at a tolerance of 0.1 s
    assert distances(target, shifted, {"headway": 1.0}, headway_tolerance_s=0.1)["headway"] == pytest.approx(
        2.0
    )
    # a trial without headways gets the missing-feature distance; a bad setting is refused by name
    assert (
        distances(target, Features(no_traffic, np.zeros(0)), {"headway": 1.0})["headway"] == MISSING_DISTANCE
    )


def test_entry_rates_count_the_tracks_that_enter_by_the_kind_of_their_first_lanelet():
    """Two 1-min scenes (frames 1-600), vehicles at 5 m/s. Scene 0: a mainline car there from
    frame 1 (entered before: not counted), two entering on the mainline (one first seen 12 m in:
    a slanted edge of the recorded area), one on the ramp that later drives on the mainline
    (ramp: its first row counts), one first seen off the indexed road (no origin), and two first
    seen mid-road, beyond the 20-m margin of their origin's upstream edge (after an occlusion:
    not counted); scene 1: one ramp car. 2 + 2 entries in 2 min: 15 mainline, 15 ramp per 15
    min. Rows come unsorted, as a reader may give them."""
    from lcew.simulation.calibration import ORIGINS, entry_rates

    tracks = [  # scene, track, first frame, last frame, s at the first frame, kinds along the track
        (0, 1, 1, 600, 0.0, ["mainline"]),
        (0, 2, 100, 400, 12.0, ["mainline"]),
        (0, 3, 250, 600, 3.0, ["mainline"]),
        (0, 4, 300, 600, 1.0, ["ramp", "mainline"]),
        (0, 5, 50, 200, 40.0, ["other", "mainline"]),
        (0, 6, 200, 500, 150.0, ["mainline"]),
        (0, 7, 120, 300, 60.0, ["ramp"]),
        (1, 1, 10, 300, 0.0, ["ramp"]),
        (1, 9, 1, 600, 0.0, ["mainline"]),
    ]
    rows = []
    for scene, track, first, last, s0, kinds in tracks:
        frames = np.arange(first, last + 1)
        kind = np.array(kinds)[np.minimum(np.arange(len(frames)) * len(kinds) // len(frames), len(kinds) - 1)]
        s = s0 + 5.0 * (frames - first) / 10.0
        rows.append(
            pd.DataFrame({"scene": scene, "track_id": track, "frame_id": frames, "s": s, "road_kind": kind})
        )
    df = pd.concat(rows, ignore_index=True).sample(frac=1.0, random_state=0)
    assert ORIGINS == ("mainline", "ramp")
    np.testing.assert_allclose(entry_rates(df, margin_m=20.0), [15.0, 15.0])
    # a margin that reaches the mid-road starts counts them: the margin is what excludes them
    np.testing.assert_allclose(entry_rates(df, margin_m=200.0), [22.5, 22.5])
    np.testing.assert_allclose(entry_rates(df, margin_m=5.0), [7.5, 15.0])  # the slanted one too


def test_a_steps_composition_is_set_for_its_trials_only_and_must_name_a_step():
    from types import SimpleNamespace

    from lcew.pipeline.calibrate import trial_compositions, with_lc_share

    steps = [SimpleNamespace(name="traffic"), SimpleNamespace(name="lane_changes")]
    assert trial_compositions({"lc_share": {"traffic": 0.05}}, steps) == {"traffic": 0.05}
    assert trial_compositions({}, steps) == {}
    with pytest.raises(ConfigError, match="target.lc_share.trafic.*names no step"):
        trial_compositions({"lc_share": {"trafic": 0.05}}, steps)
    with pytest.raises(ConfigError, match="target.lc_share.traffic.*lie in"):
        trial_compositions({"lc_share": {"traffic": 5}}, steps)
    tree = {"demand": {"mainline_veh_h": 1200.0, "lc_share": None}, "drivers": {}}
    assert with_lc_share(tree, 0.05)["demand"] == {"mainline_veh_h": 1200.0, "lc_share": 0.05}
    assert tree["demand"]["lc_share"] is None  # a copy: the scenario written keeps its own
    assert with_lc_share(tree, ...) is tree


def test_the_demand_is_read_from_the_targets_counts_and_left_out_of_the_search():
    from lcew.pipeline.calibrate import Step, searched_steps
    from lcew.simulation.calibration import demand_from_counts, measured_rows

    space = {
        "mainline_veh_h": Parameter("demand.mainline_veh_h", 1000.0, 3400.0),
        "ramp_veh_h": Parameter("demand.ramp_veh_h", 200.0, 1300.0),
        "cc1": Parameter("drivers.headway_unwarned", 0.9, 2.5),
    }
    empty = (pd.DataFrame({"speed": [], "density": []}), np.zeros(0))
    counted = Features(*empty, inflow=np.array([309.5, 224.5]))  # entries per 15 min: mainline, ramp
    measured = demand_from_counts(counted, space)
    assert measured == {"mainline_veh_h": 1238.0, "ramp_veh_h": 898.0}
    # only the demand the space calibrates: a space without the ramp leaves it as it is
    assert demand_from_counts(counted, {k: space[k] for k in ("mainline_veh_h", "cc1")}) == {
        "mainline_veh_h": 1238.0
    }
    assert demand_from_counts(Features(*empty), space) == {}  # the paper's site: no counts, searched
    assert demand_from_counts(Features(*empty, inflow=np.array([0.0, 0.0])), space) == {}
    steps = [
        Step("traffic", space, {"speed": 1.0}),
        Step("demand_only", {k: space[k] for k in ("mainline_veh_h", "ramp_veh_h")}, {"inflow": 1.0}),
    ]
    left = searched_steps(steps, measured)
    assert [s.name for s in left] == ["traffic"] and list(left[0].space) == ["cc1"]
    assert searched_steps(steps, {}) == steps
    with pytest.raises(ConfigError, match="steps.*nothing to search"):
        searched_steps(steps[1:], measured)
    truth = {"demand": {"mainline_veh_h": 1200.0, "ramp_veh_h": 900.0}, "drivers": {"headway_unwarned": 1.7}}
    rows = measured_rows(measured, truth, space).set_index("parameter")
    assert list(rows.index) == ["mainline_veh_h", "ramp_veh_h"]
    assert rows.loc["mainline_veh_h", "error_share_of_range"] == pytest.approx(38.0 / 2400.0)
    assert rows.loc["ramp_veh_h", "error_share_of_range"] == pytest.approx(2.0 / 1100.0)
    assert set(rows["identified"]) == {"measured"}
    # the scenario the steps search from carries the counts
    tree = scenario_with(truth, measured, space)
    assert tree["demand"] == {"mainline_veh_h": 1238.0, "ramp_veh_h": 898.0}


def test_exit_rate_counts_tracks_that_leave_at_the_downstream_end():
    """A 2-minute scene: three cars reach s = 400 and leave before the end, one ends at 200 (it
    left by an off-ramp or was lost), one is still at 400 on the last frame: 3 in 2 min, 22.5
    per 15 min."""
    from lcew.frames import FPS
    from lcew.simulation.calibration import exit_rate

    rows = []
    last = 2 * 60 * FPS
    for track, (end_s, end_frame) in enumerate([(400, 100), (398, 500), (400, 900), (200, 300), (400, last)]):
        for f in range(end_frame - 50, end_frame + 1):
            rows.append(
                {"scene": 0, "track_id": track, "frame_id": max(f, 1), "s": end_s - (end_frame - f) * 0.5}
            )
    tracks = pd.DataFrame(rows)
    tracks.loc[0, "frame_id"] = 1  # the scene starts at frame 1
    assert exit_rate(tracks, margin_m=10.0) == pytest.approx(22.5)


def test_a_parameter_path_outside_the_scenario_is_refused():
    base = {"demand": {"mainline_veh_h": 2600.0}, "drivers": {"vtype_attributes": {}}}
    space = {
        "cc2": Parameter("drivers.vtype_attributes.cc2", 1.0, 8.0),
        "bad": Parameter("demand.nope", 0.0, 1.0),
    }
    assert scenario_with(base, {"cc2": 3.0}, space)["drivers"]["vtype_attributes"]["cc2"] == 3.0
    with pytest.raises(ConfigError, match="not a scenario parameter"):
        scenario_with(base, {"bad": 0.5}, space)


@pytest.mark.parametrize(
    "override, field",
    [
        ("calibrate.headway_max_s=0", "calibrate.headway_max_s"),
        ("calibrate.headway_tolerance_s=-0.1", "calibrate.headway_tolerance_s"),
        ("calibrate.headway_min_speed_mps=-1", "calibrate.headway_min_speed_mps"),
    ],
)
def test_headway_settings_out_of_range_are_refused_by_name(override, field, compose):
    from lcew.pipeline.calibrate import typed_configs

    with pytest.raises(ConfigError, match=f"'{field}'"):
        typed_configs(compose("calibrate", [override]))


def test_a_scenario_file_inside_the_replaced_folder_is_refused_before_any_trial(tmp_path, compose):
    """out_dir is replaced as a whole at the end: a scenario written into it was lost, and the
    command ended in a traceback (FileNotFoundError) after all its trials."""
    from lcew.pipeline.calibrate import run

    cfg = compose(
        "calibrate",
        [
            "target=paper",
            f"out_dir={tmp_path / 'out'}",
            f"out_scenario={tmp_path / 'out' / 'cal.yaml'}",
            f"tracking.store_dir={tmp_path / 'mlruns'}",
            f"storage=sqlite:///{tmp_path / 'optuna.db'}",
        ],
    )
    with pytest.raises(ConfigError, match="out_scenario.*inside out_dir"):
        run(cfg)
    assert not (tmp_path / "optuna.db").exists() and not (tmp_path / "out").exists()


@pytest.mark.slow  # ~2 min of SUMO trials; the README's calibrate command runs in the default set
def test_calibrate_runs_prunes_resumes_and_writes_a_scenario_simulate_takes(extracted, tmp_path, compose):
    folder, _ = extracted
    name = f"calibrated_test_{tmp_path.name[-12:].replace('-', '_')}"
    scenario_file = REPO / "conf" / "scenario" / f"{name}.yaml"
    args = [
        f"extracted_dir={folder / 'extracted'}",
        "trial_seeds=[7]",
        "noise_seeds=[21,22]",
        "calibrate.trial_minutes=2",
        "trial_warmup_min=1",
        "calibrate.min_minutes=1",
        "n_startup_trials=1",
        "calibrate.prune_percentile=1",  # prune all but the best at each minute: some trial is pruned
        # pruning needs a step whose whole objective is known minute by minute
        *(f"~steps.traffic.weights.extraction.{k}" for k in ("throughput", "inflow", "headway", "unserved")),
        f"storage=sqlite:///{tmp_path / 'studies.db'}",
        f"out_scenario={scenario_file}",
        f"out_dir={tmp_path / 'out'}",
        f"summary_file={tmp_path / 'calibrate.json'}",
        f"tracking.store_dir={tmp_path / 'mlruns'}",
        "progress=false",
    ]
    try:
        done = run_stage("calibrate", "n_trials=4", *args)
        assert done.returncode == 0, done.stderr[-3000:]
        summary = json.loads((tmp_path / "calibrate.json").read_text())
        assert summary["traffic/trials"] == 4 and summary["traffic/trials_complete"] >= 1
        assert summary["lane_changes/trials"] == 4
        trials = pd.read_csv(tmp_path / "out" / "trials.csv")
        first = trials[trials["step"] == "traffic"].reset_index(drop=True)
        params = pd.read_csv(tmp_path / "out" / "parameters.csv").set_index("parameter")
        assert params.loc["cc1", "step"] == "traffic" and params.loc["lcAssertive", "step"] == "lane_changes"
        # trial 0 is the perturbed start of conf/calibrate.yaml; "true" is the recording's value
        assert first.loc[0, "params_cc1"] == pytest.approx(2.3) and params.loc["cc1", "true"] == 1.7
        assert summary["traffic/distance_before_total"] == pytest.approx(first.loc[0, "value"])
        assert summary["traffic/distance_after_total"] <= summary["traffic/distance_before_total"]
        # the second step searches from the first one's best: its trials keep those values
        lc = trials[trials["step"] == "lane_changes"]
        assert "params_cc1" not in lc.dropna(axis=1, how="all").columns
        floor = pd.read_csv(tmp_path / "out" / "noise_floor.csv")
        assert sorted(set(floor["seed"])) == [21, 22] and set(floor["step"]) == {"traffic", "lane_changes"}
        assert summary["traffic/noise_floor_mean"] > 0 and summary["traffic/noise_floor_sd"] >= 0
        assert 0 <= summary["traffic/trials_within_noise"] <= summary["traffic/trials_complete"]
        # the recovery check: the truth counts among the best exactly where the best trial lies
        # within the floor's mean + 2 sd
        band = summary["traffic/noise_floor_mean"] + 2 * summary["traffic/noise_floor_sd"]
        within = summary["traffic/distance_after_total"] <= band
        assert summary["traffic/truth_counted_among_best"] == int(within)
        assert params.loc["cc1", "truth_counted"] == within
        assert (tmp_path / "out" / "fig12.png").stat().st_size > 10_000
        # the report's calibration section shows the recovery table and Fig. 12
        from dataclasses import fields
        from pathlib import Path

        from lcew.reporting.build import ReportInputs, calibration_section

        dummy = {
            f.name: Path("absent")
            for f in fields(ReportInputs)
            if f.name not in ("data_name", "calibrate_dir")
        }
        section = calibration_section(ReportInputs(data_name="x", calibrate_dir=tmp_path / "out", **dummy))
        assert section.missing is None and [b["kind"] for b in section.blocks] == ["table", "table", "figure"]
        assert "lcSpeedGain" in section.blocks[0]["html"]
        # the written scenario is a conf/scenario config that simulate composes by name
        cfg = compose("simulate", [f"scenario={name}"])
        complete = first[first["state"] == "COMPLETE"]  # a pruned trial's value is its last report
        best = complete.loc[complete["value"].idxmin()]
        assert cfg.scenario.drivers.vtype_attributes.cc2 == pytest.approx(best["params_cc2"])
        # the demand is the target's entry counts (per 15 min x 4), not searched
        assert "params_mainline_veh_h" not in trials and summary["demand_from_counts"] == 1
        for origin in ("mainline", "ramp"):
            counted = 4 * summary[f"target_inflow_{origin}_per_15min"]
            assert getattr(cfg.scenario.demand, f"{origin}_veh_h") == pytest.approx(counted)
            row = params.loc[f"{origin}_veh_h"]
            assert row["identified"] == "measured" and row["step"] == "counts"
            assert row["error_share_of_range"] == pytest.approx(
                abs(counted - row["true"]) / (1300 - 200 if origin == "ramp" else 3400 - 1000)
            )
        lc_done = lc[lc["state"] == "COMPLETE"]
        best_lc = lc_done.loc[lc_done["value"].idxmin()]
        assert cfg.scenario.drivers.lc_assertive_median == pytest.approx(best_lc["params_lcAssertive"])
        assert cfg.scenario.name == name
        assert yaml.safe_load(scenario_file.read_text())["drivers"]["headway_unwarned"] == pytest.approx(
            best["params_cc1"]
        )
        # a pruned trial is PRUNED in Optuna and its MLflow child run says so
        import mlflow

        from lcew.pipeline.tracking import tracking_uri

        client = mlflow.MlflowClient(tracking_uri(tmp_path / "mlruns"))
        parent = client.search_runs(
            [e.experiment_id for e in client.search_experiments()], "tags.`mlflow.runName` LIKE 'study-%'"
        )[0]
        children = client.search_runs(
            [parent.info.experiment_id], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'"
        )
        state = {
            (r.data.tags["calibrate.step"], int(r.data.tags["optuna.trial"])): (
                r.data.tags["state"],
                r.info.status,
            )
            for r in children
        }
        assert {k: s for k, (s, _) in state.items()} == {
            (r.step, r.number): r.state for r in trials.itertuples()
        }
        assert "PRUNED" in set(first["state"]) and all(
            st == "KILLED" for s, st in state.values() if s == "PRUNED"
        )
        # a larger budget resumes the same study: the first trials stay as they were
        done = run_stage("calibrate", "n_trials=5", *args)
        assert done.returncode == 0, done.stderr[-3000:]
        again = pd.read_csv(tmp_path / "out" / "trials.csv")
        again = again[again["step"] == "traffic"].reset_index(drop=True)
        assert len(again) == 5
        pd.testing.assert_series_equal(again["value"].head(4), first["value"], check_names=False)
    finally:
        scenario_file.unlink(missing_ok=True)


@pytest.mark.slow  # four SUMO runs
def _short_trials(extracted, compose, minutes: int):
    """(scenario tree, calibration config, sim, trial setup, target features) of trials of
    ``minutes`` after a 1-min warm-up against the tiny extraction."""
    from lcew.pipeline.calibrate import trial_setup_for, typed_configs
    from lcew.simulation.calibration import target_features

    folder, _ = extracted
    cfg = compose(
        "calibrate",
        [f"extracted_dir={folder / 'extracted'}", "trial_warmup_min=1", f"calibrate.trial_minutes={minutes}"],
    )
    plain, cal, _, sim, roi, _, _ = typed_configs(cfg)
    target, _ = target_features(folder / "extracted", roi, cal)
    return plain, cal, sim, trial_setup_for(roi), target


def test_a_trial_over_seeds_is_the_mean_of_its_seeds(extracted, compose):
    """run_trial over seeds 7 and 8 gives each distance as the mean of the one-seed trials, the
    seeds' spread as total_sd, and the two recordings' minutes pooled."""
    from dataclasses import replace

    from lcew.simulation.calibration import run_trial

    plain, cal, sim, setup, target = _short_trials(extracted, compose, minutes=2)
    step = replace(cal, weights={"speed": 1.0, "density": 1.0, "throughput": 1.0})
    one = [run_trial(plain["scenario"], sim, step, target, setup, seeds=(s,)) for s in (7, 8)]
    both, feats = run_trial(plain["scenario"], sim, step, target, setup, seeds=(7, 8))
    for k in ("speed", "density", "throughput", "total"):
        assert both[k] == pytest.approx((one[0][0][k] + one[1][0][k]) / 2)
    assert both["total_sd"] == pytest.approx(abs(one[0][0]["total"] - one[1][0]["total"]) / np.sqrt(2))
    assert one[0][0]["total"] != one[1][0]["total"]  # the seeds differ: the mean is not one of them
    assert len(feats.traffic) == len(one[0][1].traffic) + len(one[1][1].traffic)


def test_the_inflow_tells_the_demands_split_that_speeds_and_outflow_leave_open(extracted, compose):
    """Real SUMO trials (seeds 7, 8) against the short recording of 1200 + 900 veh/h: of three
    splits of the same 2100 veh/h, the inflow is closest at the true one, and the ramp's
    entries follow the ramp's demand. (Measured at writing: inflow distances 2.6 / 5.2 / 8.9 at
    1200 + 900, 800 + 1300, 1600 + 500, while the 3-min target's noise put both the speed and
    the throughput distance of 800 + 1300 below the true split's.)"""
    from dataclasses import replace

    from lcew.simulation.calibration import run_trial, scenario_with

    plain, cal, sim, setup, target = _short_trials(extracted, compose, minutes=3)
    step = replace(cal, weights={"inflow": 1.0})
    runs = {}
    for mainline, ramp in ((1200.0, 900.0), (800.0, 1300.0), (1600.0, 500.0)):
        tree = scenario_with(plain["scenario"], {"mainline_veh_h": mainline, "ramp_veh_h": ramp}, cal.space)
        runs[ramp] = run_trial(tree, sim, step, target, setup, seeds=(7, 8))
    inflow = {ramp: d["inflow"] for ramp, (d, _) in runs.items()}
    assert min(inflow, key=inflow.get) == 900.0
    ramp_entries = [runs[r][1].inflow[1] for r in (500.0, 900.0, 1300.0)]
    mainline_entries = [runs[r][1].inflow[0] for r in (500.0, 900.0, 1300.0)]
    assert ramp_entries == sorted(ramp_entries) and mainline_entries == sorted(mainline_entries, reverse=True)


def test_the_headways_tell_the_car_following_that_speeds_and_flows_leave_open(extracted, compose):
    """Real SUMO trials (seeds 7, 8) against the short recording (cc1 1.7 s, cc2 8 m): the
    point a 40-trial recovery study fitted as well as the truth -- cc1 2.45 s, cc2 3.1 m, cc0
    1.86 m, 1187 + 968 veh/h -- is farther in the headways than the true parameters. (Measured
    at writing: 0.76 against 3.65 tolerances of 0.1 s, median headways 2.43 and 2.91 s.)"""
    from dataclasses import replace

    from lcew.simulation.calibration import run_trial, scenario_with

    plain, cal, sim, setup, target = _short_trials(extracted, compose, minutes=3)
    step = replace(cal, weights={"headway": 1.0})
    truth = {"mainline_veh_h": 1200.0, "ramp_veh_h": 900.0, "cc0": 1.5, "cc1": 1.7, "cc2": 8.0}
    ridge = {"mainline_veh_h": 1186.5, "ramp_veh_h": 968.0, "cc0": 1.857, "cc1": 2.450, "cc2": 3.086}
    runs = {
        name: run_trial(
            scenario_with(plain["scenario"], params, cal.space), sim, step, target, setup, seeds=(7, 8)
        )
        for name, params in (("truth", truth), ("ridge", ridge))
    }
    assert runs["truth"][0]["headway"] < runs["ridge"][0]["headway"], {k: v[0] for k, v in runs.items()}
    # the longer desired gap shows as longer headways
    assert np.median(runs["ridge"][1].headway) > np.median(runs["truth"][1].headway)


def test_a_trial_reports_partial_distances_only_when_they_are_its_whole_objective(extracted, compose):
    """Speed and density alone: the trial reports their distance after each simulated minute
    from min_minutes on; with the inflow beside them (not known minute by minute) it reports
    nothing, so no pruner can stop it on a part of its objective."""
    from dataclasses import replace

    from lcew.simulation.calibration import run_trial

    plain, cal, sim, setup, target = _short_trials(extracted, compose, minutes=2)

    def reports(weights: dict) -> list:
        calls = []
        step = replace(cal, weights=weights, min_minutes=1)
        run_trial(plain["scenario"], sim, step, target, setup, report=lambda *a: calls.append(a), seeds=(7,))
        return calls

    minute = reports({"speed": 1.0, "density": 1.0})
    assert [m for m, _ in minute] == [1, 2] and all(v > 0 for _, v in minute)
    assert reports({"speed": 1.0, "density": 1.0, "inflow": 1.0}) == []


def test_the_noise_floor_in_two_processes_is_the_serial_one_row_for_row(extracted, compose):
    """Seeds 7 and 8 at two steps, one of them at another composition: the same rows in the
    same (seed, step) order whether the seeds run one after the other or side by side."""
    from dataclasses import replace

    from lcew.pipeline.calibrate import noise_floor

    plain, cal, sim, setup, target = _short_trials(extracted, compose, minutes=1)
    steps = [
        ("traffic", replace(cal, weights={"speed": 1.0, "unserved": 1.0}), ...),
        ("composed", replace(cal, weights={"density": 1.0}), 0.1),
    ]
    serial = noise_floor(plain["scenario"], sim, steps, target, setup, (7, 8), n_jobs=1)
    parallel = noise_floor(plain["scenario"], sim, steps, target, setup, (7, 8), n_jobs=2)
    assert [(r["step"], r["seed"]) for r in serial] == [
        (s, seed) for seed in (7, 8) for s in ("traffic", "composed")
    ]
    assert parallel == serial
    assert serial[0]["total"] != serial[2]["total"]  # the seeds differ


def test_calibrate_to_the_paper_site_as_the_readme_shows(tmp_path):
    """`lcew-calibrate target=paper` (README): no extraction needed; the traffic step fits the
    paper's 15-min throughput, the lane-change step Table 1's shares, under the name paper_site;
    the parameters have defaults, not true values."""
    args = [
        "target=paper",
        "n_trials=2",
        "trial_seeds=[7]",
        "noise_seeds=[21]",
        "calibrate.trial_minutes=2",
        "trial_warmup_min=1",
        "n_startup_trials=1",
        f"extracted_dir={tmp_path / 'absent'}",  # not read
        f"storage=sqlite:///{tmp_path / 'studies.db'}",
        f"out_scenario={tmp_path / 'calibrated_paper_site.yaml'}",
        f"out_dir={tmp_path / 'out'}",
        f"summary_file={tmp_path / 'calibrate.json'}",
        f"tracking.store_dir={tmp_path / 'mlruns'}",
        "progress=false",
    ]
    done = run_stage("calibrate", *args)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "calibrate.json").read_text())
    assert summary["traffic/trials"] == 2 and summary["lane_changes/trials"] == 2
    # the features each step fitted for this target, and what the best trial simulated
    assert summary["traffic/distance_after_throughput"] >= 0 and "traffic/distance_after_speed" not in summary
    assert summary["lane_changes/distance_after_table1"] >= 0
    assert 0 < summary["traffic/best_throughput_per_15min"] < 2000
    shares = [
        summary[f"lane_changes/best_table1_{c}"] for c in ("direct", "indirect_forward", "indirect_rear")
    ]
    assert sum(shares) == pytest.approx(1.0)
    params = pd.read_csv(tmp_path / "out" / "parameters.csv")
    assert "default" in params and "true" not in params and "error_share_of_range" not in params
    # the paper gives no entry counts: its traffic step searches the demand
    assert summary["demand_from_counts"] == 0
    assert set(params.loc[params["step"] == "traffic", "parameter"]) >= {"mainline_veh_h", "ramp_veh_h"}
    assert len(pd.read_csv(tmp_path / "out" / "noise_floor.csv")) == 2  # 2 steps x 1 seed
    written = yaml.safe_load((tmp_path / "calibrated_paper_site.yaml").read_text())
    assert written["name"] == "calibrated_paper_site"
    # the traffic step's trials run at the 5 % row's composition (not observable in these
    # outputs: trial_compositions / with_lc_share are tested above); the scenario written keeps
    # free lane changes, and the unserved-demand penalty was scored
    assert written["demand"]["lc_share"] is None
    assert 0 <= summary["traffic/distance_after_unserved"] < MISSING_DISTANCE  # measured, not missing


def test_calibrate_to_a_users_recording_as_the_readme_shows(short_recording, tmp_path):
    """`lcew-calibrate data=interaction` (README), after `lcew-extract data=interaction` on CSV
    trackfiles as INTERACTION ships them: the target is that extraction (its entry counts, its
    outflow, its minutes), and the trials are scored against it."""
    import shutil

    from conftest import extract_overrides
    from lcew.simulation.recorder import MAP_FILE, TRACKS_FILE

    folder, maps = tmp_path / "recorded_trackfiles", tmp_path / "maps"
    folder.mkdir(), maps.mkdir()
    pd.read_parquet(short_recording / TRACKS_FILE).to_csv(folder / "vehicle_tracks_000.csv", index=False)
    shutil.copy(short_recording / MAP_FILE, maps / "DR_CHN_Merging_ZS.osm")
    store, extracted = tmp_path / "mlruns", tmp_path / "extracted"
    done = run_stage(
        "extract",
        "data=interaction",
        f"data.map_file={maps / 'DR_CHN_Merging_ZS.osm'}",
        *extract_overrides(tmp_path, store, folder, "readme-calibrate"),
    )
    assert done.returncode == 0, done.stderr[-3000:]
    args = [
        "data=interaction",
        f"extracted_dir={extracted}",
        "n_trials=1",
        "trial_seeds=[7]",
        "noise_seeds=[21]",
        "calibrate.trial_minutes=2",
        "trial_warmup_min=1",
        "n_startup_trials=1",
        f"storage=sqlite:///{tmp_path / 'studies.db'}",
        f"out_scenario={tmp_path / 'calibrated_interaction.yaml'}",
        f"out_dir={tmp_path / 'out'}",
        f"summary_file={tmp_path / 'calibrate.json'}",
        f"tracking.store_dir={store}",
        "tracking.experiment_prefix=readme-calibrate",
        "progress=false",
    ]
    done = run_stage("calibrate", *args)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "calibrate.json").read_text())
    # the target's entries per origin are the recording's: 3 min of the default demand (1200 +
    # 900 veh/h: 300 + 225 per 15 min) within Poisson noise, and the trial is scored on them
    mainline, ramp = summary["target_inflow_mainline_per_15min"], summary["target_inflow_ramp_per_15min"]
    assert 150 < mainline < 450 and 100 < ramp < 350, (mainline, ramp)
    assert summary["traffic/trials"] == 1 and summary["lane_changes/trials"] == 1
    best = [summary[f"traffic/best_inflow_{o}_per_15min"] for o in ("mainline", "ramp")]
    error = (abs(best[0] - mainline) + abs(best[1] - ramp)) / (0.05 * (mainline + ramp))
    assert summary["traffic/distance_after_inflow"] == pytest.approx(error)  # a count, not missing
    written = yaml.safe_load((tmp_path / "calibrated_interaction.yaml").read_text())
    assert written["name"] == "calibrated_interaction"
    # the demand is read from those counts, the traffic step searches the car following alone
    assert written["demand"]["mainline_veh_h"] == pytest.approx(4 * mainline)
    assert written["demand"]["ramp_veh_h"] == pytest.approx(4 * ramp)
    trials = pd.read_csv(tmp_path / "out" / "trials.csv")
    assert "params_cc1" in trials and "params_mainline_veh_h" not in trials
    # a user's recording has no true parameters (they were labelled "true" and used as the
    # noise floor's reference): the scenario's values are its defaults, the floor is the fit's
    params = pd.read_csv(tmp_path / "out" / "parameters.csv")
    assert "default" in params and "true" not in params and "error_share_of_range" not in params
    assert not any(k.endswith("truth_counted_among_best") for k in summary)
