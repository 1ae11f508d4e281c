"""The real ArduPlane SITL ($JSBNAV_ARDUPLANE; CI: ../shared/sitl/arduplane) flown by ``jsbnav ardupilot``:
started, given a mission, armed, flown on jsbnav's fault-aware GPS, stopped. Everything asserted
comes from ArduPilot's own telemetry in the run's telemetry.tlog (system 1, component 1), set
against the run's samples table."""

from __future__ import annotations

import bisect
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from jsbnav.autopilots.arduplane import read_waypoints
from jsbnav.cli import main
from jsbnav.errors import JsbnavError
from jsbnav.records.table import read_samples

from .helpers import ARDUPLANE_BOX_MISSION, arduPilot_messages, arduplane_runway, processes_working_in

ROLL_LIMIT_DEG = 30.0  # aircraft_configs/c172x_gnss/ardupilot.parm
JUMP_MPS, JUMP_START_S, JUMP_END_S = 3.0, 165.0, 180.0
DURATION_S = 185.0

SCENARIO = arduplane_runway("arduplane_box", DURATION_S, f"""
[[sns.ground_speed.scheduled_failure]]
start_s = {JUMP_START_S}
end_s = {JUMP_END_S}
jump_mps = {JUMP_MPS}
""")


@pytest.fixture(scope="module")
def flight(arduplane_binary, tmp_path_factory):
    folder = tmp_path_factory.mktemp("arduplane")
    (folder / "box.waypoints").write_text(ARDUPLANE_BOX_MISSION)
    (folder / "box.toml").write_text(SCENARIO)
    code = main(["ardupilot", str(folder / "box.toml"), "--arduplane", str(arduplane_binary), "--mission",
                 str(folder / "box.waypoints"), "--out", str(folder / "run"), "--no-plot", "--quiet"])
    run = folder / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0, summary["error"]
    return run, summary, arduPilot_messages(run / "telemetry.tlog"), read_samples(run / "samples.csv")


@pytest.mark.slow  # the flight
def test_jsbnav_starts_and_stops_arduplane_and_keeps_its_logs(flight):
    run, summary, _, cols = flight
    assert summary["status"] == "completed" and cols["time_s"][-1] == pytest.approx(DURATION_S)
    ap = summary["driver"]["arduplane"]
    assert ap["exit_code"] is not None  # stopped at the end
    assert ap["dataflash_logs"] and all((run / p).stat().st_size > 0 for p in ap["dataflash_logs"])
    assert [e["event"] for e in ap["ground_station"]] == ["uploaded the mission (6 items)", "armed in AUTO: ArduPilot flies the mission"]
    d = summary["driver"]
    assert d["lost_frames"] == 0 and d["restarts"] == [] and set(d["frame_rates_hz"]) >= {"400"}
    # The ground truth stayed off ArduPilot's port, and is in the log.
    assert summary["mavlink"]["ground_truth_on_links"] is False and summary["mavlink"]["sent"]["NAMED_VALUE_FLOAT"] > 0


@pytest.mark.slow  # the flight
def test_arduplane_uses_jsbnavs_gps_arms_and_flies_the_mission(flight):
    _, _, msgs, _ = flight
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert "GPS 1: detected MAV" in texts and "EKF3 IMU0 is using GPS" in texts
    armed = [m.t for m in msgs if m.get_type() == "HEARTBEAT" and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED]
    assert armed and armed[0] < 60.0
    assert max(m.relative_alt for m in msgs if m.get_type() == "GLOBAL_POSITION_INT") > 80_000  # mm: took off
    reached = [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached[:3] == [1, 2, 3]  # the takeoff, the north corner, the east corner


@pytest.mark.slow  # the flight
def test_the_tune_holds_its_bank_limit_and_its_altitude(flight):
    _, _, msgs, _ = flight
    rolls = [(m.t, math.degrees(m.roll)) for m in msgs if m.get_type() == "ATTITUDE"]
    assert len(rolls) > 5 * DURATION_S  # ATTITUDE at 10 Hz (MAV2_EXTRA1 / SR1_EXTRA1)
    assert max(abs(r) for _, r in rolls) <= ROLL_LIMIT_DEG + 5.0
    first_turn_done = [m.t for m in msgs if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2][0] + 20.0
    errors = [m.alt_error for m in msgs if m.get_type() == "NAV_CONTROLLER_OUTPUT" and m.t >= first_turn_done]
    assert len(errors) > 50 and max(abs(e) for e in errors) <= 15.0
    # No sustained roll oscillation: once on the leg after the first turn, the wings stay near level
    # until the next turn.
    reached = {m.seq: m.t for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"}
    leg = [r for t, r in rolls if reached[2] + 30.0 <= t < reached[3]]
    assert len(leg) > 50 and max(abs(r) for r in leg) <= 10.0


@pytest.mark.slow  # the flight
def test_arduplanes_gps_is_jsbnavs_measured_speed_and_its_ekf_sees_the_jump(flight):
    _, _, msgs, cols = flight
    times, measured, true = cols["time_s"], cols["measured_ground_speed_mps"], cols["true_ground_speed_mps"]
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT" and m.fix_type >= 3]
    assert len(gps) > 5 * (DURATION_S - 30)  # GPS_RAW_INT at 10 Hz (MAV2_EXT_STAT / SR1_EXT_STAT)
    jumped = []
    for m in gps:
        # logged when jsbnav read it: ArduPilot's fix is one of the samples sent in the half second before
        k = bisect.bisect_right(times, m.t + 1e-6)
        candidates = [max(measured[j], 0.0) for j in range(max(0, k - 5), k)]
        # vel is uint16 cm/s, ArduPilot's float speed truncated: never more than 1 cm/s below
        assert min(abs(m.vel / 100.0 - w) for w in candidates) <= 0.0101, (m.t, m.vel, candidates)
        if JUMP_START_S + 0.5 <= m.t < JUMP_END_S:
            jumped.append(m.vel / 100.0 - true[k - 1])
    assert jumped and min(jumped) > JUMP_MPS - 0.5
    ekf = [(m.t, m.velocity_variance) for m in msgs if m.get_type() == "EKF_STATUS_REPORT"]
    before = sorted(v for t, v in ekf if JUMP_START_S - 10.0 <= t < JUMP_START_S)
    onset = [v for t, v in ekf if JUMP_START_S <= t < JUMP_START_S + 5.0]
    assert before and onset and max(onset) > 2.0 * before[len(before) // 2]  # the innovation test ratio jumps


def _process_in(folder: Path) -> int | None:
    """The pid of the process whose working directory is ``folder`` (the ArduPlane this test started)."""
    return next((pid for pid, cwd in processes_working_in(folder).items() if cwd == folder), None)


def test_a_missing_or_crashing_binary_is_one_line_and_the_rows_are_kept(tmp_path, capsys, arduplane_binary):
    assert main(["ardupilot", "--arduplane", str(tmp_path / "nothing"), "--out", str(tmp_path / "r0"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no ArduPlane SITL binary there" in err[0]
    # ArduPlane dying in the middle of the run (SIGKILL: what a crash looks like from outside).
    run = tmp_path / "r1"
    killed = []

    def kill_when_flying():
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not killed:
            log = run / "arduplane.log"
            if log.is_file() and "JSON received" in log.read_text(errors="replace"):
                pid = _process_in(run / "arduplane")
                if pid is not None:
                    time.sleep(1.0)
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.1)

    killer = threading.Thread(target=kill_when_flying)
    killer.start()
    try:
        code = main(["ardupilot", "--arduplane", str(arduplane_binary), "--out", str(run), "--quiet", "--no-plot"])
    finally:
        killed.append(None)
        killer.join()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and killed[0] is not None
    assert "the ArduPlane SITL ended (killed by SIGKILL) before the run did; its last output:" in err[-1], err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "failed" and "killed by SIGKILL" in summary["error"]
    assert len(read_samples(run / "samples.csv")["time_s"]) == summary["ground_truth"]["samples"] > 1


def test_a_mission_file_is_checked_line_by_line(tmp_path):
    path = tmp_path / "m.waypoints"
    path.write_text(ARDUPLANE_BOX_MISSION)
    assert [item.command for item in read_waypoints(path)] == [16, 22, 16, 16, 16, 177]
    path.write_text(ARDUPLANE_BOX_MISSION.replace("\t100\t1\n", "\tx\t1\n", 1))
    with pytest.raises(JsbnavError, match=r"m.waypoints:4: a field that is not a number"):
        read_waypoints(path)
    path.write_text("QGC WPL 100\n")
    with pytest.raises(JsbnavError, match="not a QGC WPL 110 mission"):
        read_waypoints(path)


def test_ctrl_c_stops_arduplane_and_keeps_the_rows(tmp_path, arduplane_binary):
    """`jsbnav ardupilot` in its own process with the bundled scenario (its mission flown), Ctrl-C
    once ArduPlane flies in lockstep: exit 130, the summary says so, no ArduPlane left behind."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "ardupilot", "--arduplane", str(arduplane_binary),
                             "--out", str(run), "--no-plot", "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        for line in proc.stderr:  # until ArduPlane has sent its first frame
            lines.append(line)
            if "ArduPilot connected" in line:
                break
        pid = _process_in(run / "arduplane")
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, lines + [rest]
    assert "interrupted by Ctrl-C (SIGINT); the samples recorded so far are kept" in rest
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["driver"]["arduplane"]["exit_code"] is not None
    assert pid is not None and not Path(f"/proc/{pid}").exists()  # stopped, and reaped
    assert len(read_samples(run / "samples.csv")["time_s"]) == summary["ground_truth"]["samples"] > 1


@pytest.mark.slow  # the flight
def test_the_gps_link_and_the_ground_station_keep_to_arduPilots_time_at_any_speed(flight, arduplane_binary, tmp_path):
    """ArduPlane held to 5x real time (--speedup 5) gets jsbnav's GPS, takes the mission and arms at
    the same points of its flight as the flight above, which ran as fast as this machine allows:
    the GPS link's retries and the ground station's are counted in the flight's time. (Counted on
    the wall clock, a second of retry was 5 s of this flight and 30-70 s of the other.)"""
    _, fast, _, _ = flight
    (tmp_path / "box.waypoints").write_text(ARDUPLANE_BOX_MISSION)
    (tmp_path / "box.toml").write_text(SCENARIO.replace(f"duration_s = {DURATION_S}", "duration_s = 28.0"))
    code = main(["ardupilot", str(tmp_path / "box.toml"), "--arduplane", str(arduplane_binary), "--mission",
                 str(tmp_path / "box.waypoints"), "--speedup", "5", "--out", str(tmp_path / "run"), "--no-plot", "--quiet"])
    slow = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert code == 0, slow["error"]
    print(f"ArduPlane at {fast['timing']['speedup_vs_real_time']:.1f}x and {slow['timing']['speedup_vs_real_time']:.1f}x real time")
    assert slow["timing"]["speedup_vs_real_time"] < 5.5  # ArduPilot held itself to SIM_SPEEDUP

    def connected(summary):  # when jsbnav's GPS link to SERIAL1 was up ("connected" follows a refusal)
        return next((e["time_s"] for e in summary["mavlink"]["link_events"] if e["event"] == "connected"), 0.0)

    assert connected(slow) == pytest.approx(connected(fast), abs=1.0) and connected(slow) <= 2.0  # within a retry: 1 s of flight
    fast_station, slow_station = (s["driver"]["arduplane"]["ground_station"] for s in (fast, slow))
    assert [e["event"] for e in slow_station] == [e["event"] for e in fast_station]
    uploaded, armed = (e["time_s"] for e in slow_station)
    assert uploaded == pytest.approx(fast_station[0]["time_s"], abs=1.0)
    assert armed == pytest.approx(fast_station[1]["time_s"], abs=2.0)  # at ArduPilot's HEARTBEATs, a second apart


@pytest.mark.slow  # the flight
def test_arduplane_sends_the_telemetry_asked_for_and_the_runs_time_adds_up(flight):
    """SERIAL1 carries the messages of jsbnav.autopilots.arduplane_telemetry (and those sent without a
    stream), the scored ones at 10 Hz; the run's activities add up to its wall time (jsbnav.run_timing)."""
    from jsbnav import run_timing
    from jsbnav.autopilots.arduplane_telemetry import TELEMETRY_RATES_HZ

    _, summary, _, _ = flight
    received = summary["mavlink"]["received"]
    unasked = {"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "TIMESYNC", "MISSION_ITEM_REACHED",
               "MISSION_CURRENT", "COMMAND_ACK"}  # sent without a stream: events, answers, the parameters at boot
    assert set(received) - unasked == set(TELEMETRY_RATES_HZ) - {"GPS2_RAW"}  # asked for, sent only with a second GPS
    for name in ("EKF_STATUS_REPORT", "GLOBAL_POSITION_INT", "GPS_RAW_INT"):
        assert received[name] > 9.0 * (DURATION_S - 5.0)  # 10 Hz of ArduPilot's clock, from its first seconds
    t = summary["timing"]
    assert sum(t["activities_s"].values()) == pytest.approx(t["wall_s"], rel=1e-9)
    assert all(t["activities_s"][name] > 0.0 for name in (run_timing.STEPS, run_timing.WAITS, run_timing.TELEMETRY))
