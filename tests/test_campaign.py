"""Campaigns: the same seeds give the same results on the pool and on a Dask cluster, the
error-model-only mode gives a flight's own alarms, the outputs, and bad inputs."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from jsbnav.campaigns.campaign import CampaignConfig, run_campaign
from jsbnav.cli import main
from jsbnav.monitors.detectors import MonitorSpec

from .helpers import CRUISE_SCRIPT, REPO, SCENARIOS, scenario_text

SCENARIO = f"""
[scenario]
name = "small"
seed = 40

[flight]
script = "{CRUISE_SCRIPT}"
duration_s = 120.0

[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.1, 0.25]
mean_dwell_s = [200.0, 20.0]
[sns.ground_speed.failure]
mean_time_between_failures_s = 60.0
mean_time_to_recover_s = 15.0
jump_std_mps = 0.3

[sns.reference_speed]
tau_s = 5.0
[sns.reference_speed.variance]
std_mps = [0.05]
"""

MONITORS = (MonitorSpec("chi2"), MonitorSpec("cusum"), MonitorSpec("imm"))


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SCENARIO)
    return path


def test_the_pool_and_a_dask_cluster_give_the_same_table_and_aggregate(scenario, tmp_path):
    from distributed import LocalCluster

    config = CampaignConfig(scenario, runs=12, monitors=MONITORS, model_only=True, settle_s=1.0,
                            grid=(("sns.ground_speed.failure.jump_std_mps", (0.3, 1.0)),))
    pool, _, pool_runs = run_campaign(config, tmp_path / "pool", workers=2, quiet=True)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask, _, dask_runs = run_campaign(config, tmp_path / "dask", scheduler=cluster.scheduler_address, quiet=True)
    assert dask == pool
    assert (tmp_path / "dask" / "campaign.csv").read_bytes() == (tmp_path / "pool" / "campaign.csv").read_bytes()
    assert [(o.point, o.seed) for o in dask_runs] == [(o.point, o.seed) for o in pool_runs]
    assert [o.seed for o in pool_runs] == list(range(40, 52)) * 2  # seed, seed + 1, ... at each grid point
    a, b = pool["points"]
    assert a["point"] == {"sns.ground_speed.failure.jump_std_mps": 0.3} and b["point"] == {"sns.ground_speed.failure.jump_std_mps": 1.0}
    assert a["monitors"]["imm"]["episodes"] > 10 and a["flight_hours"] == pytest.approx(12 * 120.1 / 3600)
    # Larger jumps are easier to see, for every monitor, at its default threshold.
    for kind in ("chi2", "cusum", "imm"):
        assert b["monitors"][kind]["detection_probability"] > a["monitors"][kind]["detection_probability"], kind


def test_the_model_only_mode_gives_a_flights_own_alarms(scenario, tmp_path):
    flown = CampaignConfig(scenario, runs=2, monitors=MONITORS, keep_runs_dir=tmp_path / "runs")
    flight, _, flights = run_campaign(flown, tmp_path / "flown", workers=2, quiet=True)
    assert [o.status for o in flights] == ["completed", "completed"]
    recorded = CampaignConfig(scenario, runs=1, monitors=MONITORS, model_only=True, true_speed_from=tmp_path / "runs" / "seed40")
    _, _, model_only = run_campaign(recorded, tmp_path / "model", workers=1, quiet=True)
    assert model_only[0].alarms == flights[0].alarms and model_only[0].scores == flights[0].scores
    assert any(flights[0].alarms[k] for k in ("chi2", "cusum", "imm"))
    constant = CampaignConfig(scenario, runs=2, monitors=MONITORS, model_only=True)
    _, _, synthetic = run_campaign(constant, tmp_path / "constant", workers=1, quiet=True)
    # With a made-up true speed the residual differs in its last bits only: the same alarms.
    assert [o.alarms for o in synthetic] == [o.alarms for o in flights]


def test_jsbnav_campaign_writes_the_table_the_aggregate_and_a_roc_per_monitor(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["campaign", str(scenario), "--runs", "3", "--model-only", "--out", str(out), "--workers", "1",
                 "--grid", "sns.ground_speed.tau_s=10,20", "--threshold", "imm=0.9", "--far", "5"]) == 0
    text = capsys.readouterr().out
    assert "sns.ground_speed.tau_s=10: 3 flight(s)" in text and "at <= 5 FA/h" in text
    rows = list(csv.DictReader((out / "campaign.csv").open()))
    assert len(rows) == 2 * 3 * 3 and {r["monitor"] for r in rows} == {"chi2", "cusum", "imm"}
    for row in rows:  # numbers a spreadsheet reads: never numpy's repr, np.float64(0.1666...)
        for column, cell in row.items():
            if column not in ("point", "monitor", "status") and cell != "":
                assert math.isfinite(float(cell)), (column, cell)
    summary = json.loads((out / "aggregate.json").read_text())
    assert summary["points"][0]["monitors"]["imm"]["threshold"] == pytest.approx(2.1972245773362196)  # ln(0.9 / 0.1)
    for kind in ("chi2", "cusum", "imm"):
        assert (out / f"roc-{kind}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        roc = summary["points"][0]["monitors"][kind]["roc"]
        assert roc[0]["false_alarms"] > roc[-1]["false_alarms"], kind  # from lenient to strict
        assert sum(int(r["episodes"]) for r in rows if r["monitor"] == kind and r["point"] == "sns.ground_speed.tau_s=10") \
            == summary["points"][0]["monitors"][kind]["episodes"]


@pytest.mark.parametrize("extra, fragment, code", [  # a bad option value is a usage error (2); what running finds, 1
    (["--grid", "sns.ground_speed.tau_s=0"], "--grid sns.ground_speed.tau_s=0: ", 2),
    (["--grid", "sns.ground_speed.tua_s=1"], "did you mean sns.ground_speed.tau_s?", 2),
    (["--grid", "nothing"], "expected KEY=V1,V2", 2),
    (["--true-speed", "40"], "--true-speed goes with --model-only", 2),
    (["--monitors", "chi2,glrt"], "--monitors must list some of chi2, cusum, imm", 2),
    (["--threshold", "imm=2"], "posterior probability in (0, 1)", 2),
    (["--mtbf", "10"], "go together", 2),
    (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach a Dask scheduler", 1),
])
def test_bad_campaign_inputs_are_one_line_and_exit_1_or_2(scenario, tmp_path, capsys, extra, fragment, code):
    assert main(["campaign", str(scenario), "--runs", "1", "--out", str(tmp_path / "o"), *extra]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err, err


def test_a_campaign_needs_a_reference_speed_and_a_failure_model_for_imm(tmp_path, capsys):
    no_ref = tmp_path / "noref.toml"
    no_ref.write_text(SCENARIO.split("[sns.reference_speed]")[0])
    assert main(["campaign", str(no_ref), "--runs", "1", "--model-only"]) == 1
    assert "has no reference speed" in capsys.readouterr().err
    no_fail = tmp_path / "nofail.toml"
    no_fail.write_text(SCENARIO.replace("mean_time_between_failures_s = 60.0\nmean_time_to_recover_s = 15.0\n", ""))
    assert main(["campaign", str(no_fail), "--runs", "1", "--model-only", "--monitors", "imm"]) == 1
    assert "never fails (P(0 -> 1) = 0), and the model-matched detector needs a failure model: give the detector one (--mtbf" in capsys.readouterr().err
    assert main(["campaign", str(no_fail), "--runs", "0"]) == 2


def test_sigterm_stops_a_big_campaign_at_once(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time


    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "campaign", str(SCENARIOS / "monitor_comparison.toml"), "--runs", "1000000",
                             "--model-only", "--workers", "2", "--out", str(tmp_path / "out"), "--quiet"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
        deadline = time.monotonic() + 120
        # Its workers at work (the forkserver and a worker under it): the campaign is under way.
        while time.monotonic() < deadline and proc.poll() is None:
            kids = children.read_text().split()
            if kids and any(Path(f"/proc/{k}/task/{k}/children").read_text().split() for k in kids if Path(f"/proc/{k}").exists()):
                break
            time.sleep(0.2)
        time.sleep(2.0)
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)  # a block of 64 flights takes longer: the workers were stopped
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert err == "jsbnav: interrupted\n", err


def test_the_progress_bar_says_flights_done_failed_the_rate_and_the_time_left(monkeypatch):
    import io

    from jsbnav.campaigns.campaign import RunOutcome, _done, _progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    monkeypatch.setattr("sys.stderr", screen)
    bar = _progress(8, quiet=False)
    _done(bar, [RunOutcome((), 1, "completed"), RunOutcome((), 2, "failed: worker tcp://h:1: no ArduPlane SITL binary")])
    _done(bar, [RunOutcome((), 3, "failed: its worker was lost")])
    bar.refresh()
    shown = screen.getvalue().split("\r")[-1]
    bar.close()
    assert "3/8" in shown and "2 failed" in shown  # flights done of all, failed of those
    assert "flight/s" in shown or "s/flight" in shown  # the rate
    assert "<" in shown  # elapsed<left
    assert _progress(8, quiet=True).disable


def test_a_tasks_key_is_the_same_with_its_scenarios_digest_given_or_worked_out(scenario):
    from jsbnav.campaigns.campaign import parse_grid, plan
    from jsbnav.campaigns.journal import scenario_digest, task_key

    tasks = plan(CampaignConfig(scenario, 2, MONITORS, grid=parse_grid(["sns.ground_speed.failure.jump_std_mps=0.3,0.6"])))
    keys = [task_key(t) for t in tasks]
    assert keys == [task_key(t, scenario_digest(t.scenario)) for t in tasks]
    assert len(set(keys)) == len(tasks)  # each point's scenario is its own: its key too


ENDLESS_JUMP = """
[[sns.ground_speed.scheduled_failure]]
start_s = 20.0
end_s = inf
jump_mps = 2.0
"""


def test_a_points_faults_fingerprint_with_an_endless_window_is_the_one_earlier_aggregates_hold(tmp_path):
    """compare() pairs campaigns by this digest: an endless window's inf is spelled "inf" in it, as it
    was when end_s = inf became valid (the digest below is the tree at 2e693e8's, for this scenario)."""
    from jsbnav.campaigns.campaign import faults_fingerprint

    path = tmp_path / "endless.toml"
    path.write_text(scenario_text(CRUISE_SCRIPT, 60.0, ENDLESS_JUMP))
    assert faults_fingerprint(path, ()) == "193d7234d73ceb56fb306b39661f28ae601368b8201947d4d4ced360a7ac3711"
