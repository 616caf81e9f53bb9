"""The package's layers: who may import whom, no import cycle, no private name across modules.

Apps (CLI, live, ROS, replay) → study (reproduce, sweeps, reports) → config (TOML →
validated dataclasses) and io (logs, videos) → loop (device, operator, plants, faults,
channel, station, simulators) → law (barriers, CBF, projections, generators, registry)
→ validation. Every import is read from the source, lazy ones inside functions too.
"""

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "safeteleop"
#: What each layer may import (besides itself).
ALLOWED = {
    "validation": set(),
    "law": {"validation"},
    "loop": {"validation", "law"},
    "config": {"validation", "law", "loop"},
    "io": {"validation", "law", "loop"},
    "study": {"validation", "law", "loop", "config", "io"},
    "apps": {"validation", "law", "loop", "config", "io", "study"},
}


def module_name(path):
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "package"


@functools.cache
def imports(path):
    """``(imported module, imported names)`` of every import of the package in a file."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [
                (alias.name, ()) for alias in node.names if alias.name.startswith("safeteleop")
            ]
        elif (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith("safeteleop")
        ):
            found.append((node.module, tuple(alias.name for alias in node.names)))
    return found


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def resolved(module, names):
    """The modules an import statement makes this file depend on."""
    targets = {f"{module}.{name}" for name in names if f"{module}.{name}" in MODULES}
    return targets or {module}


@functools.cache
def graph():
    return {
        name: {
            target
            for module, names in imports(path)
            for target in resolved(module, names)
            if target != name
        }
        for name, path in MODULES.items()
    }


@pytest.mark.parametrize("name", sorted(MODULES))
def test_a_module_imports_only_its_own_layer_and_those_below(name):
    own = layer(name)
    if own in ("package", "__main__"):
        return  # the top-level API and `python -m safeteleop` may import anything
    for target in graph()[name]:
        other = layer(target)
        assert other == own or other in ALLOWED[own], f"{name} ({own}) imports {target} ({other})"


def test_there_is_no_import_cycle():
    edges = graph()
    state = {}

    def visit(node, trail):
        state[node] = "open"
        for target in sorted(edges.get(node, ())):
            if state.get(target) == "open":
                cycle = [*trail[trail.index(target) :], target]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target, [*trail, target])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_is_imported_from_another_module(name):
    for module, names in imports(MODULES[name]):
        private = [n for n in names if n.startswith("_") and module != name]
        assert not private, f"{name} imports private {private} from {module}"


#: The most lines a module may have, and the most modules a folder may hold: past them a
#: module does several jobs and a folder several things, and a reader cannot see them whole.
MAX_LINES = 600
MAX_MODULES = 10


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_is_longer_than_a_reader_can_hold(name):
    lines = MODULES[name].read_text().count("\n")
    assert lines <= MAX_LINES, f"{name} has {lines} lines (at most {MAX_LINES})"


def test_no_folder_holds_more_modules_than_a_reader_can_name():
    folders = {path.parent for path in MODULES.values()}
    for folder in sorted(folders):
        modules = sorted(path.name for path in folder.glob("*.py"))
        assert len(modules) <= MAX_MODULES, f"{folder} holds {len(modules)} modules: {modules}"
