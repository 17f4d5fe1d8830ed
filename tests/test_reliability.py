"""Bad values and bad input, as a user meets them: the entry points run in subprocesses with the
bad override or file; each must end with one line on stderr (exit 2, no traceback), leave a
trained cell as it was and create no MLflow run."""

from __future__ import annotations

import os
import stat
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import mlflow
import pytest

from conftest import extract_overrides, run_stage
from synthetic import straight_two_lane_map
from test_train_stages import _train_overrides

ENV = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}


def _run(module: str, *overrides: str) -> subprocess.CompletedProcess:
    return run_stage(module, *overrides, timeout=300)


def _assert_one_line_error(done: subprocess.CompletedProcess, *fragments: str, cells: int = 1) -> str:
    """Exit 2, no traceback, one ``error:`` line per failing cell (a sweep running ``cells``
    bad cells in parallel may report up to that many before it stops)."""
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert 1 <= len(errors) <= cells, done.stderr[-2000:]
    for line in errors:
        for fragment in fragments:
            assert fragment in line, line
        assert "np.float64" not in line and "np.int64" not in line
    return errors[0]


def _runs(store: Path, prefix: str) -> list:
    from lcew.pipeline.tracking import tracking_uri

    client = mlflow.MlflowClient(tracking_uri(store))
    experiments = [e.experiment_id for e in client.search_experiments() if e.name.startswith(prefix)]
    return client.search_runs(experiments) if experiments else []


@pytest.fixture(scope="module")
def trained_cell(adjacency, mlflow_store, tmp_path_factory):
    """One finished cell (1 epoch) that bad reruns must not touch."""
    cell = tmp_path_factory.mktemp("reliability") / "models" / "stgcnn_mi" / "h15" / "seed0"
    done = _run(
        "train",
        *_train_overrides(adjacency, mlflow_store, cell, "rel-good", ["horizon=15", "trainer.max_epochs=1"]),
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return cell, done


BAD_TRAIN = [
    ("horizon=abc", "config field 'horizon': must be an integer, got 'abc'"),
    ("horizon=-5", "config field 'horizon': must be >= 1, got -5"),
    ("horizon=0", "config field 'horizon': must be >= 1, got 0"),
    ("horizon=41", "config field 'horizon': 41 frames is longer than the extracted futures"),
    ("batch_size=0", "config field 'batch_size': must be >= 1"),
    ("seed=-1", "config field 'seed': must be >= 0"),
    ("model.lr=abc", "config field 'model.lr': must be a number, got 'abc'"),
    ("model.lr=-0.1", "config field 'model.lr': must be > 0"),
    ("model.hidden=2.5", "config field 'model.hidden': must be an integer, got 2.5"),
    ("trainer.max_epochs=0", "config field 'trainer.max_epochs': must be >= 1"),
]


#: the bad values the command line also gets (exit 2, one line): the in-process check below
#: covers every case, the wrapper is the same for all
BAD_TRAIN_COMMANDS = (0, 3, 7)


def test_bad_train_values_are_one_line_errors_before_any_output_or_run(trained_cell, adjacency, mlflow_store):
    from lcew.errors import ConfigError
    from lcew.pipeline.stages import compose_stage
    from lcew.pipeline.train import run as train_run

    cell, _ = trained_cell
    before = {p.name: p.read_bytes() for p in (cell / "best.ckpt", cell / "train_summary.json")}
    stamp = (cell / "best.ckpt").stat().st_mtime_ns

    def overrides(override):
        return _train_overrides(
            adjacency, mlflow_store, cell, "rel-bad", ["horizon=15", "trainer.max_epochs=1", override]
        )

    for override, message in BAD_TRAIN:  # the stage's own function, as `tune` calls it
        with pytest.raises(ConfigError) as raised:
            train_run(compose_stage("train", overrides(override)))
        assert message in str(raised.value)
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda i: _run("train", *overrides(BAD_TRAIN[i][0])), BAD_TRAIN_COMMANDS))
    for i, done in zip(BAD_TRAIN_COMMANDS, results):
        _assert_one_line_error(done, BAD_TRAIN[i][1])
    assert {p: (cell / p).read_bytes() for p in before} == before
    assert (cell / "best.ckpt").stat().st_mtime_ns == stamp
    assert not (cell.parent / f".{cell.name}.training").exists()
    assert _runs(mlflow_store, "rel-bad") == []  # validation errors create no run


def test_missing_upstream_says_which_stage_to_run(tmp_path, mlflow_store):
    store = f"tracking.store_dir={mlflow_store}"
    cases = [
        ("train", [f"extracted_dir={tmp_path / 'nope'}", store], "run `dvc repro extract` first"),
        ("mi", [f"extracted_dir={tmp_path / 'nope'}", store], "run `dvc repro extract` first"),
        ("extract", ["data.path=" + str(tmp_path / "raw"), store], "run `dvc repro record` first"),
        (
            "simulate",
            ["warning=lcew", f"checkpoint={tmp_path / 'none.ckpt'}", f"extracted_dir={tmp_path}", store],
            "run `dvc repro train` first",
        ),
        ("extract", ["data=interaction", store], "config field 'data.path': is required"),
    ]
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda c: _run(c[0], *c[1]), cases))
    for (_, _, message), done in zip(cases, results):
        _assert_one_line_error(done, message)


def test_closed_loop_values_are_named_as_typed(mlflow_store):
    store = f"tracking.store_dir={mlflow_store}"
    cases = [
        (["penetration=abc"], "config field 'penetration': must be a number, got 'abc'"),
        (["penetration=1.5"], "config field 'penetration': must be <= 1"),
        (["seed=-2"], "config field 'seed': must be >= 0"),
    ]
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda c: _run("simulate", "warning=none", store, *c[0]), cases))
    for (_, message), done in zip(cases, results):
        _assert_one_line_error(done, message)


HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n"


def _rows(
    n=30, *, track="1", frame=lambda i: str(i + 1), ts=lambda i: str(100 * (i + 1)), agent="car", sep=","
):
    return "".join(
        sep.join(
            [track, frame(i), ts(i), agent, f"{1.0 * i:.1f}", "1.75", "10.0", "0.0", "0.0", "4.6", "1.8"]
        )
        + "\n"
        for i in range(n)
    )


BAD_FILES = {
    "fractional_frame": (
        HEADER + _rows(frame=lambda i: "50.5" if i == 3 else str(i + 1)),
        "row 4, field 'frame_id': value 50.5 is not an integer",
    ),
    "fractional_track": (HEADER + _rows(track="3.7"), "row 1, field 'track_id': value 3.7 is not an integer"),
    "seconds": (
        HEADER + _rows(ts=lambda i: f"{0.1 * (i + 1):.1f}"),
        "field 'timestamp_ms': timestamps look like seconds (consecutive frames 0.1 apart)",
    ),
    "header_only": (HEADER, "the file has a header but no data rows"),
    "capitalised_type": (
        HEADER + _rows(agent="Car"),
        "no rows of agent types ['car']; the file has 'Car' (30 rows)",
    ),
    "semicolons": (
        HEADER.replace(",", ";") + _rows(sep=";"),
        "the columns are separated by semicolons, not commas",
    ),
    "nan_width": (
        HEADER + _rows().replace(",1.8\n", ",nan\n", 1),
        "row 1, field 'width': value nan is not a finite number",
    ),
}


def test_bad_trackfiles_name_file_row_and_field_and_create_no_run(tmp_path, mlflow_store):
    folders = {}
    for name, (text, _) in BAD_FILES.items():
        folder = tmp_path / name
        folder.mkdir()
        (folder / "vehicle_tracks_000.csv").write_text(text)
        straight_two_lane_map(folder / "map.osm", length=500.0)
        folders[name] = folder

    def extract(name):
        return _run(
            "extract",
            "data=interaction",
            *extract_overrides(tmp_path / f"out_{name}", mlflow_store, folders[name], "rel-extract"),
        )

    with ThreadPoolExecutor(2) as pool:
        results = dict(zip(BAD_FILES, pool.map(extract, BAD_FILES)))
    for name, (_, message) in BAD_FILES.items():
        line = _assert_one_line_error(results[name], message)
        assert "vehicle_tracks_000.csv" in line, line
        assert not (tmp_path / f"out_{name}").exists()
    assert _runs(mlflow_store, "rel-extract") == []


def test_a_failed_run_carries_its_error(mlflow_store):
    from lcew.pipeline.tracking import stage_run

    with pytest.raises(RuntimeError, match="disk on fire"):
        with stage_run(mlflow_store, "rel-failed/stage", stage="stage", params={"a": 1}):
            raise RuntimeError("disk on fire")
    (run,) = _runs(mlflow_store, "rel-failed")
    assert run.info.status == "FAILED"
    assert run.data.tags["lcew.error"] == "RuntimeError: disk on fire"
    assert "disk on fire" in run.data.tags["mlflow.note.content"]


def test_each_log_line_of_a_training_cell_prints_once(trained_cell):
    _, done = trained_cell
    text = done.stdout + done.stderr
    assert text.count("Seed set to 0") == 1, text[-3000:]
    assert text.count("`Trainer.fit` stopped") == 1
    assert "stgcnn_mi h=15 seed=0: best val loss" in text  # the cell's summary line


def test_outputs_follow_the_umask(tmp_path):
    from lcew.io import atomic_dir, write_json

    old = os.umask(0o022)
    try:
        with atomic_dir(tmp_path / "out") as tmp:
            (tmp / "a.txt").write_text("x")
        write_json(tmp_path / "summary.json", {"a": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "out" / "a.txt").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "summary.json").stat().st_mode) == 0o644


@pytest.mark.parametrize(
    "launcher", [["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], []], ids=["joblib", "basic"]
)
def test_a_multirun_with_a_bad_cell_exits_2_and_its_sweep_run_is_failed(tmp_path, launcher):
    """Under the joblib launcher and Hydra's in-process one (the Ray launcher: tests/test_lab.py)."""
    store = tmp_path / "mlruns"
    done = _run(
        "simulate",
        "--multirun",
        *launcher,
        "warning=none",
        "seed=-1,-2",
        f"tracking.store_dir={store}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    _assert_one_line_error(done, "config field 'seed': must be >= 0", cells=2)  # both cells are bad
    runs = _runs(store, "lcew/simulate")
    assert [(r.info.run_name, r.info.status) for r in runs] == [("sweep-simulate", "FAILED")]
