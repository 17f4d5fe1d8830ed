"""Which code a stage's results depend on: the lcew modules its command imports, at module
level or inside functions, transitively — read from the source (``ast``), nothing imported.

One answer for the three questions that need it: a grid cell's identity (a cell is kept while
the code it ran is unchanged, :func:`lcew.pipeline.stages.cell_identity`), the ``deps`` of each stage in
``dvc.yaml`` (a test holds them equal to :func:`stage_sources`), and which stages an edit
reruns: editing Table 3's code reruns ``table3``, not the training or closed-loop cells."""

from __future__ import annotations

import ast
import hashlib
import re
from pathlib import Path

#: src/ of the installed (editable) package
SRC = Path(__file__).resolve().parents[2]

#: modules that shape how a stage reports, logs or recovers, never what it computes: a change
#: to them reruns nothing
EXEMPT = {
    "lcew/errors.py": "error types and their one-line messages",
    "lcew/progress.py": "status lines",
    "lcew/pipeline/tracking.py": "MLflow logging, content hashes for tags",
    "lcew/mlflow_store.py": "where MLflow artifacts are stored",
    "lcew/pipeline/stages.py": "the Hydra entry wrapper, the error rule, cell identities (whether to rerun)",
    "lcew/pipeline/code_identity.py": "this answer itself",
}


def module_file(name: str, src: Path = SRC) -> Path | None:
    path = src.joinpath(*name.split("."))
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.exists():
            return candidate
    return None


def lcew_imports(file: Path, module: str, src: Path = SRC) -> set[str]:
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
            # `from lcew.pipeline import stages`: the name may itself be a module
            found |= {f"{base}.{a.name}" for a in node.names if module_file(f"{base}.{a.name}", src)}
    return found


def import_closure(entry: str, src: Path = SRC) -> set[str]:
    """Paths below ``src`` (``lcew/...``) of every lcew module that ``python -m entry`` may
    import, parent packages included."""
    seen: set[str] = set()
    todo = [entry]
    while todo:
        module = todo.pop()
        file = module_file(module, src)
        if module in seen or file is None:
            continue
        seen.add(module)
        parts = module.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # parent packages run first
        todo += sorted(lcew_imports(file, module, src))
    return {module_file(m, src).relative_to(src).as_posix() for m in seen}


def _computes_nothing(path: Path) -> bool:
    """A package ``__init__`` with nothing but a docstring and ``__version__``."""
    return all(
        (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
        or (isinstance(n, ast.Assign) and [getattr(t, "id", None) for t in n.targets] == ["__version__"])
        for n in ast.parse(path.read_text()).body
    )


def stage_sources(entry: str, src: Path = SRC) -> list[str]:
    """The sources that can change what ``python -m entry`` computes, sorted (``lcew/...``)."""
    return sorted(p for p in import_closure(entry, src) if p not in EXEMPT and not _computes_nothing(src / p))


def code_hash(entry: str, src: Path = SRC) -> str:
    """Content hash of :func:`stage_sources` (names and bytes): equal exactly while none of them
    changed."""
    h = hashlib.sha256()
    for rel in stage_sources(entry, src):
        h.update(rel.encode() + b"\0" + (src / rel).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def command_entry(cmd: str) -> str:
    """The module a stage command runs: ``lcew-<stage> ...`` (an installed script: its entry
    point's module) or ``python -m <module> ...``."""
    from importlib.metadata import entry_points

    words = cmd.split()
    if words[:2] == ["python", "-m"] and len(words) > 2:
        return words[2]
    scripts = {e.name: e.value.partition(":")[0] for e in entry_points(group="console_scripts")}
    if words and words[0] in scripts:
        return scripts[words[0]]
    raise ValueError(f"not an lcew stage command: {cmd!r}")


def sync_dvc_deps(dvc_yaml: Path) -> list[str]:
    """Rewrite the ``src/`` lines of every stage's ``deps`` in ``dvc_yaml`` to its command's
    :func:`stage_sources`, leaving every other line (comments, data deps) as it is; returns
    the stages that changed. Line-based: each stage's ``cmd:`` comes before its ``deps:`` (a
    ``deps: &anchor`` list is rewritten, a ``deps: *alias`` follows it)."""
    import yaml

    stages = yaml.safe_load(dvc_yaml.read_text())["stages"]
    lines = dvc_yaml.read_text().splitlines(keepends=True)
    out, changed, stage, in_deps = [], [], None, False
    for line in lines:
        stripped = line.strip()
        if line.startswith("  ") and not line.startswith("   ") and stripped.endswith(":"):
            stage, in_deps = stripped[:-1], False
        elif stage in stages and re.fullmatch(r"deps:( &\w+)?( +#.*)?", stripped):
            in_deps = True
            out.append(line)
            indent = line[: len(line) - len(line.lstrip())] + "  "
            wanted = [
                f"src/{p}" for p in stage_sources(command_entry(" ".join(stages[stage]["cmd"].split())))
            ]
            listed = [d for d in stages[stage].get("deps") or [] if str(d).startswith("src/")]
            if sorted(listed) != wanted:
                changed.append(stage)
            out += [f"{indent}- {p}\n" for p in wanted]
            continue
        elif in_deps and not stripped.startswith("- "):
            in_deps = False
        if in_deps and stripped.startswith("- src/"):
            continue
        out.append(line)
    dvc_yaml.write_text("".join(out))
    return changed


if __name__ == "__main__":  # `python -m lcew.pipeline.code_identity`: dvc.yaml's code deps brought in line
    import sys

    print(
        "stages whose code deps changed:",
        ", ".join(sync_dvc_deps(Path(sys.argv[1] if sys.argv[1:] else "dvc.yaml"))) or "none",
    )
