"""MLflow tracking on the project's sqlite store (``mlruns/mlflow.db``, artifacts in ``mlruns/artifacts``),
or on a tracking server (``tracking.uri=http://…`` or ``MLFLOW_TRACKING_URI``: a lab's shared one).

MLflow >= 3.13 refuses the plain ``./mlruns`` file store, so every stage goes through
:func:`stage_run`, which points MLflow at the sqlite store, creates the experiment with an
explicit artifact location, and logs the resolved config, tags and status. A crashed stage
ends its run as FAILED (MLflow's context manager does that on an exception); so does a stage
stopped with SIGTERM (DVC, schedulers, ``kill``), which inside :func:`stage_run` unwinds as an
exception instead of killing Python on the spot.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import logging
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Iterator, Mapping

from lcew.errors import Interrupted

log = logging.getLogger(__name__)


#: MLflow's own variable; ``tracking.uri`` (conf/common.yaml) sets it for the stage's processes
TRACKING_URI_ENV = "MLFLOW_TRACKING_URI"


def server_uri() -> str | None:
    """The tracking server the environment names, or None: the embedded sqlite store of
    ``tracking.store_dir``. A ``sqlite:`` or plain-path value is not a server and is ignored:
    MLflow's ``set_tracking_uri`` writes the store it was last pointed at into the variable
    (MLflow 3.18), so every process after the first (tests, a sweep's cells) would otherwise
    follow another store than its ``tracking.store_dir``."""
    uri = os.environ.get(TRACKING_URI_ENV, "").strip()
    return uri if "://" in uri and not uri.startswith(("sqlite:", "file:")) else None


def use_server(uri: str | None) -> None:
    """``tracking.uri`` of a stage's config: when set, every run of this process and its cells
    (which inherit the environment, or get it from the cluster launcher) goes there."""
    if uri:
        os.environ[TRACKING_URI_ENV] = str(uri)


def tracking_uri(store_dir: str | os.PathLike) -> str:
    return server_uri() or f"sqlite:///{Path(store_dir).resolve() / 'mlflow.db'}"


def artifact_root(store_dir: str | os.PathLike) -> str:
    """Where the store's experiments keep their artifacts: ``artifacts/`` inside the store,
    as a URI relative to the store (:mod:`lcew.mlflow_store`), so that a copied or moved
    ``mlruns/`` keeps them. ``store_dir`` is accepted for the callers' symmetry with
    :func:`tracking_uri`; the location does not depend on it."""

    # an MLflow plugin: imported at module level it imports MLflow, which loads its plugins,
    # this one half-initialised among them (MLflow warns that it cannot register the scheme)
    from lcew.mlflow_store import store_uri  # noqa: PLC0415 (import cycle through MLflow's plugins)

    return store_uri("artifacts")


def experiment_artifacts(store_dir: str | os.PathLike, name: str) -> str | None:
    """A new experiment's artifact location: inside the sqlite store (movable with it), or
    None on a server — the server's own (its artifact proxy, ``mlflow-artifacts:/``), so that
    clients on other machines reach the artifacts through it."""
    return None if server_uri() else f"{artifact_root(store_dir)}/{name}"


#: where a migrated empty store of each MLflow version is kept (:func:`seed_store`)
TEMPLATE_DIR = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lcew"


def store_template() -> Path:
    """An empty store that MLflow migrated, one per MLflow version in :data:`TEMPLATE_DIR`
    (made on first use; racing creators write equal files)."""
    import shutil
    import tempfile

    import mlflow

    template = TEMPLATE_DIR / f"mlflow-{mlflow.__version__}-empty.db"
    if not template.exists():
        TEMPLATE_DIR.mkdir(parents=True, exist_ok=True)
        quiet = [logging.getLogger(n) for n in ("mlflow.store.db.utils", "alembic")]
        levels = [q.level for q in quiet]
        with tempfile.TemporaryDirectory(dir=TEMPLATE_DIR) as tmp:
            for q in quiet:  # a stage says one line when it stops: not MLflow's "Creating tables"
                q.setLevel(logging.WARNING)
            try:
                mlflow.MlflowClient(f"sqlite:///{tmp}/mlflow.db").search_experiments()
            finally:
                for q, level in zip(quiet, levels, strict=True):
                    q.setLevel(level)
            shutil.copyfile(f"{tmp}/mlflow.db", f"{tmp}/template.db")
            os.replace(f"{tmp}/template.db", template)
    return template


def schema_revision(db: Path) -> str | None:
    """The store's alembic revision, or None while it has none (new, or being created)."""
    import sqlite3

    try:
        with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)) as con:
            row = con.execute("SELECT version_num FROM alembic_version").fetchone()
    except sqlite3.Error:
        return None
    return row[0] if row else None


def seed_store(db: Path) -> bool:
    """Create a new sqlite store as a copy of :func:`store_template`: MLflow's ~60 migrations
    take 3-5 s per new store, a copy milliseconds. The copy's Default experiment gets the
    artifact location and times MLflow gives a new store (``./mlruns/0`` of the working
    directory, now). A store that exists, or appears meanwhile, is left alone (the copy is
    linked into place, never over a file); on any failure MLflow creates the store itself
    (False)."""
    import shutil
    import sqlite3

    try:
        part = db.with_name(f".{db.name}.{os.getpid()}.part")
        shutil.copyfile(store_template(), part)
        now = int(time.time() * 1000)
        with contextlib.closing(sqlite3.connect(part)) as con, con:
            con.execute(
                "UPDATE experiments SET artifact_location = ?, creation_time = ?, last_update_time = ? "
                "WHERE experiment_id = 0",
                (str(Path.cwd() / "mlruns" / "0"), now, now),
            )
        try:
            os.link(part, db)  # fails if the store appeared meanwhile: then that one is kept
        except FileExistsError:
            pass
        finally:
            part.unlink()
        return True
    except (OSError, sqlite3.Error) as exc:
        log.debug("no store template (%s): MLflow creates the store", exc)
        return False


#: how long a store that another process is creating may take (MLflow's migrations: 3-5 s,
#: a minute on a loaded machine) and how long it may sit still before it counts as abandoned
STORE_CREATION_TIMEOUT_S = 120.0
STORE_IDLE_S = 20.0


def await_store_created(db: Path, timeout_s: float = STORE_CREATION_TIMEOUT_S) -> None:
    """Wait while another process is creating ``db`` with MLflow's own migrations (a client
    that is not a stage: ``mlflow ui``, a notebook, a test polling the store). MLflow's store
    runs the migrations again whenever its tables are not all there yet, and of two processes
    migrating one sqlite file one fails (alembic: "expected to match one row ... 0 found").
    A store at the template's revision is ready; one that stays below it without being
    written (an older MLflow's) is left to MLflow, which says how to upgrade it."""
    try:
        head = schema_revision(store_template())
    except Exception:  # noqa: BLE001 (no template, no revision to wait for: MLflow decides)
        return
    t0 = time.monotonic()
    while schema_revision(db) != head and time.monotonic() - t0 < timeout_s:
        with contextlib.suppress(FileNotFoundError):
            if time.time() - db.stat().st_mtime > STORE_IDLE_S:
                return
        time.sleep(0.2)


def ensure_store(store_dir: str | os.PathLike) -> str:
    """Create the store (from a migrated template, :func:`seed_store`) and return its tracking
    URI; with a tracking server, its URI (the server keeps its own store)."""
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import mlflow

    if not server_uri():
        Path(store_dir).mkdir(parents=True, exist_ok=True)
        db = Path(store_dir) / "mlflow.db"
        if not db.exists():
            seed_store(db)
        await_store_created(db)
    uri = tracking_uri(store_dir)
    mlflow.set_tracking_uri(uri)
    return uri


#: MLflow 3's UI opens an experiment by its kind: without this tag it guesses "GenAI" and shows
#: a traces page; "custom_model_development" opens the runs table (model training)
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"


def ensure_experiment(store_dir: str | os.PathLike, name: str) -> str:
    import mlflow

    ensure_store(store_dir)
    exp = mlflow.get_experiment_by_name(name)
    if exp is not None:
        if exp.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:  # a store from before the tag
            mlflow.MlflowClient().set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
        return exp.experiment_id
    try:
        return mlflow.create_experiment(
            name,
            artifact_location=experiment_artifacts(store_dir, name),
            tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND},
        )
    except Exception:  # created concurrently by a parallel job
        exp = mlflow.get_experiment_by_name(name)
        if exp is None:
            raise
        return exp.experiment_id


def flatten(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


#: files ``dvc repro`` itself rewrites while it runs: not a change of the code
PIPELINE_STATE_FILES = ("dvc.lock",)


def git_commit() -> str:
    """The commit of the code, ``-dirty`` if a tracked file other than the pipeline's own
    state (``dvc.lock``, rewritten after every stage of a ``dvc repro``) has changed."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ".",
                *(f":(exclude){f}" for f in PIPELINE_STATE_FILES),
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return f"{sha}{'-dirty' if dirty else ''}"
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def lock_state() -> str:
    """Short hash of ``dvc.lock`` as it is now (which outputs the pipeline had produced), the
    tag ``dvc.lock`` beside ``git.commit``; "none" without a lock."""
    path = Path(PIPELINE_STATE_FILES[0])
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12] if path.exists() else "none"


def hash_paths(*paths: str | os.PathLike, pattern: str = "*") -> str:
    """Short content hash of files (directories: every file inside matching ``pattern``, in
    sorted order)."""
    digest = hashlib.sha256()
    for root in paths:
        root = Path(root)
        files = (
            sorted(p for p in root.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts)
            if root.is_dir()
            else [root]
        )
        for f in files:
            digest.update(str(f.relative_to(root.parent)).encode())
            with open(f, "rb") as fh:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    digest.update(chunk)
    return digest.hexdigest()[:16]


@contextlib.contextmanager
def sigterm_unwinds() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`~lcew.errors.Interrupted` (a ``SystemExit``
    with status 143): context managers then run — the MLflow run ends KILLED with the reason,
    an atomic output's temporary directory is removed — where the default action would leave
    a RUNNING run and a stray temporary directory behind."""

    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers live in the main thread only
        return

    def stop(signum, frame):
        raise Interrupted(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def stage_run(
    store_dir: str | os.PathLike,
    experiment: str,
    *,
    stage: str,
    params: Mapping[str, Any],
    run_name: str | None = None,
    tags: Mapping[str, str] | None = None,
    datasets: Mapping[str, tuple[str | os.PathLike, str]] | None = None,
) -> Iterator[Any]:
    """An MLflow run for one stage: resolved config as params, provenance as tags, its inputs
    as datasets (``{name: (path, context)}``, :func:`log_datasets`)."""
    import mlflow

    experiment_id = ensure_experiment(store_dir, experiment)
    all_tags = {
        "lcew.stage": stage,
        "dvc.stage": os.environ.get("DVC_STAGE", stage),
        "git.commit": git_commit(),
        "dvc.lock": lock_state(),
        **parent_tags(),
        **(tags or {}),
    }
    # inside another stage's run (tune rebuilding a trial's adjacency): a child of that run
    nested = mlflow.active_run() is not None
    with sigterm_unwinds():
        run = mlflow.start_run(
            experiment_id=experiment_id, nested=nested, run_name=run_name or stage, tags=all_tags
        )
        # ended here, not by start_run's context manager: that one ends whatever run is active
        # with FAILED for any exception, where an interrupted run is KILLED
        try:
            flat = {k: ("" if v is None else str(v))[:6000] for k, v in flatten(params).items()}
            mlflow.log_params(flat)
            if datasets:
                log_datasets(run.info.run_id, datasets, store_dir)
            yield run
        except BaseException as exc:
            stopped = interruption(exc)
            client = mlflow.MlflowClient()
            if stopped is None:
                record_failure(client, run.info.run_id, exc)
                mlflow.end_run("FAILED")
                raise
            record_interruption(client, run.info.run_id, stopped)
            mlflow.end_run("KILLED")  # stopped from outside: not a failure of the stage
            raise stopped from None
        mlflow.end_run("FINISHED")


def interruption(exc: BaseException, trainer=None):
    """The :class:`~lcew.errors.Interrupted` that ``exc`` is, or None: Ctrl-C (KeyboardInterrupt,
    or the ``SystemExit(1)`` Lightning turns it into after its graceful shutdown) and SIGTERM
    (ours, or Lightning's ``SIGTERMException`` during ``fit``)."""

    if isinstance(exc, Interrupted):
        return exc
    if isinstance(exc, KeyboardInterrupt):
        return Interrupted("SIGINT")
    if type(exc).__name__ == "SIGTERMException":
        return Interrupted("SIGTERM")
    if isinstance(exc, SystemExit) and trainer is not None and getattr(trainer, "interrupted", False):
        return Interrupted("SIGINT")
    return None


def record_interruption(client, run_id: str, stopped) -> None:
    """An interrupted run says so ("interrupted by SIGINT at epoch 18 of 100") in the tag
    ``lcew.interrupted`` and its note; :func:`clear_interruption` removes both once a rerun
    of the same run has finished."""
    text = str(stopped)
    try:
        client.set_tag(run_id, "lcew.interrupted", text)
        client.set_tag(
            run_id, "mlflow.note.content", f"{text[0].upper()}{text[1:]}; the same command resumes it"
        )
    except Exception:  # the store itself failed: the interruption matters more
        pass


def clear_interruption(client, run_id: str) -> None:
    """A resumed run that finished: no interruption or failure is left on it (the resume is
    recorded as ``lcew.resumed_after``)."""
    tags = client.get_run(run_id).data.tags
    before = tags.get("lcew.interrupted") or tags.get("lcew.error")
    if before is None:
        return
    for key in ("lcew.interrupted", "lcew.error"):
        if key in tags:
            client.delete_tag(run_id, key)
    client.set_tag(run_id, "lcew.resumed_after", before)
    client.set_tag(run_id, "mlflow.note.content", f"Finished after a resume (it was {before})")


def record_failure(client, run_id: str, exc: BaseException) -> None:
    """A failed run says why: the error as tag ``lcew.error`` and as the run's description
    (the note the MLflow UI shows on the run page)."""
    text = f"{type(exc).__name__}: {exc}"[:5000]
    try:
        client.set_tag(run_id, "lcew.error", text)
        client.set_tag(run_id, "mlflow.note.content", f"Failed: {text}")
    except Exception:  # the store itself failed: the original error matters more
        pass


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra is a dependency
    _HydraCallback = object


#: tries of :func:`log_datasets` against a concurrent insert of the same dataset
DATASET_LOG_ATTEMPTS = 5
#: how the backends word that insert's failure (sqlite; PostgreSQL, directly or through a server)
DUPLICATE_DATASET_MESSAGES = (
    "UNIQUE constraint failed: datasets.",
    'duplicate key value violates unique constraint "dataset_pk"',
)


def log_datasets(
    run_id: str, datasets: Mapping[str, tuple[str | os.PathLike, str]], store_dir: str | os.PathLike
) -> None:
    """Record a run's inputs as MLflow datasets (the UI's Datasets column): ``{name: (path,
    context[, digest])}``, the digest by default the content hash of the files."""
    import mlflow
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.data.sources import LocalArtifactDatasetSource
    from mlflow.entities import DatasetInput, InputTag
    from mlflow.exceptions import MlflowException

    inputs = []
    for name, (path, context, *digest) in datasets.items():  # (path, context[, digest])
        if not Path(path).exists():
            continue
        source = LocalArtifactDatasetSource(Path(path).resolve().as_uri())
        ds = MetaDataset(source=source, name=name, digest=digest[0] if digest else hash_paths(path))
        inputs.append(DatasetInput(ds._to_mlflow_entity(), tags=[InputTag("mlflow.data.context", context)]))
    if inputs:
        client = mlflow.MlflowClient(tracking_uri(store_dir))
        for attempt in range(DATASET_LOG_ATTEMPTS):
            try:
                client.log_inputs(run_id, datasets=inputs)
                return
            except MlflowException as exc:
                # Two cells of a parallel sweep logging the same new dataset race inside MLflow's
                # store (look-up, then insert) — sqlite, PostgreSQL and a server over either: the
                # loser's insert breaks the unique (experiment, name, digest) key and its
                # transaction is rolled back. Once the winner has committed, a retry finds the
                # dataset and links it to this run.
                last = attempt == DATASET_LOG_ATTEMPTS - 1
                if last or not any(m in str(exc) for m in DUPLICATE_DATASET_MESSAGES):
                    raise
                time.sleep(0.05 * (attempt + 1))


#: the sweep's parent run, passed to the multirun's jobs (joblib workers inherit the environment)
PARENT_RUN_ENV = "LCEW_PARENT_RUN_ID"


def parent_tags() -> dict[str, str]:
    """``mlflow.parentRunId`` of the running sweep, if any: the MLflow UI nests a sweep's cells
    under it."""
    parent = os.environ.get(PARENT_RUN_ENV)
    return {"mlflow.parentRunId": parent} if parent else {}


class EnsureStoreCallback(_HydraCallback):
    """Hydra callback of every stage: before a multirun starts its (possibly parallel) jobs,
    create the MLflow store once in the launching process — concurrent first-time migrations
    of one sqlite file crash (docs/decisions.md, "Python stack") — and one parent run for the sweep
    (``sweep-<stage>``, its overrides as a tag) whose children are the cells."""

    def __init__(self, store_dir: str, uri: str | None = None) -> None:
        self.store_dir, self.uri = store_dir, uri
        self.parent_run_id: str | None = None

    def on_multirun_start(self, config, **kwargs) -> None:
        import mlflow

        use_server(self.uri)
        ensure_store(self.store_dir)
        stage = config.hydra.job.name
        experiment = f"{config.tracking.experiment_prefix}/{stage}"
        overrides = " ".join(config.hydra.overrides.task)
        client = mlflow.MlflowClient(tracking_uri(self.store_dir))
        run = client.create_run(
            ensure_experiment(self.store_dir, experiment),
            run_name=f"sweep-{stage}",
            tags={
                "lcew.stage": stage,
                "lcew.sweep": overrides[:5000],
                "dvc.stage": os.environ.get("DVC_STAGE", stage),
                "git.commit": git_commit(),
                "dvc.lock": lock_state(),
            },
        )
        self.parent_run_id = run.info.run_id
        os.environ[PARENT_RUN_ENV] = self.parent_run_id
        # Hydra skips on_multirun_end when a job fails: the sweep then ends FAILED at exit
        atexit.register(self._end, "FAILED")

    def on_multirun_end(self, config, **kwargs) -> None:
        self._end("FINISHED")

    def _end(self, status: str) -> None:
        import mlflow

        if self.parent_run_id is not None:
            mlflow.MlflowClient(tracking_uri(self.store_dir)).set_terminated(self.parent_run_id, status)
            self.parent_run_id = None
            os.environ.pop(PARENT_RUN_ENV, None)
