"""The commands of `make lint` (part of `make test`) in a checkout where the pipeline has run: the folders it
writes at the top (optuna/ of `lcew.pipeline.tune`, mlruns/, data/, ...) must not change the verdict —
ruff took an `optuna/` folder for first-party code and failed the import order."""

from __future__ import annotations

import shutil
import subprocess

from conftest import REPO


def lint_recipe() -> list[str]:
    """The commands of the Makefile's ``lint`` target, as written there."""
    lines = (REPO / "Makefile").read_text().splitlines()
    start = lines.index(next(line for line in lines if line.startswith("lint:"))) + 1
    recipe = []
    for line in lines[start:]:
        if not line.startswith("\t"):
            break
        recipe.append(line.strip())
    return recipe


def test_make_lint_passes_in_a_checkout_with_the_pipelines_folders(tmp_path):
    copy = tmp_path / "repo"
    copy.mkdir()
    shutil.copy(REPO / "pyproject.toml", copy / "pyproject.toml")
    for name in ("src", "tests", "benchmarks"):
        shutil.copytree(REPO / name, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("optuna/trials", "mlruns", "data/extracted", "models", "logs", "reports", "metrics"):
        (copy / folder).mkdir(parents=True)
    (copy / "optuna" / "studies.db").write_bytes(b"")
    recipe = lint_recipe()
    assert recipe and all("ruff" in cmd for cmd in recipe), recipe
    for cmd in recipe:  # the target's commands, with the project's own environment's ruff
        cmd = cmd.replace("$(BIN)", str(REPO / ".venv" / "bin"))
        done = subprocess.run(["bash", "-c", cmd], cwd=copy, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, (cmd, (done.stdout + done.stderr)[-3000:])
