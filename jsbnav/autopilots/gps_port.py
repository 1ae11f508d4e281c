"""An autopilot's own GPS driver fed with jsbnav's receiver bytes: ``--gps ubx|nmea``.

``jsbnav ardupilot --gps ubx`` and ``jsbnav px4 --gps ubx`` give the autopilot its GPS the way a
real receiver does: the receiver's fixes (faults, indicators and time faults included) in u-blox
UBX or NMEA 0183 (:mod:`jsbnav.gnss_protocols`), at the receiver rate, on the port its GPS driver
reads, instead of MAVLink's GPS_INPUT or HIL_GPS. :class:`GpsPort` is that receiver: an output of
the run (:mod:`jsbnav.pipeline`), stepped at every sample, a
:class:`jsbnav.gnss_protocols.output.ReceiverOutput` on the autopilot's port, which sends the
sample's epoch and answers what the driver sends back (its configuration at boot), counted, never
fatal. This module only knows where each autopilot takes its receiver and how it is set up.

Where each autopilot takes it (read in their sources, checked with the binaries of ``shared/sitl``):

- **ArduPlane SITL** (ArduPilot ``libraries/AP_HAL_SITL/SITL_State.h``, ``UARTDriver.cpp``): SERIAL3
  is GPS1, attached by default to SITL's own simulated receiver ("GPS1"); ``--serial3 tcp:PORT``
  makes SITL listen on TCP PORT (a number over 1000 is the port itself) for its bytes instead, and
  jsbnav connects there. The simulated receiver is switched off (``SIM_GPS1_ENABLE 0``), the driver
  set for the protocol (``GPS1_TYPE`` 2 u-blox, 5 NMEA) with its auto-configuration off
  (``GPS_AUTO_CONFIG 0``: over TCP there is no baud rate to set, and the receiver's output is what
  jsbnav sends anyway), all in a defaults file written into the run folder, loaded last
  (:func:`ardupilot_parameters`).
- **PX4 SITL** (PX4 ``src/drivers/gps``): the ``gps`` driver opens a device file, so jsbnav makes
  a pseudo-terminal pair and starts ``gps start -d /dev/pts/N -p ubx|nmea`` on its other end
  (a ``pty:PATH`` receiver link, its symbolic link in the run folder, made before PX4 starts); PX4's
  simulator then gets no HIL_GPS. PX4's driver configures the receiver and waits for its answers
  (ACK-ACK, MON-VER), which :mod:`jsbnav.gnss_protocols.configuration` gives.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..gnss_protocols.config import PROTOCOLS, GpsOutputConfig
from ..gnss_protocols.output import ReceiverOutput
from ..gnss_time import parse_utc
from ..samples import Sample

__all__ = ["GPS_PROTOCOLS", "ARDUPILOT_GPS_TYPE", "check_protocol", "ardupilot_parameters", "write_ardupilot_parameters",
           "px4_gps_start", "GpsPort"]

GPS_PROTOCOLS = PROTOCOLS  # ubx, nmea
# ArduPilot's GPS1_TYPE for each (AP_GPS.h GPS_Type: 2 UBLOX, 5 NMEA)
ARDUPILOT_GPS_TYPE = {"ubx": 2, "nmea": 5}
PARAMETERS_FILE = "gps_port.parm"


def check_protocol(protocol: str) -> str:
    if protocol not in GPS_PROTOCOLS:
        raise UsageError(f"--gps: expected one of {', '.join(GPS_PROTOCOLS)}, got {protocol!r}")
    return protocol


def ardupilot_parameters(protocol: str) -> dict[str, float]:
    """ArduPilot's parameters for its GPS1 driver on jsbnav's bytes (module docstring)."""
    return {"SIM_GPS1_ENABLE": 0, "GPS1_TYPE": ARDUPILOT_GPS_TYPE[check_protocol(protocol)], "GPS_AUTO_CONFIG": 0}


def write_ardupilot_parameters(protocol: str, folder: Path, last_defaults: Path | None = None) -> Path:
    """The defaults file of :func:`ardupilot_parameters` in ``folder``: ``last_defaults`` (the
    aircraft's ardupilot.parm, which it replaces on the command line) copied without its lines for
    these parameters (its ``GPS1_TYPE 14``), then the protocol's lines.

    One file, not a third one after the aircraft's: ArduPlane SITL (4.7-dev, 2025-10) then streamed
    SERIAL1's telemetry at its built-in 1 Hz instead of the aircraft file's ``MAV2_*`` rates (measured:
    any extra defaults file after the aircraft's did it, a GPS_INPUT flight's too, unless that last
    file also named a ``MAVn_`` parameter; the parameters themselves read back as set)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / PARAMETERS_FILE
    settings = ardupilot_parameters(protocol)
    lines = []
    if last_defaults is not None:  # its own lines for these names dropped: each parameter set once, here
        lines = [line for line in last_defaults.read_text(encoding="utf-8").splitlines()
                 if not line.split() or line.split()[0] not in settings]
    lines += [f"# jsbnav --gps {protocol}: ArduPilot's own GPS driver on jsbnav's receiver bytes (SERIAL3)"]
    lines += [f"{name} {value:g}" for name, value in settings.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def px4_gps_start(protocol: str, device: str) -> str:
    """PX4's shell line that starts its gps driver on ``device`` (PX4 src/drivers/gps/gps.cpp:
    ``gps start -d DEV -p ubx|nmea``; without ``-b`` it tries its baud rates in turn and configures
    the receiver at each, which a pseudo-terminal takes at any rate)."""
    return f"gps start -d {device} -p {check_protocol(protocol)}"


class GpsPort:
    """The receiver on the autopilot's GPS port, an output of the run: the scenario's receiver in
    ``protocol`` on receiver link ``link`` (:func:`jsbnav.gnss_protocols.link.open_receiver_link`:
    ``tcp:HOST:PORT``, ``pty:PATH``, ...), at the receiver rate. A TCP client's retries are timed in
    the flight's time (the autopilot's, in lockstep), as the MAVLink links' are."""

    def __init__(self, scenario, protocol: str, link: str, warn: Callable[[str], None]):
        self.time_s = 0.0  # the flight's time at the last sample
        self.output = ReceiverOutput(
            GpsOutputConfig(check_protocol(protocol), link), scenario.flight.receiver_rate_hz,
            parse_utc(scenario.mavlink.start_time_utc), scenario.receiver.nominal_quality,
            lambda url, message: warn(f"gps {url}: {message}"), clock=lambda: self.time_s)
        self.device = self.output.device

    def consume(self, sample: Sample) -> None:
        self.time_s = sample.truth.time_s
        self.output.consume(sample.fix, sample.truth.time_s)

    def close(self) -> None:
        self.output.close()

    def summary(self) -> dict[str, Any]:
        return {"gps_port": self.output.summary()}
