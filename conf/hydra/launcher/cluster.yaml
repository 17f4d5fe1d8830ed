# Grids on a Ray cluster: `lcew-<stage> --multirun hydra/launcher=cluster ...` (README "On a cluster").
# Hydra's Ray launcher with the project's fixes (lcew.pipeline.launchers; the plugin's own,
# `ray`, lacks them): cells run in the launching directory with its LCEW_* / MLFLOW_*
# environment; a bad cell ends the sweep with its one-line error, exit 2.
_target_: hydra_plugins.lcew_cluster.cluster_launcher.ClusterLauncher
ray:
  init:                      # ray.init(); unset (null) keys are left out
    address: ${oc.env:RAY_ADDRESS,null}  # the head's host:port; null: a Ray of its own on this machine
    num_cpus: null           # a Ray of its own only (refused when joining a cluster): cells at a time, null = cores
    include_dashboard: false # a Ray of its own needs none (a lab's head has its own, or not)
    runtime_env: null        # Ray's, for every worker (e.g. {env_vars: {...}}); each cell gets the
                             # launching folder and its LCEW_* / MLFLOW_* environment anyway
  remote:                    # ray.remote() of every cell
    num_cpus: 1              # one CPU a cell (pass threads=1: one torch thread, one libsumo each)
    max_retries: 0           # a failed cell fails the sweep; it is not silently run again
