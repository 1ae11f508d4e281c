"""The links a receiver's bytes go out on: a serial device, a pseudo-terminal, TCP, UDP.

``open_receiver_link(spec, report)`` opens one, from

- ``pty`` (or ``pty:PATH``): a pseudo-terminal pair jsbnav creates; the driver opens its other
  end, a device file named by :attr:`PtyLink.device` (``/dev/pts/N``; with ``PATH``, a symbolic
  link there names it too, removed at the end). Raw mode: no echo, no line discipline;
- ``/dev/ttyUSB0`` or ``/dev/ttyUSB0,BAUD`` (a serial device through pyserial; BAUD one of
  :data:`BAUD_RATES`, 38400 by default: a u-blox 9's UART1 out of the factory is 38400 baud);
- ``tcp:HOST:PORT`` (client), ``tcpin:HOST:PORT`` (server), ``udpout:HOST:PORT``, ``udpin:HOST:PORT``:
  jsbnav's MAVLink links (:mod:`jsbnav.mavlink.link`), which never block and report a peer's
  faults once, counted (a TCP peer that goes away mid-run: reported, reconnected or waited for).

What cannot be opened at all is a :class:`~jsbnav.mavlink.link.LinkError` of one line naming the
device or address: a missing device, no permission, an unsupported baud rate, no pseudo-terminals
on this platform, an address in use. Once open, nothing a link does stops the run: a device that
fails mid-run is reported once and counted.
"""

from __future__ import annotations

import errno
import os
import sys
import time
from collections.abc import Callable

from ..mavlink.link import Link, LinkError, Report, open_link

__all__ = ["BAUD_RATES", "DEFAULT_BAUD", "PtyLink", "SerialLink", "open_receiver_link", "check_link_spec", "link_kind"]

BAUD_RATES = (4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
"""The baud rates GNSS receivers' UARTs run at (u-blox 9 offers these; NMEA's standard is 4800)."""
DEFAULT_BAUD = 38400  # a u-blox 9's UART1 default

_NETWORK = ("tcp", "tcpin", "udpout", "udpin", "udp")

FULL_PROBE_S = 0.5
"""How long a pseudo-terminal found full is taken to stay full: its messages are dropped (and
counted) without a write until then. Any system call on a full pty costs the caller milliseconds
of wall time (Linux waits for the pty's flush worker: 1-3 ms a write with both cores busy, and a
``poll`` as much, measured), which was most of a free-running run's time when nobody reads (issue
27's benchmark, 36,000 writes an hour). A reader that drains it is found at the first write after
this; a fix output at 2 Hz or slower tries every write, as before."""


def link_kind(spec: str) -> str:
    """"pty", "serial" or the network scheme of a link spec (not checked further)."""
    if spec == "pty" or spec.startswith("pty:"):
        return "pty"
    scheme, sep, _ = spec.partition(":")
    if sep and scheme in _NETWORK:
        return scheme
    return "serial"


def _serial_spec(spec: str) -> tuple[str, int]:
    device, sep, baud_text = spec.partition(",")
    if not device.startswith("/dev/") and not device.upper().startswith("COM"):
        raise LinkError(f"{spec}: not a receiver link (pty, pty:PATH, /dev/DEVICE[,BAUD], tcp:HOST:PORT, tcpin:HOST:PORT, "
                        "udpout:HOST:PORT, udpin:HOST:PORT)")
    if not sep:
        return device, DEFAULT_BAUD
    if not baud_text.isdigit() or int(baud_text) not in BAUD_RATES:
        raise LinkError(f"{spec}: baud rate {baud_text!r} is not one a receiver uses ({', '.join(map(str, BAUD_RATES))})")
    return device, int(baud_text)


def check_link_spec(spec: str) -> None:
    """A LinkError unless ``spec`` is a receiver link that :func:`open_receiver_link` could try;
    nothing is opened."""
    kind = link_kind(spec)
    if kind == "pty":
        if spec.startswith("pty:") and not spec[4:]:
            raise LinkError(f"{spec}: pty:PATH needs the PATH of the symbolic link to make")
        return
    if kind == "serial":
        _serial_spec(spec)
        return
    from ..mavlink.link import check_url

    check_url(spec)


class SerialLink(Link):
    """A serial device through pyserial; writes never block (a full device drops whole messages)."""

    def __init__(self, spec: str, report: Report):
        super().__init__(spec, report)
        import serial

        device, baud = _serial_spec(spec)
        self.device, self.baud = device, baud
        try:
            self._port = serial.Serial(device, baud, timeout=0, write_timeout=0, exclusive=True)
        except serial.SerialException as exc:
            raise LinkError(f"{device}: {_serial_reason(exc)}") from None
        except (OSError, ValueError) as exc:
            raise LinkError(f"{device}: cannot open: {getattr(exc, 'strerror', None) or exc}") from None

    def set_baud(self, baud: int) -> None:
        """The driver told the receiver to change its baud: the port follows, as the receiver's UART would."""
        import serial

        try:
            self._port.baudrate = baud
            self.baud = baud
        except (OSError, ValueError, serial.SerialException) as exc:
            self.problem("baud", f"cannot switch to {baud} baud: {exc}; staying at {self.baud}")

    def send(self, data: bytes) -> None:
        import serial

        try:
            self._port.write(data)
            self.bytes_sent += len(data)
        except serial.SerialTimeoutException:
            self.problem("full", "the device is not taking data; dropping messages")
        except (OSError, serial.SerialException) as exc:
            self.problem("error", f"write failed: {exc}")

    def receive(self, max_bytes: int = 65536) -> bytes:
        import serial

        try:
            data = self._port.read(max_bytes)
        except (OSError, serial.SerialException) as exc:
            self.problem("error", f"read failed: {exc}")
            return b""
        self.bytes_received += len(data)
        return bytes(data)

    def selectables(self) -> list:
        return [self._port.fileno()] if self._port.is_open else []

    def close(self) -> None:
        self._port.close()


def _serial_reason(exc: Exception) -> str:
    """One line of why pyserial could not open a device: its errno, said plainly."""
    code = getattr(exc, "errno", None)
    if code == errno.ENOENT:
        return "no such device (is the USB-serial adapter plugged in? ls /dev/tty*)"
    if code in (errno.EACCES, errno.EPERM):
        return "permission denied (on Linux: add yourself to the dialout group and log in again)"
    if code == errno.EBUSY:
        return "busy: another program has it open"
    return f"cannot open: {getattr(exc, 'strerror', None) or exc}"


class PtyLink(Link):
    """A pseudo-terminal pair: jsbnav writes on the master side; the driver opens :attr:`device`.

    jsbnav keeps the slave side open too, so the pair lives until the end of the run whatever the
    driver does (a driver that closes and reopens it, as PX4's does at each baud it tries, finds
    it still there); what it wrote while nobody read waits in the terminal's buffer, and past
    that is dropped whole and counted.
    """

    def __init__(self, spec: str, report: Report, handles: tuple[int, int, str, str | None] | None = None):
        """``handles``: (master, slave, device, symlink) of a pair another process made and
        :meth:`hand_over` gave this one (the table's helper, :mod:`jsbnav.records.rowformat`)."""
        super().__init__(spec, report)
        self._full_at: float | None = None  # when a write last found the buffer full (None: not full)
        if handles is not None:
            self._master, self._slave, self.device, self.symlink = handles
            return
        if not hasattr(os, "openpty"):
            raise LinkError(f"{spec}: this platform has no pseudo-terminals (use a serial device or TCP)")
        import termios
        import tty

        try:
            self._master, self._slave = os.openpty()
        except OSError as exc:
            raise LinkError(f"{spec}: cannot create a pseudo-terminal: {exc.strerror}") from None
        tty.setraw(self._slave, termios.TCSANOW)  # no echo of the driver's bytes, no line editing
        os.set_blocking(self._master, False)
        self.device = os.ttyname(self._slave)
        self.symlink: str | None = None
        if spec.startswith("pty:"):
            path = spec[4:]
            try:
                if os.path.islink(path):
                    os.unlink(path)  # one an earlier run left
                os.symlink(self.device, path)
            except OSError as exc:
                self.close()
                raise LinkError(f"{spec}: cannot make the symbolic link {path}: {exc.strerror}") from None
            self.symlink = path

    def send(self, data: bytes) -> None:
        if self._full_at is not None and time.monotonic() - self._full_at < FULL_PROBE_S:
            self._dropped()  # full a moment ago: no write (FULL_PROBE_S)
            return
        try:
            taken = os.write(self._master, data)
        except BlockingIOError:
            self._full_at = time.monotonic()
            self._dropped()
            return
        except OSError as exc:
            self.problem("error", f"write failed: {exc.strerror}")
            return
        self.bytes_sent += taken
        if taken < len(data):  # the rest cannot wait: the next message must start whole
            self._full_at = time.monotonic()
            self._dropped()
        else:
            self._full_at = None

    def _dropped(self) -> None:
        self.problem("full", "nobody is reading the pseudo-terminal and its buffer is full; dropping messages")

    def receive(self, max_bytes: int = 65536) -> bytes:
        try:
            data = os.read(self._master, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # Linux: no one has the other side open
                return b""
            self.problem("error", f"read failed: {exc.strerror}")
            return b""
        self.bytes_received += len(data)
        return data

    def selectables(self) -> list:
        return [self._master]

    def hand_over(self) -> tuple[int, int, str, str | None]:
        """(master, slave, device, symlink) for another process that inherits the two descriptors
        (``PtyLink(spec, report, handles)`` there), which then owns the pair and its symbolic link;
        this side forgets them: :meth:`close` (after the other has them) closes only its copies."""
        handles = (self._master, self._slave, self.device, self.symlink)
        self.symlink = None
        return handles

    def close(self) -> None:
        if self.symlink is not None:
            try:
                os.unlink(self.symlink)
            except OSError:
                pass  # already gone: nothing of ours left there
            self.symlink = None
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass  # closed already
        self._master = self._slave = -1


def open_receiver_link(spec: str, report: Report, clock: Callable[[], float], clock_unit: str = "s") -> Link:
    """One receiver link (module docstring); ``clock`` times a TCP client's retries."""
    kind = link_kind(spec)
    if kind == "pty":
        return PtyLink(spec, report)
    if kind == "serial":
        if sys.platform == "win32" and not spec.upper().startswith("COM"):
            raise LinkError(f"{spec}: not a serial device on this platform (COMn)")
        return SerialLink(spec, report)
    return open_link(spec, report, clock, clock_unit)
