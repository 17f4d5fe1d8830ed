"""Every DVC stage depends on exactly the code it runs: the lcew sources its command imports,
at module level or inside functions, transitively (``lcew.code_identity.stage_sources``), are
its ``deps`` — none missing (``dvc repro`` would keep stale results) and none extra (an edit
elsewhere would rerun it). The same answer is a grid cell's code identity, so editing Table 3's
code reruns ``table3`` and keeps every training and closed-loop cell."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
import yaml

from lcew.code_identity import EXEMPT, SRC, code_hash, import_closure, stage_sources

REPO = Path(__file__).resolve().parents[1]
STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _entry(stage: dict) -> str:
    match = re.search(r"python -m (lcew\.\w+)", stage["cmd"])
    assert match, f"not an lcew entry point: {stage['cmd']}"
    return match.group(1)


def code_deps(stage: dict) -> list[str]:
    return sorted(d.removeprefix("src/") for d in stage.get("deps", []) if str(d).startswith("src/"))


@pytest.mark.parametrize("name", sorted(STAGES))
def test_each_stage_depends_on_exactly_the_code_its_command_imports(name):
    stage = STAGES[name]
    wanted, listed = stage_sources(_entry(stage)), code_deps(stage)
    missing, extra = sorted(set(wanted) - set(listed)), sorted(set(listed) - set(wanted))
    assert not missing, f"dvc.yaml stage {name} runs but does not list in deps: {missing}"
    assert not extra, f"dvc.yaml stage {name} lists code it does not run: {extra}"


def test_the_closure_follows_imports_inside_functions_and_across_packages():
    # lcew.mi imports the precompute, which imports the compiled kernel; the warner loads the
    # predictor only inside warner_from_config
    assert "lcew/kernels/compiled.py" in import_closure("lcew.mi")
    assert "lcew/models/training.py" in import_closure("lcew.warn")
    # the exemptions are real modules (a renamed one must not silently widen the rule)
    assert all((SRC / p).exists() for p in EXEMPT)


def test_editing_table3_code_reruns_table3_and_keeps_the_cells(tmp_path):
    """In a copy of the sources: an edit to Table 3's statistics changes table3's code hash and
    neither the training cells' nor the closed-loop cells'; an edit to the closed loop changes
    the closed-loop cells' and not the training cells'."""
    src = tmp_path / "src"
    shutil.copytree(SRC / "lcew", src / "lcew", ignore=shutil.ignore_patterns("__pycache__"))
    entries = ("lcew.train", "lcew.simulate", "lcew.table3")
    before = {e: code_hash(e, src) for e in entries}
    with (src / "lcew/simulation/table3.py").open("a") as f:
        f.write("\nSOME_NEW_CONSTANT = 1\n")
    after_table3 = {e: code_hash(e, src) for e in entries}
    assert after_table3["lcew.table3"] != before["lcew.table3"]
    assert after_table3["lcew.train"] == before["lcew.train"]
    assert after_table3["lcew.simulate"] == before["lcew.simulate"]
    with (src / "lcew/simulation/closed_loop.py").open("a") as f:
        f.write("\nSOME_NEW_CONSTANT = 1\n")
    assert code_hash("lcew.simulate", src) != before["lcew.simulate"]
    assert code_hash("lcew.train", src) == before["lcew.train"]
    # and DVC agrees: table3's deps hold the file, no training or closed-loop stage's do
    holding = {name for name, stage in STAGES.items() if "lcew/simulation/table3.py" in code_deps(stage)}
    assert "table3" in holding and not holding & {"train", "simulate_none", "simulate_lcew", "evaluate"}
