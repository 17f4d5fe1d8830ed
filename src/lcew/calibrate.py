"""Stage `calibrate`: the SUMO scenario fitted to an extracted data set with Optuna, written
as a scenario config that ``simulate scenario=<name>`` takes (``python -m lcew.calibrate
data=interaction n_trials=60``); see :mod:`lcew.simulation.calibration`."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from omegaconf import DictConfig

from lcew import stages
from lcew.config import check_int, from_mapping
from lcew.data.roi import RoiConfig
from lcew.errors import ConfigError, require_upstream
from lcew.extract import typed_configs as extract_configs
from lcew.simulation.calibration import CalibrationConfig, Parameter, StudySettings, calibration_stage
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.tracking import hash_paths


def typed_configs(cfg: DictConfig):

    plain = stages.resolved(cfg)
    cal = dict(plain["calibrate"])
    space = {}
    for name, spec in (cal.pop("space") or {}).items():
        if not isinstance(spec, dict) or not {"path", "low", "high"} <= set(spec):
            raise ConfigError(f"calibrate.space.{name}", "needs path, low and high")
        space[name] = from_mapping(Parameter, spec, f"calibrate.space.{name}")
    if not space:
        raise ConfigError("calibrate.space", "names no parameter")
    cal_cfg = from_mapping(CalibrationConfig, {**cal, "space": space}, "calibrate")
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

    plain, cal_cfg, start, sim, roi = typed_configs(cfg)
    require_upstream(cfg.extracted_dir, "extract")

    data_hash = hash_paths(cfg.extracted_dir)
    extract_cfg = stages.compose_stage("extract", [])  # trials are extracted like the target

    _, lc, _, samples = extract_configs(extract_cfg)
    return calibration_stage(
        extracted_dir=Path(cfg.extracted_dir),
        scenario_tree=plain["scenario"],
        sim=sim,
        cal_cfg=cal_cfg,
        roi_cfg=roi,
        extract_cfgs=(lc, roi, samples),
        start=start,
        study_cfg=StudySettings(
            storage=plain["storage"],
            name=study_name(plain, data_hash),
            n_trials=check_int("n_trials", plain["n_trials"], minimum=1),
            n_jobs=check_int("n_jobs", plain["n_jobs"], minimum=1),
            seed=check_int("seed", plain["seed"]),
            n_startup_trials=check_int("n_startup_trials", plain["n_startup_trials"], minimum=1),
        ),
        data_hash=data_hash,
        out_scenario=Path(cfg.out_scenario),
        out_dir=Path(cfg.out_dir),
        summary_file=Path(cfg.summary_file),
        store_dir=cfg.tracking.store_dir,
        experiment=stages.experiment_name(cfg, "calibrate"),
        params=plain,
    )


@stages.stage_main("calibrate")
def main(cfg: DictConfig) -> dict:
    return run(cfg)


if __name__ == "__main__":
    main()
