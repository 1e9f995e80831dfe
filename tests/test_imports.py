"""The package's import graph has no cycle, and no layer imports a layer above it (every import
statement counts, function-level ones too).

The layers are flexjoint's subpackages, bottom to top (docs/architecture.md). A module may import
its own subpackage and the layers below; ``studies`` and ``export`` share a rank and do not import
each other. The root package is exempt as a target: it holds ``__version__`` and names imported
lazily on first access, so importing it runs no layer's code.
"""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _graph() -> dict[str, set[str]]:
    files = {str(p.relative_to(SRC))[:-3].replace("/", ".").removesuffix(".__init__"): p
             for p in SRC.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
                found |= {base} | {f"{base}.{a.name}" for a in node.names}
        graph[name] = {d for d in found if d in files and d != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


#: flexjoint's layers, bottom to top; names in one tuple share a rank.
LAYERS = ("util", "model", "control", "results", "engine", "scenario", ("studies", "export"), "cli")
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in ((names,) if isinstance(names, str) else names)}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _upward(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The imports that go up, or sideways into another package of the same rank."""
    out = []
    for source, targets in graph.items():
        here = _layer(source)
        if here is None:
            continue  # the root: its names are lazy
        for target in targets:
            there = _layer(target)
            if there is not None and there != here and RANK[there] >= RANK[here]:
                out.append((source, target))
    return sorted(out)


def test_every_module_is_in_a_layer():
    graph = _graph()
    outside = sorted(m for m in graph if m != "flexjoint" and _layer(m) not in RANK)
    assert outside == [], f"modules outside the layers {LAYERS}: {outside}; move them into one (docs/architecture.md)"


def test_no_layer_imports_a_layer_above_it():
    assert _upward(_graph()) == []


def test_the_checker_finds_an_upward_import():
    graph = {"flexjoint.model.arm": {"flexjoint.engine.run", "flexjoint.util.errors"},
             "flexjoint.studies.fair": {"flexjoint.export.lower", "flexjoint.studies.tune"},
             "flexjoint": {"flexjoint.cli.main"}}
    assert _upward(graph) == [("flexjoint.model.arm", "flexjoint.engine.run"),
                              ("flexjoint.studies.fair", "flexjoint.export.lower")]


def test_no_import_cycles():
    graph = _graph()
    assert len(graph) > 40  # found the package
    assert _cycles(graph) == []


def test_the_checker_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
