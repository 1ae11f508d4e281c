"""A ground station in its own process, as QGroundControl or MAVProxy is one: pymavlink's mavutil.

    python -m tests.peers.gcs OUT.json PARAM [--data-streams]

Listens on a free UDP port of 127.0.0.1 (as QGroundControl listens on 14550), prints the port, and
answers whoever sends to it: a HEARTBEAT of its own (system 255, component 190) each second; once
it has heard a vehicle's autopilot (component 1, not system TRUTH) it asks it for the parameter
PARAM (PARAM_REQUEST_READ by name, again each second until a PARAM_VALUE of it comes back) and,
with --data-streams, for its telemetry at 4 Hz (REQUEST_DATA_STREAM, as MAVProxy asks ArduPilot).
It asks the true aircraft (system TRUTH) once for AUTOPILOT_VERSION, its mission list and its
parameters. On SIGTERM it writes OUT.json: the messages counted by "system:component:TYPE", the PARAM_VALUEs received, the STATUSTEXTs, the
true aircraft's GLOBAL_POSITION_INTs and what it answered.
"""

import argparse
import json
import os
import signal
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

TRUTH = 251


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("param")
    ap.add_argument("--data-streams", action="store_true")
    a = ap.parse_args()
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="ardupilotmega")
    print(conn.port.getsockname()[1], flush=True)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    counts: dict[str, int] = {}
    params, texts, truth_positions, truth_answers = [], [], [], []
    autopilot = None
    next_beat = next_ask = 0.0
    asked_truth = False
    while not stop:
        msg = conn.recv_match(blocking=True, timeout=0.1)
        now = time.monotonic()
        if msg is not None and msg.get_type() != "BAD_DATA":
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            kind = msg.get_type()
            key = f"{src[0]}:{src[1]}:{kind}"
            counts[key] = counts.get(key, 0) + 1
            if kind == "HEARTBEAT" and src[1] == 1 and src[0] != TRUTH and msg.type != mavutil.mavlink.MAV_TYPE_GCS \
                    and autopilot is None:
                autopilot = src
            elif kind == "PARAM_VALUE":
                params.append({"sys": src[0], "id": msg.param_id, "value": msg.param_value})
            elif kind == "STATUSTEXT":
                texts.append({"sys": src[0], "text": msg.text})
            elif kind == "GLOBAL_POSITION_INT" and src[0] == TRUTH:
                truth_positions.append([msg.time_boot_ms, msg.lat, msg.lon, msg.relative_alt])
            if src[0] == TRUTH and kind in ("COMMAND_ACK", "MISSION_COUNT", "PARAM_VALUE"):
                truth_answers.append(kind)
        if not conn.clients:  # nobody has sent to us yet: nobody to answer
            continue
        if now >= next_beat:
            next_beat = now + 1.0
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if counts.get(f"{TRUTH}:1:HEARTBEAT") and not asked_truth:
            asked_truth = True
            conn.mav.mission_request_list_send(TRUTH, 1, mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
            conn.mav.command_long_send(TRUTH, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
            conn.mav.param_request_list_send(TRUTH, 1)
        if autopilot is not None and now >= next_ask and not any(p["id"] == a.param for p in params):
            next_ask = now + 1.0
            conn.mav.param_request_read_send(*autopilot, a.param.encode(), -1)
            if a.data_streams:
                conn.mav.request_data_stream_send(*autopilot, mavutil.mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    with open(a.out, "w") as f:
        json.dump({"counts": counts, "params": params, "statustext": texts, "truth_positions": truth_positions,
                   "truth_answers": truth_answers, "autopilot": autopilot}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
