# Stage `calibrate`: fit the SUMO scenario to data (paper Fig. 12) with Optuna, in two steps.
#   lcew-calibrate target=paper                        (the paper's site: Table 1, throughput)
#   lcew-calibrate data=interaction n_trials=30        (after extracting licensed data)
# Default (dvc repro): the parameter-recovery check — the target is the recording of
# conf/scenario/on_ramp_merge.yaml, and the search starts from a scenario moved off it (`start`).
defaults:
  - common
  - paths: default
  - scenario: on_ramp_merge  # the scenario searched: its values outside `space` stay as they are
  - sim: default
  - roi: default             # the extraction's ROI (Table 1 pairs) for the TTC feature
  - _self_
  - data: sumo_merge         # the extracted data set (the target with target=extraction)
  - target: extraction       # what the scenario is fitted to: extraction | paper (conf/target/)

study_name: calibrate-${target.name}
storage: sqlite:///optuna/calibrate.db   # resumes: a rerun adds trials up to n_trials
n_trials: 8                  # per step (dvc repro: params.yaml grids.calibration_trials)
n_jobs: 2                    # trials at a time, each in its own process (one libsumo each)
seed: 0                      # TPE sampler; trials run in synchronous batches, so seed -> same study
n_startup_trials: 4          # random trials before TPE, and before the pruner may act
# SUMO seeds every trial records (its distance is their mean: one seed's noise does not pick the
# winner), all others than the recording's 12345; the noise floor simulates the reference
# parameters (recovery: the recording's own; paper: the calibrated ones) at other seeds again
trial_seeds: [7, 8, 9]
noise_seeds: [21, 22, 23]
trial_warmup_min: 3.0        # simulated warm-up before a trial records
calibrate:
  trial_minutes: 5.0         # simulated minutes recorded per trial and seed
  ttc_max_s: 10.0            # TTC feature: finite values up to this
  min_minutes: 3             # a trial reports its speed/density distance every minute; prunable after this
                             # (only in a step that fits nothing else: the default steps never prune)
  prune_percentile: 75.0     # ... when worse than this percentile of the completed trials at that minute
  throughput_tolerance: 0.05 # a 5 % throughput error counts 1
  share_tolerance: 0.05      # Table 1: a summed share error of 0.05 counts 1
  unserved_tolerance: 0.05   # a trial holding 5 % of its demand back at the entry: 1 (target 0)
  inflow_tolerance: 0.05     # entries per origin (mainline, ramp): a summed error of 5 % of the
                             # target's inflow counts 1 (Poisson noise of the default 30-min
                             # recording's counts: ~3 %, computed, not measured)
  headway_tolerance_s: 0.1   # time headways: a Wasserstein distance of one frame (10 Hz) counts 1
  headway_min_speed_mps: 2.0 # headways of followers faster than this (a standing queue has gaps, not headways)
  headway_max_s: 6.0         # ... and at most this long (car following; beyond: free flow)
  held_back_s: 60.0          # held back: at the segment this long after its departure, or not yet
                             # (free flow from either entry: 9-16 s; default demand: max 16 s)
  exit_margin_m: 10.0        # a track ending this close to the road's end left it
  entry_margin_m: 20.0       # ... beginning this close to its origin's upstream edge entered
                             # (the recorded area's edge may cut the lanes at a slant)
  space:                     # name: {path in the scenario config, low, high}
    # demand down to the paper's 410 vehicles in 15 min (1640 veh/h in all) and up to congestion
    mainline_veh_h: {path: demand.mainline_veh_h, low: 1000.0, high: 3400.0}
    ramp_veh_h: {path: demand.ramp_veh_h, low: 200.0, high: 1300.0}
    cc0: {path: drivers.min_gap, low: 1.0, high: 3.0}
    cc1: {path: drivers.headway_unwarned, low: 0.9, high: 2.5}
    cc2: {path: drivers.vtype_attributes.cc2, low: 2.0, high: 8.0}
    lcAssertive: {path: drivers.lc_assertive_median, low: 0.5, high: 2.0}
    lcCooperative: {path: drivers.vtype_attributes.lcCooperative, low: 0.3, high: 1.0}
    lcSpeedGain: {path: drivers.vtype_attributes.lcSpeedGain, low: 0.5, high: 3.0}
# The demand per origin read from the target's entry counts (veh/h = entries per 15 min x 4), as
# a traffic engineer sets it before fitting the drivers, and not searched: the traffic step then
# searches the car following alone. A target without counts (target=paper) searches it; false:
# search it anyway. In parameters.csv its rows say "measured" (step "counts")
demand_from_counts: true
# Two steps, one study each: the traffic state first (demand and car following), then, from its
# best, the lane changes (gap acceptance, cooperation). Per target, the features each step fits
steps:
  traffic:
    parameters: [mainline_veh_h, ramp_veh_h, cc0, cc1, cc2]
    weights:
      # unserved: no recording shows the demand its entry could not take (a penalty, target 0):
      # without it, every demand above the merge's capacity fits alike (src/lcew/simulation/calibration.py)
      # inflow: the entry counts per origin, where a traffic engineer reads the demand from: the
      # speeds, densities and outflow of a merge at capacity are the same for every mainline /
      # ramp split that fills it (the recovery check fitted 1289 ramp veh/h for 900 without them)
      # headway: cc1 and cc2 compensate in speeds, densities and flows (40 trials fitted cc1 2.45 s,
      # cc2 3.1 m for 1.7 s, 8 m as well as the truth), not in the followers' time headways
      extraction: {speed: 1.0, density: 1.0, throughput: 1.0, inflow: 1.0, headway: 1.0, unserved: 1.0}
      paper: {throughput: 1.0, unserved: 1.0}  # the target=... kind's features
  lane_changes:
    parameters: [lcAssertive, lcCooperative, lcSpeedGain]
    weights:
      extraction: {ttc: 1.0, table1: 1.0}
      paper: {table1: 1.0}
start:                       # the first trial of its step (null: none); the others at the scenario's values
  cc1: 2.3
  mainline_veh_h: 2000.0     # where the demand is searched (demand_from_counts false, or no counts)

extracted_dir: ${paths.extracted}
# data sets the record stage simulated from `scenario`: calibrating to one is the recovery check
# (its values are the truth, the noise floor simulates them, parameters.csv has the errors); any
# other (data=interaction) is a real recording: the floor simulates the calibrated scenario
recordings_of_scenario: [sumo_merge]
out_scenario: conf/scenario/calibrated_${target.name}.yaml   # simulate scenario=calibrated_<target>
out_dir: reports/${target.name}/calibrate
summary_file: metrics/${target.name}/calibrate.json   # distances and recovered values (the report's Fig. 12 section)
progress: true

hydra:
  callbacks:
    optuna_storage:          # a multirun creates the storage's tables once, before its cells start
      _target_: lcew.pipeline.tune.CreateStudyCallback
      storage: ${storage}
  help:                      # `lcew-calibrate --help`
    header: |-
      lcew-calibrate: two Optuna studies fitting the SUMO scenario, first its demand and car following, then its lane changes, to an extraction (per-minute speed, density, throughput; TTC of LC vehicles, Table 1) or to the paper's site (target=paper: Table 1, throughput), each trial over several SUMO seeds, against the noise floor.
      Reads: data/extracted/<data>/, conf/scenario/
      Writes: conf/scenario/calibrated_<target>.yaml, reports/<target>/calibrate/, metrics/<target>/calibrate.json, optuna/calibrate.db, MLflow runs
