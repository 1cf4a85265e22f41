"""The package's import contract: modules depend on each other in one
direction (docs/architecture.md), and no import, however deep in a function,
points up a layer or closes a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "moldosc"

#: Layer of each module (a prefix names a package); a module may import its own layer and below.
LAYERS: list[tuple[int, tuple[str, ...]]] = [
    (0, ("moldosc._core", "moldosc.errors", "moldosc.units", "moldosc.io", "moldosc.tables",
         "moldosc.limits", "moldosc.stopping", "moldosc.fields", "moldosc.progress", "moldosc.arguments")),
    (10, ("moldosc.config", "moldosc.recordings", "moldosc.waveforms", "moldosc.friction_model")),
    (20, ("moldosc.engine", "moldosc.beam")),
    (30, ("moldosc.analysis", "moldosc.friction.metrics")),
    (35, ("moldosc.plotting",)),
    (40, ("moldosc.analysis.condition", "moldosc.analysis.tracking_loop")),
    (45, ("moldosc.friction",)),
    (50, ("moldosc.design",)),
    (60, ("moldosc.prepare",)),
    (70, ("moldosc.simulate", "moldosc.checks")),
    (80, ("moldosc.scheduling", "moldosc.case", "moldosc.waveform_case", "moldosc.friction_case", "moldosc.fmu",
          "moldosc.serve")),
    (85, ("moldosc.sweeps",)),
    (90, ("moldosc.reports",)),
    (95, ("moldosc.benchmarks",)),
    (100, ("moldosc.cli", "moldosc")),
]


def layer_of(module: str) -> int:
    best, depth = None, -1
    for layer, names in LAYERS:
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                best, depth = layer, name.count(".")
    if best is None:
        raise AssertionError(f"{module} has no layer in tests/test_layers.py: give it one")
    return best


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every moldosc module ``path`` imports, at any depth of the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "moldosc")
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if base.split(".")[0] != "moldosc":
                continue
            for alias in node.names:
                # `from moldosc import analysis` imports the subpackage, `from moldosc.x import y` the module x.
                candidate = f"{base}.{alias.name}"
                found.add(candidate if (PACKAGE.parent / Path(*candidate.split("."))).exists()
                          or (PACKAGE.parent / Path(*candidate.split("."))).with_suffix(".py").exists()
                          or candidate == "moldosc._core" else base)
    found.discard(me)
    return found


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {name: imports_of(path) for name, path in MODULES.items()}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_points_up_a_layer(module):
    mine = layer_of(module)
    upward = sorted(m for m in GRAPH[module] if layer_of(m) > mine)
    assert not upward, f"{module} (layer {mine}) imports {', '.join(f'{m} ({layer_of(m)})' for m in upward)}"


def test_no_import_cycle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH.get(m, ())):
            if n not in GRAPH:
                continue
            if state.get(n) == 1:
                cycle = stack[stack.index(n):] + [n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


