"""The package's import structure (issue 21): no import circle, and the lower layers (io, calib,
frontend, sim) import nothing of the layers above them (commands, pipeline, evaluate).

Every import counts, lazy ones inside functions included (a lazy import still ties the modules);
imports under `if TYPE_CHECKING:` do not (they never run).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
LOWER = ("io", "calib", "frontend", "sim")
UPPER = ("commands", "pipeline", "evaluate")

# Imports that break the rule today, as (importer, imported) module prefixes, and what removes each.
# Delete a line when its branch lands: test_every_allowed_exception_still_exists then says so.
ALLOWED: dict[tuple[str, str], str] = {}  # none left since issue 21's branches landed


def _allowed(violation: tuple[str, str], rule: tuple[str, str]) -> bool:
    """rule = (importer, imported): a module or a package (all below it); an imported ending in '.' is a prefix."""
    (m, d), (pm, pd) = violation, rule
    return (m == pm or m.startswith(pm + ".")) and (d == pd or (pd.endswith(".") and d.startswith(pd)))


def module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path, known: set[str], src: Path = SRC) -> set[str]:
    """The radcal modules `path` imports (for `from pkg import name`, pkg.name when that is a module)."""
    module, is_package = module_name(path, src), path.name == "__init__.py"
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node)
            for a in node.names:
                out.add(f"{base}.{a.name}" if f"{base}.{a.name}" in known else base)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return {m for m in out if m.split(".")[0] == "radcal"}


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    files = sorted((src / "radcal").rglob("*.py"))
    known = {module_name(f, src) for f in files}
    graph = {}
    for f in files:
        # `import radcal.a.b` runs radcal.a too, but a package's __init__ importing its own
        # modules is no circle with them; keep the edge to the module named.
        name = module_name(f, src)
        graph[name] = {m for m in imports_of(f, known, src) if m in known and m != name}
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return sorted(out)


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def layer_violations(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) where a module under LOWER imports one under UPPER, or sim (other than sim itself)."""
    bad = []
    for m, deps in graph.items():
        if _layer(m) not in LOWER:  # commands and the demo may import sim
            continue
        for d in sorted(deps):
            if _layer(d) in UPPER or (_layer(d) == "sim" and _layer(m) != "sim"):
                bad.append((m, d))
    return sorted(bad)


def test_the_cycle_finder_finds_a_planted_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycles(graph) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_imports_resolve_to_modules_lazy_relative_and_type_checking_ones_too(tmp_path: Path) -> None:
    pkg = tmp_path / "radcal"
    (pkg / "io").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "types.py").write_text("")
    (pkg / "evaluate.py").write_text("")
    (pkg / "io" / "__init__.py").write_text("")
    (pkg / "io" / "a.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "from radcal import types\n"
        "from . import b\n"
        "if TYPE_CHECKING:\n    import radcal.commands\n"
        "def f():\n    from radcal.evaluate import thing\n"
    )
    (pkg / "io" / "b.py").write_text("import radcal.io.a\n")
    graph = import_graph(tmp_path)
    assert graph["radcal.io.a"] == {"radcal.types", "radcal.io.b", "radcal.evaluate"}
    assert find_cycles(graph) == [["radcal.io.a", "radcal.io.b"]]
    assert layer_violations(graph) == [("radcal.io.a", "radcal.evaluate")]


def test_no_import_circle():
    assert find_cycles(import_graph()) == []


def test_lower_layers_import_nothing_above_them():
    found = layer_violations(import_graph())
    unexpected = [v for v in found if not any(_allowed(v, rule) for rule in ALLOWED)]
    assert unexpected == [], unexpected


def test_io_imports_nothing_but_errors_config_geometry_types_and_io():
    graph = import_graph()
    allowed = {"radcal.errors", "radcal.config", "radcal.geometry", "radcal.types", "radcal"}
    bad = sorted((m, d) for m, deps in graph.items() if _layer(m) == "io" for d in deps if _layer(d) != "io" and d not in allowed)
    assert bad == [], bad


def test_every_allowed_exception_still_exists():
    """A stale line in ALLOWED would let the import come back unseen: delete it when its branch lands."""
    found = layer_violations(import_graph())
    stale = [rule for rule in ALLOWED if not any(_allowed(v, rule) for v in found)]
    assert stale == [], f"these imports are gone: delete their lines from ALLOWED: {stale}"
