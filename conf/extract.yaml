# Stage `extract`: road frame, LC processes, ROI, Table 1, samples (docs/decisions.md).
defaults:
  - common
  - _self_                   # before data: a data set's config may set its sample lengths
  - data: sumo_merge
  - roi: default

lc:                          # complete LC processes (paper §3.1)
  persist_s: 1.0             # the new lane must be held this long after the crossing
  v_lat_threshold: 0.2       # m/s: |lateral velocity| below this = no lateral motion
  max_lookback_s: 5.0        # search window for the start before the crossing
  max_lookahead_s: 8.0       # ... and for the end after it (congested LCs settle slowly)
  centre_tol_m: 0.8          # end: within this of the new lane's centre
  kinds: [mainline]          # mainline (discretionary LCs) and/or ramp (merges)
  crossing_s_range: auto     # auto: the merge area found in the map; null: anywhere; [lo, hi]
  v_lat_smoothing_frames: 1  # centred moving average of v_d (1 = none)
  complete_only: true

samples:
  obs_frames: 20             # T_obs: 2 s of history
  future_frames: 40          # the longest horizon in params.yaml grids.horizons
  stride: 10                 # anchor frames every 1 s of an LC process (cost of mi and train scales with it)
  test_share: 0.2            # of the LC events (paper §3.3)
  val_share: 0.4             # of the remaining events
  seed: 0

figures:
  events: 4                  # LC events drawn in the road frame (MLflow artifact)
  seed: 0

out_dir: data/extracted/${data.name}
summary_file: metrics/${data.name}/extract_summary.json
metrics_file: metrics/${data.name}/extract.json   # the headline numbers (dvc metrics)
table1_file: metrics/${data.name}/table1.csv

hydra:
  help:                      # `lcew-extract --help`
    header: |-
      lcew-extract: trackfiles + lanelet2 map -> road frame (s, d, lanes), complete LC processes, ROI members, Table 1, samples split by LC event.
      Reads: data.path (trackfiles .csv/.csv.gz/.parquet and an .osm/.osm_xy map; data=interaction for real INTERACTION files)
      Writes: data/extracted/<data>/ (tracks, events, roi, samples parquet), metrics/<data>/extract.json, extract_summary.json, table1.csv, one MLflow run
