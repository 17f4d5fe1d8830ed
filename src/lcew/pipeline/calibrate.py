"""Stage `calibrate`: the SUMO scenario fitted to an extracted data set with Optuna, written
as a scenario config that ``simulate scenario=<name>`` takes (``lcew-calibrate
data=interaction``, ``lcew-calibrate target=paper``); see :mod:`lcew.simulation.calibration`."""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

from omegaconf import DictConfig

from lcew.config import check_int, from_mapping
from lcew.data.extraction import DataSourceConfig
from lcew.data.lane_changes import LaneChangeConfig
from lcew.data.roi import RISK_CLASSES, RoiConfig
from lcew.data.samples import SampleConfig
from lcew.errors import ConfigError, DataError, require_upstream
from lcew.io import atomic_dir, without_password, write_json
from lcew.pipeline import stages
from lcew.pipeline.code_identity import code_hash
from lcew.pipeline.tracking import hash_paths, stage_run
from lcew.simulation.calibration import (
    MISSING_DISTANCE,
    ORIGINS,
    TARGET_KINDS,
    CalibrationConfig,
    StudySettings,
    TrialSetup,
    calibrate_study,
    check_target,
    demand_from_counts,
    distances,
    fig12,
    measured_rows,
    paper_features,
    recovery_table,
    run_trial,
    scenario_with,
    target_features,
    write_scenario,
)
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.recorder import RecordConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Step:
    """One study of the calibration: the parameters it searches and the features it fits."""

    name: str
    space: dict
    weights: dict[str, float]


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
    kind = plain["target"]["kind"]
    if kind not in TARGET_KINDS:
        raise ConfigError("target.kind", f"must be one of {', '.join(TARGET_KINDS)}, got {kind!r}")
    steps = []
    for name, spec in (plain.get("steps") or {}).items():
        params = list(spec.get("parameters") or [])
        outside = [p for p in params if p not in cal_cfg.space]
        if outside or not params:
            raise ConfigError(
                f"steps.{name}.parameters", f"must name parameters of calibrate.space, got {params}"
            )
        weights = (spec.get("weights") or {}).get(kind)
        if not weights:
            raise ConfigError(f"steps.{name}.weights.{kind}", "names no feature for this target")
        steps.append(
            Step(name, {p: cal_cfg.space[p] for p in params}, {k: float(v) for k, v in weights.items()})
        )
    if not steps:
        raise ConfigError("steps", "names no step")
    seeds = {}
    for key in ("trial_seeds", "noise_seeds"):
        values = plain.get(key) or []
        if not values:
            raise ConfigError(key, "needs at least one SUMO seed")
        seeds[key] = tuple(check_int(key, v) for v in values)
    from_mapping(ScenarioConfig, plain["scenario"], "scenario")  # a bad base fails before SUMO
    sim = from_mapping(SimConfig, plain["sim"], "sim")
    sim = replace(sim, seed=seeds["trial_seeds"][0], warmup_min=float(plain["trial_warmup_min"]))
    roi = from_mapping(RoiConfig, plain["roi"], "roi")
    return plain, cal_cfg, start, sim, roi, steps, seeds


def trial_setup_for(roi_cfg: RoiConfig) -> TrialSetup:
    """Trials are recorded as the record stage records and extracted with the extract stage's
    settings (in the recorder's format, with the target's ROI rule)."""
    return TrialSetup(
        record=stages.composed(RecordConfig, "record", "record"),
        source=stages.composed(DataSourceConfig, "extract", "data", "data=sumo_merge"),
        lc=stages.composed(LaneChangeConfig, "extract", "lc"),
        roi=roi_cfg,
        samples=stages.composed(SampleConfig, "extract", "samples"),
    )


def study_name(plain: dict, data_hash: str, step: str) -> str:
    """``study_name``, the step, and a digest of what the trials depend on (space, weights,
    target, scenario, seeds, and the code the stage runs): the sqlite storage resumes a study
    only when rerun with the same settings and code (a larger ``n_trials`` continues it), never
    mixes trials of another config or of older code (a trial's distance is computed by it)."""
    import hashlib
    import json

    keys = (
        "calibrate",
        "steps",
        "demand_from_counts",
        "target",
        "start",
        "scenario",
        "sim",
        "roi",
        "seed",
        "trial_seeds",
        "trial_warmup_min",
        "extracted_dir",
    )
    code = code_hash("lcew.pipeline.calibrate")  # the module, also when run as __main__
    settings = {**{k: plain.get(k) for k in keys}, "data.hash": data_hash, "code": code}
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()
    return f"{plain['study_name']}-{step}-{digest[:8]}"


def run(cfg: DictConfig) -> dict:
    """The studies, step by step (resumed from their storage), the best trial of the last written
    as a scenario config, the noise floor, the recovery table and Fig. 12, one MLflow run with
    a child run per trial."""
    import mlflow  # heavy (seconds): only when the stage runs, not for --help
    import numpy as np
    import pandas as pd

    plain, cal_cfg, start, sim, roi_cfg, steps, seeds = typed_configs(cfg)
    target_cfg = plain["target"]
    paper = target_cfg["kind"] == "paper"
    # the scenario's own recording (the record stage's data set): the parameter-recovery check,
    # whose truth is the scenario's values; a user's recording (data=interaction) has none
    recovery_check = not paper and plain["data"]["name"] in plain["recordings_of_scenario"]
    extracted_dir = None if paper else require_upstream(cfg.extracted_dir, "extract")
    data_hash = "paper" if paper else hash_paths(extracted_dir)
    trial_setup = trial_setup_for(roi_cfg)
    out_scenario, out_dir = Path(cfg.out_scenario), Path(cfg.out_dir)
    if out_scenario.resolve().is_relative_to(out_dir.resolve()):  # out_dir is replaced as a whole
        raise ConfigError(
            "out_scenario", f"{out_scenario} lies inside out_dir ({out_dir}), which is replaced at the end"
        )
    if paper:
        target = paper_features(target_cfg["throughput_per_15min"], target_cfg["table1"])
        log.info("target: the paper's site (%s)", {k: v for k, v in target_cfg.items() if k != "kind"})
    else:
        target, region = target_features(extracted_dir, roi_cfg, cal_cfg)
        log.info(
            "target %s: %d minutes, %d TTC values, %.0f vehicles out and %s in (%s) per 15 min, "
            "merge area s %.0f-%.0f m",
            extracted_dir,
            len(target.traffic),
            len(target.ttc),
            target.throughput,
            " + ".join(f"{r:.0f}" for r in target.inflow),
            " + ".join(ORIGINS),
            *region,
        )
    # the demand from the target's entry counts, not searched (where it has counts)
    measured = demand_from_counts(target, cal_cfg.space) if plain["demand_from_counts"] else {}
    steps = searched_steps(steps, measured)
    if measured:
        log.info("demand from the target's counts: %s", {k: round(v, 1) for k, v in measured.items()})
    check_int("n_trials", plain["n_trials"], minimum=1)
    for step in steps:  # before any study, run or file exists: a target without a step's feature
        check_target(target, step.weights, file=None if paper else str(extracted_dir), step=step.name)
    with stage_run(
        cfg.tracking.store_dir,
        stages.experiment_name(cfg, "calibrate"),
        stage="calibrate",
        params=plain,
        run_name=f"study-{plain['study_name']}",
        tags={
            "optuna.storage": without_password(plain["storage"]),
            "data.hash": data_hash,
            "target": target_cfg["name"],
        },
    ) as parent:
        on_trial = trial_runs(mlflow.MlflowClient(), parent)
        tree = scenario_with(plain["scenario"], measured, cal_cfg.space)
        compositions = trial_compositions(target_cfg, steps)
        results = []
        for step in steps:
            study_cfg = StudySettings(
                storage=plain["storage"],
                name=study_name(plain, data_hash, step.name),
                n_trials=int(plain["n_trials"]),
                n_jobs=check_int("n_jobs", plain["n_jobs"], minimum=1),
                seed=check_int("seed", plain["seed"]),
                n_startup_trials=check_int("n_startup_trials", plain["n_startup_trials"], minimum=1),
                trial_seeds=seeds["trial_seeds"],
            )
            step_cfg = replace(cal_cfg, space=step.space, weights=step.weights)
            step_start = {k: v for k, v in start.items() if k in step.space}
            log.info("step %s: %s fitted to %s", step.name, list(step.space), list(step.weights))
            # the step's trials at the target's composition; the scenario written keeps its own
            share = compositions.get(step.name, ...)
            trial_tree = with_lc_share(tree, share)
            study, features = calibrate_study(
                study_cfg,
                scenario_tree=trial_tree,
                sim=sim,
                cfg=step_cfg,
                target=target,
                trial_setup=trial_setup,
                start=step_start,
                on_trial=lambda t, d, step=step.name: on_trial(t, d, step),
            )
            if not any(t.state.name == "COMPLETE" for t in study.trials):
                raise DataError(
                    f"no trial of step {step.name} completed (all pruned or failed)", field="n_trials"
                )
            best = study.best_trial
            best_tree = scenario_with(tree, best.params, step.space)
            if best.number not in features:  # from an earlier run of the study: simulate it again
                best_trial_tree = with_lc_share(best_tree, share)
                _, features[best.number] = run_trial(best_trial_tree, sim, step_cfg, target, trial_setup,
                                                     seeds=seeds["trial_seeds"])  # fmt: skip
            results.append((step, step_cfg, study, features, step_start, tree))
            tree = best_tree
        # the noise floor: the reference parameters simulated at other seeds. Recovery check
        # (the target is the scenario's own recording): its true values, which no trial can
        # beat but by seed luck; the paper's site or a real recording: the calibrated scenario,
        # whose distance at unseen seeds is the fit's honest value
        reference = plain["scenario"] if recovery_check else tree
        floor_steps = [(s.name, c, compositions.get(s.name, ...)) for s, c, *_ in results]
        n_jobs = check_int("n_jobs", plain["n_jobs"], minimum=1)
        floor = noise_floor(reference, sim, floor_steps, target, trial_setup, seeds["noise_seeds"], n_jobs)
        # the recovery check's reference is the truth: where it fits as well as the best trial,
        # the identifiability verdict counts it among the best (lcew.simulation.calibration)
        summary, recovery = study_summary(results, start, floor, plain["scenario"], truth=recovery_check)
        counted = measured_rows(measured, plain["scenario"], cal_cfg.space)
        recovery = pd.concat([counted, recovery], ignore_index=True) if len(counted) else recovery
        summary["demand_from_counts"] = int(bool(measured))
        summary.update({f"recovered_{r.parameter}": float(r.recovered) for r in counted.itertuples()})
        for origin, rate in zip(ORIGINS, target.inflow if target.inflow is not None else []):
            summary[f"target_inflow_{origin}_per_15min"] = float(rate)  # what best_inflow_* is set against
        if len(target.values("headway")):
            summary["target_headway_median_s"] = float(np.median(target.headway))
        if not recovery_check:  # no true values: the scenario's own are its defaults before the fit
            recovery = recovery.rename(columns={"true": "default"}).drop(
                columns=["error_share_of_range", "truth_counted"]
            )
        name = out_scenario.stem
        last = results[-1][2]
        write_scenario(out_scenario, tree, name, f"studies {', '.join(r[2].study_name for r in results)}")
        with atomic_dir(out_dir) as tmp:
            recovery.to_csv(tmp / "parameters.csv", index=False)
            (tmp / "parameters.md").write_text(recovery.to_markdown(index=False, floatfmt=".3f"))
            pd.concat(
                [r[2].trials_dataframe().assign(step=r[0].name) for r in results], ignore_index=True
            ).to_csv(tmp / "trials.csv", index=False)
            pd.DataFrame(floor).to_csv(tmp / "noise_floor.csv", index=False)
            first = results[0]
            best_feats = results[-1][3].get(last.best_trial.number)
            start_feats = first[3].get(0) if start else None
            figure = fig12(target, best_feats, start_feats)
            figure.savefig(tmp / "fig12.png", dpi=120)
        write_json(cfg.summary_file, summary)
        mlflow.log_metrics({k: float(v) for k, v in summary.items() if isinstance(v, (int, float))})
        for step, _, study, *_ in results:
            mlflow.log_params({f"best.{step.name}.{k}": v for k, v in study.best_params.items()})
        mlflow.log_figure(figure, "fig12.png")
        mlflow.log_table(recovery, artifact_file="parameters.json")
        mlflow.log_artifact(str(out_scenario))
        log.info("calibrated scenario %s:\n%s", out_scenario, recovery.to_string(index=False))
    return summary


def searched_steps(steps: list[Step], measured: dict[str, float]) -> list[Step]:
    """The steps without the parameters ``measured`` sets (name -> value); a step left with none
    is dropped, and none left is an error (there would be nothing to calibrate)."""
    out = []
    for step in steps:
        space = {n: p for n, p in step.space.items() if n not in measured}
        if space:
            out.append(replace(step, space=space))
        else:
            log.info("step %s: every parameter measured, nothing to search", step.name)
    if not out:
        raise ConfigError(
            "steps",
            "every parameter is read from the target's counts: nothing to search (demand_from_counts=false)",
        )
    return out


def trial_compositions(target_cfg: dict, steps: list) -> dict:
    """Step name -> the LC share (``scenario.demand.lc_share``) its trials run at, from the
    target's ``lc_share``; a step it does not name runs at the scenario's own composition."""
    given = target_cfg.get("lc_share") or {}
    names = [s.name for s in steps]
    for name, share in given.items():
        if name not in names:
            raise ConfigError(f"target.lc_share.{name}", f"names no step (steps: {', '.join(names)})")
        if share is not None and not (isinstance(share, (int, float)) and 0.0 <= share <= 1.0):
            raise ConfigError(f"target.lc_share.{name}", f"must be null or lie in [0, 1], got {share!r}")
    return dict(given)


def with_lc_share(tree: dict, share) -> dict:
    """``tree`` with its demand's LC share set to ``share`` (``...``: unchanged)."""
    if share is ...:
        return tree
    return {**tree, "demand": {**tree["demand"], "lc_share": share}}


def noise_floor(tree: dict, sim, steps: list, target, trial_setup, seeds, n_jobs: int = 1) -> list[dict]:
    """Per noise seed and step ``(name, config, LC share or ...)``: the distance of ``tree``
    simulated at that seed (one recording per seed and composition, the distances of every
    step at that composition read off its features). The seeds run ``n_jobs`` at a time, each
    in its own process (one libsumo each); the rows come in seed order whatever ``n_jobs``."""
    from joblib import Parallel, delayed

    args = (tree, sim, steps, target, trial_setup)
    if n_jobs == 1 or len(seeds) == 1:
        per_seed = [_floor_rows(seed, *args) for seed in seeds]
    else:
        per_seed = Parallel(n_jobs=min(n_jobs, len(seeds)), backend="loky")(
            delayed(_floor_rows)(seed, *args) for seed in seeds
        )
    return [row for rows in per_seed for row in rows]


def _floor_rows(seed: int, tree: dict, sim, steps: list, target, trial_setup) -> list[dict]:
    rows, recorded = [], {}
    for name, step_cfg, share in steps:
        if share not in recorded:
            recorded[share] = run_trial(with_lc_share(tree, share), sim, step_cfg, target, trial_setup,
                                        seeds=(seed,))[1]  # fmt: skip
        feats = recorded[share]
        if feats is None:  # the recording gave no extraction
            dist = {k: MISSING_DISTANCE for k in step_cfg.weights}
            dist["total"] = MISSING_DISTANCE * sum(step_cfg.weights.values())
        else:
            dist = distances(target, feats, step_cfg.weights, *step_cfg.tolerances())
        rows.append({"step": name, "seed": int(seed), **dist})
    return rows


def trial_runs(client, parent):
    """The callback that records each finished trial as a child run of the study's run."""

    def on_trial(t, dist, step: str) -> None:
        child = client.create_run(
            parent.info.experiment_id,
            run_name=f"{step}-trial-{t.number}",
            tags={
                "mlflow.parentRunId": parent.info.run_id,
                "optuna.trial": str(t.number),
                "calibrate.step": step,
                "state": t.state.name,
            },
        )
        for k, v in t.params.items():
            client.log_param(child.info.run_id, k, v)
        for k, v in (dist or {}).items():
            client.log_metric(child.info.run_id, f"distance_{k}", v)
        for step_no, v in t.intermediate_values.items():
            client.log_metric(child.info.run_id, "distance_partial", v, step=step_no)
        client.set_terminated(child.info.run_id, "FINISHED" if t.state.name == "COMPLETE" else "KILLED")
        shown = {k: round(v, 3) for k, v in (dist or {}).items()}
        log.info("%s trial %d %s: %s", step, t.number, t.state.name, shown)

    return on_trial


def study_summary(results, start: dict, floor: list[dict], scenario_tree: dict, truth: bool):
    """Per step: trials, the distances before (the start trial), after (the best, mean over the
    trial seeds) and of the noise floor (mean and sd over the noise seeds), whether the best
    lies within the floor, how many trials do; each parameter's recovery. Also the recovery
    table of all steps with the floor's verdict."""
    import numpy as np
    import pandas as pd

    out, tables = {}, []
    for step, _, study, features, step_start, _ in results:
        name = step.name
        best = study.best_trial
        feats = features.get(best.number)
        if feats is not None:  # what the best trial simulated (pooled over its seeds)
            out[f"{name}/best_throughput_per_15min"] = float(feats.throughput)
            for origin, rate in zip(ORIGINS, feats.inflow if feats.inflow is not None else []):
                out[f"{name}/best_inflow_{origin}_per_15min"] = float(rate)
            if len(feats.values("headway")):
                out[f"{name}/best_headway_median_s"] = float(np.median(feats.headway))
            for cls, share in zip(RISK_CLASSES, feats.table1 if feats.table1 is not None else []):
                out[f"{name}/best_table1_{cls}"] = float(share)
        done = [t for t in study.trials if t.state.name == "COMPLETE"]
        first = study.trials[0] if start and any(k in step.space for k in start) else None
        before = {k.removeprefix("distance_"): v for k, v in (first.user_attrs if first else {}).items()}
        after = {k.removeprefix("distance_"): v for k, v in best.user_attrs.items()}
        totals = np.array([r["total"] for r in floor if r["step"] == name])
        floor_mean = float(totals.mean())
        floor_sd = float(totals.std(ddof=1)) if len(totals) > 1 else 0.0
        band = floor_mean + 2 * floor_sd
        reference_fits = truth and best.value <= band  # the truth cannot be ranked apart from the best
        recovery = recovery_table(study, scenario_tree, step.space, step_start, reference_fits)
        recovery = recovery.assign(step=name, truth_counted=reference_fits)
        out.update(
            {
                f"{name}/trials": len(study.trials),
                f"{name}/trials_complete": len(done),
                f"{name}/trials_pruned": sum(t.state.name == "PRUNED" for t in study.trials),
                f"{name}/best_trial": best.number,
                **{f"{name}/distance_after_{k}": v for k, v in after.items()},
                **{f"{name}/distance_before_{k}": v for k, v in before.items()},
                f"{name}/noise_floor_mean": floor_mean,
                f"{name}/noise_floor_sd": floor_sd,
                # trials no worse than the reference at other seeds (mean + 2 sd): the objective
                # cannot rank these apart from it
                f"{name}/trials_within_noise": int(sum(t.value <= band for t in done)),
                **({f"{name}/truth_counted_among_best": int(reference_fits)} if truth else {}),
                **{f"recovered_{r.parameter}": float(r.recovered) for r in recovery.itertuples()},
            }
        )
        tables.append(recovery)
    return out, pd.concat(tables, ignore_index=True)


@stages.stage_main("calibrate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
