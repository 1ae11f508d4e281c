"""The telemetry ArduPlane sends on jsbnav's MAVLink port: the messages jsbnav reads, and no more;
and its own dataflash log, at most at the receiver rate.

An ArduPlane jsbnav starts sends on SERIAL1 (its MAVLink channel 1, ``MAV2_*``; the run's link,
which jsbnav records in ``telemetry.tlog``) only the messages something of jsbnav reads, at the rates
it reads them (:data:`TELEMETRY_RATES_HZ`, of ArduPilot's clock, which is the flight's):
``jsbnav score --autopilot`` and the campaigns (:mod:`jsbnav.monitors.autopilot`: EKF_STATUS_REPORT,
GLOBAL_POSITION_INT, GPS_RAW_INT, HEARTBEAT, STATUSTEXT), the track plot (GLOBAL_POSITION_INT), and
what docs/autopilots.md promises a user of the log (ATTITUDE, NAV_CONTROLLER_OUTPUT, VFR_HUD).
The aircraft's ``ardupilot.parm`` asks for SERIAL1's stream groups (``MAV2_EXT_STAT`` ...) at
10 Hz, which is what an ArduPlane started by hand sends; a group holds many more messages (about
20 at 10 Hz: AHRS, AHRS2, SIMSTATE, WIND, VIBRATION, MEMINFO, POWER_STATUS, BATTERY_STATUS,
TERRAIN_REPORT, ...), which ArduPlane packs and jsbnav reads and records in the lockstep's time.
So the launcher (:class:`~jsbnav.autopilots.arduplane.ArduPlaneLauncher`) writes, in ArduPlane's
working folder:

- ``telemetry.parm``, loaded after the aircraft's parameters: SERIAL1's stream groups at 0
  (``MAV2_*`` in 4.7, ``SR1_*`` in 4.6; each version skips the other's names);
- ``message-intervals-chan1.txt``: one line per message, ``MSGID INTERVAL_MS``, which ArduPilot
  reads at boot from its working folder (GCS_MAVLink, ``HAL_MAVLINK_INTERVALS_FROM_FILES_ENABLED``:
  a file's interval for a message comes before its stream group's rate; channel 1 is SERIAL1, the
  second serial port with MAVLink).

HEARTBEAT, STATUSTEXT and MISSION_ITEM_REACHED are sent without a stream (on every channel); so are
the answers to what the ground stations ask.

``telemetry.parm`` also sets ``LOG_FILE_RATEMAX`` (:data:`DATAFLASH_RATE_MAX_HZ`, AP_Logger: the
most a streaming message is written to the dataflash file a second; 0 would be no limit): ArduPlane
logs from its arming on (LOG_DISARMED 0), and at SIM_RATE_HZ 400 its fast messages (ATT, IMU, RATE,
...) made 5.5 MB in a 90 s flight and most of what an armed ArduPlane costs a lockstep frame beyond a
disarmed one (measured: the armed phase at 1.7-3.1x real time with the whole log, 3.6-5.2x capped at
10 Hz, 4-5.5x without a log, one machine at load 12). Every message type is still in
``arduplane/logs/*.BIN``, each at most at 10 Hz (2.2 MB).
"""

from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as dialect

__all__ = ["TELEMETRY_RATES_HZ", "STREAM_PARAMETERS", "DATAFLASH_RATE_MAX_HZ", "INTERVALS_FILE", "PARAMETERS_FILE", "write_telemetry_files"]

TELEMETRY_RATES_HZ = {
    "EKF_STATUS_REPORT": 10.0,  # EKF3's test ratios and flags: jsbnav score --autopilot, at the receiver rate
    "GLOBAL_POSITION_INT": 10.0,  # EKF3's position and velocity: the leak, the drag, the track plot
    "GPS_RAW_INT": 10.0,  # the GPS as ArduPilot sees it: the gps_fix rule
    "GPS2_RAW": 10.0,  # its second GPS, with a [receiver2] (ArduPilot sends none without one)
    "ATTITUDE": 10.0,  # roll, for the bank limit
    "NAV_CONTROLLER_OUTPUT": 10.0,  # altitude and cross-track errors
    "VFR_HUD": 5.0,  # airspeed, throttle, climb
}
# SERIAL1's stream groups (GCS_MAVLink_Parameters.cpp): MAV2_* in 4.7 (MAVn counts channels from 1), SR1_* in 4.6
STREAMS = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3", "ADSB")
STREAM_PARAMETERS = tuple(f"{prefix}_{stream}" for prefix in ("MAV2", "SR1") for stream in STREAMS)
DATAFLASH_RATE_MAX_HZ = 10.0  # LOG_FILE_RATEMAX: the receiver rate
INTERVALS_FILE = "message-intervals-chan1.txt"
PARAMETERS_FILE = "telemetry.parm"


def write_telemetry_files(folder: Path) -> Path:
    """The message intervals file and the stream groups' parameters (module docstring) in
    ``folder``, ArduPlane's working folder; returns the parameters file, for ``--defaults``."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"{getattr(dialect, f'MAVLINK_MSG_ID_{name}')} {round(1000.0 / hz)}" for name, hz in TELEMETRY_RATES_HZ.items()]
    (folder / INTERVALS_FILE).write_text("\n".join(lines) + "\n", encoding="ascii")
    path = folder / PARAMETERS_FILE
    text = ["# jsbnav: SERIAL1's stream groups off; the messages jsbnav reads come at the rates of " + INTERVALS_FILE]
    text += [f"{name} 0" for name in STREAM_PARAMETERS]
    text += ["# its dataflash log: each streaming message at most at the receiver rate", f"LOG_FILE_RATEMAX {DATAFLASH_RATE_MAX_HZ:g}"]
    path.write_text("\n".join(text) + "\n", encoding="ascii")
    return path
