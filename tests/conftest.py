"""The fixtures the test modules share, and the rule that marks the tests flying a real autopilot.
Tests use real JSBSim, real files and real subprocesses; plain shared constants and functions are in
tests/helpers.py.

Markers (registered in pyproject.toml, ``--strict-markers``):

- ``sitl``: the test flies a real ArduPlane or PX4 SITL binary. It is given to every test that uses
  the ``arduplane_binary`` or ``px4_binary`` fixture, directly or through another fixture, and to no
  other (a hand-written ``sitl`` mark on a test that uses neither is a collection error), so the
  mark and the binary cannot disagree. ``pytest -m "not sitl"`` runs everything else, without the
  binaries; without ``-m`` a SITL test whose binary is not set skips, naming the variable (fails
  under JSBNAV_REQUIRE_SITL=1).
- ``slow``: the test takes more than about 20 s (measured with ``pytest --durations=0``; a test
  that shares a module's slow flight carries it too, since selecting it flies that flight).
"""

from __future__ import annotations

import contextlib
import socket
import textwrap
from pathlib import Path

import pytest

from jsbnav.runner import RunResult, run_scenario
from jsbnav.scenario import load_scenario

from .helpers import AIR_SCRIPT, reserved_port, sitl_binary

SITL_FIXTURES = frozenset({"arduplane_binary", "px4_binary"})


@pytest.hookimpl(tryfirst=True)  # before -m deselects: the marks must be there when it looks
def pytest_collection_modifyitems(config, items):
    """Mark ``sitl`` every test that uses a SITL binary fixture; refuse a ``sitl`` mark on any other."""
    misplaced = []
    for item in items:
        if SITL_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.sitl)
        elif item.get_closest_marker("sitl") is not None:
            misplaced.append(item.nodeid)
    if misplaced:
        raise pytest.UsageError(f"marked sitl but uses neither {' nor '.join(sorted(SITL_FIXTURES))} "
                                f"(the mark comes with those fixtures, tests/conftest.py): {', '.join(misplaced)}")


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario file into tmp_path from dedented TOML text; returns its path."""

    def write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return write


@pytest.fixture
def reserve_port():
    """``reserve_port(kind=socket.SOCK_DGRAM) -> int``: a loopback port held for the test
    (helpers.reserved_port): nobody answers on it, and no other process takes it, until a server of
    the test's binds it."""
    with contextlib.ExitStack() as held:
        yield lambda kind=socket.SOCK_DGRAM: held.enter_context(reserved_port(kind))


@pytest.fixture(scope="session")
def fly_scenario(tmp_path_factory):
    """``fly_scenario(text) -> RunResult``: the scenario whose TOML is ``text`` run (no plot), once a session:
    the same text asked again, from any module, is the same run. The scenario file is
    ``run_dir.parent / "scenario.toml"``. Tests read what a run wrote and never change it."""
    flown: dict[str, RunResult] = {}

    def fly(text: str) -> RunResult:
        if text not in flown:
            folder = tmp_path_factory.mktemp("flown")
            (folder / "scenario.toml").write_text(text, encoding="utf-8")
            flown[text] = run_scenario(load_scenario(folder / "scenario.toml"), folder / "run", plot=False)
        return flown[text]

    return fly


@pytest.fixture(scope="module")
def runs(request, fly_scenario) -> dict[str, RunResult]:
    """The runs of the module's ``RUNS`` (name -> scenario TOML text), by name, each flown by
    :func:`fly_scenario` (once a session, shared with every module that flies the same text)."""
    scenarios = getattr(request.module, "RUNS", None)
    if not isinstance(scenarios, dict):
        pytest.fail(f"{request.module.__name__}: the runs fixture needs a module-level RUNS = {{name: scenario TOML text}}", pytrace=False)
    return {name: fly_scenario(text) for name, text in scenarios.items()}


@pytest.fixture
def air_script(tmp_path) -> Path:
    """helpers.AIR_SCRIPT written into tmp_path: c172x_gnss in the air, for the JSON backend's stand-in."""
    path = tmp_path / "air.xml"
    path.write_text(AIR_SCRIPT)
    return path


@pytest.fixture(scope="session")
def px4_binary() -> Path:
    """PX4 SITL's bin/px4 (a px4_sitl_default build; its ROMFS is etc/ beside bin/), from $JSBNAV_PX4."""
    return sitl_binary("JSBNAV_PX4", "PX4 SITL binary")


@pytest.fixture(scope="session")
def arduplane_binary() -> Path:
    """ArduPlane SITL from $JSBNAV_ARDUPLANE (CI: ../shared/sitl/arduplane)."""
    return sitl_binary("JSBNAV_ARDUPLANE", "ArduPlane SITL binary")
