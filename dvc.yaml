# The LCEW pipeline. Every stage command is a Hydra app (conf/<stage>.yaml); its deps name the
# code and config it uses, so a change reruns exactly the stages that depend on it.
stages:
  record:
    cmd: python -m lcew.record progress=false
    deps:  # the recording's code (not the closed-loop code beside it)
      - src/lcew/record.py
      - src/lcew/simulation/config.py
      - src/lcew/simulation/scenario.py
      - src/lcew/simulation/runner.py
      - src/lcew/simulation/recorder.py
      - src/lcew/simulation/map_export.py
      - src/lcew/data/lanelet2.py
      - src/lcew/data/lane_changes.py
      - src/lcew/io.py
    params:
      - conf/record.yaml:
      - conf/scenario/on_ramp_merge.yaml:
      - conf/sim/default.yaml:
    outs:
      - data/raw/sumo_merge
    metrics:
      - metrics/record_summary.json:
          cache: false
    plots:
      - metrics/record_per_minute.csv:
          x: minute
          y: mean_speed_mps
          cache: false

  extract:
    cmd: python -m lcew.extract
    deps:
      - data/raw/sumo_merge
      - src/lcew/extract.py
      - src/lcew/data
      - src/lcew/io.py
    params:
      - conf/extract.yaml:
      - conf/data/sumo_merge.yaml:
    outs:
      - data/extracted/sumo_merge
    metrics:
      - metrics/sumo_merge/extract_summary.json:
          cache: false
    plots:
      - metrics/sumo_merge/table1.csv:
          x: proportion
          y: risk_type
          template: bar_horizontal
          cache: false

  mi:
    cmd: python -m lcew.mi progress=false
    deps:
      - data/extracted/sumo_merge
      - src/lcew/mi.py
      - src/lcew/kernels
      - src/lcew/data/samples.py
    params:
      - conf/mi.yaml:
    outs:
      - data/adjacency/sumo_merge
    metrics:
      - metrics/sumo_merge/mi_summary.json:
          cache: false

  train:
    matrix:
      model: ${grids.models}
      horizon: ${grids.horizons}
      seed: ${grids.train_seeds}
    cmd: python -m lcew.train model=${item.model} horizon=${item.horizon} seed=${item.seed} progress=false
    deps:  # the code training runs (not the evaluation code beside it)
      - data/extracted/sumo_merge
      - data/adjacency/sumo_merge
      - src/lcew/train.py
      - src/lcew/models/stgcnn.py
      - src/lcew/models/module.py
      - src/lcew/models/data.py
      - src/lcew/models/training.py
      - src/lcew/models/metrics.py
      - src/lcew/kernels/adjacency.py
      - src/lcew/kernels/precompute.py
      - src/lcew/data/samples.py
      - src/lcew/data/extraction.py
    params:
      - conf/train.yaml:
      - conf/model/base.yaml:
      - conf/model/${item.model}.yaml:
    outs:
      # persist: an interrupted cell resumes from its last checkpoint (only if its config is unchanged)
      - models/${item.model}/h${item.horizon}/seed${item.seed}:
          persist: true

  evaluate:
    cmd: python -m lcew.evaluate
    deps:
      - models
      - data/extracted/sumo_merge
      - data/adjacency/sumo_merge
      - src/lcew/evaluate.py
      - src/lcew/models
      - src/lcew/risk
    params:
      - conf/evaluate.yaml:
    outs:
      - reports/sumo_merge/table2
    metrics:
      - metrics/sumo_merge/table2.json:
          cache: false
      - metrics/sumo_merge/warnings.json:
          cache: false

  # Closed-loop evaluation (paper §4), one SUMO run per cell. DESIGN.md's matrix
  # warning x penetration x seed, split by warning so that each cell depends on what it uses:
  # no warning ignores the penetration (one run per seed), only LCEW reads the checkpoint.
  simulate_none:
    matrix:
      seed: ${grids.eval_seeds}
    cmd: python -m lcew.simulate warning=none penetration=0.0 seed=${item.seed} progress=false
    deps:
      - data/extracted/sumo_merge
      - src/lcew/simulate.py
      - src/lcew/stages.py
      - src/lcew/simulation/closed_loop.py
      - src/lcew/simulation/reactions.py
      - src/lcew/simulation/metrics.py
      - src/lcew/simulation/runner.py
      - src/lcew/simulation/scenario.py
      - src/lcew/simulation/config.py
      - src/lcew/simulation/recorder.py
      - src/lcew/data/lane_changes.py
    params:
      - conf/simulate.yaml:
      - conf/scenario/on_ramp_merge.yaml:
      - conf/sim/default.yaml:
    outs:
      - simulations/none/p0.0/seed${item.seed}

  simulate_ttc:
    matrix:
      penetration: ${grids.penetrations}
      seed: ${grids.eval_seeds}
    cmd: python -m lcew.simulate warning=ttc penetration=${item.penetration} seed=${item.seed} progress=false
    deps:
      - data/extracted/sumo_merge
      - src/lcew/simulate.py
      - src/lcew/stages.py
      - src/lcew/simulation/closed_loop.py
      - src/lcew/simulation/reactions.py
      - src/lcew/simulation/metrics.py
      - src/lcew/simulation/runner.py
      - src/lcew/simulation/scenario.py
      - src/lcew/simulation/config.py
      - src/lcew/simulation/recorder.py
      - src/lcew/data/lane_changes.py
      - src/lcew/risk
      - src/lcew/data/roi.py
    params:
      - conf/simulate.yaml:
      - conf/scenario/on_ramp_merge.yaml:
      - conf/sim/default.yaml:
    outs:
      - simulations/ttc/p${item.penetration}/seed${item.seed}

  simulate_lcew:
    matrix:
      penetration: ${grids.penetrations}
      seed: ${grids.eval_seeds}
    cmd: python -m lcew.simulate warning=lcew penetration=${item.penetration} seed=${item.seed} progress=false
    deps:
      - data/extracted/sumo_merge
      - src/lcew/simulate.py
      - src/lcew/stages.py
      - src/lcew/simulation/closed_loop.py
      - src/lcew/simulation/reactions.py
      - src/lcew/simulation/metrics.py
      - src/lcew/simulation/runner.py
      - src/lcew/simulation/scenario.py
      - src/lcew/simulation/config.py
      - src/lcew/simulation/recorder.py
      - src/lcew/data/lane_changes.py
      - src/lcew/risk
      - src/lcew/data/roi.py
      - src/lcew/kernels
      - src/lcew/models
      - models/stgcnn_mi/h20/seed0/best.ckpt
      - conf/mi.yaml
    params:
      - conf/simulate.yaml:
      - conf/scenario/on_ramp_merge.yaml:
      - conf/sim/default.yaml:
    outs:
      - simulations/lcew/p${item.penetration}/seed${item.seed}

  # the no-warning run of one seed again, with SUMO's SSM device logging DRAC (passive: the
  # same dynamics), to cross-check our DRAC definition
  ssm_check:
    cmd: python -m lcew.simulate warning=none penetration=0.0 seed=${grids.ssm_check_seed} ssm_check=true out_dir=reports/ssm_check progress=false
    deps:
      - data/extracted/sumo_merge
      - src/lcew/simulate.py
      - src/lcew/stages.py
      - src/lcew/simulation/closed_loop.py
      - src/lcew/simulation/reactions.py
      - src/lcew/simulation/metrics.py
      - src/lcew/simulation/runner.py
      - src/lcew/simulation/scenario.py
      - src/lcew/simulation/config.py
      - src/lcew/simulation/recorder.py
      - src/lcew/data/lane_changes.py
    params:
      - conf/simulate.yaml:
      - conf/scenario/on_ramp_merge.yaml:
      - conf/sim/default.yaml:
    outs:
      - reports/ssm_check

  table3:
    cmd: python -m lcew.table3
    deps:
      - simulations
      - reports/ssm_check
      - src/lcew/table3.py
      - src/lcew/simulation/table3.py
    params:
      - conf/table3.yaml:
    outs:
      - reports/table3
    metrics:
      - metrics/table3.json:
          cache: false
