"""ArduPlane's own GPS drivers ($JSBNAV_ARDUPLANE) on jsbnav's receiver bytes: ``jsbnav ardupilot --gps
ubx|nmea``. One short runway flight per protocol, with an outage and a degraded 2D fix; everything
asserted comes from ArduPilot's own telemetry (GPS_RAW_INT, STATUSTEXT) in the run's telemetry.tlog,
set against the samples table.

What ArduPilot does with the bytes, from its sources (libraries/AP_GPS): AP_GPS_UBLOX takes the
position (1e-7 deg, as sent), hMSL (ArduPilot keeps altitude in cm: GPS_RAW_INT alt is a multiple of
10 mm), velN/velE (mm/s; GPS_RAW_INT vel is their norm in cm/s, truncated), numSV, hAcc/vAcc (mm,
as sent) from NAV-PVT, and hDOP/vDOP from NAV-DOP (GPS_RAW_INT eph/epv, DOP x 100); a NAV-PVT
fixType 0 is NO_FIX (GPS_RAW_INT fix_type 1), 2 a 2D fix. AP_GPS_NMEA takes GGA (position,
satellites, HDOP), RMC (speed, course) and VTG; NMEA has no accuracies and no vertical DOP.
"""

from __future__ import annotations

import bisect
import json

import pytest

from jsbnav.cli import main
from jsbnav.records.table import read_samples
from jsbnav.units import KNOT_TO_MPS

from .helpers import ARDUPLANE_BOX_MISSION, arduPilot_messages, arduplane_runway, degraded_fix, receiver_outage

pytestmark = pytest.mark.slow  # the flights

OUTAGE_START_S, OUTAGE_END_S = 36.0, 41.0
DEGRADED_START_S, DEGRADED_END_S = 45.0, 52.0
DEGRADED_SATELLITES, DEGRADED_HDOP = 5, 3.0
DURATION_S = 56.0
SETTLE_S = 1.5  # GPS_RAW_INT after an event's edge: ArduPilot streams it at 10 Hz of its clock (MAV2_EXT_STAT)

SCENARIO = arduplane_runway("arduplane_gps_driver", DURATION_S, receiver_outage(OUTAGE_START_S, OUTAGE_END_S),
                            degraded_fix(DEGRADED_START_S, DEGRADED_END_S, DEGRADED_SATELLITES, DEGRADED_HDOP))


def _fly(protocol: str, arduplane_binary, folder):
    (folder / "box.waypoints").write_text(ARDUPLANE_BOX_MISSION)
    (folder / "gps.toml").write_text(SCENARIO)
    code = main(["ardupilot", str(folder / "gps.toml"), "--arduplane", str(arduplane_binary), "--gps", protocol, "--mission",
                 str(folder / "box.waypoints"), "--out", str(folder / "run"), "--no-plot", "--quiet"])
    run = folder / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0, summary["error"]
    return run, summary, arduPilot_messages(run / "telemetry.tlog"), read_samples(run / "samples.csv")


@pytest.fixture(scope="module")
def ubx_flight(arduplane_binary, tmp_path_factory):
    return _fly("ubx", arduplane_binary, tmp_path_factory.mktemp("arduplane_ubx"))


@pytest.fixture(scope="module")
def nmea_flight(arduplane_binary, tmp_path_factory):
    return _fly("nmea", arduplane_binary, tmp_path_factory.mktemp("arduplane_nmea"))


def _outside_events(t: float) -> bool:
    return not (OUTAGE_START_S - 0.5 <= t < OUTAGE_END_S + SETTLE_S or DEGRADED_START_S - 0.5 <= t < DEGRADED_END_S + SETTLE_S)


def _sent_before(cols, t: float, back: int = 6) -> range:
    """The samples ArduPilot may hold as its fix when it logs a GPS_RAW_INT at ``t``: those sent up to
    ``back`` receiver periods before (its stream goes on its own clock, its driver parses as bytes come)."""
    k = bisect.bisect_right(cols["time_s"], t + 1e-6)
    return range(max(0, k - back), k)


def _matches(m, cols, j: int, position_1e7: int, alt_mm: float, speed_low: tuple[float, float]) -> bool:
    """GPS_RAW_INT ``m`` is sample ``j``'s fix: lat/lon within ``position_1e7`` (1e-7 deg), alt within
    ``alt_mm``, vel at most ``speed_low`` = (m/s, a fraction of the speed) below (ArduPilot truncates), never above."""
    return _position_matches(m, cols, j, position_1e7, alt_mm) and _speed_matches(m, cols, j, speed_low)


def _position_matches(m, cols, j: int, position_1e7: int, alt_mm: float) -> bool:
    return (abs(m.lat - round(cols["true_latitude_deg"][j] * 1e7)) <= position_1e7
            and abs(m.lon - round(cols["true_longitude_deg"][j] * 1e7)) <= position_1e7
            and abs(m.alt - cols["true_altitude_msl_m"][j] * 1e3) <= alt_mm)


def _speed_matches(m, cols, j: int, speed_low: tuple[float, float]) -> bool:
    w = max(cols["measured_ground_speed_mps"][j], 0.0)
    return (-speed_low[0] - speed_low[1] * w <= m.vel / 100.0 - w <= 0.001)


def _ardupilot_nmea_speed_cms(speed_mps: float) -> int:
    """GPS_RAW_INT vel (cm/s) of an RMC speed as jsbnav writes it (knots to 0.001) and AP_GPS_NMEA reads it:
    ``_parse_decimal_100`` keeps two decimals (0.01 knot, truncated), ``_term_complete`` takes
    ``knots x 100 x 514 / 1000`` in integer cm/s (0.514 m/s a knot: 0.086 % low)."""
    whole, fraction = f"{max(speed_mps, 0.0) / KNOT_TO_MPS:.3f}".split(".")
    return (int(whole) * 100 + int(fraction[:2])) * 514 // 1000


def _check_driver_flight(flight, detected: str, position_1e7: int, alt_mm: float, speed_low: tuple[float, float], eph: int, h_acc: int | None,
                         one_sentence: bool = True, degraded_fix_type: int = 2):
    run, summary, msgs, cols = flight
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert f"GPS 1: detected {detected}" in texts and "EKF3 IMU0 is using GPS" in texts, texts
    assert not [t for t in texts if "detected MAV" in t]  # no GPS_INPUT, no simulated receiver
    port = summary["gps_port"]
    assert port["epochs"] == len(cols["time_s"]) and port["bytes_sent"] > 0 and port["protocol"] == summary["gps_port"]["protocol"]
    assert summary["mavlink"]["sent"].get("GPS_INPUT", 0) == 0
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    nominal = [m for m in gps if m.fix_type >= 3 and _outside_events(m.t)]
    assert len(nominal) >= 0.8 * 10.0 * (DURATION_S - 5.0 - (OUTAGE_END_S - OUTAGE_START_S) - (DEGRADED_END_S - DEGRADED_START_S) - 4 * SETTLE_S)
    for m in nominal:  # the table's fix, to the protocol's resolution
        recent = _sent_before(cols, m.t)
        if one_sentence:  # UBX: NAV-PVT carries the position and the velocity of one epoch
            assert any(_matches(m, cols, j, position_1e7, alt_mm, speed_low) for j in recent), (m.t, m.lat, m.lon, m.alt, m.vel)
        else:  # NMEA: GGA's position and RMC's (and VTG's) speed, of one sample sent in the 0.6 s before
            assert any(_position_matches(m, cols, j, position_1e7, alt_mm) for j in recent), (m.t, m.lat, m.lon, m.alt)
            assert any(abs(m.vel - _ardupilot_nmea_speed_cms(cols["measured_ground_speed_mps"][j])) <= 1 for j in recent), \
                (m.t, m.vel, [_ardupilot_nmea_speed_cms(cols["measured_ground_speed_mps"][j]) for j in recent])
        assert (m.satellites_visible, m.eph) == (12, eph)
        if h_acc is not None:
            assert (m.h_acc, m.v_acc) == (h_acc, 2500)
    lost = [m for m in gps if OUTAGE_START_S + SETTLE_S <= m.t < OUTAGE_END_S]
    assert lost and all(m.fix_type <= 1 for m in lost), [(m.t, m.fix_type) for m in lost]
    degraded = [m for m in gps if DEGRADED_START_S + SETTLE_S <= m.t < DEGRADED_END_S]
    assert degraded and all((m.fix_type, m.satellites_visible, m.eph) == (degraded_fix_type, DEGRADED_SATELLITES, round(DEGRADED_HDOP * 100))
                            for m in degraded), [(m.t, m.fix_type, m.satellites_visible, m.eph) for m in degraded]
    assert any(m.fix_type >= 3 for m in gps if m.t >= DEGRADED_END_S + SETTLE_S)  # and the fix back


def test_arduplanes_ublox_driver_reports_the_tables_fix_its_loss_and_its_degradation(ubx_flight):
    # alt: hMSL in mm, kept in cm by ArduPilot; eph from NAV-DOP hDOP 0.80; h_acc/v_acc NAV-PVT's 1.5 / 2.5 m in mm
    _check_driver_flight(ubx_flight, "u-blox", 0, 10.0, (0.0101, 0.0), 80, 1500)


def test_arduplanes_nmea_driver_reports_the_tables_fix_its_loss_and_its_degradation(nmea_flight):
    # Latitude and longitude in 1e-5 minute (rounded: 0.83e-7 deg either way), which AP_GPS_NMEA's
    # _parse_degrees truncates twice (whole minutes x 1e7 / 60 in integers, the fraction in float32):
    # 2e-7 deg more below, so 3 of 1e-7 deg (2 seen once, at 33.7 s); GGA's altitude in 0.1 m, ArduPilot's cm; RMC's
    # speed in 0.001 knot, which AP_GPS_NMEA reads to 0.01 knot (truncated, 0.5 cm/s) and turns into cm/s
    # with 0.514 m/s a knot (0.514444: 0.09 % low), truncated;
    # HDOP 0.8 from GGA; NMEA carries no accuracies (h_acc 0)
    _check_driver_flight(nmea_flight, "NMEA", 3, 60.0, (0.0101 + 0.0052, 0.001), 80, None, one_sentence=False,
                         degraded_fix_type=3)  # AP_GPS_NMEA: a 3D fix whenever GGA has a fix (GSA's 2D mode not read)
