"""The command line: its commands, and one clear line with a non-zero exit for every bad input."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from jsbnav.cli import main
from jsbnav.records import read_samples

from .conftest import MINIMAL, REPO, SCENARIOS


def test_run_with_seed_and_out(tmp_path, write_scenario, capsys):
    path = write_scenario(MINIMAL)
    assert main(["run", str(path), "--seed", "5", "--out", str(tmp_path / "r"), "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "201 samples over 20.0 s" in out and str(tmp_path / "r") in out
    assert len(read_samples(tmp_path / "r" / "samples.csv")["time_s"]) == 201
    assert not (tmp_path / "r" / "ground_speed.png").exists()


def test_validate_and_list(capsys):
    assert main(["validate", *map(str, sorted(SCENARIOS.glob("*.toml")))]) == 0
    out = capsys.readouterr().out
    assert out.count("ok: ") == 3
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "cruise_mean_jump.toml" in out and "c172x" in out and "INVALID" not in out


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "/nonexistent/x.toml"], "x.toml: scenario file not found"),
        (["validate", "/nonexistent/x.toml"], "x.toml: scenario file not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_1(argv, fragment, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err


def test_a_bad_scenario_fails_validate_naming_the_key(write_scenario, capsys):
    path = write_scenario(MINIMAL.replace("tau_s = 20.0", "tau_s = 0"))
    assert main(["validate", str(path)]) == 1
    assert capsys.readouterr().err == f"jsbnav: {path}: sns.ground_speed.tau_s must be > 0, got 0.0\n"


def test_usage_errors_exit_2(capsys):
    assert main(["run", "--seed", "-3"]) == 2
    assert main(["fly"]) == 2
    assert "usage:" in capsys.readouterr().err


def test_python_dash_m_runs_the_default_scenario_in_a_real_process(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, "-m", "jsbnav", "run", "--out", str(tmp_path / "d"), "--no-plot"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "cruise_mean_jump: 3001 samples over 300.0 s" in done.stdout
    assert "1 failure(s), 60.0 s failed" in done.stdout
