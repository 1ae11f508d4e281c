"""A ground station in its own process that asks jsbnav what ground stations ask a vehicle.

    python -m tests.peers.gcs_peer PORT OUT.json

Listens on udpin:127.0.0.1:PORT with pymavlink's mavutil (system 255, component 190, as MAVProxy
and QGroundControl are), prints "ready", waits for a HEARTBEAT of system 1, then sends, once each:
a COMMAND_LONG to every target of TARGETS (its command id says which target it was sent to); to
system 1's components 1, 220 and 25 a PARAM_REQUEST_LIST, a MISSION_REQUEST_LIST (mission type 1,
the geofence), a PARAM_REQUEST_READ and a COMMAND_INT, and an FTP OpenFileRO (its seq says which
target); to system 2 the same (none of jsbnav's); and to system 1 component 1 an FTP NAK (a reply,
which asks nothing). It listens 3 s more and writes the heartbeats it saw (type and autopilot per
source), whether mavutil locked onto a vehicle (its target_system), and every PARAM_VALUE,
MISSION_COUNT, COMMAND_ACK and FILE_TRANSFER_PROTOCOL it got, with their fields.
"""

import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # as pymavlink users do: choose MAVLink 2 before importing mavutil
from pymavlink import mavutil  # noqa: E402

# (system, component) -> the COMMAND_LONG's command id sent there
TARGETS = {(1, 1): 512, (1, 220): 511, (1, 25): 520, (1, 0): 410, (0, 0): 519, (2, 1): 400, (1, 99): 401}
# (system, component) -> the FTP request's seq and the COMMAND_INT's command id sent there
ASKED = {(1, 1): (10, 176), (1, 220): (20, 177), (1, 25): (30, 178), (2, 1): (40, 179)}
ANSWERS = ("PARAM_VALUE", "MISSION_COUNT", "COMMAND_ACK", "FILE_TRANSFER_PROTOCOL")


def ftp(seq: int, opcode: int, data: bytes = b"") -> list[int]:
    """A MAVLink FTP payload: seq, session 3, opcode, size, req_opcode 0, burst_complete 0, padding, offset 0, data."""
    header = seq.to_bytes(2, "little") + bytes((3, opcode, len(data), 0, 0, 0)) + bytes(4)
    return list((header + data).ljust(251, b"\x00"))


def main() -> int:
    port, out = int(sys.argv[1]), sys.argv[2]
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common")
    print("ready", flush=True)
    heartbeats, answers = {}, []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcSystem() == 1:
            break
    else:
        print("no HEARTBEAT of system 1", file=sys.stderr)
        return 1
    time.sleep(1.5)  # the truth component's heartbeats too
    mav = conn.mav
    for (system, component), command in TARGETS.items():
        mav.command_long_send(system, component, command, 0, 0, 0, 0, 0, 0, 0, 0)
    for (system, component), (seq, command) in ASKED.items():
        mav.param_request_list_send(system, component)
        mav.param_request_read_send(system, component, b"", 0)
        mav.mission_request_list_send(system, component, 1)
        mav.command_int_send(system, component, 0, command, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        mav.file_transfer_protocol_send(0, system, component, ftp(seq, 4, b"@PARAM/param.pck"))  # OpenFileRO
    mav.file_transfer_protocol_send(0, 1, 1, ftp(90, 129, b"\x07"))  # a NAK: a reply, not a request
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        source = f"{msg.get_srcSystem()}:{msg.get_srcComponent()}"
        if msg.get_type() == "HEARTBEAT":
            heartbeats[source] = [msg.type, msg.autopilot]
        elif msg.get_type() in ANSWERS:
            fields = msg.to_dict()
            fields.pop("mavpackettype", None)
            fields = {k: v.decode() if isinstance(v, bytes) else list(v) if isinstance(v, (list, bytearray)) else v for k, v in fields.items()}
            answers.append({"msg": msg.get_type(), "source": source, **fields})
    with open(out, "w") as fh:
        json.dump({"heartbeats": heartbeats, "target_system": conn.target_system, "answers": answers}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
