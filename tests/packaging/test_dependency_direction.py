"""The parts depend on each other in one direction: protocols at the bottom, drivers on it, sim on drivers, datasets
apart (on protocols only), collector on top; and no two modules import each other.

Every import counts, at module level or inside a function, and so does a module named in a string (the registry's
``"module:factory"`` targets, ``importlib.import_module("...")``): a dependency hidden in a string is one still.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("protocols", "drivers", "sim", "datasets", "collector")
ALLOWED: dict[str, set[str]] = {
    "protocols": {"protocols"},
    "drivers": {"protocols", "drivers"},
    "sim": {"protocols", "drivers", "sim"},
    "datasets": {"protocols", "datasets"},
    "collector": set(PARTS),
}
_NAMED_MODULE = re.compile(rf"forcepool\.(?:{'|'.join(PARTS)})(?:\.\w+)*(?::\w+)?")


def _module_name(path: Path) -> str:
    return "forcepool." + ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def _imports(path: Path) -> set[str]:
    """The forcepool modules a source file imports or names as a whole string."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _NAMED_MODULE.fullmatch(node.value):
            found.add(node.value.partition(":")[0])
    return {name for name in found if name.split(".")[:1] == ["forcepool"] and len(name.split(".")) > 1}


def _graph() -> dict[str, set[str]]:
    return {_module_name(path): _imports(path) for part in PARTS for path in (ROOT / part).rglob("*.py")}


@pytest.mark.parametrize("part", PARTS)
def test_each_part_imports_only_the_parts_below_it(part: str) -> None:
    wrong = sorted(f"{module} -> {target}" for module, targets in _graph().items() if module.split(".")[1] == part
                   for target in targets if target.split(".")[1] not in ALLOWED[part])
    assert wrong == [], f"{part} may import only {sorted(ALLOWED[part])}"


def test_no_modules_import_each_other() -> None:
    graph = _graph()
    modules = set(graph)

    def reaches(start: str) -> set[str]:
        seen: set[str] = set()
        todo = [t for t in graph[start] if t in modules]
        while todo:
            module = todo.pop()
            if module not in seen:
                seen.add(module)
                todo.extend(t for t in graph[module] if t in modules)
        return seen

    cycles = sorted(module for module in graph if module in reaches(module))
    assert cycles == [], "modules on an import cycle"


def test_the_check_sees_imports_in_functions_and_in_strings(tmp_path: Path) -> None:
    source = tmp_path / "probe.py"
    source.write_text('def f():\n    from forcepool.sim.rig import open_sim_rig\n'
                      'TARGET = "forcepool.collector.cli:main"\nDOC = "see forcepool.datasets.pool for more"\n')
    assert _imports(source) == {"forcepool.sim.rig", "forcepool.collector.cli"}


def test_no_function_is_longer_than_80_lines() -> None:
    """A function that does not fit on a screen does more than one thing: split it."""
    long = []
    for part in PARTS:
        for path in (ROOT / part).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = (node.end_lineno or node.lineno) - node.lineno + 1
                    if lines > 80:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert long == []
