"""A receiver's jamming indicator reaching what ArduPlane does with it: ``jsbnav ardupilot --gps ubx``
($JSBNAV_ARDUPLANE) on one short runway flight, nominal until a jamming ramp (J/S 10 -> 32 dB, the fix
kept); what ArduPlane made of it is read from the dataflash log it wrote (``RUN/arduplane/logs/*.BIN``,
pymavlink's DFReader) and its telemetry in the run's telemetry.tlog.

What ArduPilot does with the flags (libraries/AP_GPS/AP_GPS_UBLOX.cpp, master of 2025-10, the binary of
shared/sitl): ``_parse_gps`` hands MON-HW (60 or 68 bytes) to ``log_mon_hw``, which writes a UBX1 record
(noisePerMS, jamInd, aPower, agcCnt, and ``config``, its bitmask of unconfigured messages) when the GPS
should be logged (``GPS_Backend::should_log``); nothing else reads jamInd. MON-RF and SEC-SIG are not
parsed; NAV-STATUS is dropped once NAV-PVT is seen (``_unconfigured_messages |= CONFIG_RATE_STATUS``), so
its spoofDetState reaches nothing. No MAVLink message carries either: GPS_RAW_INT has no such field, and
this ArduPilot sends no GNSS_INTEGRITY.
"""

from __future__ import annotations

import bisect
import json
from pathlib import Path

import pytest
from pymavlink import DFReader

from jsbnav.cli import main
from jsbnav.records.table import read_samples

from .helpers import ARDUPLANE_BOX_MISSION, arduPilot_messages, arduplane_runway

pytestmark = pytest.mark.slow  # the flight

JAM_START_S, JAM_END_S = 28.0, 44.0
JS_START_DB, JS_END_DB = 10.0, 32.0  # jamInd 5 -> about 120, a 3D fix all along
DURATION_S = 50.0
GPS_RAW_INT_HZ = 10.0  # MAV2_EXT_STAT of the aircraft's ardupilot.parm, on SERIAL1

SCENARIO = arduplane_runway("arduplane_gps_flags", DURATION_S, f"""
[receiver.jamming]
time_to_fix_s = 2.0

[[receiver.jamming.window]]
start_s = {JAM_START_S}
end_s = {JAM_END_S}
js_db = {JS_START_DB}
js_end_db = {JS_END_DB}
""")


@pytest.fixture(scope="module")
def flight(arduplane_binary, tmp_path_factory):
    folder = tmp_path_factory.mktemp("arduplane_gps_flags")
    (folder / "box.waypoints").write_text(ARDUPLANE_BOX_MISSION)
    (folder / "flags.toml").write_text(SCENARIO)
    run = folder / "run"
    code = main(["ardupilot", str(folder / "flags.toml"), "--arduplane", str(arduplane_binary), "--gps", "ubx", "--mission",
                 str(folder / "box.waypoints"), "--out", str(run), "--no-plot", "--quiet"])
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0, summary["error"]
    logs = summary["driver"]["arduplane"]["dataflash_logs"]
    assert len(logs) == 1, logs
    log = DFReader.DFReader_binary(str(run / logs[0]))
    ubx1 = []
    while (m := log.recv_match(type=["UBX1"])) is not None:
        ubx1.append(m)
    return summary, arduPilot_messages(run / "telemetry.tlog"), read_samples(run / "samples.csv"), ubx1


def test_arduplane_logs_the_receivers_jamming_indicator_as_sent(flight):
    summary, _, cols, ubx1 = flight
    t, sent = cols["time_s"], cols["jam_indicator"]
    assert summary["gps_port"]["messages_sent"].get("MON-HW", 0) >= DURATION_S - 2.0  # once a second
    assert len(ubx1) >= 0.9 * (DURATION_S - 5.0) and {m.Instance for m in ubx1} == {0}
    for m in ubx1:  # each the MON-HW of a sample sent just before ArduPilot logged it (its clock is the flight's)
        logged_s = m.TimeUS * 1e-6
        k = bisect.bisect_right(t, logged_s + 0.05)
        assert any(sent[j] == m.jamInd for j in range(max(0, k - 4), k)), (logged_s, m.jamInd, sent[max(0, k - 4):k])
    before = [m.jamInd for m in ubx1 if m.TimeUS * 1e-6 < JAM_START_S - 0.5]  # logged within a frame of the sample: either side
    during = [m.jamInd for m in ubx1 if JAM_START_S + 1.0 <= m.TimeUS * 1e-6 < JAM_END_S - 0.5]  # (43.999 s: the end's)
    after = [m.jamInd for m in ubx1 if JAM_END_S + 1.0 <= m.TimeUS * 1e-6]
    assert before and set(before) == {0}
    assert during == sorted(during) and during[0] > 0 and during[-1] >= 90  # the ramp, as jsbnav's (J12) gave it
    assert after and set(after) == {0}
    assert max(cols["fix_type"]) == 3 and min(f for x, f in zip(t, cols["fix_type"]) if x >= 5.0) == 3  # the fix kept


def test_only_the_dataflash_log_has_it_and_the_telemetry_keeps_its_rates(flight):
    summary, msgs, _, _ = flight
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert "GPS 1: detected u-blox" in texts and not [s for s in texts if "jam" in s.lower()]
    # SERIAL1's telemetry at jsbnav's rates with --gps too (its GPS lines go in a copy of the aircraft's
    # file, then telemetry.parm: a third file naming no MAVn_ parameter left ArduPlane SITL streaming at 1 Hz)
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    assert len(gps) >= 0.9 * GPS_RAW_INT_HZ * (DURATION_S - 5.0), len(gps)
    assert not [m for m in msgs if m.get_type() == "RAW_IMU"]  # MAV2_RAW_SENS 0
    argv = summary["driver"]["arduplane"]["argv"]
    defaults = argv[argv.index("--defaults") + 1].split(",")
    assert [Path(d).name for d in defaults[-2:]] == ["gps_port.parm", "telemetry.parm"], defaults
    assert not [d for d in defaults if d.endswith("ardupilot.parm")]
