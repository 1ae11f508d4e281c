"""Shared test helpers. Tests use real JSBSim, real files and real subprocesses."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
CRUISE_SCRIPT = SCENARIOS / "scripts" / "c172x_cruise_box.xml"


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
