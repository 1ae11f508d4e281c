"""PX4's own gps driver ($JSBNAV_PX4) on jsbnav's receiver bytes: ``jsbnav px4 --gps ubx``. One short
runway flight with an outage and a degraded 2D fix; PX4's GPS_RAW_INT (its vehicle_gps_position uORB
topic, from the driver's sensor_gps) in the run's telemetry.tlog set against the samples table.

What PX4 does with the bytes, from its sources (src/drivers/gps/devices/src/ubx.cpp, src/modules/
mavlink/streams/GPS_RAW_INT.hpp): the driver configures the receiver (CFG-VALSET at each baud it
tries, MON-VER) and waits for each ACK; from NAV-PVT it takes lat/lon (1e-7 deg), hMSL (mm), velN/E/D
(mm/s), numSV, hAcc/vAcc (mm -> eph/epv m) and sAcc, from NAV-DOP hDOP/vDOP; GPS_RAW_INT sends eph/epv
as DOP x 100, h_acc/v_acc as the accuracies in mm, vel as the float ground speed in cm/s, truncated.
"""

from __future__ import annotations

import bisect
import time
from pathlib import Path

import pytest

from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_px4

from .helpers import degraded_fix, px4_runway, px4_tlog, receiver_outage

pytestmark = pytest.mark.slow  # the flight

OUTAGE_START_S, OUTAGE_END_S = 30.0, 35.0
DEGRADED_START_S, DEGRADED_END_S = 40.0, 47.0
DEGRADED_SATELLITES, DEGRADED_HDOP = 5, 3.0
DURATION_S = 52.0
SETTLE_S = 1.5  # GPS_RAW_INT after an event's edge (PX4 streams it at 5 Hz of its clock)

EVENTS = receiver_outage(OUTAGE_START_S, OUTAGE_END_S) + degraded_fix(DEGRADED_START_S, DEGRADED_END_S, DEGRADED_SATELLITES, DEGRADED_HDOP)


def _scenario(tmp_path: Path) -> Path:
    path = tmp_path / "px4_gps.toml"
    path.write_text(px4_runway(DURATION_S, jump=False) + EVENTS)  # no jump: the events only
    return path


@pytest.fixture(scope="module")
def flight(px4_binary, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4_gps")
    clock_before_s = time.time() - time.monotonic()
    result = fly_px4(load_scenario(_scenario(tmp)), tmp / "run", binary=px4_binary, plot=False, gps="ubx")
    # PX4's driver sets the system time from the GPS time (2026 in this scenario) when it is 10 s
    # away or more: as root, it would have set this machine's clock (process.without_clock_rights).
    assert abs((time.time() - time.monotonic()) - clock_before_s) < 1.0, "PX4 set the host's clock"
    msgs = px4_tlog(result.run_dir / "telemetry.tlog")
    px4_id = result.summary["px4"]["system_id"]
    own = {k: [m for m in v if m.get_srcSystem() == px4_id and m.get_srcComponent() == 1] for k, v in msgs.items()}
    return result, own, read_samples(result.samples_path)


def test_px4s_driver_configured_the_receiver_and_took_no_hil_gps(flight):
    result, own, cols = flight
    log = (result.run_dir / "px4" / "px4.log").read_text()
    assert "u-blox module: ZED-F9P" in log and "u-blox protocol version: 27.12" in log
    port = result.summary["gps_port"]
    # CFG-VALSETs (protocol 27 on) and the MON-VER poll, each answered; no garbage on the line
    assert port["configuration"].get("MON-VER poll", 0) >= 1 and port["configuration"].get("CFG-VALSET set", 0) >= 5
    assert port["received"]["garbage_bytes"] == 0 and port["link_problems"] == {}
    # PX4 sets the navigation rate to 5 Hz (CFG-RATE-MEAS 200 ms): an epoch every other 10 Hz sample from then on.
    # It does so in its configuration, which ends before its driver reads a fix (GPS::run: configure, then
    # receive): at most the 10 Hz samples before PX4's first 3D fix came at 10 Hz (when is PX4's own doing)
    assert port["measurement_period_ms"] == 200
    first_fix_s = min(m._t for m in own["GPS_RAW_INT"] if m.fix_type >= 3)
    assert len(cols["time_s"]) / 2 <= port["epochs"] <= len(cols["time_s"]) / 2 + 5.0 * first_fix_s + 1
    assert result.summary["mavlink"]["sent"].get("HIL_GPS", 0) == 0 and result.summary["px4"]["armed_at_s"] is not None


def test_px4s_gps_is_the_tables_fix_its_loss_and_its_degradation(flight):
    _, own, cols = flight
    t = cols["time_s"]
    gps = own["GPS_RAW_INT"]

    def quiet(s: float) -> bool:
        return not (OUTAGE_START_S - 0.5 <= s < OUTAGE_END_S + SETTLE_S or DEGRADED_START_S - 0.5 <= s < DEGRADED_END_S + SETTLE_S)

    nominal = [m for m in gps if m.fix_type >= 3 and quiet(m._t)]
    assert len(nominal) > 3 * (DURATION_S - 15.0 - 4 * SETTLE_S)
    for m in nominal:
        k = bisect.bisect_right(t, m._t + 1e-6)
        assert any(abs(m.lat - round(cols["true_latitude_deg"][j] * 1e7)) <= 1 and abs(m.lon - round(cols["true_longitude_deg"][j] * 1e7)) <= 1
                   and abs(m.alt - cols["true_altitude_msl_m"][j] * 1e3) <= 1.0
                   and -0.0101 <= m.vel / 100.0 - max(cols["measured_ground_speed_mps"][j], 0.0) <= 0.0051
                   for j in range(max(0, k - 6), k)), (m._t, m.lat, m.lon, m.alt, m.vel)
        assert (m.satellites_visible, abs(m.eph - 80) <= 1, abs(m.h_acc - 1500) <= 1, abs(m.v_acc - 2500) <= 1) == (12, True, True, True)
    lost = [m for m in gps if OUTAGE_START_S + SETTLE_S <= m._t < OUTAGE_END_S]
    assert lost and all(m.fix_type <= 1 for m in lost), [(m._t, m.fix_type) for m in lost]
    degraded = [m for m in gps if DEGRADED_START_S + SETTLE_S <= m._t < DEGRADED_END_S]
    assert degraded and all((m.fix_type, m.satellites_visible) == (2, DEGRADED_SATELLITES) and abs(m.eph - 300) <= 1
                            for m in degraded), [(m._t, m.fix_type, m.satellites_visible, m.eph) for m in degraded]
    assert any(m.fix_type >= 3 for m in gps if m._t >= DEGRADED_END_S + SETTLE_S)


def test_px4_sees_no_jamming_or_spoofing_in_a_flight_without_them(flight):
    # the nominal control of tests/test_px4_gps_flags.py: an outage without jamming leaves SYS_STATUS's GPS
    # healthy and present (EKF2 dead-reckons its 5 s) and PX4 says nothing of jamming or spoofing
    _, own, _ = flight
    assert not [m.text for m in own["STATUSTEXT"] if "jamming" in m.text or "spoof" in m.text]
    status = [m for m in own["SYS_STATUS"] if m._t >= 10.0]
    gps_bit = 32  # MAV_SYS_STATUS_SENSOR_GPS
    assert status and all(m.onboard_control_sensors_health & gps_bit and m.onboard_control_sensors_present & gps_bit
                          for m in status), [(m._t, hex(m.onboard_control_sensors_health)) for m in status]
    assert all(m.flags & 512 for m in own["ESTIMATOR_STATUS"] if m._t >= 10.0)  # ESTIMATOR_PRED_POS_HORIZ_ABS
