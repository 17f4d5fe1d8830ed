"""Shared fixtures: one MLflow sqlite store per test session, Hydra composition of conf/."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


#: the pipeline's output folders in the checkout: tests write into temporary folders, never here
PIPELINE_OUTPUTS = ("metrics", "reports", "models", "simulations", "data", "optuna")


def _outputs_state() -> dict[str, float]:
    return {
        str(p.relative_to(REPO)): p.stat().st_mtime
        for top in PIPELINE_OUTPUTS
        if (REPO / top).is_dir()
        for p in (REPO / top).rglob("*")
        if p.is_file()
    }


@pytest.fixture(scope="session", autouse=True)
def checkout_outputs_untouched():
    """Fails the session if a test wrote a pipeline output into the checkout (a stage run
    without redirecting one of its output keys writes there, over the user's results)."""
    before = _outputs_state()
    yield
    changed = sorted(k for k, t in _outputs_state().items() if before.get(k) != t)
    assert not changed, f"tests wrote into the checkout's pipeline outputs: {changed[:10]}"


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
    run_recording(
        ScenarioConfig(),
        SimConfig(seed=11, warmup_min=1.0),
        RecordConfig(duration_min=3.0),
        out,
        progress=False,
    )
    return out


def extract_overrides(tmp_path, store, data_path, prefix, extra=()):
    return [
        f"data.path={data_path}",
        f"out_dir={tmp_path / 'extracted'}",
        f"summary_file={tmp_path / 'summary.json'}",
        f"table1_file={tmp_path / 'table1.csv'}",
        f"metrics_file={tmp_path / 'extract.json'}",
        f"tracking.store_dir={store}",
        f"tracking.experiment_prefix={prefix}",
        # a 3-minute recording has few complete LCs in the merge area: take all of them
        "lc.crossing_s_range=null",
        "lc.kinds=[mainline,ramp]",
        *extra,
    ]


@pytest.fixture(scope="session")
def extracted(short_recording, mlflow_store, tmp_path_factory):
    """The `extract` stage run once on the short recording: (folder, summary)."""
    from hydra import compose, initialize_config_dir

    from lcew.extract import run
    from lcew.stages import CONF_DIR

    tmp = tmp_path_factory.mktemp("extract")
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("extract", extract_overrides(tmp, mlflow_store, short_recording, "test-extract"))
    return tmp, run(cfg)


@pytest.fixture(scope="session")
def adjacency(extracted, mlflow_store, tmp_path_factory):
    """The `mi` stage run once on the extraction: (extraction folder, adjacency file, summary)."""
    from hydra import compose, initialize_config_dir

    from lcew.mi import run
    from lcew.stages import CONF_DIR

    folder, _ = extracted
    tmp = tmp_path_factory.mktemp("mi")
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(
            "mi",
            [
                f"extracted_dir={folder / 'extracted'}",
                f"out_file={tmp / 'adj.pt'}",
                f"summary_file={tmp / 'mi.json'}",
                f"tracking.store_dir={mlflow_store}",
                "tracking.experiment_prefix=test-mi",
                "kernels=[mi,mi_displacement,l2,l]",
                "n_jobs=2",
                "progress=false",
            ],
        )
    return folder / "extracted", tmp / "adj.pt", run(cfg)


REPO = Path(__file__).resolve().parents[1]


def run_module(module: str, *overrides: str, cwd: Path | None = REPO, timeout: int = 600):
    """``python -m lcew.<module> <overrides>`` in a subprocess, as a user types it."""
    return subprocess.run(
        [sys.executable, "-m", f"lcew.{module}", *overrides],
        capture_output=True,
        text=True,
        env={**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"},
        cwd=cwd,
        timeout=timeout,
    )
