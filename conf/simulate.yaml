# Closed-loop evaluation in SUMO (paper §4), one cell:
#   lcew-simulate warning=lcew penetration=0.15 seed=2
#   lcew-simulate --multirun hydra/launcher=joblib warning=none,ttc,lcew,placebo penetration=0.05,0.15,0.25
# warning=none warns nobody, at the penetration's demand (closed_loop.penetration_as=lc_demand):
# the pipeline runs it at every penetration and Table 3 pairs it by penetration and seed.
defaults:
  - common
  - paths: default
  - scenario: on_ramp_merge
  - sim: default
  - warning: lcew
  - roi: default
  - mi_settings: default     # the MI estimate the predictor's adjacency was built with
  - _self_
  - data: sumo_merge         # after _self_: a data set's config may set its MI window

penetration: 0.05            # share of vehicles carrying the warner
seed: 1                      # evaluation seed: paired across warnings (never the recording's)
sim:
  seed: ${seed}
  penetration: ${penetration}

closed_loop:
  measured_min: 15.0         # after sim.warmup_min (5 min)
  # the paper's penetration (Table 3's footnote): LC vehicles with the warner / all vehicles --
  # lc_demand: the cell's demand has that LC share (scenario.demand.lc_share: mainline drivers
  # asked to change beside the ramp's merges), so LC demand rises with it in every arm, and so
  # many of its LC vehicles carry the warner that they are p of all vehicles; equipped_share: a
  # share of all vehicles equipped at the scenario's free demand (the earlier reading)
  penetration_as: lc_demand
  lc_v_lat_threshold: 0.2
  ego_from: intent           # intent: an LC process (an ego) from SUMO's blinker on; lateral: from lateral motion only
  lc_hold_s: 1.0
  speed_reaction_share: 0.5  # speed adjustment vs shorter response time, drawn uniformly
  reaction_duration_s: 1.0
  defer_assertive_factor: 0.5  # a warned ego still at its LC intent needs 2x the gaps (SL2015 lcAssertive x 0.5) for the reaction's duration; 1: never
  jerk_window_s: 1.0
  exit_margin_m: 10.0        # states kept past the segment end (throughput crossings)
  ssm_drac_threshold: 0.5    # SSM device: conflicts logged above this DRAC (m/s^2)
  # how long a warned driver keeps the 1.3 s response time: warning -- while warned and
  # reaction_duration_s after (the default: a warning's dose is then the warning's own, which a
  # placebo can match); lc -- until the LC process ends (a warning early in the LC lasts longer:
  # a placebo placed at random got 1.03-1.65x LCEW's warned seconds); trip -- for the rest of the trip
  response_time_scope: warning
  ego_kinds: [mainline, ramp] # whose LC processes are warned: the LC kinds the predictor was trained on
  drac_thresholds: [2.4, 3.0] # m/s^2: the summary's shares of LC vehicles above each max DRAC
  ttc_levels_s: [1.5, 3.0]    # s: ... and below each min TTC (as follower or leader)
  warning_lead_window_s: 5.0  # a warning episode begun this long before an ego's conflict (TTC < 1.5 s) warned of it
  mdrac_prt_s: 1.0            # s: MDRAC (Kuang et al. 2015) = closing speed / (2 (TTC - PRT)); inf when TTC <= PRT
  pet_levels_s: [1.0]         # s: the summary's share of LC vehicles whose lane change left a PET below each
  reaction_min_magnitude: 0.05  # m/s^2: the reaction fits (Fig. 13) cover [this, max]
  reaction_max_accel: 3.0
  reaction_max_decel: 4.5
  leader_look_ahead_m: 100.0   # an accelerating reaction is capped by a leader this close
  min_lateral_overlap_m: 0.5 # DRAC: a leader overlaps the follower laterally by at least this
ssm_check: false             # also run SUMO's SSM device and compare its DRAC with ours
checkpoint: ${paths.models}/stgcnn_mi/h${warning.horizon}/seed0/best.ckpt
# placebo: matched to LCEW's cell of the same penetration and seed (placebo_rate_from).
# episodes (default): each vehicle gets LCEW's warning episodes of it (number, durations,
# locations) at random times within its LC window -- the same dose, unrelated to conflicts
# (src/lcew/simulation/placebo.py); rate: warns at LCEW's measured rate per ego-step (and front
# share), unless warning.placebo_rate is set > 0 (the earlier placebo: it got 1.5x LCEW's dose)
placebo_match: episodes
placebo_rate_from: simulations/lcew/p${penetration}/seed${seed}/summary.json
record_seed: 12345           # the recording's seed, which evaluation must not reuse
extracted_dir: ${paths.extracted}   # accelerations for the reaction fits (Fig. 13)
progress: true
# torch threads of a cell (0: torch's default, all cores). The warner's batches are small and
# the grid runs cells in parallel processes: more threads only spin (two 2-thread cells on 2
# cores made the CV predictor 35x slower: 4.7 vs 0.13 ms a step)
threads: 1
out_dir: simulations/${warning.kind}/p${penetration}/seed${seed}

hydra:
  help:                      # `lcew-simulate --help`
    header: |-
      lcew-simulate: one closed-loop SUMO cell (warning x penetration x seed) with the online Warner; --multirun for the grid.
      Reads: conf/scenario/, the predictor (checkpoint= a path or models:/name@alias), data/extracted/<data>/ (ROI rule, recording seed)
      Writes: simulations/<warning>/p<pen>/seed<seed>/ (summary.json, per-vehicle parquet, reactions), one MLflow run per cell
