"""The package's shape: one public surface, and imports that flow one way.

The layout is the README's "Layout": subpackages along the data flow (sns, sim, mavlink, records,
autopilots, monitors, campaigns) and a few modules at the top. These tests keep it that way:
no module imports another that (directly or not) imports it back, nor does any subpackage, and
``import jsbnav`` offers the public names without loading JSBSim, numpy or pymavlink.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import jsbnav

PACKAGE = Path(jsbnav.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Every jsbnav module -> the jsbnav modules it imports anywhere (top level, functions, TYPE_CHECKING)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        package = name if is_package else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                candidates = [f"{source}.{a.name}" for a in node.names] + [source]
            elif isinstance(node, ast.Import):
                candidates = [a.name for a in node.names]
            else:
                continue
            for candidate in candidates:
                if candidate in modules and candidate != name:
                    targets.add(candidate)
                    break
        graph[name] = targets
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _room(module: str) -> str:
    """A subpackage is one room; a module at the top is a room of its own."""
    parts = module.split(".")
    return ".".join(parts[:2])


def test_no_module_imports_itself_back():
    graph = {m: t - {"jsbnav"} for m, t in _imports().items() if m != "jsbnav"}  # jsbnav/__init__ only re-exports, lazily
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_no_subpackage_imports_itself_back():
    rooms: dict[str, set[str]] = {}
    for module, targets in _imports().items():
        if module == "jsbnav":
            continue
        room = _room(module)
        rooms.setdefault(room, set()).update(_room(t) for t in targets if _room(t) not in (room, "jsbnav"))
    assert _cycle(rooms) is None, " -> ".join(_cycle(rooms))


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_every_public_name_resolves_to_what_its_module_defines():
    import importlib

    for name in jsbnav.__all__:
        value = getattr(jsbnav, name)
        if name != "__version__":
            assert value is getattr(importlib.import_module(jsbnav._EXPORTS[name]), name)
    namespace: dict = {}
    exec("from jsbnav import *", namespace)
    assert set(jsbnav.__all__) <= set(namespace)


def test_an_unknown_name_is_an_attribute_error():
    try:
        jsbnav.no_such_thing  # noqa: B018
    except AttributeError as exc:
        assert "no_such_thing" in str(exc)
    else:
        raise AssertionError("jsbnav.no_such_thing resolved")


def test_import_jsbnav_loads_nothing_heavy():
    code = ("import sys, jsbnav; heavy = [m for m in ('jsbsim', 'numpy', 'pymavlink', 'matplotlib') if m in sys.modules];"
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_the_public_surface_runs_the_model():
    params = jsbnav.SNSErrorParams(sample_period_s=0.1, tau_s=20.0, variance_states=(0.01,))
    trace = jsbnav.simulate(params, n_steps=50, n_realizations=3, seed=1)
    assert trace.error.shape == (50, 3)
    model = jsbnav.SNSErrorModel(params, 1)
    assert isinstance(model.step(), jsbnav.ErrorSample)


def test_the_readme_examples_import_only_the_public_surface():
    import re

    readme = (PACKAGE.parent / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks
    for block in blocks:
        for node in ast.walk(ast.parse(block)):
            if isinstance(node, ast.Import):
                assert [a.name for a in node.names] == ["jsbnav"], ast.unparse(node)
            elif isinstance(node, ast.ImportFrom):
                assert node.module == "jsbnav", ast.unparse(node)
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "jsbnav":
                assert node.attr in jsbnav.__all__, f"jsbnav.{node.attr} is not in jsbnav.__all__"


def test_the_benchmarks_import_what_exists():
    """The benchmarks run by hand, not in the suite: their imports are checked here."""
    import importlib

    for path in sorted((PACKAGE.parent / "benchmarks").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "jsbnav":
                module = importlib.import_module(node.module)
                for alias in node.names:
                    assert hasattr(module, alias.name), f"{path.name}: {node.module} has no {alias.name}"
