"""Shared fixtures: one MLflow sqlite store per test session, Hydra composition of conf/."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from lcew.pipeline.defaults import default

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
# a tracking server named in the user's environment is not where tests log (the lab test sets its own)
os.environ.pop("MLFLOW_TRACKING_URI", None)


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


#: what makes a test an integration test (left out of `make test-fast`): a fixture that runs
#: SUMO, a stage or the MLflow store, or a body that starts a process or SUMO
HEAVY_FIXTURES = {"short_recording", "extracted", "adjacency", "trained", "mlflow_store"}
HEAVY_CALLS = (
    "run_stage(",
    "subprocess",
    "Popen(",
    "run_recording(",
    "build_network(",
    "libsumo",
    "playwright",
)


def _heavy(function, module, depth: int = 2) -> bool:
    """The function, or a helper of its module that it calls (two levels), starts a process or
    SUMO."""
    try:
        source = inspect.getsource(function)
    except (OSError, TypeError):
        return True
    if any(call in source for call in HEAVY_CALLS):
        return True
    helpers = [
        v
        for k, v in vars(module).items()
        if inspect.isfunction(v) and v is not function and f"{k}(" in source
    ]
    return depth > 0 and any(_heavy(h, module, depth - 1) for h in helpers)


def _is_integration(item) -> bool:
    if item.get_closest_marker("integration") or HEAVY_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    return _heavy(getattr(item, "function", None), item.module)


#: the longest files of the default run, longest first (seconds summed over their tests on the
#: 2-core CI machine, 2026-12-23): `make test` places whole files on its 2 workers
#: (``--dist loadfile``) in collection order (``--no-loadscope-reorder``: xdist's default order,
#: most tests first, put the lab and the README smoke run, one test each, last), so these go
#: first and the short ones fill in at the end; otherwise one worker ran ~2.5 min alone. The
#: README smoke run (no shared fixture) is second so that the other worker is busy while the
#: first builds the shared recording. A file not listed keeps its place after these.
LONGEST_FIRST = (
    "test_closed_loop.py",  # 272 s
    "test_readme_smoke.py",  # 192 s
    "test_interrupts.py",  # 214 s
    "test_lab.py",  # 212 s
    "test_train_stages.py",  # 142 s
    "test_browser.py",  # 137 s
    "test_reliability.py",  # 110 s
    "test_real_formats.py",  # 78 s
    "test_calibration.py",  # 57 s
    "test_lc_demand.py",  # 53 s
    "test_mlflow_store.py",  # 45 s
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _is_integration(item):
            item.add_marker(pytest.mark.integration)
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file's own order kept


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
    from lcew.pipeline.tracking import ensure_store

    store = tmp_path_factory.mktemp("mlruns")
    ensure_store(store)
    return store


@pytest.fixture
def compose():
    """Compose a stage config from conf/ with overrides, as the Hydra app would (the one
    composition the project has: ``lcew.pipeline.stages.compose_stage``)."""
    from lcew.pipeline.stages import compose_stage

    return lambda config_name, overrides=None: compose_stage(config_name, list(overrides or []))


def _built_once(tmp_path_factory, worker_id: str, name: str, build) -> Path:
    """The folder ``build(folder)`` fills, built once per test run: under pytest-xdist by the
    first worker that asks, while the others wait for it and then read it (each worker built its
    own: ~50 s of SUMO, extraction and MI twice)."""
    if worker_id == "master":
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    from filelock import FileLock

    folder = tmp_path_factory.getbasetemp().parent / "built-once" / name
    folder.parent.mkdir(exist_ok=True)
    with FileLock(str(folder) + ".lock"):
        if not (folder.parent / f"{name}.done").exists():
            shutil.rmtree(folder, ignore_errors=True)  # a build that failed in another worker
            folder.mkdir()
            build(folder)
            (folder.parent / f"{name}.done").touch()
    return folder


@pytest.fixture(scope="session")
def data_store(tmp_path_factory, worker_id):
    """The MLflow store the shared data fixtures (extraction, MI) log into: one per test run,
    like them (a worker's own store is :func:`mlflow_store`)."""
    if worker_id == "master":
        return tmp_path_factory.getbasetemp() / "data-mlruns"
    return tmp_path_factory.getbasetemp().parent / "built-once" / "data-mlruns"


@pytest.fixture(scope="session")
def short_recording(tmp_path_factory, worker_id):
    """A real 3-minute SUMO recording (after 1 min warm-up), shared by the data tests."""
    from lcew.simulation.config import ScenarioConfig, SimConfig
    from lcew.simulation.recorder import RecordConfig, run_recording

    def build(out):
        run_recording(
            default(ScenarioConfig),
            default(SimConfig, seed=11, warmup_min=1.0),
            default(RecordConfig, duration_min=3.0),
            out,
            progress=False,
        )

    return _built_once(tmp_path_factory, worker_id, "short_recording", build)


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
def extracted(short_recording, data_store, mlflow_store, tmp_path_factory, worker_id):
    """The `extract` stage run once on the short recording (logged into ``data_store``):
    (folder, summary)."""
    from lcew.pipeline.extract import run
    from lcew.pipeline.stages import compose_stage
    from lcew.pipeline.tracking import ensure_store

    def build(tmp):
        run(compose_stage("extract", extract_overrides(tmp, data_store, short_recording, "test-extract")))
        ensure_store(mlflow_store)  # the stage made its store MLflow's current one: the worker's again

    tmp = _built_once(tmp_path_factory, worker_id, "extract", build)
    return tmp, json.loads((tmp / "summary.json").read_text())


@pytest.fixture(scope="session")
def adjacency(extracted, data_store, mlflow_store, tmp_path_factory, worker_id):
    """The `mi` stage run once on the extraction: (extraction folder, adjacency file, summary)."""
    from lcew.pipeline.mi import run
    from lcew.pipeline.stages import compose_stage
    from lcew.pipeline.tracking import ensure_store

    folder, _ = extracted

    def build(tmp):
        cfg = compose_stage(
            "mi",
            [
                f"extracted_dir={folder / 'extracted'}",
                f"out_file={tmp / 'adj.pt'}",
                f"summary_file={tmp / 'mi.json'}",
                f"tracking.store_dir={data_store}",
                "tracking.experiment_prefix=test-mi",
                "kernels=[mi,mi_displacement,l2,l]",
                "n_jobs=2",
                "progress=false",
            ],
        )
        run(cfg)
        ensure_store(mlflow_store)

    tmp = _built_once(tmp_path_factory, worker_id, "mi", build)
    return folder / "extracted", tmp / "adj.pt", json.loads((tmp / "mi.json").read_text())


REPO = Path(__file__).resolve().parents[1]


def readme_commands(*prefixes: str) -> list[str]:
    """The README's command lines (in ```bash blocks) that start with one of ``prefixes``,
    comments cut: the commands a test runs as typed."""
    import re

    text = (REPO / "README.md").read_text()
    return [
        line.split("#")[0].strip()
        for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S)
        for line in block.splitlines()
        if line.startswith(prefixes)
    ]


def straight_road(directory: Path, length_m: float = 3000.0) -> Path:
    """A one-lane straight SUMO network (edge ``ab`` along +x, built by the wheel's
    netconvert from plain node and edge XML), for tests of a single car-following pair."""
    import sumo

    net = directory / "line.net.xml"
    if not net.exists():
        (directory / "n.nod.xml").write_text(
            f'<nodes><node id="a" x="0" y="0"/><node id="b" x="{length_m}" y="0"/></nodes>'
        )
        (directory / "e.edg.xml").write_text(
            '<edges><edge id="ab" from="a" to="b" numLanes="1" speed="30"/></edges>'
        )
        netconvert = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        subprocess.run(
            [netconvert, "-n", directory / "n.nod.xml", "-e", directory / "e.edg.xml", "-o", net],
            check=True,
            capture_output=True,
        )
    return net


def _command(stage: str, overrides) -> list[str]:
    """``lcew-<stage> <overrides>``, the installed command (beside this test run's Python)."""
    return [str(Path(sys.executable).parent / f"lcew-{stage}"), *overrides]


def _env(extra: dict | None) -> dict:
    return {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", **(extra or {})}


def run_stage(
    stage: str, *overrides: str, cwd: Path | None = REPO, timeout: int = 600, env: dict | None = None
):
    """``lcew-<stage> <overrides>`` in a subprocess, as a user types it (``env``: variables
    added to this process's environment)."""
    return subprocess.run(
        _command(stage, overrides), capture_output=True, text=True, env=_env(env), cwd=cwd, timeout=timeout
    )


def _as_in_a_terminal() -> None:
    # a test run started in the background by a non-interactive shell (nohup, some CI runners)
    # ignores SIGINT, and the child would inherit that: give it a terminal's Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_stage(stage: str, *overrides: str, cwd: Path | None = REPO, **popen) -> subprocess.Popen:
    """The same command started in the background (to signal it, or to poll it), with SIGINT
    as a terminal delivers it."""
    return subprocess.Popen(
        _command(stage, overrides),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(None),
        cwd=cwd,
        preexec_fn=_as_in_a_terminal,
        **popen,
    )
