"""A small reference autopilot in its own process, speaking only MAVLink HIL, as PX4 does to a simulator.

    python -m tests.peers.hil_controller [udp:]HOST:PORT --report OUT.json [options]

Connects to jsbnav's simulator link over TCP (retrying, as PX4 does), or with udp: sends a
HEARTBEAT every 0.1 s to a jsbnav listening on udpin until it hears from it (so that it learns where
to send, whenever it starts listening), then answers every HIL_SENSOR with
one HIL_ACTUATOR_CONTROLS stamped with the sensor's time, in PX4's layout (:func:`px4_outputs`),
and flies the aircraft (it answers from the first frame on; PX4 answers only after its start-up):

* heading hold: roll command from the heading error, ailerons from the roll error and roll rate;
* altitude hold: pitch command from the error of the barometric altitude (HIL_SENSOR.pressure_alt)
  and its rate, elevator from the pitch error and pitch rate, with an integrator for the trim;
* speed hold: throttle from the error of the GNSS ground speed it receives (HIL_GPS.vel), PI.

Attitude and body rates come from HIL_STATE_QUATERNION (the truth; a real autopilot estimates
them). It writes every HIL_GPS it received to --gps-log (CSV), and at the end a JSON report:
frames answered, heading and altitude errors after --settle-s. Options make it misbehave on
purpose: connect late, stop answering, or disconnect at a simulated time and come back or not.
"""

from __future__ import annotations

import argparse
import json
import math
import select
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

FEET = 0.3048


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def px4_outputs(aileron: float, elevator: float, rudder: float, throttle: float) -> list[float]:
    """HIL_ACTUATOR_CONTROLS.controls as PX4's airframe 1030 fills them with control allocation:
    2 rudder, 4 throttle, 5 left aileron, 6 right aileron, 7 elevator, each + the positive torque
    (roll right, pitch up, yaw right). Inputs in c172x's conventions: aileron +1 rolls right,
    elevator +1 pushes the nose down, rudder +1 yaws right."""
    controls = [0.0] * 16
    controls[2] = rudder
    controls[4] = throttle
    controls[5], controls[6] = -aileron, aileron
    controls[7] = -elevator
    return controls


class Autopilot:
    def __init__(self, heading_deg: float, altitude_m: float, speed_mps: float):
        self.heading = math.radians(heading_deg)
        self.altitude = altitude_m
        self.speed = speed_mps
        self.elevator_i = 0.0
        self.throttle_i = 0.0
        self.gps_speed: float | None = None
        self.last_alt: float | None = None
        self.climb = 0.0
        self.last_t: float | None = None

    def step(self, t: float, att, rates, baro_alt: float) -> list[float]:
        roll, pitch, yaw = att
        p, q, _ = rates
        dt = 0.0 if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        if self.last_alt is not None and dt > 0:
            self.climb += (((baro_alt - self.last_alt) / dt) - self.climb) * min(1.0, dt / 0.5)  # 0.5 s lag
        self.last_alt = baro_alt
        # heading -> roll -> aileron
        roll_cmd = clip(1.2 * wrap_pi(self.heading - yaw), -0.4, 0.4)
        aileron = clip(2.0 * (roll_cmd - roll) - 0.3 * p, -1.0, 1.0)
        # altitude -> pitch -> elevator (+1 pushes the nose down)
        pitch_cmd = clip(0.01 * (self.altitude - baro_alt) - 0.05 * self.climb, -0.15, 0.2)
        err = pitch_cmd - pitch
        self.elevator_i = clip(self.elevator_i - 0.5 * err * dt, -0.5, 0.5)
        elevator = clip(self.elevator_i - 3.0 * err + 0.5 * q, -1.0, 1.0)
        # GNSS ground speed -> throttle
        if self.gps_speed is None:
            throttle = 0.75
        else:
            e = self.speed - self.gps_speed
            self.throttle_i = clip(self.throttle_i + 0.005 * e * dt, -0.4, 0.3)
            throttle = clip(0.72 + self.throttle_i + 0.05 * e, 0.05, 1.0)
        return px4_outputs(aileron, elevator, 0.0, throttle)


def connect(host: str, port: int, give_up_s: float = 60.0) -> socket.socket:
    deadline = time.monotonic() + give_up_s
    while True:
        try:
            s = socket.create_connection((host, port), timeout=1.0)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.settimeout(None)
            return s
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def hello(sock: socket.socket, heartbeat: bytes, give_up_s: float = 60.0) -> None:
    """UDP: a HEARTBEAT every 0.1 s until jsbnav sends something (its udpin learns where to send from
    what it hears, and one sent before it listens is lost: its start takes what the machine gives it)."""
    deadline = time.monotonic() + give_up_s
    while True:
        try:
            sock.send(heartbeat)
        except ConnectionRefusedError:
            pass  # not listening yet
        if select.select([sock], [], [], 0.1)[0]:
            try:
                sock.recv(1, socket.MSG_PEEK)  # left for the main loop to read
                return
            except ConnectionRefusedError:
                pass  # the refusal of an earlier HEARTBEAT
        if time.monotonic() > deadline:
            raise TimeoutError(f"jsbnav sent nothing in {give_up_s:g} s")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("address", help="HOST:PORT of jsbnav's HIL link (tcpin)")
    ap.add_argument("--report", required=True)
    ap.add_argument("--gps-log")
    ap.add_argument("--heading-deg", type=float, default=200.0)
    ap.add_argument("--altitude-ft", type=float, default=4000.0)
    ap.add_argument("--speed-mps", type=float, default=54.0)
    ap.add_argument("--settle-s", type=float, default=30.0)
    ap.add_argument("--connect-after", type=float, default=0.0, help="wall seconds to wait before connecting")
    ap.add_argument("--start-up-s", type=float, default=0.0,
                    help="like PX4: send nothing until its clock (HIL_SENSOR's time) has moved this far")
    ap.add_argument("--silent-at", type=float, help="simulated time at which to stop answering (stay connected)")
    ap.add_argument("--disconnect-at", type=float, help="simulated time at which to close the connection")
    ap.add_argument("--reconnect-after", type=float, help="wall seconds after a disconnect to connect again")
    a = ap.parse_args()
    udp = a.address.startswith("udp:")
    host, _, port = a.address.removeprefix("udp:").rpartition(":")
    time.sleep(a.connect_after)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    if udp:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect((host, int(port)))
        hello(sock, mavlink2.MAVLink_heartbeat_message(1, 0, 0, 0, 4, 3).pack(mav))
        sock.settimeout(2.0)  # UDP has no end of stream: silence this long, once it has begun, is the end of the run
    else:
        sock = connect(host, int(port))
    parser = mavlink2.MAVLink(None)
    pilot = Autopilot(a.heading_deg, a.altitude_ft * FEET, a.speed_mps)
    gps_rows = []
    att = (0.0, 0.0, 0.0)
    rates = (0.0, 0.0, 0.0)
    answered = 0
    start_usec = None
    heading_err_max = 0.0
    altitude_err_max = 0.0
    sim_t = 0.0
    disconnected = False
    while True:
        try:
            data = sock.recv(65536)
        except (TimeoutError, OSError):
            data = b""
        if not data:
            break
        for msg in parser.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "HIL_STATE_QUATERNION":
                att = euler(msg.attitude_quaternion)
                rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            elif kind == "HIL_GPS":
                pilot.gps_speed = msg.vel / 100.0
                gps_rows.append((msg.time_usec, msg.vel, msg.vn, msg.ve, msg.vd))
            elif kind == "HIL_SENSOR":
                if start_usec is None:
                    start_usec = msg.time_usec
                sim_t = (msg.time_usec - start_usec) / 1e6
                if sim_t < a.start_up_s or (a.silent_at is not None and sim_t >= a.silent_at):
                    continue
                controls = pilot.step(sim_t, att, rates, msg.pressure_alt)
                if sim_t >= a.settle_s:
                    heading_err_max = max(heading_err_max, abs(math.degrees(wrap_pi(pilot.heading - att[2]))))
                    altitude_err_max = max(altitude_err_max, abs(msg.pressure_alt - pilot.altitude))
                packet = mavlink2.MAVLink_hil_actuator_controls_message(msg.time_usec, controls, 0, 0).pack(mav)
                sock.sendall(packet)
                answered += 1
        if a.disconnect_at is not None and not disconnected and sim_t >= a.disconnect_at:
            disconnected = True
            sock.close()
            if a.reconnect_after is None:
                break
            time.sleep(a.reconnect_after)
            sock = connect(host, int(port))
            parser = mavlink2.MAVLink(None)
    if a.gps_log:
        with open(a.gps_log, "w") as fh:
            fh.write("time_usec,vel_cm_s,vn_cm_s,ve_cm_s,vd_cm_s\n")
            fh.writelines(",".join(map(str, row)) + "\n" for row in gps_rows)
    with open(a.report, "w") as fh:
        json.dump({"answered": answered, "last_sim_t": sim_t, "heading_err_max_deg": heading_err_max,
                   "altitude_err_max_m": altitude_err_max, "gps_messages": len(gps_rows)}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
