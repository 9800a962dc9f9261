"""The package's import graph has no cycle and keeps its layers, counting every import
statement wherever it stands (inside functions too), except those under `if TYPE_CHECKING:`,
which never run. Read from the source with `ast`: nothing is imported."""
from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]

# (importer prefix, imported prefixes it must not reach): lower layers never import upper
LAYERS = [
    ("clao.core", ("clao.stages", "clao.graph", "clao.evidence", "clao.rendering", "clao.api",
                   "clao.cli", "clao.scene", "clao.reference")),
    ("clao.io", ("clao.stages", "clao.graph", "clao.evidence", "clao.rendering", "clao.api",
                 "clao.cli")),
    ("clao.reference", ("clao.stages", "clao.graph", "clao.evidence", "clao.rendering",
                        "clao.api", "clao.cli")),
    ("clao.stages", ("clao.graph", "clao.evidence", "clao.rendering", "clao.api", "clao.cli")),
    ("clao.graph", ("clao.evidence", "clao.rendering", "clao.api", "clao.cli")),
    ("clao.rendering", ("clao.evidence", "clao.api", "clao.cli")),
    ("clao.evidence", ("clao.api", "clao.cli")),
]


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for p in (ROOT / "clao").rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return mods


def _type_checking_nodes(tree) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return skip


def import_graph() -> nx.DiGraph:
    mods = _modules()
    graph = nx.DiGraph()
    for name, (path, is_pkg) in mods.items():
        graph.add_node(name)
        tree = ast.parse(path.read_text(), str(path))
        skip = _type_checking_nodes(tree)
        here = name if is_pkg else name.rpartition(".")[0]
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[:len(here.split(".")) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source
                           for a in node.names]
            for target in targets:
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph.add_edge(name, target, line=node.lineno)
    return graph


def test_no_import_cycle():
    graph = import_graph()
    cycles = sorted(nx.simple_cycles(graph), key=len)
    assert not cycles, "import cycles:\n" + "\n".join(
        " -> ".join(c + [c[0]]) for c in cycles[:20])


def test_layers_import_only_downwards():
    graph = import_graph()
    bad = []
    for importer, imported, data in graph.edges(data=True):
        for layer, forbidden in LAYERS:
            if importer == layer or importer.startswith(layer + "."):
                if any(imported == f or imported.startswith(f + ".") for f in forbidden):
                    bad.append(f"{importer}:{data['line']} imports {imported}")
    assert not bad, "\n".join(bad)


def test_nothing_in_clao_imports_the_package_facade():
    """`clao/__init__` loads the API lazily; a module inside clao that imports `clao` itself
    (for `__version__`, say) closes a cycle through it."""
    graph = import_graph()
    users = sorted(m for m in graph.predecessors("clao"))
    assert not users, f"import clao._version or the module itself, not clao: {users}"
