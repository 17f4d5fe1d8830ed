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
ttc_levels_s: [1.5]          # s: ... and whose min TTC (as follower or leader) falls below each
# Fixed before the run (issue 26): per penetration one primary safety and one primary efficiency
# endpoint for one comparison; every other outcome x comparison is secondary; Holm within each
# family. Safety: the mean over the pre-treatment population of each vehicle's max DRAC (either
# role, capped at 5 m/s^2: Fig. 14 as one number; `max_drac`). Chosen by a 6-seed pilot's spread
# alone (docs/decisions.md, "Table 3's grid"): 80 % power for a quarter less needed 5-10 seeds
# for it and 57-89 for the earlier share with min TTC < 1.5 s (now a secondary). Efficiency:
# throughput at the segment's end (the paper's).
endpoints:
  comparison: [lcew, none]
  safety: max_drac
  efficiency: throughput
  population_depart_margin_s: 60.0  # scheduled departures up to this long before the measured
                                    # period ends count (time to reach the segment)
  # the effects the default grid is sized for, relative to the no-warning mean. Safety: half
  # the mean max DRAC -- the paper's claim ("substantially reduced, the majority clustered
  # around 0.3 m/s^2") against a no-warning median of 0.74-0.83 m/s^2 here is a reduction of
  # about 60 %; at the spread of the 2026-12-24 pilot 80 % power for it needs 4 / 5 / 6 paired
  # seeds at 5 / 15 / 25 % (the grid runs 4 / 6 / 6: params.yaml), a quarter needs the study.
  # Throughput: 5 % more (between the paper's +2.7 % and +9.1 %). The primary rows report how
  # many paired seeds give 80 % power for these at the spread measured
  effects: {max_drac: -0.5, throughput: 0.05}
  # the paper's claims, relative to the no-warning mean, each tested as the null against a
  # smaller effect (a "cannot tell" against 0 does not say whether the seeds could have shown
  # the claim false): throughput per penetration from its Table 3 (+2.7 / +9.1 / +4.8 %); max
  # DRAC the half read above from its Fig. 14 (below its ~60 %, so the test leans to the paper)
  claims:
    max_drac: ${..effects.max_drac}
    throughput: {0.05: 0.027, 0.15: 0.091, 0.25: 0.048}
  bootstrap_resamples: 2000  # cluster bootstrap of the LC-event-level differences (seeds resampled)
  bootstrap_seed: 0
# The DRAC tail beyond what the seeds can count (issue 26 item 1): a generalised Pareto fit to the
# per-vehicle max DRAC (either role, the primary population) above `threshold`, per arm and
# penetration, extrapolated to the DRAC thresholds, with intervals from resampling seeds; and
# the primary comparison's difference of those tail probabilities
tail:
  threshold: 1.0             # m/s^2: below the thresholds, above the body (per-vehicle medians ~0.4-1.4)
  min_exceedances: 20        # fewer finite excesses: no fit (NaN with a note)
  bootstrap_resamples: 300
  bootstrap_seed: 0

hydra:
  help:                      # `lcew-table3 --help`
    header: |-
      lcew-table3: Table 3 (throughput, paired by seed, with intervals and MDE), the safety tables and Figs. 14-15 over the closed-loop cells.
      Reads: simulations/, reports/ssm_check/
      Writes: reports/table3/, metrics/table3.json, table3_summary.json, one MLflow run
