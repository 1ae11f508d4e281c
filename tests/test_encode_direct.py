"""The direct packers (jsbnav.mavlink.encode.DirectPacker): every message a run sends per sample,
byte for byte what pymavlink's own pack gives for the same message object, on any values."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20 import development  # GNSS_INTEGRITY's dialect, a superset of common

from jsbnav.mavlink.encode import DirectPacker, Encoder, NamedFloatPacker, named_float_names, pack_message
from jsbnav.samples import RECEIVER_DEGRADED, RECEIVER_NO_FIX, BodyState, ErrorSample, Fix, ReceiverQuality
from jsbnav.sns.channels import CHANNELS
from jsbnav.sns.receiver import ReceiverConfig

from .helpers import MINIMAL, REPO, SECOND_RECEIVER

START = 1767225600.0  # 2026-01-01T00:00:00Z
MESSAGES = (mavlink2.MAVLink_heartbeat_message, mavlink2.MAVLink_system_time_message, mavlink2.MAVLink_gps_raw_int_message,
            mavlink2.MAVLink_gps2_raw_message, mavlink2.MAVLink_gps_input_message, mavlink2.MAVLink_hil_gps_message,
            mavlink2.MAVLink_global_position_int_message, mavlink2.MAVLink_named_value_float_message,
            mavlink2.MAVLink_hil_sensor_message, mavlink2.MAVLink_param_value_message, mavlink2.MAVLink_mission_count_message,
            mavlink2.MAVLink_command_ack_message,  # the answers to a ground station's requests (Encoder.answer)
            mavlink2.MAVLink_file_transfer_protocol_message,  # and those with an array field, given element by element:
            mavlink2.MAVLink_hil_state_quaternion_message, development.MAVLink_gnss_integrity_message)
_INT_RANGES = {"int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1), "uint16_t": (0, 2**16 - 1),
               "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
_F32_MAX = 3.4028234663852886e38


def edge_value(rng: random.Random, field_type: str, length: int):
    """A value of a MAVLink field type, often at an edge: its limits, zero (the payload's zero tail), NaN."""
    if field_type == "char":
        return rng.choice([b"", b"x", b"gt_lambda", b"0123456789", bytes([0, 65])])[:length]
    if field_type in ("float", "double"):
        return rng.choice([0.0, -0.0, math.nan, math.inf, -math.inf, _F32_MAX, -_F32_MAX, 1e-45, rng.gauss(0.0, 1e3)])
    lo, hi = _INT_RANGES[field_type]
    return rng.choice([0, 0, lo, hi, -1 if lo < 0 else 1, rng.randint(lo, hi)])


def pymavlink_pack(message_class, mav, values: tuple) -> bytes:
    """pymavlink's own packet of the message whose fields, in wire order, are ``values`` (an array's
    elements one by one)."""
    types = dict(zip(message_class.fieldnames, message_class.fieldtypes))
    fields, at = {}, 0
    for name, length in zip(message_class.ordered_fieldnames, message_class.array_lengths):
        if length and types[name] != "char":
            fields[name], at = list(values[at:at + length]), at + length
        else:
            fields[name], at = values[at], at + 1
    assert at == len(values)
    return pack_message(message_class(**fields), mav)


@pytest.mark.parametrize("message_class", MESSAGES, ids=lambda c: c.msgname)
def test_a_direct_packer_gives_pymavlinks_bytes_for_any_values(message_class):
    """Limits, negative values, NaN and infinities in float fields, zero tails (MAVLink 2 cuts the
    payload's trailing zero bytes, one kept), zero and non-zero extension fields, and the 8-bit
    sequence number's wrap at 255: the same bytes, the same sequence number after."""
    packer = DirectPacker(message_class)
    assert [name.split("[")[0] for name in dict.fromkeys(packer.fields)] == [name.split("[")[0] for name in packer.fields]
    assert list(dict.fromkeys(name.split("[")[0] for name in packer.fields)) == message_class.ordered_fieldnames
    types = {name: t for name, t in zip(message_class.fieldnames, message_class.fieldtypes)}
    types.update({name: types[name.split("[")[0]] for name in packer.fields})
    lengths = dict(zip(message_class.ordered_fieldnames, message_class.array_lengths))
    lengths.update({name: 0 for name in packer.fields if "[" in name})
    rng = random.Random(message_class.id)
    ours, theirs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=220), mavlink2.MAVLink(None, srcSystem=255, srcComponent=220)
    ours.seq = theirs.seq = 200
    zero_tails = 0
    for k in range(700):  # over two wraps of the sequence number
        if k % 5 == 0:  # all zero: the payload cut to one byte
            values = tuple(b"" if types[n] == "char" else 0.0 if types[n] in ("float", "double") else 0 for n in packer.fields)
        else:
            values = tuple(edge_value(rng, types[name], lengths[name]) for name in packer.fields)
        got = packer.pack(ours, *values)
        assert got == pymavlink_pack(message_class, theirs, values), (k, values)
        assert ours.seq == theirs.seq
        zero_tails += got[1] < message_class.unpacker.size
    assert zero_tails > 100 and ours.seq == (200 + 700) % 256


def test_a_signing_link_falls_back_to_pymavlinks_packing_and_is_signed():
    """DirectPacker does not sign: a MAVLink object that signs gets pymavlink's signed packet instead, the
    same bytes (signature and its timestamp included) as pymavlink's own pack on a twin link."""
    key = bytes(range(32))
    ours, theirs = (mavlink2.MAVLink(None, srcSystem=1, srcComponent=220) for _ in range(2))
    for mav in (ours, theirs):
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp, mav.signing.link_id = key, True, 123456, 3
    packer = DirectPacker(mavlink2.MAVLink_gps_raw_int_message)
    values = (1767225612300000, 291234568, -959876543, 1219205, 80, 120, 5555, 20000, 3, 12, 1219200, 1500, 2500, 100, 10311, 0)
    for _ in range(3):
        got = packer.pack(ours, *values)
        assert got == pymavlink_pack(mavlink2.MAVLink_gps_raw_int_message, theirs, values)
        assert got[2] & mavlink2.MAVLINK_IFLAG_SIGNED and len(got) == 12 + got[1] + 13
    assert ours.signing.timestamp == theirs.signing.timestamp == 123459
    parser = mavlink2.MAVLink(None)
    parser.signing.secret_key = key
    assert parser.parse_char(got).lat == 291234568  # a valid signature


def test_the_ground_truth_of_a_signing_link_is_pymavlinks_signed_packets():
    """The ground truth's frames (DirectPacker's, as every message's) give way to pymavlink's packing, which
    signs, when its component's MAVLink object signs; the values clamped and counted the same."""
    key = bytes(range(32))
    enc = Encoder(1, 220, START, ReceiverConfig())
    twin = mavlink2.MAVLink(None, srcSystem=1, srcComponent=25)
    for mav in (enc._truth, twin):
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 99
    error = ErrorSample(1, 1e39, 2, 0.09, 0.0, math.nan, True, False)
    got = enc.ground_truth(4.2, {"ground_speed": error})
    names = (b"gt_lambda", b"gt_mean", b"gt_vstate", b"gt_error")
    expected = [pack_message(mavlink2.MAVLink_named_value_float_message(4200, name, value), twin)
                for name, value in zip(names, (1.0, _F32_MAX, 2.0, math.nan))]
    assert got == expected and all(p[2] & mavlink2.MAVLINK_IFLAG_SIGNED for p in got)
    assert enc.clamped == {"NAMED_VALUE_FLOAT.gt_mean": 1}


def test_an_array_field_is_given_element_by_element_and_regrouped_for_a_signing_link():
    packer = DirectPacker(mavlink2.MAVLink_hil_state_quaternion_message)
    assert packer.fields[:6] == ("time_usec", "attitude_quaternion[0]", "attitude_quaternion[1]", "attitude_quaternion[2]",
                                 "attitude_quaternion[3]", "rollspeed")
    values = (7, 1.0, -0.5, 0.25, 0.0, 0.1, 0.2, 0.3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
    signed, twin = (mavlink2.MAVLink(None, srcSystem=1, srcComponent=1) for _ in range(2))
    for mav in (signed, twin):
        mav.signing.secret_key, mav.signing.sign_outgoing = bytes(32), True
    got = packer.pack(signed, *values)
    assert got == pymavlink_pack(mavlink2.MAVLink_hil_state_quaternion_message, twin, values)
    parser = mavlink2.MAVLink(None)
    parser.signing.secret_key = bytes(32)
    assert list(parser.parse_char(got).attitude_quaternion) == [1.0, -0.5, 0.25, 0.0]


FIX = Fix(time_s=12.3, latitude_deg=29.123456789, longitude_deg=-95.987654321, altitude_msl_m=1219.2047, altitude_m=1219.1999,
          ground_speed_mps=55.554, course_deg=200.004, v_north_mps=-52.2, v_east_mps=-19.0, v_down_mps=0.5551,
          speed_accuracy_mps=0.1, speed_clamped=False)
EDGE_FIXES = (
    FIX,
    FIX._replace(state=RECEIVER_NO_FIX, quality=ReceiverQuality(1, 0, 99.0, 99.0, 999.0, 999.0)),  # no fix: zeros and "unknown"
    FIX._replace(state=RECEIVER_DEGRADED, quality=ReceiverQuality(2, 5, 4.5, 6.0, 12.0, 30.0)),  # 2D: GPS_INPUT ignores vertical
    FIX._replace(ground_speed_mps=0.0, v_north_mps=-0.0, v_east_mps=0.0, course_deg=0.0, altitude_msl_m=0.0, altitude_m=0.0,
                 time_s=0.0, latitude_deg=0.0, longitude_deg=0.0, speed_accuracy_mps=0.0),  # zeros everywhere: zero tails
    FIX._replace(latitude_deg=-91.0, longitude_deg=math.nan, altitude_msl_m=-1e12, v_north_mps=-1e3, v_down_mps=math.nan,
                 ground_speed_mps=1e9, course_deg=359.996, speed_accuracy_mps=math.inf, altitude_m=math.inf),  # clamped
    FIX._replace(v_north_mps=1e39, v_east_mps=-math.inf, v_down_mps=math.nan),  # float32 fields: clamped, NaN passed on
)


def body_state(fix: Fix) -> BodyState:
    """A body state for HIL_STATE_QUATERNION at a fix's edges: the integer fields take the fix's
    values (clamped where out of range, NaN included); the float fields finite, as struct needs."""
    return BodyState(time_s=fix.time_s, roll_rad=0.1, pitch_rad=-0.2, yaw_rad=math.radians(fix.course_deg), p_rad_s=-0.0,
                     q_rad_s=0.02, r_rad_s=-3.0, accel_x_mps2=fix.v_north_mps, accel_y_mps2=fix.v_east_mps, accel_z_mps2=fix.v_down_mps,
                     latitude_deg=fix.latitude_deg, longitude_deg=fix.longitude_deg, altitude_m=fix.altitude_m,
                     altitude_msl_m=fix.altitude_msl_m, v_north_mps=fix.v_north_mps, v_east_mps=fix.v_east_mps,
                     v_down_mps=fix.v_down_mps, true_airspeed_mps=fix.ground_speed_mps, calibrated_airspeed_mps=-fix.ground_speed_mps,
                     static_pressure_pa=101325.0, dynamic_pressure_pa=0.0, temperature_k=288.15, pressure_altitude_m=0.0)


def test_every_message_an_encoder_sends_per_sample_is_what_pymavlink_packs():
    """Each Encoder method's packet, for fixes at the edges (no fix, 2D, zeros, out of range, NaN),
    re-packed by pymavlink from the fields it decodes to, on a twin link at the same sequence
    number (which wraps): the same bytes. The fields' values are tests/test_mavlink.py's."""
    enc = Encoder(1, 220, START, ReceiverConfig())
    links = {}
    odd = [0.0, -0.0, 1e39, -math.inf, math.nan, -3.5, 1e-40]
    errors = {name: ErrorSample(i % 2, odd[i % 7], i % 3, 0.09, 0.0, odd[(i + 3) % 7], True, False) for i, name in enumerate(CHANNELS)}

    def check(packet: bytes, mav_of_component) -> None:
        msg = development.MAVLink(None).parse_char(packet)
        assert msg is not None and msg.get_type() != "BAD_DATA", packet
        component = msg.get_srcComponent()
        twin = links.setdefault(component, mavlink2.MAVLink(None, srcSystem=1, srcComponent=component))
        assert msg.get_seq() == twin.seq
        fields = {name: getattr(msg, f"_{name}_raw", getattr(msg, name)) for name in msg.fieldnames}  # char[]: the bytes
        assert packet == pack_message(type(msg)(**fields), twin), msg.get_type()

    for _ in range(60):  # past the wrap of every component's sequence number
        for fix in EDGE_FIXES:
            for packet in (enc.heartbeat(), enc.truth_heartbeat(), enc.truth_heartbeat(second=True), enc.system_time(fix.time_s),
                           enc.gps_raw_int(fix), enc.gps2_raw(fix), enc.gnss_integrity(fix), enc.gnss_integrity(fix, receiver_id=1),
                           enc.gps_input(fix), enc.gps_input(fix, gps_id=1),
                           enc.hil_gps(fix), enc.hil_gps(fix, gps_id=1), enc.global_position_int(fix, 19.2),
                           enc.reference_speed(fix.time_s, -0.0), enc.receiver_truth(fix.time_s, fix.state),
                           *enc.ground_truth(fix.time_s, errors), *enc.ground_truth(fix.time_s, errors, second=True),
                           enc.hil_state_quaternion(round(fix.time_s * 1e6), body_state(fix))):
                check(packet, links)
    assert all(mav.seq != 0 for mav in links.values()) and len(links) == 4  # GPS, truth, reference, second truth


def test_a_degraded_or_lost_fix_says_so_in_every_field_as_documented():
    """The field order of each direct call, read back by name: a lost fix and a 2D fix."""
    enc = Encoder(1, 220, START, ReceiverConfig())
    lost, degraded = EDGE_FIXES[1], EDGE_FIXES[2]
    parse = mavlink2.MAVLink(None).parse_char
    raw = parse(enc.gps_raw_int(lost))
    assert (raw.fix_type, raw.lat, raw.lon, raw.alt, raw.eph, raw.epv, raw.vel, raw.cog, raw.satellites_visible) == (
        1, 0, 0, 0, 65535, 65535, 65535, 65535, 0)
    raw2 = parse(enc.gps2_raw(degraded))
    assert (raw2.fix_type, raw2.satellites_visible, raw2.eph, raw2.epv, raw2.h_acc, raw2.v_acc, raw2.dgps_numch, raw2.dgps_age,
            raw2.yaw, raw2.vel, raw2.cog) == (2, 5, 450, 600, 12000, 30000, 0, 0, 0, 5555, 20000)
    gi = parse(enc.gps_input(degraded, gps_id=1))
    assert (gi.gps_id, gi.fix_type, gi.satellites_visible, gi.ignore_flags, gi.hdop, gi.vdop, gi.horiz_accuracy, gi.vert_accuracy) == (
        1, 2, 5, mavlink2.GPS_INPUT_IGNORE_FLAG_ALT | mavlink2.GPS_INPUT_IGNORE_FLAG_VDOP | mavlink2.GPS_INPUT_IGNORE_FLAG_VEL_VERT
        | mavlink2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY, 4.5, 6.0, 12.0, 30.0)
    gi = parse(enc.gps_input(lost))
    assert (gi.fix_type, gi.lat, gi.hdop, gi.ignore_flags) == (1, 0, 65535.0, 0xFF)  # all 8 flags: only the time and fix type count
    hil = parse(enc.hil_gps(degraded, gps_id=1))
    assert (hil.id, hil.fix_type, hil.satellites_visible, hil.eph, hil.epv, hil.vn, hil.ve, hil.vd) == (1, 2, 5, 1200, 3000, -5220, -1900, 56)
    gp = parse(enc.global_position_int(FIX, 19.2047))
    assert (gp.time_boot_ms, gp.lat, gp.lon, gp.alt, gp.relative_alt, gp.vx, gp.vy, gp.vz, gp.hdg) == (
        12300, 291234568, -959876543, 1219205, 1200000, -5220, -1900, 56, 65535)
    hb = parse(enc.heartbeat())
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status, hb.mavlink_version) == (
        mavlink2.MAV_TYPE_GPS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3)
    st = parse(enc.system_time(12.3))
    assert (st.time_unix_usec, st.time_boot_ms) == (1767225612300000, 12300)


def _tlog_packets(path) -> list[bytes]:
    """The packets of a telemetry log of unsigned MAVLink 2 (an 8-byte stamp, then each packet)."""
    data, packets, at = path.read_bytes(), [], 0
    while at < len(data):
        assert data[at + 8] == 0xFD and data[at + 10] == 0  # MAVLink 2, unsigned
        end = at + 8 + 12 + data[at + 9]
        packets.append(data[at + 8:end])
        at = end
    return packets


def test_a_live_udp_stream_sends_pymavlinks_bytes(tmp_path, write_scenario):
    """A real run in its own process streams to a UDP socket here: two receivers, an outage, a
    reference speed, the ground truth. Every datagram is one packet, byte for byte what pymavlink
    packs from the fields it decodes to at that source's sequence number, and the datagrams are the
    telemetry log's packets in order (UDP may drop some: the log is what was sent)."""
    import os
    import socket
    import subprocess
    import sys

    reference = "\n[sns.reference_speed]\ntau_s = 50.0\n[sns.reference_speed.variance]\nstd_mps = [0.05]\n"
    path = write_scenario(MINIMAL + reference + SECOND_RECEIVER)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(0.5)
        proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "run", str(path), "--out", str(tmp_path / "run"), "--quiet", "--no-plot",
                                 "--mavlink", f"udpout:127.0.0.1:{listener.getsockname()[1]}", "--realtime", "10"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(REPO)))
        datagrams = []
        while True:
            try:
                datagrams.append(listener.recv(65536))
            except TimeoutError:  # quiet for half a second: done once the run has ended (its datagrams are all here by then)
                if proc.poll() is not None:
                    break
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err.decode()
    sent = _tlog_packets(tmp_path / "run" / "telemetry.tlog")
    at = 0
    for datagram in datagrams:  # in the log's order, none made up
        at = sent.index(datagram, at) + 1
    twins, kinds = {}, set()
    for packet in sent:
        msg = development.MAVLink(None).parse_char(packet)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        twin = twins.setdefault(source, mavlink2.MAVLink(None, srcSystem=source[0], srcComponent=source[1]))
        assert msg.get_seq() == twin.seq  # each source counts its own, wrapping at 255
        fields = {name: getattr(msg, f"_{name}_raw", getattr(msg, name)) for name in msg.fieldnames}
        assert packet == pack_message(type(msg)(**fields), twin), msg.get_type()
        kinds.add(msg.get_type())
    assert kinds == {"HEARTBEAT", "SYSTEM_TIME", "GPS_RAW_INT", "GPS2_RAW", "GNSS_INTEGRITY", "GLOBAL_POSITION_INT", "NAMED_VALUE_FLOAT"}
    assert len(datagrams) > len(sent) // 2 and {(1, 1), (1, 25), (1, 26), (1, 27)} == set(twins)


def test_the_named_float_packer_gives_pymavlinks_bytes_for_any_values_and_names():
    """NamedFloatPacker (the ground truth, several packets a call): pymavlink's packets of the same
    values, names of 1 to 10 characters (the shortest and a full char[10], whose payload has no zero
    tail), float32's limits, NaN, infinities, zeros (whose bytes pymavlink would cut were no name
    after them), the sequence running on across calls and wrapping at 255; names that cannot be
    one refused."""
    rng = random.Random(441)
    packer, mav, twin = NamedFloatPacker(), mavlink2.MAVLink(None, srcSystem=7, srcComponent=25), mavlink2.MAVLink(None, srcSystem=7, srcComponent=25)
    pool = ["x", "gt_lambda", "jam_js", "rx_spoof_n", "0123456789", "gs2_vstate"]
    for _ in range(400):
        n = rng.randint(0, 12)
        names = named_float_names(rng.choice(pool) for _ in range(n))
        values = [rng.choice([0.0, -0.0, math.nan, math.inf, -math.inf, _F32_MAX, -_F32_MAX, 1e-45, 1.0, rng.gauss(0.0, 1e3)])
                  for _ in range(n)]
        boot_ms = rng.choice([0, 1, 2**32 - 1, rng.randint(0, 2**32 - 1)])
        got = packer.pack_many(mav, boot_ms, values, names)
        expected = [pack_message(mavlink2.MAVLink_named_value_float_message(boot_ms, name, value), twin)
                    for name, value in zip(names, values)]
        assert got == expected
    assert mav.seq == twin.seq
    for bad in ("", "01234567890", "a\x00"):
        with pytest.raises(ValueError):
            named_float_names([bad])
