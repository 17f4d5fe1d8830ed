"""``hydra/launcher=cluster`` (conf/hydra/launcher/cluster.yaml). Hydra takes launchers only from
its ``hydra_plugins`` namespace, and imports every module there at start-up: this one stays a
name for :func:`lcew.pipeline.launchers.launch`, which holds what the launcher does."""

from __future__ import annotations

from hydra_plugins.hydra_ray_launcher.ray_launcher import RayLauncher


class ClusterLauncher(RayLauncher):
    """Hydra's Ray launcher, its config keys unchanged, launching as the project needs."""

    def launch(self, job_overrides, initial_job_idx):
        from lcew.pipeline.launchers import launch

        return launch(self, job_overrides, initial_job_idx)
