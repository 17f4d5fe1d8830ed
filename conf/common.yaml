# @package _global_
# Settings every stage shares. Included by each stage's defaults list.
tracking:
  store_dir: mlruns            # sqlite store mlruns/mlflow.db, artifacts in mlruns/artifacts
  experiment_prefix: lcew      # experiments are named <prefix>/<stage>
  uri: null                  # a tracking server (http://host:5000) instead of the store above;
                             # null: MLFLOW_TRACKING_URI's, where it names a server

hydra:
  help:
    footer: |-
      Override any setting above as key=value (a list: 'key=[a,b]'); a key the stage does not
      have is refused with the nearest ones. Stage table, data and sweeps: README.md.
  callbacks:
    mlflow_store:            # create the sqlite store before parallel multirun jobs
      _target_: lcew.pipeline.tracking.EnsureStoreCallback
      store_dir: ${tracking.store_dir}
      uri: ${tracking.uri}
  job:
    chdir: false               # DVC runs stages from the repo root; keep relative paths valid
  run:
    dir: logs/hydra/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: logs/hydra/${hydra.job.name}-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
