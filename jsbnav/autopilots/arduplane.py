"""ArduPlane SITL started, flown and stopped by jsbnav: the launcher of ``jsbnav ardupilot``.

The binary comes from ``--arduplane PATH`` or ``$JSBNAV_ARDUPLANE`` (:func:`find_binary`); it runs
in ``arduplane/`` of the run folder (its eeprom.bin, terrain/ and dataflash logs/ stay there), its
output in ``arduplane.log``, through :class:`~jsbnav.autopilots.process.AutopilotProcess`.

Its command line (ArduPilot's ``libraries/AP_HAL_SITL/SITL_cmdline.cpp``)::

    arduplane --model JSON:127.0.0.1 --serial0 tcp:0 --home LAT,LON,ALT,HDG --speedup S -w -I N
              --defaults [$JSBNAV_ARDUPILOT_DEFAULTS,]aircraft_configs/NAME/ardupilot.parm

- ``-I N`` adds 10 N to every port: servo frames to UDP 9002 + 10 N, SERIAL0 on TCP 5760 + 10 N,
  SERIAL1 on 5762 + 10 N, SERIAL2 on 5763 + 10 N (:func:`ports`); jsbnav picks an N whose ports
  are free (:func:`free_instance`), so runs never collide;
- ``--serial0 tcp:0``: SERIAL0 does not wait for a ground station before the vehicle runs (without
  it SITL prints "Waiting for connection" and sends no frame); jsbnav's ground station connects there;
- ``-w`` wipes the stored parameters, so the defaults files are what it flies with; ``--defaults``
  takes paths as given, each made absolute here (a missing file is an ArduPilot PANIC).

The ground station (:class:`GroundStation`, a thread on SERIAL0) turns SERIAL0's own streams off,
uploads the mission (QGC WPL 110 ``.waypoints``, :func:`read_waypoints`) with the MAVLink mission
protocol, sets AUTO and arms once ArduPilot accepts it, says what it did in one line each, and
then lets ArduPilot fly. jsbnav's GPS_INPUT and ArduPilot's telemetry go over SERIAL1, the run's
MAVLink output.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from ..errors import JsbnavError
from .process import AutopilotError, AutopilotProcess, InstanceClaim, find_binary
from .process import claim_instance as process_claim_instance
from .process import free_instance as process_free_instance

__all__ = [
    "ARDUPLANE_ENV",
    "DEFAULTS_ENV",
    "MissionItem",
    "MissionError",
    "read_waypoints",
    "Ports",
    "ports",
    "free_instance",
    "claim_instance",
    "arduplane_argv",
    "ArduPlaneConfig",
    "ArduPlaneLauncher",
    "GroundStation",
]

ARDUPLANE_ENV = "JSBNAV_ARDUPLANE"
DEFAULTS_ENV = "JSBNAV_ARDUPILOT_DEFAULTS"
SCRATCH_DIR = "arduplane"
LOG_FILE = "arduplane.log"
PLANE_MODE_AUTO = 10  # ArduPlane's Mode::Number::AUTO (ArduPlane/mode.h)
GCS_SYSTEM_ID = 255  # a ground station's system id
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER


class MissionError(JsbnavError):
    """A mission file that cannot be read, or a mission ArduPilot did not take."""


class MissionItem(NamedTuple):
    """One MISSION_ITEM_INT: MAV_CMD ``command`` in MAV_FRAME ``frame``; degrees and metres."""

    frame: int
    command: int
    params: tuple[float, float, float, float]
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    autocontinue: int


def read_waypoints(path: Path) -> list[MissionItem]:
    """A QGC WPL 110 file (what Mission Planner and QGroundControl save as ``.waypoints``): a header
    line ``QGC WPL 110``, then one item a line, tab- or space-separated: index, current, frame,
    command, param1..4, latitude, longitude, altitude, autocontinue. Item 0 is home (ArduPilot sets
    its own). Errors name the file and the line."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeError) as exc:
        raise MissionError(f"{path}: cannot read the mission: {getattr(exc, 'strerror', None) or exc}") from None
    if not lines or lines[0].split()[:3] != ["QGC", "WPL", "110"]:
        raise MissionError(f"{path}: not a QGC WPL 110 mission (its first line must be 'QGC WPL 110')")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != 12:
            raise MissionError(f"{path}:{number}: expected 12 fields (index current frame command p1 p2 p3 p4 lat lon alt "
                               f"autocontinue), got {len(fields)}")
        try:
            index, _, frame, command = (int(f) for f in fields[:4])
            p1, p2, p3, p4, lat, lon, alt = (float(f) for f in fields[4:11])
            autocontinue = int(fields[11])
        except ValueError:
            raise MissionError(f"{path}:{number}: a field that is not a number: {line.strip()!r}") from None
        if index != len(items):
            raise MissionError(f"{path}:{number}: item index {index}, expected {len(items)} (items are numbered from 0)")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise MissionError(f"{path}:{number}: latitude {lat} / longitude {lon} out of range")
        items.append(MissionItem(frame, command, (p1, p2, p3, p4), lat, lon, alt, autocontinue))
    if len(items) < 2:
        raise MissionError(f"{path}: a mission needs home (item 0) and at least one item after it, got {len(items)} item(s)")
    return items


class Ports(NamedTuple):
    servo_udp: int  # where ArduPilot sends its servo frames (the JSON backend listens there)
    serial0_tcp: int  # the ground station's port
    serial1_tcp: int  # jsbnav's GPS_INPUT and ArduPilot's telemetry
    serial2_tcp: int


def ports(instance: int) -> Ports:
    """The ports of SITL instance ``instance`` (SITL_cmdline.cpp: ``-I`` adds 10 * instance)."""
    shift = 10 * instance
    return Ports(9002 + shift, 5760 + shift, 5762 + shift, 5763 + shift)


INSTANCES = 200
_WHAT = "ArduPilot SITL (-I N: ports + 10 N)"


def _ports_of(n: int) -> list[tuple[int, int]]:
    p = ports(n)
    return [(p.servo_udp, socket.SOCK_DGRAM), (p.servo_udp + 1, socket.SOCK_DGRAM),
            *((port, socket.SOCK_STREAM) for port in (p.serial0_tcp, p.serial1_tcp, p.serial2_tcp))]


def free_instance(first: int | None = None, count: int = INSTANCES) -> int:
    """A SITL instance whose ports (:func:`ports`, and SIM_IN 9003 + 10 N) are free now. The search
    starts at a point that depends on this process, so that runs started together rarely try the
    same one; the servo port is then held by the JSON backend."""
    return process_free_instance(_ports_of, count, _WHAT, start=(os.getpid() % count) if first is None else first)


def claim_instance(first: int = 0, count: int = INSTANCES) -> InstanceClaim:
    """A free SITL instance (:func:`free_instance`) that no other jsbnav run takes until the claim is
    released (:func:`jsbnav.autopilots.process.claim_instance`): what runs side by side use."""
    return process_claim_instance("arduplane", _ports_of, count, _WHAT, start=first)


def arduplane_argv(binary: Path, home: str, instance: int, defaults: Sequence[Path], speedup: float) -> list[str]:
    """ArduPlane SITL's command line (module docstring)."""
    return [str(binary), "--model", "JSON:127.0.0.1", "--serial0", "tcp:0", "--home", home,
            "--speedup", f"{speedup:g}", "--defaults", ",".join(str(Path(d).resolve()) for d in defaults),
            "-w", "-I", str(instance)]


@dataclass(frozen=True)
class ArduPlaneConfig:
    binary: Path
    defaults: tuple[Path, ...]  # ArduPilot's own defaults first (optional), the aircraft's ardupilot.parm last
    mission: tuple[MissionItem, ...] = ()  # empty: no upload, no arming (fly it from a ground station)
    speedup: float = 100.0  # SIM_SPEEDUP: how much faster than real time ArduPilot may run
    boot_timeout_s: float = 120.0  # wall seconds for ArduPilot to accept the mission and arm

    @staticmethod
    def resolve(given_binary: str | Path | None, given_defaults: str | None, aircraft_parm: Path | None,
                mission: Path | None, speedup: float | None) -> "ArduPlaneConfig | None":
        """From the command line and the environment; None when no binary is named anywhere."""
        binary = find_binary(given_binary, ARDUPLANE_ENV, "ArduPlane SITL binary")
        if binary is None:
            if mission is not None:
                raise AutopilotError(f"--mission needs the ArduPlane binary jsbnav starts: give --arduplane PATH or set ${ARDUPLANE_ENV}")
            return None
        source = "--defaults" if given_defaults else f"${DEFAULTS_ENV}"
        listed = given_defaults if given_defaults else os.environ.get(DEFAULTS_ENV, "")
        defaults = [Path(p).expanduser() for p in listed.split(",") if p.strip()]
        for path in defaults:
            if not path.is_file():
                raise AutopilotError(f"{path}: no ArduPilot defaults file there (from {source})")
        if aircraft_parm is not None:
            defaults.append(aircraft_parm)
        if not defaults:
            raise AutopilotError("no ArduPilot parameters to start with: the aircraft has no ardupilot.parm; give --defaults FILE")
        if speedup is not None and not speedup > 0:
            raise AutopilotError(f"--speedup must be > 0, got {speedup!r}")
        return ArduPlaneConfig(binary, tuple(p.resolve() for p in defaults),
                               tuple(read_waypoints(mission)) if mission is not None else (),
                               100.0 if speedup is None else speedup)


class ArduPlaneLauncher:
    """Starts ArduPlane when the flight's start point is known, watches it, always stops it."""

    def __init__(self, config: ArduPlaneConfig, run_dir: Path, instance: int, report: Callable[[str], None]):
        self.config = config
        self.run_dir = run_dir
        self.instance = instance
        self.ports = ports(instance)
        self._report = report
        self.process: AutopilotProcess | None = None
        self.station: GroundStation | None = None

    def start(self, home: str) -> None:
        argv = arduplane_argv(self.config.binary, home, self.instance, self.config.defaults, self.config.speedup)
        self.process = AutopilotProcess("ArduPlane SITL", argv, cwd=self.run_dir / SCRATCH_DIR, log_path=self.run_dir / LOG_FILE)
        self._report(f"started {self.config.binary.name} (pid {self.process.pid}, -I {self.instance}: servo frames to udp "
                     f"127.0.0.1:{self.ports.servo_udp}, SERIAL0 tcp:{self.ports.serial0_tcp}, SERIAL1 tcp:{self.ports.serial1_tcp}) "
                     f"in {self.run_dir / SCRATCH_DIR}, its output in {self.run_dir / LOG_FILE}")
        if self.config.mission:
            self.station = GroundStation(self.ports.serial0_tcp, self.config.mission, self._report, self.config.boot_timeout_s)
            self.station.start()

    def check(self) -> None:
        """An :class:`AutopilotError` when ArduPlane has ended by itself, or the ground station failed."""
        if self.process is not None:
            self.process.check()
        if self.station is not None and self.station.error is not None:
            raise AutopilotError(self.station.error)

    STOP_GRACE_S = 1.0  # ArduPlane ignores SIGTERM while it waits for a frame: do not wait long for it

    def stop(self) -> None:
        try:
            if self.station is not None:
                self.station.stop()
        finally:  # whatever the ground station does, ArduPlane does not outlive the run
            if self.process is not None and not self.process.stopping:
                self.process.stop(self.STOP_GRACE_S)

    def summary(self) -> dict[str, Any]:
        logs = sorted(str(p.relative_to(self.run_dir)) for p in (self.run_dir / SCRATCH_DIR / "logs").glob("*.BIN")) \
            if (self.run_dir / SCRATCH_DIR / "logs").is_dir() else []
        return {
            "binary": str(self.config.binary),
            "argv": self.process.argv if self.process else None,
            "instance": self.instance,
            "exit_code": self.process.process.poll() if self.process else None,
            "output": LOG_FILE,
            "dataflash_logs": logs,
            "mission_items": len(self.config.mission),
            "ground_station": self.station.events if self.station else [],
        }


class GroundStation(threading.Thread):
    """jsbnav's ground station on SERIAL0: mission upload, AUTO, arming; then it lets go.

    It runs beside the lockstep (ArduPilot's time moves only while jsbnav answers frames), so its
    waits are on the wall clock with ``timeout_s`` overall; but AUTO and the arming are asked for
    again with each of ArduPilot's HEARTBEATs (1 Hz of its clock), so that ArduPilot arms as soon
    after its pre-arm checks pass in its own time however fast the lockstep runs (asked once a
    wall second, the arming came 15-30 s of flight later at 15-30x real time). Failing is
    :attr:`error`, one line.
    """

    RETRY_S = 1.0

    def __init__(self, port: int, mission: Sequence[MissionItem], report: Callable[[str], None], timeout_s: float):
        super().__init__(name="jsbnav-ground-station", daemon=True)
        from pymavlink.dialects.v20 import ardupilotmega as dialect

        self._dialect = dialect
        self.port = port
        self.mission = list(mission)
        self._report = report
        self.timeout_s = timeout_s
        self.error: str | None = None
        self.events: list[dict[str, Any]] = []
        self._stopping = threading.Event()
        self._sock: socket.socket | None = None
        self._mav = None
        self._deadline = 0.0
        self._refusal: str | None = None
        self._t0 = time.monotonic()

    def stop(self) -> None:
        self._stopping.set()
        self.join(timeout=5.0)

    def _say(self, text: str) -> None:
        self.events.append({"wall_s": time.monotonic() - self._t0, "event": text})  # since the station started
        self._report(f"ground station: {text}")

    # -- transport ------------------------------------------------------------------------------
    def _connect(self) -> None:
        while not self._stopping.is_set():
            try:
                self._sock = socket.create_connection(("127.0.0.1", self.port), timeout=1.0)
                break
            except OSError:
                self._check_deadline("connect to ArduPilot's SERIAL0")
                time.sleep(0.2)
        if self._sock is None:  # stopped (the run ended, Ctrl-C) before ArduPilot took the connection
            raise _Stopped
        self._sock.settimeout(0.2)

        class _Writer:
            def __init__(self, sock):
                self.write = sock.sendall

        self._mav = self._dialect.MAVLink(_Writer(self._sock), srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self._mav.robust_parsing = True

    def _messages(self):
        """Messages received until the stop or the deadline, as they come."""
        while not self._stopping.is_set():
            self._check_deadline("finish")
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                yield None
                continue
            if not data:
                raise AutopilotError("ArduPilot closed its SERIAL0 connection")
            for msg in self._mav.parse_buffer(data) or []:
                yield msg
        raise _Stopped

    def _check_deadline(self, what: str) -> None:
        if time.monotonic() > self._deadline:
            why = f" (ArduPilot's last word: {self._refusal!r})" if self._refusal else ""
            raise AutopilotError(f"could not {what} within {self.timeout_s:g} s of wall time{why}")

    # -- the sequence -----------------------------------------------------------------------------
    def run(self) -> None:
        self._t0 = time.monotonic()
        self._deadline = self._t0 + self.timeout_s
        try:
            self._connect()
            self._sequence()
        except _Stopped:
            pass
        except (AutopilotError, OSError) as exc:
            self.error = f"jsbnav's ground station on tcp:127.0.0.1:{self.port}: {getattr(exc, 'strerror', None) or exc}"
        finally:
            if self._sock is not None:
                self._sock.close()

    def _sequence(self) -> None:
        d = self._dialect
        msgs = self._messages()
        for msg in msgs:  # a HEARTBEAT from the autopilot
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.autopilot == d.MAV_AUTOPILOT_ARDUPILOTMEGA:
                target = (msg.get_srcSystem(), msg.get_srcComponent())
                break
        self._mav.request_data_stream_send(*target, d.MAV_DATA_STREAM_ALL, 0, 0)  # this port's streams off: the run's link has them
        while True:  # right after boot ArduPilot may answer "no space" until its storage is up: try again
            result = self._upload(target, msgs)
            if result == d.MAV_MISSION_ACCEPTED:
                break
            name = d.enums["MAV_MISSION_RESULT"][result].name if result in d.enums["MAV_MISSION_RESULT"] else str(result)
            self._check_deadline(f"upload the mission (ArduPilot answers {name})")
            time.sleep(self.RETRY_S)
        self._say(f"uploaded the mission ({len(self.mission)} items)")
        # AUTO, then arm, retried until ArduPilot accepts (its pre-arm checks pass once EKF3 uses the GPS):
        # at once, then at each HEARTBEAT of ArduPilot's (its clock), or after RETRY_S of wall time without one.
        armed_mode = False
        next_try = 0.0
        for msg in msgs:
            self._check_deadline("arm in AUTO")
            now = time.monotonic()
            if msg is not None and msg.get_type() == "STATUSTEXT" and msg.text.startswith(("PreArm", "Arm")):
                self._refusal = msg.text  # why it does not arm yet: said if it never does
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == target[1]:
                armed = bool(msg.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
                if armed and msg.custom_mode == PLANE_MODE_AUTO:
                    self._say("armed in AUTO: ArduPilot flies the mission")
                    return
                armed_mode = msg.custom_mode == PLANE_MODE_AUTO
                next_try = now  # a second of ArduPilot's: ask again
            if now >= next_try:
                next_try = now + self.RETRY_S
                if not armed_mode:
                    self._mav.command_long_send(*target, d.MAV_CMD_DO_SET_MODE, 0, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                PLANE_MODE_AUTO, 0, 0, 0, 0, 0)
                else:
                    self._mav.command_long_send(*target, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)

    def _upload(self, target: tuple[int, int], msgs) -> int:
        """The MAVLink mission protocol: MISSION_COUNT, each MISSION_REQUEST(_INT) answered with a
        MISSION_ITEM_INT, MISSION_ACK at the end; returns its MAV_MISSION_RESULT."""
        d = self._dialect
        count = len(self.mission)
        self._mav.mission_count_send(*target, count, d.MAV_MISSION_TYPE_MISSION)
        last_send = time.monotonic()
        for msg in msgs:
            if msg is None:
                if time.monotonic() - last_send > 2.0:  # ArduPilot did not ask: say it again
                    self._mav.mission_count_send(*target, count, d.MAV_MISSION_TYPE_MISSION)
                    last_send = time.monotonic()
                continue
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.mission_type == d.MAV_MISSION_TYPE_MISSION:
                if not 0 <= msg.seq < count:
                    raise AutopilotError(f"ArduPilot asked for mission item {msg.seq} of {count}")
                item = self.mission[msg.seq]
                self._mav.mission_item_int_send(*target, msg.seq, item.frame, item.command, 0, item.autocontinue, *item.params,
                                                round(item.latitude_deg * 1e7), round(item.longitude_deg * 1e7),
                                                item.altitude_m, d.MAV_MISSION_TYPE_MISSION)
                last_send = time.monotonic()
            elif kind == "MISSION_ACK" and msg.mission_type == d.MAV_MISSION_TYPE_MISSION:
                return msg.type


class _Stopped(Exception):
    """The run has ended: the ground station stops where it is."""
