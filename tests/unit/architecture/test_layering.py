"""The package map of docs/architecture.md, enforced: no import cycle, no import upwards.

Every ``import`` and ``from ... import`` of every module of ``ffframework/`` counts, also
those inside functions (a lazy import is still a dependency). A package may import
packages of lower layers only; packages of one layer do not import each other.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "ffframework"

#: Lowest first. ``""`` is the package root (``ffframework/__init__.py``: the version).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("", "interfaces", "io"),
    ("geometry", "open3d_bridge", "plugins"),
    ("datasets", "frontends", "encoders", "renderers"),
    ("assembly", "scene", "trackers"),
    ("slam",),
    ("mapfile",),
    ("viz",),
    ("labels",),
    ("eval", "ui"),
    ("config",),
    ("bench",),
    ("cli",),
)
LEVEL = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def module_files(package: Path = PACKAGE) -> dict[str, Path]:
    """``{"ffframework.slam.system": path}`` for every module of the package."""
    mods = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """``{module: modules of ffframework it imports}``, resolving relative imports."""
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                # `from pkg import sub` imports the submodule; `from mod import name` the module
                targets = [
                    f"{module}.{a.name}" if f"{module}.{a.name}" in mods else module
                    for a in node.names
                ]
            else:
                continue
            for target in targets:
                while target and target not in mods:  # `import a.b.c` of a name inside c
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def top(module: str) -> str:
    """The first-level package (or module) of ``ffframework.<top>...``; ``""`` for the root."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Each import of a package of the same or a higher layer, as ``"a -> b"``."""
    bad = []
    for src, targets in sorted(graph.items()):
        for dst in sorted(targets):
            a, b = top(src), top(dst)
            if a != b and LEVEL[b] >= LEVEL[a]:
                bad.append(f"{src} -> {dst} ({a!r} is layer {LEVEL[a]}, {b!r} layer {LEVEL[b]})")
    return bad


def test_every_package_has_a_layer() -> None:
    tops = {top(m) for m in module_files()}
    assert tops - set(LEVEL) == set(), "add the new package to LAYERS (and docs/architecture.md)"
    assert set(LEVEL) - tops == set(), "LAYERS names a package that does not exist"


def test_no_import_cycle() -> None:
    assert cycles(import_graph(module_files())) == []


def test_no_import_points_up_or_sideways() -> None:
    assert violations(import_graph(module_files())) == []


def test_architecture_doc_lists_every_package() -> None:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^\| `(?:ffframework/)?([a-z0-9_]+)(?:/|\.py)?` \|", text, re.M))
    expected = set(LEVEL) - {""}
    assert expected <= listed, f"docs/architecture.md package map lacks {expected - listed}"


@pytest.fixture
def toy_package(tmp_path: Path) -> Path:
    pkg = tmp_path / "ffframework"
    (pkg / "slam").mkdir(parents=True)
    (pkg / "cli").mkdir()
    for p in (pkg, pkg / "slam", pkg / "cli"):
        (p / "__init__.py").write_text("")
    (pkg / "interfaces.py").write_text("")
    (pkg / "slam" / "system.py").write_text(
        "def f():\n    from ffframework.cli.run import main\n"  # a lazy import upwards
    )
    (pkg / "cli" / "run.py").write_text("from ..slam import system\n\ndef main():\n    pass\n")
    return pkg


def test_checker_finds_lazy_upward_imports_and_cycles(toy_package: Path) -> None:
    graph = import_graph(module_files(toy_package))
    assert graph["ffframework.cli.run"] == {"ffframework.slam.system"}
    assert cycles(graph) == [["ffframework.cli.run", "ffframework.slam.system"]]
    assert violations(graph) == [
        "ffframework.slam.system -> ffframework.cli.run ('slam' is layer 4, 'cli' layer 11)"
    ]
