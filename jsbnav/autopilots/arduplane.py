"""ArduPlane SITL started, flown and stopped by jsbnav: the launcher of ``jsbnav ardupilot``.

The binary is the path given (``jsbnav ardupilot`` takes it from ``--arduplane PATH`` or
``$JSBNAV_ARDUPLANE``, read by :mod:`jsbnav.cli`; :func:`find_binary` checks it); it runs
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
  takes paths as given, each made absolute here (a missing file is an ArduPilot PANIC);
- its serial ports on loopback (``listen_address`` 127.0.0.1, the default: :func:`serial_args`):
  SITL's ``tcp:N`` server binds every interface (AP_HAL_SITL ``UARTDriver::_tcp_start_connection``
  leaves the address INADDR_ANY; the parser, ``UARTDriver::begin``, takes a port and ``wait``, no
  address), so each port jsbnav uses connects out instead, ``--serialN tcpclient:127.0.0.1:PORT``
  to jsbnav's listener on that port (``UARTDriver::_tcp_start_client``; ArduPlane 4.7 retries a
  refused connect about once a second three times, then exits: jsbnav listens before it starts),
  and the ports nobody uses are ``none`` (``Skipping port``). ``listen_address`` 0.0.0.0: SITL's
  own servers on every interface, jsbnav connecting to them, as ``sim_vehicle.py`` runs it.

The ground station (:class:`GroundStation`, an output of the run on SERIAL0, working in
ArduPilot's time) turns SERIAL0's own streams off, uploads the mission (QGC WPL 110
``.waypoints``, :func:`read_waypoints`) with the MAVLink mission protocol, sets AUTO and arms once
ArduPilot accepts it, says what it did in one line each, and then lets ArduPilot fly. jsbnav's
GPS_INPUT and ArduPilot's telemetry go over SERIAL1, the run's MAVLink output. SERIAL2 is the
user's ground stations' (``--gcs``, :mod:`.gcs_forward`): ArduPilot answers each link's requests on
that link, so theirs and jsbnav's never mix.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from ..errors import JsbnavError, UsageError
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
    "serial_args",
    "LOOPBACK",
    "NETWORK",
    "defaults_files",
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


# What MISSION_ITEM_INT carries and ArduPilot stores (common.xml; AP_Common/Location.h): frame and
# autocontinue uint8, command uint16, latitude and longitude as int32 degE7, the altitude in a 24-bit
# field of cm (LOCATION_ALT_MAX_M = 83000)
_UINT_FIELDS = {"frame": 0xFF, "command": 0xFFFF, "autocontinue": 0xFF}
LOCATION_ALT_MAX_M = 83000.0


def _check_item(path: Path, number: int, *, frame: int, command: int, params: tuple[float, ...], latitude: float,
                longitude: float, altitude: float, autocontinue: int) -> None:
    """One item's values within what MISSION_ITEM_INT and ArduPilot's Location hold; the error names
    the file, the line and the field."""
    for name, value in (("frame", frame), ("command", command), ("autocontinue", autocontinue)):
        if not 0 <= value <= _UINT_FIELDS[name]:
            raise MissionError(f"{path}:{number}: {name} must be in 0..{_UINT_FIELDS[name]}, got {value}")
    for n, value in enumerate(params, 1):
        if math.isinf(value):  # NaN is MAVLink's "unset" for a command's params; infinity is no value
            raise MissionError(f"{path}:{number}: param{n} must be finite or nan (unset), got {value}")
    for name, value, bound in (("latitude", latitude, 90.0), ("longitude", longitude, 180.0),
                               ("altitude", altitude, LOCATION_ALT_MAX_M)):
        if not (math.isfinite(value) and -bound <= value <= bound):
            raise MissionError(f"{path}:{number}: {name} must be a finite number in -{bound:g}..{bound:g}, got {value}")


def read_waypoints(path: Path) -> list[MissionItem]:
    """A QGC WPL 110 file (what Mission Planner and QGroundControl save as ``.waypoints``): a header
    line ``QGC WPL 110``, then one item a line, tab- or space-separated: index, current, frame,
    command, param1..4, latitude, longitude, altitude, autocontinue. Item 0 is home (ArduPilot sets
    its own). Errors name the file and the line."""
    if not Path(path).is_file():
        raise MissionError(f"{path}: no mission file")
    try:
        lines = Path(path).read_text(encoding="utf-8-sig").splitlines()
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
        _check_item(path, number, frame=frame, command=command, params=(p1, p2, p3, p4), latitude=lat, longitude=lon,
                    altitude=alt, autocontinue=autocontinue)
        items.append(MissionItem(frame, command, (p1, p2, p3, p4), lat, lon, alt, autocontinue))
    if len(items) < 2:
        raise MissionError(f"{path}: a mission needs home (item 0) and at least one item after it, got {len(items)} item(s)")
    return items


class Ports(NamedTuple):
    servo_udp: int  # where ArduPilot sends its servo frames (the JSON backend listens there)
    serial0_tcp: int  # the ground station's port
    serial1_tcp: int  # jsbnav's GPS_INPUT and ArduPilot's telemetry
    serial2_tcp: int  # the user's ground stations, through jsbnav's forwarder (--gcs)
    serial3_tcp: int  # GPS1 with --gps ubx|nmea: jsbnav's receiver bytes (jsbnav.autopilots.gps_port)


def ports(instance: int) -> Ports:
    """The ports of SITL instance ``instance`` (SITL_cmdline.cpp: ``-I`` adds 10 * instance)."""
    shift = 10 * instance
    return Ports(9002 + shift, 5760 + shift, 5762 + shift, 5763 + shift, 5764 + shift)


INSTANCES = 200
LOOPBACK, NETWORK = "127.0.0.1", "0.0.0.0"  # where ArduPlane's serial ports are (listen_address, --listen-address)
LISTEN_ADDRESSES = (LOOPBACK, NETWORK)  # SITL's TCP servers bind every interface or none: no other address


def unrestricted_listeners(instance: int, listen_address: str = LOOPBACK) -> tuple[tuple[str, int], ...]:
    """What ArduPlane SITL instance ``instance``, as jsbnav starts it, listens on for every interface
    (docs/autopilots.md, "What listens where"): its RC input (AP_RCProtocol_UDP::init, 4.6 and later,
    binds UDP 0.0.0.0:5501 + 10 N, with no option for the address) and its JSON physics socket (SIM_JSON: one unbound UDP
    socket that sends the servo frames, so the kernel gives it an ephemeral port on every
    interface; port 0 here); with ``listen_address`` 0.0.0.0 also its serial ports' TCP servers
    (SERIAL0..2: :func:`serial_args`). (protocol, port) pairs."""
    p = ports(instance)
    servers = (("tcp", p.serial0_tcp), ("tcp", p.serial1_tcp), ("tcp", p.serial2_tcp)) if listen_address == NETWORK else ()
    return (*servers, ("udp", RC_IN_UDP_PORT + 10 * instance), ("udp", 0))


RC_IN_UDP_PORT = 5501  # SITL's RC input (--rc-in-port; + 10 N with -I N)
_WHAT = "ArduPilot SITL (-I N: ports + 10 N)"


def _ports_of(n: int) -> list[tuple[int, int]]:
    p = ports(n)
    return [(p.servo_udp, socket.SOCK_DGRAM), (p.servo_udp + 1, socket.SOCK_DGRAM),
            *((port, socket.SOCK_STREAM) for port in (p.serial0_tcp, p.serial1_tcp, p.serial2_tcp, p.serial3_tcp))]


def free_instance(first: int | None = None, count: int = INSTANCES) -> int:
    """A SITL instance whose ports (:func:`ports`, and SIM_IN 9003 + 10 N) are free now. The search
    starts at a point that depends on this process, so that runs started together rarely try the
    same one; the servo port is then held by the JSON backend."""
    return process_free_instance(_ports_of, count, _WHAT, start=(os.getpid() % count) if first is None else first)


def claim_instance(first: int = 0, count: int = INSTANCES) -> InstanceClaim:
    """A free SITL instance (:func:`free_instance`) that no other jsbnav run takes until the claim is
    released (:func:`jsbnav.autopilots.process.claim_instance`): what runs side by side use."""
    return process_claim_instance("arduplane", _ports_of, count, _WHAT, start=first)


def serial_args(instance: int, listen_address: str = LOOPBACK, *, station: bool = True, gcs: bool = False,
                gps: bool = False) -> list[str]:
    """ArduPlane's ``--serialN`` options for the ports jsbnav uses (:func:`ports`): SERIAL0
    jsbnav's ground station (``station``: with a mission), SERIAL1 the run's MAVLink link,
    SERIAL2 the user's ground stations (``gcs``), SERIAL3 GPS1 with ``gps`` (a receiver's bytes
    instead of SITL's simulated receiver).

    ``listen_address`` 127.0.0.1: each of them connects out to jsbnav's listener on its port
    (``tcpclient:127.0.0.1:PORT``) and the ones not used are ``none``, so that ArduPlane listens on
    no TCP port at all. 0.0.0.0: SITL's TCP servers on every interface, jsbnav connecting to them
    (``tcp:0``: SERIAL0 does not wait for a ground station; SERIAL1 and 2 SITL's own ``tcp:N``;
    ``tcp:PORT``, a port over 1000 taken as it is, not shifted by the instance: AP_HAL_SITL's UARTDriver)."""
    if listen_address not in LISTEN_ADDRESSES:
        raise UsageError(f"--listen-address must be {LOOPBACK} (ArduPlane's serial ports connect to jsbnav on loopback) or "
                         f"{NETWORK} (SITL's TCP servers on every interface; it cannot bind one address), got {listen_address!r}")
    p = ports(instance)
    gps_arg = []
    if listen_address == NETWORK:
        if gps:
            gps_arg = ["--serial3", f"tcp:{p.serial3_tcp}"]
        return ["--serial0", "tcp:0", *gps_arg]
    if gps:
        gps_arg = ["--serial3", f"tcpclient:{LOOPBACK}:{p.serial3_tcp}"]
    out = lambda used, port: f"tcpclient:{LOOPBACK}:{port}" if used else "none"  # noqa: E731
    return ["--serial0", out(station, p.serial0_tcp), "--serial1", out(True, p.serial1_tcp),
            "--serial2", out(gcs, p.serial2_tcp), *gps_arg]


def arduplane_argv(binary: Path, home: str, instance: int, defaults: Sequence[Path], speedup: float,
                   serial: Sequence[str] = ("--serial0", "tcp:0")) -> list[str]:
    """ArduPlane SITL's command line (module docstring), its serial ports ``serial`` (:func:`serial_args`)."""
    return [str(binary), "--model", "JSON:127.0.0.1", *serial, "--home", home,
            "--speedup", f"{speedup:g}", "--defaults", ",".join(str(Path(d).resolve()) for d in defaults),
            "-w", "-I", str(instance)]


def defaults_files(listed: str, source: str = "--defaults") -> list[Path]:
    """ArduPilot defaults files, comma-separated in ``listed``; one that is not there is an
    :class:`AutopilotError` naming it and ``source``, where the list came from."""
    defaults = [Path(p).expanduser() for p in listed.split(",") if p.strip()]
    for path in defaults:
        if not path.is_file():
            raise AutopilotError(f"{path}: no ArduPilot defaults file there (from {source})")
    return defaults


@dataclass(frozen=True)
class ArduPlaneConfig:
    binary: Path
    defaults: tuple[Path, ...]  # ArduPilot's own defaults first (optional), the aircraft's ardupilot.parm last
    mission: tuple[MissionItem, ...] = ()  # empty: no upload, no arming (fly it from a ground station)
    speedup: float = 100.0  # SIM_SPEEDUP: how much faster than real time ArduPilot may run
    boot_timeout_s: float = 120.0  # simulated seconds for ArduPilot to take the mission and arm in AUTO
    gps: str | None = None  # --gps ubx|nmea: its own GPS driver on SERIAL3 (jsbnav.autopilots.gps_port); None: GPS_INPUT
    listen_address: str = LOOPBACK  # its serial ports: connecting to jsbnav on loopback, or SITL's servers on 0.0.0.0 (serial_args)
    gcs: bool = False  # --gcs: SERIAL2 is the user's ground stations' (jsbnav.autopilots.gcs_forward)

    @staticmethod
    def resolve(given_binary: str | Path | None, given_defaults: str | None, aircraft_parm: Path | None,
                mission: Path | None, speedup: float | None) -> "ArduPlaneConfig | None":
        """From what the caller gives (the command line: options, or their environment variables
        as :mod:`jsbnav.cli` reads them); None when no binary is given."""
        binary = find_binary(given_binary, "ArduPlane SITL binary")
        if binary is None:
            if mission is not None:
                raise UsageError(f"--mission needs the ArduPlane binary jsbnav starts: give --arduplane PATH or set ${ARDUPLANE_ENV}")
            return None
        defaults = defaults_files(given_defaults or "")
        if aircraft_parm is not None:
            defaults.append(aircraft_parm)
        if not defaults:
            raise AutopilotError("no ArduPilot parameters to start with: the aircraft has no ardupilot.parm; give --defaults FILE")
        if speedup is not None and not speedup > 0:
            raise UsageError(f"--speedup must be > 0, got {speedup!r}")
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
        # With a mission, jsbnav's ground station: an output of the run (fly_ardupilot adds it), opened at its first sample
        self.station = GroundStation(self.ports.serial0_tcp, config.mission, report, config.boot_timeout_s,
                                     listen=config.listen_address == LOOPBACK) if config.mission else None

    def start(self, home: str) -> None:
        from .arduplane_telemetry import write_telemetry_files

        defaults, gps_port = self.config.defaults, None
        if self.config.gps is not None:  # its own driver: the last defaults file copied with the protocol's parameters after its own
            from .gps_port import write_ardupilot_parameters

            defaults = (*defaults[:-1], write_ardupilot_parameters(self.config.gps, self.run_dir / SCRATCH_DIR, defaults[-1]))
            gps_port = self.ports.serial3_tcp
        # SERIAL1's telemetry: the messages jsbnav reads, at its rates (jsbnav.autopilots.arduplane_telemetry); loaded
        # last, it names MAV2_* parameters, so it does not bring back SITL's 1 Hz streams (gps_port.write_ardupilot_parameters)
        defaults = (*defaults, write_telemetry_files(self.run_dir / SCRATCH_DIR))
        if self.station is not None:
            self.station.open()  # listening before ArduPlane connects to it (on loopback)
        serial = serial_args(self.instance, self.config.listen_address, station=self.station is not None,
                             gcs=self.config.gcs, gps=gps_port is not None)
        argv = arduplane_argv(self.config.binary, home, self.instance, defaults, self.config.speedup, serial)
        self.process = AutopilotProcess("ArduPlane SITL", argv, cwd=self.run_dir / SCRATCH_DIR, log_path=self.run_dir / LOG_FILE)
        loopback = self.config.listen_address == LOOPBACK
        used = [f"SERIAL{n} tcp:{port}" for n, port, on in (
            (0, self.ports.serial0_tcp, self.station is not None or not loopback), (1, self.ports.serial1_tcp, True),
            (2, self.ports.serial2_tcp, self.config.gcs)) if on]
        self._report(f"started {self.config.binary.name} (pid {self.process.pid}, -I {self.instance}: servo frames to udp "
                     f"127.0.0.1:{self.ports.servo_udp}, serial ports "
                     f"{'connecting to jsbnav on' if loopback else 'listening on'} {self.config.listen_address}: "
                     + ", ".join(used)
                     + (f", GPS1 ({self.config.gps}) on SERIAL3 tcp:{gps_port}" if gps_port is not None else "") + ") "
                     f"in {self.run_dir / SCRATCH_DIR}, its output in {self.run_dir / LOG_FILE}")

    def check(self) -> None:
        """An :class:`AutopilotError` when ArduPlane has ended by itself."""
        if self.process is not None:
            self.process.check()

    STOP_GRACE_S = 1.0  # ArduPlane ignores SIGTERM while it waits for a frame: do not wait long for it

    def stop(self) -> None:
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


class GroundStation:
    """jsbnav's ground station on SERIAL0: mission upload, AUTO, arming; then it lets go.

    An output of the run (:mod:`jsbnav.pipeline`), stepped at every receiver sample, so everything
    it does is in ArduPilot's time, which is the flight's (the lockstep): it connects (retried
    every second of flight time), is answered, retries and times out in simulated seconds, and
    ArduPilot arms at the same point of its flight however fast the machine runs the lockstep. (As
    a thread on the wall clock, its retries of a wall second came 30-70 s of flight apart at
    30-70x real time, and the arming with them.)

    The sequence: the first HEARTBEAT of ArduPilot's autopilot gives its system; SERIAL0's own
    streams are turned off (the run's link, SERIAL1, has them); the mission goes up with the MAVLink
    mission protocol, its MISSION_COUNT sent again after ``COUNT_RETRY_S`` without a request, the
    whole sent again at the next HEARTBEAT when ArduPilot refuses it (right after boot it answers
    "no space" until its storage is up); then AUTO and the arming are asked for at once and again
    with each HEARTBEAT (1 Hz of ArduPilot's clock) until a HEARTBEAT says armed in AUTO. What it
    cannot do by ``timeout_s`` of simulated time is an :class:`AutopilotError`, one line, with what
    ArduPilot last said against arming.
    """

    COUNT_RETRY_S = 2.0  # simulated: MISSION_COUNT again when ArduPilot has not asked for an item

    def __init__(self, port: int, mission: Sequence[MissionItem], report: Callable[[str], None], timeout_s: float, *,
                 listen: bool = False):
        from pymavlink.dialects.v20 import ardupilotmega as dialect

        from ..mavlink.stream import MessageReader

        self._dialect = dialect
        # listen: ArduPlane's SERIAL0 connects to it (serial_args, on loopback), so it is opened before ArduPlane starts
        self.url = f"tcpin:127.0.0.1:{port}" if listen else f"tcp:127.0.0.1:{port}"
        self.mission = list(mission)
        self._report = report
        self.timeout_s = timeout_s
        self.events: list[dict[str, Any]] = []
        self.link = None  # opened at the first sample: ArduPlane has been started by then
        self._out: list[bytes] = []

        class _Collect:  # pymavlink's MAVLink writes each packet here; the link sends them
            write = self._out.append

        self._mav = dialect.MAVLink(_Collect(), srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self._reader = MessageReader()  # robust: what is not MAVLink is skipped
        self._t = 0.0
        self._target: tuple[int, int] | None = None  # ArduPilot's autopilot (system, component)
        self._beat = False  # a HEARTBEAT of ArduPilot's since the last sample
        self._mode = -1  # its custom_mode, from its last HEARTBEAT
        self._uploaded = False
        self._count_sent_s: float | None = None  # when MISSION_COUNT last went out (None: the upload is not under way)
        self._upload_refused: str | None = None  # ArduPilot's last MISSION_ACK that was not ACCEPTED
        self._count_again = False  # it was refused: MISSION_COUNT again at the next HEARTBEAT
        self._arm_refusal: str | None = None  # its last PreArm / Arm text
        self._asked = False  # AUTO or the arming asked for at least once
        self.done = False

    # -- the run's output ---------------------------------------------------------------------------
    def open(self) -> None:
        """Open its link (at the first sample, or before ArduPlane starts when it connects to it)."""
        if self.link is None:
            from ..mavlink.link import open_link

            self.link = open_link(self.url, lambda url, message: None, lambda: self._t, "s of flight time")

    def consume(self, sample) -> None:
        if self.done:
            return
        t = self._t = sample.truth.time_s
        self.open()
        self._beat = False
        self._read()
        if self.done:
            return
        if t > self.timeout_s:
            raise AutopilotError(self._late())
        if self._target is None:
            return
        if not self._uploaded:
            if self._count_sent_s is None or (self._count_again and self._beat) \
                    or t >= self._count_sent_s + self.COUNT_RETRY_S:
                self._count_again = False
                self._count_sent_s = t
                self._mav.mission_count_send(*self._target, len(self.mission), self._dialect.MAV_MISSION_TYPE_MISSION)
        elif not self._asked or self._beat:
            self._asked = True
            d = self._dialect
            if self._mode != PLANE_MODE_AUTO:
                self._mav.command_long_send(*self._target, d.MAV_CMD_DO_SET_MODE, 0, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                            PLANE_MODE_AUTO, 0, 0, 0, 0, 0)
            else:
                self._mav.command_long_send(*self._target, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        self._flush()

    def close(self) -> None:
        link, self.link = self.link, None
        if link is not None:
            link.close()

    def summary(self) -> dict[str, Any]:
        return {}  # its events are in the launcher's part of the summary (driver.arduplane.ground_station)

    # -- what ArduPilot says --------------------------------------------------------------------------
    def _read(self) -> None:
        budget = 1 << 18  # bytes a sample: SERIAL0 carries little once its streams are off
        while budget > 0 and (data := self.link.receive()):
            budget -= len(data)
            for msg in self._reader.decode(None, data)[0]:
                self._on_message(msg)
                if self.done:
                    return

    def _on_message(self, msg) -> None:
        d = self._dialect
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.autopilot == d.MAV_AUTOPILOT_ARDUPILOTMEGA:
            if self._target is None:
                self._target = (msg.get_srcSystem(), msg.get_srcComponent())
                # this port's streams off: the run's link has them
                self._mav.request_data_stream_send(*self._target, d.MAV_DATA_STREAM_ALL, 0, 0)
            if (msg.get_srcSystem(), msg.get_srcComponent()) != self._target:
                return
            self._beat = True
            self._mode = msg.custom_mode
            if msg.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED and self._mode == PLANE_MODE_AUTO and self._uploaded:
                self._say("armed in AUTO: ArduPilot flies the mission")
                self.done = True  # it lets go: SERIAL0 is free for another ground station (over SITL's own server)
                self.close()  # (ArduPlane 4.7's tcpclient SERIAL0 says "Closed connection" and flies on, not reconnecting)
        elif kind == "STATUSTEXT" and msg.text.startswith(("PreArm", "Arm")):
            self._arm_refusal = msg.text  # why it does not arm yet: said if it never does
        elif self._target is None or self._uploaded or self._count_sent_s is None:
            return
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.mission_type == d.MAV_MISSION_TYPE_MISSION:
            if not 0 <= msg.seq < len(self.mission):
                raise AutopilotError(f"{self._where()}: ArduPilot asked for mission item {msg.seq} of {len(self.mission)}")
            item = self.mission[msg.seq]
            self._count_sent_s = self._t  # ArduPilot is asking: no MISSION_COUNT again while it does
            self._mav.mission_item_int_send(*self._target, msg.seq, item.frame, item.command, 0, item.autocontinue,
                                            *item.params, round(item.latitude_deg * 1e7), round(item.longitude_deg * 1e7),
                                            item.altitude_m, d.MAV_MISSION_TYPE_MISSION)
        elif kind == "MISSION_ACK" and msg.mission_type == d.MAV_MISSION_TYPE_MISSION:
            if msg.type == d.MAV_MISSION_ACCEPTED:
                self._uploaded = True
                self._say(f"uploaded the mission ({len(self.mission)} items)")
            else:
                result = d.enums["MAV_MISSION_RESULT"]
                self._upload_refused = result[msg.type].name if msg.type in result else str(msg.type)
                self._count_again = True

    # -- helpers --------------------------------------------------------------------------------------
    def _flush(self) -> None:
        if self._out:
            self.link.send(b"".join(self._out))
            self._out.clear()

    def _say(self, text: str) -> None:
        self.events.append({"time_s": self._t, "event": text})  # simulated, as the run's
        self._report(f"t = {self._t:.1f} s: ground station: {text}")  # as PX4's ground station says it

    def _where(self) -> str:
        return f"jsbnav's ground station on {self.url}"

    def _late(self) -> str:
        if self._target is None:
            what = "hear ArduPilot (no HEARTBEAT on SERIAL0)"
        elif not self._uploaded:
            what = "upload the mission" + (f" (ArduPilot answers {self._upload_refused})" if self._upload_refused else "")
        else:
            what = "arm in AUTO"
        why = f" (ArduPilot's last word: {self._arm_refusal!r})" if self._arm_refusal and self._uploaded else ""
        return f"{self._where()}: could not {what} by t = {self.timeout_s:g} s of flight time{why}"
