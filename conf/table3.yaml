# Table 3 and Figs. 14-15 from the closed-loop cells under simulations/ (lcew-table3).
defaults:
  - common
  - _self_

simulations_dir: simulations
out_dir: reports/table3
summary_file: metrics/table3_summary.json
metrics_file: metrics/table3.json          # the headline numbers (dvc metrics)
ssm_check_dir: reports/ssm_check   # the no-warning run with SUMO's SSM device (optional)
ego_kinds: [mainline, ramp]  # the primary population's LC kinds (as simulate's closed_loop.ego_kinds)
drac_thresholds: [2.4, 3.0]  # m/s^2: Table 3 reports the share of vehicles whose max DRAC exceeds each

hydra:
  help:                      # `lcew-table3 --help`
    header: |-
      lcew-table3: Table 3 (throughput, paired by seed, with intervals and MDE), the safety tables and Figs. 14-15 over the closed-loop cells.
      Reads: simulations/, reports/ssm_check/
      Writes: reports/table3/, metrics/table3.json, table3_summary.json, one MLflow run
