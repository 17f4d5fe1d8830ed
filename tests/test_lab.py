"""The lab (``make lab-up``): PostgreSQL, an MLflow server with its artifact proxy and a Ray head,
loopback only; grids of `train`, `simulate` and a 2-worker Optuna study through Ray with tracking
on the server (README "On a cluster"). Real servers, in a network namespace of their own: the
test needs root and PostgreSQL's programs, as CI has them."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import REPO, readme_commands
from lcew.lab import LOOPBACK, PG_BIN, PORTS, Lab

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("ip") or not (PG_BIN / "initdb").exists(),
    reason="the lab needs root (a network namespace) and PostgreSQL's programs",
)


def _alive(pid: int) -> bool:
    """Running, not a zombie left for an init that does not reap (this machine's)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return False


#: 4 processes logging the same new datasets to one server at once (PostgreSQL behind it): the
#: race of parallel cells, which failed 7 of 20 rounds through a server before the retry knew it
RACE = textwrap.dedent(
    """
    import json, multiprocessing as mp, sys, mlflow
    from lcew.pipeline.tracking import ensure_experiment, log_datasets

    def cell(runs, path, barrier):
        for r, run_id in enumerate(runs):
            barrier.wait(timeout=60)
            log_datasets(run_id, {"samples": (path, "training", f"digest-{r}")}, "-")

    if __name__ == "__main__":
        client = mlflow.MlflowClient()
        experiment = ensure_experiment("-", "race/train")
        runs = [[client.create_run(experiment).info.run_id for _ in range(8)] for _ in range(4)]
        ctx = mp.get_context("spawn")
        barrier = ctx.Barrier(4)
        cells = [ctx.Process(target=cell, args=(r, sys.argv[1], barrier), daemon=True) for r in runs]
        for p in cells:
            p.start()
        for p in cells:
            p.join(180)
        inputs = [[[(d.dataset.name, d.dataset.digest) for d in client.get_run(i).inputs.dataset_inputs]
                   for i in cell] for cell in runs]
        print(json.dumps({"exit": [p.exitcode for p in cells], "inputs": inputs}))
    """
)

#: what the test reads back from the server and the study, run inside the lab
CHECK = textwrap.dedent(
    """
    import json, mlflow, optuna, os, sys
    client = mlflow.MlflowClient()
    out = {}
    for stage in ("train", "simulate", "tune"):
        exp = client.get_experiment_by_name(f"lcew/{stage}")
        runs = client.search_runs([exp.experiment_id])
        out[stage] = [
            {"name": r.info.run_name, "status": r.info.status, "id": r.info.run_id,
             "parent": r.data.tags.get("mlflow.parentRunId"), "artifacts": r.info.artifact_uri,
             "datasets": sorted(d.dataset.name for d in r.inputs.dataset_inputs)}
            for r in runs
        ]
    version = client.get_model_version_by_alias("lab-predictor", "champion")
    files = os.listdir(mlflow.artifacts.download_artifacts("models:/lab-predictor@champion"))
    out["model"] = {"version": version.version, "files": sorted(files)}
    study = optuna.load_study(study_name="stgcnn_mi_h20", storage=sys.argv[1])
    out["trials"] = [t.state.name for t in study.trials]
    print(json.dumps(out))
    """
)


def test_the_readme_lab_runs_grids_on_ray_with_tracking_and_studies_on_servers_loopback_only(
    adjacency, tmp_path
):
    """The README's lab commands as typed (tiny data in a folder of their own, where their
    outputs land), then what the servers hold: parent and child runs, datasets, artifacts
    through the proxy, a registered model, one study's trials from two workers."""
    extracted, adjacency_file, _ = adjacency
    commands = readme_commands("make lab-", "python -m lcew.lab")
    assert commands[0] == "make lab-up" and commands[-1] == "make lab-down" and len(commands) == 5, commands
    lab = Lab(tmp_path / "lab")
    work = tmp_path / "work"  # not the checkout: the cells must run (and write) where launched
    shutil.copytree(extracted, work / "data" / "extracted" / "sumo_merge")
    (work / "data" / "adjacency" / "sumo_merge").mkdir(parents=True)
    shutil.copy(adjacency_file, work / "data" / "adjacency" / "sumo_merge" / "adjacency.pt")
    env = {
        **os.environ,
        "LCEW_LAB_DIR": str(lab.root),
        "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
    }
    env.pop("MLFLOW_TRACKING_URI", None)

    def sh(command: str, cwd=work, check=True) -> subprocess.CompletedProcess:
        done = subprocess.run(
            shlex.split(command), cwd=cwd, env=env, capture_output=True, text=True, timeout=900
        )
        assert not check or done.returncode == 0, f"{command}\n{done.stderr[-3000:]}"
        return done

    sh(commands[0], cwd=REPO)
    started = set(lab._pids())
    try:
        # every service listens, and only on loopback
        listening = sh("python -m lcew.lab exec -- ss -ltnH").stdout.split("\n")
        local = [line.split()[3] for line in listening if line.split()]
        assert {Lab._address(a) for a in local} <= set(LOOPBACK), local
        assert {int(a.rsplit(":", 1)[1]) for a in local} >= set(PORTS.values())
        for command in commands[1:-1]:
            sh(command)
        assert sorted(p.parts[-4] for p in (work / "models").glob("*/h15/seed0/best.ckpt")) == [
            "stgcnn",
            "stgcnn_mi",
        ]
        assert sorted(p.parts[-4] for p in (work / "simulations").glob("*/*/*/summary.json")) == [
            "none",
            "ttc",
        ]

        # the same grid under the joblib launcher finds every cell complete: the same cells
        ckpts = {p: p.stat().st_mtime_ns for p in (work / "models").glob("*/h15/seed0/best.ckpt")}
        sh(commands[1].replace("hydra/launcher=cluster", "hydra/launcher=joblib"))
        assert {p: p.stat().st_mtime_ns for p in ckpts} == ckpts

        # a bad cell ends the sweep with its one line and exit 2, not Ray's crash and retries
        bad = sh(
            "python -m lcew.lab exec -- lcew-simulate --multirun hydra/launcher=cluster seed=-1,-2",
            check=False,
        )
        assert bad.returncode == 2, bad.stderr[-3000:]
        errors = [line for line in bad.stderr.splitlines() if "error:" in line or "Traceback" in line]
        assert len(errors) == 1 and errors[0].startswith("error: config field 'seed': must be >= 0"), errors

        # the predictor registered on the server, its files through the artifact proxy
        publish = (
            "from lcew.pipeline.registry import publish_predictors as p; "
            "p('models', 'data/extracted/sumo_merge', 'data/adjacency/sumo_merge/adjacency.pt', "
            "store_dir='-', "
            "register_model='stgcnn_mi', register_horizon=15, name='lab-predictor', alias='champion')"
        )
        sh(f"python -m lcew.lab exec -- python -c {shlex.quote(publish)}")
        (work / "race.py").write_text(RACE)
        (work / "samples.parquet").write_bytes(b"x")
        race = json.loads(
            sh("python -m lcew.lab exec -- python race.py samples.parquet").stdout.splitlines()[-1]
        )
        storage = lab.env()["LCEW_OPTUNA_STORAGE"]
        found = json.loads(
            sh(f"python -m lcew.lab exec -- python -c {shlex.quote(CHECK)} {storage}").stdout.splitlines()[-1]
        )
    finally:
        sh(commands[-1], cwd=REPO)
    assert not lab.running() and not any(_alive(pid) for pid in started)

    for stage, n_cells in (("train", 2), ("simulate", 2)):
        runs = found[stage]
        finished = {r["id"] for r in runs if r["name"] == f"sweep-{stage}" and r["status"] == "FINISHED"}
        children = [r for r in runs if r["parent"] in finished]  # the joblib rerun of train: no cell
        assert len(children) == n_cells and len({r["parent"] for r in children}) == 1, runs
        assert {r["status"] for r in children} == {"FINISHED"}
        assert all(r["artifacts"].startswith("mlflow-artifacts:/") for r in runs)  # the server's proxy
    assert {tuple(r["datasets"]) for r in found["train"] if r["parent"]} == {("adjacency", "samples")}
    assert [r["status"] for r in found["simulate"] if r["name"] == "sweep-simulate"].count("FAILED") == 1
    assert found["model"]["version"] == "1" and "MLmodel" in found["model"]["files"]
    assert race["exit"] == [0, 0, 0, 0]
    assert all(i == [[["samples", f"digest-{r}"]] for r in range(8)] for i in race["inputs"]), race["inputs"]
    # one study, two workers (each its own parent run with its trials as children)
    studies = {r["id"]: r["name"] for r in found["tune"] if r["name"].startswith("study-")}
    assert sorted(studies.values()) == ["study-stgcnn_mi_h20", "study-stgcnn_mi_h20-worker1"]
    trials = [r for r in found["tune"] if r["name"].startswith("trial-")]
    assert {studies[r["parent"]] for r in trials} == set(studies.values())
    assert 3 <= len(found["trials"]) <= 4 and set(found["trials"]) <= {"COMPLETE", "PRUNED"}
