"""The receiver beyond the paper against the real PX4 SITL ($JSBNAV_PX4): one flight of the runway
mission (scenarios/px4_runway.toml, shortened) with two receivers, HIL_GPS id 0 and 1, GPS 1
glitching 60 m north and later losing its fix while GPS 2 stays good. Everything asserted comes from
PX4's own telemetry in the run's telemetry.tlog.

What PX4 does, from its sources (PX4-Autopilot src/modules/simulation/simulator_mavlink): each
HIL_GPS id is a sensor of its own (a sensor_gps/sensor_gnss instance per id); its MAVLink streams
GPS_RAW_INT for GPS 1 and GPS2_RAW for GPS 2; EKF2's ESTIMATOR_STATUS gives pos_horiz_ratio, the
horizontal position innovation test ratio (above 1: rejected), and the flag ESTIMATOR_GPS_GLITCH
(MAVLink common, 1024) when it has detected a GPS glitch.
"""

from __future__ import annotations

import re
import time

import pytest
from pymavlink import mavutil

from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_px4

from .helpers import SCENARIOS, SPEED_ONLY_SECOND_RECEIVER, north_glitch, px4_links_and_logger, px4_tlog, receiver_outage

pytestmark = pytest.mark.slow  # every test reads the one flight

GLITCH_M, GLITCH_START_S, GLITCH_END_S = 60.0, 60.0, 75.0  # GPS 1 only, on the mission's first leg
OUTAGE_START_S, OUTAGE_END_S, TIME_TO_FIX_S = 85.0, 95.0, 2.0  # GPS 1 only
DURATION_S = 105.0
GLITCH_FLAG, POS_HORIZ_ABS = mavutil.mavlink.ESTIMATOR_GPS_GLITCH, mavutil.mavlink.ESTIMATOR_POS_HORIZ_ABS

RECEIVERS = (north_glitch(GLITCH_START_S, GLITCH_END_S, GLITCH_M) + receiver_outage(OUTAGE_START_S, OUTAGE_END_S, TIME_TO_FIX_S)
             + SPEED_ONLY_SECOND_RECEIVER + "\n[mavlink]")


@pytest.fixture(scope="module")
def flight(px4_binary, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4_receivers")
    text = (SCENARIOS / "px4_runway.toml").read_text().replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    text = re.sub(r"duration_s = [0-9.]+", f"duration_s = {DURATION_S}", text)
    text = re.sub(r"\[\[sns\.ground_speed\.scheduled_failure\]\][^\[]*", "", text)  # no speed jump: the receivers' events only
    text = re.sub(r"waypoints_ne_m = .*", "waypoints_ne_m = [[1200.0, 0.0], [1200.0, 700.0], [400.0, 700.0]]", text)
    text = text.replace("[mavlink]", RECEIVERS, 1)
    # PX4 as it starts by itself: its four MAVLink links and its ULog logger (jsbnav leaves them out
    # by default, tests/test_px4_sitl.py); this flight shows that they come back and it flies with them
    text = re.sub(r"^\[px4\].*$", lambda m: m.group(0) + "\nulog = true\ngcs_link_only = false", text, count=1,
                  flags=re.MULTILINE)
    (tmp / "px4_receivers.toml").write_text(text)
    started = time.monotonic()
    result = fly_px4(load_scenario(tmp / "px4_receivers.toml"), tmp / "run", binary=px4_binary, plot=False)
    assert result.summary["status"] == "completed", result.summary["error"]
    msgs = px4_tlog(result.run_dir / "telemetry.tlog")
    px4_id = result.summary["px4"]["system_id"]
    own = {k: [m for m in v if m.get_srcSystem() == px4_id and m.get_srcComponent() == 1] for k, v in msgs.items()}
    # what jsbnav sent (PX4's own messages are those of its autopilot component)
    sent = {i: [(m._t, m.lat) for m in msgs["HIL_GPS"] if m.id == i and (m.get_srcSystem(), m.get_srcComponent()) != (px4_id, 1)]
            for i in (0, 1)}
    return result, own, sent, time.monotonic() - started


def _from(sent: list[tuple[float, int]], t_s: float, lat: int) -> bool:
    """``lat`` is one that jsbnav sent in the second before ``t_s``."""
    return any(t_s - 1.0 <= t <= t_s + 1e-6 and v == lat for t, v in sent)


def test_the_two_receivers_are_px4s_gps_1_and_gps_2(flight):
    result, own, sent, _ = flight
    assert result.summary["px4"]["armed_at_s"] is not None
    gps1 = [m for m in own["GPS_RAW_INT"] if m.fix_type >= 3 and m._t > 10.0]
    gps2 = [m for m in own["GPS2_RAW"] if m._t > 10.0]
    assert len(gps2) > 0.8 * (DURATION_S - 10.0) and all(m.fix_type >= 3 for m in gps2)  # about 1 Hz, never failed
    # Each of PX4's GPSs is the receiver of that id, the glitched one and the good one apart:
    assert all(_from(sent[0], m._t, m.lat) for m in gps1)
    assert all(_from(sent[1], m._t, m.lat) for m in gps2)
    glitched = [m for m in gps1 if GLITCH_START_S + 0.5 <= m._t < GLITCH_END_S]
    assert glitched and not any(_from(sent[1], m._t, m.lat) for m in glitched)


def test_px4_as_it_starts_by_itself_has_its_four_links_and_its_ulog(flight):
    result, _, _, _ = flight
    proc = result.summary["px4_process"]
    assert proc["ulog"] is True and proc["gcs_link_only"] is False
    links, ulog = px4_links_and_logger(result.run_dir)
    ports = proc["ports"]
    assert links == [("Normal", ports["gcs_udp"]), ("Onboard", ports["udp_14580"]), ("Onboard", ports["udp_14280"]),
                     ("Gimbal", ports["udp_13030"])]
    assert ulog and any((result.run_dir / "px4" / "rootfs" / "log").rglob("*.ulg"))


def test_px4s_ekf2_rejects_the_glitch_and_flags_it(flight):
    _, own, _, _ = flight
    status = [(m._t, m.flags, m.pos_horiz_ratio) for m in own["ESTIMATOR_STATUS"]]
    quiet = [(f, r) for t, f, r in status if GLITCH_START_S - 10.0 <= t < GLITCH_START_S]
    onset = [(f, r) for t, f, r in status if GLITCH_START_S <= t < GLITCH_START_S + 3.0]
    assert quiet and all(r < 0.5 and not f & GLITCH_FLAG for f, r in quiet)
    assert onset and max(r for _, r in onset) > 1.0 and any(f & GLITCH_FLAG for f, _ in onset)


def test_px4_loses_gps_1_and_keeps_its_position_on_gps_2(flight):
    _, own, _, wall_s = flight
    fix1 = [(m._t, m.fix_type) for m in own["GPS_RAW_INT"]]
    lost = {f for t, f in fix1 if OUTAGE_START_S + 0.5 <= t < OUTAGE_END_S + TIME_TO_FIX_S}
    back = {f for t, f in fix1 if OUTAGE_END_S + TIME_TO_FIX_S + 1.0 <= t < DURATION_S}
    assert lost == {1} and back == {3}
    assert all(m.fix_type >= 3 for m in own["GPS2_RAW"] if OUTAGE_START_S <= m._t < OUTAGE_END_S + TIME_TO_FIX_S)
    during = [m.flags for m in own["ESTIMATOR_STATUS"] if OUTAGE_START_S + 5.0 <= m._t < OUTAGE_END_S + TIME_TO_FIX_S]
    assert during and all(f & POS_HORIZ_ABS and not f & GLITCH_FLAG for f in during)  # EKF2 navigates on GPS 2
    print(f"PX4 receivers flight: {wall_s:.0f} s wall")
