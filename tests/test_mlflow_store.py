"""The MLflow store can be copied or moved: artifact locations are relative to it
(``lcew-store:``), so runs, logged models and the registry's ``models:/`` URIs still reach their
files at the new place — and the old place is gone, so nothing can be read from there."""

from __future__ import annotations

import shutil

import mlflow
import pytest
import sqlalchemy

from lcew.mlflow_store import SCHEME, StoreArtifactRepository
from lcew.pipeline.registry import resolve_checkpoint
from lcew.pipeline.tracking import ensure_experiment, tracking_uri

#: every test here runs SUMO or several processes (left out of `make test-fast`)
pytestmark = pytest.mark.integration


class _Blob(mlflow.pyfunc.PythonModel):
    def predict(self, context, model_input, params=None):
        return model_input


@pytest.mark.filterwarnings("ignore:Add type hints:UserWarning")
def test_a_moved_store_keeps_run_artifacts_and_registered_models(tmp_path):
    store = tmp_path / "here" / "mlruns"
    exp_id = ensure_experiment(store, "movable")
    ckpt = tmp_path / "best.ckpt"
    ckpt.write_bytes(b"weights")
    with mlflow.start_run(experiment_id=exp_id) as run:
        mlflow.log_text("| a | b |", "tables/table2.md")
        mlflow.pyfunc.log_model(
            name="predictor",
            python_model=_Blob(),
            artifacts={"checkpoint": str(ckpt)},
            registered_model_name="movable-model",
        )
    client = mlflow.MlflowClient(tracking_uri(store))
    client.set_registered_model_alias("movable-model", "warning", "1")
    assert client.get_run(run.info.run_id).info.artifact_uri.startswith(f"{SCHEME}:/artifacts/")
    assert str(tmp_path) not in client.get_experiment(exp_id).artifact_location

    moved = tmp_path / "elsewhere" / "copy-of-mlruns"
    moved.parent.mkdir()
    shutil.move(store, moved)
    assert not store.exists()

    client = mlflow.MlflowClient(tracking_uri(moved))
    assert [f.path for f in client.list_artifacts(run.info.run_id, "tables")] == ["tables/table2.md"]
    local = client.download_artifacts(run.info.run_id, "tables/table2.md", str(tmp_path / "dl"))
    assert open(local).read() == "| a | b |"
    # the registry's alias, as `simulate checkpoint=models:/…@warning` loads it
    found = resolve_checkpoint("models:/movable-model@warning", moved)
    assert found.read_bytes() == b"weights"


def test_store_locations_may_not_leave_the_store(tmp_path):
    mlflow.set_tracking_uri(tracking_uri(tmp_path / "mlruns"))
    with pytest.raises(ValueError, match="leaves the store"):
        StoreArtifactRepository(f"{SCHEME}:/artifacts/../../etc")
    repo = StoreArtifactRepository(f"{SCHEME}:/artifacts/1/run/artifacts")
    assert repo.artifact_uri == f"{SCHEME}:/artifacts/1/run/artifacts"
    assert repo._artifact_dir == str(
        (tmp_path / "mlruns" / "artifacts" / "1" / "run" / "artifacts").resolve()
    )


def _log_rounds(store, runs, path, barrier):
    """One cell of a parallel sweep: each round, at the same moment as the other cell, log a
    dataset that is new to the store (what two training cells do with the same samples)."""
    from lcew.pipeline.tracking import log_datasets

    for r, run_id in enumerate(runs):
        barrier.wait(timeout=60)  # a cell that died breaks the barrier: no hang
        log_datasets(run_id, {"samples": (path, "training", f"digest-{r}")}, store)


def test_parallel_cells_logging_the_same_new_dataset_both_record_it(tmp_path):
    """The race that broke a `dvc repro` train grid: two processes insert the same new dataset
    (experiment, name, digest) at once; MLflow's sqlite store refuses the second insert. Every run
    must still get its input, and the store hold each dataset once."""
    import multiprocessing as mp

    store = tmp_path / "mlruns"
    experiment = ensure_experiment(store, "race/train")
    client = mlflow.MlflowClient(tracking_uri(store))
    rounds = 12
    runs = [[client.create_run(experiment).info.run_id for _ in range(rounds)] for _ in range(2)]
    data = tmp_path / "samples.parquet"
    data.write_bytes(b"x")
    ctx = mp.get_context("spawn")  # fresh interpreters, each with its own sqlite connection
    barrier = ctx.Barrier(2)
    cells = [ctx.Process(target=_log_rounds, args=(store, r, data, barrier), daemon=True) for r in runs]
    for p in cells:
        p.start()
    for p in cells:
        p.join(120)
        if p.is_alive():
            p.terminate()
    assert [p.exitcode for p in cells] == [0, 0]
    for cell in runs:
        for r, run_id in enumerate(cell):
            inputs = client.get_run(run_id).inputs.dataset_inputs
            assert [(d.dataset.name, d.dataset.digest) for d in inputs] == [("samples", f"digest-{r}")]
    with sqlalchemy.create_engine(tracking_uri(store)).connect() as db:  # the store MLflow uses
        digests = [
            row[0] for row in db.execute(sqlalchemy.text("SELECT digest FROM datasets ORDER BY digest"))
        ]
    assert digests == sorted(f"digest-{r}" for r in range(rounds))


def test_a_tracking_server_in_the_environment_replaces_the_sqlite_store(monkeypatch, tmp_path):
    """``tracking.uri`` / ``MLFLOW_TRACKING_URI``: every client goes to the server, which keeps its
    own artifact location (its proxy); without it, the sqlite store and a movable location."""
    from lcew.pipeline.tracking import TRACKING_URI_ENV, experiment_artifacts, use_server

    assert tracking_uri(tmp_path).startswith("sqlite:///") and experiment_artifacts(tmp_path, "x").startswith(
        SCHEME
    )
    use_server(None)  # tracking.uri unset: nothing changes
    assert tracking_uri(tmp_path).startswith("sqlite:///")
    monkeypatch.setenv(TRACKING_URI_ENV, "")  # set but empty, as `export MLFLOW_TRACKING_URI=` leaves it
    assert tracking_uri(tmp_path).startswith("sqlite:///")
    # MLflow writes the store it was last pointed at into the variable: not a server
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'other' / 'mlflow.db'}")
    assert tracking_uri(tmp_path) == f"sqlite:///{tmp_path.resolve() / 'mlflow.db'}"
    use_server("http://127.0.0.1:5999")
    assert tracking_uri(tmp_path) == "http://127.0.0.1:5999" and experiment_artifacts(tmp_path, "x") is None


def test_a_study_storage_tag_hides_the_password():
    from lcew.io import without_password

    assert (
        without_password("postgresql://lcew:s3cret@db:5432/optuna") == "postgresql://lcew:***@db:5432/optuna"
    )
    assert without_password("sqlite:///optuna/studies.db") == "sqlite:///optuna/studies.db"


def test_a_new_store_from_the_template_is_the_store_mlflow_makes(tmp_path, monkeypatch):
    """A copy of a migrated empty store: the same schema, revision and rows as one MLflow
    creates itself (its Default experiment where MLflow puts it), runs log into it, and an
    existing store is never replaced."""
    import sqlite3

    from lcew.pipeline import tracking

    monkeypatch.setattr(tracking, "TEMPLATE_DIR", tmp_path / "cache")
    monkeypatch.chdir(tmp_path)
    made = tmp_path / "made" / "mlflow.db"
    made.parent.mkdir()
    mlflow.MlflowClient(f"sqlite:///{made}").search_experiments()  # MLflow's own migrations
    assert tracking.seed_store(tmp_path / "copy.db") and list((tmp_path / "cache").glob("mlflow-*-empty.db"))

    def content(db):
        with sqlite3.connect(db) as con:
            # MLflow's batch migrations write a table's constraints in no fixed order (two
            # stores MLflow made differ so): a statement is compared as its set of lines
            schema = sorted(
                (kind, name, sorted(line.strip().rstrip(",") for line in (sql or "").splitlines()))
                for kind, name, sql in con.execute("SELECT type, name, sql FROM sqlite_master")
            )
            rows = {
                t: con.execute(f"SELECT * FROM {t}").fetchall()  # noqa: S608 (names from sqlite_master)
                for (t,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
            }
        rows["experiments"] = [r[:4] + r[6:] for r in rows["experiments"]]  # not its times
        return schema, rows

    (s_copy, r_copy), (s_made, r_made) = content(tmp_path / "copy.db"), content(made)
    assert s_copy == s_made
    assert r_copy == r_made
    exp_id = ensure_experiment(tmp_path / "store", "seeded")  # a new store, from the template
    with mlflow.start_run(experiment_id=exp_id):
        mlflow.log_metric("m", 1.0)
    assert mlflow.search_runs([exp_id])["metrics.m"].tolist() == [1.0]
    before = (tmp_path / "store" / "mlflow.db").read_bytes()
    tracking.seed_store(tmp_path / "store" / "mlflow.db")
    assert (tmp_path / "store" / "mlflow.db").read_bytes() == before


def test_a_stage_waits_for_a_store_that_another_mlflow_client_is_creating(tmp_path):
    """Two processes migrating one new sqlite store: one of them failed (alembic's "expected to
    match one row ... 0 found"), which a test polling the store met in CI. A stage that finds
    a store being created by MLflow itself (`mlflow ui`, a notebook, a poller) waits for it."""
    import subprocess
    import sys
    import time

    from lcew.pipeline import tracking

    store = tmp_path / "store"
    store.mkdir()
    db = store / "mlflow.db"
    other = subprocess.Popen(
        [sys.executable, "-c", f"import mlflow; mlflow.MlflowClient('sqlite:///{db}').search_experiments()"],
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    while not db.exists() and other.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    assert db.exists() and tracking.schema_revision(db) is None  # caught while MLflow migrates it
    exp_id = ensure_experiment(store, "meanwhile")
    with mlflow.start_run(experiment_id=exp_id):
        mlflow.log_metric("m", 1.0)
    _, err = other.communicate(timeout=120)
    assert other.returncode == 0, err[-2000:]
    assert mlflow.search_runs([exp_id])["metrics.m"].tolist() == [1.0]
