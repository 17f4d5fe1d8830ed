"""Grids (Hydra multiruns) on a Ray cluster, chosen by config: ``hydra/launcher=cluster``.

Hydra's Ray launcher (hydra-ray-launcher) runs each cell as a Ray task. As it is, it cannot run
this project's cells on a cluster (docs/decisions.md, "Scale-out"): a task runs in the directory
``ray start`` ran from, so the cells' relative paths land in another checkout; the sweep's parent
MLflow run and the tracking server (the launching process's environment) never reach it; a
cell's exit 2 kills its worker, which Ray retries and then reports as a crash; and it always sets
``object_store_memory``, which Ray refuses when joining a running cluster. This launcher differs
in exactly those: each cell runs in the launching process's working directory with its
``LCEW_*`` and ``MLFLOW_*`` environment, unset ``ray.init`` arguments are left out, and a cell's
one-line error comes back as a failed result — the sweep then ends with that line and exit
status 2, its other cells cancelled, as under the joblib launcher.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, run_job, setup_globals
from omegaconf import OmegaConf, open_dict

from lcew.errors import CellFailed
from lcew.pipeline.stages import REMOTE_CELL_ENV

log = logging.getLogger(__name__)

#: the launching process's environment a cell needs: the sweep's parent run, the tracking
#: server, the project's switches (LCEW_TRACEBACK, ...)
FORWARDED_ENV = ("LCEW_", "MLFLOW_")


@dataclasses.dataclass(frozen=True)
class CellPlace:
    """Where a cell runs on a worker: the launching process's directory and environment."""

    cwd: str
    env: dict[str, str]

    @classmethod
    def of_this_process(cls) -> CellPlace:
        return cls(os.getcwd(), {k: v for k, v in os.environ.items() if k.startswith(FORWARDED_ENV)})


def run_cell(hydra_context, sweep_config, task_function, singleton_state, place: CellPlace) -> JobReturn:
    """One cell on a Ray worker, as Hydra runs a job (the plugin's ``_run_job``), in ``place``.
    The worker is reused for later tasks: its directory and environment are put back."""
    cwd, env = os.getcwd(), dict(os.environ)
    os.chdir(place.cwd)
    os.environ.update(place.env)
    os.environ[REMOTE_CELL_ENV] = "1"
    try:
        setup_globals()
        Singleton.set_state(singleton_state)
        HydraConfig.instance().set_config(sweep_config)
        return run_job(
            hydra_context=hydra_context,
            task_function=task_function,
            config=sweep_config,
            job_dir_key="hydra.sweep.dir",
            job_subdir_key="hydra.sweep.subdir",
        )
    finally:
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)


def launch(launcher, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
    """What ``hydra/launcher=cluster`` (conf/hydra/launcher/cluster.yaml; the class, Hydra's Ray
    launcher with its config keys, is registered in ``hydra_plugins.lcew_cluster``) does: the
    plugin's launch with the differences the module docstring lists."""
    import ray  # noqa: PLC0415 (seconds to import: only when a sweep runs on Ray)

    config, hydra_context = launcher.config, launcher.hydra_context
    assert config is not None and hydra_context is not None
    setup_globals()
    configure_log(config.hydra.hydra_logging, config.hydra.verbose)
    Path(str(config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
    if not ray.is_initialized():
        init: dict[str, Any] = OmegaConf.to_container(launcher.ray_cfg.init, resolve=True)  # type: ignore[assignment]
        ray.init(**{k: v for k, v in init.items() if v is not None})
    remote = OmegaConf.to_container(launcher.ray_cfg.remote, resolve=True) or {}
    cell = ray.remote(**remote)(run_cell)  # type: ignore[arg-type]
    place = CellPlace.of_this_process()
    log.info("Ray launcher: %d cells on %s", len(job_overrides), ray.cluster_resources())
    pending = {}
    for idx, overrides in enumerate(job_overrides, start=initial_job_idx):
        log.info("\t#%d : %s", idx, " ".join(filter_overrides(overrides)))
        sweep_config = hydra_context.config_loader.load_sweep_config(config, list(overrides))
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = f"ray_{idx}"
            sweep_config.hydra.job.num = idx
        ref = cell.remote(hydra_context, sweep_config, launcher.task_function, Singleton.get_state(), place)
        pending[ref] = idx - initial_job_idx
    results: list[JobReturn] = [None] * len(job_overrides)  # type: ignore[list-item]
    while pending:
        (done,), _ = ray.wait(list(pending), num_returns=1)
        results[pending.pop(done)] = ret = ray.get(done)
        if ret.status == JobStatus.FAILED and isinstance(ret._return_value, CellFailed):
            for ref in pending:  # the sweep has failed: the other cells are not waited for
                ray.cancel(ref)
            print(f"error: {ret._return_value}", file=sys.stderr, flush=True)
            raise SystemExit(2)
    return results
