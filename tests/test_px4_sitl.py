"""PX4 SITL flies jsbnav, for real: the binary from $JSBNAV_PX4 (CI: ../shared/sitl/px4-sitl.tar.gz),
started, flown and stopped by jsbnav (jsbnav.autopilots.px4_sitl), everything asserted from PX4's
own telemetry in the run's telemetry.tlog and from the samples table.

One flight is shared by the assertions (scenarios/px4_runway.toml, shortened): PX4 boots, takes
the c172x parameters and a mission, arms, takes off from the runway in Takeoff mode, climbs to
MIS_TAKEOFF_ALT and flies three waypoints in Mission mode; a +3 m/s jump of the GNSS ground
speed's mean over [JUMP_START_S, JUMP_END_S).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from jsbnav.autopilots.px4_sitl import load_px4_params
from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_px4

from .helpers import REPO, px4_links_and_logger, px4_runway, px4_tlog

DURATION_S = 125.0
JUMP_START_S, JUMP_END_S, JUMP_MPS = 60.0, 85.0, 3.0
WAYPOINTS_NE_M = [[1200.0, 0.0], [1200.0, 700.0], [400.0, 700.0]]  # shorter legs than the bundled scenario's
PARAMS = dict(load_px4_params(REPO / "aircraft_configs" / "c172x_gnss" / "px4.params"))
FW_R_LIM_DEG = PARAMS["FW_R_LIM"]  # PX4's roll limit, from px4.params


def px4_scenario(tmp_path: Path, duration_s: float = DURATION_S) -> Path:
    text = px4_runway(duration_s)
    text = re.sub(r"start_s = [0-9.]+", f"start_s = {JUMP_START_S}", text)
    text = re.sub(r"end_s = [0-9.]+", f"end_s = {JUMP_END_S}", text)
    text = re.sub(r"waypoints_ne_m = .*", f"waypoints_ne_m = {WAYPOINTS_NE_M}", text)
    path = tmp_path / "px4_test.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def flight(px4_binary, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4")
    started = time.monotonic()
    result = fly_px4(load_scenario(px4_scenario(tmp)), tmp / "run", binary=px4_binary, plot=False)
    wall_s = time.monotonic() - started
    msgs = px4_tlog(result.run_dir / "telemetry.tlog")
    px4_id = result.summary["px4"]["system_id"]
    own = {k: [m for m in v if m.get_srcSystem() == px4_id and m.get_srcComponent() == 1] for k, v in msgs.items()}
    return result, own, read_samples(result.samples_path), wall_s


@pytest.mark.slow  # the flight
def test_px4_armed_took_off_and_climbed_to_the_takeoff_altitude(flight):
    result, own, cols, wall_s = flight
    s = result.summary
    assert s["status"] == "completed", s["error"]
    p = s["px4"]
    assert p["params_read_back"] == pytest.approx(p["params_wanted"], rel=1e-6)  # PX4 took every parameter
    armed = [m for m in own["HEARTBEAT"] if m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED]
    assert armed and p["armed_at_s"] is not None and p["armed_at_end"]
    assert any("Takeoff detected" in t["text"] for t in p["statustext"])
    # PX4's own altitude above home (GLOBAL_POSITION_INT.relative_alt, mm) once the climb is over:
    # within 15 m of MIS_TAKEOFF_ALT, the mission's altitude too (Takeoff mode climbs to it, TECS holds
    # it in the mission's legs and turns; measured 35.5-42.5 m).
    target_m = PARAMS["MIS_TAKEOFF_ALT"]
    level = np.array([m.relative_alt / 1000.0 for m in own["GLOBAL_POSITION_INT"] if 45.0 <= m._t < DURATION_S])
    assert level.size > 100
    assert np.all(np.abs(level - target_m) < 15.0), (level.min(), level.max())
    t, alt = np.asarray(cols["time_s"]), np.asarray(cols["true_altitude_msl_m"])
    assert alt[t >= 45.0].min() > alt[0] + 25.0  # the truth climbed too: JSBSim's c172x is in the air
    assert s["driver"]["lockstep_started_at_s"] is not None
    # at the bundled scenarios' rate (README "Flying PX4 SITL"): a HIL_SENSOR every 100 Hz FDM step
    assert (s["driver"]["sensor_rate_hz"], s["driver"]["fdm_steps_per_frame"]) == (100.0, 1)


@pytest.mark.slow  # the flight
def test_px4_passed_its_waypoints(flight):
    result, own, cols, _ = flight
    reached = sorted({m.seq: m._t for m in own.get("MISSION_ITEM_REACHED", [])}.items())
    assert [seq for seq, _ in reached] == list(range(len(WAYPOINTS_NE_M)))  # PX4 says so, each in turn
    assert all(a[1] < b[1] for a, b in zip(reached, reached[1:]))
    assert result.summary["px4"]["mission_started_at_s"] is not None
    # and the truth went there: JSBSim's track within 20 m of each waypoint (PX4's NPFG flies the
    # legs through them; NAV_ACC_RAD 10 m in airframe 1030)
    lat, lon = np.asarray(cols["true_latitude_deg"]), np.asarray(cols["true_longitude_deg"])
    north = np.radians(lat - lat[0]) * 6378137.0
    east = np.radians(lon - lon[0]) * 6378137.0 * math.cos(math.radians(lat[0]))
    for n, e in WAYPOINTS_NE_M:
        assert np.hypot(north - n, east - e).min() < 20.0, (n, e)


@pytest.mark.slow  # the flight
def test_px4_held_its_bank_limit(flight):
    _, own, _, _ = flight
    roll_deg = np.degrees([abs(m.roll) for m in own["ATTITUDE"]])
    assert roll_deg.size > 500
    # PX4 limits its roll setpoint to FW_R_LIM (35 deg in px4.params); its attitude loop, airframe
    # 1030's tuned for a small plane, lets the c172x overbank it by a few degrees in the mission's
    # turns (measured: peak 41.5 deg, 95th percentile 38.6). With 1030's own FW_R_LIM 50 and FW_RR_P
    # 0.3 it reached 59 deg (95th percentile 56): that fails here.
    assert roll_deg.max() < FW_R_LIM_DEG + 10.0
    assert np.percentile(roll_deg, 95) < FW_R_LIM_DEG + 5.0


@pytest.mark.slow  # the flight
def test_px4_ran_its_ground_station_link_only_and_no_logger(flight):
    """The defaults (px4.ulog = false, gcs_link_only = true): PX4's onboard, payload and gimbal
    MAVLink links and its ULog logger cost it CPU every lockstep frame and serve no one here; PX4
    started neither, and the flight above had all it needs from the one link."""
    result, _, _, _ = flight
    proc = result.summary["px4_process"]
    assert proc["ulog"] is False and proc["gcs_link_only"] is True
    (links, ulog) = px4_links_and_logger(result.run_dir)
    assert len(links) == 1 and links[0][0] == "Normal" and not ulog
    # on jsbnav's pseudo-terminal (px4_sitl.GCS_PTY_RC), not on UDP 18570 + N: PX4 listens on no port for it
    assert str(links[0][1]).startswith("/dev/pts/"), links
    assert result.summary["px4"]["gcs_url"] == f"pty:{result.run_dir / 'px4' / 'gcs'}"


@pytest.mark.slow  # the flight
def test_px4s_gps_speed_is_the_tables_measured_speed(flight):
    _, own, cols, _ = flight
    t = np.asarray(cols["time_s"])
    sent = np.round(np.maximum(np.asarray(cols["measured_ground_speed_mps"]), 0.0) * 100.0) / 100.0  # HIL_GPS.vel, cm/s
    gps = [m for m in own["GPS_RAW_INT"] if m.fix_type >= 3]
    assert len(gps) > 200
    # GPS_RAW_INT.time_usec is PX4's clock when the fix arrived: HIL_SENSOR's, boot 1 s before t = 0,
    # one frame before the sample's time (the fix goes out with the next frame).
    k = np.clip(np.round(np.array([m.time_usec / 1e6 - 1.0 for m in gps]) * 10.0).astype(int), 0, len(t) - 1)
    received = np.array([m.vel / 100.0 for m in gps])
    # Equal to the cm/s, except that PX4 truncates when it turns its float m/s back into cm/s for
    # GPS_RAW_INT (30.52 m/s -> 3051.9999 -> 3051): its value is the same or 0.01 m/s below, never above.
    diff = received - sent[k]
    assert diff.max() <= 1e-9 and diff.min() >= -0.01 - 1e-9
    assert np.mean(diff == 0.0) > 0.5


@pytest.mark.slow  # the flight
def test_during_the_jump_px4_rejects_gnss_velocity_while_the_truth_is_untouched(flight):
    _, own, cols, _ = flight
    status = own["ESTIMATOR_STATUS"]
    before = [m.vel_ratio for m in status if JUMP_START_S - 15.0 <= m._t < JUMP_START_S]
    during = [m.vel_ratio for m in status if JUMP_START_S + 2.0 <= m._t < JUMP_END_S]
    assert len(before) > 50 and len(during) > 50
    assert max(before) < 1.0  # EKF2 fused GNSS velocity before the jump
    assert np.median(during) > 1.0  # and rejected it during the jump: its test ratio above 1
    t = np.asarray(cols["time_s"])
    true = np.asarray(cols["true_ground_speed_mps"])
    err = np.asarray(cols["error_mps"])
    in_jump = (t >= JUMP_START_S) & (t < JUMP_END_S)
    assert err[in_jump].mean() == pytest.approx(JUMP_MPS, abs=0.3)  # the table's ground truth: the fault
    assert np.all(np.asarray(cols["failure_indicator"])[in_jump] == 1)
    # the aircraft flies on: PX4 holds its airspeed, FW_AIRSPD_TRIM, and without wind the true ground
    # speed is the airspeed; the turns move it by about 1 m/s, the fault's 3 m/s shows in the fix only
    assert abs(true[in_jump].mean() - PARAMS["FW_AIRSPD_TRIM"]) < 1.5
    measured = np.asarray(cols["measured_ground_speed_mps"])
    assert (measured - true)[in_jump].mean() == pytest.approx(JUMP_MPS, abs=0.3)


def test_ctrl_c_stops_jsbnav_and_the_px4_it_started(px4_binary, tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "px4", str(px4_scenario(tmp_path)), "--px4", str(px4_binary),
                             "--out", str(run), "--quiet", "--no-plot"], stderr=subprocess.PIPE, text=True, cwd=REPO)
    pid = None
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        lines.append(line)
        if pid is None and (m := re.search(r"\(pid (\d+)\)", line)):
            pid = int(m.group(1))
        if "PX4 armed" in line or not line:
            break
    assert pid is not None, lines
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert json.loads((run / "summary.json").read_text())["status"] == "interrupted"
    assert (run / "px4" / "px4.log").stat().st_size > 0  # PX4's output kept in the run folder


def _fake_px4(tmp_path: Path, body: str) -> Path:
    """A stand-in for a PX4 that crashes at start (the real one cannot be made to), with a ROMFS beside it."""
    root = tmp_path / "fake-px4"
    (root / "etc" / "init.d-posix").mkdir(parents=True)
    (root / "etc" / "init.d-posix" / "rcS").write_text("")
    (root / "bin").mkdir()
    binary = root / "bin" / "px4"
    binary.write_text(f"#!{sys.executable}\n{body}\n")
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    return binary


def test_a_px4_that_crashes_is_one_line_with_its_exit_status_and_its_output_kept(tmp_path):
    binary = _fake_px4(tmp_path, "import sys\nprint('INFO  [px4] starting', flush=True)\nprint('ERROR [px4] boom')\nsys.exit(3)")
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "jsbnav", "px4", str(px4_scenario(tmp_path, 20.0)), "--px4", str(binary),
                          "--out", str(run), "--quiet", "--no-plot"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert str(binary) in last and "exit status 3" in last and "ERROR [px4] boom" in last
    assert "ERROR [px4] boom" in (run / "px4" / "px4.log").read_text()
    assert json.loads((run / "summary.json").read_text())["status"] == "failed"


def test_a_missing_px4_binary_is_one_line(tmp_path):
    env = {**os.environ, "JSBNAV_PX4": str(tmp_path / "nowhere" / "px4")}
    out = subprocess.run([sys.executable, "-m", "jsbnav", "px4", "--out", str(tmp_path / "run"), "--quiet"],
                         capture_output=True, text=True, timeout=60, cwd=REPO, env=env)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"jsbnav: {tmp_path / 'nowhere' / 'px4'}: no PX4 SITL binary there (from $JSBNAV_PX4)"


def test_px4_parameter_files_are_checked(tmp_path):
    bad = tmp_path / "bad.params"
    bad.write_text("FW_AIRSPD_MIN 27\nfw_thr_trim 0.6\n")
    with pytest.raises(Exception, match=r"bad.params:2: expected NAME VALUE"):
        load_px4_params(bad)
    bad.write_text("FW_AIRSPD_MIN 27\nFW_AIRSPD_MIN 28\n")
    with pytest.raises(Exception, match=r"bad.params:2: FW_AIRSPD_MIN is set twice"):
        load_px4_params(bad)
    bad.write_text("FW_AIRSPD_MIN fast\n")
    with pytest.raises(Exception, match=r"FW_AIRSPD_MIN's value must be a finite number, got 'fast'"):
        load_px4_params(bad)
    assert math.isclose(PARAMS["FW_THR_TRIM"], 0.65)


@pytest.mark.parametrize(("table", "message"), [
    ("waypoints_ne_m = [[100.0, 0.0, 5.0]]", r"px4.waypoints_ne_m\[0\] must be \[north_m, east_m\] within 100 km of the start"),
    ("waypoints_ne_m = [[1e6, 0.0]]", r"px4.waypoints_ne_m\[0\] must be \[north_m, east_m\] within 100 km"),
    ('params = "nowhere.params"', r"px4.params: no PX4 parameter file"),
    ("takeoff = false\nwaypoints_ne_m = [[100.0, 0.0]]", r"px4.waypoints_ne_m needs px4.takeoff = true"),
    ("ready_timeout_s = 0", r"px4.ready_timeout_s must be > 0"),
    ("ulog = 1", r"px4.ulog must be true or false, got 1"),
    ('gcs_link_only = "yes"', r"px4.gcs_link_only must be true or false, got 'yes'"),
    ("mission_alt_m = 40", r"unknown key px4.mission_alt_m \(did you mean px4.mission_altitude_m\?\)"),
])
def test_a_bad_px4_table_is_a_clear_error(tmp_path, table, message):
    from jsbnav.errors import ScenarioError

    text = px4_scenario(tmp_path).read_text()
    text = text[: text.index("[px4]")] + "[px4]\n" + table + "\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_a_px4_without_its_romfs_is_one_line(tmp_path):
    binary = _fake_px4(tmp_path, "pass")
    (binary.parent.parent / "etc" / "init.d-posix" / "rcS").unlink()
    out = subprocess.run([sys.executable, "-m", "jsbnav", "px4", str(px4_scenario(tmp_path, 20.0)), "--px4", str(binary),
                          "--out", str(tmp_path / "run"), "--quiet"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines()[-1] == (
        f"jsbnav: {binary.parent.parent / 'etc'}: no PX4 ROMFS there (init.d-posix/rcS); give it with $JSBNAV_PX4_ROMFS or --px4-romfs")


@pytest.mark.parametrize(("require", "outcome"), [("1", "1 error"), ("", "1 skipped")])
def test_without_jsbnav_px4_the_flights_skip_or_fail_in_ci(tmp_path, require, outcome):
    """CI (JSBNAV_REQUIRE_SITL=1) must never pass a PX4 test by skipping it."""
    env = {k: v for k, v in os.environ.items() if k not in ("JSBNAV_PX4", "JSBNAV_REQUIRE_SITL")}
    env["COLUMNS"] = "400"  # the summary line whole
    if require:
        env["JSBNAV_REQUIRE_SITL"] = require
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--basetemp={tmp_path / 'pt'}",
                          "-rsE", "tests/test_px4_sitl.py::test_px4_held_its_bank_limit"],
                         capture_output=True, text=True, timeout=120, cwd=REPO, env=env)
    assert outcome in out.stdout, out.stdout[-2000:]
    assert "$JSBNAV_PX4 is not set: no PX4 SITL binary to test against" in out.stdout
