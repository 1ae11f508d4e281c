"""The command line: its commands, and one clear line with a non-zero exit for every bad input."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from jsbnav import cli
from jsbnav.campaigns.regress import load_suite
from jsbnav.cli import main
from jsbnav.records.table import read_samples
from jsbnav.scenario import BUNDLED_SCENARIOS_DIR

from .helpers import MINIMAL, REPO, SCENARIOS


def test_run_with_seed_and_out(tmp_path, write_scenario, capsys):
    path = write_scenario(MINIMAL)
    assert main(["run", str(path), "--seed", "5", "--out", str(tmp_path / "r"), "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "201 samples over 20.0 s" in out and str(tmp_path / "r") in out
    assert len(read_samples(tmp_path / "r" / "samples.csv")["time_s"]) == 201
    assert not (tmp_path / "r" / "ground_speed.png").exists()


def test_validate_and_list(capsys):
    bundled = sorted(SCENARIOS.glob("*.toml"))
    assert main(["validate", *map(str, bundled)]) == 0
    out = capsys.readouterr().out
    assert out.count("ok: ") == len(bundled) >= 6
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "cruise_mean_jump.toml" in out and "c172x" in out and "c172x_gnss" in out and "INVALID" not in out


def test_validate_reports_every_file_good_or_bad(write_scenario, capsys):
    good = write_scenario(MINIMAL, "good.toml")
    bad = write_scenario(MINIMAL.replace("tau_s = 20.0", "tau_s = 0"), "bad.toml")
    worse = write_scenario("[flight", "worse.toml")
    assert main(["validate", str(bad), str(good), str(worse), str(good)]) == 1
    out, err = capsys.readouterr()
    assert out.count("ok: ") == 2 and "bad.toml: sns.ground_speed.tau_s must be > 0" in err and "worse.toml" in err
    assert err.splitlines()[-1] == "jsbnav: 2 of 4 scenario files are invalid" and "Traceback" not in err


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


# A bad command-line value or combination: exit 2, one line naming the option and the value. The
# first ones are checked after argparse has parsed (the values alone are well formed), the others by it.
USAGE_ERRORS = {
    "too many runs": (["campaign", "cruise_mean_jump", "--runs", "1000001", "--model-only"], "--runs", "1000001"),
    "a grid item without values": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--grid", "nokey"], "--grid", "nokey"),
    "a grid key no scenario has": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--grid", "sns.nope=1"],
                                   "--grid", "sns.nope=1"),
    "a grid value out of bounds": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--grid", "sns.ground_speed.tau_s=-1"],
                                   "--grid", "tau_s=-1"),
    "a negative true speed": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--true-speed", "-5"], "--true-speed", "-5"),
    "a true speed without --model-only": (["campaign", "cruise_mean_jump", "--runs", "2", "--true-speed", "5"], "--true-speed", "--model-only"),
    "an unknown monitor": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--monitors", "foo"], "--monitors", "foo"),
    "a threshold without a monitor": (["campaign", "cruise_mean_jump", "--runs", "2", "--model-only", "--threshold", "imm"], "--threshold", "imm"),
    "a binary without --autopilot": (["campaign", "cruise_mean_jump", "--runs", "2", "--arduplane", "x"], "--arduplane", "--autopilot"),
    "--mttr without --mtbf": (["campaign", "monitor_comparison", "--runs", "2", "--model-only", "--mttr", "5"], "--mttr", "--mtbf"),
    "--autopilot with --model-only": (["campaign", "ardupilot_runway", "--runs", "2", "--model-only", "--autopilot", "ardupilot",
                                       "--arduplane", "/bin/true"], "--autopilot", "--model-only"),
    "a threshold out of its monitor's range": (["monitor", "--monitor", "imm", "--mavlink", "udpin:127.0.0.1:1", "--scenario",
                                                "monitor_comparison", "--threshold", "2"], "--threshold", "2"),
    "a monitor with neither input": (["monitor", "--monitor", "imm"], "run folder", "--mavlink"),
    "a live monitor without its scenario": (["monitor", "--monitor", "imm", "--mavlink", "udpin:127.0.0.1:1"], "--mavlink", "--scenario"),
    "--alarms with --autopilot": (["score", "runs/x", "--autopilot", "--alarms", "a.csv"], "--autopilot", "--alarms"),
    "--free-run without HIL": (["run", "--free-run"], "--free-run", "--hil"),
    "a rate above the receiver's": (["run", "--rate", "GPS_RAW_INT=1000"], "--rate", "1000"),
    "--mission without the binary": (["ardupilot", "--mission", "box.waypoints"], "--mission", "--arduplane"),
    "runs 0": (["campaign", "cruise_mean_jump", "--runs", "0"], "--runs", "'0'"),
    "a negative seed": (["run", "--seed", "-3"], "--seed", "'-3'"),
    "an unknown command": (["fly"], "COMMAND", "'fly'"),
    "an unknown message": (["run", "--rate", "GPS_RAW=5"], "--rate", "'GPS_RAW=5'"),
    "a negative rate": (["run", "--rate", "GPS_RAW_INT=-1"], "--rate", "'GPS_RAW_INT=-1'"),
    "not a connection string": (["run", "--mavlink", "bogus:1"], "--mavlink", "bogus:1"),
    "a HIL link that is no connection string": (["run", "--hil", "bogus:1"], "--hil", "bogus:1"),
    "udpout without a host": (["ardupilot", "--mavlink", "udpout::14550"], "--mavlink", "udpout::14550"),
    "a factor of 0": (["run", "--realtime", "0"], "--realtime", "'0'"),
    "an empty run folder": (["run", "--out", ""], "--out", "''"),
    "an unknown profile": (["run", "--profile", "nope"], "--profile", "'nope'"),
    "a port out of range": (["ardupilot", "--listen", "127.0.0.1:70000"], "--listen", "70000"),
    "an instance out of range": (["px4", "--instance", "300"], "--instance", "'300'"),
    "a negative grace": (["score", "runs/x", "--grace", "-1"], "--grace", "'-1'"),
    "a settle of nan": (["monitor", "runs/x", "--monitor", "chi2", "--settle", "nan"], "--settle", "'nan'"),
    "a window of 0": (["campaign", "cruise_mean_jump", "--runs", "2", "--window-s", "0"], "--window-s", "'0'"),
    "an infinite drift": (["campaign", "cruise_mean_jump", "--runs", "2", "--drift", "inf"], "--drift", "'inf'"),
    "a negative mtbf": (["monitor", "runs/x", "--monitor", "imm", "--mtbf", "-1"], "--mtbf", "'-1'"),
    "a negative jump": (["monitor", "runs/x", "--monitor", "imm", "--jump-std", "-1"], "--jump-std", "'-1'"),
    "a negative false-alarm rate": (["campaign", "cruise_mean_jump", "--runs", "2", "--far", "-1"], "--far", "'-1'"),
    "no workers": (["regress", "suite.toml", "--workers", "0"], "--workers", "'0'"),
    "a missing required option": (["compare", "runs/x"], "--out", "required"),
    "a value with a newline": (["run", "--seed", "1\n2"], "--seed", "'1\\n2'"),
}


@pytest.mark.parametrize("name", sorted(USAGE_ERRORS))
def test_a_bad_option_value_is_a_usage_error_in_one_line(name, tmp_path, monkeypatch, capsys):
    argv, option, value = USAGE_ERRORS[name]
    monkeypatch.chdir(tmp_path)  # nothing of the checkout's, and nothing written into it if a check were missed
    monkeypatch.delenv("JSBNAV_ARDUPLANE", raising=False)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jsbnav") and "Traceback" not in err, err
    assert option in err and value in err, err


def test_python_dash_m_runs_the_default_scenario_in_a_real_process(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, "-m", "jsbnav", "run", "--out", str(tmp_path / "d"), "--no-plot"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "cruise_mean_jump: 3001 samples over 300.0 s" in done.stdout
    assert "1 failure(s), 60.0 s failed" in done.stdout


CRUISE = str(SCENARIOS / "scripts" / "c172x_cruise_box.xml")
BAD_SCENARIOS = {
    "tiny receiver rate": (MINIMAL.replace("duration_s = 20.0", "duration_s = 20.0\nreceiver_rate_hz = 1e-308"), "FDM steps"),
    "rate off the FDM grid": (MINIMAL.replace("duration_s = 20.0", "duration_s = 20.0\nreceiver_rate_hz = 7.0"), "whole number"),
    "denormal dwell time": (MINIMAL.replace("std_mps = [0.1]", "std_mps = [0.1, 0.2]\nmean_dwell_s = [5e-324, 1.0]"), "too short"),
    "tiny dwell times": (MINIMAL.replace("std_mps = [0.1]", "std_mps = [0.1, 0.2]\nmean_dwell_s = [1e-160, 1e-160]"), "too short"),
    "infinite variance": (MINIMAL.replace("std_mps = [0.1]", "std_mps = [1e200]"), "sns.ground_speed.variance.std_mps entry 0 must be a finite variance"),
    "NUL in the run folder": (MINIMAL + '\n[output]\ndir = "a\\u0000b"\n', "must not contain a NUL"),
    "a path as the name": ('[scenario]\nname = "../../x"\n' + MINIMAL, "scenario.name must be a plain name"),
    "nested too deeply": ("x = " + "[" * 100000 + "]" * 100000 + "\n", "nested too deeply"),
    "a key with a newline": (MINIMAL + '\n"evil\\nsecond" = 1\n', "'evil\\nsecond'"),
    "unknown user's home": (MINIMAL.replace(CRUISE, "~nonexistentuser/x.xml"), "not found"),
    "a typo gets a hint": (MINIMAL.replace("duration_s", "duraton_s"), "(did you mean flight.duration_s?)"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCENARIOS))
def test_bad_scenarios_give_one_line_and_exit_1_never_a_traceback(name, write_scenario, capsys):
    text, fragment = BAD_SCENARIOS[name]
    path = write_scenario(text)
    for command in ("validate", "run"):
        assert main([command, str(path), "--out", str(path.parent / "r")] if command == "run" else [command, str(path)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("jsbnav: ") and fragment in err, err


BAD_SCRIPTS = {
    "zero dt": ('<run start="0.0" end="20" dt="0">', "<run dt=...> must be > 0 s"),
    "negative dt": ('<run start="0.0" end="20" dt="-0.01">', "<run dt=...> must be > 0 s"),
    "late start": ('<run start="5.0" end="20" dt="0.00833333333333333333">', "<run start=...> must be 0"),
    "runaway dt": ('<run start="0.0" end="20" dt="1e-9">', "<run dt=...> must be >= 1e-05 s (an FDM rate of at most 100000 Hz)"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCRIPTS))
def test_bad_scripts_are_caught_at_load_time(name, tmp_path, write_scenario, capsys):
    run_tag, fragment = BAD_SCRIPTS[name]
    script = tmp_path / "s.xml"
    script.write_text(f'<runscript name="x"><use aircraft="c172x" initialize="reset01"/>{run_tag}</run></runscript>')
    path = write_scenario(MINIMAL.replace(CRUISE, str(script)))
    assert main(["validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err


def test_a_jsbsim_exception_mid_flight_is_one_line_and_keeps_the_rows(tmp_path, write_scenario, capsys):
    script = tmp_path / "s.xml"
    script.write_text(
        '<runscript name="x"><use aircraft="c172x" initialize="reset01"/>'
        '<run start="0.0" end="20" dt="0.00833333333333333333"><event name="bad">'
        "<condition> nonsense/prop ge 0.0 </condition>"
        '<set name="fcs/throttle-cmd-norm" value="1"/></event></run></runscript>'
    )
    path = write_scenario(MINIMAL.replace(CRUISE, str(script)))
    assert main(["run", str(path), "--out", str(tmp_path / "r"), "--no-plot"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "JSBSim failed at t = 0.100 s" in err and "nonsense/prop does not exist" in err, err
    import json

    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["ground_truth"]["samples"] == 1


def test_an_unplottable_run_still_writes_its_summary(tmp_path, write_scenario, capsys):
    # The largest jumps a scenario may give (1e308 is refused now: test_nonsense_that_was_accepted_without_a_word_is_refused).
    text = MINIMAL + "\n[sns.ground_speed.failure]\ntransition_matrix = [[0.5, 0.5], [0.5, 0.5]]\njump_std_mps = 1e4\n"
    path = write_scenario(text)
    assert main(["run", str(path), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    err = capsys.readouterr().err
    import json

    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "completed"
    if summary["files"]["plot"] is None:  # matplotlib gave up on the data: said once, not fatal
        assert err.count("\n") == 1 and "no plot" in err and "plot_error" in summary["files"]


def test_validate_reports_a_reducible_failure_chain_with_its_initial_distribution(write_scenario, capsys):
    text = MINIMAL + "\n[sns.ground_speed.failure]\ntransition_matrix = [[1.0, 0.0], [0.0, 1.0]]\ninitial_distribution = [0.5, 0.5]\njump_std_mps = 1.0\n"
    assert main(["validate", str(write_scenario(text))]) == 0
    assert "P(failed) = set by its initial distribution" in capsys.readouterr().out


def test_the_table_is_the_same_in_another_process_with_another_hash_seed(tmp_path):
    tables = []
    for hash_seed in ("1", "2"):
        env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONHASHSEED=hash_seed)
        out = tmp_path / hash_seed
        done = subprocess.run([sys.executable, "-m", "jsbnav", "run", str(SCENARIOS / "climb_variance_switching.toml"),
                               "--out", str(out), "--no-plot", "--quiet"], capture_output=True, text=True, env=env, timeout=120)
        assert done.returncode == 0, done.stderr
        tables.append((out / "samples.csv").read_bytes())
    assert tables[0] == tables[1]


def test_output_into_a_closed_pipe_is_not_a_traceback():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "list"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # like `jsbnav list | head -0`: closed long before jsbnav has imported and writes
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=30) == 0 and "Traceback" not in err, err


def test_validate_refuses_what_run_would_refuse(tmp_path, write_scenario, capsys):
    (tmp_path / "a_file").write_text("x")
    broken_ic = tmp_path / "broken_ic.xml"
    broken_ic.write_text((SCENARIOS / "scripts" / "c172x_cruise_box.xml").read_text().replace('initialize="reset01"', 'initialize="no_such_ic"'))
    (tmp_path / "controls.toml").write_text("[[hil_actuator\n")
    cases = {
        "output dir a file": (MINIMAL + f'[output]\ndir = "{tmp_path / "a_file"}"\n', "it is a file"),
        "output dir under a file": (MINIMAL + f'[output]\ndir = "{tmp_path / "a_file" / "run"}"\n', "a_file' is a file"),
        "udpout without host": (MINIMAL + '[mavlink]\noutputs = ["udpout::14550"]\n', "udpout needs the HOST"),
        "port 0": (MINIMAL + '[mavlink]\noutputs = ["tcp:127.0.0.1:0"]\n', "expected HOST:PORT"),
        "bogus scheme": (MINIMAL + '[mavlink]\noutputs = ["http://127.0.0.1:80"]\n', "not a connection string"),
        "IPv6 without brackets": (MINIMAL + '[mavlink]\noutputs = ["udpout:::1:14550"]\n', "an IPv6 address goes in brackets"),
        "IPv6 not an address": (MINIMAL + '[mavlink]\noutputs = ["udpout:[::g]:14550"]\n', "[::g] is not an IPv6 address"),
        "unknown property": (MINIMAL.replace("duration_s = 20.0", 'duration_s = 20.0\n[flight.properties]\n"fcs/no-such" = 1.0'),
                             "has no JSBSim property 'fcs/no-such'"),
        "broken initialize": (MINIMAL.replace(str(SCENARIOS / "scripts" / "c172x_cruise_box.xml"), str(broken_ic)), "JSBSim could not load it"),
        "controls not TOML": ((SCENARIOS / "hil_px4_cruise.toml").read_text().replace('"scripts/', f'"{SCENARIOS}/scripts/')
                              .replace("[hil]\n", f'[hil]\ncontrols = "{tmp_path / "controls.toml"}"\n'), "controls.toml"),
    }
    for name, (text, fragment) in cases.items():
        path = write_scenario(text, f"{name.replace(' ', '_')}.toml")
        assert main(["validate", str(path)]) == 1, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and fragment in err and "Traceback" not in err, (name, err)


def test_a_bundled_scenario_is_found_by_the_name_jsbnav_list_shows(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # outside scenarios/
    assert main(["validate", "cruise_mean_jump.toml", "monitor_comparison"]) == 0, capsys.readouterr().err
    assert capsys.readouterr().out.count(f"ok: {SCENARIOS}") == 2
    (tmp_path / "cruise_mean_jump.toml").write_text("[flight\n")  # a file of that name here is the one meant
    assert main(["validate", "cruise_mean_jump.toml"]) == 1
    assert main(["validate", "no_such_scenario"]) == 1 and "no_such_scenario: scenario file not found" in capsys.readouterr().err


@pytest.mark.parametrize("argv, fragment", [
    (["monitor", "--mavlink", "udpin:127.0.0.1:1", "--monitor", "imm", "--idle-s", "-1"], "--idle-s: must be a number > 0"),
    (["monitor", "--mavlink", "udpin:127.0.0.1:1", "--monitor", "imm", "--idle-s", "nan"], "--idle-s: must be a number > 0"),
])
def test_a_monitor_that_would_never_stop_is_a_usage_error(argv, fragment, capsys):
    assert main(argv) == 2 and fragment in capsys.readouterr().err


def test_what_is_physically_meaningless_is_refused_with_its_bound(write_scenario, capsys):
    cases = {
        "duration past the script": (MINIMAL.replace("duration_s = 20.0", "duration_s = 1e9"), "flight.duration_s = 1e+09 s is past the end of c172x_cruise_box.xml (3600 s)"),
        "one sample": (MINIMAL.replace("duration_s = 20.0", "duration_s = 20.0\nreceiver_rate_hz = 0.01"),
                       "a receiver period of 100 s is longer than the flight (20 s)"),
    }
    for name, (text, fragment) in cases.items():
        assert main(["validate", str(write_scenario(text, f"{name.replace(' ', '_')}.toml"))]) == 1, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and fragment in err, (name, err)
    assert main(["campaign", str(write_scenario(MINIMAL)), "--runs", "1000000000", "--model-only"]) == 2
    assert "--runs must be an integer in 1..1000000" in capsys.readouterr().err


def test_nonsense_that_was_accepted_without_a_word_is_refused(write_scenario, capsys):
    cases = {
        "newline in name": ('[scenario]\nname = "a\\nb"\n' + MINIMAL, "scenario.name must be a plain name"),
        "huge description": (f'[scenario]\ndescription = "{"x" * 10_001}"\n' + MINIMAL, "scenario.description must be at most 10000 characters"),
        "jump 1e308": (MINIMAL + "[[sns.ground_speed.scheduled_failure]]\nstart_s = 1.0\nend_s = 2.0\njump_mps = 1e308\n",
                       "sns.ground_speed.scheduled_failure.jump_mps must be within +-10000"),
        "initial error 1e300": (MINIMAL.replace("tau_s = 20.0", "tau_s = 20.0\ninitial_error_mps = 1e300"),
                                "sns.ground_speed.initial_error_mps must be within +-10000"),
        "jump std 1e308": (MINIMAL + "[sns.ground_speed.failure]\nmean_time_between_failures_s = 60.0\nmean_time_to_recover_s = 5.0\n"
                           "jump_std_mps = 1e308\n", "sns.ground_speed.failure.jump_std_mps must be <= 10000"),
    }
    for name, (text, fragment) in cases.items():
        assert main(["validate", str(write_scenario(text, f"{name.replace(' ', '_')}.toml"))]) == 1, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and fragment in err, (name, err)


# Every command that takes a SCENARIO -> its argv for one, and where the parsed arguments hold it
SCENARIO_COMMANDS = {
    "run": (lambda name: ["run", name], lambda args: args.scenario),
    "ardupilot": (lambda name: ["ardupilot", name], lambda args: args.scenario),
    "px4": (lambda name: ["px4", name], lambda args: args.scenario),
    "validate": (lambda name: ["validate", name], lambda args: args.scenarios[0]),
    "monitor --scenario": (lambda name: ["monitor", "--monitor", "imm", "--mavlink", "udpin:127.0.0.1:1", "--scenario", name],
                           lambda args: args.scenario),
    "campaign": (lambda name: ["campaign", name, "--runs", "1"], lambda args: args.scenario),
}
SUITE = """[suite]\nname = "s"\n[[case]]\nname = "c"\nscenario = "{}"\n[[case.expect]]\nkind = "true_speed"
value_mps = 50.0\ntolerance_mps = 100.0\n"""


@pytest.mark.parametrize("command", [*SCENARIO_COMMANDS, "regress (a suite's scenario key)"])
def test_every_command_finds_a_bundled_scenario_by_name_and_a_file_of_that_name_here_wins(command, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout

    def resolved(name: str):
        if command.startswith("regress"):
            suite = tmp_path / "suite.toml"
            suite.write_text(SUITE.format(name))
            return load_suite(suite).cases[0].config.scenario_path
        argv, scenario_of = SCENARIO_COMMANDS[command]
        return scenario_of(cli._parser().parse_args(argv(name)))

    for name in ("px4_runway", "px4_runway.toml"):
        assert resolved(name) == BUNDLED_SCENARIOS_DIR / "px4_runway.toml", name
    (tmp_path / "px4_runway.toml").write_text((BUNDLED_SCENARIOS_DIR / "px4_runway.toml").read_text()
                                              .replace('"scripts/', f'"{BUNDLED_SCENARIOS_DIR}/scripts/'))
    assert (tmp_path / resolved("px4_runway.toml")).resolve() == tmp_path / "px4_runway.toml"


def test_a_missing_mission_or_parameter_file_is_named_by_list_and_validate(tmp_path, monkeypatch, capsys):
    (tmp_path / "scripts").symlink_to(BUNDLED_SCENARIOS_DIR / "scripts")
    (tmp_path / "no_mission.toml").write_text((BUNDLED_SCENARIOS_DIR / "ardupilot_runway.toml").read_text()
                                              .replace('"ardupilot_box.waypoints"', '"gone.waypoints"'))
    (tmp_path / "no_params.toml").write_text((BUNDLED_SCENARIOS_DIR / "px4_runway.toml").read_text()
                                             .replace("\n[px4]", '\n[px4]\nparams = "gone.params"\n', 1))
    assert main(["validate", str(tmp_path / "no_mission.toml"), str(tmp_path / "no_params.toml")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert "ardupilot.mission: no mission file" in err[0] and err[0].endswith(f"{tmp_path / 'gone.waypoints'}"), err
    assert "px4.params: no PX4 parameter file" in err[1] and "gone.params" in err[1], err
    monkeypatch.setattr(cli, "BUNDLED_SCENARIOS_DIR", tmp_path)  # as if the package shipped these two
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "no_mission.toml" in out and f"INVALID: {tmp_path / 'no_mission.toml'}: ardupilot.mission: no mission file" in out
    assert "gone.waypoints" in out and "gone.params" in out
