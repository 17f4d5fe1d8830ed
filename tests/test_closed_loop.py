"""Short closed-loop SUMO runs: each warner runs, penetration 0 equals no warning, reactions."""

from __future__ import annotations

import pandas as pd
import pytest

from lcew.models.baselines import constant_velocity
from lcew.risk.warner import Warner, WarnerConfig
from lcew.risk.warnings import WarningConfig
from lcew.simulation.closed_loop import ClosedLoopConfig, run_closed_loop
from lcew.simulation.config import ScenarioConfig, SimConfig

CL = ClosedLoopConfig(measured_min=1.0)


def _run(tmp_path, kind, penetration, seed=21):
    warner = None
    if kind != "none":
        cfg = WarnerConfig(obs_frames=10, horizon=20, kernel="l2", warning=WarningConfig(kind=kind))
        warner = Warner(cfg, predictor=lambda x, a, m: constant_velocity(x, 20) * m[:, None, None, :])
    sim = SimConfig(seed=seed, warmup_min=1.0, penetration=penetration)
    return run_closed_loop(ScenarioConfig(), sim, CL, warner, tmp_path / f"{kind}{penetration}",
                           progress=False)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("cl"), "none", 0.0)


def test_penetration_zero_is_identical_to_no_warning(baseline, tmp_path):
    summary, per_vehicle = _run(tmp_path, "ttc", 0.0)
    assert summary["warnings"] == 0
    assert summary["throughput"] == baseline[0]["throughput"]
    pd.testing.assert_frame_equal(per_vehicle.drop(columns="warnings"),
                                  baseline[1].drop(columns="warnings"))


@pytest.mark.parametrize("kind", ["ttc", "lcew"])
def test_warners_run_warn_and_react(baseline, tmp_path, kind):
    summary, per_vehicle = _run(tmp_path, kind, 0.5)
    assert summary["warnings"] > 0
    assert summary["reactions_speed"] + summary["reactions_response_time"] == summary["warnings"]
    assert 0 < summary["equipped_lc_share"] <= 1
    assert summary["lc_vehicles"] > 0 and (per_vehicle["max_drac"] >= 0).all()
    assert summary["collisions"] >= 0 and summary["teleports"] >= 0


def test_simulate_cell_end_to_end(extracted, mlflow_store, tmp_path, compose):
    """`python -m lcew.simulate warning=ttc`: reaction fits from the data, outputs, MLflow."""
    import json

    import mlflow

    from lcew.simulate import run

    folder, _ = extracted
    out = tmp_path / "cell"
    summary = run(compose("simulate", [
        "warning=ttc", "penetration=0.5", "seed=3", "sim.warmup_min=0.5",
        "closed_loop.measured_min=1.0", f"extracted_dir={folder / 'extracted'}",
        f"out_dir={out}", f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-sim", "progress=false"]))
    assert json.loads((out / "summary.json").read_text())["throughput"] == summary["throughput"]
    assert summary["accel_fit"]["mean"] > 0 and summary["decel_fit"]["std"] > 0
    assert len(pd.read_parquet(out / "per_vehicle.parquet")) == summary["lc_vehicles"]
    runs = mlflow.search_runs(experiment_names=["test-sim/simulate"], output_format="list")
    assert [r.data.tags["warning"] for r in runs] == ["ttc"]


def test_recording_seed_is_refused(compose):
    from lcew.errors import ConfigError
    from lcew.simulate import run

    with pytest.raises(ConfigError, match="recording's seed"):
        run(compose("simulate", ["seed=12345"]))


def test_table3_pairs_seeds(tmp_path):
    from lcew.simulation.table3 import safety_table, table3

    rows = []
    for seed, base in ((1, 600), (2, 700), (3, 650)):      # seed-to-seed spread >> the effect
        for m, gain in (("none", 0), ("ttc", 5), ("lcew", 12)):
            rows.append({"warning": m, "penetration": 0.15, "seed": seed, "throughput": base + gain,
                         "equipped_lc_share": 0.03})
    t = table3(pd.DataFrame(rows)).iloc[0]
    assert t["lcew_minus_none"] == pytest.approx(12.0) and t["lcew_minus_none_ci95"] == pytest.approx(0.0)
    assert t["lcew_minus_ttc"] == pytest.approx(7.0)
    assert t["throughput_none"] == pytest.approx(650.0)
    vehicles = pd.DataFrame({"warning": ["lcew", "lcew", "none"], "max_drac": [1.0, 3.5, 2.5],
                             "max_jerk": 1.0, "max_decel": 1.0})
    cells = pd.DataFrame({"warning": ["lcew", "none"], "collisions": [0, 1], "teleports": [0, 0],
                          "emergency_brakes": [0, 0], "warnings": [3, 0]})
    s = safety_table(cells, vehicles).set_index("warning")
    assert s.loc["lcew", "drac_above_3"] == 0.5 and s.loc["none", "drac_above_2_4"] == 1.0
    assert s.loc["none", "collisions"] == 1


def test_table3_command_writes_tables_and_figure(tmp_path, mlflow_store, compose):
    import json

    from lcew.table3 import run

    for m, thr in (("none", 600), ("ttc", 605), ("lcew", 612)):
        cell = tmp_path / "sims" / m / "p0.15" / "seed1"
        cell.mkdir(parents=True)
        (cell / "summary.json").write_text(json.dumps({
            "warning": m, "penetration": 0.15, "seed": 1, "throughput": thr, "collisions": 0,
            "teleports": 0, "emergency_brakes": 0, "warnings": 0, "equipped_lc_share": 0.02,
            "accel_fit": {"mean": 1.0}}))
        pd.DataFrame({"vehicle": ["a", "b"], "max_drac": [0.5, 2.6], "max_jerk": [1.0, 2.0],
                      "max_decel": [0.5, 1.0]}).to_parquet(cell / "per_vehicle.parquet")
    flat = run(compose("table3", [f"simulations_dir={tmp_path / 'sims'}",
                                  f"out_dir={tmp_path / 'out'}", f"metrics_file={tmp_path / 'm.json'}",
                                  f"tracking.store_dir={mlflow_store}",
                                  "tracking.experiment_prefix=test-t3"]))
    assert flat["p0.15/lcew_minus_none"] == 12.0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "distributions.png", "safety.csv", "table3.csv", "table3.md"]
