# Stage `calibrate`: fit the SUMO scenario to an extracted data set (paper Fig. 12) with Optuna.
#   lcew-calibrate data=interaction n_trials=60       (after extracting licensed data)
# Default (dvc repro): the parameter-recovery check — the target is the recording of
# conf/scenario/on_ramp_merge.yaml, and the search starts from a scenario moved off it (`start`).
defaults:
  - common
  - paths: default
  - scenario: on_ramp_merge  # the scenario searched: its values outside `space` stay as they are
  - sim: default
  - roi: default             # the extraction's ROI (Table 1 pairs) for the TTC feature
  - _self_
  - data: sumo_merge         # the target: any extracted data set

study_name: calibrate-${data.name}
storage: sqlite:///optuna/calibrate.db   # resumes: a rerun adds trials up to n_trials
n_trials: 16
n_jobs: 2                    # trials at a time, each in its own process (one libsumo each)
seed: 0                      # TPE sampler; trials run in synchronous batches, so seed -> same study
n_startup_trials: 4          # random trials before TPE, and before the pruner may act
trial_seed: 7                # SUMO seed of every trial (another than the recording's 12345)
trial_warmup_min: 3.0        # simulated warm-up before a trial records
calibrate:
  trial_minutes: 8.0         # simulated minutes recorded per trial
  ttc_max_s: 10.0            # TTC feature: finite values up to this
  min_minutes: 3             # a trial reports its speed/density distance every minute; prunable after this
  prune_percentile: 75.0     # ... when worse than this percentile of the completed trials at that minute
  weights: {speed: 1.0, density: 1.0, ttc: 1.0}   # objective = sum of weight x Wasserstein / target std
  space:                     # name: {path in the scenario config, low, high}
    mainline_veh_h: {path: demand.mainline_veh_h, low: 1800.0, high: 3400.0}
    ramp_veh_h: {path: demand.ramp_veh_h, low: 500.0, high: 1300.0}
    cc0: {path: drivers.min_gap, low: 1.0, high: 3.0}
    cc1: {path: drivers.headway_unwarned, low: 0.9, high: 2.5}
    cc2: {path: drivers.vtype_attributes.cc2, low: 2.0, high: 8.0}
    lcAssertive: {path: drivers.lc_assertive_median, low: 0.5, high: 2.0}
    lcCooperative: {path: drivers.vtype_attributes.lcCooperative, low: 0.3, high: 1.0}
    lcSpeedGain: {path: drivers.vtype_attributes.lcSpeedGain, low: 0.5, high: 3.0}
start:                       # the first trial (null: none); the others at the scenario's values
  cc1: 2.3
  mainline_veh_h: 2000.0

extracted_dir: ${paths.extracted}
out_scenario: conf/scenario/calibrated_${data.name}.yaml   # simulate scenario=calibrated_<data>
out_dir: reports/${data.name}/calibrate
summary_file: metrics/${data.name}/calibrate.json   # distances and recovered values (the report's Fig. 12 section)
progress: true

hydra:
  help:                      # `lcew-calibrate --help`
    header: |-
      lcew-calibrate: an Optuna study fitting the SUMO scenario's demand and driver parameters to an extraction (per-minute speed, density, TTC of LC vehicles).
      Reads: data/extracted/<data>/, conf/scenario/
      Writes: conf/scenario/calibrated_<data>.yaml, reports/<data>/calibrate/, metrics/<data>/calibrate.json, optuna/studies.db, MLflow runs
