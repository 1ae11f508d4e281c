"""Where a run's wall time goes (jsbnav.run_timing), and the telemetry recorded without decoding.

The run's activities add up to its wall time (each runs from the clock read that ended the one
before), on a short real flight with a live output; a series has one part a sample. What an
output's consumer sends (an autopilot's telemetry) is logged packet for packet as pymavlink's own
parser would log it, without being decoded (jsbnav.mavlink.packets), garbage and unknown messages
left out and counted, a STATUSTEXT decoded for the summary. An ArduPlane jsbnav starts is asked
for the messages jsbnav reads, at their rates (jsbnav.autopilots.arduplane_telemetry).
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from jsbnav import run_timing
from jsbnav.autopilots.arduplane_telemetry import INTERVALS_FILE, TELEMETRY_RATES_HZ, write_telemetry_files
from jsbnav.mavlink.stream import MavlinkConfig, MessageReader, Streamer
from jsbnav.mavlink.tlog import read_tlog
from jsbnav.run_timing import RunTiming
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario
from jsbnav.sns.receiver import ReceiverConfig

from .helpers import free_port

SCENARIO = """
[flight]
script = "{script}"
duration_s = 8.0
receiver_rate_hz = 10.0
[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.1]
[mavlink]
profile = "ardupilot"
outputs = ["udpout:127.0.0.1:{port}"]
"""


def test_the_activities_add_up_to_the_runs_wall_time(tmp_path, write_scenario):
    from .helpers import REPO

    script = REPO / "scenarios" / "scripts" / "c172x_gnss_runway.xml"
    path = write_scenario(SCENARIO.format(script=script, port=free_port()))
    timing = RunTiming(series=True)
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False, warn=lambda line: None, timing=timing)
    t = result.summary["timing"]
    parts = t["activities_s"]
    assert sum(parts.values()) == pytest.approx(t["wall_s"], rel=1e-9, abs=1e-9)
    assert t["wall_s"] == pytest.approx(t["flight_wall_s"], rel=1e-12)
    assert all(v >= 0.0 for k, v in parts.items() if k != run_timing.FRAMES)  # frames: what the clocks leave (within us)
    for name in (run_timing.SETUP, run_timing.STEPS, run_timing.RECEIVERS, run_timing.GPS_LINK, run_timing.TELEMETRY,
                 "SamplesWriter", run_timing.CLOSE):
        assert name in parts
    assert parts[run_timing.STEPS] > 0.0  # 3200 JSBSim steps
    samples = result.summary["flight"]["samples_expected"]
    assert len(timing.sample_times_s) == samples == 81
    assert all(len(series) == samples for series in timing.per_sample.values())
    per_sample = sum(sum(series) for series in timing.per_sample.values())
    assert per_sample + parts[run_timing.SETUP] + parts[run_timing.CLOSE] == pytest.approx(t["wall_s"], rel=1e-9)


def _telemetry(mav) -> bytes:
    """An autopilot's telemetry, with what is not: garbage, a packet whose CRC fails, an id the dialect does not know."""
    packets = [mav.heartbeat_encode(1, 3, 0, 0, 4, 3).pack(mav),
               mav.ekf_status_report_encode(0x1FF, 0.5, 0.1, 0.2, 0.3, 0.4).pack(mav),
               mav.statustext_encode(6, b"EKF3 IMU0 is using GPS").pack(mav),
               mav.global_position_int_encode(1, 297595260, -951638390, 1310, 10, 100, 200, 3, 9000).pack(mav)]
    bad = bytearray(mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    bad[-1] ^= 0xFF
    unknown = bytearray(mav.heartbeat_encode(1, 3, 0, 0, 4, 3).pack(mav))
    unknown[7:10] = (60000).to_bytes(3, "little")  # an id no dialect has (its CRC cannot be checked)
    return b"".join([b"\x00garbage", *packets[:2], bytes(bad), *packets[2:], bytes(unknown), *packets] * 3)


def test_recorded_telemetry_is_what_pymavlinks_parser_logs(tmp_path):
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    data = _telemetry(mav)
    port = free_port(socket.SOCK_STREAM)
    streamer = Streamer(MavlinkConfig(outputs=(f"tcpin:127.0.0.1:{port}",)), ReceiverConfig(), 0.1, 10.0, tmp_path / "t.tlog",
                        lambda line: None)
    with socket.create_connection(("127.0.0.1", port)) as peer:
        for k in range(0, len(data), 37):  # in pieces that cut packets
            peer.sendall(data[k:k + 37])
        time.sleep(0.2)
        streamer.poll(0.0)
        streamer.close()
    expected, _ = MessageReader().decode("peer", data)  # pymavlink's robust parser, every field decoded
    logged = [m.get_msgbuf() for m in read_tlog(tmp_path / "t.tlog", ["HEARTBEAT", "EKF_STATUS_REPORT", "STATUSTEXT",
                                                                     "GLOBAL_POSITION_INT", "ATTITUDE"], dialect="ardupilotmega")]
    assert logged == [m.get_msgbuf() for m in expected] and len(logged) == 3 * 8
    stats = streamer.stats
    assert dict(stats.received) == {"HEARTBEAT": 6, "EKF_STATUS_REPORT": 6, "STATUSTEXT": 6, "GLOBAL_POSITION_INT": 6}
    assert stats.garbage_bytes > 3 * (len(b"\x00garbage") + 10)  # the garbage, the unknown message
    assert [s["text"] for s in stats.statustext] == ["EKF3 IMU0 is using GPS"] * 6


def test_arduplane_is_asked_for_the_messages_jsbnav_reads(tmp_path):
    parm = write_telemetry_files(tmp_path)
    intervals = dict(line.split() for line in (tmp_path / INTERVALS_FILE).read_text().splitlines())
    assert intervals == {str(getattr(dialect, f"MAVLINK_MSG_ID_{name}")): str(round(1000 / hz)) for name, hz in TELEMETRY_RATES_HZ.items()}
    assert intervals["193"] == "100"  # EKF_STATUS_REPORT at the receiver rate: jsbnav score --autopilot
    settings = dict(line.split() for line in parm.read_text().splitlines() if not line.startswith("#"))
    assert settings["MAV2_EXTRA3"] == settings["SR1_EXTRA3"] == "0" and len(settings) == 19
    assert settings["LOG_FILE_RATEMAX"] == "10"  # its dataflash log at most at the receiver rate
