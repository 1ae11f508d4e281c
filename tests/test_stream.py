"""Streaming to a real MAVLink consumer in another process: every field against the samples table."""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from jsbnav.errors import ScenarioError
from jsbnav.gnss_time import gps_week_and_ms, parse_utc
from jsbnav.records.table import read_samples
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

from .helpers import MINIMAL, REPO, free_port

START = parse_utc("2026-01-01T00:00:00Z")
JUMP = MINIMAL + """
[[sns.ground_speed.scheduled_failure]]
start_s = 5.0
end_s = 10.0
jump_mps = 4.0
"""


def f32(x: float) -> float:
    """x as a MAVLink float field carries it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def start_receiver(url: str, out: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.peers.mavlink_receiver", url, str(out), "--idle-s", "1.5", *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
    return proc


def received(proc: subprocess.Popen, out: Path) -> list[dict]:
    proc.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr.read()
    return [json.loads(line) for line in out.read_text().splitlines()]


def by_type(msgs, kind):
    return [m for m in msgs if m["msg"] == kind]


def test_every_gps_field_matches_the_samples_table_over_tcp(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl")
    scenario = load_scenario(write_scenario(JUMP)).with_mavlink([f"tcp:127.0.0.1:{port}"], "generic")
    result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lambda line: None)
    msgs = received(proc, tmp_path / "rx.jsonl")
    cols = read_samples(result.samples_path)
    n = len(cols["time_s"])
    raw = by_type(msgs, "GPS_RAW_INT")
    pos = by_type(msgs, "GLOBAL_POSITION_INT")
    assert len(raw) == len(pos) == n == 201  # TCP: nothing lost
    for k, (r, p) in enumerate(zip(raw, pos)):
        w = max(cols["measured_ground_speed_mps"][k], 0.0)
        course = cols["true_course_deg"][k]
        assert r["time_usec"] == round((START + cols["time_s"][k]) * 1e6)
        assert r["vel"] == round(w * 100)
        assert r["cog"] == round(course * 100) % 36000
        assert r["lat"] == round(cols["true_latitude_deg"][k] * 1e7)
        assert r["lon"] == round(cols["true_longitude_deg"][k] * 1e7)
        assert r["alt"] == round(cols["true_altitude_msl_m"][k] * 1e3)
        assert r["alt_ellipsoid"] == round(cols["true_altitude_m"][k] * 1e3)
        assert (r["fix_type"], r["satellites_visible"], r["vel_acc"], r["h_acc"], r["v_acc"]) == (3, 12, 100, 1500, 2500)
        assert (r["eph"], r["epv"], r["yaw"]) == (80, 120, 0)
        assert r["hdg_acc"] == (round(math.degrees(math.atan2(0.1, w)) * 1e5) if w > 0 else 18000000)
        assert (r["sys"], r["comp"]) == (1, 1)
        assert (p["lat"], p["lon"], p["alt"]) == (r["lat"], r["lon"], r["alt"])
        assert p["relative_alt"] == round((cols["true_altitude_msl_m"][k] - cols["true_altitude_msl_m"][0]) * 1e3)
        assert p["hdg"] == 65535
        assert p["vx"] == round(w * math.cos(math.radians(course)) * 100)
        assert p["vy"] == round(w * math.sin(math.radians(course)) * 100)
        assert p["vz"] == round(cols["true_v_down_mps"][k] * 100)
        assert p["time_boot_ms"] == round(cols["time_s"][k] * 1e3)
    # The scheduled +4 m/s is in the speed the consumer sees, and in the ground truth beside it.
    truth = {}
    for m in by_type(msgs, "NAMED_VALUE_FLOAT"):
        assert m["comp"] == 25
        truth.setdefault(m["time_boot_ms"], {})[m["name"]] = m["value"]
    assert len(truth) == n
    for k in range(n):
        gt = truth[round(cols["time_s"][k] * 1e3)]
        assert gt["gt_lambda"] == cols["failure_indicator"][k]
        assert gt["gt_mean"] == cols["mean_jump_mps"][k]  # 0.0 and 4.0 are exact in float32
        assert gt["gt_vstate"] == cols["variance_state"][k]
        assert gt["gt_error"] == pytest.approx(cols["error_mps"][k], rel=1e-6, abs=1e-6)
    inside = [k for k in range(n) if 5.0 <= cols["time_s"][k] < 10.0]
    assert all(truth[round(cols["time_s"][k] * 1e3)]["gt_lambda"] == 1.0 for k in inside) and len(inside) == 50
    beats = by_type(msgs, "HEARTBEAT")
    assert len(beats) == 2 * 21  # 1 Hz from the vehicle and from the truth component
    assert {(b["comp"], b["type"], b["autopilot"]) for b in beats} == {(1, 1, 8), (25, 18, 8)}  # fixed wing, onboard controller; no autopilot
    times = by_type(msgs, "SYSTEM_TIME")
    assert [(m["time_unix_usec"], m["time_boot_ms"]) for m in times] == [(round((START + s) * 1e6), s * 1000) for s in range(21)]


def test_ardupilot_profile_sends_gps_input_with_gps_time(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl")
    scenario = load_scenario(write_scenario(JUMP)).with_mavlink([f"tcp:127.0.0.1:{port}"], "ardupilot")
    result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lambda line: None)
    msgs = received(proc, tmp_path / "rx.jsonl")
    cols = read_samples(result.samples_path)
    gi = by_type(msgs, "GPS_INPUT")
    assert len(gi) == 201 and not by_type(msgs, "GPS_RAW_INT")
    for k, m in enumerate(gi):
        assert (m["time_week"], m["time_week_ms"]) == gps_week_and_ms(START + cols["time_s"][k])
        assert m["time_usec"] == round((START + cols["time_s"][k]) * 1e6)
        w = max(cols["measured_ground_speed_mps"][k], 0.0)
        course = math.radians(cols["true_course_deg"][k])
        # float32 fields: exactly the double rounded to float32
        assert (m["vn"], m["ve"], m["vd"], m["alt"]) == (f32(w * math.cos(course)), f32(w * math.sin(course)),
                                                         f32(cols["true_v_down_mps"][k]), f32(cols["true_altitude_msl_m"][k]))
        assert (m["hdop"], m["vdop"], m["speed_accuracy"], m["horiz_accuracy"], m["vert_accuracy"]) == (f32(0.8), f32(1.2), f32(0.1), 1.5, 2.5)
        assert (m["lat"], m["lon"]) == (round(cols["true_latitude_deg"][k] * 1e7), round(cols["true_longitude_deg"][k] * 1e7))
        assert (m["ignore_flags"], m["comp"], m["satellites_visible"], m["fix_type"], m["gps_id"], m["yaw"]) == (0, 220, 12, 3, 0, 0)
    assert {(b["comp"], b["type"], b["autopilot"]) for b in by_type(msgs, "HEARTBEAT")} == {(220, 41, 8)}  # a GPS, and nothing else
    # The autopilot's GPS port gets no ground truth and no SYSTEM_TIME (ArduPilot forwards them to its
    # ground stations as the vehicle's); the telemetry log has them.
    assert not by_type(msgs, "NAMED_VALUE_FLOAT") and not by_type(msgs, "SYSTEM_TIME")
    logged = mavutil.mavlink_connection(str(result.run_dir / "telemetry.tlog"), dialect="common")
    kinds = []
    while (msg := logged.recv_match()) is not None:
        kinds.append(msg.get_type())
    assert kinds.count("NAMED_VALUE_FLOAT") == 4 * 201 and kinds.count("SYSTEM_TIME") == 21
    assert result.summary["mavlink"]["ground_truth_on_links"] is False
    jumped = [math.hypot(m["vn"], m["ve"]) - cols["true_ground_speed_mps"][k] for k, m in enumerate(gi) if 5.0 <= cols["time_s"][k] < 10.0]
    assert min(jumped) > 3.0  # +4 m/s with xi of sigma 0.1


def test_px4_profile_sends_hil_gps_with_cm_accuracies(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl")
    scenario = load_scenario(write_scenario(MINIMAL)).with_mavlink([f"tcp:127.0.0.1:{port}"], "px4")
    run_scenario(scenario, tmp_path / "run", plot=False, warn=lambda line: None)
    result_cols = read_samples(tmp_path / "run" / "samples.csv")
    hil = by_type(received(proc, tmp_path / "rx.jsonl"), "HIL_GPS")
    assert len(hil) == 201 and {(m["eph"], m["epv"]) for m in hil} == {(150, 250)}
    for k, m in enumerate(hil):
        w = max(result_cols["measured_ground_speed_mps"][k], 0.0)
        course = result_cols["true_course_deg"][k]
        assert (m["vn"], m["ve"], m["vd"]) == (round(w * math.cos(math.radians(course)) * 100),
                                               round(w * math.sin(math.radians(course)) * 100), round(result_cols["true_v_down_mps"][k] * 100))
        assert (m["vel"], m["cog"], m["alt"]) == (round(w * 100), round(course * 100) % 36000, round(result_cols["true_altitude_msl_m"][k] * 1e3))
        assert (m["time_usec"], m["fix_type"], m["satellites_visible"], m["id"], m["yaw"]) == (round((START + result_cols["time_s"][k]) * 1e6), 3, 12, 0, 0)


def test_udp_in_real_time_with_replies_and_garbage(tmp_path, write_scenario, reserve_port):
    port = reserve_port()
    proc = start_receiver(f"udpin:127.0.0.1:{port}", tmp_path / "rx.jsonl", "--reply")
    scenario = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 4.0")))
    scenario = scenario.with_mavlink([f"udpout:127.0.0.1:{port}"])
    lines = []
    started = time.monotonic()
    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=2.0, warn=lines.append)
    wall = time.monotonic() - started
    msgs = received(proc, tmp_path / "rx.jsonl")
    assert wall > 1.95  # 4 s of flight at twice real time cannot be faster than 2 s (a loaded CI may make it slower)
    assert len(by_type(msgs, "GPS_RAW_INT")) == 41
    s = result.summary
    assert s["timing"]["realtime"]["samples"] == 41  # pacing quality itself is measured in benchmarks/stream_pacing.py
    assert s["mavlink"]["received"].get("HEARTBEAT", 0) >= 2  # the consumer's replies were read
    assert s["mavlink"]["garbage_bytes"] > 0
    assert [l for l in lines if "not MAVLink" in l] == [f"udpout:127.0.0.1:{port}: bytes that are not MAVLink arrived; ignoring them"]
    # Both directions are in the telemetry log, which mavutil reads to the last message.
    log = mavutil.mavlink_connection(str(result.run_dir / "telemetry.tlog"), dialect="common")
    kinds = []
    while (m := log.recv_match()) is not None:
        kinds.append((m.get_type(), m.get_srcSystem()))
    assert kinds.count(("GPS_RAW_INT", 1)) == 41 and ("HEARTBEAT", 255) in kinds
    assert sum(s["mavlink"]["sent"].values()) + sum(s["mavlink"]["received"].values()) == len(kinds)


def test_no_listener_is_reported_once_and_the_run_completes(tmp_path, write_scenario, reserve_port):
    lines = []
    port = reserve_port()
    tcp_port = reserve_port(socket.SOCK_STREAM)
    scenario = load_scenario(write_scenario(MINIMAL)).with_mavlink([f"udpout:127.0.0.1:{port}", f"tcp:127.0.0.1:{tcp_port}"])
    result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lines.append)
    assert result.summary["status"] == "completed"
    assert sorted(lines) == sorted([
        f"udpout:127.0.0.1:{port}: as fast as possible, a consumer that reads slower than the run loses datagrams "
        "unnoticed (UDP has no flow control): use --realtime, or a TCP link",  # said before the run, once
        f"tcp:127.0.0.1:{tcp_port}: cannot connect (ECONNREFUSED); retrying every 1 s",
        f"udpout:127.0.0.1:{port}: no listener (port unreachable); still sending",
    ])
    assert len(read_samples(result.samples_path)["time_s"]) == 201


def test_a_late_tcp_consumer_gets_the_rest_of_the_stream(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    scenario = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 16.0")))
    scenario = scenario.with_mavlink([f"tcp:127.0.0.1:{port}"])
    lines = []
    proc = None

    def connect_late(k):
        nonlocal proc
        if k == 10:  # 1 s of flight, 0.5 s of wall clock at 2x
            proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl")

    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=2.0, warn=lines.append, on_sample=connect_late)
    msgs = received(proc, tmp_path / "rx.jsonl")
    raw = by_type(msgs, "GPS_RAW_INT")
    assert 0 < len(raw) < 151 and raw[-1]["time_usec"] == round((START + 16.0) * 1e6)  # not the first second
    assert lines[0].endswith("cannot connect (ECONNREFUSED); retrying every 1 s") and lines[-1].endswith("connected")
    assert result.summary["status"] == "completed"


@pytest.mark.parametrize(
    "urls, fragment",
    [(["bogus:thing"], "not a connection string"), (["udpout:127.0.0.1"], "expected HOST:PORT")],
)
def test_bad_connection_strings_fail_clearly(tmp_path, write_scenario, urls, fragment):
    from jsbnav.errors import JsbnavError

    with pytest.raises(JsbnavError, match=fragment):  # refused with the scenario, before any run (issue 14)
        scenario = load_scenario(write_scenario(MINIMAL)).with_mavlink(urls)
        run_scenario(scenario, tmp_path / "run", plot=False)


def test_rates_go_by_time_up_to_the_receiver_rate(tmp_path, write_scenario):
    with pytest.raises(ScenarioError, match=r"mavlink.rates_hz.GPS_RAW_INT cannot exceed the receiver rate 10 Hz"):
        load_scenario(write_scenario(MINIMAL + '\n[mavlink.rates_hz]\nGPS_RAW_INT = 20\n'))
    text = MINIMAL + '\n[mavlink]\nprofile = "px4"\n[mavlink.rates_hz]\nHIL_GPS = 3\nHEARTBEAT = 0\n'
    s = load_scenario(write_scenario(text))
    assert s.mavlink.rates(10.0) == {"SYSTEM_TIME": 1.0, "HIL_GPS": 3.0}
    result = run_scenario(s, tmp_path / "run", plot=False)
    log = mavutil.mavlink_connection(str(result.run_dir / "telemetry.tlog"), dialect="common")
    sent = {}
    while (m := log.recv_match()) is not None:
        sent.setdefault(m.get_type(), []).append(round(m._timestamp - START, 6))
    assert "HEARTBEAT" not in sent and len(sent["SYSTEM_TIME"]) == 21
    # 3 Hz on a 10 Hz receiver: the first sample of each third of a second.
    assert sent["HIL_GPS"][:7] == [0.0, 0.4, 0.7, 1.0, 1.4, 1.7, 2.0] and len(sent["HIL_GPS"]) == 61
    # The command line's --rate is added to the scenario's overrides.
    assert s.with_mavlink(rates=[("HIL_GPS", 5.0), ("HEARTBEAT", 1.0)]).mavlink.rates(10.0) == {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "HIL_GPS": 5.0}
    # A receiver slower than 1 Hz still gets its heartbeat on every sample.
    slow = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 20.0\nreceiver_rate_hz = 0.5"), "slow.toml"))
    assert slow.mavlink.rates(0.5) == {"HEARTBEAT": 0.5, "SYSTEM_TIME": 0.5, "GPS_RAW_INT": 0.5, "GNSS_INTEGRITY": 0.5,
                                       "GLOBAL_POSITION_INT": 0.5}


def test_accuracy_follows_the_variance_state_when_asked_and_truth_can_be_switched_off(tmp_path, write_scenario, reserve_port):
    text = MINIMAL.replace("std_mps = [0.1]", "std_mps = [0.1, 0.5]\ntransition_matrix = [[0.9, 0.1], [0.1, 0.9]]")
    text += "\n[receiver]\naccuracy_follows_variance = true\n\n[mavlink]\nground_truth = false\n"
    port = reserve_port(socket.SOCK_STREAM)
    proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl")
    scenario = load_scenario(write_scenario(text)).with_mavlink([f"tcp:127.0.0.1:{port}"])
    result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lambda line: None)
    msgs = received(proc, tmp_path / "rx.jsonl")
    cols = read_samples(result.samples_path)
    raw = by_type(msgs, "GPS_RAW_INT")
    assert [r["vel_acc"] for r in raw] == [round(math.sqrt(v) * 1e3) for v in cols["variance_m2ps2"]]
    assert {r["vel_acc"] for r in raw} == {100, 500}
    assert not by_type(msgs, "NAMED_VALUE_FLOAT") and {m["comp"] for m in msgs} == {1}


def test_negative_measured_speed_on_the_ground_is_sent_as_zero_and_counted(tmp_path, write_scenario):
    # c1723 waits on the runway at W = 0 for 3 s: xi makes W_m negative half of the time.
    text = MINIMAL.replace(str(REPO / "scenarios" / "scripts" / "c172x_cruise_box.xml"), "scripts/c1723.xml").replace("duration_s = 20.0", "duration_s = 2.0")
    text += '\n[mavlink]\ntlog = true\n'
    result = run_scenario(load_scenario(write_scenario(text)), tmp_path / "run", plot=False)
    cols = read_samples(result.samples_path)
    negative = sum(1 for w in cols["measured_ground_speed_mps"] if w < 0)
    assert negative > 0 and result.summary["mavlink"]["speed_clamped_samples"] == negative
    log = mavutil.mavlink_connection(str(result.run_dir / "telemetry.tlog"), dialect="common")
    vel = []
    while (m := log.recv_match(type="GPS_RAW_INT")) is not None:
        vel.append(m.vel)
    assert vel == [round(max(w, 0.0) * 100) for w in cols["measured_ground_speed_mps"]]


def test_a_tcp_consumer_that_leaves_and_comes_back_is_served_again(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    scenario = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 24.0")))
    scenario = scenario.with_mavlink([f"tcp:127.0.0.1:{port}"])
    lines = []
    peers = {}

    def churn(k):
        if k == 0:
            peers["first"] = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "first.jsonl")
        elif k == 60:  # 6 s of flight, 2 s of wall clock: jsbnav has connected (it retries each second); the consumer dies
            peers["first"].kill()
            peers["first"].wait()
        elif k == 90:  # 9 s: a new one listens on the same port
            peers["second"] = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "second.jsonl")

    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=3.0, warn=lines.append, on_sample=churn)
    second = by_type(received(peers["second"], tmp_path / "second.jsonl"), "GPS_RAW_INT")
    assert result.summary["status"] == "completed"
    assert second and second[-1]["time_usec"] == round((START + 24.0) * 1e6)
    assert second[0]["time_usec"] > round((START + 9.0) * 1e6)
    # Each kind of event is said once, however often it recurs; the summary counts them all.
    said = [line.split(": ", 1)[1] for line in lines]
    assert said[0] == "cannot connect (ECONNREFUSED); retrying every 1 s" and said.count("connected") == 1, said
    assert len(said) == 3 and said[2].endswith("; reconnecting") and said[2].startswith(("connection lost", "peer closed")), said
    problems = result.summary["mavlink"]["links"][0]["problems"]
    assert problems["down"] >= 1 and problems["lost"] == 1


def test_jsbnav_as_a_tcp_server_serves_a_late_client(tmp_path, write_scenario, reserve_port):
    port = reserve_port(socket.SOCK_STREAM)
    scenario = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 15.0")))
    scenario = scenario.with_mavlink([f"tcpin:127.0.0.1:{port}"])
    lines = []
    peers = {}

    def connect_late(k):
        if k == 20:
            peers["client"] = start_receiver(f"tcp:127.0.0.1:{port}", tmp_path / "rx.jsonl", "--reply")

    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=3.0, warn=lines.append, on_sample=connect_late)
    raw = by_type(received(peers["client"], tmp_path / "rx.jsonl"), "GPS_RAW_INT")
    assert raw and raw[-1]["time_usec"] == round((START + 15.0) * 1e6)
    assert lines[0] == f"tcpin:127.0.0.1:{port}: no client connected yet; nothing is sent until one does"
    assert result.summary["mavlink"]["received"].get("HEARTBEAT", 0) >= 1
    assert result.summary["mavlink"]["garbage_bytes"] > 0


def test_sigterm_while_streaming_keeps_table_and_telemetry_log_whole(tmp_path, write_scenario):
    import signal

    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(60)
    port = listener.getsockname()[1]
    path = write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 60.0"))
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "jsbnav", "run", str(path), "--out", str(out), "--quiet", "--no-plot",
         "--mavlink", f"udpout:127.0.0.1:{port}", "--realtime", "10"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    for _ in range(50):  # the run is streaming: signal it in the middle of its samples
        listener.recv(65536)
    listener.close()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    cols = read_samples(out / "samples.csv")
    log = mavutil.mavlink_connection(str(out / "telemetry.tlog"), dialect="common")
    times = []
    while (m := log.recv_match(type="GPS_RAW_INT")) is not None:
        times.append(m.time_usec)
    assert 1 < len(cols["time_s"]) < 601
    assert times == [round((START + t) * 1e6) for t in cols["time_s"]]
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"


def test_a_monitor_reporting_over_the_link_is_scored_from_the_telemetry_log(tmp_path, write_scenario, capsys, reserve_port):
    from jsbnav.cli import main

    port = reserve_port(socket.SOCK_STREAM)
    proc = start_receiver(f"tcpin:127.0.0.1:{port}", tmp_path / "rx.jsonl", "--alarm")
    scenario = load_scenario(write_scenario(JUMP)).with_mavlink([f"tcp:127.0.0.1:{port}"])
    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=4.0, warn=lambda line: None)
    received(proc, tmp_path / "rx.jsonl")
    assert result.summary["mavlink"]["received"].get("NAMED_VALUE_INT") == 1
    assert main(["score", str(tmp_path / "run")]) == 0
    r = json.loads(capsys.readouterr().out)
    # One alarm, reported twice: the STATUSTEXT is the NAMED_VALUE_INT's companion from the same
    # source, not a second alarm. The NAMED_VALUE_INT carries the onset's own time.
    assert r["alarms"] == 1 and r["failures"]["detected"] == 1 and r["false_alarms"] == 0
    assert r["failures"]["delay_max_s"] == 0.0


def test_a_flooding_consumer_is_read_and_logged_within_budgets(tmp_path):
    from pymavlink.dialects.v20 import common as mavlink2

    from jsbnav.mavlink.stream import MavlinkConfig, Streamer
    from jsbnav.sns.receiver import ReceiverConfig

    port = free_port()
    lines = []
    streamer = Streamer(MavlinkConfig(outputs=(f"udpin:127.0.0.1:{port}",)), ReceiverConfig(), 0.1, 10.0, tmp_path / "t.tlog",
                        lines.append)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        for _ in range(40):  # 40 datagrams of 50 heartbeats: 42 KB waiting when the sample is polled
            s.sendto(packet * 50, ("127.0.0.1", port))
    time.sleep(0.2)
    streamer.poll(0.0)
    streamer.close()
    stats = streamer.stats
    logged = stats.received["HEARTBEAT"] - stats.received_not_logged
    assert stats.received_not_logged > 0 and logged * len(packet) <= Streamer.LOG_BUDGET
    assert (tmp_path / "t.tlog").stat().st_size <= Streamer.LOG_BUDGET + logged * 8 + 4096  # the log holds the budget, no more
    assert sum("than jsbnav logs (16 KiB per sample)" in line for line in lines) == 1


def test_a_paced_poll_stops_at_its_time_budget_and_reads_the_rest_in_later_samples(tmp_path):
    """42 KB wait on a UDP and on a TCP link; a budget of 25 us a sample (10 Hz at 1000x) lets each
    link parse one 1 KiB piece a sample: nothing is lost, it is read later, and logged."""
    from pymavlink.dialects.v20 import common as mavlink2

    from jsbnav.mavlink.stream import MavlinkConfig, Streamer
    from jsbnav.mavlink.tlog import read_tlog
    from jsbnav.sns.receiver import ReceiverConfig

    udp_port, tcp_port = free_port(), free_port(socket.SOCK_STREAM)
    lines = []
    streamer = Streamer(MavlinkConfig(outputs=(f"udpin:127.0.0.1:{udp_port}", f"tcpin:127.0.0.1:{tcp_port}")), ReceiverConfig(),
                        0.1, 10.0, tmp_path / "t.tlog", lines.append, realtime=1000.0)
    assert streamer.read_budget_s == pytest.approx(Streamer.READ_SHARE / 10_000)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    packet = mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp, socket.create_connection(("127.0.0.1", tcp_port)) as tcp:
        udp.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        for _ in range(40):  # 40 datagrams of 50 heartbeats on each link
            udp.sendto(packet * 50, ("127.0.0.1", udp_port))
        tcp.sendall(packet * 2000)
        time.sleep(0.2)
        sent = 2 * 2000
        streamer.poll(0.0)
        stats = streamer.stats
        assert stats.read_stopped_samples == 1 and 0 < stats.received["HEARTBEAT"] < sent // 4
        k = 1
        while stats.received["HEARTBEAT"] < sent and k < 1000:  # a piece a link and sample: about 44 samples
            streamer.poll(k / 10.0)
            k += 1
        streamer.close()
    assert stats.received["HEARTBEAT"] == sent and stats.garbage_bytes == 0 and k > 40
    assert stats.read_stopped_samples >= 20  # stopped with more waiting, sample after sample
    assert stats.read_s_max <= streamer.read_budget_s + 3 * stats.read_step_s_max
    assert sum("than jsbnav reads in its time budget" in line for line in lines) == 2  # once a link
    summary = streamer.mavlink_summary()
    assert [link["unread_bytes"] for link in summary["links"]] == [0, 0]
    assert sum(m.get_srcSystem() == 7 for m in read_tlog(tmp_path / "t.tlog", ["HEARTBEAT"])) == sent  # all logged


def test_the_datagrams_the_kernel_drops_are_counted_and_said_once(tmp_path):
    from jsbnav.mavlink.link import open_link

    port = free_port()
    lines = []
    link = open_link(f"udpin:127.0.0.1:{port}", lambda url, message: lines.append(message), time.monotonic)
    read = sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(2):  # two floods: the count grows, the line is said once
            for _ in range(50):  # 3000 datagrams of 1000 bytes into a receive buffer of about 200 KB
                for _ in range(60):
                    s.sendto(bytes(1000), ("127.0.0.1", port))
                sent += 60
                time.sleep(0.005)  # loopback delivers between bursts: only the socket can drop them
            while chunks := link.receive_chunks():
                read += len(chunks)
            assert link.dropped_datagrams > 0 and read + link.dropped_datagrams == sent
    link.close()
    assert link.problem_counts["dropped"] == 2
    assert sum(message.startswith("the kernel dropped datagrams") for message in lines) == 1


IPV6_PEER = r"""
import socket, sys
from pymavlink.dialects.v20 import common
kind = sys.argv[1]
sock = socket.socket(socket.AF_INET6, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM)
sock.bind(("::1", 0))
if kind == "tcp":
    sock.listen(1)
print(sock.getsockname()[1], flush=True)
mav = common.MAVLink(None)
mav.robust_parsing = True
count = 0
if kind == "tcp":
    conn, _ = sock.accept()
    while data := conn.recv(65536):
        count += sum(m.get_type() == "GPS_RAW_INT" for m in mav.parse_buffer(data) or [])
else:
    sock.settimeout(60.0)  # for the run to start (loading its flight takes what the machine gives it)
    try:
        while True:
            count += sum(m.get_type() == "GPS_RAW_INT" for m in mav.parse_buffer(sock.recv(65536)) or [])
            sock.settimeout(3.0)  # then 3 s without a datagram: the run is over
    except TimeoutError:
        pass
print(count, flush=True)
"""


def test_links_to_ipv6_peers_in_brackets(tmp_path, write_scenario):
    """udpout:[::1]:PORT and tcp:[::1]:PORT reach peers in another process that listen on IPv6 only."""
    peers = {kind: subprocess.Popen([sys.executable, "-c", IPV6_PEER, kind], stdout=subprocess.PIPE, text=True) for kind in ("tcp", "udp")}
    ports = {kind: int(p.stdout.readline()) for kind, p in peers.items()}
    scenario = load_scenario(write_scenario(MINIMAL)).with_mavlink([f"tcp:[::1]:{ports['tcp']}", f"udpout:[::1]:{ports['udp']}"], "generic")
    lines = []
    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=20.0, warn=lines.append)
    counts = {kind: int(p.communicate(timeout=30)[0]) for kind, p in peers.items()}
    assert result.summary["status"] == "completed"
    assert counts["tcp"] == 201  # every sample over TCP
    assert 0 < counts["udp"] <= 201  # UDP over loopback, paced: all or nearly all
    assert not [line for line in lines if "cannot" in line or "unreachable" in line], lines


def start_inbound_peer(*args: object) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "tests.peers.inbound_peer", *map(str, args)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
    return proc


def peer_report(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    return json.loads(out.splitlines()[-1])


def test_a_paced_run_reads_a_flood_within_its_time_budget_and_telemetry_in_full(tmp_path, write_scenario, reserve_port):
    """A consumer floods a TCP and a UDP link from another process while an autopilot's telemetry
    comes in on a third, during a --realtime run: reading stays within the time budget the code
    keeps, the flood is said once a link, what it left unread or the kernel dropped is counted, the
    log stays bounded, and every telemetry message is read."""
    from jsbnav.mavlink.stream import Streamer
    from jsbnav.mavlink.tlog import read_tlog

    # jsbnav's udpin binds without SO_REUSEADDR: those ports can be chosen, not held for it
    tcp_port, flood_port, telemetry_port = reserve_port(socket.SOCK_STREAM), free_port(), free_port()
    urls = (f"udpin:127.0.0.1:{telemetry_port}", f"udpin:127.0.0.1:{flood_port}", f"tcpin:127.0.0.1:{tcp_port}")
    scenario = load_scenario(write_scenario(MINIMAL.replace("duration_s = 20.0", "duration_s = 4.0"))).with_mavlink(list(urls))
    lines = []
    flood = start_inbound_peer("flood", tcp_port, flood_port)
    telemetry = start_inbound_peer("telemetry", telemetry_port, 2.0)  # 2 s of the run's 4: then the backlog is read
    try:
        result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=1.0, warn=lines.append)
    finally:
        flood.terminate()
    flooded = peer_report(flood)
    telemetry_sent = peer_report(telemetry)
    mav = result.summary["mavlink"]
    inbound = mav["inbound"]
    samples = result.summary["timing"]["realtime"]["samples"]
    # The guarantee: per sample, reading stops at the first step past its budget (a quarter of
    # the 0.1 s period) once each link has taken one step, so it spends at most the budget and
    # links + 1 steps (each measured: one read of a link, one piece of 1 KiB parsed).
    assert inbound["read_budget_s"] == pytest.approx(Streamer.READ_SHARE * 0.1)
    assert inbound["read_s_max"] <= inbound["read_budget_s"] + (len(urls) + 1) * inbound["read_step_s_max"]
    assert 0 < inbound["read_stopped_samples"] <= samples  # the flood was cut, in samples the summary counts
    links = {link["url"]: link for link in mav["links"]}
    tcp, udp, normal = links[urls[2]], links[urls[1]], links[urls[0]]
    for url in urls[1:]:  # said once a flooded link, counted every time: the time budget's line or, when a
        # sample's reads reached READ_BUDGET's bytes first (the stream records packets undecoded), the bytes'
        assert sum(line.startswith(f"{url}: a consumer sends more than jsbnav reads") for line in lines) == 1
        assert links[url]["problems"]["flood"] >= 1
    # What the flood left: the kernel's drops on UDP (said once), the bytes waiting on TCP.
    assert udp["dropped_datagrams"] > 0 and udp["problems"]["dropped"] >= 1
    assert sum(line.startswith(f"{urls[1]}: the kernel dropped datagrams") for line in lines) == 1
    assert udp["bytes_received"] // flooded["datagram_bytes"] + udp["dropped_datagrams"] <= flooded["datagrams"]
    assert tcp["unread_bytes"] > 0 and tcp["bytes_received"] + tcp["unread_bytes"] <= flooded["tcp_bytes"]
    # The log: at most LOG_BUDGET of the flood a link and sample, and all of the telemetry.
    flood_logged, telemetry_logged = {}, dict.fromkeys(telemetry_sent, 0)
    for msg in read_tlog(result.run_dir / "telemetry.tlog", ["HEARTBEAT", *telemetry_sent]):
        if msg.get_srcSystem() == 42:
            flood_logged[msg._timestamp] = flood_logged.get(msg._timestamp, 0) + len(msg.get_msgbuf())
        elif msg.get_srcSystem() == 43 and msg.get_type() != "HEARTBEAT":
            telemetry_logged[msg.get_type()] += 1
    assert len(flood_logged) > samples // 2 and max(flood_logged.values()) <= 2 * Streamer.LOG_BUDGET
    # The autopilot's telemetry beside the flood: every message read and logged, none dropped.
    assert normal["dropped_datagrams"] == 0 and telemetry_sent["ATTITUDE"] >= 50
    assert {kind: mav["received"].get(kind) for kind in telemetry_sent} == telemetry_sent == telemetry_logged


def test_a_tcp_output_to_an_autopilot_in_lockstep_retries_in_the_flights_time(reserve_port):
    """An autopilot in lockstep with the flight lives in the flight's time (jsbnav ardupilot: at 60x
    real time a wall second is a minute of its flight): a TCP output to it retries every second of
    that, whatever the wall clock says; any other TCP output retries every second of the wall clock."""
    import select

    from jsbnav.mavlink.stream import MavlinkConfig, Streamer
    from jsbnav.sns.receiver import ReceiverConfig

    wall = [0.0]  # the wall clock, as the Streamer reads it
    for in_flight_time in (True, False):
        port = reserve_port(socket.SOCK_STREAM)
        lines = []
        wall[0] = 0.0
        streamer = Streamer(MavlinkConfig(outputs=(f"tcp:127.0.0.1:{port}",)), ReceiverConfig(), 0.1, 10.0, None, lines.append,
                            clock=lambda: wall[0], in_flight_time=in_flight_time)
        streamer.poll(0.0)  # the first sample: refused, nobody listens yet
        assert len(lines) == 1
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # beside the port's hold
            server.bind(("127.0.0.1", port))
            server.listen(1)
            wall[0], t = (100.0, 0.9) if in_flight_time else (0.9, 100.0)
            streamer.poll(t)  # under a second of the clock that counts: no new try
            assert not select.select([server], [], [], 0.2)[0]
            wall[0], t = (100.0, 1.0) if in_flight_time else (1.0, 100.0)
            streamer.poll(t)
            assert select.select([server], [], [], 5.0)[0], "no retry after a second of the clock that counts"
            server.accept()[0].close()
        streamer.close()
        unit = "s of flight time" if in_flight_time else "s"
        assert lines == [f"tcp:127.0.0.1:{port}: cannot connect (ECONNREFUSED); retrying every 1 {unit}"]


# What tests/peers/gcs_peer.py asks, and what jsbnav answers: COMMAND_LONG command id by target,
# then the requests sent to each of (1, 1), (1, 220), (1, 25) and (2, 1): (FTP seq, COMMAND_INT id)
GCS_COMMANDS = {(1, 1): 512, (1, 220): 511, (1, 25): 520, (1, 0): 410, (0, 0): 519, (2, 1): 400, (1, 99): 401}
GCS_ASKED = {(1, 1): (10, 176), (1, 220): (20, 177), (1, 25): (30, 178), (2, 1): (40, 179)}


def expected_answers(component: int) -> list[tuple]:
    """The answers of jsbnav speaking from ``component`` (the ground truth from 25, on the links):
    to what is addressed to one of its components, and, as the aircraft (component 1), to what is
    broadcast to its system; never to system 2 or to a component of system 1 that is not its."""
    own = {component, 25}
    answers = []
    for (system, target), command in GCS_COMMANDS.items():
        if system == 1 and target in own:
            answers.append(("COMMAND_ACK", target, command))
        elif component == 1 and system in (0, 1) and target == 0:
            answers.append(("COMMAND_ACK", component, command))
    for (system, target), (seq, command) in GCS_ASKED.items():
        if system == 1 and target in own:
            answers += [("PARAM_VALUE", target, 0, 65535), ("PARAM_VALUE", target, 0, 65535), ("MISSION_COUNT", target, 0, 1),
                        ("COMMAND_ACK", target, command), ("FILE_TRANSFER_PROTOCOL", target, seq + 1, 3, 129, 1, 4, 7)]
    return sorted(answers)


def answer_key(m: dict) -> tuple:
    """An answer as expected_answers writes it, from its fields (the peer's JSON or a decoded message)."""
    component = int(m["source"].split(":")[1])
    if m["msg"] == "PARAM_VALUE":
        return "PARAM_VALUE", component, m["param_count"], m["param_index"]
    if m["msg"] == "MISSION_COUNT":
        assert (m["target_system"], m["target_component"]) == (255, 190)  # to the ground station that asked
        return "MISSION_COUNT", component, m["count"], m["mission_type"]
    assert (m["target_system"], m["target_component"]) == (255, 190)
    if m["msg"] == "COMMAND_ACK":
        assert m["result"] == 3  # MAV_RESULT_UNSUPPORTED
        return "COMMAND_ACK", component, m["command"]
    p = m["payload"]  # FTP: seq, session, opcode NAK, size 1, the request's opcode (OpenFileRO), the error (unknown command)
    return "FILE_TRANSFER_PROTOCOL", component, p[0] | p[1] << 8, p[2], p[3], p[4], p[5], p[12]


@pytest.mark.parametrize("profile, component", [("generic", 1), ("px4", 220)])
def test_a_ground_stations_requests_get_a_sensors_answers_in_the_telemetry_log(tmp_path, write_scenario, profile, component):
    """A ground station in another process (pymavlink) asks for parameters, the mission, files over
    MAVLink FTP and commands, of jsbnav's components, of its system by broadcast, of another
    component of its system and of another system: jsbnav answers as a sensor (no parameters, no
    mission, FTP and commands refused) exactly what is its to answer, from the component asked,
    addressed to the asker, on the same link; the answers are in the telemetry log, stamped with
    their request's time, and counted as sent. Its HEARTBEATs say no autopilot (MAV_AUTOPILOT_INVALID):
    mavutil, like MAVProxy, locks onto no vehicle."""
    port = free_port()
    peer = subprocess.Popen([sys.executable, "-m", "tests.peers.gcs_peer", str(port), str(tmp_path / "gcs.json")], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert peer.stdout.readline().strip() == "ready"
    scenario = load_scenario(write_scenario(MINIMAL)).with_mavlink([f"udpout:127.0.0.1:{port}"], profile=profile)
    result = run_scenario(scenario, tmp_path / "run", plot=False, realtime=2.0, warn=lambda line: None)
    _, err = peer.communicate(timeout=60)
    assert peer.returncode == 0, err
    seen = json.loads((tmp_path / "gcs.json").read_text())
    expected = expected_answers(component)
    assert sorted(answer_key(m) for m in seen["answers"]) == expected
    kind = mavutil.mavlink.MAV_TYPE_FIXED_WING if component == 1 else mavutil.mavlink.MAV_TYPE_GPS
    assert seen["heartbeats"] == {f"1:{component}": [kind, mavutil.mavlink.MAV_AUTOPILOT_INVALID],
                                  "1:25": [mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID]}
    assert seen["target_system"] == 0  # pymavlink took no heartbeat of jsbnav's for a vehicle's autopilot
    log = mavutil.mavlink_connection(str(result.run_dir / "telemetry.tlog"), dialect="common")
    requests_at, logged = set(), []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() == 255 and m.get_type() != "HEARTBEAT":
            requests_at.add(m._timestamp)
        elif m.get_srcSystem() == 1 and m.get_type() in ("PARAM_VALUE", "MISSION_COUNT", "COMMAND_ACK", "FILE_TRANSFER_PROTOCOL"):
            assert m._timestamp in requests_at  # answered in the sample that read the request, logged after it
            fields = m.to_dict()
            logged.append(answer_key({**fields, "msg": m.get_type(), "source": f"1:{m.get_srcComponent()}",
                                      "payload": list(fields.get("payload", []))}))
    assert sorted(logged) == expected
    sent = result.summary["mavlink"]["sent"]
    assert {k: sent.get(k, 0) for k in ("PARAM_VALUE", "MISSION_COUNT", "COMMAND_ACK", "FILE_TRANSFER_PROTOCOL")} == {
        k: sum(a[0] == k for a in expected) for k in ("PARAM_VALUE", "MISSION_COUNT", "COMMAND_ACK", "FILE_TRANSFER_PROTOCOL")}
