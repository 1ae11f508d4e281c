"""A receiver's jamming and spoofing flags reaching what PX4 does with them: ``jsbnav px4 --gps ubx``
($JSBNAV_PX4) on one short runway flight, nominal until a jamming that takes the fix, then a spoofing
whose flag is raised while the spoofer still sends the truth (its capture), so that what PX4 does is
the flag's doing, not the position's. Everything asserted comes from PX4's own telemetry on the
ground-station link (STATUSTEXT, SYS_STATUS, ESTIMATOR_STATUS, GPS_RAW_INT) in the run's
telemetry.tlog; tests/test_px4_gps_driver.py's flight (an outage without jamming, no spoofing) is the
nominal control.

Where the flags go in PX4 (main of 2025-07, read in its sources; checked with the binary of shared/sitl):

- the gps driver (src/drivers/gps/devices/src/ubx.cpp, ``GPSDriverUBX::payloadRxDone``): NAV-STATUS
  spoofDetState (flags2 bits 3-4) -> sensor_gps.spoofing_state; MON-RF's block flags (jammingState)
  -> sensor_gps.jamming_state, and in later PX4-GPSDrivers SEC-SIG's jamming state once a SEC-SIG
  came. jsbnav's receiver sends both, MON-RF every epoch, SEC-SIG every 10 (2 s at PX4's 5 Hz);
- commander (src/modules/commander/HealthAndArmingChecks/checks/estimatorCheck.cpp,
  ``EstimatorChecks::checkGps``): jamming_state CRITICAL is an arming-check failure of
  health_component_t::gps, "GPS reports critical jamming state" (STATUSTEXT, MAV_SEVERITY_CRITICAL)
  and the GPS bit of SYS_STATUS onboard_control_sensors_health cleared, while it lasts;
- EKF2 (src/modules/ekf2/EKF/aid_sources/gnss/gnss_checks.cpp, ``Ekf::runGnssChecks``):
  ``gnss.spoofed`` (EKF2.cpp: spoofing_state == MULTIPLE) fails the GNSS checks (EKF2_GPS_CHECK bit
  9, on by default); EKF2 stops fusing GNSS, dead-reckons, and drops its absolute horizontal position
  (ESTIMATOR_STATUS ESTIMATOR_PRED_POS_HORIZ_ABS) and the GPS bit of SYS_STATUS's present and enabled
  sensors (EKF2 no longer uses the GPS). In flight PX4 says nothing of the spoofing (its preflight
  check says "GPS signal spoofed"). No MAVLink message carries the states themselves: GPS_RAW_INT has
  no such field and this PX4 sends no GNSS_INTEGRITY.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_px4

from .helpers import px4_runway, px4_tlog

pytestmark = pytest.mark.slow  # the flight

JAM_START_S, JAM_END_S = 30.0, 36.0  # J/S 50 dB: the fix lost, jamming_state CRITICAL
SPOOF_START_S, SPOOF_END_S, CAPTURE_S, DETECTION_S = 42.0, 58.5, 16.0, 2.0
FLAG_S = SPOOF_START_S + DETECTION_S  # spoofDetState 3 (multiple) from here, the truth sent until the capture ends
DURATION_S = 66.0
MAV_SYS_STATUS_SENSOR_GPS = 32  # common.xml MAV_SYS_STATUS_SENSOR
ESTIMATOR_PRED_POS_HORIZ_ABS = 512  # common.xml ESTIMATOR_STATUS_FLAGS
MAV_SEVERITY_CRITICAL = 2
JAMMING_TEXT = "GPS reports critical jamming state"
# Margins (s of flight time; PX4 runs on the flight's clock, so load does not move them): SEC-SIG every
# 2 s and SYS_STATUS at 1 Hz; EKF2 dropped its absolute position 7.4 s after the spoofing flag and 6.8 s
# after the jammed fix was lost (measured 2026-12-25, twice, with both cores busy) and took it back
# 1.3 s after the flag went
STATE_SETTLE_S = 3.0
EKF_DROPS_BY_S = 10.0
EKF_BACK_BY_S = 3.0

EVENTS = f"""
[receiver.jamming]
time_to_fix_s = 2.0

[[receiver.jamming.window]]
start_s = {JAM_START_S}
end_s = {JAM_END_S}
js_db = 50.0

[[receiver.spoofing]]
start_s = {SPOOF_START_S}
end_s = {SPOOF_END_S}
capture_s = {CAPTURE_S}
bearing_deg = 90.0
speed_mps = 0.5
detection_delay_s = {DETECTION_S}
detected_state = "multiple"
"""


def _scenario(tmp_path: Path) -> Path:
    path = tmp_path / "px4_gps_flags.toml"
    path.write_text(px4_runway(DURATION_S, jump=False) + EVENTS)  # the flags only
    return path


@pytest.fixture(scope="module")
def flight(px4_binary, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4_gps_flags")
    result = fly_px4(load_scenario(_scenario(tmp)), tmp / "run", binary=px4_binary, plot=False, gps="ubx")
    msgs = px4_tlog(result.run_dir / "telemetry.tlog")
    px4_id = result.summary["px4"]["system_id"]
    own = {k: [m for m in v if m.get_srcSystem() == px4_id and m.get_srcComponent() == 1] for k, v in msgs.items()}
    return result, own, read_samples(result.samples_path)


def _within(msgs, start_s: float, end_s: float) -> list:
    return [m for m in msgs if start_s <= m._t < end_s]


def test_the_receiver_sent_the_flags_the_scenario_set(flight):
    result, _, cols = flight
    t, spoof = cols["time_s"], cols["spoofing_state"]
    assert all(s == 1 for x, s in zip(t, spoof) if x < FLAG_S - 0.05)
    flagged = [j for j, x in enumerate(t) if FLAG_S + 0.05 <= x < SPOOF_END_S - 0.05]
    assert flagged and all(spoof[j] == 3 for j in flagged)
    # the truth during the capture: what PX4 does below is the flag's doing
    assert all(cols["spoof_offset_north_m"][j] == 0.0 and cols["spoof_offset_east_m"][j] == 0.0
               for j in flagged if t[j] < SPOOF_START_S + CAPTURE_S)
    assert result.summary["gps_port"]["messages_sent"].get("SEC-SIG", 0) > 0  # the jamming state's carrier


def test_px4_reports_critical_jamming_and_marks_its_gps_unhealthy(flight):
    _, own, _ = flight
    texts = own["STATUSTEXT"]
    assert not [m.text for m in texts if m._t < JAM_START_S and ("jamming" in m.text or "spoof" in m.text)]
    said = [m for m in texts if m.text.startswith(JAMMING_TEXT)]
    assert said and all(JAM_START_S <= m._t < JAM_END_S + STATE_SETTLE_S and m.severity == MAV_SEVERITY_CRITICAL
                        for m in said), [(m._t, m.severity, m.text) for m in said]
    status = own["SYS_STATUS"]
    healthy = [bool(m.onboard_control_sensors_health & MAV_SYS_STATUS_SENSOR_GPS) for m in status]
    before = [h for m, h in zip(status, healthy) if 10.0 <= m._t < JAM_START_S]
    jammed = [h for m, h in zip(status, healthy) if JAM_START_S + STATE_SETTLE_S <= m._t < JAM_END_S]
    after = [h for m, h in zip(status, healthy) if JAM_END_S + STATE_SETTLE_S <= m._t]
    assert before and all(before)
    assert jammed and not any(jammed)
    assert after and all(after)  # back with the state, the spoofing does not touch it


def test_ekf2_stops_using_a_gps_flagged_as_spoofed(flight):
    _, own, _ = flight
    flags = own["ESTIMATOR_STATUS"]

    def absolute(m) -> bool:
        return bool(m.flags & ESTIMATOR_PRED_POS_HORIZ_ABS)

    assert all(absolute(m) for m in _within(flags, 10.0, JAM_START_S + 4.0))  # the first seconds without a fix: dead reckoning
    assert all(absolute(m) for m in _within(flags, JAM_END_S + 6.0, FLAG_S + 3.0))
    assert not any(absolute(m) for m in _within(flags, FLAG_S + EKF_DROPS_BY_S, SPOOF_END_S))
    assert any(absolute(m) for m in _within(flags, SPOOF_END_S + EKF_BACK_BY_S, DURATION_S))
    # the GPS bit of SYS_STATUS's present sensors: EKF2 no longer uses it
    present = [bool(m.onboard_control_sensors_present & MAV_SYS_STATUS_SENSOR_GPS)
               for m in _within(own["SYS_STATUS"], FLAG_S + EKF_DROPS_BY_S + 1.0, SPOOF_END_S)]
    assert present and not any(present)
    # the fix itself was good all along
    gps = _within(own["GPS_RAW_INT"], SPOOF_START_S, SPOOF_END_S)
    assert gps and all((m.fix_type, m.satellites_visible) == (3, 12) for m in gps)
