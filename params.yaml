# What DVC tracks and templates: the experiment grids. Everything else lives in conf/ (Hydra),
# one source of truth per parameter; dvc.yaml passes these grids to the stages as overrides.
grids:
  models: [stgcnn, stgcnn_l, stgcnn_mi]
  horizons: [15, 20, 30, 40]
  train_seeds: [0]          # more seeds: Table 2 gives mean and a 95 % interval
  warnings: [none, ttc, lcew]
  penetrations: [0.05, 0.15, 0.25]
  eval_seeds: [1, 2, 3]
