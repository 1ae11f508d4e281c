"""An autopilot's own GPS driver fed with jsbnav's receiver bytes: ``--gps ubx|nmea``.

``jsbnav ardupilot --gps ubx`` and ``jsbnav px4 --gps ubx`` give the autopilot its GPS the way a
real receiver does: the receiver's fixes (faults, indicators and time faults included) in u-blox
UBX or NMEA 0183 (:mod:`jsbnav.gnss_protocols`), at the receiver rate, on the port its GPS driver
reads, instead of MAVLink's GPS_INPUT or HIL_GPS. :class:`GpsPort` is that receiver: an output of
the run (:mod:`jsbnav.pipeline`), stepped at every sample, which sends the sample's epoch and reads
what the driver sends back (its configuration at boot), counted, never fatal.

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
  (:class:`PtyPort`); PX4's simulator then gets no HIL_GPS. PX4's driver configures the
  receiver and waits for its answers (ACK-ACK, MON-VER), which :mod:`jsbnav.gnss_protocols` gives.
"""

from __future__ import annotations

import errno
import os
import termios
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import JsbnavError, UsageError
from ..samples import Sample

__all__ = ["GPS_PROTOCOLS", "ARDUPILOT_GPS_TYPE", "PROTOCOL_MESSAGES", "check_protocol", "encoder_for", "ardupilot_parameters",
           "write_ardupilot_parameters", "GpsPort", "PtyPort",
           "UbxConfigurationAnswers", "px4_gps_start"]

GPS_PROTOCOLS = ("ubx", "nmea")
# ArduPilot's GPS1_TYPE for each (AP_GPS.h GPS_Type: 2 UBLOX, 5 NMEA)
ARDUPILOT_GPS_TYPE = {"ubx": 2, "nmea": 5}
# What the receiver sends each epoch: a u-blox's navigation solution, its time, its monitors; an
# NMEA receiver's fix, recommended minimum, course and speed, DOPs, error estimates, date
PROTOCOL_MESSAGES = {
    "ubx": ("NAV-PVT", "NAV-DOP", "NAV-STATUS", "NAV-TIMEGPS", "NAV-TIMEUTC", "MON-RF", "MON-HW", "SEC-SIG"),
    "nmea": ("GGA", "RMC", "VTG", "GSA", "GST", "ZDA"),
}
PARAMETERS_FILE = "gps_port.parm"


def encoder_for(protocol: str, start_unix_s: float, nominal) -> Any:
    """The protocol's encoder of :mod:`jsbnav.gnss_protocols` for a run starting at UTC
    ``start_unix_s``, a fix without its own quality reporting ``nominal``."""
    if check_protocol(protocol) == "ubx":
        from ..gnss_protocols.ubx import UbxEncoder

        return UbxEncoder(start_unix_s, nominal)
    from ..gnss_protocols.nmea import NmeaEncoder

    return NmeaEncoder(start_unix_s, nominal)


def check_protocol(protocol: str) -> str:
    if protocol not in GPS_PROTOCOLS:
        raise UsageError(f"--gps: expected one of {', '.join(GPS_PROTOCOLS)}, got {protocol!r}")
    return protocol


def ardupilot_parameters(protocol: str) -> dict[str, float]:
    """ArduPilot's parameters for its GPS1 driver on jsbnav's bytes (module docstring)."""
    return {"SIM_GPS1_ENABLE": 0, "GPS1_TYPE": ARDUPILOT_GPS_TYPE[check_protocol(protocol)], "GPS_AUTO_CONFIG": 0}


def write_ardupilot_parameters(protocol: str, folder: Path) -> Path:
    """The defaults file of :func:`ardupilot_parameters` in ``folder``, to be loaded after the
    aircraft's (a later defaults file wins): the aircraft's ``GPS1_TYPE 14`` becomes the protocol's."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / PARAMETERS_FILE
    lines = [f"# jsbnav --gps {protocol}: ArduPilot's own GPS driver on jsbnav's receiver bytes (SERIAL3)"]
    lines += [f"{name} {value:g}" for name, value in ardupilot_parameters(protocol).items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def px4_gps_start(protocol: str, device: str) -> str:
    """PX4's shell line that starts its gps driver on ``device`` (PX4 src/drivers/gps/gps.cpp:
    ``gps start -d DEV -p ubx|nmea``; without ``-b`` it tries its baud rates in turn and configures
    the receiver at each, which a pseudo-terminal takes at any rate)."""
    return f"gps start -d {device} -p {check_protocol(protocol)}"


class UbxConfigurationAnswers:
    """A u-blox's answers to what a driver sends it at boot: ACK-ACK to every configuration message
    (class 0x06: CFG-PRT, CFG-RATE, CFG-MSG, CFG-VALSET, ...), MON-VER to its poll (the identity of
    :data:`jsbnav.gnss_protocols.ubx.MON_VER_IDENTITY`, a ZED-F9P of protocol 27.12), built with pyubx2.
    Frames are found in the byte stream however the reads cut it; what is not a UBX frame with a
    good checksum is counted in :attr:`unknown_bytes`, never fatal."""

    _CFG, _MON, _MON_VER = 0x06, 0x0A, 0x04

    def __init__(self):
        from pyubx2 import GET, UBXMessage

        from ..gnss_protocols.ubx import MON_VER_IDENTITY

        software, hardware, extensions = MON_VER_IDENTITY
        payload = software.encode().ljust(30, b"\0") + hardware.encode().ljust(10, b"\0") + b"".join(
            e.encode().ljust(30, b"\0") for e in extensions)
        self._mon_ver = UBXMessage(b"\x0a", b"\x04", GET, payload=payload).serialize()
        self._ack = lambda cls, msg: UBXMessage("ACK", "ACK-ACK", GET, clsID=cls, msgID=msg).serialize()
        self._buffer = b""
        self.answered: dict[str, int] = {}
        self.unknown_bytes = 0

    def __call__(self, data: bytes) -> bytes:
        from ..gnss_protocols.ubx import ubx_checksum

        buf, out = self._buffer + data, []
        while True:
            start = buf.find(b"\xb5\x62")
            if start < 0:
                self.unknown_bytes += len(buf) - (1 if buf.endswith(b"\xb5") else 0)
                buf = buf[-1:] if buf.endswith(b"\xb5") else b""
                break
            self.unknown_bytes += start
            buf = buf[start:]
            if len(buf) < 6:
                break
            length = int.from_bytes(buf[4:6], "little")
            if len(buf) < 8 + length:
                break
            frame, buf = buf[:8 + length], buf[8 + length:]
            if ubx_checksum(frame[2:6 + length]) != frame[6 + length:]:
                self.unknown_bytes += len(frame)
                continue
            cls, msg = frame[2], frame[3]
            if cls == self._CFG:
                out.append(self._ack(cls, msg))
                self.answered["ACK-ACK"] = self.answered.get("ACK-ACK", 0) + 1
            elif (cls, msg) == (self._MON, self._MON_VER) and length == 0:
                out.append(self._mon_ver)
                self.answered["MON-VER"] = self.answered.get("MON-VER", 0) + 1
        self._buffer = buf
        return b"".join(out)


class PtyPort:
    """A pseudo-terminal pair: jsbnav holds the master, the driver opens :attr:`device` (the
    slave's name). Raw, non-blocking; what the driver has not read yet waits in the kernel's buffer,
    and a full buffer drops the epoch (counted), never blocks the flight."""

    def __init__(self):
        try:
            self._master, self._slave = os.openpty()
        except OSError as exc:
            raise JsbnavError(f"--gps: cannot make a pseudo-terminal pair: {exc.strerror}") from None
        self.device = os.ttyname(self._slave)
        tty.setraw(self._slave, termios.TCSANOW)  # no echo, no line discipline: the receiver's bytes as they are
        os.set_blocking(self._master, False)
        self._fds = (self._master, self._slave)
        self.dropped_bytes = 0

    def send(self, data: bytes) -> None:
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:  # EIO: no one holds the other end (the driver closed it); the flight goes on
            if exc.errno != errno.EIO:
                raise
            written = 0
        self.dropped_bytes += len(data) - written

    def receive(self, max_bytes: int = 65536) -> bytes:
        try:
            return os.read(self._master, max_bytes)
        except (BlockingIOError, OSError):
            return b""

    def close(self) -> None:
        """Closes both ends once (the run closes its outputs, and the flight closes it again)."""
        fds, self._fds = self._fds, ()
        for fd in fds:
            os.close(fd)


class GpsPort:
    """The receiver on the autopilot's GPS port: an output of the run. ``link`` has ``send`` and
    ``receive`` (a TCP link of :func:`jsbnav.mavlink.link.open_link`, a :class:`PtyPort`), opened by
    ``open_link`` at the first sample (the autopilot is up by then); ``encoder`` is the protocol's
    (``epoch(fix, names, sample_time_s) -> bytes``); ``answer`` turns what the driver sent into the
    receiver's replies (``bytes -> bytes``), or None for a driver that gets none."""

    def __init__(self, protocol: str, where: str, open_link: Callable[[], Any], encoder: Any,
                 answer: Callable[[bytes], bytes] | None = None, second: bool = False):
        self.protocol = check_protocol(protocol)
        self.where = where
        self._open = open_link
        self.link = None
        self.encoder = encoder
        self._answer = answer
        self._names = PROTOCOL_MESSAGES[protocol]
        self._second = second
        self.epochs = 0
        self.bytes_sent = 0
        self.bytes_received = 0
        self.answers_sent = 0
        self._first_received = b""
        self.time_s = 0.0  # the flight's time at the last sample: what a TCP link's retries are timed in

    FIRST_BYTES_KEPT = 64  # what the driver sent first, in the summary (hex): its configuration, its probes

    def consume(self, sample: Sample) -> None:
        self.time_s = sample.truth.time_s
        if self.link is None:
            self.link = self._open()
        fix = sample.fix2 if self._second else sample.fix
        data = self.encoder.epoch(fix, self._names, sample.truth.time_s)
        self.link.send(data)
        self.epochs += 1
        self.bytes_sent += len(data)
        while received := self.link.receive():
            if self.bytes_received < self.FIRST_BYTES_KEPT:
                self._first_received += received[:self.FIRST_BYTES_KEPT - self.bytes_received]
            self.bytes_received += len(received)
            if self._answer is not None and (reply := self._answer(received)):
                self.link.send(reply)
                self.answers_sent += 1

    def close(self) -> None:
        link, self.link = self.link, None
        if link is not None:
            link.close()

    def summary(self) -> dict[str, Any]:
        return {"gps_port": {"protocol": self.protocol, "port": self.where, "messages": list(self._names),
                             "epochs": self.epochs, "bytes_sent": self.bytes_sent, "bytes_received": self.bytes_received,
                             "answers_sent": self.answers_sent,
                             "first_bytes_received": self._first_received.hex(),
                             "clamped": dict(getattr(self.encoder, "clamped", {})),
                             "answered": dict(getattr(self._answer, "answered", {})),
                             "unknown_bytes_received": getattr(self._answer, "unknown_bytes", None)}}
