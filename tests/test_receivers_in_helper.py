"""The receivers run in the table's helper process when nothing in the run's own process needs a
fix (jsbnav.records.table.HelperReceivers): the same bytes as in the run's process, for every
bundled scenario that flies without an autopilot, and the same records of a stop or a failure."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time

import pytest

from jsbnav.errors import JsbnavError, RunInterrupted
from jsbnav.records import table
from jsbnav.records.table import read_samples
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

from .helpers import SCENARIOS

# Every bundled scenario that flies without an autopilot, and the benchmark's every receiver feature
# on, each capped where it has shown what it has (receiver_everything's events moved from 1200 s and
# 2000 s to 100 s and 200 s, so that 420 s show them all: EARLY_EVENTS).
STANDALONE = {
    "cruise_mean_jump.toml": None,
    "climb_variance_switching.toml": None,
    "long_stochastic_failures.toml": 600.0,
    "monitor_comparison.toml": None,
    "position_glitch.toml": None,
    "receiver_outage.toml": None,
    "two_receivers.toml": None,
    "spoofing_drag.toml": None,  # issue 26's receiver faults: their fixes shipped in the rows (FIX_FIELDS) when here
    "meaconing.toml": None,
    "time_faults.toml": None,
    "../benchmarks/receiver_everything.toml": 420.0,
}
SLOW = {"long_stochastic_failures.toml"}  # > ~20 s, flown twice
EARLY_EVENTS = {"../benchmarks/receiver_everything.toml": {
    "start_s = 1200.0\nend_s = 1230.0": "start_s = 100.0\nend_s = 130.0",  # the outage
    "start_s = 2000.0\nend_s = 2100.0": "start_s = 200.0\nend_s = 260.0",  # the degraded spell
}}


def _scenario(name: str, duration_s: float | None, folder=None):
    path = SCENARIOS / name
    if name in EARLY_EVENTS and folder is not None:  # else the file as it is
        text = path.read_text().replace('script = "../scenarios/', f'script = "{SCENARIOS}/')
        for was, now in EARLY_EVENTS[name].items():
            assert was in text, was
            text = text.replace(was, now)
        path = folder / path.name
        path.write_text(text)
    scenario = load_scenario(path)
    if duration_s is not None:
        scenario = dataclasses.replace(scenario, flight=dataclasses.replace(scenario.flight, duration_s=duration_s))
    return scenario


def _summary(run_dir) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    summary.pop("command")
    summary["timing"] = None  # the wall times, and where the receivers ran
    return summary


@pytest.mark.parametrize("name", [pytest.param(name, marks=[pytest.mark.slow] if name in SLOW else []) for name in STANDALONE])
def test_the_helper_makes_the_same_run_as_the_run_process(tmp_path, name):
    scenario = _scenario(name, STANDALONE[name], tmp_path)
    helper = run_scenario(scenario, tmp_path / "helper", plot=False, warn=lambda line: None)
    here = run_scenario(scenario, tmp_path / "here", plot=False, warn=lambda line: None, receivers_in_helper=False)
    assert helper.summary["timing"]["receivers_in"] == "table helper" and helper.summary["flight"]["fix_read_by"] == []
    assert here.summary["timing"]["receivers_in"] == "run"
    for name in ("samples.csv", "telemetry.tlog"):
        assert (helper.run_dir / name).read_bytes() == (here.run_dir / name).read_bytes(), name
    assert _summary(helper.run_dir) == _summary(here.run_dir)
    assert helper.summary["ground_truth"]["samples"] > 0
    assert not list((helper.run_dir / "jsbsim").glob(".receivers*"))  # the helper's scratch files are gone


def test_an_aircraft_that_flies_on_the_fix_keeps_the_receivers_in_the_run(tmp_path):
    scenario = _scenario("closed_loop_speed_hold.toml", 30.0)
    result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lambda line: None)
    assert result.summary["timing"]["receivers_in"] == "run"
    readers = [os.path.basename(path) for path in result.summary["flight"]["fix_read_by"]]
    assert "gnss_autothrottle.xml" in readers  # the autothrottle reads jsbnav/gnss/ground-speed-mps


def test_a_stopped_run_keeps_the_rows_of_every_sample_it_handed_over(tmp_path):
    scenario = _scenario("../benchmarks/receiver_everything.toml", 300.0)
    whole = run_scenario(scenario, tmp_path / "whole", plot=False, receivers_in_helper=False)

    def stop_at(k):
        if k == 1234:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        run_scenario(scenario, tmp_path / "stopped", plot=False, on_sample=stop_at)
    stopped = tmp_path / "stopped"
    summary = json.loads((stopped / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["timing"]["receivers_in"] == "table helper"
    assert summary["ground_truth"]["samples"] == 1235 and summary["ground_truth_receiver2"]["ground_speed"]["samples"] == 1235
    rows = (stopped / "samples.csv").read_bytes().splitlines(keepends=True)
    assert len(rows) == 1 + 1235
    assert rows == (whole.run_dir / "samples.csv").read_bytes().splitlines(keepends=True)[:1236]  # the same rows, up to the stop
    assert summary["mavlink"]["sent"]["GPS_RAW_INT"] == 1235  # the log, to the same sample


def test_a_helper_that_dies_is_one_clear_error_and_the_run_says_so(tmp_path, monkeypatch):
    helpers = []
    start = table.HelperReceivers.__init__

    def remember(self, *args, **kwargs):
        start(self, *args, **kwargs)
        helpers.append(self._helper)

    monkeypatch.setattr(table.HelperReceivers, "__init__", remember)

    csv = tmp_path / "run" / "samples.csv"

    def kill_at(k):
        if k == 1000:  # three blocks of rows handed over: once the helper has written the first, it dies
            deadline = time.monotonic() + 30.0
            while csv.read_bytes().count(b"\n") < 1 + table.ROWS_PER_SEND and time.monotonic() < deadline:
                time.sleep(0.01)
            os.kill(helpers[0].pid, signal.SIGKILL)
            helpers[0].wait()

    with pytest.raises(JsbnavError) as failure:
        run_scenario(_scenario("cruise_mean_jump.toml", None), tmp_path / "run", plot=False, on_sample=kill_at)
    message = str(failure.value)
    assert "\n" not in message and "table writer" in message and "samples.csv" in message
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"] == message
    assert table.ROWS_PER_SEND <= len(read_samples(csv)["time_s"]) <= 1001  # what it wrote before it died stays, whole rows
