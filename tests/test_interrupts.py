"""Interrupted and mistyped runs, with real signals sent to real processes: one line and
128 + the signal's number, the MLflow run KILLED saying how far it got, nothing half-written,
and a resumed training that leaves no trace of the interruption but a tag."""

from __future__ import annotations

import os
import pickle
import signal
import time
from pathlib import Path

import mlflow
import pytest

from conftest import REPO, run_stage, start_stage
from lcew.pipeline.tracking import tracking_uri


def _wait_for_run(store, experiment: str, ready, timeout_s: float = 120.0, proc=None):
    """The experiment's one run once ``ready(run)`` holds (polling the real store); if the
    stage ``proc`` ends meanwhile, what it said."""
    client = mlflow.MlflowClient(tracking_uri(store))
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the stage ended ({proc.returncode}): {proc.communicate()[1][-2000:]}")
        exp = client.get_experiment_by_name(experiment)
        runs = client.search_runs([exp.experiment_id]) if exp else []
        if runs and ready(client, runs[0]):
            return runs[0]
        time.sleep(0.3)
    raise AssertionError(f"no ready run in {experiment} after {timeout_s} s")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_recording_stopped_by_a_signal_says_so_in_one_line_and_in_mlflow(tmp_path, sig):
    store, out = tmp_path / "mlruns", tmp_path / "raw"
    proc = start_stage(
        "record",
        "record.duration_min=30",
        "sim.warmup_min=0.5",
        f"out_dir={out}",
        f"summary_file={tmp_path / 'summary.json'}",
        f"per_minute_file={tmp_path / 'per_minute.csv'}",
        f"metrics_file={tmp_path / 'record.json'}",
        f"tracking.store_dir={store}",
        "progress=false",
    )
    _wait_for_run(store, "lcew/record", lambda c, r: r.info.status == "RUNNING", proc=proc)
    time.sleep(2.0)  # inside SUMO's stepping
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, err[-2000:]
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err[-2000:]
    assert lines[0].startswith(f"record: interrupted by {name}") and "run the same command again" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".raw*"))  # no output, no temporary folder
    run = _wait_for_run(store, "lcew/record", lambda c, r: r.info.status != "RUNNING", 10)
    assert run.info.status == "KILLED" and run.data.tags["lcew.interrupted"] == f"interrupted by {name}"


def test_an_interruption_crosses_process_boundaries_intact():
    """A multirun's worker raises Interrupted and joblib pickles it back to the parent (the
    default rebuild from the exit code failed there, and the parent printed a traceback)."""
    from lcew.errors import Interrupted

    back = pickle.loads(pickle.dumps(Interrupted("SIGTERM", "at epoch 3 of 25")))
    assert (back.code, str(back)) == (143, "interrupted by SIGTERM at epoch 3 of 25")


@pytest.mark.slow  # ~1-2 min of two SUMO workers (the pickling itself is the test above)
def test_a_parallel_multirun_stopped_by_sigterm_ends_in_one_line(tmp_path):
    """SIGTERM to the whole process group (how a scheduler or a closing terminal stops it):
    the joblib workers stop, and the parent ends with one line and 143."""
    store = tmp_path / "mlruns"
    store.mkdir()
    client = mlflow.MlflowClient(tracking_uri(store))  # not ensure_store: it sets the global URI
    client.search_experiments()  # the tables exist before the command starts: no race on them
    proc = start_stage(
        "record", "--multirun", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
        f"hydra.sweep.dir={tmp_path / 'multirun'}", "sim.seed=1,2",
        "record.duration_min=30", "sim.warmup_min=0.5", f"out_dir={tmp_path}/raw_${{sim.seed}}",
        f"summary_file={tmp_path}/summary_${{sim.seed}}.json",
        f"per_minute_file={tmp_path}/per_minute_${{sim.seed}}.csv",
        f"metrics_file={tmp_path}/record_${{sim.seed}}.json",
        f"tracking.store_dir={store}", "progress=false",
        start_new_session=True,
    )  # fmt: skip
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        exp = client.get_experiment_by_name("lcew/record")
        running = [r for r in client.search_runs([exp.experiment_id])] if exp else []
        if sum(r.info.status == "RUNNING" for r in running) == 2:
            break
        time.sleep(0.3)
    time.sleep(2.0)  # both workers inside SUMO's stepping
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err[-2000:]
    lines = err.strip().splitlines()
    assert "Traceback" not in err and lines[-1].startswith("record: interrupted by SIGTERM"), err[-2000:]
    assert not [line for line in lines if "warn" in line.lower()], err[-2000:]
    assert not list(tmp_path.glob("raw_*"))


def _train_args(adjacency, store, cell, *extra):
    extracted_dir, adj_file, _ = adjacency
    return [
        f"extracted_dir={extracted_dir}",
        f"adjacency_file={adj_file}",
        f"out_dir={cell}",
        f"tracking.store_dir={store}",
        "model=stgcnn_l",
        "horizon=15",
        "progress=false",
        *extra,
    ]


def test_training_interrupted_by_ctrl_c_says_at_which_epoch_and_a_rerun_clears_it(adjacency, tmp_path):
    store, cell = tmp_path / "mlruns", tmp_path / "cell"
    # 10 epochs: the signal comes after 2, with 8 to spare on a busy machine; the rerun trains all 10
    args = _train_args(adjacency, store, cell, "trainer.max_epochs=10")
    proc = start_stage("train", *args)

    def two_epochs(client, run):
        return len(client.get_metric_history(run.info.run_id, "val_loss")) >= 2

    run = _wait_for_run(store, "lcew/train", two_epochs, 300, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err and last.startswith("train: interrupted by SIGINT at epoch "), err[-2000:]
    assert last.split(" at epoch ")[1].split(";")[0].endswith(" of 10")
    killed = mlflow.MlflowClient(tracking_uri(store)).get_run(run.info.run_id)
    assert killed.info.status == "KILLED"
    said = killed.data.tags["lcew.interrupted"]
    note = killed.data.tags["mlflow.note.content"]
    assert said.startswith("interrupted by SIGINT at epoch ") and note.lower().startswith(said.lower())
    assert not cell.exists()
    done = run_stage("train", *args)
    assert done.returncode == 0, done.stderr[-2000:]
    finished = mlflow.MlflowClient(tracking_uri(store)).get_run(run.info.run_id)
    tags = finished.data.tags
    assert finished.info.status == "FINISHED" and "lcew.interrupted" not in tags and "lcew.error" not in tags
    assert tags["lcew.resumed_after"] == said and "Failed" not in tags["mlflow.note.content"]


def test_a_crash_before_training_ends_the_run_failed_with_its_error(adjacency, tmp_path):
    """Lightning refuses the TPU accelerator (no torch_xla) when the Trainer is made, after the
    run exists: the run ends FAILED with that error, not RUNNING forever."""
    store = tmp_path / "mlruns"
    done = run_stage("train", *_train_args(adjacency, store, tmp_path / "cell", "trainer.accelerator=tpu"))
    assert done.returncode != 0
    run = _wait_for_run(store, "lcew/train", lambda c, r: True, 10)
    assert run.info.status == "FAILED" and "torch_xla" in run.data.tags["lcew.error"]  # the TPU package


def test_a_mistyped_trainer_argument_is_one_line_naming_the_nearest(adjacency, tmp_path):
    store = tmp_path / "mlruns"
    done = run_stage("train", *_train_args(adjacency, store, tmp_path / "cell", "+trainer.max_epoch=3"))
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "trainer.max_epoch" in lines[0] and "did you mean max_epochs" in lines[0]
    assert not (store / "mlflow.db").exists() or not mlflow.MlflowClient(tracking_uri(store)).search_runs(
        [e.experiment_id for e in mlflow.MlflowClient(tracking_uri(store)).search_experiments()]
    )


@pytest.mark.parametrize(
    "override, words",
    [
        ("horizn=20", ("config field 'horizn'", "did you mean horizon?")),
        ("+foo=1", ("config field 'foo'", "adds a setting that `train` does not have")),
        ("model.lrr=0.1", ("config field 'model.lrr'", "did you mean model.lr")),
    ],
)
def test_a_mistyped_or_unknown_key_is_one_line_naming_the_nearest(tmp_path, override, words):
    """A plain typo got Hydra's six-line message and exit 1; `+foo=1` was accepted silently."""
    done = run_stage("train", override, f"tracking.store_dir={tmp_path / 'mlruns'}")
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines
    assert not (tmp_path / "mlruns").exists()


def test_the_pipelines_own_commands_pass_the_override_check():
    """Every stage command of dvc.yaml (grids filled in from params.yaml) names only settings
    the stage has: the check must not refuse what the pipeline runs."""
    import re
    import shlex

    import yaml

    from lcew.pipeline.stages import unknown_override

    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    params = yaml.safe_load((REPO / "params.yaml").read_text())

    def fill(m):
        value = params
        for part in m.group(1).split("."):
            value = value[part]
        return str(value)

    checked = 0
    for stage in stages.values():
        for cmd in stage["cmd"] if isinstance(stage["cmd"], list) else [stage["cmd"]]:
            for part in re.sub(r"\$\{([^}]+)\}", fill, cmd).split(" && "):  # a stage's sweeps in turn
                words = shlex.split(part)
                if words[0].startswith("lcew-"):
                    unknown_override(words[0].removeprefix("lcew-"), words[1:])
                    checked += 1
    assert checked >= 15


def test_a_cell_being_trained_refuses_a_second_identical_run_in_one_line(adjacency, tmp_path):
    """Two identical `train` commands at once both reported success and left the cell without
    config.json / mlflow_run_id; the second now refuses while the first holds the cell."""
    store, cell = tmp_path / "mlruns", tmp_path / "cell"
    args = _train_args(adjacency, store, cell, "trainer.max_epochs=40")
    first = start_stage("train", *args)
    try:
        _wait_for_run(store, "lcew/train", lambda c, r: r.info.status == "RUNNING", 300, first)
        second = run_stage("train", *args)
        assert second.returncode == 2, second.stderr[-2000:]
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"is being trained by process {first.pid}" in lines[0], lines
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=60)
    assert first.returncode == 130
    runs = mlflow.MlflowClient(tracking_uri(store)).search_runs(
        [mlflow.MlflowClient(tracking_uri(store)).get_experiment_by_name("lcew/train").experiment_id]
    )
    assert len(runs) == 1  # the refused run made none


def test_every_stage_is_an_installed_command_too(tmp_path):
    """`lcew-<stage>` is `python -m lcew.pipeline.<stage>` (pyproject's scripts, installed by the
    set-up): one per stage config, each with its help and its key check."""
    import subprocess
    import sys
    import tomllib

    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    stages = sorted(p.stem for p in (REPO / "conf").glob("*.yaml") if p.stem != "common")
    assert scripts == {f"lcew-{s}": f"lcew.pipeline.{s}:main" for s in stages}
    bin_dir = Path(sys.executable).parent
    shown = subprocess.run([bin_dir / "lcew-extract", "--help"], capture_output=True, text=True, cwd=tmp_path)
    assert shown.returncode == 0 and shown.stdout.startswith("lcew-extract: "), shown.stderr[-2000:]
    typo = subprocess.run([bin_dir / "lcew-train", "horizn=20"], capture_output=True, text=True, cwd=tmp_path)
    assert typo.returncode == 2 and "did you mean horizon" in typo.stderr, typo.stderr[-2000:]


def test_each_stage_help_says_what_it_does_reads_and_writes():
    """`--help` was Hydra's generic dump; each stage's header now says what it does, reads and
    writes (two as typed in a subprocess, every stage's config composed)."""
    from lcew.pipeline.stages import compose_stage

    stages = sorted(p.stem for p in (REPO / "conf").glob("*.yaml") if p.stem != "common")
    assert len(stages) >= 11
    for stage in stages:
        header = compose_stage(stage, [], return_hydra_config=True).hydra.help.header
        first, reads, writes = header.splitlines()
        assert first.startswith(f"lcew-{stage}: ") and reads.startswith("Reads: "), stage
        assert writes.startswith("Writes: "), stage
    for stage in ("extract", "simulate"):
        done = run_stage(stage, "--help")
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.startswith(f"lcew-{stage}: ") and "\nWrites: " in done.stdout
        assert "is powered by Hydra" not in done.stdout


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_inside_a_batch_stops_at_the_next_batch_and_twice_at_once(presses):
    """One Ctrl-C during fit is held to the next batch boundary: raised wherever the main thread
    was (inside the MLflow logger's sqlite write, CI's stop 33) it left the store locked and the
    KILLED status waited 20 s per write. The step that got it runs to its end; a second press
    stops inside it."""
    import lightning.pytorch as pl
    import torch
    from torch.utils.data import DataLoader, TensorDataset

    from lcew.models.training import CtrlCBetweenBatches

    finished_steps = []

    class SignalledInStep(pl.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def training_step(self, batch, index):
            if index == 1:
                for _ in range(presses):
                    os.kill(os.getpid(), signal.SIGINT)
            sum(range(10_000))  # the bytecode boundaries a handler's KeyboardInterrupt would land on
            finished_steps.append(index)
            return (self.w - batch[0]).pow(2).sum()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.1)

        def train_dataloader(self):
            return DataLoader(TensorDataset(torch.ones(6, 1)), batch_size=1)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    try:
        trainer = pl.Trainer(
            max_epochs=1,
            callbacks=[CtrlCBetweenBatches()],
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
        )
        with pytest.raises(SystemExit):  # Lightning's graceful shutdown after a KeyboardInterrupt
            trainer.fit(SignalledInStep())
    finally:
        signal.signal(signal.SIGINT, previous)  # Lightning's shutdown leaves SIGINT ignored
    assert trainer.interrupted
    assert finished_steps == ([0, 1] if presses == 1 else [0])
