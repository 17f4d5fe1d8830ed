# What DVC tracks and templates: the experiment grids. Everything else lives in conf/ (Hydra),
# one source of truth per parameter; dvc.yaml passes these grids to the stages as overrides.
grids:
  models: [stgcnn, stgcnn_l, stgcnn_mi]
  horizons: [15, 20, 30, 40]
  train_seeds: [0]          # more seeds: Table 2 gives mean and a 95 % interval
  # closed loop (Table 3): no warning once per seed (it ignores the penetration), TTC and
  # LCEW per penetration and seed; the same seed pairs the three methods
  penetrations: [0.05, 0.15, 0.25]
  eval_seeds: [1, 2, 3]
  ssm_check_seed: 1         # the run whose DRAC is cross-checked against SUMO's SSM device
