"""Stage `calibrate`: the SUMO scenario fitted to an extracted data set with Optuna, written
as a scenario config that ``simulate scenario=<name>`` takes (``lcew-calibrate
data=interaction n_trials=60``); see :mod:`lcew.simulation.calibration`."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from omegaconf import DictConfig

from lcew.config import check_int, from_mapping
from lcew.data.extraction import DataSourceConfig
from lcew.data.lane_changes import LaneChangeConfig
from lcew.data.roi import RoiConfig
from lcew.data.samples import SampleConfig
from lcew.errors import ConfigError, DataError, require_upstream
from lcew.io import atomic_dir, write_json
from lcew.pipeline import stages
from lcew.pipeline.tracking import hash_paths, stage_run
from lcew.simulation.calibration import (
    CalibrationConfig,
    StudySettings,
    TrialSetup,
    calibrate_study,
    fig12,
    recovery_table,
    run_trial,
    scenario_with,
    target_features,
    write_scenario,
)
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.recorder import RecordConfig

log = logging.getLogger(__name__)


def typed_configs(cfg: DictConfig):

    plain = stages.resolved(cfg)
    space = plain["calibrate"].get("space") or {}
    for name, spec in space.items():
        if not isinstance(spec, dict) or not {"path", "low", "high"} <= set(spec):
            raise ConfigError(f"calibrate.space.{name}", "needs path, low and high")
    if not space:
        raise ConfigError("calibrate.space", "names no parameter")
    cal_cfg = from_mapping(CalibrationConfig, plain["calibrate"], "calibrate")
    start = plain.get("start") or {}
    unknown = set(start) - set(space)
    if unknown:
        raise ConfigError("start", f"names parameters outside calibrate.space: {sorted(unknown)}")
    from_mapping(ScenarioConfig, plain["scenario"], "scenario")  # a bad base fails before SUMO
    sim = from_mapping(SimConfig, plain["sim"], "sim")
    sim = replace(
        sim,
        seed=check_int("trial_seed", plain["trial_seed"]),
        warmup_min=float(plain["trial_warmup_min"]),
    )
    roi = from_mapping(RoiConfig, plain["roi"], "roi")
    return plain, cal_cfg, start, sim, roi


def study_name(plain: dict, data_hash: str) -> str:
    """``study_name`` plus a digest of what the trials depend on (space, weights, target,
    scenario, seeds): the sqlite storage resumes a study only when rerun with the same
    settings (a larger ``n_trials`` continues it), never mixes trials of another config."""
    import hashlib
    import json

    keys = (
        "calibrate",
        "start",
        "scenario",
        "sim",
        "roi",
        "seed",
        "trial_seed",
        "trial_warmup_min",
        "extracted_dir",
    )
    settings = {**{k: plain.get(k) for k in keys}, "data.hash": data_hash}
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()
    return f"{plain['study_name']}-{digest[:8]}"


def run(cfg: DictConfig) -> dict:
    """The study (resumed from its storage), the best trial written as a scenario config, the
    recovery table and Fig. 12, one MLflow run with a child run per trial."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help

    plain, cal_cfg, start, sim, roi_cfg = typed_configs(cfg)
    extracted_dir = require_upstream(cfg.extracted_dir, "extract")
    data_hash = hash_paths(extracted_dir)
    # trials are recorded as the record stage records and extracted with the extract stage's
    # settings (in the recorder's format, with the target's ROI rule)
    trial_setup = TrialSetup(
        record=stages.composed(RecordConfig, "record", "record"),
        source=stages.composed(DataSourceConfig, "extract", "data", "data=sumo_merge"),
        lc=stages.composed(LaneChangeConfig, "extract", "lc"),
        roi=roi_cfg,
        samples=stages.composed(SampleConfig, "extract", "samples"),
    )
    scenario_tree = plain["scenario"]
    study_cfg = StudySettings(
        storage=plain["storage"],
        name=study_name(plain, data_hash),
        n_trials=check_int("n_trials", plain["n_trials"], minimum=1),
        n_jobs=check_int("n_jobs", plain["n_jobs"], minimum=1),
        seed=check_int("seed", plain["seed"]),
        n_startup_trials=check_int("n_startup_trials", plain["n_startup_trials"], minimum=1),
    )
    out_scenario, out_dir = Path(cfg.out_scenario), Path(cfg.out_dir)
    target, region = target_features(extracted_dir, roi_cfg, cal_cfg.ttc_max_s)
    log.info(
        "target %s: %d minutes, %d TTC values, merge area s %.0f-%.0f m",
        extracted_dir,
        len(target.traffic),
        len(target.ttc),
        *region,
    )
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "calibrate"),
        stage="calibrate",
        params=plain,
        run_name=f"study-{study_cfg.name}",
        tags={"optuna.study": study_cfg.name, "optuna.storage": study_cfg.storage, "data.hash": data_hash},
    ) as parent:
        on_trial = trial_runs(mlflow.MlflowClient(), parent)
        study, features = calibrate_study(
            study_cfg,
            scenario_tree=scenario_tree,
            sim=sim,
            cfg=cal_cfg,
            target=target,
            trial_setup=trial_setup,
            start=start,
            on_trial=on_trial,
        )
        complete = [t for t in study.trials if t.state.name == "COMPLETE"]
        if not complete:
            raise DataError("no calibration trial completed (all pruned or failed)", field="n_trials")
        best = study.best_trial
        best_tree = scenario_with(scenario_tree, best.params, cal_cfg.space)
        if best.number not in features:  # from an earlier run of the study: simulate it again
            _, features[best.number] = run_trial(best_tree, sim, cal_cfg, target, trial_setup)
        # the scenario's own values, simulated like a trial: the objective's noise floor (with
        # the target its recording, a perfect recovery cannot do better than this)
        true_dist, _ = run_trial(scenario_tree, sim, cal_cfg, target, trial_setup)
        recovery = recovery_table(study, scenario_tree, cal_cfg.space, start)
        summary = study_summary(study, study.trials[0] if start else None, true_dist, recovery)
        name = out_scenario.stem
        write_scenario(out_scenario, best_tree, name, f"study {study_cfg.name}, trial {best.number}")
        with atomic_dir(out_dir) as tmp:
            recovery.to_csv(tmp / "parameters.csv", index=False)
            (tmp / "parameters.md").write_text(recovery.to_markdown(index=False, floatfmt=".3f"))
            study.trials_dataframe().to_csv(tmp / "trials.csv", index=False)
            figure = fig12(target, features.get(best.number), features.get(0) if start else None)
            figure.savefig(tmp / "fig12.png", dpi=120)
        write_json(cfg.summary_file, summary)
        mlflow.log_metrics({k: float(v) for k, v in summary.items()})
        mlflow.log_params({f"best.{k}": v for k, v in best.params.items()})
        mlflow.log_figure(figure, "fig12.png")
        mlflow.log_table(recovery, artifact_file="parameters.json")
        mlflow.log_artifact(str(out_scenario))
        log.info(
            "calibrated scenario %s (trial %d):\n%s",
            out_scenario,
            best.number,
            recovery.to_string(index=False),
        )
    return summary


def trial_runs(client, parent):
    """The callback that records each finished trial as a child run of the study's run."""

    def on_trial(t, dist) -> None:
        child = client.create_run(
            parent.info.experiment_id,
            run_name=f"trial-{t.number}",
            tags={
                "mlflow.parentRunId": parent.info.run_id,
                "optuna.trial": str(t.number),
                "state": t.state.name,
            },
        )
        for k, v in t.params.items():
            client.log_param(child.info.run_id, k, v)
        for k, v in (dist or {}).items():
            client.log_metric(child.info.run_id, f"distance_{k}", v)
        for step, v in t.intermediate_values.items():
            client.log_metric(child.info.run_id, "distance_partial", v, step=step)
        client.set_terminated(child.info.run_id, "FINISHED" if t.state.name == "COMPLETE" else "KILLED")
        log.info("trial %d %s: %s", t.number, t.state.name, {k: round(v, 3) for k, v in (dist or {}).items()})

    return on_trial


def study_summary(study, start_trial, true_dist: dict, recovery) -> dict:
    """Trials, the distances before (the start trial), after (the best) and of the scenario's
    own values, and each parameter's recovery."""
    best = study.best_trial
    before = {
        k.removeprefix("distance_"): v for k, v in (start_trial.user_attrs if start_trial else {}).items()
    }
    after = {k.removeprefix("distance_"): v for k, v in best.user_attrs.items()}
    return {
        "trials": len(study.trials),
        "trials_complete": sum(t.state.name == "COMPLETE" for t in study.trials),
        "trials_pruned": sum(t.state.name == "PRUNED" for t in study.trials),
        "best_trial": best.number,
        **{f"distance_after_{k}": v for k, v in after.items()},
        **{f"distance_before_{k}": v for k, v in before.items()},
        **{f"distance_scenario_{k}": v for k, v in true_dist.items()},
        **{f"recovered_{r.parameter}": float(r.recovered) for r in recovery.itertuples()},
    }


@stages.stage_main("calibrate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
