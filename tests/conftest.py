"""Shared fixtures: one MLflow sqlite store per test session, Hydra composition of conf/."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


@pytest.fixture(scope="session")
def mlflow_store(tmp_path_factory):
    """A real sqlite MLflow store, created once (migrations cost seconds)."""
    from lcew.tracking import ensure_store

    store = tmp_path_factory.mktemp("mlruns")
    ensure_store(store)
    return store


@pytest.fixture
def compose():
    """Compose a stage config from conf/ with overrides, as the Hydra app would."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from lcew.stages import CONF_DIR

    def _compose(config_name: str, overrides: list[str] | None = None):
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            return hydra_compose(config_name=config_name, overrides=overrides or [])

    return _compose


@pytest.fixture(scope="session")
def short_recording(tmp_path_factory):
    """A real 3-minute SUMO recording (after 1 min warm-up), shared by the data tests."""
    from lcew.simulation.config import ScenarioConfig, SimConfig
    from lcew.simulation.recorder import RecordConfig, run_recording

    out = tmp_path_factory.mktemp("short_recording")
    run_recording(ScenarioConfig(), SimConfig(seed=11, warmup_min=1.0),
                  RecordConfig(duration_min=3.0), out, progress=False)
    return out
