# What DVC tracks and templates: the experiment grids. Everything else lives in conf/ (Hydra),
# one source of truth per parameter; dvc.yaml passes these grids to the stages as Hydra
# multirun sweeps (comma-separated), e.g. `dvc exp run -S grids.eval_seeds=1,2,3`.
grids:
  models: stgcnn,stgcnn_l,stgcnn_mi
  horizons: 15,20,30,40
  train_seeds: "0"          # more seeds (e.g. 0,1,2): Table 2 gives mean and a 95 % interval
  # closed loop (Table 3): no warning once per seed (it ignores the penetration), placebo, TTC
  # and LCEW per penetration and seed; the same seed pairs the four methods. 8 seeds give
  # t intervals with 7 degrees of freedom; more: grids.eval_seeds=1,2,...,16 (table3 reports
  # the minimum detectable throughput difference at the seeds used)
  penetrations: 0.05,0.15,0.25
  eval_seeds: 1,2,3,4,5,6,7,8
  ssm_check_seed: 1         # the run whose DRAC is cross-checked against SUMO's SSM device
  jobs: 2                   # cells run in parallel (processes; one libsumo / torch thread each)
