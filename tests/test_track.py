"""track.png: a run with positions gets one (true, measured and an autopilot's estimate, fault windows
marked), a run without gets none; drawn from the decimated table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jsbnav.cli import main
from jsbnav.records.plot import BUCKETS, autopilot_estimate, plot_track, read_track
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

from .helpers import MINIMAL, SCENARIOS, arduplane_runway, north_glitch

PNG = b"\x89PNG\r\n\x1a\n"


def test_a_position_run_has_a_track_and_a_run_without_positions_none(tmp_path):
    run = tmp_path / "run"
    glitch = run_scenario(load_scenario(SCENARIOS / "position_glitch.toml"), run)
    assert (run / "track.png").read_bytes()[:8] == PNG and (run / "ground_speed.png").is_file()
    assert glitch.summary["files"]["track"] == "track.png"
    assert json.loads((run / "summary.json").read_text())["files"]["track"] == "track.png"
    (tmp_path / "plain.toml").write_text(MINIMAL)
    plain = run_scenario(load_scenario(tmp_path / "plain.toml"), run)  # the same folder: the old track goes with the old run
    assert (run / "ground_speed.png").is_file() and not (run / "track.png").exists()
    assert plain.summary["files"]["track"] is None
    assert plot_track(tmp_path / "t.png", "plain", run / "samples.csv") == {"track": None} and not (tmp_path / "t.png").exists()
    assert main(["run", str(SCENARIOS / "position_glitch.toml"), "--out", str(tmp_path / "quiet"), "--no-plot", "--quiet"]) == 0
    assert not (tmp_path / "quiet" / "track.png").exists() and not (tmp_path / "quiet" / "ground_speed.png").exists()


def test_the_glitch_is_on_the_track_where_and_when_it_was(tmp_path):
    """position_glitch: +30 m north over [120, 140) s; the decimated track keeps it, metres beside kilometres."""
    result = run_scenario(load_scenario(SCENARIOS / "position_glitch.toml"), tmp_path / "run", plot=False)
    track = read_track(result.samples_path)
    t, north, east = track["true"]
    assert t.size <= 6 * BUCKETS and (north[0], east[0]) == (0.0, 0.0)
    assert np.hypot(north[-1], east[-1]) > 10_000  # 300 s of cruise
    ((label, (te, distance_m)),) = track["error"]
    assert label == "receiver"
    inside = (te >= 120.0) & (te < 140.0)
    assert 26.0 < distance_m[inside].min() and distance_m[inside].max() < 36.0  # 30 m, with the 1.5 m wander
    assert distance_m[~inside].max() < 10.0
    ((_, (tm, n_m, e_m)),) = track["measured"]
    at = np.searchsorted(t, tm[(tm >= 125) & (tm < 135)])
    assert np.all(n_m[(tm >= 125) & (tm < 135)] - north[at] > 20.0)  # north of the truth, as the glitch is
    (failure,) = [m for m in track["marks"] if m.windows]
    assert failure.windows == 1 and failure.onsets[0][0] == 120.0 and failure.spans.spans() == [(120.0, 140.0)]


GLITCH_UNDER_ARDUPILOT = arduplane_runway(  # 75 s: armed about 24 s in, airborne by the glitch
    "arduplane_glitch", 75.0, north_glitch(55.0, 65.0, 30.0, std_m=1.0),
    f'[ardupilot]\nmission = "{SCENARIOS / "ardupilot_box.waypoints"}"\n')


@pytest.mark.sitl
@pytest.mark.slow
def test_an_arduplane_run_has_its_estimate_on_the_track(arduplane_binary, tmp_path):
    (tmp_path / "glitch.toml").write_text(GLITCH_UNDER_ARDUPILOT)
    run = tmp_path / "run"
    assert main(["ardupilot", str(tmp_path / "glitch.toml"), "--arduplane", str(arduplane_binary), "--out", str(run), "--quiet"]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["files"]["track"] == "track.png" and (run / "track.png").read_bytes()[:8] == PNG
    track = read_track(run / "samples.csv")
    estimate = autopilot_estimate(run / "telemetry.tlog", track["plane"], track["span_s"])
    ((label, (t, north, east)),) = estimate.items()
    assert label == "ArduPilot estimate" and t.size > 100
    # ArduPilot's position is where the aircraft was: every point of it within 50 m of the true track
    _, true_n, true_e = track["true"]
    nearest_m = np.array([np.hypot(true_n - n, true_e - e).min() for n, e in zip(north, east)])
    assert nearest_m.max() < 50.0, nearest_m.max()
    assert np.hypot(north - true_n[-1], east - true_e[-1]).min() < 50.0  # ... to the end of the flight
