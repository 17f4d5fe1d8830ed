"""The package's structure as its imports draw it: no import cycle, the domain packages in one
order (data, kernels, models, risk, simulation: none imports one after it) and free of the
pipeline (neither its stage helpers nor MLflow: they return data, the stages write and log it),
and every lcew import at module level, where a reader sees it — except where a comment says why
not."""

from __future__ import annotations

import ast

from lcew.pipeline.code_identity import SRC, lcew_imports

#: the domain packages, lowest first: each may import those before it, never one after it
LAYERS = ("data", "kernels", "models", "risk", "simulation")


def _modules() -> dict[str, object]:
    out = {}
    for f in (SRC / "lcew").rglob("*.py"):
        name = ".".join(f.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")
        out[name] = f
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: {i for i in lcew_imports(f, m) if i in modules and i != m} for m, f in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if not state.get(nxt) and (found := visit(nxt, path + [nxt])):
                return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if not state.get(start) and (found := visit(start, [start])):
            return found
    return None


def test_no_module_imports_itself_through_others():
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_a_cycle_is_found_when_there_is_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


def test_the_domain_packages_import_only_those_below_them():
    layer = lambda m: m.split(".")[1] if m.count(".") else None  # noqa: E731
    upward = sorted(
        f"{m} -> {d}"
        for m, deps in _graph().items()
        for d in deps
        if layer(m) in LAYERS and layer(d) in LAYERS and LAYERS.index(layer(d)) > LAYERS.index(layer(m))
    )
    assert not upward, upward


def _all_imports(file) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names.add(node.module or "")
    return names


def test_the_domain_packages_import_neither_the_pipeline_nor_mlflow():
    found = sorted(
        f"{m} imports {name}"
        for m, file in _modules().items()
        if m.split(".")[1:2] and m.split(".")[1] in (*LAYERS, "reporting")
        for name in _all_imports(file)
        if name.split(".")[0] == "mlflow" or name.startswith("lcew.pipeline")
    )
    assert not found, found


def test_lcew_imports_are_at_module_level_unless_a_comment_says_why():
    hidden = []
    for file in _modules().values():
        lines = file.read_text().splitlines()
        for node in ast.walk(ast.parse(file.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for inner in ast.walk(node):
                is_lcew = (isinstance(inner, ast.ImportFrom) and (inner.module or "").startswith("lcew")) or (
                    isinstance(inner, ast.Import) and any(a.name.startswith("lcew") for a in inner.names)
                )
                if is_lcew and "# noqa: PLC0415 (" not in lines[inner.lineno - 1]:
                    hidden.append(f"{file.relative_to(SRC)}:{inner.lineno} in {node.name}()")
    assert not hidden, f"function-level lcew imports without a reason: {hidden}"
