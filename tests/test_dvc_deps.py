"""Every DVC stage depends on exactly the code it runs: the lcew sources its command imports,
at module level or inside functions, transitively (``lcew.pipeline.code_identity.stage_sources``), are
its ``deps`` — none missing (``dvc repro`` would keep stale results) and none extra (an edit
elsewhere would rerun it). The same answer is a grid cell's code identity, so editing Table 3's
code reruns ``table3`` and keeps every training and closed-loop cell."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from lcew.pipeline.code_identity import (
    EXEMPT,
    SRC,
    code_hash,
    command_entry,
    import_closure,
    stage_sources,
    sync_dvc_deps,
)

REPO = Path(__file__).resolve().parents[1]
STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _entry(stage: dict) -> str:
    return command_entry(" ".join(stage["cmd"].split()))


def code_deps(stage: dict) -> list[str]:
    return sorted(d.removeprefix("src/") for d in stage.get("deps", []) if str(d).startswith("src/"))


@pytest.mark.parametrize("name", sorted(STAGES))
def test_each_stage_depends_on_exactly_the_code_its_command_imports(name):
    stage = STAGES[name]
    wanted, listed = stage_sources(_entry(stage)), code_deps(stage)
    missing, extra = sorted(set(wanted) - set(listed)), sorted(set(listed) - set(wanted))
    fix = "(python -m lcew.pipeline.code_identity rewrites them)"
    assert not missing, f"dvc.yaml stage {name} runs but does not list in deps: {missing} {fix}"
    assert not extra, f"dvc.yaml stage {name} lists code it does not run: {extra} {fix}"


def test_the_deps_writer_brings_a_stale_dvc_yaml_in_line(tmp_path):
    """The command that rewrites the code deps: a stage missing one source and listing one that
    does not exist gets exactly its sources back; its data deps and comments stay."""
    text = (REPO / "dvc.yaml").read_text()
    stale = text.replace("      - src/lcew/data/roi.py\n", "", 1).replace(
        "    cmd: lcew-extract\n    deps:\n",
        "    cmd: lcew-extract\n    deps:\n      - src/lcew/gone.py\n",
        1,
    )
    assert stale != text
    (tmp_path / "dvc.yaml").write_text(stale)
    assert "extract" in sync_dvc_deps(tmp_path / "dvc.yaml")
    assert (tmp_path / "dvc.yaml").read_text() == text
    assert sync_dvc_deps(tmp_path / "dvc.yaml") == []


def test_the_closure_follows_imports_inside_functions_and_across_packages():
    # lcew.pipeline.mi imports the precompute, which imports the compiled kernel; the warner loads the
    # predictor only inside warner_from_config
    assert "lcew/kernels/compiled.py" in import_closure("lcew.pipeline.mi")
    assert "lcew/models/predictor.py" in import_closure("lcew.pipeline.warn")
    # the exemptions are real modules (a renamed one must not silently widen the rule)
    assert all((SRC / p).exists() for p in EXEMPT)


def test_editing_table3_code_reruns_table3_and_keeps_the_cells(tmp_path):
    """In a copy of the sources: an edit to Table 3's statistics changes table3's code hash and
    neither the training cells' nor the closed-loop cells'; an edit to the closed loop changes
    the closed-loop cells' and not the training cells'."""
    src = tmp_path / "src"
    shutil.copytree(SRC / "lcew", src / "lcew", ignore=shutil.ignore_patterns("__pycache__"))
    entries = ("lcew.pipeline.train", "lcew.pipeline.simulate", "lcew.pipeline.table3")
    before = {e: code_hash(e, src) for e in entries}
    with (src / "lcew/simulation/comparison.py").open("a") as f:
        f.write("\nSOME_NEW_CONSTANT = 1\n")
    after_table3 = {e: code_hash(e, src) for e in entries}
    assert after_table3["lcew.pipeline.table3"] != before["lcew.pipeline.table3"]
    assert after_table3["lcew.pipeline.train"] == before["lcew.pipeline.train"]
    assert after_table3["lcew.pipeline.simulate"] == before["lcew.pipeline.simulate"]
    with (src / "lcew/simulation/closed_loop.py").open("a") as f:
        f.write("\nSOME_NEW_CONSTANT = 1\n")
    assert code_hash("lcew.pipeline.simulate", src) != before["lcew.pipeline.simulate"]
    assert code_hash("lcew.pipeline.train", src) == before["lcew.pipeline.train"]
    # and DVC agrees: table3's deps hold the file, no training or closed-loop stage's do
    holding = {name for name, stage in STAGES.items() if "lcew/simulation/comparison.py" in code_deps(stage)}
    assert "table3" in holding and not holding & {"train", "simulate_none", "simulate_lcew", "evaluate"}
