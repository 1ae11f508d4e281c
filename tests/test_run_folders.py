"""Run folders as a user names them: relative, default, reused (issue 14)."""

from __future__ import annotations

import json

from jsbnav.cli import main
from jsbnav.records.table import read_samples

from .conftest import SCENARIOS


def _variant_scenario(tmp_path, seconds: float = 2.0):
    """closed_loop_speed_hold (c172x_gnss, an aircraft variant), cut short."""
    text = (SCENARIOS / "closed_loop_speed_hold.toml").read_text(encoding="utf-8")
    text = text.replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    path = tmp_path / "variant.toml"
    path.write_text(text.replace("duration_s = 1500.0", f"duration_s = {seconds}", 1), encoding="utf-8")
    return path


def test_an_aircraft_variant_flies_into_a_relative_and_the_default_run_folder(tmp_path, monkeypatch, capsys):
    path = _variant_scenario(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(path), "--out", "relative/run", "--no-plot", "--quiet"]) == 0, capsys.readouterr().err
    assert len(read_samples(tmp_path / "relative" / "run" / "samples.csv")["time_s"]) == 21
    assert (tmp_path / "relative" / "run" / "jsbsim" / "aircraft" / "c172x_gnss" / "c172x_gnss.xml").is_file()
    assert main(["run", str(path), "--no-plot", "--quiet"]) == 0, capsys.readouterr().err  # runs/NAME-seedN, relative
    (default,) = (tmp_path / "runs").iterdir()
    assert json.loads((default / "summary.json").read_text())["status"] == "completed"
