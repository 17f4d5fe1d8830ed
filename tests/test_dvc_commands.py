"""The README's `dvc exp run -S ...` commands (and `make table2-study`), run as typed by DVC
itself in a scratch repository that holds the project's params.yaml and a stand-in stage: the
overrides must parse (DVC refuses unquoted commas as a sweep) and leave each grid as the
comma-separated string the stage commands splice into their Hydra sweeps."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            if line.strip().startswith("dvc exp run"):
                commands.append(line.split("   #")[0].strip())
    return commands


def makefile_study_command(target: str = "table2-study") -> str:
    out = subprocess.run(["make", "-n", target], cwd=REPO, capture_output=True, text=True).stdout
    line = next(ln for ln in out.replace("\\\n", " ").splitlines() if "dvc exp run" in ln)
    return line.strip()


def test_the_readme_shows_the_study_and_the_closed_loop_commands():
    commands = readme_commands()
    assert any("grids.eval_seeds" in c for c in commands)
    assert any("grids.train_seeds" in c and "stgcnn_mi_disp" in c for c in commands)
    # the README shows what each study target runs
    studies = ("table2-study", "table3-study", "calibrate-study")
    assert all(makefile_study_command(target) in commands for target in studies)


@pytest.mark.parametrize(
    "command",
    readme_commands()
    + [makefile_study_command(t) for t in ("table2-study", "table3-study", "calibrate-study")],
)
def test_readme_dvc_exp_run_command_as_typed(command, tmp_path):
    args = shlex.split(command)
    target = next((a for a in reversed(args) if not a.startswith("-") and "=" not in a), None)
    target = None if target in ("run", "exp", "dvc") else target
    (tmp_path / "params.yaml").write_text((REPO / "params.yaml").read_text())
    stage = target or "evaluate"
    dump = (
        f"{sys.executable} -c \"import yaml, json; print(json.dumps(yaml.safe_load(open('params.yaml'))))\""
    )
    (tmp_path / "dvc.yaml").write_text(
        yaml.safe_dump(
            {"stages": {stage: {"cmd": f"{dump} > out.json", "params": ["grids"], "outs": ["out.json"]}}}
        )
    )
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    for cmd in (
        ["git", "init", "-q"],
        ["dvc", "init", "-q"],
        ["git", "add", "-A"],
        [*git, "commit", "-qm", "init"],
    ):
        subprocess.run(cmd, cwd=tmp_path, check=True, env=env, capture_output=True)
    done = subprocess.run(
        command, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    grids = yaml.safe_load((tmp_path / "params.yaml").read_text())["grids"]
    for key, value in re.findall(r"grids\.(\w+)=(\S+)", command):
        expected = value.strip("'\"")
        assert str(grids[key]) == expected  # one comma-separated string, no brackets or quotes
    assert (tmp_path / "out.json").exists()
