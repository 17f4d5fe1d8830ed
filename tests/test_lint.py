"""`make lint` (part of `make test`) in a checkout where the pipeline has run: the folders it
writes at the top (optuna/ of `lcew.tune`, mlruns/, data/, ...) must not change the verdict —
ruff took an `optuna/` folder for first-party code and failed the import order."""

from __future__ import annotations

import shutil
import subprocess

from conftest import REPO


def test_make_lint_passes_in_a_checkout_with_the_pipelines_folders(tmp_path):
    copy = tmp_path / "repo"
    copy.mkdir()
    for name in ("Makefile", "pyproject.toml", "requirements.lock"):
        shutil.copy(REPO / name, copy / name)
    for name in ("src", "tests", "benchmarks"):
        shutil.copytree(REPO / name, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("optuna/trials", "mlruns", "data/extracted", "models", "logs", "reports", "metrics"):
        (copy / folder).mkdir(parents=True)
    (copy / "optuna" / "studies.db").write_bytes(b"")
    venv = REPO / ".venv"  # the project's own environment (its stamp matches the copied lock)
    done = subprocess.run(
        ["make", "lint", f"VENV={venv}"], cwd=copy, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    assert "All checks passed!" in done.stdout
