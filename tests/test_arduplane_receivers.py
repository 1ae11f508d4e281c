"""The receiver beyond the paper against the real ArduPlane SITL ($JSBNAV_ARDUPLANE): one flight of
the runway mission with two receivers (GPS1_TYPE and GPS2_TYPE 14: GPS_INPUT gps_id 0 and 1), GPS 1
glitching 60 m north and later losing its fix while GPS 2 stays good. Everything asserted comes from
ArduPilot's own telemetry in the run's telemetry.tlog, set against the samples table. GPS 1 is
ArduPilot's primary while it has a 3D fix (GPS_AUTO_SWITCH 4), GPS 2 its fallback.

What ArduPilot says, from its sources (ArduPilot master, libraries/): AP_GPS_MAV takes GPS_INPUT's
fix type as the GPS status (no fix: status 1, the EKF stops using that GPS) and AP_GPS announces
each instance ("GPS %d: detected %s"); ArduPlane streams GPS 1 as GPS_RAW_INT and GPS 2 as GPS2_RAW.
EKF3's EKF_STATUS_REPORT gives pos_horiz_variance = sqrt(position innovation test ratio), above 1
when the innovation fails its gate, and the flag EKF_GPS_GLITCHING (1 << 15) while the innovations
have failed for a second (gpsAccuracyGood false; it clears after ten seconds of passing,
AP_NavEKF3_VehicleStatus.cpp); AP_AHRS says "AHRS: DCM active" when it stops trusting the EKF and
"AHRS: EKF3 active" when it takes it back (after EKF3 has reset its position to the GPS).
"""

from __future__ import annotations

import json
import os

import pytest

from jsbnav.cli import main
from jsbnav.records.table import read_samples
from jsbnav.units import degrees_latitude_per_m

from .helpers import (
    ARDUPLANE_BOX_MISSION,
    SPEED_ONLY_SECOND_RECEIVER,
    arduPilot_messages,
    arduplane_runway,
    north_glitch,
    receiver_outage,
)

pytestmark = pytest.mark.slow  # every test reads the one flight

GLITCH_M, GLITCH_START_S, GLITCH_END_S = 60.0, 74.0, 89.0  # GPS 1 only, once the takeoff is over (~69 s)
OUTAGE_START_S, OUTAGE_END_S, TIME_TO_FIX_S = 94.0, 104.0, 2.0  # GPS 1 only
DURATION_S = 112.0
EKF_POS_HORIZ_ABS, EKF_GPS_GLITCHING = 16, 1 << 15  # MAVLink EKF_STATUS_FLAGS

SCENARIO = arduplane_runway("arduplane_receivers", DURATION_S, north_glitch(GLITCH_START_S, GLITCH_END_S, GLITCH_M),
                            receiver_outage(OUTAGE_START_S, OUTAGE_END_S, TIME_TO_FIX_S), SPEED_ONLY_SECOND_RECEIVER)


@pytest.fixture(scope="module")
def flight(arduplane_binary, tmp_path_factory):
    folder = tmp_path_factory.mktemp("arduplane_receivers")
    (folder / "box.waypoints").write_text(ARDUPLANE_BOX_MISSION)
    (folder / "receivers.toml").write_text(SCENARIO)
    # GPS 2 is a MAVLink GPS too (GPS_INPUT gps_id 1). Which GPS the EKF takes is ArduPilot's choice
    # (AP_GPS::update_primary): GPS_AUTO_SWITCH 4 keeps GPS_PRIMARY (GPS 1) while it has a 3D fix and
    # falls back to the best other one when it has not; the default, 1 (UseBest), may start on either
    # of two equal receivers, and then GPS 1's glitch would never reach the EKF.
    (folder / "gps2.parm").write_text("GPS2_TYPE 14\nGPS_AUTO_SWITCH 4\nGPS_PRIMARY 0\n")
    defaults = [p for p in os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS", "").split(",") if p] + [str(folder / "gps2.parm")]
    code = main(["ardupilot", str(folder / "receivers.toml"), "--arduplane", str(arduplane_binary), "--mission",
                 str(folder / "box.waypoints"), "--defaults", ",".join(defaults), "--out", str(folder / "run"),
                 "--no-plot", "--quiet"])
    run = folder / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0, summary["error"]
    msgs = arduPilot_messages(run / "telemetry.tlog")
    return summary, {kind: [m for m in msgs if m.get_type() == kind] for kind in {m.get_type() for m in msgs}}, \
        read_samples(run / "samples.csv")


def test_the_two_receivers_are_arduplanes_gps_1_and_gps_2(flight):
    summary, msgs, cols = flight
    assert summary["status"] == "completed" and summary["mavlink"]["sent"]["GPS_INPUT"] == 2 * len(cols["time_s"])
    texts = [m.text for m in msgs["STATUSTEXT"]]
    assert "GPS 1: detected MAV" in texts and "GPS 2: detected MAV" in texts
    gps1 = [m for m in msgs["GPS_RAW_INT"] if m.fix_type >= 3]
    gps2 = [m for m in msgs["GPS2_RAW"] if m.t > 10.0]
    assert len(gps2) > 5 * (DURATION_S - 10.0) and all(m.fix_type >= 3 for m in gps2)  # GPS 2 never failed
    # During the glitch ArduPilot's two GPSs are 60 m apart north-south, GPS 1 north: each is its own receiver.
    per_m = degrees_latitude_per_m(cols["true_latitude_deg"][0]) * 1e7
    apart = [(m1.lat - m2.lat) / per_m for m1 in gps1 for m2 in gps2
             if GLITCH_START_S + 1.0 <= m1.t < GLITCH_END_S and abs(m1.t - m2.t) < 0.01]
    before = [(m1.lat - m2.lat) / per_m for m1 in gps1 for m2 in gps2
              if GLITCH_START_S - 10.0 <= m1.t < GLITCH_START_S and abs(m1.t - m2.t) < 0.01]
    assert len(apart) > 20 and min(apart) > GLITCH_M - 8.0 and max(apart) < GLITCH_M + 8.0
    assert before and max(abs(d) for d in before) < 5.0  # (the aircraft moves ~30 m between two samples: same-time pairs only)


def test_arduplanes_ekf_rejects_the_glitch_and_flags_it(flight):
    _, msgs, _ = flight
    ekf = [(m.t, m.flags, m.pos_horiz_variance) for m in msgs["EKF_STATUS_REPORT"]]
    quiet = [(f, v) for t, f, v in ekf if GLITCH_START_S - 10.0 <= t < GLITCH_START_S]
    onset = [(f, v) for t, f, v in ekf if GLITCH_START_S <= t < GLITCH_START_S + 4.0]
    assert quiet and all(v < 0.5 and not f & EKF_GPS_GLITCHING for f, v in quiet)
    assert max(v for _, v in onset) > 1.0  # the position innovation fails its gate
    assert any(f & EKF_GPS_GLITCHING for f, _ in onset)  # after a second of failing: GPS glitching
    texts = [(m.t, m.text) for m in msgs["STATUSTEXT"]]
    assert any(GLITCH_START_S <= t < GLITCH_END_S and text == "AHRS: DCM active" for t, text in texts)
    assert any(GLITCH_START_S <= t < GLITCH_END_S + 15.0 and text == "AHRS: EKF3 active" for t, text in texts)


def test_arduplane_loses_gps_1_and_navigates_on_gps_2(flight):
    _, msgs, _ = flight
    fix1 = [(m.t, m.fix_type) for m in msgs["GPS_RAW_INT"]]
    lost = [f for t, f in fix1 if OUTAGE_START_S + 0.5 <= t < OUTAGE_END_S + TIME_TO_FIX_S]
    back = [f for t, f in fix1 if OUTAGE_END_S + TIME_TO_FIX_S + 1.0 <= t < DURATION_S]
    assert len(lost) > 5 * (OUTAGE_END_S + TIME_TO_FIX_S - OUTAGE_START_S - 0.5) and set(lost) == {1}  # GPS_FIX_TYPE_NO_FIX
    assert back and set(back) == {3}
    assert all(m.fix_type >= 3 for m in msgs["GPS2_RAW"] if OUTAGE_START_S <= m.t < OUTAGE_END_S + TIME_TO_FIX_S)
    # GPS 2 keeps the EKF's absolute position through GPS 1's outage: no dead reckoning
    during = [m.flags for m in msgs["EKF_STATUS_REPORT"] if OUTAGE_START_S + 0.5 <= m.t < OUTAGE_END_S + TIME_TO_FIX_S]
    assert during and all(f & EKF_POS_HORIZ_ABS for f in during)
