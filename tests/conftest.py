"""Shared test helpers. Tests use real JSBSim, real files and real subprocesses."""

from __future__ import annotations

import os
import socket
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
CRUISE_SCRIPT = SCENARIOS / "scripts" / "c172x_cruise_box.xml"


def free_port(kind=socket.SOCK_DGRAM) -> int:
    """A loopback port free a moment ago (bind-then-close: another process could take it first,
    which on a test machine does not happen in practice)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario file into tmp_path from dedented TOML text; returns its path."""

    def write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return write


MINIMAL = f"""
[flight]
script = "{CRUISE_SCRIPT}"
duration_s = 20.0

[sns.ground_speed]
tau_s = 20.0

[sns.ground_speed.variance]
std_mps = [0.1]
"""


def sitl_binary(env_var: str, what: str) -> Path:
    """The autopilot binary a test flies, from ``env_var``. Unset: the test skips, naming the variable,
    unless JSBNAV_REQUIRE_SITL=1 (CI), where it fails; set to something that is not an executable
    file: it fails (a misconfigured run must not pass as a skip)."""
    value = os.environ.get(env_var)
    if not value:
        reason = f"${env_var} is not set: no {what} to test against (CI sets it from ../shared/sitl)"
        if os.environ.get("JSBNAV_REQUIRE_SITL") == "1":
            pytest.fail(f"{reason}, and JSBNAV_REQUIRE_SITL=1 requires it")
        pytest.skip(reason)
    path = Path(value)
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.fail(f"${env_var} = {value}: not an executable {what}")
    return path


@pytest.fixture(scope="session")
def px4_binary() -> Path:
    """PX4 SITL's bin/px4 (a px4_sitl_default build; its ROMFS is etc/ beside bin/), from $JSBNAV_PX4."""
    return sitl_binary("JSBNAV_PX4", "PX4 SITL binary")


@pytest.fixture(scope="session")
def arduplane_binary() -> Path:
    """ArduPlane SITL from $JSBNAV_ARDUPLANE (CI: ../shared/sitl/arduplane)."""
    return sitl_binary("JSBNAV_ARDUPLANE", "ArduPlane SITL binary")


def processes_working_in(folder: Path) -> dict[int, Path]:
    """pid -> working directory of every process working in ``folder`` or below it (a SITL binary
    jsbnav started runs in its run folder); read from /proc."""
    found = {}
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (cwd := Path(os.readlink(entry / "cwd"))).is_relative_to(folder):
                found[int(entry.name)] = cwd
        except OSError:
            continue
    return found
