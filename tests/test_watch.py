"""Watching a flight from a ground station (``--gcs``, jsbnav.autopilots.gcs_forward).

The packet splitter is checked against pymavlink, the true aircraft's messages decoded by pymavlink.
Then the real autopilots: a ground station in its own process (tests/peers/gcs.py, pymavlink's
mavutil on a free UDP port, as QGroundControl listens on 14550) watches ArduPlane SITL and PX4 SITL
flown by ``jsbnav ardupilot`` / ``jsbnav px4``: it hears the autopilot and the true aircraft, its
PARAM_REQUEST_READ is answered with PARAM_VALUE through the forwarder, and jsbnav's own ground
station uploads the mission and arms as without it. A ground station nobody runs (UDP with no
listener, TCP refused) is one line, and the flight completes.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from jsbnav.autopilots.gcs_forward import (
    TRUTH_LABEL,
    TRUTH_PARAMETER,
    TRUTH_RATE_HZ,
    TRUTH_SYSTEM_ID,
    GcsForwarder,
    PacketSplitter,
    TruthVehicle,
)
from jsbnav.autopilots.px4_sitl import load_px4_params
from jsbnav.cli import main
from jsbnav.records.table import read_samples
from jsbnav.samples import Sample, TruthSample

from .helpers import REPO, SCENARIOS, arduplane_runway, free_port

ARDUPILOT_S = 40.0  # simulated seconds: ArduPlane arms in AUTO at about 24 s
PX4_S = 30.0  # PX4 takes its parameters and mission and arms at about 5 s, takes off at about 11 s
PX4_PARAMS = dict(load_px4_params(REPO / "aircraft_configs" / "c172x_gnss" / "px4.params"))


def _packets(mav) -> list[bytes]:
    return [mav.heartbeat_encode(1, 3, 0, 0, 0).pack(mav),
            mav.gps_raw_int_encode(1, 3, 297595260, -951638390, 1310, 100, 100, 2500, 9000, 12).pack(mav),
            mav.statustext_encode(6, b"hello").pack(mav),
            mav.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(mav)]


def test_the_splitter_gives_pymavlinks_packets_whole_whatever_the_chunks():
    v2 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.link_id = 1
    signed.signing.sign_outgoing = True
    packets = _packets(v2) + [bytes(v2.heartbeat_encode(1, 3, 0, 0, 0).pack(v2, force_mavlink1=True))] + _packets(signed)
    assert packets[4][0] == 0xFE and packets[5][2] & 1  # a MAVLink 1 packet, a signed MAVLink 2 one
    stream = b"".join(packets)
    for size in (1, 7, 64, len(stream)):
        splitter = PacketSplitter()
        out = [p for i in range(0, len(stream), size) for p in splitter.split(stream[i:i + size])]
        assert out == packets and splitter.garbage_bytes == 0
    # pymavlink reads each as it was sent
    parser = mavlink2.MAVLink(None)
    assert [m.get_type() for m in parser.parse_buffer(stream)] == [mavlink2.MAVLink(None).parse_buffer(p)[0].get_type()
                                                                    for p in packets]


def test_the_splitter_skips_garbage_and_bad_crcs_and_passes_ids_it_does_not_know():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    good = _packets(mav)
    bad = bytearray(good[1])
    bad[20] ^= 0xFF  # the payload changed: its CRC fails
    unknown = bytearray(good[0])
    unknown[7:10] = (60000).to_bytes(3, "little")  # an id the dialect does not know: no CRC to check against
    splitter = PacketSplitter()
    out = splitter.split(b"\x00\x01junk" + good[0] + bytes(bad) + good[2] + bytes(unknown) + good[3])
    assert out == [good[0], good[2], bytes(unknown), good[3]]
    assert splitter.garbage_bytes == 6 + len(bad)


def _truth(t_s: float) -> TruthSample:
    return TruthSample(t_s, 30.0, 25.0, 16.5, -1.2, 33.4, 29.7595260 + 1e-5 * t_s, -95.1638390, 80.0 + t_s, 81.31 + t_s)


def test_the_true_aircraft_is_a_vehicle_with_its_true_position_at_its_rates():
    truth = TruthVehicle()
    parser = mavlink2.MAVLink(None)
    msgs = [m for k in range(101) for p in truth.due(_truth(k / 10.0)) for m in parser.parse_buffer(p)]
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    positions = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(beats) == 11 and len(positions) == 10 * TRUTH_RATE_HZ + 1  # 0 .. 10 s at 1 Hz and 4 Hz, both ends
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(TRUTH_SYSTEM_ID, 1)}
    # a vehicle to QGroundControl (component 1, a vehicle type) and to pymavlink/MAVProxy (autopilot not INVALID)
    assert beats[0].type == mavlink2.MAV_TYPE_FIXED_WING and beats[0].autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    p = positions[6]
    t = p.time_boot_ms / 1000.0
    assert t == pytest.approx(1.5) and p.lat == round(_truth(t).latitude_deg * 1e7) and p.lon == -951638390
    assert (p.alt, p.relative_alt) == (round(_truth(t).altitude_msl_m * 1000), 1500)  # above the first sample
    assert (p.vx, p.vy, p.vz, p.hdg) == (2500, 1650, -120, 3340)  # cm/s NED, the course in cdeg
    assert parser.parse_buffer(truth.label())[0].text == TRUTH_LABEL
    ask = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    command = parser.parse_buffer(ask.command_long_encode(TRUTH_SYSTEM_ID, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(ask))[0]
    ack = parser.parse_buffer(truth.answer(command)[0])[0]
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (512, mavlink2.MAV_RESULT_UNSUPPORTED, 255, 190)
    listed = parser.parse_buffer(ask.mission_request_list_encode(TRUTH_SYSTEM_ID, 1, 0).pack(ask))[0]
    assert parser.parse_buffer(truth.answer(listed)[0])[0].count == 0
    for request in (ask.param_request_list_encode(TRUTH_SYSTEM_ID, 1), ask.param_request_read_encode(TRUTH_SYSTEM_ID, 1, b"", 0),
                    ask.param_request_read_encode(TRUTH_SYSTEM_ID, 1, TRUTH_PARAMETER.encode(), -1),
                    ask.param_set_encode(TRUTH_SYSTEM_ID, 1, TRUTH_PARAMETER.encode(), 5.0, mavlink2.MAV_PARAM_TYPE_REAL32)):
        value = parser.parse_buffer(truth.answer(parser.parse_buffer(request.pack(ask))[0])[0])[0]
        assert (value.param_id, value.param_value, value.param_count, value.param_index) == (TRUTH_PARAMETER, 1.0, 1, 0)
    other = ask.param_request_read_encode(TRUTH_SYSTEM_ID, 1, b"OTHER", -1)
    assert truth.answer(parser.parse_buffer(other.pack(ask))[0]) == []


def test_ground_stations_nobody_runs_are_one_line_each(tmp_path):
    lines: list[str] = []
    udp, tcp = f"udpout:127.0.0.1:{free_port()}", f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    forwarder = GcsForwarder(f"udpin:127.0.0.1:{free_port()}", [udp, tcp], lines.append, open_now=True)
    try:
        for k in range(300):  # nothing from the autopilot: what goes out is nothing; the links are tried
            forwarder.consume(Sample(k, _truth(k / 10.0), {}, None))
    finally:
        forwarder.close()
    assert [line for line in lines if tcp in line] == [
        f"ground-station forwarding: {tcp}: cannot connect (ECONNREFUSED); retrying every 1 s"]
    assert [line for line in lines if udp in line] == [
        f"ground-station forwarding: {udp}: no ground station was heard from on it (0 bytes sent)"]


# -- the real autopilots -----------------------------------------------------------------------------
class GroundStation:
    """tests/peers/gcs.py in its own process: start it, give its port, stop it, read what it heard."""

    def __init__(self, out: Path, param: str, data_streams: bool = False):
        self.out = out
        argv = [sys.executable, "-m", "tests.peers.gcs", str(out), param] + (["--data-streams"] if data_streams else [])
        self.process = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True)
        self.url = f"udpout:127.0.0.1:{int(self.process.stdout.readline())}"

    def stop(self) -> dict:
        if self.process.poll() is None:
            self.process.terminate()
        self.process.wait(timeout=30)
        return json.loads(self.out.read_text())


def _count(heard: dict, system: int, kind: str) -> int:
    return heard["counts"].get(f"{system}:1:{kind}", 0)


def _assert_the_truth_is_jsbsims(heard: dict, run: Path):
    """The true aircraft's positions are the samples table's true positions at their times."""
    cols = read_samples(run / "samples.csv")
    times = [round(t * 1000) for t in cols["time_s"]]
    assert len(heard["truth_positions"]) >= 10  # its rates: test_the_true_aircraft_is_a_vehicle_with_its_true_..._rates
    for time_ms, lat, lon, relative_alt_mm in heard["truth_positions"]:
        k = times.index(time_ms)
        assert (lat, lon) == (round(cols["true_latitude_deg"][k] * 1e7), round(cols["true_longitude_deg"][k] * 1e7))
        assert relative_alt_mm == round((cols["true_altitude_msl_m"][k] - cols["true_altitude_msl_m"][0]) * 1000)
    assert {"sys": TRUTH_SYSTEM_ID, "text": TRUTH_LABEL} in heard["statustext"]
    assert sorted(heard["truth_answers"]) == ["COMMAND_ACK", "MISSION_COUNT", "PARAM_VALUE"]  # what it asked of the true aircraft
    assert {"sys": TRUTH_SYSTEM_ID, "id": TRUTH_PARAMETER, "value": 1.0} in heard["params"]


ARDUPILOT_SCENARIO = arduplane_runway("arduplane_watched", ARDUPILOT_S,
                                      f'[ardupilot]\nmission = "{SCENARIOS / "ardupilot_box.waypoints"}"\n')
ARDUPILOT_EVENTS = ["uploaded the mission (7 items)", "armed in AUTO: ArduPilot flies the mission"]  # as without a GCS


def _fly_ardupilot(folder: Path, binary: Path, gcs: list[str]) -> dict:
    (folder / "watched.toml").write_text(ARDUPILOT_SCENARIO)
    argv = ["ardupilot", str(folder / "watched.toml"), "--arduplane", str(binary), "--out", str(folder / "run"),
            "--no-plot", "--quiet"]
    code = main(argv + [word for url in gcs for word in ("--gcs", url)])
    summary = json.loads((folder / "run" / "summary.json").read_text())
    assert code == 0, summary["error"]
    return summary


@pytest.mark.sitl
@pytest.mark.slow
def test_a_ground_station_watches_arduplane_and_the_true_aircraft(arduplane_binary, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JSBNAV_ARDUPILOT_DEFAULTS", str(Path(arduplane_binary).parent / "ardupilot-plane.parm"))
    watcher = GroundStation(tmp_path / "gcs.json", "SERIAL1_PROTOCOL", data_streams=True)
    dead_tcp = f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    try:
        summary = _fly_ardupilot(tmp_path, arduplane_binary, [watcher.url, dead_tcp])
    finally:
        heard = watcher.stop()
    assert summary["status"] == "completed"
    assert [e["event"] for e in summary["driver"]["arduplane"]["ground_station"]] == ARDUPILOT_EVENTS
    autopilot = tuple(heard["autopilot"])
    assert autopilot == (1, 1)  # ArduPlane, the first vehicle it heard, before the true aircraft
    for kind in ("HEARTBEAT", "GPS_RAW_INT", "GLOBAL_POSITION_INT"):
        assert _count(heard, 1, kind) > 0, kind
    # ArduPilot's own answer to the ground station's PARAM_REQUEST_READ (aircraft_configs/c172x_gnss/ardupilot.parm)
    assert {"sys": 1, "id": "SERIAL1_PROTOCOL", "value": 2.0} in heard["params"]
    assert _count(heard, TRUTH_SYSTEM_ID, "HEARTBEAT") >= 5
    _assert_the_truth_is_jsbsims(heard, tmp_path / "run")
    forward = summary["gcs_forward"]
    assert forward["packets_to_autopilot"] > 0 and forward["ground_stations"][0]["heard"]
    err = capsys.readouterr().err
    assert err.count(dead_tcp) == 1 and "cannot connect (ECONNREFUSED)" in err  # a dead TCP ground station: one line


@pytest.mark.sitl
@pytest.mark.slow
def test_arduplane_flies_as_before_with_nobody_listening(arduplane_binary, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JSBNAV_ARDUPILOT_DEFAULTS", str(Path(arduplane_binary).parent / "ardupilot-plane.parm"))
    nobody = f"udpout:127.0.0.1:{free_port()}"
    summary = _fly_ardupilot(tmp_path, arduplane_binary, [nobody])
    assert summary["status"] == "completed" and summary["ground_truth"]["simulated_s"] == pytest.approx(ARDUPILOT_S)
    assert [e["event"] for e in summary["driver"]["arduplane"]["ground_station"]] == ARDUPILOT_EVENTS
    forward = summary["gcs_forward"]
    assert forward["packets_to_gcs"] > 0 and not forward["ground_stations"][0]["heard"]
    err = capsys.readouterr().err
    # one line: at the end, or when a send met the kernel's "port unreachable" before a read took it
    assert err.count(nobody) == 1 and ("no ground station was heard from on it" in err or "no listener" in err)


@pytest.mark.sitl
@pytest.mark.slow
def test_a_ground_station_watches_px4_and_the_true_aircraft(px4_binary, tmp_path, capsys):
    text = (SCENARIOS / "px4_runway.toml").read_text().replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    (tmp_path / "px4.toml").write_text(text.replace("duration_s = 200.0", f"duration_s = {PX4_S}"))
    assert f"duration_s = {PX4_S}" in (tmp_path / "px4.toml").read_text()
    watcher = GroundStation(tmp_path / "gcs.json", "FW_AIRSPD_TRIM")
    try:
        code = main(["px4", str(tmp_path / "px4.toml"), "--px4", str(px4_binary), "--out", str(tmp_path / "run"),
                     "--no-plot", "--quiet", "--gcs", watcher.url])
    finally:
        heard = watcher.stop()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert code == 0, summary["error"]
    p = summary["px4"]
    assert summary["status"] == "completed" and p["mission_uploaded_at_s"] is not None and p["armed_at_s"] is not None
    assert p["takeoff_detected_at_s"] is not None and p["params_read_back"] == pytest.approx(p["params_wanted"], rel=1e-6)
    # jsbnav's ground station kept the acknowledgements of its own commands only
    assert {a["command"] for a in p["command_acks"]} <= {mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAV_CMD_NAV_TAKEOFF,
                                                         mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_CMD_DO_SET_MODE}
    px4_id = p["system_id"]
    assert tuple(heard["autopilot"]) == (px4_id, 1)
    for kind in ("HEARTBEAT", "GPS_RAW_INT", "GLOBAL_POSITION_INT"):
        assert _count(heard, px4_id, kind) > 0, kind
    trims = [q["value"] for q in heard["params"] if q["sys"] == px4_id and q["id"] == "FW_AIRSPD_TRIM"]
    assert trims and math.isclose(trims[-1], PX4_PARAMS["FW_AIRSPD_TRIM"])  # and it saw jsbnav's setting of it
    assert _count(heard, TRUTH_SYSTEM_ID, "HEARTBEAT") >= 5
    _assert_the_truth_is_jsbsims(heard, tmp_path / "run")
    assert summary["px4_process"]["gcs_forward"] is True
    assert "ground-station forwarding" in capsys.readouterr().err


@pytest.mark.parametrize("command, env", [("ardupilot", "JSBNAV_ARDUPLANE"), ("px4", "JSBNAV_PX4")])
def test_gcs_needs_the_autopilot_jsbnav_starts_and_a_connection_string(command, env, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(env, raising=False)
    assert main([command, "--gcs", "udpout:127.0.0.1:14550", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jsbnav: --gcs needs the ") and "jsbnav starts" in err[0]
    assert main([command, "--gcs", "udpout:127.0.0.1", "--out", str(tmp_path / "r"), "--quiet"]) == 2  # a usage error
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gcs" in err[0] and "udpout:127.0.0.1: expected HOST:PORT" in err[0], err


class _Peer:
    """A UDP socket on loopback standing in for one end (the autopilot, a ground station) in this process."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.address = None
        self.received = b""

    def read(self) -> bytes:
        try:
            while True:
                data, self.address = self.sock.recvfrom(65536)
                self.received += data
        except BlockingIOError:
            return self.received


def _until(forwarder: GcsForwarder, done, t0_s: float = 0.0) -> float:
    """Step the forwarder a sample at a time (10 Hz of flight time) until ``done()``; a bound of 2000 steps."""
    t = t0_s
    for k in range(2000):
        forwarder.consume(Sample(k, _truth(t), {}, None))
        if done():
            return t
        t += 0.1
    pytest.fail("the forwarder did not get there in 2000 samples")


def test_the_forwarder_passes_packets_as_they_are_and_the_true_aircraft_answers_for_itself():
    autopilot, gcs = _Peer(), _Peer()
    lines: list[str] = []
    forwarder = GcsForwarder(f"udpin:127.0.0.1:{free_port()}", [f"udpout:127.0.0.1:{gcs.port}"], lines.append, open_now=True)
    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    ground = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        sent = _packets(ap)
        autopilot.sock.sendto(b"".join(sent), ("127.0.0.1", int(forwarder.autopilot_url.rsplit(":", 1)[1])))
        _until(forwarder, lambda: b"".join(sent) in gcs.read() and TRUTH_LABEL.encode() in gcs.read())
        assert gcs.read().startswith(b"".join(sent))  # the autopilot's bytes, whole and first
        _until(forwarder, lambda: any(m.get_srcSystem() == TRUTH_SYSTEM_ID and m.get_type() == "GLOBAL_POSITION_INT"
                                      for m in mavlink2.MAVLink(None).parse_buffer(gcs.read()) or ()))
        request = ground.param_request_read_encode(1, 1, b"SERIAL1_PROTOCOL", -1).pack(ground)
        to_truth = ground.command_long_encode(TRUTH_SYSTEM_ID, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(ground)
        before = len(gcs.read())
        gcs.sock.sendto(to_truth + request, gcs.address)
        _until(forwarder, autopilot.read)  # the sample that passes the request on answers the command too
        assert autopilot.read() == request  # as it was sent; what was addressed to the true aircraft stays here
        answers = [m for m in mavlink2.MAVLink(None).parse_buffer(gcs.read()[before:]) if m.get_srcSystem() == TRUTH_SYSTEM_ID]
        assert "COMMAND_ACK" in [m.get_type() for m in answers]
    finally:
        forwarder.close()
    summary = forwarder.summary()["gcs_forward"]
    assert summary["autopilot_system_id"] == 1 and summary["packets_to_autopilot"] == 1 and summary["truth_answers"] == 1
    assert summary["ground_stations"][0]["heard"] and lines[-1].endswith("a ground station (system 255) is on the link")


def test_an_autopilot_with_the_true_aircrafts_system_id_leaves_it_out():
    autopilot, gcs = _Peer(), _Peer()
    lines: list[str] = []
    forwarder = GcsForwarder(f"udpin:127.0.0.1:{free_port()}", [f"udpout:127.0.0.1:{gcs.port}"], lines.append, open_now=True)
    ap = mavlink2.MAVLink(None, srcSystem=TRUTH_SYSTEM_ID, srcComponent=1)
    try:
        beat = ap.heartbeat_encode(1, 3, 0, 0, 0).pack(ap)
        autopilot.sock.sendto(beat, ("127.0.0.1", int(forwarder.autopilot_url.rsplit(":", 1)[1])))
        _until(forwarder, lambda: forwarder.autopilot_system is not None)
        for k in range(50):
            forwarder.consume(Sample(k, _truth(k / 10.0), {}, None))
    finally:
        forwarder.close()
    assert gcs.read() == beat  # the autopilot's, and nothing of a true aircraft
    assert f"ground-station forwarding: the autopilot is system {TRUTH_SYSTEM_ID}, the true aircraft's: the true aircraft " \
           "is left out" in lines
