"""Results without recomputing (README "Sharing results"): `dvc push` to a folder remote on one
clone, `dvc pull` on a fresh clone of it, and `dvc repro` there finds nothing to run — real git,
real DVC, the project's own dvc.yaml and its record stage (shortened to a minute)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, readme_commands

BIN = Path(sys.executable).parent


def _run(cwd: Path, *cmd: str) -> str:
    env = {
        **os.environ,
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
        "DVC_NO_ANALYTICS": "1",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, f"{' '.join(cmd)}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done.stdout + done.stderr


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow  # 3 min: a project copy, a recording, two DVC repositories
def test_pushed_results_pull_into_a_fresh_clone_that_then_has_nothing_to_rerun(tmp_path):
    commands = readme_commands("dvc remote", "dvc push", "dvc pull")
    assert commands == ["dvc remote add -d shared /path/to/dvc-store", "dvc push", "dvc pull"]
    # the project's tracked files as a repository of their own (what a clone holds)
    first = tmp_path / "first"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    for name in files.decode().split("\0"):
        if name and (REPO / name).is_file():
            (first / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, first / name)
    # the pipeline cut to its first stage (a full `dvc repro` takes an hour): `dvc pull` checks
    # out every stage's outputs, and a clone has only those of the stages it ran
    import yaml

    pipeline = yaml.safe_load((first / "dvc.yaml").read_text())
    pipeline["stages"] = {"record": pipeline["stages"]["record"]}
    (first / "dvc.yaml").write_text(yaml.safe_dump(pipeline, sort_keys=False))
    (first / "dvc.lock").unlink()
    record = first / "conf" / "record.yaml"
    record.write_text(record.read_text().replace("duration_min: 30.0", "duration_min: 1.0", 1))
    sim = first / "conf" / "sim" / "default.yaml"
    sim.write_text(sim.read_text().replace("warmup_min: 5.0", "warmup_min: 1.0", 1))
    git = lambda cwd, *a: _run(cwd, "git", "-c", "user.email=t@lcew", "-c", "user.name=t", *a)  # noqa: E731
    git(first, "init", "-q")
    git(first, "add", "-A")
    git(first, "commit", "-qm", "project")
    _run(first, "dvc", "repro", "record")
    store = tmp_path / "dvc-store"
    for command in commands[:2]:  # as the README shows them, the store's path filled in
        _run(first, *command.replace("/path/to/dvc-store", str(store)).split())
    git(first, "add", "-A")
    git(first, "commit", "-qm", "recorded")
    # a fresh clone: git brings the code, dvc.lock and the small metrics; the data comes from the store
    second = tmp_path / "second"
    git(tmp_path, "clone", "-q", str(first), str(second))
    assert not (second / "data" / "raw" / "sumo_merge").exists()
    _run(second, *commands[2].split())
    assert _digest(second / "data" / "raw" / "sumo_merge") == _digest(first / "data" / "raw" / "sumo_merge")
    assert "up to date" in _run(second, "dvc", "status", "record")
    shown = _run(second, "dvc", "repro", "record")
    assert "didn't change, skipping" in shown and "Running stage" not in shown
