# Stage `record`: a naturalistic SUMO run written as INTERACTION-format trackfiles + lanelet2 map.
defaults:
  - common
  - scenario: on_ramp_merge
  - sim: default
  - _self_

record:
  duration_min: 30.0         # after sim.warmup_min: 792 LC events, 2866 samples, 472 ramp merges (at 1200 + 900 veh/h)
  position_noise_std: 0.1    # m, drone-like Gaussian noise on x and y
  lane_change_persist_s: 1.0 # a lane change counts when the new lane is held this long

out_dir: data/raw/${scenario.name}
summary_file: metrics/record_summary.json
metrics_file: metrics/record.json         # the headline numbers (dvc metrics)
per_minute_file: metrics/record_per_minute.csv
progress: true

hydra:
  help:                      # `lcew-record --help`
    header: |-
      lcew-record: a naturalistic SUMO run of the on-ramp scenario (no warnings), written as INTERACTION trackfiles and a lanelet2 map: the embedded default data set.
      Reads: conf/scenario/, conf/sim/ (nothing from disk)
      Writes: data/raw/<scenario>/ (trackfile, map), metrics/record.json, record_summary.json, record_per_minute.csv, one MLflow run
