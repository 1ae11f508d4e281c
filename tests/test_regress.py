"""Regression suites: the bundled suite passes, failures and their messages reach the JUnit XML and
the exit code, and a bad suite file is one line naming the key."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from jsbnav.cli import main

from .helpers import REPO, SCENARIOS

FAILING = f"""
[suite]
name = "broken"

[[case]]
name = "the loop follows the jump"
scenario = "{SCENARIOS / 'closed_loop_speed_hold.toml'}"
[case.set]
"flight.duration_s" = 300.0
"sns.ground_speed.scheduled_failure" = [{{start_s = 150.0, end_s = 300.0, jump_mps = 6.0}}]
[[case.expect]]
kind = "true_speed"
property = "jsbnav/autothrottle/setpoint-mps"
tolerance_mps = 5.0
from_s = 60.0
[[case.expect]]
kind = "true_speed"
value_mps = 54.0
tolerance_mps = 5.0
from_s = 60.0
to_s = 150.0

[[case]]
name = "a deaf monitor"
scenario = "{SCENARIOS / 'monitor_comparison.toml'}"
model_only = true
runs = 4
monitor = "cusum"
threshold = 1000.0
[[case.expect]]
kind = "alarm_within"
within_s = 2.0
[[case.expect]]
kind = "no_false_alarms"
"""


def read_junit(path):
    suite = ET.parse(path).getroot().find("testsuite")
    return suite, {(tc.get("classname"), tc.get("name")): tc for tc in suite.iter("testcase")}


def test_the_bundled_suite_passes_and_writes_junit_xml(tmp_path, capsys):
    junit = tmp_path / "report.xml"
    assert main(["regress", str(REPO / "suites" / "monitors.toml"), "--junit", str(junit), "--out", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert out.count("PASS ") == 6 and "monitors: 6/6 expectations met" in out
    suite, cases = read_junit(junit)
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("6", "0", "0")
    assert ("monitors.imm catches the cruise jump", "every failure alarmed within 2 s of its onset") in cases
    assert not any(tc.find("failure") is not None for tc in cases.values())
    assert (tmp_path / "runs" / "01-imm_catches_the_cruise_jump" / "seed1" / "samples.csv").is_file()


def test_failed_expectations_are_junit_failures_and_exit_1(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text(FAILING)
    junit = tmp_path / "report.xml"
    assert main(["regress", str(path), "--junit", str(junit), "--out", str(tmp_path / "runs"), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "broken: 2/4 expectations met, 2 failed, 0 error(s)" in out
    suite, cases = read_junit(junit)
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("4", "2", "0")
    # The loop holds the measured speed at 54 m/s, so the true speed drops by the 6 m/s jump.
    loop = cases[("broken.the loop follows the jump",
                  "true ground speed within 5 m/s of jsbnav/autothrottle/setpoint-mps (54 m/s) from 60 s")]
    failure = loop.find("failure")
    assert failure.get("type") == "true_speed" and failure.get("message").startswith("seed 1: true ground speed 4")
    assert "m/s from 54 m/s (tolerance 5)" in failure.get("message")
    before = cases[("broken.the loop follows the jump", "true ground speed within 5 m/s of 54 m/s from 60 s to 150 s")]
    assert before.find("failure") is None
    deaf = cases[("broken.a deaf monitor", "every failure alarmed within 2 s of its onset")].find("failure")
    assert " was not detected" in deaf.get("message") and deaf.get("message").startswith("seed 10")
    assert cases[("broken.a deaf monitor", "no false alarm")].find("failure") is None  # a deaf monitor raises none


@pytest.mark.parametrize("text, fragment", [
    ("[[case]]\nname = 'x'\nscenario = 'S'\nmonitor = 'imm'\n[[case.expect]]\nkind = 'alarm_witin'\n", "did you mean 'alarm_within'?"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\nmonitor = 'imm'\n[[case.expect]]\nkind = 'alarm_within'\nwithin_s = 2\nkinds = 1\n",
     "unknown key case[0].expect[0].kinds (did you mean case[0].expect[0].kind?)"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\n[[case.expect]]\nkind = 'no_false_alarms'\n", "needs a monitor"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\n[[case.expect]]\nkind = 'true_speed'\nproperty = 'a/b'\ntolerance_mps = 1\n",
     "the scenario does not set flight.properties.'a/b'"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\n[case.set]\n'sns.ground_speed.tau_s' = -1\n[[case.expect]]\nkind = 'no_false_alarms'\n",
     "sns.ground_speed.tau_s must be > 0, got -1.0"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\nmonitor = 'imm'\nthreshold = 7\n[[case.expect]]\nkind = 'no_false_alarms'\n",
     "case[0].threshold of the imm monitor is a posterior probability"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\n", "case[0] has no [[case[0].expect]]"),
    ("[suite]\nname = 'y'\n", "a suite needs at least one [[case]]"),
    ("[[case]]\nname = 'x'\nscenario = 'S'\nmonitor = 'imm'\n[[case.expect]]\nkind = 'no_false_alarms'\n",
     "case 'x': " + str(SCENARIOS / "cruise_mean_jump.toml") + ": has no reference speed"),
])
def test_a_bad_suite_is_one_line_naming_the_key(tmp_path, capsys, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("'S'", repr(str(SCENARIOS / "cruise_mean_jump.toml"))))
    assert main(["regress", str(path), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err and str(path) in err, err
    assert main(["regress", str(tmp_path / "missing.toml")]) == 1
    assert "suite file not found" in capsys.readouterr().err
