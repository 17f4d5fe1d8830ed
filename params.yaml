# What DVC tracks and templates: the experiment grids. Everything else lives in conf/ (Hydra),
# one source of truth per parameter; dvc.yaml passes these grids to the stages as Hydra
# multirun sweeps (comma-separated), e.g. `dvc exp run -S 'grids.eval_seeds="1,2,3"'` (quoted:
# unquoted commas are a DVC sweep, refused without --queue).
grids:
  # Table 2. The kernel study (positions and displacements, 3 seeds; README "Table 2"):
  #   make table2-study (dvc exp run with the kernels, models and seeds of the study)
  kernels: mi,l2,l          # adjacency the mi stage precomputes (mi_displacement: MI on displacements)
  models: stgcnn,stgcnn_l,stgcnn_mi
  horizons: 15,20,30,40
  train_seeds: "0"          # with >= 2 seeds Table 2 gives a 95 % interval and paired verdicts
  # closed loop (Table 3): no warning, placebo, TTC and LCEW per penetration and seed (the
  # penetration is the demand's LC share, conf/simulate.yaml closed_loop.penetration_as, so the
  # no-warning arm runs at each); the same seed and penetration pair the five methods. Sized
  # for 80 % power of the primary safety endpoint for the effect the paper claims (half the
  # mean max DRAC, conf/table3.yaml), by the pilot of the composition and demand of 2026-12-24
  # (the fresh-clone repro of 7aee797: per-seed SDs of LCEW - none 0.17 / 0.25 / 0.26 m/s^2;
  # docs/decisions.md "Table 3's grid"): 4 paired seeds give 96 / 71 / 56 % at 5 / 15 / 25 %,
  # 6 give 100 / 96 / 86 %. So 4 seeds at 5 % and 6 at 15 and 25 %. table3 prints each primary
  # endpoint's MDE and the seeds that 80 % power needs at the spread it measured. A quarter
  # less, or +5 % throughput, needs the study: `make table3-study` (16 seeds, resumes cell by cell)
  penetrations: 0.05,0.15,0.25
  eval_seeds: 1,2,3,4
  # the seeds the rows at extra_seeds_penetration run beyond eval_seeds (every warner; a second
  # sweep of these cells, 2 side by side): what 80 % power at 15 and 25 % needs
  extra_seeds: 5,6
  extra_seeds_penetration: 0.15,0.25
  # the calibration's trials per step (its parameter-recovery check): 8 keep the default repro
  # in budget but find the truth by luck; the recovery study: `make calibrate-study` (40;
  # docs/decisions.md "Headways")
  calibration_trials: 8
  ssm_check_seed: 1         # the run whose DRAC is cross-checked against SUMO's SSM device ...
  ssm_check_penetration: 0.25  # ... at this penetration's demand (paired with that no-warning cell)
  # how the grid stages run their cells: 2 processes here (one libsumo / torch thread each);
  # on a Ray cluster (README "On a cluster"): -S 'grids.launcher="hydra/launcher=cluster"'
  launcher: hydra/launcher=joblib hydra.launcher.n_jobs=2
