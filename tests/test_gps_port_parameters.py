"""``jsbnav ardupilot --gps``'s parameters file: the aircraft's defaults copied, the GPS lines after them
(jsbnav.autopilots.gps_port.write_ardupilot_parameters), loaded in the aircraft file's place."""

from __future__ import annotations

from jsbnav.autopilots.gps_port import write_ardupilot_parameters

from .helpers import REPO

AIRCRAFT_PARM = REPO / "aircraft_configs" / "c172x_gnss" / "ardupilot.parm"


def test_the_gps_lines_follow_a_copy_of_the_aircrafts_file(tmp_path):
    path = write_ardupilot_parameters("nmea", tmp_path / "arduplane", AIRCRAFT_PARM)
    text = path.read_text(encoding="utf-8")
    aircraft = AIRCRAFT_PARM.read_text(encoding="utf-8")
    kept = [line for line in aircraft.splitlines() if not line.startswith("GPS1_TYPE")]
    assert len(kept) == len(aircraft.splitlines()) - 1  # the aircraft's GPS1_TYPE 14 (GPS_INPUT), and only it, dropped
    assert text.startswith("\n".join(kept) + "\n")
    assert "MAV2_EXT_STAT" in text  # the stream rates stay in the last defaults file ArduPlane loads
    settings = [line.split()[:2] for line in text.splitlines()[len(kept):] if line and not line.startswith("#")]
    assert settings == [["SIM_GPS1_ENABLE", "0"], ["GPS1_TYPE", "5"], ["GPS_AUTO_CONFIG", "0"]]


def test_without_an_aircraft_file_only_the_gps_lines(tmp_path):
    text = write_ardupilot_parameters("ubx", tmp_path, None).read_text(encoding="utf-8")
    assert [line.split()[:2] for line in text.splitlines() if not line.startswith("#")] == \
        [["SIM_GPS1_ENABLE", "0"], ["GPS1_TYPE", "2"], ["GPS_AUTO_CONFIG", "0"]]
