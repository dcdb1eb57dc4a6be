"""The package's layers, read from the source (ast): imports go one way and form no cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import lerobot_flowcontrol

ROOT = Path(lerobot_flowcontrol.__file__).parent
PKG = "lerobot_flowcontrol"

#: Lowest first. A module may import its own subpackage and any lower layer; packages that share
#: a layer (robots / teleoperators) do not import each other.
LAYERS: list[tuple[str, ...]] = [
    ("core",),
    ("embodiment",),
    ("baselines",),
    ("policies",),
    ("teleop",),
    ("web",),
    ("sim",),
    ("data",),
    ("robots", "teleoperators", "remote_inference"),
    ("checkpoints",),
    ("experiments",),
    ("plugin",),
    ("cli",),
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = [PKG, *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every package module ``name`` imports, at module level or inside functions."""
    is_pkg = path.name == "__init__.py"
    base = name if is_pkg else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base
                for _ in range(node.level - 1):
                    anchor = anchor.rpartition(".")[0]
                mod = f"{anchor}.{node.module}" if node.module else anchor
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t.startswith(PKG):
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    found.add(t)
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None  # None: the package's own __init__


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_every_module_belongs_to_a_layer():
    unknown = sorted({_layer(m) for m in _graph()} - set(RANK) - {None, "assets"})
    assert not unknown, f"modules outside the declared layers: {unknown}; add them to LAYERS"


def test_imports_only_go_down_the_layers():
    bad = []
    for mod, deps in _graph().items():
        src = _layer(mod)
        if src is None:
            assert not deps, f"{PKG}/__init__.py must import nothing, imports {deps}"
            continue
        for dep in deps:
            dst = _layer(dep)
            if dst is None or dst == src:
                continue
            if RANK[dst] >= RANK[src]:
                bad.append(f"{mod} -> {dep} ({src} is layer {RANK[src]}, {dst} is layer {RANK[dst]})")
    assert not bad, "imports that go up or sideways:\n" + "\n".join(bad)


def test_no_import_cycles():
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
            # A package importing its own submodules (its __init__ re-exports) is not a cycle.
            real = [m for m in comp if not any(o != m and o.startswith(m + ".") for o in comp)]
            if len(real) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_a_violation():
    """The direction check is not vacuous: the real graph has core at the bottom, cli at the top."""
    graph = _graph()
    assert any(_layer(d) == "core" for d in graph[f"{PKG}.policies.steerable"])
    assert any(_layer(d) == "experiments" for d in graph[f"{PKG}.cli"])
    assert RANK["core"] < RANK["policies"] < RANK["teleop"] < RANK["experiments"]
