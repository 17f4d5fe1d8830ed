"""Every DVC stage depends on the code it runs: the lcew modules its entry point imports, at
module level or inside functions, transitively, are each named in the stage's ``deps`` (the
file, or a folder holding it). A stage that missed one would not rerun when that module changes
(``dvc repro`` would keep stale results). Modules that cannot change a stage's outputs are
exempt, each with its reason below."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"

#: modules that shape how a stage reports, logs or recovers, never what it computes
EXEMPT = {
    "src/lcew/errors.py": "error types and their one-line messages",
    "src/lcew/progress.py": "status lines",
    "src/lcew/tracking.py": "MLflow logging, content hashes for tags and cell identities",
    "src/lcew/mlflow_store.py": "where MLflow artifacts are stored",
    "src/lcew/stages.py": "the Hydra entry wrapper, error rule and cell identity (whether to rerun)",
}


def _module_file(name: str) -> Path | None:
    path = SRC.joinpath(*name.split("."))
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.exists():
            return candidate
    return None


def _lcew_imports(file: Path, module: str) -> set[str]:
    """Names of the lcew modules ``file`` imports anywhere (function bodies included)."""
    package = module if file.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "lcew"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            if base.split(".")[0] != "lcew":
                continue
            found.add(base)
            # `from lcew import stages`: the name may itself be a module
            found |= {f"{base}.{a.name}" for a in node.names if _module_file(f"{base}.{a.name}")}
    return found


def import_closure(entry: str) -> set[str]:
    """Repository paths of every lcew module that running ``python -m entry`` may import."""
    seen: set[str] = set()
    todo = [entry]
    while todo:
        module = todo.pop()
        file = _module_file(module)
        if module in seen or file is None:
            continue
        seen.add(module)
        parts = module.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # parent packages run first
        todo += sorted(_lcew_imports(file, module))
    return {str(_module_file(m).relative_to(REPO)) for m in seen}


def _docstring_only(path: str) -> bool:
    """A package ``__init__`` with nothing but a docstring and ``__version__`` computes nothing."""
    body = ast.parse((REPO / path).read_text()).body
    return all(
        (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
        or (
            isinstance(n, ast.Assign)
            and [t.id for t in n.targets if isinstance(t, ast.Name)] == ["__version__"]
        )
        for n in body
    )


def missing_deps(stage: dict) -> list[str]:
    match = re.search(r"python -m (lcew\.\w+)", stage["cmd"])
    deps = [d for d in stage.get("deps", []) if isinstance(d, str)]

    def covered(path: str) -> bool:
        return any(path == d or path.startswith(d.rstrip("/") + "/") for d in deps)

    return sorted(
        p
        for p in import_closure(match.group(1))
        if not covered(p) and p not in EXEMPT and not (p.endswith("__init__.py") and _docstring_only(p))
    )


STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


@pytest.mark.parametrize("name", sorted(STAGES))
def test_each_stage_depends_on_the_modules_its_entry_point_imports(name):
    stage = STAGES[name]
    assert re.search(r"python -m lcew\.\w+", stage["cmd"]), f"{name}: not an lcew entry point"
    missing = missing_deps(stage)
    assert not missing, f"dvc.yaml stage {name} imports but does not list in deps: {missing}"


def test_the_closure_follows_imports_inside_functions_and_across_packages():
    # lcew.mi imports the precompute, which imports the compiled kernel; the warner loads the
    # predictor only inside warner_from_config
    assert "src/lcew/kernels/compiled.py" in import_closure("lcew.mi")
    assert "src/lcew/models/training.py" in import_closure("lcew.warn")
    # a stage without its kernel code is caught
    mi = dict(STAGES["mi"], deps=[d for d in STAGES["mi"]["deps"] if d != "src/lcew/kernels"])
    assert "src/lcew/kernels/compiled.py" in missing_deps(mi)
    # the exemptions are real modules (a renamed one must not silently widen the rule)
    assert all((REPO / p).exists() for p in EXEMPT)
