"""MAVLink 2 encoding of the receiver's fixes and of the ground truth: pure, no transport.

Every builder returns the packed bytes of one message, built with pymavlink's MAVLink 2 dialect
(``pymavlink.dialects.v20.development``, chosen here explicitly: MAVLink 1 has no extension fields;
development is common, message for message and byte for byte, plus the messages still in review).
SI values become MAVLink units right here, and only here (degE7, mm, cm/s, cdeg, us, ms).
Integers are rounded to nearest (ties to even, Python's ``round``); a value outside its field's
range is clamped to the range and counted in :attr:`Encoder.clamped` under "MESSAGE.field",
never wrapped.

GNSS_INTEGRITY, the receiver's jamming and spoofing states (MAVLink's development dialect: common has
no such message), goes beside GPS_RAW_INT (:meth:`Encoder.gnss_integrity`).

The simulator's side of PX4's HIL (HIL_SENSOR, HIL_STATE_QUATERNION) is here too (:mod:`jsbnav.autopilots.px4_hil`).

The ground truth travels on the same link from its own component (:data:`TRUTH_COMPONENT_ID`) as
NAMED_VALUE_FLOAT messages (:data:`TRUTH_NAMES`), so a test can be scored from the telemetry log.
A reference-speed meter (the ``reference_speed`` channel) speaks from a component of its own
(:data:`REFERENCE_COMPONENT_ID`): NAMED_VALUE_FLOAT :data:`REFERENCE_NAME`, its measured ground
speed in m/s, so that a monitor can take it without reading the ground truth.

No HEARTBEAT of jsbnav's says it is an autopilot (MAV_AUTOPILOT_INVALID; :meth:`Encoder.heartbeat`),
and what it answers to a ground station's requests, as a sensor would, is packed here too
(:meth:`Encoder.answer`; which requests are jsbnav's to answer, :mod:`jsbnav.mavlink.stream` says).

Every message goes through one MAVLink 2 framing, :class:`DirectPacker`, held byte for byte to
pymavlink's own packing (:func:`pack_message`) by tests/test_encode_direct.py.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Mapping
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink2  # common and GNSS_INTEGRITY: one dialect to import, not two

from ..gnss_time import SECONDS_PER_WEEK, gps_week_and_ms
from ..samples import (
    JAMMING_CRITICAL,
    JAMMING_OK,
    JAMMING_UNKNOWN,
    JAMMING_WARNING,
    RECEIVER_NO_FIX,
    SPOOFING_INDICATED,
    SPOOFING_MULTIPLE,
    SPOOFING_NONE,
    SPOOFING_UNKNOWN,
    ErrorSample,
    Fix,
)
from ..sns.channels import CHANNELS, GROUND_SPEED
from ..sns.receiver import ReceiverConfig
from ..units import STANDARD_GRAVITY_MPS2

if TYPE_CHECKING:
    from ..samples import BodyState
    from ..sim.sensors import SensorReading

__all__ = [
    "TRUTH_COMPONENT_ID",
    "REFERENCE_COMPONENT_ID",
    "REFERENCE_NAME",
    "TRUTH_NAMES",
    "TRUTH_FIELDS",
    "SPOOFING_TRUTH_NAMES",
    "TIME_FAULT_TRUTH_NAMES",
    "JAMMING_TRUTH_NAMES",
    "quaternion_from_euler",
    "HIL_SENSOR_ALL_FIELDS",
    "Encoder",
    "pack_message",
    "DirectPacker",
    "ANSWERED",
    "GNSS_INTEGRITY_JAMMING",
    "GNSS_INTEGRITY_SPOOFING",
]

TRUTH_COMPONENT_ID = mavlink2.MAV_COMP_ID_USER1  # 25: jsbnav's ground-truth component
REFERENCE_COMPONENT_ID = mavlink2.MAV_COMP_ID_USER2  # 26: the reference-speed meter
SECOND_TRUTH_COMPONENT_ID = mavlink2.MAV_COMP_ID_USER3  # 27: the second receiver's ground truth (the same names)


def named_float_names(names) -> tuple[bytes, ...]:
    """``names`` (str) as NAMED_VALUE_FLOAT names for :class:`NamedFloatPacker`: ASCII, 1 to 10 bytes, no NUL."""
    out = tuple(name.encode("ascii") for name in names)
    for name in out:
        if not 0 < len(name) <= 10 or b"\x00" in name:
            raise ValueError(f"{name!r} cannot be a NAMED_VALUE_FLOAT name (1 to 10 ASCII characters, no NUL)")
    return out


REFERENCE_NAME = "ref_speed"  # its NAMED_VALUE_FLOAT: the measured reference ground speed, m/s
TRUTH_FIELDS = {
    "lambda": "failure indicator lambda(k), 0 or 1 (7)",
    "mean": "mean jump m(k) of the channel's error, in its unit (9)",
    "vstate": "variance state index, 0-based (10)",
    "error": "the channel's error eps(k), in its unit (7)",
}
TRUTH_NAMES = {f"{GROUND_SPEED.truth_prefix}_{k}": v for k, v in TRUTH_FIELDS.items()}  # ground speed: gt_lambda ...
RECEIVER_TRUTH_NAME = "rx_state"  # NAMED_VALUE_FLOAT: the receiver's state (events), with the channels' truth
_RECEIVER_TRUTH_NAME_BYTES = RECEIVER_TRUTH_NAME.encode("ascii")
# A spoofed receiver's ground truth (jsbnav.sns.spoofing), one NAMED_VALUE_FLOAT each a sample, in this order
SPOOFING_TRUTH_NAMES = {
    "rx_spoof": "the attack's phase: 0 none, 1 capture, 2 pull-off, 3 meaconing (jsbnav.sns.spoofing.PHASES)",
    "rx_spoof_n": "the spoofing offset north: the reported position less the unspoofed one, m",
    "rx_spoof_e": "... east, m",
    "rx_spoof_d": "... down, m",
}
# A receiver with time or output faults (jsbnav.sns.time_faults): their ground truth, in this order
TIME_FAULT_TRUTH_NAMES = {
    "rx_tfault": "the time or output fault: 0 none, 1 time_jump, 2 frozen, 3 week_rollover, 4 leap_seconds, 5 rate_drop, "
                 "6 intermittent (jsbnav.sns.time_faults.KINDS)",
    "rx_tf_off": "the reported time stamp less the sample's epoch, s (frozen: minus the resent fix's age)",
}
_SPOOFING_TRUTH_NAMES_BYTES = named_float_names(SPOOFING_TRUTH_NAMES)
_TIME_FAULT_TRUTH_NAMES_BYTES = named_float_names(TIME_FAULT_TRUTH_NAMES)
# A jammed receiver's ground truth (jsbnav.sns.jamming), one NAMED_VALUE_FLOAT each a sample, in this order
JAMMING_TRUTH_NAMES = {
    "jam_js": "the jammer-to-signal ratio J/S at the antenna, dB (-inf: no jammer)",
    "jam_cn0": "the effective C/N0 of a satellite of the nominal C/N0, dB-Hz",
    "jam_state": "the jamming state the receiver reports: 1 ok, 2 warning, 3 critical (u-blox jammingState)",
    "jam_pn": "the noise the jamming added to the fix's north position, m",
    "jam_pe": "... to its east position, m",
    "jam_pd": "... to its down position, m",
    "jam_vn": "... to its north velocity, m/s",
    "jam_ve": "... to its east velocity, m/s",
    "jam_vd": "... to its down velocity, m/s",
}
_JAMMING_TRUTH_NAMES_BYTES = named_float_names(JAMMING_TRUTH_NAMES)

_U16_UNKNOWN = 65535  # UINT16_MAX: "unknown" in GPS_RAW_INT and HIL_GPS
GPS_FIX_TYPE_2D = mavlink2.GPS_FIX_TYPE_2D_FIX
# GPS_INPUT's ignore_flags: with no fix every field but the fix type and the time; with a 2D fix
# the vertical ones (a 2D fix has no altitude)
_GPS_INPUT_IGNORE_ALL = (mavlink2.GPS_INPUT_IGNORE_FLAG_ALT | mavlink2.GPS_INPUT_IGNORE_FLAG_HDOP | mavlink2.GPS_INPUT_IGNORE_FLAG_VDOP
                         | mavlink2.GPS_INPUT_IGNORE_FLAG_VEL_HORIZ | mavlink2.GPS_INPUT_IGNORE_FLAG_VEL_VERT
                         | mavlink2.GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY | mavlink2.GPS_INPUT_IGNORE_FLAG_HORIZONTAL_ACCURACY
                         | mavlink2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY)
_GPS_INPUT_IGNORE_2D = (mavlink2.GPS_INPUT_IGNORE_FLAG_ALT | mavlink2.GPS_INPUT_IGNORE_FLAG_VDOP | mavlink2.GPS_INPUT_IGNORE_FLAG_VEL_VERT
                        | mavlink2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY)
_F32_MAX = 3.4028234663852886e38  # the largest finite float32
# The requests of a ground station that jsbnav answers (Encoder.answer), as a sensor would
# (request -> the message that answers it)
ANSWERED = {"PARAM_REQUEST_LIST": "PARAM_VALUE", "PARAM_REQUEST_READ": "PARAM_VALUE", "MISSION_REQUEST_LIST": "MISSION_COUNT",
            "COMMAND_LONG": "COMMAND_ACK", "COMMAND_INT": "COMMAND_ACK", "FILE_TRANSFER_PROTOCOL": "FILE_TRANSFER_PROTOCOL"}
_NO_PARAM_INDEX = 65535  # PARAM_VALUE.param_index: -1 as uint16, no index (MAVProxy and QGroundControl read it so)
# MAVLink FTP (mavlink.io/en/services/ftp.html): the payload's 12-byte header, its opcodes ACK and NAK, and the NAK
# error "unknown command / opcode": what a component without an FTP server answers to every request
_FTP_PAYLOAD_BYTES, _FTP_HEADER_BYTES = 251, 12
_FTP_ACK, _FTP_NAK, _FTP_ERR_UNKNOWN_COMMAND = 128, 129, 7
# GNSS_INTEGRITY's jamming and spoofing states from the u-blox states the receiver reports
# (jsbnav.samples.ReceiverIndicators), as PX4 maps them (its ubx driver passes NAV-STATUS spoofDetState
# and MON-RF jammingState into sensor_gps unchanged, whose enums are MAVLink's, and its mavlink module
# sends them as GNSS_INTEGRITY): u-blox's "warning" (interference visible, fix still OK) is MAVLink's
# MITIGATED, its "critical" (interference visible, no fix) DETECTED; MAVLink has no state for u-blox's
# "spoofing indicated" and PX4 sends MITIGATED, "multiple indications" DETECTED.
GNSS_INTEGRITY_JAMMING = {JAMMING_UNKNOWN: mavlink2.GPS_JAMMING_STATE_UNKNOWN,
                          JAMMING_OK: mavlink2.GPS_JAMMING_STATE_NOT_JAMMED,
                          JAMMING_WARNING: mavlink2.GPS_JAMMING_STATE_MITIGATED,
                          JAMMING_CRITICAL: mavlink2.GPS_JAMMING_STATE_DETECTED}
GNSS_INTEGRITY_SPOOFING = {SPOOFING_UNKNOWN: mavlink2.GPS_SPOOFING_STATE_UNKNOWN,
                           SPOOFING_NONE: mavlink2.GPS_SPOOFING_STATE_NOT_SPOOFED,
                           SPOOFING_INDICATED: mavlink2.GPS_SPOOFING_STATE_MITIGATED,
                           SPOOFING_MULTIPLE: mavlink2.GPS_SPOOFING_STATE_DETECTED}
_NOT_AVAILABLE_U8 = 255  # GNSS_INTEGRITY's abstract quality values: "255 if not available"
_FOM_RANGE = (0, _U16_UNKNOWN - 1)  # raim_hfom / raim_vfom, cm: UINT16_MAX is "unknown" (PX4 sends it so)


def pack_message(message, mav: mavlink2.MAVLink) -> bytes:
    """Pack with ``mav``'s ids and sequence number, and advance it (pymavlink does that only in send)."""
    packet = message.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return packet


_V2_HEADER = struct.Struct("<BBBBBBHB")  # MAVLink 2 after STX 0xFD: len, incompat, compat, seq, sysid, compid, msgid (24 bits)
_CRC = struct.Struct("<H")


def _crc16_slow(data: bytes) -> int:
    return mavlink2.x25crc(data).crc


# MAVLink's CRC-16/MCRF4XX (X.25, from 0xFFFF): fastcrc's, as pymavlink uses when it is installed (it
# is a dependency), called directly (no wrapper: every packet pays for one call)
_crc16 = mavlink2.mcrf4xx if mavlink2.mcrf4xx is not None else _crc16_slow


class DirectPacker:
    """One message type packed as :func:`pack_message` packs it, byte for byte, without a message
    object: its fields go straight into the pymavlink class's ``unpacker`` in the class's
    ``ordered_fieldnames`` order (wire order: by size, the MAVLink 2 extensions last), then into an
    unsigned MAVLink 2 frame with the class's ``crc_extra``: the bytes pymavlink's
    ``MAVLink_message._pack`` gives (the payload's trailing zero bytes cut, at least one kept; X.25
    CRC over the header after STX, the payload and CRC_EXTRA). Building and packing a pymavlink
    object costs several times more, and a run packs several such messages a sample (issue 13).

    This is jsbnav's one MAVLink framing: every message sent every sample or every lockstep frame
    goes through it, pymavlink's own packing (:func:`pack_message`) being its tested reference
    (tests/test_encode_direct.py) and what a link that signs gets instead (pymavlink signs, jsbnav
    does not).

    An array field (other than char[], which is one bytes value) is given element by element, as
    the unpacker takes it: :attr:`fields` names each element (``attitude_quaternion[0]`` ...)."""

    __slots__ = ("_arrays", "_crc_extra", "_msg_id_high", "_msg_id_low", "_pack_payload", "fields", "message_class")

    def __init__(self, message_class: type):
        self.message_class = message_class
        # (field, number of elements the caller gives: 1, or the array's length), in wire order
        shape = []
        for name, length in zip(message_class.ordered_fieldnames, message_class.array_lengths):
            is_array = length and message_class.fieldtypes[message_class.fieldnames.index(name)] != "char"
            shape.append((name, length if is_array else 0))
        self._arrays = tuple(shape) if any(n for _, n in shape) else None
        self.fields = tuple(name if not n else f"{name}[{i}]" for name, n in shape for i in range(max(n, 1)))
        self._pack_payload = message_class.unpacker.pack
        self._msg_id_low, self._msg_id_high = message_class.id & 0xFFFF, message_class.id >> 16
        self._crc_extra = bytes([message_class.crc_extra])

    def pack(self, mav: mavlink2.MAVLink, *values) -> bytes:
        """The packet of the message whose fields are ``values``, in :attr:`fields` order; ``mav``'s
        ids and sequence number, which advances."""
        if mav.signing.sign_outgoing:
            return pack_message(self.message_class(**self._by_name(values)), mav)
        payload = self._pack_payload(*values).rstrip(b"\x00") or b"\x00"
        seq = mav.seq
        mav.seq = (seq + 1) & 255
        # the header after STX: len, incompat and compat flags (none), seq, sysid, compid, msgid (24 bits)
        frame = _V2_HEADER.pack(len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent, self._msg_id_low,
                                self._msg_id_high) + payload
        return b"\xfd" + frame + _CRC.pack(_crc16(frame + self._crc_extra))

    def _by_name(self, values: tuple) -> dict:
        """The constructor's keyword arguments: arrays as lists."""
        if self._arrays is None:
            return dict(zip(self.fields, values))
        fields, at = {}, 0
        for name, n in self._arrays:
            fields[name] = list(values[at:at + n]) if n else values[at]
            at += max(n, 1)
        return fields


class NamedFloatPacker:
    """NAMED_VALUE_FLOAT packets of one source and one time, several at once, byte for byte as
    :class:`DirectPacker` packs each (and so pymavlink: tests/test_encode_direct.py): the ground
    truth is most of what a run's telemetry log holds (45 a sample with jamming on both
    receivers), and one struct call a packet for the header and the two numbers, the name
    appended, is half the cost of the general packer. A name is 1 to 10 ASCII bytes with no NUL
    (:func:`named_float_names`), so the payload's trailing zeros pymavlink cuts are exactly the
    name's padding: the payload is the two numbers and the name."""

    def __init__(self):
        cls = mavlink2.MAVLink_named_value_float_message
        if tuple(cls.ordered_fieldnames) != ("time_boot_ms", "value", "name") or cls.id >> 16:
            raise RuntimeError("pymavlink's NAMED_VALUE_FLOAT is not the one NamedFloatPacker was written for")
        # the header after STX (len, incompat and compat flags, seq, sysid, compid, msgid) and the payload's two numbers
        self._head = struct.Struct("<BBBBBBHBIf").pack
        self._msg_id = cls.id
        self._crc_extra = bytes([cls.crc_extra])

    def pack_many(self, mav: mavlink2.MAVLink, time_boot_ms: int, values, names) -> list[bytes]:
        """One packet a (value, name) pair, in order, from ``mav``'s ids, its sequence advancing by one a packet."""
        if mav.signing.sign_outgoing:
            return [_NAMED_VALUE_FLOAT.pack(mav, time_boot_ms, value, name) for value, name in zip(values, names)]
        head, crc, crc_pack, extra, msg_id = self._head, _crc16, _CRC.pack, self._crc_extra, self._msg_id
        seq, system, component = mav.seq, mav.srcSystem, mav.srcComponent
        packets = []
        for value, name in zip(values, names):
            frame = head(8 + len(name), 0, 0, seq, system, component, msg_id, 0, time_boot_ms, value) + name
            packets.append(b"\xfd" + frame + crc_pack(crc(frame + extra)))
            seq = (seq + 1) & 255
        mav.seq = seq
        return packets


# Per channel, the NAMED_VALUE_FLOAT names of its TRUTH_FIELDS, in order, and the fields as
# Encoder.clamped counts them
_TRUTH_NAMES_BYTES = {c.name: (named_float_names(f"{c.truth_prefix}_{k}" for k in TRUTH_FIELDS),
                               tuple(f"NAMED_VALUE_FLOAT.{c.truth_prefix}_{k}" for k in TRUTH_FIELDS))
                      for c in CHANNELS.values()}


# The messages sent every sample (and HEARTBEAT, SYSTEM_TIME), packed directly; each call site
# passes the fields in the packer's (the class's ordered_fieldnames) order, tests/test_encode_direct.py
# holds every one byte-identical to pymavlink's pack.
_HEARTBEAT = DirectPacker(mavlink2.MAVLink_heartbeat_message)
_NAMED_VALUE_FLOAT = DirectPacker(mavlink2.MAVLink_named_value_float_message)  # the ground truth: most of what a run sends
_NAMED_VALUE_FLOATS = NamedFloatPacker()  # the same, several a call
_HIL_SENSOR = DirectPacker(mavlink2.MAVLink_hil_sensor_message)  # every lockstep frame of PX4's HIL
# The answers to a ground station's requests (Encoder.answer)
_PARAM_VALUE = DirectPacker(mavlink2.MAVLink_param_value_message)
_MISSION_COUNT = DirectPacker(mavlink2.MAVLink_mission_count_message)
_COMMAND_ACK = DirectPacker(mavlink2.MAVLink_command_ack_message)
_FILE_TRANSFER_PROTOCOL = DirectPacker(mavlink2.MAVLink_file_transfer_protocol_message)
_SYSTEM_TIME = DirectPacker(mavlink2.MAVLink_system_time_message)
_GPS_RAW_INT = DirectPacker(mavlink2.MAVLink_gps_raw_int_message)
_GPS2_RAW = DirectPacker(mavlink2.MAVLink_gps2_raw_message)
_GPS_INPUT = DirectPacker(mavlink2.MAVLink_gps_input_message)
_HIL_GPS = DirectPacker(mavlink2.MAVLink_hil_gps_message)
_GLOBAL_POSITION_INT = DirectPacker(mavlink2.MAVLink_global_position_int_message)
_HIL_STATE_QUATERNION = DirectPacker(mavlink2.MAVLink_hil_state_quaternion_message)  # every lockstep frame of PX4's HIL
# GNSS_INTEGRITY (id 441) is in MAVLink's development dialect only (pymavlink 2.4.42 on); its frame is
# packed with the common dialect's MAVLink objects all the same (ids, sequence number: the framing is one)
_GNSS_INTEGRITY = DirectPacker(mavlink2.MAVLink_gnss_integrity_message)
_REFERENCE_NAME_BYTES = REFERENCE_NAME.encode("ascii")

# Integer fields' ranges (lo, hi), for Encoder._int
_LAT_RANGE, _LON_RANGE = (-900000000, 900000000), (-1800000000, 1800000000)
_I32_RANGE, _U32_RANGE, _U16_RANGE, _CM_S_RANGE = (-(2**31), 2**31 - 1), (0, 2**32 - 1), (0, _U16_UNKNOWN - 1), (-32767, 32767)


def _quantisation(message: str, *fields: tuple[str, tuple[int, int]]) -> tuple[tuple[float, float, int, int, str], ...]:
    """(lo - 0.5, hi + 0.5, lo, hi, "MESSAGE.field") of each (field, (lo, hi)): :meth:`Encoder._ints`'s table."""
    return tuple((lo - 0.5, hi + 0.5, lo, hi, f"{message}.{name}") for name, (lo, hi) in fields)


# In the order the fields are quantised, which is the order Encoder.clamped first counts them in
_RAW_INTS = {m: _quantisation(m, ("lat", _LAT_RANGE), ("lon", _LON_RANGE), ("alt", _I32_RANGE), ("eph", _U16_RANGE), ("epv", _U16_RANGE),
                              ("vel", _U16_RANGE), ("alt_ellipsoid", _I32_RANGE), ("h_acc", _U32_RANGE), ("v_acc", _U32_RANGE),
                              ("vel_acc", _U32_RANGE), ("hdg_acc", _U32_RANGE))
             for m in ("GPS_RAW_INT", "GPS2_RAW")}
_HIL_GPS_INTS = _quantisation("HIL_GPS", ("lat", _LAT_RANGE), ("lon", _LON_RANGE), ("alt", _I32_RANGE), ("eph", _U16_RANGE),
                              ("epv", _U16_RANGE), ("vel", _U16_RANGE), ("vn", _CM_S_RANGE), ("ve", _CM_S_RANGE), ("vd", _CM_S_RANGE))
_GNSS_INTEGRITY_INTS = _quantisation("GNSS_INTEGRITY", ("raim_hfom", _FOM_RANGE), ("raim_vfom", _FOM_RANGE))
_GLOBAL_POSITION_INTS = _quantisation("GLOBAL_POSITION_INT", ("lat", _LAT_RANGE), ("lon", _LON_RANGE), ("time_boot_ms", _U32_RANGE),
                                      ("alt", _I32_RANGE), ("relative_alt", _I32_RANGE), ("vx", _CM_S_RANGE), ("vy", _CM_S_RANGE),
                                      ("vz", _CM_S_RANGE))


HIL_SENSOR_ALL_FIELDS = 0x1FFF  # fields_updated: accel, gyro, mag (3 bits each), 2 pressures, altitude, temperature
# xacc .. temperature
_HIL_SENSOR_FLOATS = tuple(f"HIL_SENSOR.{name}" for name in mavlink2.MAVLink_hil_sensor_message.ordered_fieldnames[1:14])


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the body-from-NED rotation for 3-2-1 (yaw, pitch, roll) Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)



class Encoder:
    """Packs messages for one source (system, component) plus the ground-truth component.

    ``start_unix_s`` is the UTC time of simulated t = 0: GPS times and Unix timestamps are derived
    from it, so a run's messages do not depend on the wall clock.
    """

    def __init__(self, system_id: int, component_id: int, start_unix_s: float, quality: ReceiverConfig,
                 truth_component_id: int = TRUTH_COMPONENT_ID):
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._truth = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=truth_component_id)
        self._reference = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=REFERENCE_COMPONENT_ID)
        self._truth2 = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=SECOND_TRUTH_COMPONENT_ID)
        # Each component's MAVLink object by its id (the main one last: it wins if it shares an id)
        self._sources = {truth_component_id: self._truth, REFERENCE_COMPONENT_ID: self._reference,
                         SECOND_TRUTH_COMPONENT_ID: self._truth2, component_id: self._mav}
        self.start_unix_s = start_unix_s
        self._start_us = round(start_unix_s * 1e6)
        self.quality = quality
        self.clamped: Counter[str] = Counter()

    # -- quantisation -------------------------------------------------------------------------
    def _int(self, value: float, lo: int, hi: int, field: str) -> int:
        if value >= hi + 0.5:  # before rounding: an infinite value cannot be rounded
            self.clamped[field] += 1
            return hi
        if not value > lo - 0.5:  # below the range, or nan
            self.clamped[field] += 1
            return lo
        q = round(value)
        return hi if q > hi else lo if q < lo else q

    def _ints(self, values: tuple[float, ...], quantisation: tuple[tuple[float, float, int, int, str], ...]) -> list[int]:
        """:meth:`_int` of each value with its field's (lo - 0.5, hi + 0.5, lo, hi, name), in order
        (so the clamped counts come in the same order): rounded right here where the value is inside
        the field's range, as it nearly always is (the same integer :meth:`_int` gives there: round
        of a value in (lo - 0.5, hi + 0.5) is in [lo, hi]); out of range or NaN, through :meth:`_int`.
        A fix's dozen fields in one call: the calls, not the rounding, were the cost."""
        slow = self._int
        return [round(v) if a < v < b else slow(v, lo, hi, f) for v, (a, b, lo, hi, f) in zip(values, quantisation)]

    def _f32(self, value: float, field: str) -> float:
        """A float32 field: values beyond its range are clamped and counted (struct would refuse them)."""
        if value > _F32_MAX:
            self.clamped[field] += 1
            return _F32_MAX
        if value < -_F32_MAX:
            self.clamped[field] += 1
            return -_F32_MAX
        return value

    def _lat_lon(self, fix: "Fix | BodyState", message: str) -> tuple[int, int]:
        return (self._int(fix.latitude_deg * 1e7, -900000000, 900000000, f"{message}.lat"),
                self._int(fix.longitude_deg * 1e7, -1800000000, 1800000000, f"{message}.lon"))

    def _mm(self, metres: float, field: str) -> int:
        return self._int(metres * 1e3, -(2**31), 2**31 - 1, field)

    def _cm_s(self, mps: float, field: str) -> int:
        """A velocity in an int16 cm/s field (HIL_GPS vn, GLOBAL_POSITION_INT vx, ...)."""
        return self._int(mps * 100.0, -32767, 32767, field)

    def unix_us(self, t_s: float) -> int:
        """Unix time in microseconds of simulated time t.

        Summed in whole microseconds: a double holds a Unix time in seconds only to about 0.24 us,
        which would make consecutive stamps of a 120 Hz frame 8332 to 8335 us apart."""
        return self._start_us + round(t_s * 1e6)

    def fix_time(self, fix: Fix) -> tuple[int, int, int]:
        """(Unix time us, GPS week, ms into the week) the receiver stamps on ``fix``: its epoch, with
        its time faults (:class:`jsbnav.samples.ReceiverIndicators`): the time stamp ``time_offset_s``
        off (GPS and UTC alike), the week ``week_offset`` weeks off and the UTC date the receiver
        derives from it with it, the UTC ``leap_seconds_error_s`` early (too many leap seconds taken off)."""
        ind = fix.indicators
        t_s = fix.time_s
        if not (ind.time_offset_s or ind.week_offset or ind.leap_seconds_error_s):
            week, week_ms = gps_week_and_ms(self.start_unix_s + t_s)
            return self.unix_us(t_s), week, week_ms
        t_s += ind.time_offset_s
        week, week_ms = gps_week_and_ms(self.start_unix_s + t_s)
        utc_s = t_s + ind.week_offset * SECONDS_PER_WEEK - ind.leap_seconds_error_s
        return self.unix_us(utc_s), week + ind.week_offset, week_ms

    # -- messages -----------------------------------------------------------------------------
    def heartbeat(self) -> bytes:
        """As the aircraft from component 1, as a GPS from any other; never as a flight controller
        (MAV_AUTOPILOT_INVALID, which MAVLink asks of every component that is not one): a ground
        station shows the aircraft of component 1 (QGroundControl makes a vehicle of a component 1
        that is not a GCS, onboard controller, gimbal or ADS-B receiver) without taking it for an
        autopilot to configure (MAVProxy and pymavlink's mavutil lock onto no INVALID autopilot)."""
        kind = mavlink2.MAV_TYPE_FIXED_WING if self._mav.srcComponent == mavlink2.MAV_COMP_ID_AUTOPILOT1 else mavlink2.MAV_TYPE_GPS
        # custom_mode, type, autopilot, base_mode, system_status, mavlink_version
        return _HEARTBEAT.pack(self._mav, 0, kind, mavlink2.MAV_AUTOPILOT_INVALID, 0, mavlink2.MAV_STATE_ACTIVE, 3)

    def truth_heartbeat(self, second: bool = False) -> bytes:
        return _HEARTBEAT.pack(self._truth2 if second else self._truth, 0, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                               mavlink2.MAV_AUTOPILOT_INVALID, 0, mavlink2.MAV_STATE_ACTIVE, 3)

    def system_time(self, t_s: float) -> bytes:
        boot_ms = self._int(t_s * 1e3, 0, 2**32 - 1, "SYSTEM_TIME.time_boot_ms")
        return _SYSTEM_TIME.pack(self._mav, self.unix_us(t_s), boot_ms)

    def _quality(self, fix: Fix):
        """What the receiver reports of this fix: its own quality, else the nominal one."""
        return self.quality if fix.quality is None else fix.quality

    def gps_raw_int(self, fix: Fix) -> bytes:
        t, fix_type, lat, lon, alt, eph, epv, vel, cog, sats, alt_ell, h_acc, v_acc, vel_acc, hdg_acc = self._raw_fields(fix, "GPS_RAW_INT")
        return _GPS_RAW_INT.pack(self._mav, t, lat, lon, alt, eph, epv, vel, cog, fix_type, sats, alt_ell, h_acc, v_acc, vel_acc,
                                 hdg_acc, 0)  # yaw 0: the receiver has no yaw (GPS_RAW_INT: 0 means not available)

    def gps2_raw(self, fix: Fix) -> bytes:
        """GPS2_RAW: a second receiver's fix, field for field as GPS_RAW_INT (no DGPS)."""
        t, fix_type, lat, lon, alt, eph, epv, vel, cog, sats, alt_ell, h_acc, v_acc, vel_acc, hdg_acc = self._raw_fields(fix, "GPS2_RAW")
        # ... dgps_age, ..., dgps_numch, yaw, ...: no DGPS, no yaw
        return _GPS2_RAW.pack(self._mav, t, lat, lon, alt, 0, eph, epv, vel, cog, fix_type, sats, 0, 0, alt_ell, h_acc, v_acc, vel_acc,
                              hdg_acc)

    def _raw_fields(self, fix: Fix, m: str) -> tuple:
        """The fields GPS_RAW_INT and GPS2_RAW share: (time_usec, fix_type, lat, lon, alt, eph, epv,
        vel, cog, satellites_visible, alt_ellipsoid, h_acc, v_acc, vel_acc, hdg_acc), each message
        puts them in its own wire order."""
        q = self._quality(fix)
        time_usec = self.fix_time(fix)[0]
        if fix.state == RECEIVER_NO_FIX:  # no position, velocity or DOPs: zero or UINT16_MAX ("unknown") as the fields say
            return (time_usec, q.fix_type, 0, 0, 0, _U16_UNKNOWN, _U16_UNKNOWN, _U16_UNKNOWN, _U16_UNKNOWN,
                    q.satellites, 0, 0, 0, 0, 0)
        speed = fix.ground_speed_mps
        # Track uncertainty from the speed's: atan(vel_acc / W); unknown (180 deg) at standstill.
        hdg_acc = math.degrees(math.atan2(fix.speed_accuracy_mps, speed)) * 1e5 if speed > 0 else 180e5
        lat, lon, alt, eph, epv, vel, alt_ellipsoid, h_acc, v_acc, vel_acc, hdg_acc = self._ints((
            fix.latitude_deg * 1e7, fix.longitude_deg * 1e7, fix.altitude_msl_m * 1e3, q.hdop * 100.0, q.vdop * 100.0, speed * 100.0,
            fix.altitude_m * 1e3, q.horizontal_accuracy_m * 1e3, q.vertical_accuracy_m * 1e3, fix.speed_accuracy_mps * 1e3, hdg_acc,
        ), _RAW_INTS[m])
        return (time_usec, q.fix_type, lat, lon, alt, eph, epv, vel, self._cdeg(fix.course_deg), q.satellites,
                alt_ellipsoid, h_acc, v_acc, vel_acc, hdg_acc)

    def gps_input(self, fix: Fix, gps_id: int = 0) -> bytes:
        q = self._quality(fix)
        time_usec, week, week_ms = self.fix_time(fix)
        if fix.state == RECEIVER_NO_FIX:  # every field but the fix type and the time ignored
            return _GPS_INPUT.pack(self._mav, time_usec, week_ms, 0, 0, 0.0, float(_U16_UNKNOWN), float(_U16_UNKNOWN),
                                   0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _GPS_INPUT_IGNORE_ALL, week, gps_id, q.fix_type, q.satellites, 0)
        lat, lon = self._lat_lon(fix, "GPS_INPUT")
        f32 = self._f32
        return _GPS_INPUT.pack(
            self._mav,
            time_usec,
            week_ms,  # time_week_ms
            lat,
            lon,
            f32(fix.altitude_msl_m, "GPS_INPUT.alt"),
            f32(q.hdop, "GPS_INPUT.hdop"),
            f32(q.vdop, "GPS_INPUT.vdop"),
            f32(fix.v_north_mps, "GPS_INPUT.vn"),
            f32(fix.v_east_mps, "GPS_INPUT.ve"),
            f32(fix.v_down_mps, "GPS_INPUT.vd"),
            f32(fix.speed_accuracy_mps, "GPS_INPUT.speed_accuracy"),
            f32(q.horizontal_accuracy_m, "GPS_INPUT.horiz_accuracy"),
            f32(q.vertical_accuracy_m, "GPS_INPUT.vert_accuracy"),
            _GPS_INPUT_IGNORE_2D if q.fix_type == GPS_FIX_TYPE_2D else 0,  # ignore_flags
            week,  # time_week
            gps_id,
            q.fix_type,
            q.satellites,  # satellites_visible
            0,  # yaw: not available
        )

    def hil_gps(self, fix: Fix, gps_id: int = 0) -> bytes:
        """HIL_GPS as PX4's simulator_mavlink reads it: eph/epv are accuracies in cm."""
        q = self._quality(fix)
        time_usec = self.fix_time(fix)[0]
        if fix.state == RECEIVER_NO_FIX:
            return _HIL_GPS.pack(self._mav, time_usec, 0, 0, 0, _U16_UNKNOWN, _U16_UNKNOWN, _U16_UNKNOWN, 0, 0, 0,
                                 _U16_UNKNOWN, q.fix_type, q.satellites, gps_id, 0)
        lat, lon, alt, eph, epv, vel, vn, ve, vd = self._ints((
            fix.latitude_deg * 1e7, fix.longitude_deg * 1e7, fix.altitude_msl_m * 1e3, q.horizontal_accuracy_m * 100.0,
            q.vertical_accuracy_m * 100.0, fix.ground_speed_mps * 100.0, fix.v_north_mps * 100.0, fix.v_east_mps * 100.0,
            fix.v_down_mps * 100.0), _HIL_GPS_INTS)
        # time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, satellites_visible, id, yaw (0: not available)
        return _HIL_GPS.pack(self._mav, time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, self._cdeg(fix.course_deg),
                             q.fix_type, q.satellites, gps_id, 0)

    def gnss_integrity(self, fix: Fix, receiver_id: int = 0) -> bytes:
        """GNSS_INTEGRITY (development dialect) of receiver ``receiver_id`` (GPS_RAW_INT's receiver 0,
        GPS2_RAW's 1): the jamming and spoofing states it reports (``fix.indicators``, u-blox states,
        mapped as :data:`GNSS_INTEGRITY_JAMMING` / :data:`GNSS_INTEGRITY_SPOOFING` say), and its figures
        of merit: ``raim_hfom`` / ``raim_vfom`` the horizontal / vertical accuracy it reports with the
        fix (GPS_RAW_INT's h_acc / v_acc, in cm; UINT16_MAX, unknown, without a fix). jsbnav models no
        satellites, hence no RAIM to pass or fail (``raim_state`` UNKNOWN), no signal authentication
        (``authentication_state`` UNKNOWN) and no receiver faults (``system_errors`` 0); the abstract
        quality values are 255, not available, as PX4 sends them without a receiver's own figures."""
        q = self._quality(fix)
        indicators = fix.indicators
        if fix.state == RECEIVER_NO_FIX:
            hfom = vfom = _U16_UNKNOWN
        else:
            hfom, vfom = self._ints((q.horizontal_accuracy_m * 100.0, q.vertical_accuracy_m * 100.0), _GNSS_INTEGRITY_INTS)
        # system_errors, raim_hfom, raim_vfom, id, authentication_state, jamming_state, spoofing_state, raim_state,
        # corrections_quality, system_status_summary, gnss_signal_quality, post_processing_quality
        return _GNSS_INTEGRITY.pack(self._mav, 0, hfom, vfom, receiver_id, mavlink2.GPS_AUTHENTICATION_STATE_UNKNOWN,
                                    GNSS_INTEGRITY_JAMMING[indicators.jamming_state], GNSS_INTEGRITY_SPOOFING[indicators.spoofing_state],
                                    mavlink2.GPS_RAIM_STATE_UNKNOWN, _NOT_AVAILABLE_U8, _NOT_AVAILABLE_U8, _NOT_AVAILABLE_U8,
                                    _NOT_AVAILABLE_U8)

    def global_position_int(self, fix: Fix, home_altitude_msl_m: float) -> bytes:
        lat, lon, time_boot_ms, alt, relative_alt, vx, vy, vz = self._ints((
            fix.latitude_deg * 1e7, fix.longitude_deg * 1e7, fix.time_s * 1e3, fix.altitude_msl_m * 1e3,
            (fix.altitude_msl_m - home_altitude_msl_m) * 1e3, fix.v_north_mps * 100.0, fix.v_east_mps * 100.0, fix.v_down_mps * 100.0,
        ), _GLOBAL_POSITION_INTS)
        # hdg unknown: the receiver has no heading
        return _GLOBAL_POSITION_INT.pack(self._mav, time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, _U16_UNKNOWN)

    def ground_truth(self, t_s: float, errors: Mapping[str, ErrorSample], second: bool = False) -> list[bytes]:
        """Four NAMED_VALUE_FLOAT per channel, named PREFIX_lambda, _mean, _vstate, _error; from
        component 27 instead of 25 for the second receiver."""
        source = self._truth2 if second else self._truth
        boot_ms = self._int(t_s * 1e3, 0, 2**32 - 1, "NAMED_VALUE_FLOAT.time_boot_ms")
        values, names = [], []
        for channel, error in errors.items():
            channel_names, fields = _TRUTH_NAMES_BYTES[channel]
            mean, eps = error.mean_jump, error.error  # lambda and the state index: small integers, always float32
            if not -_F32_MAX <= mean <= _F32_MAX:  # out of float32's range, or NaN (which _f32 passes on)
                mean = self._f32(mean, fields[1])
            if not -_F32_MAX <= eps <= _F32_MAX:
                eps = self._f32(eps, fields[3])
            values += (float(error.failure_indicator), mean, float(error.variance_state), eps)
            names += channel_names
        return _NAMED_VALUE_FLOATS.pack_many(source, boot_ms, values, names)

    def receiver_truth(self, t_s: float, state: int, second: bool = False) -> bytes:
        """NAMED_VALUE_FLOAT rx_state: the receiver's state (0 nominal, 1 degraded, 2 no fix)."""
        boot_ms = self._int(t_s * 1e3, 0, 2**32 - 1, "NAMED_VALUE_FLOAT.time_boot_ms")
        return _NAMED_VALUE_FLOAT.pack(self._truth2 if second else self._truth, boot_ms, float(state), _RECEIVER_TRUTH_NAME_BYTES)

    def spoofing_truth(self, t_s: float, fix: Fix, second: bool = False) -> list[bytes]:
        """A spoofed receiver's ground truth of ``fix``: NAMED_VALUE_FLOAT :data:`SPOOFING_TRUTH_NAMES`, in order."""
        truth = fix.fault_truth
        return self._truth_values(t_s, (float(truth.spoofing_phase), truth.spoof_offset_north_m, truth.spoof_offset_east_m,
                                        truth.spoof_offset_down_m), _SPOOFING_TRUTH_NAMES_BYTES, second)

    def time_fault_truth(self, t_s: float, fix: Fix, second: bool = False) -> list[bytes]:
        """The time and output faults' ground truth of ``fix``: NAMED_VALUE_FLOAT :data:`TIME_FAULT_TRUTH_NAMES`, in order."""
        truth = fix.fault_truth
        return self._truth_values(t_s, (float(truth.time_fault), truth.time_fault_offset_s), _TIME_FAULT_TRUTH_NAMES_BYTES, second)

    def jamming_truth(self, t_s: float, fix: Fix, second: bool = False) -> list[bytes]:
        """The jamming's ground truth of a jammed receiver's fix: NAMED_VALUE_FLOAT :data:`JAMMING_TRUTH_NAMES`,
        in order (J/S -inf, float32's own infinity, where no jammer is on)."""
        j = fix.jamming
        return self._truth_values(t_s, (j.js_db, j.cn0_dbhz, float(fix.indicators.jamming_state), *j[2:]),
                                  _JAMMING_TRUTH_NAMES_BYTES, second)

    def _truth_values(self, t_s: float, values: tuple[float, ...], names: tuple[bytes, ...], second: bool) -> list[bytes]:
        """NAMED_VALUE_FLOAT ``names`` with ``values`` from the truth component (the second receiver's:
        ``second``); an infinity goes as float32's own."""
        source = self._truth2 if second else self._truth
        boot_ms = self._int(t_s * 1e3, 0, 2**32 - 1, "NAMED_VALUE_FLOAT.time_boot_ms")
        if not all(-_F32_MAX <= v <= _F32_MAX for v in values):  # the rare value beyond float32's finite range, or NaN
            values = [v if math.isinf(v) else self._f32(v, f"NAMED_VALUE_FLOAT.{name.decode()}") for v, name in zip(values, names)]
        return _NAMED_VALUE_FLOATS.pack_many(source, boot_ms, values, names)

    # -- answers to a ground station (jsbnav.mavlink.stream decides which requests are jsbnav's) --------------------
    def answer(self, component_id: int, request) -> bytes | None:
        """What ``component_id`` (one of jsbnav's) answers to ``request`` (a decoded pymavlink message
        of :data:`ANSWERED`), as a sensor with no parameters, no mission, no files and no commands
        would; None for what needs no answer (an FTP reply). The answer is addressed to the request's
        sender and goes out with the component's own sequence number."""
        mav = self._sources[component_id]
        to_system, to_component = request.get_srcSystem(), request.get_srcComponent()
        kind = request.get_type()
        if kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ"):
            # param_value, param_count 0, param_index 65535 (-1: no index), param_id "", param_type
            return _PARAM_VALUE.pack(mav, 0.0, 0, _NO_PARAM_INDEX, b"", mavlink2.MAV_PARAM_TYPE_REAL32)
        if kind == "MISSION_REQUEST_LIST":  # count 0 of the mission type asked for (mission, fence or rally points)
            return _MISSION_COUNT.pack(mav, 0, to_system, to_component, request.mission_type)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            # command, result, progress, result_param2, target_system, target_component
            return _COMMAND_ACK.pack(mav, request.command, mavlink2.MAV_RESULT_UNSUPPORTED, 0, 0, to_system, to_component)
        payload = bytes(request.payload)
        if len(payload) < _FTP_HEADER_BYTES or payload[3] in (_FTP_ACK, _FTP_NAK):  # not a request: no answer (no ping-pong)
            return None
        # MAVLink FTP: seq + 1, the session, NAK, size 1, the request's opcode, burst_complete 0, padding, offset 0,
        # then the error: no FTP server here, every opcode is unknown
        nak = ((int.from_bytes(payload[0:2], "little") + 1) & 0xFFFF).to_bytes(2, "little") + bytes(
            (payload[2], _FTP_NAK, 1, payload[3], 0, 0, 0, 0, 0, 0, _FTP_ERR_UNKNOWN_COMMAND))
        return _FILE_TRANSFER_PROTOCOL.pack(mav, 0, to_system, to_component, *nak.ljust(_FTP_PAYLOAD_BYTES, b"\x00"))

    # -- the simulator side of PX4's HIL (jsbnav.autopilots.px4_hil) ------------------------------------------------
    def hil_sensor(self, time_usec: int, r: "SensorReading", sensor_id: int = 0) -> bytes:
        """HIL_SENSOR: accelerations m/s^2, rates rad/s, field gauss, pressures hPa, temperature degC.
        ``time_usec`` is the simulator's clock, which PX4 takes as its own (:mod:`jsbnav.autopilots.px4_hil`).
        Sent every lockstep frame, so packed directly (:class:`DirectPacker`: pymavlink's bytes, in a third of its time)."""
        values = (*r.accel_mps2, *r.gyro_rad_s, *r.mag_gauss, r.abs_pressure_hpa, r.diff_pressure_hpa, r.pressure_alt_m, r.temperature_c)
        if not (-_F32_MAX <= min(values) and max(values) <= _F32_MAX):  # a NaN first also lands here; _f32 keeps it
            values = tuple(self._f32(v, name) for v, name in zip(values, _HIL_SENSOR_FLOATS))
        return _HIL_SENSOR.pack(self._mav, time_usec, *values, HIL_SENSOR_ALL_FIELDS, sensor_id)

    def hil_state_quaternion(self, time_usec: int, s: "BodyState") -> bytes:
        """HIL_STATE_QUATERNION: the true state (attitude quaternion w, x, y, z; NED cm/s; mG)."""
        m = "HIL_STATE_QUATERNION"
        g = 1000.0 / STANDARD_GRAVITY_MPS2  # m/s^2 -> milli-g
        lat, lon = self._lat_lon(s, m)
        to_int, cm_s = self._int, self._cm_s
        return _HIL_STATE_QUATERNION.pack(
            self._mav,
            time_usec,
            *quaternion_from_euler(s.roll_rad, s.pitch_rad, s.yaw_rad),  # attitude_quaternion, element by element
            s.p_rad_s, s.q_rad_s, s.r_rad_s,  # rollspeed, pitchspeed, yawspeed
            lat, lon,
            self._mm(s.altitude_msl_m, f"{m}.alt"),
            cm_s(s.v_north_mps, f"{m}.vx"),
            cm_s(s.v_east_mps, f"{m}.vy"),
            cm_s(s.v_down_mps, f"{m}.vz"),
            to_int(s.calibrated_airspeed_mps * 100.0, 0, _U16_UNKNOWN - 1, f"{m}.ind_airspeed"),
            to_int(s.true_airspeed_mps * 100.0, 0, _U16_UNKNOWN - 1, f"{m}.true_airspeed"),
            to_int(s.accel_x_mps2 * g, -32767, 32767, f"{m}.xacc"),
            to_int(s.accel_y_mps2 * g, -32767, 32767, f"{m}.yacc"),
            to_int(s.accel_z_mps2 * g, -32767, 32767, f"{m}.zacc"),
        )

    def reference_speed(self, t_s: float, speed_mps: float) -> bytes:
        """The reference meter's measured ground speed: NAMED_VALUE_FLOAT ref_speed (m/s), from component 26."""
        boot_ms = self._int(t_s * 1e3, 0, 2**32 - 1, "NAMED_VALUE_FLOAT.time_boot_ms")
        value = self._f32(speed_mps, f"NAMED_VALUE_FLOAT.{REFERENCE_NAME}")
        return _NAMED_VALUE_FLOAT.pack(self._reference, boot_ms, value, _REFERENCE_NAME_BYTES)

    def _cdeg(self, course_deg: float) -> int:
        q = round(course_deg * 100.0) % 36000  # 359.996 deg rounds to 36000, which is 0
        return int(q)
