"""Telemetry logs in the .tlog format that pymavlink, mavlogdump and MAVExplorer read.

A record is an 8-byte big-endian timestamp in microseconds (Unix time) followed by one raw MAVLink
packet. pymavlink's own log writer stamps only received messages, so jsbnav writes the records
itself, for what it sends and what it receives alike. The timestamps are the simulated time's
(the run's start epoch plus t), so the same run gives the same log.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..errors import JsbnavError, WriteError

__all__ = ["TlogWriter", "read_tlog", "check_tlog_start"]

_STAMP = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: Path):
        self.path = path
        try:
            self._fh = path.open("wb", buffering=1 << 16)
        except OSError as exc:
            raise WriteError.from_os_error(path, exc) from None
        self.records = 0

    def write(self, unix_us: int, packet: bytes) -> None:
        try:
            self._fh.write(_STAMP.pack(unix_us) + packet)
        except OSError as exc:
            raise WriteError.from_os_error(self.path, exc) from None
        self.records += 1

    def write_many(self, unix_us: int, packets: list[bytes]) -> None:
        """Several packets of one time, in order: what as many :meth:`write` calls would write."""
        stamp = _STAMP.pack(unix_us)
        try:
            self._fh.write(stamp + stamp.join(packets) if packets else b"")  # each packet after the stamp, in one join
        except OSError as exc:
            raise WriteError.from_os_error(self.path, exc) from None
        self.records += len(packets)

    def close(self) -> None:
        if not self._fh.closed:
            try:
                self._fh.close()
            except OSError as exc:
                raise WriteError.from_os_error(self.path, exc) from None


MAX_RECORD_BYTES = _STAMP.size + 280
"""The longest record: the stamp and a MAVLink 2 packet (10 header, 255 payload, 2 CRC, 13 signature)."""


def read_tlog(path: Path, types: Sequence[str], dialect: str = "common", hint: str = "",
              on_cut: Callable[[int], None] | None = None) -> Iterator[Any]:
    """The messages of ``types`` in a telemetry log, in order, as pymavlink reads them (each with its
    ``_timestamp``, Unix seconds). A missing, unreadable or corrupt log is a one-line
    :class:`JsbnavError` naming it (``hint`` is appended to the corrupt case: what to do instead).

    A log whose run was cut off (kill -9, a power cut, a full disk) may end inside its last record:
    that record is dropped, never an error, and ``on_cut`` is told how many bytes of it there were."""
    from pymavlink import mavutil

    if not Path(path).is_file():
        raise JsbnavError(f"{path}: telemetry log not found")
    check_tlog_start(path, hint)
    whole_end = 0  # the end of the last record pymavlink parsed (of any type)
    try:
        log = mavutil.mavlink_connection(str(path), dialect=dialect)
        try:
            post_message = log.post_message

            def parsed(msg) -> None:
                nonlocal whole_end
                post_message(msg)
                whole_end = log.f.tell()

            log.post_message = parsed
            try:
                while (message := log.recv_match(type=list(types))) is not None:
                    yield message
            except (AttributeError, TypeError, ValueError, IndexError, KeyError, struct.error):
                if not 0 < log.filesize - whole_end < MAX_RECORD_BYTES or log.f.tell() < log.filesize:
                    raise
            if log.filesize > whole_end and on_cut is not None:  # a record cut short at the end: dropped
                on_cut(log.filesize - whole_end)
        finally:
            log.close()
    except OSError as exc:
        raise JsbnavError(f"{path}: cannot read the telemetry log: {exc.strerror}") from None
    except (AttributeError, TypeError, ValueError, IndexError, KeyError, struct.error) as exc:
        # pymavlink's reader on a corrupt log
        raise JsbnavError(f"{path}: not a readable telemetry log (pymavlink: {type(exc).__name__}: {exc}){hint}") from None


_MAVLINK_STX = (0xFD, 0xFE)  # a MAVLink 2 and a MAVLink 1 packet's first byte


def check_tlog_start(path: Path, hint: str = "") -> None:
    """A :class:`JsbnavError` unless the log is empty or its first record is a timestamp and a MAVLink
    packet's first byte: pymavlink skips bytes that are no packet silently, so random bytes would
    read as a log of no messages (no alarms, no telemetry) instead of a file that is not one."""
    with Path(path).open("rb") as fh:
        head = fh.read(_STAMP.size + 1)
    if head and (len(head) <= _STAMP.size or head[_STAMP.size] not in _MAVLINK_STX):
        raise JsbnavError(f"{path}: not a telemetry log (its first record is no timestamp and MAVLink packet){hint}")
