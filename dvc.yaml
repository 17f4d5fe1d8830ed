# The LCEW pipeline. Every stage command is a Hydra app (conf/<stage>.yaml); its deps name the
# code and config it uses, so a change reruns exactly the stages that depend on it.
stages:
  record:
    cmd: python -m lcew.record progress=false
    deps:
      - src/lcew/record.py
      - src/lcew/simulation
      - src/lcew/data/lanelet2.py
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
