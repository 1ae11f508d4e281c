"""ArduPilot's side of the JSON SITL interface and of its MAVLink port, in its own process.

    python -m tests.peers.ardupilot_peer --json HOST:PORT [--mavlink-port PORT] --out REPORT.json [options]

Plays an ArduPilot SITL binary started with ``--model JSON:HOST``, as ArduPilot's
``libraries/SITL/SIM_JSON.cpp`` behaves, written independently of jsbnav (its own struct layout, its
own JSON checks), so that a mistake shared with jsbnav's code cannot hide:

- JSON side (UDP): sends a servo packet (``<HHI16H``, magic 18458; ``<HHI32H``, 29569 with
  ``--channels 32``) and waits for the reply before the next one: lockstep at ``--rate`` Hz of
  simulated frame rate, as fast as the replies come. A reply not there after ``--resend-s`` is
  asked for again with the same frame_count, as SIM_JSON does. Every reply is checked: exactly one
  JSON object between two newlines, strict (``json.loads`` with a ``parse_constant`` that rejects
  NaN and Infinity), compact (SIM_JSON reads a value right after ``"key":``), every key ArduPilot
  needs with its shape, timestamps advancing by exactly one frame period (one period after the
  start and after a restart: 0 with ``--pipelined``, whose reply to a frame is the state the frames
  before it reached), position advancing with the velocity (NED), the Euler angles
  changing with the body rates (rad/s), the specific force pointing up through the floor in flight
  (about -g on z).
- Events on the way: ``--duplicate-at K`` sends frame K twice before it reads (a resend that
  crossed the answer: SIM_JSON resends after a wait, and the late answer then comes) and expects
  one answer; ``--drop-reply-at K`` reads frame K's answer and drops it, as if lost, and asks again
  every ``--resend-s`` until one comes: strict, that answer again (a resend 0.5 s or more after the
  last reply is answered); pipelined, the answer to the next frame, sent ahead (its timestamp two
  periods on), after which the answers are the state of the frame's own steps; ``--lose-at K``
  skips frame_count K;
  ``--garbage-at K`` sends two datagrams that are not servo packets before frame K; ``--pause-at K``
  stays silent ``--pause-s`` before frame K; ``--restart-at K`` restarts (a new socket, frame_count
  from 0) at frame K.
- MAVLink side (TCP server on ``--mavlink-port``, as SITL's SERIAL1; by default a port the kernel picks): reads what jsbnav sends and
  checks GPS_INPUT: one per sample at ``--gps-rate`` Hz of run time, GPS time advancing by exactly
  the period and standing in a fixed relation to the JSON timestamps (until a restart), and the
  horizontal speed sqrt(vn^2 + ve^2) equal to the JSON velocity's within ``--speed-tolerance``
  outside the ``--fault START END JUMP`` window and offset by JUMP inside it. Every tenth frame it
  sends telemetry as ArduPilot would (HEARTBEAT, GPS_RAW_INT, GLOBAL_POSITION_INT,
  EKF_STATUS_REPORT; STATUSTEXT at the start and at a restart) from system 1, component 1, with
  its time of boot in ms = the flight's timestamp.

``--replies FILE`` keeps every reply's JSON, one a line, in the order received.

Prints "ready PORT" once both sockets are open, PORT the MAVLink side's (taken by the peer itself, so
that no other process can take it between a choice and its use). Writes REPORT.json and exits 0 when every check held,
1 with one "FAIL: ..." line per failed check on stderr otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

MAGIC = {16: 18458, 32: 29569}
KEYS = {"timestamp", "imu", "position", "velocity", "attitude", "airspeed", "latitude", "longitude", "altitude"}
MS_PER_WEEK = 604_800_000


class Checks:
    def __init__(self):
        self.failures: list[str] = []
        self.counts: dict[str, int] = {}

    def expect(self, ok: bool, name: str, detail: str) -> bool:
        self.counts[name] = self.counts.get(name, 0) + 1
        if not ok and sum(f.startswith(name + ":") for f in self.failures) < 5:  # a few of each, not thousands
            self.failures.append(f"{name}: {detail}")
        return ok


def reject_constant(name: str):
    raise ValueError(f"not strict JSON: {name}")


def parse_reply(data: bytes, checks: Checks) -> dict | None:
    text = data.decode("ascii", errors="replace")
    if not checks.expect(text.startswith("\n") and text.endswith("\n") and text.count("\n") == 2,
                         "framing", f"a reply must be one JSON object between two newlines, got {text[:60]!r}"):
        return None
    body = text.strip("\n")
    checks.expect(": " not in body and ", " not in body, "compact", "SIM_JSON reads a value right after '\"key\":'")
    try:
        state = json.loads(body, parse_constant=reject_constant)
    except ValueError as exc:
        checks.expect(False, "strict", str(exc))
        return None
    if not checks.expect(isinstance(state, dict) and set(state) == KEYS, "keys", f"got {sorted(state) if isinstance(state, dict) else state!r}"):
        return None
    imu = state["imu"]
    shapes = ([imu.get("gyro"), imu.get("accel_body"), state["position"], state["velocity"], state["attitude"]]
              if isinstance(imu, dict) and set(imu) == {"gyro", "accel_body"} else None)
    if not checks.expect(shapes is not None and all(isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) for v in shapes),
                         "shapes", f"imu.gyro, imu.accel_body, position, velocity, attitude must be 3 numbers each: {body[:200]}"):
        return None
    return state


def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float]:
    """d(roll)/dt and d(pitch)/dt from body rates (3-2-1 Euler angles)."""
    return (p + (q * math.sin(roll) + r * math.cos(roll)) * math.tan(pitch),
            q * math.cos(roll) - r * math.sin(roll))


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Mavlink:
    """SITL's SERIAL1: a TCP server for one client, MAVLink 2 from system 1, component 1."""

    def __init__(self, port: int):
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", port))
        self.server.listen(1)
        self.client: socket.socket | None = None
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.out = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.received: list = []
        self.closed = False

    def poll(self, timeout_s: float = 0.0) -> None:
        if self.client is None:
            if select.select([self.server], [], [], timeout_s)[0]:
                self.client, _ = self.server.accept()
                self.client.setblocking(False)
            return
        while not self.closed and select.select([self.client], [], [], timeout_s)[0]:
            data = self.client.recv(65536)
            if not data:
                self.closed = True
                break
            self.received.extend(m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA")
            timeout_s = 0.0

    def send(self, message) -> None:
        if self.client is not None and not self.closed:
            packet = message.pack(self.out)
            self.out.seq = (self.out.seq + 1) % 256
            self.client.sendall(packet)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", required=True, help="jsbnav's servo port, HOST:PORT")
    ap.add_argument("--mavlink-port", type=int, default=0, help="0: any free port (printed after ready)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--rate", type=int, default=50, help="frame_rate, Hz")
    ap.add_argument("--frames", type=int, default=100, help="frames that move the flight on")
    ap.add_argument("--channels", type=int, choices=(16, 32), default=16)
    ap.add_argument("--pwm", action="append", default=[], metavar="CH=US")
    ap.add_argument("--duplicate-at", type=int, action="append", default=[])
    ap.add_argument("--drop-reply-at", type=int, action="append", default=[])
    ap.add_argument("--lose-at", type=int, action="append", default=[])
    ap.add_argument("--garbage-at", type=int, action="append", default=[])
    ap.add_argument("--pause-at", type=int, default=-1)
    ap.add_argument("--pause-s", type=float, default=0.0)
    ap.add_argument("--restart-at", type=int, default=-1)
    ap.add_argument("--resend-s", type=float, default=10.0)
    ap.add_argument("--gps-rate", type=float, default=10.0)
    ap.add_argument("--fault", type=float, nargs=3, metavar=("START", "END", "JUMP"))
    ap.add_argument("--speed-tolerance", type=float, default=0.5)
    ap.add_argument("--pipelined", action="store_true", help="jsbnav answers a frame with the state before its steps")
    ap.add_argument("--replies", help="write every reply's JSON here, one a line")
    a = ap.parse_args()

    host, port = a.json.rsplit(":", 1)
    target = (host, int(port))
    period = 1.0 / a.rate
    pwm = [1500] * a.channels
    pwm[2] = 1000  # throttle idle
    for item in a.pwm:
        ch, us = item.split("=")
        pwm[int(ch) - 1] = int(us)

    checks = Checks()
    link = Mavlink(a.mavlink_port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    print(f"ready {link.server.getsockname()[1]}", flush=True)

    replies: list[dict] = []  # one per reply: the run time of its state, the state
    raw: list[str] = []
    lag = 1 if a.pipelined else 0  # frames the flight is ahead of the state a reply carries
    first_t = 0.0 if a.pipelined else period  # the timestamp of the first reply, and of the first after a restart
    previous: dict | None = None
    count = 0  # the frame_count ArduPilot would send next
    stepped = 0  # frames that moved the flight on
    telemetry = 0
    link.poll(2.0)  # jsbnav connects to the MAVLink port as it starts

    def answer(packet: bytes) -> bytes | None:
        """The next datagram, the frame resent every resend_s while none comes (SIM_JSON's recv_fdm)."""
        for _ in range(4):
            if select.select([sock], [], [], a.resend_s)[0]:
                data, sender = sock.recvfrom(65536)
                checks.expect(sender == target, "sender", f"the reply came from {sender}, not {target}")
                return data
            sock.sendto(packet, target)
        return None

    def exchange(frame_count: int, expect: str, twice: bool = False, drop: bool = False) -> dict | None:
        nonlocal previous
        packet = struct.pack(f"<HHI{a.channels}H", MAGIC[a.channels], a.rate, frame_count, *pwm)
        for _ in range(2 if twice else 1):
            sock.sendto(packet, target)
        data = answer(packet)
        if data is not None and drop:
            data = answer(packet)  # that one was lost: ask again
        if data is None:
            checks.expect(False, "reply", f"no reply to frame {frame_count} after {4 * a.resend_s:g} s")
            return None
        raw.append(data.decode("ascii", errors="replace").strip("\n"))
        state = parse_reply(data, checks)
        if state is None:
            return None
        t = state["timestamp"]
        if previous is None:
            checks.expect(abs(t - first_t) < 1e-9, "timestamp", f"first reply at t = {t!r}, not {first_t!r}")
        else:
            dt = t - previous["timestamp"]
            want = {"next": period, "skip": 2 * period}.get(expect)
            if expect == "restart":
                checks.expect(abs(t - first_t) < 1e-9, "timestamp", f"first reply after a restart at t = {t!r}, not {first_t!r}")
            else:
                checks.expect(abs(dt - want) < 1e-9, "timestamp", f"frame {frame_count} ({expect}): timestamp advanced {dt!r} s, not {want!r}")
            if expect in ("next", "skip"):
                for axis, name in enumerate("NED"):
                    moved = state["position"][axis] - previous["position"][axis]
                    flown = (state["velocity"][axis] + previous["velocity"][axis]) / 2 * want
                    checks.expect(abs(moved - flown) <= 0.01 * abs(flown) + 0.005, "position",
                                  f"frame {frame_count}: position.{name} moved {moved:.4f} m, the velocity says {flown:.4f} m")
                roll, pitch = state["attitude"][0], state["attitude"][1]
                rates = [(x + y) / 2 for x, y in zip(euler_rates(roll, pitch, *state["imu"]["gyro"]),
                                                      euler_rates(previous["attitude"][0], previous["attitude"][1], *previous["imu"]["gyro"]))]
                for index, name in enumerate(("roll", "pitch")):
                    seen = wrap(state["attitude"][index] - previous["attitude"][index]) / want
                    checks.expect(abs(seen - rates[index]) <= 0.05 + 0.2 * abs(rates[index]), "gyro",
                                  f"frame {frame_count}: {name} changed at {seen:.3f} rad/s, the body rates say {rates[index]:.3f}")
        roll, pitch, yaw = state["attitude"]
        checks.expect(-math.pi <= roll <= math.pi and -math.pi / 2 <= pitch <= math.pi / 2 and -math.pi <= yaw <= 2 * math.pi,
                      "attitude", f"attitude {state['attitude']} is not radians of roll, pitch, yaw")
        checks.expect(state["airspeed"] >= 0.0, "airspeed", f"airspeed {state['airspeed']}")
        previous = state
        return state

    for index in range(a.frames):
        if index == a.pause_at:
            time.sleep(a.pause_s)
        if index == a.restart_at:
            sock.close()
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a new ArduPilot process, a new port
            count = 0
            link.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"peer: ArduPilot restarted"))
        if index in a.garbage_at:
            sock.sendto(b"not a packet!", target)
            sock.sendto(struct.pack("<HHI16H", 1234, a.rate, count, *([1500] * 16)), target)
        if index in a.lose_at:
            count += 1  # this frame_count never arrives
        expect = "restart" if index == a.restart_at else "next" if previous is not None else "first"
        dropped = index in a.drop_reply_at
        if dropped and a.pipelined and expect == "next":
            expect = "skip"
        state = exchange(count, expect, twice=index in a.duplicate_at, drop=dropped)
        if state is None:
            break
        if expect == "skip":
            lag = 0  # from here on each frame is answered after its own steps
        stepped += 1
        # pipelined, the reply to a restart's first frame is the initial state: the flight's state at that
        # run time (what a sample then saw) was made before the restart and never sent
        unsent = a.pipelined and expect == "restart"
        replies.append({"run_time_s": (stepped - lag) * period, "frame_count": count, "unsent_time": unsent, **state})
        count += 1
        link.poll()
        if index % 10 == 0:
            boot_ms = round(state["timestamp"] * 1000)
            lat, lon = round(state["latitude"] * 1e7), round(state["longitude"] * 1e7)
            vn, ve, vd = (round(v * 100) for v in state["velocity"])
            link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))
            link.send(mavlink.MAVLink_gps_raw_int_message(boot_ms * 1000, 3, lat, lon, round(state["altitude"] * 1000), 80, 120,
                                                      round(math.hypot(*state["velocity"][:2]) * 100), 0, 12))
            link.send(mavlink.MAVLink_global_position_int_message(boot_ms, lat, lon, round(state["altitude"] * 1000), 0, vn, ve, vd, 65535))
            link.send(mavlink.MAVLink_ekf_status_report_message(0x1FF, 0.1, 0.1, 0.1, 0.1, 0.0))
            if telemetry == 0:
                link.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"peer: ArduPilot stand-in ready"))
            telemetry += 1

    # jsbnav closes the MAVLink link when its run ends: read what is left until then.
    deadline = time.monotonic() + 10.0
    while not link.closed and time.monotonic() < deadline:
        link.poll(0.2)
    gps = [m for m in link.received if m.get_type() == "GPS_INPUT"]

    if replies:
        accel_z = sum(r["imu"]["accel_body"][2] for r in replies) / len(replies)
        checks.expect(accel_z < -5.0, "accel", f"mean specific force on z {accel_z:.2f} m/s^2: in flight it is about -g")

    if replies:
        run_time_s = stepped * period  # the flight's: pipelined, the last frame's steps are made after its reply
        samples = math.floor(run_time_s * a.gps_rate + 1e-9) + 1
        checks.expect(len(gps) == samples, "gps_count", f"{len(gps)} GPS_INPUT for {run_time_s:g} s at {a.gps_rate:g} Hz, not {samples}")
        gps_ms = [m.time_week * MS_PER_WEEK + m.time_week_ms for m in gps]
        step_ms = round(1000 / a.gps_rate)
        checks.expect(all(b - a_ == step_ms for a_, b in zip(gps_ms, gps_ms[1:])), "gps_time",
                      f"GPS time must advance by {step_ms} ms per GPS_INPUT, saw steps {sorted(set(b - a_ for a_, b in zip(gps_ms, gps_ms[1:])))}")
        by_time = {round(r["run_time_s"] * 1e6): r for r in replies if not r["unsent_time"]}
        unsent = {round(r["run_time_s"] * 1e6) for r in replies if r["unsent_time"]}
        offsets = set()
        restart_s = (a.restart_at + 1 - lag) * period if a.restart_at >= 0 else math.inf
        for k, message in enumerate(gps[1:], start=1):
            t = k / a.gps_rate
            if t > replies[-1]["run_time_s"] + 1e-9:  # pipelined: a state after the last reply read (sent ahead, never read)
                checks.expect(a.pipelined and t <= run_time_s + 1e-9, "gps_match", f"GPS_INPUT {k} at {t:g} s, after the flight's end")
                continue
            if round(t * 1e6) in unsent:
                continue
            reply = by_time.get(round(t * 1e6))
            if not checks.expect(reply is not None, "gps_match", f"no JSON reply at run time {t:g} s for GPS_INPUT {k}"):
                continue
            if t < restart_s:
                offsets.add(gps_ms[k] - round(reply["timestamp"] * 1000))
            jump = a.fault[2] if a.fault and a.fault[0] <= t < a.fault[1] else 0.0
            seen = math.hypot(message.vn, message.ve) - math.hypot(*reply["velocity"][:2])
            checks.expect(abs(seen - jump) < a.speed_tolerance, "gps_fault",
                          f"at {t:g} s GPS_INPUT's speed is {seen:+.3f} m/s off the flight's, expected {jump:+g}")
        checks.expect(len(offsets) == 1, "gps_clock", f"GPS time minus the JSON timestamp is not constant: {sorted(offsets)[:5]} ms")

    report = {
        "frames_sent": stepped,
        "replies": len(replies),
        "first": replies[0] if replies else None,
        "last": replies[-1] if replies else None,
        "run_time_s": stepped * period,
        "gps_input": len(gps),
        "gps_input_first": gps[0].to_dict() if gps else None,
        "received": sorted({m.get_type() for m in link.received}),
        "telemetry_rounds": telemetry,
        "checks": checks.counts,
        "failures": checks.failures,
    }
    with open(a.out, "w") as fh:
        json.dump(report, fh, indent=1)
    if a.replies:
        with open(a.replies, "w") as fh:
            fh.write("".join(line + "\n" for line in raw))
    for failure in checks.failures:
        print(f"FAIL: {failure}", file=sys.stderr)
    return 1 if checks.failures else 0


if __name__ == "__main__":
    sys.exit(main())
