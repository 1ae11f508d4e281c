"""A small real campaign per autopilot: jsbnav campaign --autopilot flies ArduPlane SITL and PX4 SITL
($JSBNAV_ARDUPLANE, $JSBNAV_PX4; CI: ../shared/sitl) on two seeds times two jump sizes, two flights
at a time, and scores each autopilot's estimator beside jsbnav's monitors on the same faults.

What is asserted: every flight completed on an instance of its own; both autopilots flew the very
same faults (the table's error, sample for sample); the campaign's figures are the rules' figures
on each flight's own telemetry (``jsbnav score --autopilot`` on the kept run folder); and what the
two estimators are known to do with these faults (``../shared/sitl/README.md``, issue 12): EKF3
takes a 1 m/s jump of the ground-speed mean into its estimate and does not reject it, EKF2 rejects
a 5 m/s one and keeps its estimate."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jsbnav.campaigns.campaign import AutopilotFlight, CampaignConfig, compare, run_campaign
from jsbnav.cli import main
from jsbnav.monitors.detectors import MonitorSpec
from jsbnav.records.table import read_samples

from .helpers import SCENARIOS, processes_working_in

pytestmark = pytest.mark.slow  # campaigns of real autopilot flights, and stopping one

JUMP_KEY = "sns.ground_speed.scheduled_failure.0.jump_mps"
JUMPS_MPS = (1.0, 5.0)
SEEDS = 2
SCENARIO = {"ardupilot": SCENARIOS / "ardupilot_gnss_faults.toml", "px4": SCENARIOS / "px4_gnss_faults.toml"}


def _campaign(kind: str, binary: Path, out: Path):
    config = CampaignConfig(SCENARIO[kind], SEEDS, (MonitorSpec("cusum"),), grid=((JUMP_KEY, JUMPS_MPS),),
                            keep_runs_dir=out / "runs",
                            autopilot=AutopilotFlight.resolve(kind, binary, os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS")))
    summary, files, outcomes = run_campaign(config, out, workers=2, quiet=True)
    return summary, files, outcomes


@pytest.fixture(scope="module")
def ardupilot(arduplane_binary, tmp_path_factory):
    return _campaign("ardupilot", arduplane_binary, tmp_path_factory.mktemp("campaign-ardupilot"))


@pytest.fixture(scope="module")
def px4(px4_binary, tmp_path_factory):
    return _campaign("px4", px4_binary, tmp_path_factory.mktemp("campaign-px4"))


def _point(summary, jump: float) -> dict:
    (entry,) = [p for p in summary["points"] if p["point"][JUMP_KEY] == jump]
    return entry


def _run_dir(files, point_index: int, jump: float, seed: int) -> Path:
    return files["table"].parent / "runs" / f"{point_index:03d}-{JUMP_KEY}={jump}" / f"seed{seed}"


# Each campaign is an argument of the tests that read it (never request.getfixturevalue): the
# tests that fly a SITL binary are marked sitl from their fixtures (conftest.py), which a fixture
# asked for in the test's body would hide.
def test_every_ardupilot_flight_completed_and_was_scored(ardupilot):
    _every_flight_completed_and_was_scored("ardupilot", *ardupilot)


def test_every_px4_flight_completed_and_was_scored(px4):
    _every_flight_completed_and_was_scored("px4", *px4)


def _every_flight_completed_and_was_scored(which, summary, files, outcomes):
    assert [o.status for o in outcomes] == ["completed"] * (SEEDS * len(JUMPS_MPS))
    for o in outcomes:
        assert {f"{which}:velocity", f"{which}:any", "cusum"} <= set(o.scores)
        (leak,) = o.leaks  # one failure a flight, its leak measured
        assert leak["leak_mean_mps"] is not None and abs(leak["fault_mps"] - dict(o.point)[JUMP_KEY]) < 0.5
    for entry in summary["points"]:
        assert entry["runs"] == SEEDS and entry["leak"]["failures"] == SEEDS
    assert files["detection"].stat().st_size > 0
    # Two flights at a time (two workers), and two flights in the air together never share a SITL
    # instance (the claims): each flight's wall-clock span ends when its summary was written.
    flights = []
    for i, jump in enumerate(JUMPS_MPS):
        for seed in (1, 2):
            path = _run_dir(files, i, jump, seed) / "summary.json"
            s = json.loads(path.read_text())
            instance = s["driver"]["arduplane"]["instance"] if which == "ardupilot" else s["px4_process"]["instance"]
            end = path.stat().st_mtime
            flights.append((end - s["timing"]["flight_wall_s"], end, instance))
    together = [(a, b) for n, a in enumerate(flights) for b in flights[n + 1:] if a[0] < b[1] and b[0] < a[1]]
    assert together and all(a[2] != b[2] for a, b in together)


def test_both_autopilots_flew_the_same_faults(ardupilot, px4, tmp_path):
    for i, jump in enumerate(JUMPS_MPS):
        for seed in (1, 2):
            a = read_samples(_run_dir(ardupilot[1], i, jump, seed) / "samples.csv")
            b = read_samples(_run_dir(px4[1], i, jump, seed) / "samples.csv")
            assert a["error_mps"] == b["error_mps"] and a["failure_indicator"] == b["failure_indicator"]
            assert a["true_ground_speed_mps"] != b["true_ground_speed_mps"]  # two different flights
    out = tmp_path / "compare.png"
    compare([ardupilot[1]["table"].parent, px4[1]["table"].parent], out)
    assert out.stat().st_size > 0


def test_the_ardupilot_campaign_says_what_the_rules_say_on_each_flights_own_telemetry(ardupilot, capsys):
    _the_campaign_says_what_the_rules_say_on_each_flights_own_telemetry("ardupilot", *ardupilot, capsys)


def test_the_px4_campaign_says_what_the_rules_say_on_each_flights_own_telemetry(px4, capsys):
    _the_campaign_says_what_the_rules_say_on_each_flights_own_telemetry("px4", *px4, capsys)


def _the_campaign_says_what_the_rules_say_on_each_flights_own_telemetry(which, summary, files, outcomes, capsys):
    o = outcomes[-1]
    run = _run_dir(files, len(JUMPS_MPS) - 1, JUMPS_MPS[-1], o.seed)
    assert main(["score", str(run), "--autopilot"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert alone["autopilot"] == which
    for rule, result in alone["rules"].items():
        assert o.scores[f"{which}:{rule}"] == result
    assert o.leaks == alone["leaks"]


def test_ekf3_takes_a_small_jump_into_its_estimate(ardupilot):
    summary = ardupilot[0]
    small = _point(summary, 1.0)
    assert small["monitors"]["ardupilot:velocity"]["detection_probability"] == 0.0  # velocity test ratio stays below 1
    assert small["leak"]["leak_fraction_mean"] > 0.5  # measured 0.86
    assert _point(summary, 5.0)["leak"]["leak_fraction_mean"] < small["leak"]["leak_fraction_mean"]


def test_ekf2_rejects_a_large_jump_and_keeps_its_estimate(px4):
    large = _point(px4[0], 5.0)
    velocity = large["monitors"]["px4:velocity"]
    assert velocity["detection_probability"] == 1.0 and velocity["delay_mean_s"] < 2.0
    assert velocity["recovery_mean_s"] is not None and velocity["recovery_mean_s"] < 5.0  # accepts again once the fault is gone
    assert abs(large["leak"]["leak_fraction_mean"]) < 0.2
    # jsbnav's CUSUM on the reference residual sees it too
    assert large["monitors"]["cusum"]["detection_probability"] == 1.0


def test_stopping_a_campaign_stops_the_autopilots_its_workers_started(arduplane_binary, tmp_path):
    out = tmp_path / "campaign"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "campaign", str(SCENARIO["ardupilot"]), "--autopilot", "ardupilot",
                             "--arduplane", str(arduplane_binary), "--runs", "2", "--workers", "2", "--monitors", "none",
                             "--keep-runs", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120.0
        while len(processes_working_in(out)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(processes_working_in(out)) == 2, "both workers' ArduPlanes running"
        time.sleep(1.0)  # usually into their locksteps by now; what is asserted below holds either way
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "jsbnav: interrupted" and "Traceback" not in err
    assert processes_working_in(out) == {}  # no ArduPlane left behind
    for seed in (1, 2):  # and each flight kept what it had recorded, saying how it ended
        summary = json.loads((out / "runs" / f"seed{seed}" / "summary.json").read_text())
        # A stop may come before a flight's first sample (its ArduPlane is started just before it):
        # what is guaranteed is that every sample the run counted is in its table.
        recorded = summary["ground_truth"]["samples"] if summary["ground_truth"] else 0
        assert summary["status"] == "interrupted"
        assert len(read_samples(out / "runs" / f"seed{seed}" / "samples.csv")["time_s"]) == recorded
