"""The receiver outputs (jsbnav.gnss_protocols): every frame decoded by pyubx2 / pynmeagps, not by
jsbnav, and held to the run's table per sample at the protocol's resolution; the packers byte for
byte against the libraries; the rates; the configuration answers a driver waits for; garbage
counted; the pseudo-terminal end to end through `jsbnav run`; a TCP peer that goes away."""

from __future__ import annotations

import csv
import io
import math
import os
import random
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest
from pynmeagps import NMEAReader
from pyubx2 import POLL, SET, UBXMessage, UBXReader

from jsbnav.errors import ConfigError, UsageError
from jsbnav.gnss_protocols.config import GpsOutputConfig, parse_gps_spec
from jsbnav.gnss_protocols.configuration import NmeaConfiguration, UbxConfiguration
from jsbnav.gnss_protocols.frames import FrameSplitter, NmeaSentence, UbxFrame
from jsbnav.gnss_protocols.link import open_receiver_link
from jsbnav.gnss_protocols.nmea import NMEA_SENTENCES, NmeaEncoder, reference_sentence
from jsbnav.gnss_protocols.output import ReceiverOutput
from jsbnav.gnss_protocols.ubx import UBX_MESSAGES, UbxEncoder, reference_frame
from jsbnav.gnss_time import gps_week_and_ms, parse_utc
from jsbnav.mavlink.link import LinkError
from jsbnav.runner import run_scenario
from jsbnav.samples import RECEIVER_NO_FIX, Fix, ReceiverIndicators, ReceiverQuality
from jsbnav.scenario import load_scenario

from .helpers import gps_output_scenario

START = parse_utc("2026-01-01T00:00:00Z")
QUALITY = ReceiverQuality(3, 12, 0.8, 1.2, 1.5, 2.5)


def a_fix(t: float = 12.3456, **changes) -> Fix:
    fix = Fix(t, 47.1234567, -122.98765, 120.5, 100.2, 45.2, 270.5, 0.3, -45.1, 0.5, 0.3, False, QUALITY)
    return fix._replace(**changes)


def ubx_messages(data: bytes) -> list:
    return [msg for _, msg in UBXReader(io.BytesIO(data), validate=1)]  # validate: the checksum is checked


def nmea_messages(data: bytes) -> list:
    return [msg for _, msg in NMEAReader(io.BytesIO(data), validate=1)]  # the checksum is checked


# -- the encoders, against the libraries -------------------------------------------------------------

FIXES = [a_fix(), a_fix(state=RECEIVER_NO_FIX), a_fix(latitude_deg=-33.9, longitude_deg=151.2, quality=QUALITY._replace(fix_type=2, satellites=5)),
         a_fix(quality=QUALITY._replace(fix_type=6)), a_fix(indicators=ReceiverIndicators(3, 3, 200, 30.0, 0.5, -1024, 2)),
         a_fix(ground_speed_mps=0.0, course_deg=359.999999)]


@pytest.mark.parametrize("fix", FIXES)
def test_the_ubx_packer_is_pyubx2_byte_for_byte(fix):
    fast, reference = UbxEncoder(START, QUALITY), UbxEncoder(START, QUALITY, reference_frame)
    assert fast.epoch(fix, UBX_MESSAGES, 20.0) == reference.epoch(fix, UBX_MESSAGES, 20.0)


@pytest.mark.parametrize("fix", FIXES)
def test_the_nmea_packer_is_pynmeagps_byte_for_byte(fix):
    fast, reference = NmeaEncoder(START, QUALITY, "GP"), NmeaEncoder(START, QUALITY, "GP", reference_sentence)
    assert fast.epoch(fix, NMEA_SENTENCES) == reference.epoch(fix, NMEA_SENTENCES)


def test_ubx_fields_in_their_units_and_the_faults_of_the_indicators():
    fix = a_fix(indicators=ReceiverIndicators(spoofing_state=3, jamming_state=2, jamming_indicator=150, time_offset_s=0.25,
                                              week_offset=-1024, leap_seconds_error_s=2))
    got = {m.identity: m for m in ubx_messages(UbxEncoder(START, QUALITY).epoch(fix, UBX_MESSAGES, 12.5))}
    assert list(got) == list(UBX_MESSAGES)
    pvt = got["NAV-PVT"]
    assert (pvt.fixType, pvt.gnssFixOk, pvt.numSV, pvt.hAcc, pvt.vAcc, pvt.sAcc) == (3, 1, 12, 1500, 2500, 300)
    assert pvt.lat == pytest.approx(47.1234567, abs=0.6e-7) and pvt.lon == pytest.approx(-122.98765, abs=0.6e-7)
    assert (pvt.hMSL, pvt.height, pvt.velN, pvt.velE, pvt.velD, pvt.gSpeed) == (120500, 100200, 300, -45100, 500, 45200)
    assert pvt.headMot == pytest.approx(270.5, abs=1e-5) and pvt.pDOP == pytest.approx(math.hypot(0.8, 1.2), abs=0.006)
    assert pvt.headAcc == pytest.approx(math.degrees(math.atan2(0.3, 45.2)), abs=1e-5)
    week, tow_ms = gps_week_and_ms(START + 12.3456 + 0.25)  # the time fault moves the stamp
    assert got["NAV-TIMEGPS"].week == week - 1024 and got["NAV-TIMEGPS"].leapS == 20
    raw = UbxEncoder(START, QUALITY).epoch(fix, ("NAV-TIMEGPS",), 12.5)
    assert int.from_bytes(raw[6:10], "little") == tow_ms  # iTOW, ms (pyubx2 shows it as a time of day)
    utc = got["NAV-TIMEUTC"]  # 1024 weeks early (the rollover), and 2 s early (the leap seconds it believes)
    expected = time.gmtime(START + 12.3456 + 0.25 - 1024 * 604800 - 2)
    assert (utc.year, utc.month, utc.day, utc.hour, utc.min, utc.sec) == expected[:6]
    assert got["NAV-STATUS"].spoofDetState == 3 and got["SEC-SIG"].spoofingState == 3
    assert got["SEC-SIG"].jammingState == 2 and got["MON-HW"].jammingState == 2 and got["MON-HW"].jamInd == 150
    assert got["MON-RF"].jammingState_01 == 2 and got["MON-RF"].jamInd_01 == 150


def test_a_fix_loss_is_no_fix_in_every_message():
    fix = a_fix(state=RECEIVER_NO_FIX)
    got = {m.identity: m for m in ubx_messages(UbxEncoder(START, QUALITY).epoch(fix, UBX_MESSAGES, 1.0))}
    pvt = got["NAV-PVT"]
    assert (pvt.fixType, pvt.gnssFixOk, pvt.numSV, pvt.hAcc, pvt.invalidLlh, pvt.pDOP) == (0, 0, 0, 2**32 - 1, 1, 99.99)
    assert got["NAV-STATUS"].gpsFix == 0 and got["NAV-STATUS"].gpsFixOk == 0
    sentences = {m.msgID: m for m in nmea_messages(NmeaEncoder(START, QUALITY).epoch(fix, NMEA_SENTENCES))}
    assert sentences["GGA"].quality == 0 and sentences["GGA"].lat == "" and sentences["RMC"].status == "V"
    assert sentences["GSA"].navMode == 1 and sentences["VTG"].posMode == "N"


def test_nmea_talker_checksums_and_fields():
    data = NmeaEncoder(START, QUALITY, "GP").epoch(a_fix(), NMEA_SENTENCES)
    lines = data.split(b"\r\n")[:-1]
    assert [line[1:6] for line in lines] == [b"GP" + s.encode() for s in NMEA_SENTENCES]
    for line in lines:  # the checksum computed here, independently: XOR between $ and *
        body, _, checksum = line[1:].decode().partition("*")
        value = 0
        for c in body.encode():
            value ^= c
        assert checksum == f"{value:02X}"
    got = {m.msgID: m for m in nmea_messages(data)}
    assert got["GGA"].lat == pytest.approx(47.1234567, abs=1e-5 / 60) and got["GGA"].lon == pytest.approx(-122.98765, abs=1e-5 / 60)
    assert (got["GGA"].quality, got["GGA"].numSV, got["GGA"].HDOP, got["GGA"].alt) == (1, 12, 0.8, 120.5)
    assert got["GGA"].sep == pytest.approx(100.2 - 120.5, abs=0.05)
    assert got["RMC"].spd == pytest.approx(45.2 / (1852 / 3600), abs=0.0005) and got["RMC"].cog == 270.5
    assert got["VTG"].sogk == pytest.approx(45.2 * 3.6, abs=0.0005)
    assert (got["GSA"].PDOP, got["GSA"].HDOP, got["GSA"].VDOP) == (round(math.hypot(0.8, 1.2), 2), 0.8, 1.2)
    assert got["GST"].stdLat == pytest.approx(1.5 / math.sqrt(2), abs=0.005) and got["GST"].stdAlt == 2.5
    assert (got["ZDA"].day, got["ZDA"].month, got["ZDA"].year) == (1, 1, 2026)
    assert got["ZDA"].time.second == 12 and got["ZDA"].time.microsecond == 340000  # hhmmss.ss, truncated


# -- the streaming parser ---------------------------------------------------------------------------

def test_garbage_is_counted_and_every_frame_between_it_is_found():
    rng = random.Random(7)
    frames = [UBXMessage("CFG", "CFG-RATE", SET, measRate=200, navRate=1, timeRef=0).serialize(),
              UBXMessage("MON", "MON-VER", POLL).serialize(), b"$PUBX,40,GSV,0,0,0,0,0,0*59\r\n",
              UBXMessage("CFG", "CFG-MSG", POLL, msgClass=1, msgID=7).serialize()]
    noise_bytes = bytes(b for b in range(256) if b not in (0xB5, ord("$")))
    corrupted = bytearray(frames[0])
    corrupted[-1] ^= 0xFF  # a bad checksum: skipped, counted, and the frame after it still found
    stream, garbage = b"", 0
    for i in range(40):
        noise = bytes(rng.choice(noise_bytes) for _ in range(rng.randrange(0, 30)))
        garbage += len(noise)
        stream += noise + frames[i % len(frames)]
        if i == 20:
            stream += bytes(corrupted)
            garbage += len(corrupted)
    splitter, found, i = FrameSplitter(), [], 0
    while i < len(stream):  # cut anywhere, as reads of a link cut
        n = rng.randrange(1, 50)
        found += splitter.feed(stream[i:i + n])
        i += n
    assert len(found) == 40 and splitter.garbage_bytes == garbage and splitter.bad_checksums == 1
    assert [isinstance(f, NmeaSentence) for f in found] == [i % 4 == 2 for i in range(40)]
    assert found[0] == UbxFrame(0x06, 0x08, bytes.fromhex("c80001000000"))


def test_a_flood_of_garbage_is_never_fatal():
    splitter = FrameSplitter()
    rng = random.Random(3)
    blob = bytes(rng.randrange(256) for _ in range(200_000))
    for i in range(0, len(blob), 4096):
        splitter.feed(blob[i:i + 4096])
    splitter.feed(UBXMessage("MON", "MON-VER", POLL).serialize() * 2)  # then a driver that talks sense again
    assert splitter.garbage_bytes > 190_000
    assert splitter.feed(UBXMessage("MON", "MON-VER", POLL).serialize())[-1] == UbxFrame(0x0A, 0x04, b"")


# -- the configuration answers ------------------------------------------------------------------------

def ubx_config(**kw) -> UbxConfiguration:
    rates = {name: 1 for name in UBX_MESSAGES}
    return UbxConfiguration(rates, 100, 38400, **kw)


def ask(config, message: bytes) -> list:
    (frame,) = FrameSplitter().feed(message)
    return ubx_messages(config.answer(frame).reply)


def valset(*pairs: tuple[str, int]) -> bytes:
    return UBXMessage.config_set(1, 0, list(pairs)).serialize()


def test_px4s_boot_sequence_is_answered_as_a_zed_f9p():
    """PX4-GPSDrivers' ubx.cpp: VALSET (protocol 27+ if acknowledged), MON-VER, then VALSETs of its configuration."""
    config = ubx_config()
    assert [m.identity for m in ask(config, valset(("CFG_UART1INPROT_UBX", 1), ("CFG_UART1OUTPROT_NMEA", 0)))] == ["ACK-ACK"]
    (ver,) = ask(config, UBXMessage("MON", "MON-VER", POLL).serialize())
    assert ver.hwVersion.rstrip(b"\0") == b"00190000"
    extensions = [getattr(ver, f"extension_{i:02d}").rstrip(b"\0") for i in range(1, 7)]
    assert b"PROTVER=27.12" in extensions and b"MOD=ZED-F9P" in extensions
    answer = ask(config, valset(("CFG_RATE_MEAS", 200), ("CFG_MSGOUT_UBX_NAV_PVT_UART1", 1), ("CFG_MSGOUT_UBX_NAV_DOP_UART1", 2),
                                ("CFG_MSGOUT_UBX_MON_RF_UART1", 0)))
    assert [m.identity for m in answer] == ["ACK-ACK"] and answer[0].msgID == 0x8A
    assert config.meas_rate_ms == 200 and config.rates["NAV-DOP"] == 2 and config.rates["MON-RF"] == 0
    (value, ack) = ask(config, UBXMessage.config_poll(0, 0, ["CFG_RATE_MEAS", "CFG_MSGOUT_UBX_NAV_DOP_UART1"]).serialize())
    assert value.identity == "CFG-VALGET" and value.CFG_RATE_MEAS == 200 and value.CFG_MSGOUT_UBX_NAV_DOP_UART1 == 2
    assert ack.identity == "ACK-ACK"


def test_ardupilots_polls_read_back_what_it_set():
    """AP_GPS_UBLOX: it polls, compares with what it wants, sets, polls again until they agree."""
    config = ubx_config()
    poll_msg = UBXMessage("CFG", "CFG-MSG", POLL, msgClass=0x01, msgID=0x20).serialize()  # NAV-TIMEGPS
    rate, ack = ask(config, poll_msg)
    assert rate.identity == "CFG-MSG" and rate.rateUART1 == 1 and ack.identity == "ACK-ACK"
    ask(config, UBXMessage("CFG", "CFG-MSG", SET, msgClass=0x01, msgID=0x20, rateUART1=5).serialize())
    assert ask(config, poll_msg)[0].rateUART1 == 5 and config.rates["NAV-TIMEGPS"] == 5
    (prt, _) = ask(config, UBXMessage("CFG", "CFG-PRT", POLL).serialize())
    assert prt.portID == 1 and prt.baudRate == 38400 and prt.outUBX == 1
    (rate_poll, _) = ask(config, UBXMessage("CFG", "CFG-RATE", POLL).serialize())
    assert rate_poll.measRate == 100
    ask(config, UBXMessage("CFG", "CFG-RATE", SET, measRate=200, navRate=1, timeRef=0).serialize())
    assert ask(config, UBXMessage("CFG", "CFG-RATE", POLL).serialize())[0].measRate == 200
    (nav5, _) = ask(config, UBXMessage("CFG", "CFG-NAV5", POLL).serialize())
    assert nav5.dynModel == 0
    ask(config, UBXMessage("CFG", "CFG-NAV5", SET, dyn=1, minEl=1, dynModel=8, minElev=5).serialize())
    nav5 = ask(config, UBXMessage("CFG", "CFG-NAV5", POLL).serialize())[0]
    assert (nav5.dynModel, nav5.minElev, nav5.fixMode) == (8, 5, 3)  # only what the mask named changed


def test_what_a_receiver_refuses_is_nak():
    config = ubx_config()
    (nak,) = ask(config, valset(("CFG_UART1OUTPROT_UBX", 0)))  # the stream would switch protocol
    assert nak.identity == "ACK-NAK" and config.counts["CFG-VALSET refused"] == 1
    content = bytes((0x06, 0x7F, 1, 0, 1))  # CFG 0x7F: no such message
    ck_a = sum(content) & 0xFF
    ck_b = sum(sum(content[:i + 1]) for i in range(len(content))) & 0xFF
    (nak,) = ask(config, b"\xb5\x62" + content + bytes((ck_a, ck_b)))
    assert nak.identity == "ACK-NAK"
    prt = UBXMessage("CFG", "CFG-PRT", SET, portID=1, baudRate=115200, charLen=3, nStopBits=0, inUBX=1, outNMEA=1).serialize()
    assert ask(config, prt)[0].identity == "ACK-NAK" and config.baud == 38400  # UBX out off: refused, nothing changed
    prt = UBXMessage("CFG", "CFG-PRT", SET, portID=1, baudRate=115200, charLen=3, nStopBits=0, inUBX=1, outUBX=1).serialize()
    assert ask(config, prt)[0].identity == "ACK-ACK" and config.baud == 115200 and config.baud_change == 115200


def test_a_ublox_takes_ardupilots_pubx41_baud_change():
    config = ubx_config()
    (sentence,) = FrameSplitter().feed(b"$PUBX,41,1,0023,0001,115200,0*1C\r\n")  # AP_GPS's UBLOX_SET_BINARY_115200
    assert config.answer_sentence(sentence).reply == b"" and config.baud == 115200 and config.baud_change == 115200


def test_nmea_commands_acknowledged_where_a_receiver_would():
    config = NmeaConfiguration({name: 1 for name in NMEA_SENTENCES}, 1000, 9600)

    def tell(text: str) -> bytes:
        body = text[1:]
        value = 0
        for c in body.encode():
            value ^= c
        (sentence,) = FrameSplitter().feed(f"{text}*{value:02X}\r\n".encode())
        return config.answer(sentence).reply

    reply = tell("$PMTK220,200")
    assert reply.startswith(b"$PMTK001,220,3*") and config.meas_rate_ms == 200
    assert len(nmea_messages(reply)) == 1  # its checksum holds for pynmeagps
    assert tell("$PUBX,40,GST,0,0,0,0,0,0") == b"" and config.rates["GST"] == 0  # u-blox does not answer PUBX,40
    tell("$PUBX,41,1,0007,0003,115200,0")  # out: UBX and NMEA
    assert config.baud == 115200
    assert tell("$PUBX,41,1,0007,0001,9600,0") == b"" and config.counts["PUBX,41 refused"] == 1  # UBX only: NMEA out off


# -- the output stage: rates, end to end ---------------------------------------------------------------

def read_all(fd: int, quiet_s: float = 0.2, max_s: float = 1.0) -> bytes:
    """What arrives until ``quiet_s`` without anything, or ``max_s`` in all."""
    data, deadline = b"", time.monotonic() + max_s
    while time.monotonic() < deadline and select.select([fd], [], [], quiet_s)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        data += chunk
    return data


def test_the_rate_the_monitors_once_a_second_and_a_driver_that_changes_it():
    out = ReceiverOutput(GpsOutputConfig("ubx", "pty", rate_hz=5.0), 10.0, START, QUALITY, lambda u, m: None)
    try:
        driver = os.open(out.device, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(driver)
        for k in range(20):  # 2 s of samples at 10 Hz
            out.consume(a_fix(t=k / 10), k / 10)
        got = ubx_messages(read_all(driver))
        pvt = [m for m in got if m.identity == "NAV-PVT"]
        assert len(pvt) == 10 and sum(m.identity == "MON-RF" for m in got) == 2
        os.write(driver, UBXMessage("CFG", "CFG-RATE", SET, measRate=100, navRate=1, timeRef=0).serialize())
        time.sleep(0.05)
        for k in range(20, 30):
            out.consume(a_fix(t=k / 10), k / 10)
        got = ubx_messages(read_all(driver))
        assert got[0].identity == "ACK-ACK" and sum(m.identity == "NAV-PVT" for m in got) == 10
        os.close(driver)
    finally:
        out.close()


EVENTS = """[[receiver.event]]
kind = "outage"
start_s = 10.0
end_s = 14.0
time_to_fix_s = 1.0
[[receiver.event]]
kind = "degraded"
start_s = 18.0
end_s = 22.0
fix_type = 2
satellites = 5
"""


def scenario_file(tmp_path: Path, outputs: str, duration_s: float = 30.0) -> Path:
    return gps_output_scenario(tmp_path, outputs, duration_s, EVENTS)


class Collector(threading.Thread):
    """A TCP server of the test's own that takes one connection and keeps all it gets."""

    def __init__(self):
        super().__init__(daemon=True)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.data = bytearray()

    def run(self):
        conn, _ = self.server.accept()
        with conn:
            while chunk := conn.recv(65536):
                self.data += chunk
        self.server.close()


def test_every_frame_decoded_independently_equals_the_table(tmp_path):
    ubx, nmea = Collector(), Collector()
    ubx.start(), nmea.start()
    path = scenario_file(tmp_path, f"""
[[gps_output]]
protocol = "ubx"
link = "tcp:127.0.0.1:{ubx.port}"
[[gps_output]]
protocol = "nmea"
link = "tcp:127.0.0.1:{nmea.port}"
rate_hz = 5.0
talker = "GP"
""")
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False)
    ubx.join(10), nmea.join(10)
    with open(result.run_dir / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 301
    pvts = [m for m in ubx_messages(bytes(ubx.data)) if m.identity == "NAV-PVT"]
    raw_itow = [int.from_bytes(f[0:4], "little") for f in bytes(ubx.data).split(b"\xb5\x62\x01\x07\x5c\x00")[1:]]
    assert len(pvts) == len(rows) == len(raw_itow)
    week0, tow0 = gps_week_and_ms(START)
    outage = degraded = 0
    for row, pvt, itow in zip(rows, pvts, raw_itow):
        t = float(row["time_s"])
        assert itow == tow0 + round(t * 1000)
        if int(row["receiver_state"]) == RECEIVER_NO_FIX:
            outage += 1
            assert (pvt.fixType, pvt.gnssFixOk, pvt.numSV) == (0, 0, 0)
            continue
        degraded += int(row["fix_type"]) == 2
        assert (pvt.fixType, pvt.numSV) == (int(row["fix_type"]), int(row["satellites"]))
        assert pvt.lat == pytest.approx(float(row["true_latitude_deg"]), abs=0.51e-7)
        assert pvt.lon == pytest.approx(float(row["true_longitude_deg"]), abs=0.51e-7)
        assert pvt.hMSL == round(float(row["true_altitude_msl_m"]) * 1000)
        assert pvt.gSpeed == round(float(row["measured_ground_speed_mps"]) * 1000)
    assert outage == 50 and degraded == 40  # [10, 15) s without a fix, [18, 22) s degraded
    sentences = nmea_messages(bytes(nmea.data))
    gga = [m for m in sentences if m.msgID == "GGA"]
    assert len(gga) == 151 and all(m.talker == "GP" for m in sentences)
    for row, m in zip(rows[::2], gga):  # 5 Hz: every other sample
        t = float(row["time_s"])
        assert m.time.second + m.time.microsecond * 1e-6 == pytest.approx(t % 60, abs=0.006)
        if int(row["receiver_state"]) == RECEIVER_NO_FIX:
            assert m.quality == 0
            continue
        assert m.lat == pytest.approx(float(row["true_latitude_deg"]), abs=0.51e-5 / 60)
        assert m.lon == pytest.approx(float(row["true_longitude_deg"]), abs=0.51e-5 / 60)
        assert m.alt == pytest.approx(float(row["true_altitude_msl_m"]), abs=0.051)
        assert m.numSV == int(row["satellites"])
    summary = result.summary["gps_outputs"]
    assert summary[0]["messages_sent"]["NAV-PVT"] == 301 and summary[0]["messages_sent"]["MON-RF"] == 31
    assert summary[1]["epochs"] == 151 and summary[1]["link_problems"] == {}


def test_jsbnav_run_names_its_pty_and_a_driver_configures_the_receiver_through_it(tmp_path):
    path = scenario_file(tmp_path, "", duration_s=12.0)
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "run", str(path), "--gps", f"ubx:pty:{tmp_path / 'gps0'}",
                             "--realtime", "2", "--no-plot", "--quiet", "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first.startswith("jsbnav: ubx receiver on /dev/pts/") and str(tmp_path / "gps0") in first
        device = first.split()[4]
        driver = os.open(str(tmp_path / "gps0"), os.O_RDWR | os.O_NOCTTY)
        assert os.path.realpath(tmp_path / "gps0") == device
        tty.setraw(driver)
        read_all(driver, 0.3)  # what waited in the terminal's buffer
        os.write(driver, b"\x00garbage\xb5" + UBXMessage("MON", "MON-VER", POLL).serialize()
                 + valset(("CFG_RATE_MEAS", 200)))
        deadline, got = time.monotonic() + 10, []
        while time.monotonic() < deadline and not {"MON-VER", "ACK-ACK"} <= {m.identity for m in got}:
            got += ubx_messages(read_all(driver, 0.3))
        assert {"MON-VER", "ACK-ACK", "NAV-PVT"} <= {m.identity for m in got}
        os.close(driver)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    import json

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())["gps_outputs"][0]
    assert summary["received"]["garbage_bytes"] >= 9 and summary["configuration"]["MON-VER poll"] == 1
    assert summary["measurement_period_ms"] == 200
    assert not (tmp_path / "gps0").exists()  # the symbolic link goes with the run


def test_a_tcp_peer_that_goes_away_is_a_counted_warning():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    reports = []
    out = ReceiverOutput(GpsOutputConfig("nmea", f"tcp:127.0.0.1:{port}"), 10.0, START, QUALITY, lambda u, m: reports.append((u, m)))
    try:
        conn, _ = server.accept()
        out.consume(a_fix(t=0.0), 0.0)
        assert conn.recv(65536).startswith(b"$GNGGA")
        conn.close()
        server.close()
        deadline, k = time.monotonic() + 10, 1
        while "lost" not in out.link.problem_counts and time.monotonic() < deadline:
            out.consume(a_fix(t=k / 10), k / 10)
            k += 1
            time.sleep(0.01)
        for j in range(k, k + 20):  # the run goes on; nothing raises
            out.consume(a_fix(t=j / 10), j / 10)
    finally:
        out.close()
    assert out.link.problem_counts["lost"] == 1
    assert [m for u, m in reports if "lost" in m or "closed" in m] and all(u == f"tcp:127.0.0.1:{port}" for u, _ in reports)


# -- bad input ---------------------------------------------------------------------------------------

def test_links_that_cannot_be_opened_are_one_line_naming_the_device(monkeypatch):
    with pytest.raises(LinkError, match=r"^/dev/ttyNOSUCH0: no such device"):
        open_receiver_link("/dev/ttyNOSUCH0", lambda u, m: None, time.monotonic)
    with pytest.raises(ConfigError, match="baud rate '12345' is not one a receiver uses"):
        GpsOutputConfig("ubx", "/dev/ttyUSB0,12345")
    monkeypatch.delattr(os, "openpty")
    with pytest.raises(LinkError, match="^pty: this platform has no pseudo-terminals"):
        open_receiver_link("pty", lambda u, m: None, time.monotonic)


def test_the_grammar_and_a_stream_that_would_switch_protocol(tmp_path):
    assert parse_gps_spec("nmea@5:tcpin:127.0.0.1:5780") == GpsOutputConfig("nmea", "tcpin:127.0.0.1:5780", 5.0)
    assert parse_gps_spec("ubx:/dev/ttyUSB0,115200").baud == 115200
    for bad in ("ubx", "rtcm:pty", "ubx@x:pty", "ubx@0:pty", "ubx:udpout:nowhere"):
        with pytest.raises(ConfigError):
            parse_gps_spec(bad)
    scenario = load_scenario(scenario_file(tmp_path, ""))
    with pytest.raises(UsageError, match="one link carries one protocol"):
        scenario.with_gps(["ubx:tcpin:127.0.0.1:5790", "nmea:tcpin:127.0.0.1:5790"])
    with pytest.raises(UsageError, match="must divide the receiver's rate"):
        scenario.with_gps(["ubx@3:pty"])
    run = subprocess.run([sys.executable, "-m", "jsbnav", "run", "--gps", "ubx"], capture_output=True, text=True)
    assert run.returncode == 2 and "--gps" in run.stderr and "Traceback" not in run.stderr


def test_time_and_output_faults_are_what_the_receiver_sends(tmp_path):
    """A time jump shows in NAV-PVT's iTOW, a week rollover in NAV-TIMEGPS's week, and a withheld
    fix (intermittent output) is an epoch with no frame at all: the table's reported columns."""
    ubx = Collector()
    ubx.start()
    path = scenario_file(tmp_path, f"""
[[receiver.time_fault]]
kind = "time_jump"
start_s = 24.0
end_s = 26.0
offset_s = 1.5
[[receiver.time_fault]]
kind = "week_rollover"
start_s = 26.0
end_s = 27.0
[[receiver.time_fault]]
kind = "intermittent"
start_s = 27.0
end_s = 30.0
withheld_share = 0.5
[[gps_output]]
protocol = "ubx"
link = "tcp:127.0.0.1:{ubx.port}"
""")
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False)
    ubx.join(10)
    with open(result.run_dir / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    sent = [r for r in rows if r["reported_withheld"] == "0"]
    assert 0 < len(rows) - len(sent) < 30  # some of the 30 samples of [27, 30) s withheld
    messages = ubx_messages(bytes(ubx.data))
    pvts = [m for m in messages if m.identity == "NAV-PVT"]
    timegps = [m for m in messages if m.identity == "NAV-TIMEGPS"]
    assert len(pvts) == len(timegps) == len(sent) == result.summary["gps_outputs"][0]["epochs"] - result.summary["gps_outputs"][0]["epochs_withheld"]
    week0, tow0 = gps_week_and_ms(START)
    for row, pvt, tg in zip(sent, pvts, timegps):
        t = float(row["time_s"])
        jump_ms = 1500 if 24.0 <= t < 26.0 else 0
        assert pvt.iTOW == tow0 + round(t * 1000) + jump_ms == round(float(row["reported_time_s"]) * 1000) + tow0
        assert tg.week == week0 - (1024 if 26.0 <= t < 27.0 else 0)
