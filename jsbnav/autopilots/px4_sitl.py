"""PX4 SITL flown by jsbnav: the binary started and stopped, and the ground station PX4 needs.

Two parts, used by ``jsbnav px4`` (:func:`jsbnav.sitl.fly_px4`) with the HIL simulator (:mod:`.px4_hil`):

- :class:`Px4Sitl` starts PX4's ``px4`` binary (:class:`~.process.AutopilotProcess`: its own
  process group, output in the run folder, SIGKILL after a grace period whatever happens) as
  instance ``-i N`` with airframe ``PX4_SYS_AUTOSTART``. The instance shifts PX4's ports
  (PX4 ROMFS ``init.d-posix/px4-rc.mavlinksim``: simulator TCP ``4560 + N``; ``px4-rc.mavlink``:
  ground-station UDP ``18570 + N``, onboard ``14580 + N``, payload ``14280 + N``, gimbal
  ``13030 + N``) and its system id (``rcS``: ``MAV_SYS_ID = N + 1``), so :func:`free_instance`
  picks one whose ports are free. Two things PX4 SITL runs beside a flight cost it CPU every
  lockstep frame and serve no one in a jsbnav flight, so by default they are left out, each
  through PX4's own start-up hooks: its ULog logger (``PX4_PARAM_SDLOG_MODE=-1`` in its
  environment: ``rcS`` sets ``PX4_PARAM_<NAME>`` before the airframe, and ``rc.logging`` starts no
  logger at -1) and its onboard, payload and gimbal MAVLink links (``rcS`` sources the first
  ``px4-rc.mavlink`` on its PATH, "user defined mavlink streams for instances can be in PATH":
  jsbnav's, in the run folder, starts only the ground-station link, as PX4's own does but on a
  pseudo-terminal jsbnav holds (``gcs_device``: :data:`GCS_PTY_RC`, PX4's serial mode), so that
  PX4 listens on no network port for it, and sending only once jsbnav's ground station has
  spoken). ``Px4Config.ulog`` and ``gcs_link_only`` bring them back (``gcs_link_only = false``:
  PX4's own UDP links). With ``--gcs`` (``gcs_forward``), a second MAVLink link in normal mode is
  started for the user's ground stations, through jsbnav's forwarder (:mod:`.gcs_forward`), on
  its pseudo-terminal (``gcs_forward_device``: :data:`GCS_FORWARD_PTY_RC`; without one on UDP,
  ports ``forward_udp`` and ``forward_peer_udp`` of :func:`px4_ports`), whatever
  ``gcs_link_only`` says.
- :class:`Px4GroundStation`, an output of the run: jsbnav as the ground station on PX4's GCS
  port. It sends the HEARTBEAT without which PX4 refuses to arm ("Preflight Fail: No connection
  to the GCS"), asks PX4 for its telemetry at useful rates (MAV_CMD_SET_MESSAGE_INTERVAL), sets
  the aircraft's PX4 parameters (``px4.params`` beside its ``controls.toml``: PARAM_REQUEST_READ
  for the type, PARAM_SET, the PARAM_VALUE echo as confirmation), switches to Takeoff mode and
  arms, retrying until PX4 accepts. Everything PX4 sends on that link goes into the run's
  ``telemetry.tlog``, stamped with the simulated time.

All times here are simulated seconds: PX4 in lockstep lives on the simulator's clock.
"""

from __future__ import annotations

import math
import os
import re
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import development as mavlink2  # common and more (jsbnav.mavlink.encode)

from ..errors import JsbnavError
from ..mavlink.encode import pack_message
from ..mavlink.link import Link, open_link
from ..mavlink.packets import PacketSplitter, message_class, packet_header
from ..mavlink.stream import MessageReader, Streamer, text_field
from ..samples import Sample
from .process import AutopilotError, AutopilotProcess, InstanceClaim, find_binary
from .process import claim_instance as process_claim_instance
from .process import free_instance as process_free_instance

__all__ = ["PX4_ENV", "PX4_ROMFS_ENV", "PX4_PARAMS_FILE", "Px4Config", "Px4GroundStation", "Px4Sitl",
           "free_instance", "claim_instance", "load_px4_params", "px4_ports", "waypoint_position"]

PX4_ENV = "JSBNAV_PX4"
PX4_ROMFS_ENV = "JSBNAV_PX4_ROMFS"
PX4_PARAMS_FILE = "px4.params"
DEFAULT_AIRFRAME = 1030  # PX4's standard fixed-wing SITL plane (ROMFS init.d-posix/airframes/1030_gazebo-classic_plane)
SIM_TCP_PORT = 4560  # + instance (px4-rc.mavlinksim)
GCS_UDP_PORT = 18570  # + instance (px4-rc.mavlink)
_OTHER_UDP_PORTS = (14580, 14280, 13030)  # onboard, payload, gimbal links: + instance (px4-rc.mavlink)
# The link jsbnav starts for the user's ground stations (--gcs, jsbnav.autopilots.gcs_forward):
# PX4's end and jsbnav's, + instance; clear of PX4's own ports for every instance (18570..18819 and
# the others above) and of its SIH display link (19410, 19450 + instance)
FORWARD_UDP_PORT, FORWARD_PEER_UDP_PORT = 18830, 19090
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, mavlink2.MAV_COMP_ID_MISSIONPLANNER  # what ground stations use

# Telemetry PX4 is asked for on the GCS link, Hz of simulated time (PX4's GCS link streams some of
# these at 50 Hz by default, px4-rc.mavlink). 0 turns a stream off.
TELEMETRY_RATES_HZ = {
    "GPS_RAW_INT": 5.0,  # the GPS as PX4 sees it
    "ESTIMATOR_STATUS": 10.0,  # EKF2's test ratios (vel_ratio, pos_ratio, ...): jsbnav score --autopilot, at the receiver rate
    "GLOBAL_POSITION_INT": 10.0,  # EKF2's position and velocity: the leak
    "ATTITUDE": 10.0,  # roll, for the bank limit
    "EXTENDED_SYS_STATE": 2.0,  # landed state
    "SYS_STATUS": 1.0,
    "VFR_HUD": 5.0,  # airspeed, throttle, climb
    "ATTITUDE_QUATERNION": 0.0,
    "ATTITUDE_TARGET": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
    "LOCAL_POSITION_NED": 0.0,
    "SERVO_OUTPUT_RAW": 0.0,
    "RC_CHANNELS": 0.0,
}
_PARAM_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")
_RETRY_S = 1.0  # how often an unanswered request is sent again
_ARM_RETRY_S = 2.0
_PARAM_TRIES = 10
# PX4's custom_mode in HEARTBEAT (PX4 src/modules/commander/px4_custom_mode.h): main mode in bits
# 16-23, sub mode in bits 24-31; AUTO = 4, AUTO_TAKEOFF = 2.
_PX4_MAIN_AUTO, _PX4_AUTO_MISSION = 4, 4
TAKEOFF_DONE_M = 5.0  # the takeoff is over within this of the mission's altitude (PX4's own altitude above home)
_EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial: waypoints a few km from the start, flat-earth is exact enough


def px4_ports(instance: int) -> dict[str, int]:
    """PX4's ports for instance ``-i N`` (PX4 ROMFS init.d-posix/px4-rc.mavlinksim, px4-rc.mavlink)."""
    return {"simulator_tcp": SIM_TCP_PORT + instance, "gcs_udp": GCS_UDP_PORT + instance,
            **{f"udp_{base}": base + instance for base in _OTHER_UDP_PORTS},
            "forward_udp": FORWARD_UDP_PORT + instance, "forward_peer_udp": FORWARD_PEER_UDP_PORT + instance}


INSTANCES = 250  # MAV_SYS_ID = N + 1 <= 250


def unrestricted_listeners(instance: int) -> tuple[tuple[str, int], ...]:
    """What PX4 SITL instance ``instance``, as jsbnav starts it, listens on for every interface
    (docs/autopilots.md, "What listens where"): nothing. On UDP its MAVLink links would
    (``Mavlink::init_udp`` binds INADDR_ANY; ``mavlink start`` has no bind address: -t sets only
    the partner it sends to, -p and MAV_x_BROADCAST only whether it broadcasts), so jsbnav starts
    them on pseudo-terminals of its own (:data:`GCS_PTY_RC`, :data:`GCS_FORWARD_PTY_RC`: PX4's
    serial mode), and its simulator link is a TCP client of jsbnav's, on loopback. (protocol, port) pairs."""
    return ()
NO_ULOG_ENV = {"PX4_PARAM_SDLOG_MODE": "-1"}  # rcS: param set SDLOG_MODE -1; rc.logging then starts no logger
# What PX4's rcS sources as px4-rc.mavlink with gcs_link_only: the ground-station line of PX4's own
# ROMFS init.d-posix/px4-rc.mavlink (same port, data rate, forwarding), and nothing else.
GCS_LINK_ONLY_RC = """#!/bin/sh
# jsbnav px4 (px4.gcs_link_only = true): PX4's ground-station MAVLink link only, started as
# PX4's own ROMFS init.d-posix/px4-rc.mavlink starts it; rcS sources the first px4-rc.mavlink on
# its PATH, and jsbnav puts this folder first. Its streams are set by jsbnav over the link. -w:
# nothing is sent before jsbnav's ground station speaks (PX4 takes the first local sender as its
# partner: a ground station listening on 14550, where PX4 sends otherwise, would take the link).
udp_gcs_port_local=$((18570+px4_instance))
mavlink start -x -u $udp_gcs_port_local -r 4000000 -f -w
"""
# The same link on a pseudo-terminal jsbnav holds (the PX4 jsbnav starts): `mavlink start -d DEVICE`
# is PX4's serial mode, so PX4 listens on no network port for it (on UDP, Mavlink::init_udp binds
# INADDR_ANY and MavlinkReceiver takes MAVLink from every sender once it has a partner). A
# pseudo-terminal has no line rate; -b is what PX4 sets and budgets its bytes by.
GCS_PTY_BAUD = 3000000
GCS_PTY_RC = """#!/bin/sh
# jsbnav px4 (px4.gcs_link_only = true): PX4's ground-station MAVLink link only, on jsbnav's
# pseudo-terminal {device} (serial mode: no network port); rcS sources the first px4-rc.mavlink on
# its PATH, and jsbnav puts this folder first. Its streams are set by jsbnav over the link. -w:
# nothing is sent before jsbnav's ground station speaks.
mavlink start -x -d {device} -b {baud} -r 4000000 -f -w
"""
# With --gcs (jsbnav.autopilots.gcs_forward), appended to the links above: PX4's link for the
# user's ground stations, in normal mode with FTP, sending to jsbnav's forwarder from the start,
# without -f: nothing received on one of the two links is passed to the other.
GCS_FORWARD_RC = f"""
# jsbnav --gcs: the user's ground stations, through jsbnav's forwarder
mavlink start -x -u $(({FORWARD_UDP_PORT}+px4_instance)) -o $(({FORWARD_PEER_UDP_PORT}+px4_instance)) -t 127.0.0.1 -r 4000000
"""
# The same on a pseudo-terminal of the forwarder's (the PX4 jsbnav starts): no network port either
GCS_FORWARD_PTY_RC = """
# jsbnav --gcs: the user's ground stations, through jsbnav's forwarder, on its pseudo-terminal {device}
mavlink start -x -d {device} -b {baud} -r 4000000
"""
_WHAT = "PX4 SITL (-i N: 4560 + N, 18570 + N, ...)"


def _ports_of(n: int) -> list[tuple[int, int]]:
    return [(p, socket.SOCK_STREAM if k == "simulator_tcp" else socket.SOCK_DGRAM) for k, p in px4_ports(n).items()]


def free_instance() -> int:
    """A PX4 instance whose simulator, GCS and other ports are free now (MAV_SYS_ID = N + 1 <= 250)."""
    return process_free_instance(_ports_of, INSTANCES, _WHAT)


def claim_instance() -> InstanceClaim:
    """A free PX4 instance (:func:`free_instance`) that no other jsbnav run takes until the claim is
    released (:func:`jsbnav.autopilots.process.claim_instance`): what runs side by side use."""
    return process_claim_instance("px4", _ports_of, INSTANCES, _WHAT)


def load_px4_params(path: Path) -> tuple[tuple[str, float], ...]:
    """A PX4 parameter file: ``NAME VALUE`` per line, ``#`` comments. One line errors name the file and line."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise JsbnavError(f"{path}: cannot read the PX4 parameters: {exc.strerror}") from None
    except UnicodeError:
        raise JsbnavError(f"{path}: not a PX4 parameter file (not UTF-8 text)") from None
    params: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) != 2 or not _PARAM_NAME.fullmatch(words[0]):
            raise JsbnavError(f"{path}:{number}: expected NAME VALUE (a PX4 parameter name, up to 16 characters), got {line.strip()!r}")
        try:
            value = float(words[1])
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise JsbnavError(f"{path}:{number}: {words[0]}'s value must be a finite number, got {words[1]!r}")
        if words[0] in params:
            raise JsbnavError(f"{path}:{number}: {words[0]} is set twice")
        params[words[0]] = value
    return tuple(params.items())


def waypoint_position(start: tuple[float, float], north_m: float, east_m: float) -> tuple[float, float]:
    """A waypoint's latitude and longitude (deg) ``north_m``, ``east_m`` from ``start`` (the first
    sample's true latitude, longitude), as jsbnav uploads it to PX4 (and scores its track)."""
    lat0, lon0 = start
    return (lat0 + math.degrees(north_m / _EARTH_RADIUS_M),
            lon0 + math.degrees(east_m / (_EARTH_RADIUS_M * math.cos(math.radians(lat0)))))


@dataclass(frozen=True)
class Px4Config:
    """What the ground station does (``jsbnav px4``'s options)."""

    gcs_url: str = f"udpout:127.0.0.1:{GCS_UDP_PORT}"
    params: tuple[tuple[str, float], ...] = ()  # set over MAVLink before arming
    params_file: str | None = None  # where they came from, for the summary
    takeoff: bool = True  # Takeoff mode and arm once PX4 accepts
    ready_timeout_s: float = 120.0  # simulated s: PX4 must have taken the parameters and armed by then
    # Mission mode once the takeoff is over: waypoints (north, east) in m from the start point, at
    # mission_altitude_m above home
    waypoints_ne_m: tuple[tuple[float, float], ...] = ()
    mission_altitude_m: float = 40.0
    # A PX4 jsbnav starts (Px4Sitl): its ULog logger (a lockstep component: every frame's answer
    # waits for it) and PX4's MAVLink links beside the ground station's; both off by default
    ulog: bool = False
    gcs_link_only: bool = True


def _encode_param(value: float, param_type: int) -> float:
    """PARAM_SET's float for ``param_type``: PX4 reads the 4 bytes as the parameter's own type
    (byte-wise, MAVLink's parameter protocol; PX4 src/modules/mavlink/mavlink_parameters.cpp)."""
    import struct

    if param_type in (mavlink2.MAV_PARAM_TYPE_REAL32,):
        return float(value)
    return struct.unpack("<f", struct.pack("<i", int(round(value))))[0]


def _decode_param(value: float, param_type: int) -> float:
    import struct

    if param_type in (mavlink2.MAV_PARAM_TYPE_REAL32,):
        return float(value)
    return float(struct.unpack("<i", struct.pack("<f", value))[0])


class Px4GroundStation:
    """jsbnav as PX4's ground station on its GCS link: an output of the run, stepped every sample."""

    def __init__(self, config: Px4Config, streamer: Streamer, report: Callable[[str], None],
                 check: Callable[[], None] = lambda: None, link: Link | None = None):
        self.config = config
        self.streamer = streamer
        self.report = report
        self.check = check  # raises when the PX4 process has ended (Px4Sitl.check)
        # link: one opened before PX4 started (its pseudo-terminal, GCS_PTY_RC), else config.gcs_url's
        self.link = link if link is not None else open_link(config.gcs_url, lambda url, message: report(f"{url}: {message}"),
                                                            time.monotonic)
        self._mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self._reader = MessageReader()
        self._splitter = PacketSplitter()
        self.telemetry_s = 0.0  # wall time reading and recording PX4's messages (jsbnav.run_timing)
        self.px4_system: int | None = None
        self.armed = False
        self.custom_mode = 0
        self.landed_state = 0
        self.received: dict[str, int] = {}
        self.statustext: list[dict[str, Any]] = []
        self.acks: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.param_types: dict[str, int] = {}
        self.param_values: dict[str, float] = {}
        self._param_tries: dict[str, int] = {}
        self._param_last_s: dict[str, float] = {}
        self.params_done_at_s: float | None = None
        self.armed_at_s: float | None = None
        self.takeoff_detected_at_s: float | None = None
        self._next_heartbeat_s = 0.0
        self._intervals_sent = False
        self._next_arm_s = 0.0
        self._t = 0.0
        self._start: tuple[float, float] | None = None  # the first sample's true latitude, longitude (deg)
        self.mission_uploaded_at_s: float | None = None
        self.mission_started_at_s: float | None = None
        self.waypoints_reached: dict[int, float] = {}  # MISSION_ITEM_REACHED seq -> simulated time
        self._mission_count_last_s = -math.inf
        self._mission_tries = 0
        self._mission_refused: str | None = None  # PX4's last MISSION_ACK that was not ACCEPTED
        self._commands_sent: set[int] = set()  # PX4 sends every COMMAND_ACK on all its links: these are ours
        self._mission_mode_last_s = -math.inf
        self._mission_mode_tries = 0
        self._climbed = False

    # -- the run's output -------------------------------------------------------------------------
    def consume(self, sample: Sample) -> None:
        t = self._t = sample.truth.time_s
        if self._start is None:
            self._start = (sample.truth.latitude_deg, sample.truth.longitude_deg)
        self.check()
        self._poll(t)
        if t + 1e-9 >= self._next_heartbeat_s:  # 1 Hz of PX4's (the simulated) clock
            self._next_heartbeat_s = math.floor(t + 1e-9) + 1.0
            self._send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                                          mavlink2.MAV_STATE_ACTIVE, 3), t)
        self._check_ready(t)
        if self.px4_system is None:
            return
        if not self._intervals_sent:
            self._intervals_sent = True
            for name, hz in TELEMETRY_RATES_HZ.items():
                msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
                interval_us = -1 if hz == 0 else round(1e6 / hz)
                self._command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, t, msg_id, interval_us)
        if self.params_done_at_s is None:
            self._set_params(t)
        elif self.config.waypoints_ne_m and self.mission_uploaded_at_s is None:
            self._upload_mission(t)
        elif self.config.takeoff and not self.armed and t >= self._next_arm_s:
            self._next_arm_s = t + _ARM_RETRY_S
            # Takeoff mode first (NaN: PX4's MIS_TAKEOFF_ALT above home), then arm: PX4 starts its
            # runway takeoff when armed in Takeoff mode (PX4 commander handles MAV_CMD_NAV_TAKEOFF).
            nan = math.nan
            self._command(mavlink2.MAV_CMD_NAV_TAKEOFF, t, nan, 0, 0, nan, nan, nan, nan)
            self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, t, 1)
        if self.config.waypoints_ne_m and self.armed and self.mission_started_at_s is None and self._climbed \
                and t >= self._mission_mode_last_s + _RETRY_S:
            # climbed out: the mission, DO_SET_MODE to AUTO / MISSION (PX4 commander, px4_custom_mode.h)
            self._mission_mode_last_s = t
            self._mission_mode_tries += 1
            if self._mission_mode_tries > _PARAM_TRIES:
                said = "; ".join(x["text"] for x in self.statustext[-2:]) or "nothing"
                raise AutopilotError(f"PX4 did not switch to its mission in {_PARAM_TRIES} tries by t = {t:.1f} s; it last said: "
                                     f"{said} (its own output says why, e.g. MIS_TKO_LAND_REQ wanting a landing)")
            self._command(mavlink2.MAV_CMD_DO_SET_MODE, t, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _PX4_MAIN_AUTO,
                          _PX4_AUTO_MISSION)

    def _check_ready(self, t: float) -> None:
        """PX4 must be on the link, have taken its parameters and (with takeoff) be armed by ready_timeout_s."""
        deadline = self.config.ready_timeout_s
        if t < deadline or (self.params_done_at_s is not None and (not self.config.takeoff or self.armed_at_s is not None)):
            return
        if self.px4_system is None:
            raise AutopilotError(f"PX4 did not answer on its ground-station link {self.link.url} by t = {deadline:g} s "
                                 "(px4.ready_timeout_s): no HEARTBEAT from its autopilot")
        said = "; ".join(s["text"] for s in self.statustext[-3:]) or "nothing"
        what = "take its parameters" if self.params_done_at_s is None else "arm"
        raise AutopilotError(f"PX4 did not {what} by t = {deadline:g} s (px4.ready_timeout_s); it last said: {said}")

    def _set_params(self, t: float) -> None:
        pending = [(n, v) for n, v in self.config.params if not self._param_confirmed(n, v)]
        if not pending:
            self.params_done_at_s = t
            self._event(t, f"PX4 took {len(self.config.params)} parameter(s)")
            return
        for name, value in pending:
            if t < self._param_last_s.get(name, -math.inf) + _RETRY_S:
                continue
            tries = self._param_tries[name] = self._param_tries.get(name, 0) + 1
            if tries > _PARAM_TRIES:
                if name not in self.param_types:
                    raise AutopilotError(f"PX4 has no parameter {name} (no answer to {_PARAM_TRIES} reads; "
                                         f"from {self.config.params_file or 'the parameters given'})")
                raise AutopilotError(f"PX4 did not take {name} = {value:g} (it says {self.param_values.get(name)!r})")
            self._param_last_s[name] = t
            pid = name.encode()
            if name not in self.param_types:
                self._send(mavlink2.MAVLink_param_request_read_message(self.px4_system, 1, pid, -1), t)
            else:
                kind = self.param_types[name]
                self._send(mavlink2.MAVLink_param_set_message(self.px4_system, 1, pid, _encode_param(value, kind), kind), t)

    def mission_items(self) -> list:
        """MISSION_ITEM_INT for each waypoint: NAV_WAYPOINT at mission_altitude_m above home."""
        items = []
        for seq, (north_m, east_m) in enumerate(self.config.waypoints_ne_m):
            lat, lon = waypoint_position(self._start, north_m, east_m)
            items.append(mavlink2.MAVLink_mission_item_int_message(
                self.px4_system, 1, seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                0, 1, 0.0, 0.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), self.config.mission_altitude_m,
                mavlink2.MAV_MISSION_TYPE_MISSION))
        return items

    def _upload_mission(self, t: float) -> None:
        """MAVLink's mission protocol: MISSION_COUNT; PX4 asks for each item (MISSION_REQUEST_INT)
        and acknowledges the whole (MISSION_ACK); the count is sent again while PX4 says nothing."""
        if t >= self._mission_count_last_s + 2 * _RETRY_S:
            self._mission_tries += 1
            if self._mission_tries > _PARAM_TRIES:
                answer = f"it last answered {self._mission_refused}" if self._mission_refused else "no MISSION_ACK"
                raise AutopilotError(f"PX4 did not take the mission of {len(self.config.waypoints_ne_m)} waypoint(s) "
                                     f"({answer} after {_PARAM_TRIES} tries)")
            self._mission_count_last_s = t
            self._send(mavlink2.MAVLink_mission_count_message(self.px4_system, 1, len(self.config.waypoints_ne_m),
                                                              mavlink2.MAV_MISSION_TYPE_MISSION), t)

    def _param_confirmed(self, name: str, value: float) -> bool:
        have = self.param_values.get(name)
        return have is not None and math.isclose(have, value, rel_tol=1e-6, abs_tol=1e-6)

    def _command(self, command: int, t: float, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._commands_sent.add(command)
        self._send(mavlink2.MAVLink_command_long_message(self.px4_system, 1, command, 0, *p), t)

    def _send(self, message, t: float) -> None:
        packet = pack_message(message, self._mav)
        self.link.send(packet)
        if self.streamer.tlog is not None:
            self.streamer.tlog.write(self.streamer.encoder.unix_us(t), packet)

    # What it reads of PX4's messages; the others (ESTIMATOR_STATUS, ATTITUDE, ...) are recorded undecoded
    _READ = frozenset({"HEARTBEAT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_ITEM_REACHED",
                       "PARAM_VALUE", "STATUSTEXT", "COMMAND_ACK", "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE"})

    def _poll(self, t: float) -> None:
        """PX4's messages recorded as they came (split into packets, not decoded: jsbnav.mavlink.packets),
        and those it acts on decoded; its wall time is ``telemetry_s`` (jsbnav.run_timing)."""
        started = time.perf_counter()
        stamp = self.streamer.encoder.unix_us(t)
        budget = 1 << 18
        tlog, read, received = self.streamer.tlog, self._READ, self.received
        while budget > 0 and (data := self.link.receive()):
            budget -= len(data)
            for packet in self._splitter.split(data):
                known = message_class(packet_header(packet)[2])
                if known is None:  # what pymavlink would not decode: not logged, as before
                    continue
                kind = known.msgname
                received[kind] = received.get(kind, 0) + 1
                if tlog is not None:
                    tlog.write(stamp, packet)
                if kind in read and not (kind == "GLOBAL_POSITION_INT" and self._climbed):
                    messages, _ = self._reader.decode("px4", packet)
                    for msg in messages:
                        self._on_message(msg, t)
        self.telemetry_s += time.perf_counter() - started

    def _on_message(self, msg, t: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == mavlink2.MAV_COMP_ID_AUTOPILOT1 \
                and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID:
            if self.px4_system is None:
                self.px4_system = msg.get_srcSystem()
                self._event(t, f"PX4 (system {self.px4_system}) on the ground-station link")
            armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed and not self.armed:
                self.armed_at_s = self.armed_at_s if self.armed_at_s is not None else t
                self._event(t, "PX4 armed")
            elif self.armed and not armed:
                self._event(t, "PX4 disarmed")
            self.armed = armed
            self.custom_mode = msg.custom_mode
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF  # px4_custom_mode.h
            if armed and main == _PX4_MAIN_AUTO and sub == _PX4_AUTO_MISSION and self.mission_started_at_s is None:
                self.mission_started_at_s = t
                self._event(t, "PX4 flies the mission")
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if self.mission_uploaded_at_s is None and msg.mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
                items = self.mission_items()
                if 0 <= msg.seq < len(items):
                    self._send(items[msg.seq], t)
        elif kind == "MISSION_ACK":
            if self.mission_uploaded_at_s is None and msg.mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
                if msg.type != mavlink2.MAV_MISSION_ACCEPTED:
                    # Sent again after the retry interval: PX4 has one mission transfer at a time over all its
                    # links, and refuses another (MAV_MISSION_ERROR) while a ground station downloads its mission
                    result = mavlink2.enums["MAV_MISSION_RESULT"]
                    self._mission_refused = result[msg.type].name if msg.type in result else str(msg.type)
                    self._mission_count_last_s = t
                    return
                self.mission_uploaded_at_s = t
                self._event(t, f"PX4 took the mission of {len(self.config.waypoints_ne_m)} waypoint(s)")
        elif kind == "MISSION_ITEM_REACHED":
            if msg.seq not in self.waypoints_reached:
                self.waypoints_reached[msg.seq] = t
                self._event(t, f"PX4 reached waypoint {msg.seq}")
        elif kind == "PARAM_VALUE":
            name = text_field(msg.param_id)
            self.param_types[name] = msg.param_type
            self.param_values[name] = _decode_param(msg.param_value, msg.param_type)
        elif kind == "STATUSTEXT":
            if len(self.statustext) < 500:
                self.statustext.append({"time_s": t, "severity": msg.severity, "text": text_field(msg.text)})
        elif kind == "COMMAND_ACK":
            if msg.command in self._commands_sent and len(self.acks) < 500:
                self.acks.append({"time_s": t, "command": msg.command, "result": msg.result})
        elif kind == "GLOBAL_POSITION_INT":
            # PX4's fixed-wing Takeoff mode stays in AUTO_TAKEOFF and circles once it has climbed: the
            # takeoff is over when PX4 is within TAKEOFF_DONE_M of the mission's altitude
            if self.armed and not self._climbed and msg.relative_alt / 1000.0 >= self.config.mission_altitude_m - TAKEOFF_DONE_M:
                self._climbed = True
                self._event(t, f"PX4 climbed to {msg.relative_alt / 1000.0:.1f} m above home")
        elif kind == "EXTENDED_SYS_STATE":
            # PX4 says TAKEOFF (3) while it climbs out in Takeoff mode, IN_AIR (2) after
            airborne = (mavlink2.MAV_LANDED_STATE_IN_AIR, mavlink2.MAV_LANDED_STATE_TAKEOFF, mavlink2.MAV_LANDED_STATE_LANDING)
            if msg.landed_state in airborne and self.takeoff_detected_at_s is None:
                self.takeoff_detected_at_s = t
                self._event(t, "PX4 detected its takeoff (EXTENDED_SYS_STATE)")
            self.landed_state = msg.landed_state

    def _event(self, t: float, text: str) -> None:
        self.events.append({"time_s": t, "event": text})
        self.report(f"t = {t:.1f} s: {text}")

    def close(self) -> None:
        self.link.close()

    def summary(self) -> dict[str, Any]:
        return {"px4": {
            "gcs_url": self.config.gcs_url,
            "system_id": self.px4_system,
            "params_file": self.config.params_file,
            "params_wanted": dict(self.config.params),
            "params_read_back": {n: self.param_values.get(n) for n, _ in self.config.params},
            "params_done_at_s": self.params_done_at_s,
            "armed_at_s": self.armed_at_s,
            "takeoff_detected_at_s": self.takeoff_detected_at_s,
            "armed_at_end": self.armed,
            "waypoints_ne_m": [list(w) for w in self.config.waypoints_ne_m],
            "mission_altitude_m": self.config.mission_altitude_m,
            "mission_uploaded_at_s": self.mission_uploaded_at_s,
            "mission_started_at_s": self.mission_started_at_s,
            "waypoints_reached_at_s": {str(k): v for k, v in sorted(self.waypoints_reached.items())},
            "received": self.received,
            "events": self.events,
            "command_acks": self.acks,
            "statustext": self.statustext,
        }}


class Px4Sitl:
    """PX4's ``px4`` binary as a child of the run, in ``run_dir/px4/`` (its rootfs: parameters,
    dataman, ULog logs) with its output in ``run_dir/px4/px4.log``. A context manager: leaving the
    block stops it (SIGTERM, SIGKILL after the grace period: a hung PX4 ignores SIGTERM)."""

    def __init__(self, binary: Path, run_dir: Path, *, instance: int, romfs: Path | None = None,
                 airframe: int = DEFAULT_AIRFRAME, ulog: bool = False, gcs_link_only: bool = True, gcs_forward: bool = False,
                 extra_rc: str = "", gcs_device: str | None = None, gcs_forward_device: str | None = None):
        romfs = Path(romfs) if romfs is not None else Path(binary).resolve().parent.parent / "etc"
        if not (romfs / "init.d-posix" / "rcS").is_file():
            raise AutopilotError(f"{romfs}: no PX4 ROMFS there (init.d-posix/rcS); give it with ${PX4_ROMFS_ENV} or --px4-romfs")
        self.binary, self.romfs, self.instance, self.airframe = Path(binary), romfs, instance, airframe
        self.ulog, self.gcs_link_only, self.gcs_forward = ulog, gcs_link_only, gcs_forward
        self.ports = px4_ports(instance)
        folder = Path(run_dir).resolve() / "px4"
        self.log_path = folder / "px4.log"
        env = {"PX4_SYS_AUTOSTART": str(airframe)}
        if not ulog:
            env.update(NO_ULOG_ENV)
        if gcs_link_only or gcs_forward or extra_rc:  # jsbnav's px4-rc.mavlink: PX4's links as chosen (GCS_LINK_ONLY_RC, GCS_FORWARD_RC)
            try:
                links = ((GCS_PTY_RC.format(device=gcs_device, baud=GCS_PTY_BAUD) if gcs_device else GCS_LINK_ONLY_RC)
                         if gcs_link_only else (romfs / "init.d-posix" / "px4-rc.mavlink").read_text(encoding="utf-8"))
            except OSError as exc:
                raise AutopilotError(f"{romfs}: cannot read PX4's init.d-posix/px4-rc.mavlink: {exc.strerror}") from None
            rc_dir = folder / "rc"
            rc_dir.mkdir(parents=True, exist_ok=True)
            forward = ((GCS_FORWARD_PTY_RC.format(device=gcs_forward_device, baud=GCS_PTY_BAUD) if gcs_forward_device
                        else GCS_FORWARD_RC) if gcs_forward else "")
            (rc_dir / "px4-rc.mavlink").write_text(links + forward + extra_rc,
                                                     encoding="utf-8")
            env["PATH"] = os.pathsep.join([str(rc_dir), os.environ.get("PATH", os.defpath)])
        # px4 [-d] [-i instance] ROOTFS: -d without its interactive shell (PX4 platforms/posix/src/px4/common/main.cpp)
        # keep_host_clock: PX4's gps driver would set the host's clock from the GPS time (jsbnav --gps)
        self.process = AutopilotProcess("PX4 SITL", [self.binary, "-d", "-i", str(instance), romfs],
                                        cwd=folder / "rootfs", log_path=self.log_path, env=env, keep_host_clock=True)

    @staticmethod
    def find(given: str | Path | None) -> Path | None:
        return find_binary(given, "PX4 SITL binary")

    def check(self) -> None:
        self.process.check()

    def stop(self) -> int | None:
        return self.process.stop()

    # -- an output of the run (consume nothing; closed by fly_px4, after the run) --------------------
    consume = None

    def close(self) -> None:
        """PX4 is stopped after the run (fly_px4), not with the run's outputs."""

    def summary(self) -> dict[str, Any]:
        return {"px4_process": {
            "binary": str(self.binary), "romfs": str(self.romfs), "instance": self.instance, "airframe": self.airframe,
            "ulog": self.ulog, "gcs_link_only": self.gcs_link_only, "gcs_forward": self.gcs_forward, "ports": self.ports,
            "log": str(self.log_path),
            "pid": self.process.pid,
            "cpu_s": self.process.cpu_s(),  # PX4's CPU time up to the end of the flight
            "exit_code": self.process.process.poll()}}

    def __enter__(self) -> "Px4Sitl":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
