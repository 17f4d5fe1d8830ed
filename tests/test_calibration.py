"""`calibrate`: features and distances by hand, identifiability, and the stage end to end on
the short recording (real SUMO trials in parallel processes, pruning, resume)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import REPO, run_stage
from lcew.errors import ConfigError
from lcew.simulation.calibration import (
    Features,
    Parameter,
    distances,
    identifiability,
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
    assert identifiability(trials.head(5), space)["identified"].eq("too few trials").all()


def test_a_parameter_path_outside_the_scenario_is_refused():
    base = {"demand": {"mainline_veh_h": 2600.0}, "drivers": {"vtype_attributes": {}}}
    space = {
        "cc2": Parameter("drivers.vtype_attributes.cc2", 1.0, 8.0),
        "bad": Parameter("demand.nope", 0.0, 1.0),
    }
    assert scenario_with(base, {"cc2": 3.0}, space)["drivers"]["vtype_attributes"]["cc2"] == 3.0
    with pytest.raises(ConfigError, match="not a scenario parameter"):
        scenario_with(base, {"bad": 0.5}, space)


def test_calibrate_runs_prunes_resumes_and_writes_a_scenario_simulate_takes(extracted, tmp_path, compose):
    folder, _ = extracted
    name = f"calibrated_test_{tmp_path.name[-12:].replace('-', '_')}"
    scenario_file = REPO / "conf" / "scenario" / f"{name}.yaml"
    args = [
        f"extracted_dir={folder / 'extracted'}",
        "calibrate.trial_minutes=2",
        "trial_warmup_min=1",
        "calibrate.min_minutes=1",
        "n_startup_trials=1",
        "calibrate.prune_percentile=1",  # prune all but the best at each minute: some trial is pruned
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
        assert summary["trials"] == 4 and summary["trials_complete"] >= 1
        first = pd.read_csv(tmp_path / "out" / "trials.csv")
        params = pd.read_csv(tmp_path / "out" / "parameters.csv").set_index("parameter")
        # trial 0 is the perturbed start of conf/calibrate.yaml; "true" is the recording's value
        assert first.loc[0, "params_cc1"] == pytest.approx(2.3) and params.loc["cc1", "true"] == 1.7
        assert summary["distance_before_total"] == pytest.approx(first.loc[0, "value"])
        assert summary["distance_after_total"] <= summary["distance_before_total"]
        assert summary["distance_scenario_total"] > 0  # the scenario's own values: the noise floor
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
        assert section.missing is None and [b["kind"] for b in section.blocks] == ["table", "figure"]
        assert "lcSpeedGain" in section.blocks[0]["html"]
        # the written scenario is a conf/scenario config that simulate composes by name
        cfg = compose("simulate", [f"scenario={name}"])
        complete = first[first["state"] == "COMPLETE"]  # a pruned trial's value is its last report
        best = complete.loc[complete["value"].idxmin()]
        assert cfg.scenario.demand.mainline_veh_h == pytest.approx(best["params_mainline_veh_h"])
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
        state = {int(r.data.tags["optuna.trial"]): (r.data.tags["state"], r.info.status) for r in children}
        assert {n: s for n, (s, _) in state.items()} == dict(zip(first["number"], first["state"]))
        assert "PRUNED" in set(first["state"]) and all(
            st == "KILLED" for s, st in state.values() if s == "PRUNED"
        )
        # a larger budget resumes the same study: the first trials stay as they were
        done = run_stage("calibrate", "n_trials=5", *args)
        assert done.returncode == 0, done.stderr[-3000:]
        again = pd.read_csv(tmp_path / "out" / "trials.csv")
        assert len(again) == 5
        pd.testing.assert_series_equal(again["value"].head(4), first["value"], check_names=False)
    finally:
        scenario_file.unlink(missing_ok=True)
