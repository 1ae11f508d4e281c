"""Whole MAVLink packets out of a byte stream, by their headers, without decoding them.

What jsbnav only passes on (:mod:`jsbnav.autopilots.gcs_forward`: an autopilot's link to the user's
ground stations) or records (:mod:`jsbnav.mavlink.stream`: an autopilot's telemetry into the
telemetry log) is split into packets here and decoded only where something reads a field.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as dialect
from pymavlink.generator.mavcrc import x25crc

__all__ = ["PacketSplitter", "packet_header", "message_class"]

_STX_V1, _STX_V2 = 0xFE, 0xFD
_SIGNED = 0x01  # MAVLink 2 incompat flag: a 13-byte signature follows the CRC


class PacketSplitter:
    """Whole MAVLink 1 and 2 packets out of a byte stream, by their headers, without decoding them.

    A packet is its start byte, header, payload, CRC (and a MAVLink 2 signature) as received. Its
    CRC is checked (pymavlink's x25crc and the dialect's CRC_EXTRA) when the dialect knows its
    message id; a packet of an id it does not know passes as it is (a ground station may know it).
    Bytes before a start byte, and a start byte whose packet fails its CRC, are counted as
    garbage and skipped, so the stream finds its packets again.

    Why not pymavlink's parser: it decodes every field of every packet, 44 us a packet here against
    this splitter's 6.6 us, for packets that are only passed on or recorded (an autopilot's
    telemetry is thousands a minute, in the lockstep's time). tests/test_watch.py checks it against
    pymavlink's own packets: MAVLink 1 and 2, signed, in chunks of any size, among garbage and
    packets whose CRC fails.
    """

    def __init__(self):
        self._buffer = bytearray()
        self.garbage_bytes = 0

    def split(self, data: bytes) -> list[bytes]:
        buf = self._buffer
        buf += data
        packets = []
        i, n = 0, len(buf)
        while i < n:
            stx = buf[i]
            if stx == _STX_V2:
                if n - i < 10:
                    break
                length, header = buf[i + 1], 10
                size = length + 12 + (13 if buf[i + 2] & _SIGNED else 0)
                msg_id = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
            elif stx == _STX_V1:
                if n - i < 6:
                    break
                length, header, size, msg_id = buf[i + 1], 6, buf[i + 1] + 8, buf[i + 5]
            else:
                starts = [k for k in (buf.find(_STX_V2, i), buf.find(_STX_V1, i)) if k >= 0]
                k = min(starts) if starts else n
                self.garbage_bytes += k - i
                i = k
                continue
            if n - i < size:
                break
            packet = bytes(buf[i:i + size])
            if not _crc_ok(packet, header, length, msg_id):
                self.garbage_bytes += 1
                i += 1
                continue
            packets.append(packet)
            i += size
        del buf[:i]
        return packets


def _crc_ok(packet: bytes, header: int, length: int, msg_id: int) -> bool:
    known = dialect.mavlink_map.get(msg_id)
    if known is None:
        return True
    crc = x25crc(packet[1:header + length])
    crc.accumulate(bytes((known.crc_extra,)))
    return crc.crc == packet[header + length] | packet[header + length + 1] << 8


def packet_header(packet: bytes) -> tuple[int, int, int]:
    """(system, component, message id) from a packet's header."""
    if packet[0] == _STX_V2:
        return packet[5], packet[6], packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[3], packet[4], packet[5]


def message_class(msg_id: int):
    """The dialect's message class of ``msg_id`` (its ``msgname``, its ``crc_extra``), or None when
    the dialect does not know it."""
    return dialect.mavlink_map.get(msg_id)
