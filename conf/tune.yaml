# Optuna sweep over model hyper-parameters (lcew-tune n_trials=20).
# Driven directly (not the Hydra Optuna sweeper: it pins optuna<3, see docs/decisions.md): a study in
# sqlite storage in the repo, so that a study resumes; pruning through Lightning's callback.
# Each trial composes conf/train.yaml with `train_overrides` + the sampled values and calls the
# same train function as the `train` stage; each trial is one MLflow run (experiment lcew/tune).
defaults:
  - common
  - _self_

study_name: stgcnn_mi_h20
storage: sqlite:///optuna/studies.db   # one machine; workers on several: postgresql://user@host/optuna
n_trials: 10                 # the study's, all workers together
worker: 0                    # this worker's index: `--multirun worker=0,1` runs two of one study
timeout_s: null
sampler_seed: 0
pruner:
  n_startup_trials: 3        # no pruning before this many trials completed
  n_warmup_steps: 5          # ... nor before this many epochs of a trial
train_overrides:             # the base training cell of every trial
  - model=stgcnn_mi
  - horizon=20
  - trainer.max_epochs=30
search_space:                # dotted config keys. samples.* (e.g. samples.obs_frames = T_obs) and
  # mi.* (e.g. mi.window, mi.k) rebuild the trial's samples / adjacency first (minutes per value
  # set on the default data), e.g.:
  #   mi.window: {type: categorical, choices: [20, 30, 40]}
  #   mi.k: {type: int, low: 2, high: 5}
  #   samples.obs_frames: {type: categorical, choices: [10, 20, 30]}
  model.lr:
    type: float
    low: 0.001
    high: 0.05
    log: true
  model.hidden:
    type: int
    low: 8
    high: 32
    step: 8
  model.n_txpcnn:
    type: int
    low: 2
    high: 6
  model.n_stgcnn:
    type: int
    low: 1
    high: 2
out_dir: optuna/trials/${study_name}

hydra:
  callbacks:
    optuna_study:            # a multirun creates the study once, before its workers start
      _target_: lcew.pipeline.tune.CreateStudyCallback
      storage: ${storage}
      study_name: ${study_name}
  help:                      # `lcew-tune --help`
    header: |-
      lcew-tune: an Optuna study over model / kernel hyper-parameters; each trial a training run (pruned on validation loss).
      Reads: data/extracted/<data>/ (samples.* / mi.* trials rebuild their own), conf/tune.yaml search_space
      Writes: optuna/studies.db, optuna/trials/<study>/, a parent MLflow run with the trials as children
