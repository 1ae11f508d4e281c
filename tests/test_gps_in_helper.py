"""Receiver outputs on pseudo-terminals of an unpaced run go with the receivers to the table's
helper process (jsbnav.gnss_protocols.output.HandedOutputs): the pair handed over sends the bytes
the run's own would, the run names the devices, the helper answers a driver on them and sends
every epoch, what its links report reaches the run's warnings, and the symbolic link goes at the end."""

from __future__ import annotations

import io
import os
import threading
import time
import tty

from pyubx2 import POLL, UBXMessage, UBXReader

from jsbnav.gnss_protocols.config import GpsOutputConfig
from jsbnav.gnss_protocols.output import ReceiverOutput, hand_over, open_outputs
from jsbnav.gnss_time import gps_week_and_ms, parse_utc
from jsbnav.records.reading import read_columns
from jsbnav.runner import run_scenario
from jsbnav.samples import Fix, ReceiverIndicators, ReceiverQuality
from jsbnav.scenario import load_scenario

from .helpers import gps_output_scenario

START = parse_utc("2026-01-01T00:00:00Z")
QUALITY = ReceiverQuality(3, 12, 0.8, 1.2, 1.5, 2.5)


def read_pending(fd: int) -> bytes:
    out = bytearray()
    while True:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return bytes(out)
        if not data:
            return bytes(out)
        out += data


def test_a_pty_handed_over_sends_the_bytes_the_runs_own_would(tmp_path):
    """The same fixes through an output that stayed and one handed over (here in one process: the
    helper inherits the same two descriptors), read after each: the same bytes; the adopter owns
    the symbolic link and removes it."""
    link = tmp_path / "gps0"
    kept = ReceiverOutput(GpsOutputConfig("ubx", "pty", rate_hz=5.0), 10.0, START, QUALITY, lambda u, m: None)
    opened = open_outputs((GpsOutputConfig("ubx", f"pty:{link}", rate_hz=5.0),), 10.0, START, QUALITY, None, lambda line: None,
                          announce=lambda line: None)
    handed = hand_over(opened, 10.0, START, QUALITY, None)
    adopted = handed.open(lambda line: None)
    readers = []
    for device in (kept.device, os.path.realpath(link)):
        fd = os.open(device, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        readers.append(fd)
    try:
        streams = [bytearray(), bytearray()]
        for k in range(40):
            fix = Fix(k * 0.1, 47.1 + k * 1e-6, -122.9, 120.5, 100.2, 45.2 + k * 0.01, 270.5, 0.3, -45.1, 0.5, 0.3, False, QUALITY,
                      indicators=ReceiverIndicators(2 if k > 20 else 1, 0, k, 40.0, 0.0, 0, 0))
            kept.consume(fix, k * 0.1)
            adopted.consume(type("S", (), {"truth": type("T", (), {"time_s": k * 0.1})(), "fix": fix, "fix2": None})())
            for stream, fd in zip(streams, readers):
                stream += read_pending(fd)
        assert streams[0] == streams[1] and len([m for _, m in UBXReader(io.BytesIO(bytes(streams[0])))]) == 20 * 5 + 4 * 3  # monitors once a second
        assert adopted.summary()["gps_outputs"][0]["epochs"] == kept.summary()["epochs"] == 20
        assert link.is_symlink()
    finally:
        for fd in readers:
            os.close(fd)
        kept.close()
        adopted.close()
    assert not link.exists()


def test_an_unpaced_run_hands_its_pty_to_the_table_helper_which_answers_the_driver(tmp_path):
    link = tmp_path / "gps0"
    path = gps_output_scenario(tmp_path, f'[[gps_output]]\nprotocol = "ubx"\nlink = "pty:{link}"\nrate_hz = 5.0\n', 30.0)
    got, lines = bytearray(), []

    def driver():
        while not link.exists():
            time.sleep(0.001)
        fd = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        os.write(fd, UBXMessage("MON", "MON-VER", POLL).serialize())
        while link.exists():
            got.extend(read_pending(fd))
            time.sleep(0.0005)
        os.close(fd)

    reader = threading.Thread(target=driver, daemon=True)
    reader.start()
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False, warn=lines.append)
    reader.join(10)
    assert result.summary["timing"]["receivers_in"] == "table helper"
    out = result.summary["gps_outputs"][0]
    assert out["epochs"] == 151 and out["messages_sent"]["NAV-PVT"] == 151 and out["configuration"]["MON-VER poll"] == 1
    messages = [m for _, m in UBXReader(io.BytesIO(bytes(got)), validate=1)]
    assert "MON-VER" in {m.identity for m in messages}  # the helper read the driver's poll and answered it
    week0, tow0 = gps_week_and_ms(START)
    times_ms = {tow0 + round(t * 1000) for t in read_columns(result.samples_path)["time_s"].tolist()}
    itows = [m.iTOW for m in messages if m.identity == "NAV-PVT"]
    assert itows and set(itows) <= times_ms  # every epoch read is one of the table's samples
    assert not link.exists()


def test_what_the_helpers_links_report_is_said_by_the_run(tmp_path):
    """Nobody reads: the pseudo-terminal fills, the helper drops and counts, and the run says it."""
    path = gps_output_scenario(tmp_path, '[[gps_output]]\nprotocol = "ubx"\nlink = "pty"\n', 60.0)
    lines = []
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False, warn=lines.append)
    out = result.summary["gps_outputs"][0]
    assert out["epochs"] == 601 and out["link_problems"]["full"] > 0
    assert any(line.startswith("gps pty: nobody is reading") for line in lines), lines
    assert "gps_warnings" not in result.summary
