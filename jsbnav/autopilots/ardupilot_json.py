"""ArduPilot's JSON SITL physics backend: JSBSim is the world an ArduPilot SITL binary flies in.

ArduPilot started with ``--model JSON:HOST`` sends its servo outputs to UDP port 9002 of HOST once
per physics frame and waits for the state of the world in reply (lockstep). The protocol, as
ArduPilot's ``libraries/SITL/examples/JSON/readme.md`` and ``libraries/SITL/SIM_JSON.{h,cpp}``
define it:

Servo packet, little-endian, no padding (SIM_JSON.h ``servo_packet_16`` / ``servo_packet_32``)::

    uint16 magic        18458 with 16 channels; 29569 with 32 (SERVO_32_ENABLE = 1)
    uint16 frame_rate   Hz: the time step ArduPilot asks for
    uint32 frame_count  +1 per frame; from 0 again when ArduPilot restarts
    uint16 pwm[16|32]   microseconds; 0 for an output ArduPilot does not drive

Reply: one JSON object between two newlines, ``\\n{...}\\n``. SIM_JSON turns every newline into a
NUL and parses the text between the last two NULs, so the leading newline lets the first reply
parse too. Its parser finds each key with ``strstr`` and reads the value right after ``"key":``:
so the JSON is compact (no space after a colon), no key name is part of another, and it is strict
(no NaN or Infinity). Keys and units (readme; SIM_JSON.h ``keytable``):

    ``timestamp``       s, physics time: JSBSim's clock since the flight (re)started
    ``imu.gyro``        rad/s, body axes (x forward, y right, z down): JSBSim's p, q, r
    ``imu.accel_body``  m/s^2, body axes, specific force: what an accelerometer reads, about
                        (0, 0, -9.81) in level flight (SIM_JSON's examples subtract g this way)
    ``position``        m, north, east, down from the start point (:func:`ned_from_origin`)
    ``velocity``        m/s, north, east, down
    ``attitude``        rad, roll, pitch, yaw (yaw from true north)
    ``airspeed``        m/s, equivalent airspeed sqrt(2 qbar / 1.225): what ArduPilot's SITL
                        pitot reads (:func:`equivalent_airspeed_mps`)
    ``latitude``, ``longitude`` (deg, WGS-84), ``altitude`` (m, MSL): newer SIM_JSON takes its
                        location, and its home when none is set, from these; older ones (4.7-dev of 2025-10) ignore them

SIM_JSON advances ArduPilot's clock by the difference of two timestamps, so the flight's time is
ArduPilot's time: GPS_INPUT streamed from the same flight (:mod:`jsbnav.mavlink.stream`) is on its clock.
That holds until ArduPilot restarts: then the flight goes back to its initial conditions and the
JSON timestamps start again from 0, while the samples and GPS_INPUT keep the run's time, which is
ahead of the new ArduPilot's by the run time before the restart.

Lockstep policy (:class:`FrameClock`). A frame asks for 1 / frame_rate seconds; the flight moves in
whole FDM steps. After the frames since the flight (re)started it has made round(sum of
1 / (frame_rate dt)) steps: the remainder is carried, so the flight's time is never more than half
a step from the time the frames asked for, and a frame rate that divides the FDM rate gives exactly
that many steps every frame. A frame rate above the FDM rate leaves some frames without a step;
they are answered at once with the same state and timestamp (ArduPilot's clock then waits for the
next step). Set SIM_RATE_HZ to the FDM rate or a whole divisor of it (the bundled ``ardupilot.parm``
of ``c172x_gnss``: 400 for its 400 Hz script). ArduPilot echoes the rate of our timestamps back in
frame_rate (SIM_JSON: ``adjust_frame_time(1 / deltat)``, then 1 Hz towards SIM_RATE_HZ per frame),
so frame_rate may change by 1 Hz from frame to frame; the carried remainder absorbs that.

Which state answers a frame (``lockstep``, :data:`LOCKSTEP_MODES`). In both modes frame n's servos
move the flight on by frame n's steps: the states flown follow one recurrence. ``strict`` makes the
steps, then answers frame n with the state they reached; ArduPilot and jsbnav work in turn.
``pipelined`` answers frame n with the state the steps of frames 0 .. n-1 reached, and sends it the
moment those steps are made, before frame n comes; frame n's steps are then made while ArduPilot
computes frame n + 1: the two work at the same time. SIM_JSON sends a frame and then reads one
datagram, so it finds its answer waiting instead of sleeping until it comes (the wake-up of a
sleeping process is about 20 us on a 2-core VM, as long as ArduPlane's own work on most of its
400 Hz frames; benchmarks/json_lockstep.py). Its answers are strict's one frame later (the first is the
initial state, timestamp 0, and so is the first after a restart: both are answered as they come, as
is a frame from a new sender), so in closed loop ArduPilot's servos act one frame period after the
state they were computed from: an actuator delay of one frame. Should an answer sent ahead be lost
(a network), ArduPilot takes the next one, two periods on, and from then on each frame's answer
follows its own steps, as strict's do: the same recurrence, without the overlap.

Frames out of order:

- the same frame_count again (SIM_JSON resends a frame after about 1 s without an answer): no step,
  counted. SIM_JSON keeps any datagram it did not need for its next frame, which would then get a
  state one frame old: so a resend read within :attr:`ArduPilotJSON.RESEND_GAP_S` of the last reply
  (it crossed that reply on the way) is not answered, and one read later (the reply was lost) gets
  the last reply again;
- frame_count jumping ahead (frames lost on the way): counted; the frame received gets its own
  period only, as every frame does (ArduPilot's clock follows our timestamps: catching up would
  only make it jump);
- frame_count going back: ArduPilot restarted. The flight is reset to its initial conditions
  (:meth:`~jsbnav.sim.flight.Flight.reset`), said in one line, and listed in the summary; the samples,
  the error models (the receiver has not restarted) and GPS time go on;
- a datagram that is not a servo packet: ignored, counted, reported once.

ArduPilot silent: the backend blocks on its socket in slices of :attr:`ArduPilotJSON.WAIT_SLICE_S`
(no busy loop; Ctrl-C and SIGTERM are taken between slices), says so in one line after
``silence_report_s`` and again when frames come back, and after ``timeout_s`` (if given) ends the
flight: the run completes with everything it recorded.

One lockstep, two frame paths. The Python methods of :class:`ArduPilotJSON` are the lockstep: they
take every frame. The ordinary frames (the next frame_count, from the same ArduPilot, at the rate
of one FDM step a frame, read within a short wait: nearly all of them) go through the compiled
``_lockstep.c`` (:meth:`ArduPilotJSON.batch_frames`) when it is built, which does for them what the
Python methods do, to the byte: tests/test_lockstep_compiled.py flies both through every kind of
trouble and compares the replies, the samples and the counts. Both read and write one state,
:data:`LockstepState` (the compiled struct, or its Python stand-in), so nothing is copied between
them. The compiled path is the one flown: about twice as fast at 400 Hz frames
(benchmarks/json_lockstep.py, 2026-12-24: 10,300 against 7,700 frames/s with the stand-in peer,
strict; 7,500 against 4,200 with ArduPlane, pipelined). The Python path is the fallback too, for
two reasons. It is not a second copy of the ordinary frames that could go: it is the lockstep, which
the compiled path only shortcuts for the one case it handles, and every other frame (the first,
resends, losses, restarts, garbage, waits past ``QUICK_WAIT_S``, failed sends, 50 Hz frames of 8
steps, frames without a step) needs it anyway. And the compiled module is optional at install
(setup.py): where no C compiler is at hand, ``pip install`` goes on without it and jsbnav flies
every frame in Python, the same flight to the bit at about half the speed, saying so once.
``JsonBackendConfig(compiled=False)`` flies that way with the module built: how the tests and the
benchmark compare the two.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

from ..errors import ConfigError, FlightError, JsbnavError, RunInterrupted
from ..mavlink.link import LinkError
from ..samples import BodyState
from ..sim.controls import BoundControls
from ..sim.flight import Flight
from ..sim.script import whole_steps

try:  # the compiled ordinary frames (setup.py); without them the Python path does the same, slower (module docstring)
    from . import _lockstep
except ImportError:  # pragma: no cover - a build without a C compiler
    _lockstep = None

__all__ = [
    "DEFAULT_PORT",
    "MAGIC_16",
    "MAGIC_32",
    "ServoFrame",
    "ServoPacketError",
    "decode_servo_packet",
    "Origin",
    "ned_from_origin",
    "equivalent_airspeed_mps",
    "state_json",
    "FrameClock",
    "JsonBackendConfig",
    "LOCKSTEP_MODES",
    "ArduPilotJSON",
    "home_argument",
]

DEFAULT_PORT = 9002
MAGIC_16 = 18458
MAGIC_32 = 29569
_PACKETS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}  # 40 and 72 bytes
_MAGIC = struct.Struct("<H")

# ArduPilot's Location: 1e-7 degree of latitude is LOCATION_SCALING_FACTOR = 0.011131884502145034 m
# (a sphere of radius 6378100 m); a degree is 1e7 of them.
LOCATION_SCALING_M_PER_DEG = 0.011131884502145034e7
SEA_LEVEL_DENSITY_KGPM3 = 1.225  # ISA; the air_density of ArduPilot's own SITL models


class ServoPacketError(JsbnavError):
    """A datagram on the servo port that is not one of ArduPilot's servo packets."""


class ServoFrame(NamedTuple):
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]  # 16 or 32 channels; pwm_us[0] is SERVO1


_BY_SIZE = {layout.size: (magic, layout.unpack) for magic, layout in _PACKETS.items()}


def decode_servo_packet(data: bytes) -> ServoFrame:
    """One servo packet; a :class:`ServoPacketError` saying what is wrong otherwise."""
    known = _BY_SIZE.get(len(data))
    if known is not None:  # the frame path: one lookup, one unpack
        fields = known[1](data)
        if fields[0] == known[0] and fields[1]:
            return ServoFrame(fields[1], fields[2], fields[3:])
    magic = _MAGIC.unpack_from(data)[0] if len(data) >= _MAGIC.size else None
    layout = _PACKETS.get(magic)
    if layout is None or len(data) != layout.size:
        raise ServoPacketError(
            f"a {len(data)}-byte datagram (magic {magic}) that is not a servo packet "
            f"(40 bytes with magic {MAGIC_16}, or 72 with {MAGIC_32})"
        )
    _, frame_rate, frame_count, *pwm = layout.unpack(data)
    if frame_rate == 0:
        raise ServoPacketError("a servo packet with frame_rate 0 (no time step to take)")
    return ServoFrame(frame_rate, frame_count, tuple(pwm))


class Origin(NamedTuple):
    """The start point ``position`` is measured from: where the flight's initial conditions put it."""

    latitude_deg: float
    longitude_deg: float
    altitude_msl_m: float


def ned_from_origin(latitude_deg: float, longitude_deg: float, altitude_msl_m: float, origin: Origin) -> tuple[float, float, float]:
    """North, east, down in metres from ``origin``, as ArduPilot's ``Location::get_distance_NED``
    measures them: latitude difference times LOCATION_SCALING_FACTOR, longitude difference times
    the same and the cosine of the mean latitude (at least 0.01).

    SIM_JSON turns ``position`` back into its location with the inverse (``Location::offset``), so
    ArduPilot's simulated location is JSBSim's to well under a millimetre; a metric tangent plane
    would put it some 0.3 % of the distance flown away (the sphere against WGS-84), apart from the
    GPS_INPUT fixes made from the same flight.
    """
    lat0, lon0, alt0 = origin
    d_lon = (longitude_deg - lon0 + 180.0) % 360.0 - 180.0  # across the antimeridian the short way
    scale = max(math.cos(math.radians((latitude_deg + lat0) / 2.0)), 0.01)
    return ((latitude_deg - lat0) * LOCATION_SCALING_M_PER_DEG,
            d_lon * LOCATION_SCALING_M_PER_DEG * scale,
            -(altitude_msl_m - alt0))


def equivalent_airspeed_mps(dynamic_pressure_pa: float) -> float:
    """EAS = sqrt(2 qbar / rho0): the speed a pitot's pressure stands for at sea-level density.
    ArduPilot's SITL airspeed sensor turns the ``airspeed`` it is given back into that pressure."""
    return math.sqrt(2.0 * dynamic_pressure_pa / SEA_LEVEL_DENSITY_KGPM3) if dynamic_pressure_pa > 0.0 else 0.0


# The reply, as a format string (json.dumps, or %r, of the 20 floats cost about 5x as much: the
# frame path, benchmarks/json_lockstep.py). SIM_JSON keeps the IMU, velocity, attitude and airspeed
# as float32 (SIM_JSON.h ``state``): 9 significant digits carry a float32 exactly. The timestamp
# (whose differences are ArduPilot's time steps), the position and the location get 12 (1e-8 s,
# 1e-8 m, 1e-10 deg at their largest). Key order as the readme lists them; no spaces (SIM_JSON's strstr).
_STATE_FORMAT = ('\n{"timestamp":%.12g,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
                 '"position":[%.12g,%.12g,%.12g],"velocity":[%.9g,%.9g,%.9g],"attitude":[%.9g,%.9g,%.9g],'
                 '"airspeed":%.9g,"latitude":%.12g,"longitude":%.12g,"altitude":%.12g}\n')


def state_json(body: BodyState, origin: Origin) -> bytes:
    """The reply to one servo frame: ``\\n{...}\\n``, compact, strict JSON (see the module docstring)."""
    north, east, down = ned_from_origin(body.latitude_deg, body.longitude_deg, body.altitude_msl_m, origin)
    values = (float(body.time_s), float(body.p_rad_s), float(body.q_rad_s), float(body.r_rad_s),
              float(body.accel_x_mps2), float(body.accel_y_mps2), float(body.accel_z_mps2), north, east, down,
              float(body.v_north_mps), float(body.v_east_mps), float(body.v_down_mps),
              float(body.roll_rad), float(body.pitch_rad), float(body.yaw_rad), equivalent_airspeed_mps(body.dynamic_pressure_pa),
              float(body.latitude_deg), float(body.longitude_deg), float(body.altitude_msl_m))
    if not math.isfinite(sum(values)):  # inf - inf is nan: one test catches both; JSON has neither
        raise FlightError(f"the flight's state at t = {body.time_s:.3f} s is not finite; ArduPilot's JSON cannot carry it")
    return (_STATE_FORMAT % values).encode("ascii")


# BodyState's fields behind the reply, in the order state_json uses them.
_JSON_FIELDS = ("time_s", "p_rad_s", "q_rad_s", "r_rad_s", "accel_x_mps2", "accel_y_mps2", "accel_z_mps2",
                "v_north_mps", "v_east_mps", "v_down_mps", "roll_rad", "pitch_rad", "yaw_rad", "dynamic_pressure_pa",
                "latitude_deg", "longitude_deg", "altitude_msl_m")


class StateEncoder:
    """:func:`state_json` of the flight's state now, for the frame path: the same bytes, from the 17
    values it needs read straight from their property nodes (:meth:`Flight.body_readers`) instead
    of a whole BodyState of 23 (reading and formatting the state cost half as much as the FDM step
    itself: 32 us against 64 us, measured on a loaded machine)."""

    def __init__(self, flight: Flight, origin: Origin):
        self.readers = flight.body_readers(_JSON_FIELDS)  # (read, factor) pairs; _lockstep.c reads them too
        self.origin = origin  # the restart of a flight moves it

    def encode(self) -> bytes:
        t, p, q, r, ax, ay, az, vn, ve, vd, roll, pitch, yaw, qbar, lat, lon, alt = [read() * factor for read, factor in self.readers]
        north, east, down = ned_from_origin(lat, lon, alt, self.origin)
        values = (t, p, q, r, ax, ay, az, north, east, down, vn, ve, vd, roll, pitch, yaw,
                  equivalent_airspeed_mps(qbar), lat, lon, alt)
        if not math.isfinite(sum(values)):
            raise FlightError(f"the flight's state at t = {t:.3f} s is not finite; ArduPilot's JSON cannot carry it")
        return (_STATE_FORMAT % values).encode("ascii")


class PythonLockstepState:
    """The lockstep's state where jsbnav was installed without ``_lockstep``: the fields, and their
    values before the first frame, of the compiled ``_lockstep.FramePath``, which is the state
    otherwise (:data:`LockstepState`; tests/test_lockstep_compiled.py checks that the two agree)."""

    __slots__ = ("origin_lat", "origin_lon", "origin_alt", "last_count", "rate", "owed", "ahead", "due", "made",
                 "turn_s", "replied_at", "peer_s", "idle_s", "longest_silence_s", "step_s", "frames", "replies", "sent", "peer",
                 "pending", "send_errno", "recv_errno")

    def __init__(self):
        self.origin_lat = self.origin_lon = self.origin_alt = 0.0
        self.last_count = -1  # no frame yet
        self.rate = self.owed = self.ahead = self.made = self.frames = self.replies = self.send_errno = self.recv_errno = 0
        self.due = self.turn_s = self.replied_at = self.peer_s = self.idle_s = self.longest_silence_s = self.step_s = 0.0
        self.sent = b""
        self.peer = self.pending = None


# The lockstep's state between frames, one object that both frame paths read and write: the compiled
# path's own struct where it is built (its members are the declaration), the Python stand-in otherwise.
LockstepState = _lockstep.FramePath if _lockstep is not None else PythonLockstepState


class FrameClock:
    """How many whole FDM steps each servo frame gets: the remainder carried (module docstring).
    Its count is kept in a :data:`LockstepState` (``due``, ``made``), which the compiled frames
    advance too."""

    def __init__(self, fdm_dt_s: float, state: Any = None):
        self.fdm_dt_s = fdm_dt_s
        self._per_rate: dict[float, float] = {}  # frame rate -> steps a frame asks for
        self._state = state if state is not None else LockstepState()
        self.reset()

    @property
    def steps(self) -> int:
        """Steps made since the (re)start."""
        return self._state.made

    def reset(self) -> None:
        self._state.made = 0
        self._state.due = 0.0  # steps the frames asked for since then, fractional

    def advance(self, frame_rate_hz: float) -> int:
        """Steps for one frame of 1 / frame_rate_hz s: round(sum asked for) minus the steps made."""
        exact = self._per_rate.get(frame_rate_hz)
        if exact is None:  # a rate is worked out once: ArduPilot keeps one rate for millions of frames
            exact = 1.0 / (frame_rate_hz * self.fdm_dt_s)
            whole = whole_steps(exact)
            if whole is not None:
                exact = float(whole)  # a rate that divides the FDM rate: whole steps, no drift
            self._per_rate[frame_rate_hz] = exact
        state = self._state
        due = state.due + exact
        steps = math.floor(due + 0.5) - state.made
        state.due, state.made = due, state.made + steps
        return steps


# How a frame's reply is made (module docstring, "Lockstep policy"): "strict" steps the flight with the
# frame's servos, then answers with the state they led to; "pipelined" answers at once with the state
# the flight has reached, then steps it with the frame's servos while ArduPilot computes its next frame.
LOCKSTEP_MODES = ("strict", "pipelined")


@dataclass(frozen=True)
class JsonBackendConfig:
    """Where to listen, how long to wait, which control mapping to use."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0: any free port (see ArduPilotJSON.address)
    silence_report_s: float = 5.0  # say so when ArduPilot has been silent this long
    timeout_s: float | None = None  # after its first frame: end the flight when ArduPilot has been silent this long
    connect_timeout_s: float | None = None  # before its first frame: give up after this long (None: wait)
    controls: Path | None = None  # None: the aircraft's controls.toml
    lockstep: str = "strict"  # or "pipelined": the flight a frame ahead of ArduPilot (LOCKSTEP_MODES)
    compiled: bool = True  # the ordinary frames through _lockstep.c when it is built (False: all in Python)
    hand_start_defaults: tuple[Path, ...] = ()  # the defaults files the start command for a hand-started ArduPilot names

    def __post_init__(self):
        if self.lockstep not in LOCKSTEP_MODES:
            raise ConfigError("lockstep", f"must be one of {', '.join(LOCKSTEP_MODES)}, got {self.lockstep!r}")
        if not 0 <= self.port <= 65535:
            raise ConfigError("port", f"must be in 0..65535, got {self.port!r}")
        if not (self.silence_report_s > 0 and math.isfinite(self.silence_report_s)):
            raise ConfigError("silence_report_s", f"must be > 0 s, got {self.silence_report_s!r}")
        if self.timeout_s is not None and not (self.timeout_s > 0 and math.isfinite(self.timeout_s)):
            raise ConfigError("timeout_s", f"must be > 0 s, got {self.timeout_s!r}")
        if self.connect_timeout_s is not None and not (self.connect_timeout_s > 0 and math.isfinite(self.connect_timeout_s)):
            raise ConfigError("connect_timeout_s", f"must be > 0 s, got {self.connect_timeout_s!r}")


class Launcher(Protocol):
    """What starts the ArduPilot the backend serves (:class:`~jsbnav.autopilots.arduplane.ArduPlaneLauncher`)."""

    def start(self, home: str) -> None: ...  # the flight's start point, as --home wants it

    def check(self) -> None: ...  # raise when the launched ArduPilot has ended by itself

    def stop(self) -> None: ...  # end it; safe to call twice

    def summary(self) -> dict[str, Any]: ...


class ArduPilotJSON:
    """The JSON physics backend as a :class:`~jsbnav.runner.FrameDriver`: its socket is bound
    when it is made (a port in use fails here, before any flight); close it when done."""

    WAIT_SLICE_S = 0.25
    SETTLING_FRAMES = 50  # frames ArduPilot takes to reach SIM_RATE_HZ (1 Hz a frame from the first rate)
    SPIN_S = 0.0005  # how long a wait for the next frame polls before it blocks (while ArduPilot's turns are short)
    TURN_WEIGHT = 0.01  # of each new turn in the running mean of ArduPilot's turns: about the last 100 frames
    QUICK_WAIT_S = 0.01  # a wait this short only blocks: the stop requests, the process and the timeouts come after it
    RECEIVE_BYTES = 2048  # a servo packet is 72 bytes at most: anything longer is garbage anyway
    # SIM_JSON resends a frame after about 1 s without an answer: one read sooner after the last reply crossed it
    RESEND_GAP_S = 0.5

    def __init__(self, config: JsonBackendConfig, report: Callable[[str], None], launcher: "Launcher | None" = None):
        self.config = config
        self._report = report
        self._launcher = launcher
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((config.host, config.port))
        except (OSError, UnicodeError, OverflowError) as exc:
            self._sock.close()
            raise LinkError(f"udp {config.host}:{config.port}: cannot listen for ArduPilot's servo frames: "
                            f"{getattr(exc, 'strerror', None) or exc}") from None
        self._sock.setblocking(False)  # the frame path reads without waiting; waits go through poll and select
        poller = select.poll()
        poller.register(self._sock, select.POLLIN)
        self._poll = poller.poll  # milliseconds
        self.address: tuple[str, int] = self._sock.getsockname()
        self._flight: Flight | None = None
        self._controls: BoundControls | None = None
        self._controls_path: Path | None = None
        self._clock: FrameClock | None = None
        self._stop_reason: Callable[[], str | None] = lambda: None
        # The lockstep's state between frames, one object for both frame paths (LockstepState): the
        # last frame_count (-1: none yet) and frame_rate, who the frames come from (peer), the reply
        # owed (strict) or sent ahead (pipelined), the last reply (sent), FrameClock's count (due,
        # made), the counts of frames and replies, ArduPilot's turns and waits (turn_s: their running
        # mean, TURN_WEIGHT; peer_s: the time from each reply to the next frame, after the first;
        # idle_s: the time jsbnav found no frame to read and waited), a datagram the compiled path
        # read and left to _receive (pending).
        self._state = LockstepState()
        self._state.replied_at = time.monotonic()  # the wait for the first frame runs from the start
        self._remaining = 0  # steps of the current frame still to make
        self._pipelined = config.lockstep == "pipelined"
        self._said: set[str] = set()
        self._said_silent = False
        self._first_frame_at: float | None = None
        self._started_at: float | None = None
        self._first_frame_cpu_s = 0.0
        self._last_frame_cpu_s: float | None = None
        self._encoder: StateEncoder | None = None
        self._servos: tuple = ()  # BoundControls.linear("servo")
        self._fdm_rate_hz = 0.0
        self._announce: str | None = None  # said when the wait for the first frame begins
        self._compiled = False  # the ordinary frames through _lockstep.c (batch_frames)
        self.compiled_frames = 0  # frames made by the compiled path
        self.steps = 0  # FDM steps made under this backend, over restarts: the run's time base
        self.duplicates = 0
        self.lost = 0
        self.stepless = 0
        self.garbage = 0
        self.frame_rates: Counter[int] = Counter()
        self.restarts: list[dict[str, Any]] = []
        self.silences: list[dict[str, Any]] = []
        self.ended: str | None = None

    @property
    def listen(self) -> str:
        return f"udp {self.address[0]}:{self.address[1]}"

    # -- FrameDriver ----------------------------------------------------------------------------
    def start(self, flight: Flight, stop_reason: Callable[[], str | None]) -> tuple[Callable[[], bool | None], int]:
        self._controls, self._controls_path = flight.load_controls(self.config.controls, "ArduPilot's servo outputs", "servo",
                                                                   "with --controls")
        self._flight = flight
        self._clock = FrameClock(1.0 / flight.info.fdm_rate_hz, self._state)
        self._fdm_rate_hz = flight.info.fdm_rate_hz
        self._stop_reason = stop_reason
        body = flight.body_state()
        origin = Origin(body.latitude_deg, body.longitude_deg, body.altitude_msl_m)
        self._encoder = StateEncoder(flight, origin)
        self._set_origin(origin)
        self._servos = self._controls.linear("servo")
        self._state.replied_at = time.monotonic()
        if _lockstep is not None and self.config.compiled:
            self._state.bind(self._sock.fileno(), self._pipelined, self._encoder.readers, self._servos,
                             flight.fdm.run, self.SPIN_S, self.QUICK_WAIT_S, self.TURN_WEIGHT)
            self._compiled = True
        elif self.config.compiled:
            self._once("python_path", "jsbnav was installed without its compiled lockstep (no C compiler at install): "
                                      "every frame goes through Python, the same flight at about half the speed")
        host, port = self.address
        if self._launcher is not None:
            self._launcher.start(home_argument(body))
            self._announce = f"waiting for ArduPlane's servo frames on {self.listen}"
        else:
            self._announce = (f"waiting for ArduPilot's servo frames on {self.listen}; start it in an empty folder (it writes "
                              f"eeprom.bin and logs/ there): {hand_start_command(host, port, body, self.config.hand_start_defaults)}")
        return self._frame, 1

    def consume(self, sample: Any) -> None:
        """A receiver sample is about to go through the run's outputs (the table, GPS_INPUT, reading
        ArduPilot's telemetry): when it ends a frame, send the answer it leads to first (strict:
        that frame's; pipelined: the next frame's, if not sent yet), so that ArduPilot computes its
        next frame while jsbnav records, instead of waiting for it (the pipeline puts the driver
        before the stream and the table). ArduPilot's GPS comes as GPS_INPUT through the run's
        MAVLink outputs, right after."""
        if self._remaining:
            return
        if self._state.owed:
            self._reply()
        elif self._pipelined and not self._state.ahead and self._state.peer is not None:
            self._send_ahead()

    def timing_counters(self) -> tuple[float, float]:
        """(s in the compiled frames' FDM steps, s waited for ArduPilot: its launch and boot to its
        first frame, then each wait for a next frame) so far: the run's timing (:mod:`jsbnav.run_timing`)."""
        state = self._state
        first = self._first_frame_at if self._first_frame_at is not None else time.monotonic()
        boot_s = first - self._started_at if self._started_at is not None else 0.0
        return state.step_s, boot_s + state.idle_s

    def finish(self) -> None:
        """The flight has ended: answer the last frame, so that ArduPilot is not left waiting on it."""
        if self._state.owed:
            self._reply()
        self._last_frame_cpu_s = time.process_time()

    def summary(self) -> dict[str, Any]:
        d = self.driver_summary()
        if self._launcher is not None:  # the run is over: ArduPlane is stopped first, so that its exit and logs are in it
            self._launcher.stop()
            d["arduplane"] = self._launcher.summary()
        return {"driver": d}

    def driver_summary(self) -> dict[str, Any]:
        dt = self._clock.fdm_dt_s if self._clock is not None else None
        return {
            "kind": "ardupilot_json",
            "lockstep": self.config.lockstep,
            "frame_path": "compiled" if self._compiled else "python",
            "compiled_frames": self.compiled_frames,
            "listen": self.listen,
            "controls": str(self._controls_path) if self._controls_path else None,
            "peer": f"{self._state.peer[0]}:{self._state.peer[1]}" if self._state.peer else None,
            "frames": self._state.frames,
            "replies": self._state.replies,
            "fdm_steps": self.steps,
            "frame_rates_hz": {str(rate): n for rate, n in sorted(self.frame_rates.items())},
            "duplicate_frames": self.duplicates,
            "lost_frames": self.lost,
            "stepless_frames": self.stepless,
            "garbage_datagrams": self.garbage,
            "restarts": self.restarts,
            "silences": self.silences,
            "longest_silence_s": self._state.longest_silence_s,
            "ended": self.ended,
            "fdm_dt_s": dt,
            # wall time from ArduPilot's first frame to the last reply: the lockstep's own pace
            "lockstep_wall_s": None if self._first_frame_at is None else self._state.replied_at - self._first_frame_at,
            # this process's CPU over the same span (to the flight's normal end): jsbnav's cost of the frames
            "lockstep_cpu_s": None if self._first_frame_at is None or self._last_frame_cpu_s is None
            else self._last_frame_cpu_s - self._first_frame_cpu_s,
            # of lockstep_wall_s, the time from each reply to the next frame: ArduPilot's turns (its work
            # and the wake-ups both ways); the rest is jsbnav's turns, from a frame to its reply (pipelined: to the
            # answer to the next frame, sent ahead of it once the frame's steps are made)
            "lockstep_peer_s": None if self._first_frame_at is None else self._state.peer_s,
            # of lockstep_wall_s, the time jsbnav had nothing to do but wait for ArduPilot's next frame
            # (pipelined, ArduPilot's turns overlap jsbnav's work: this is what is left of them)
            "lockstep_idle_s": None if self._first_frame_at is None else self._state.idle_s,
        }

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "ArduPilotJSON":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the lockstep -------------------------------------------------------------------------
    def _frame(self) -> bool | None:
        """Called before every FDM step: go on within a frame, or answer it and wait for the next."""
        if self._remaining:
            self._remaining -= 1
            self.steps += 1
            return None
        if self._pipelined:
            return self._frame_ahead()
        while True:
            if self._state.owed:
                self._reply()
            frame = self._next_frame()
            if frame is None:
                return False
            resent = frame.frame_count == self._state.last_count
            steps = self._take(frame)
            self._state.owed = not resent or self._answer_resend()
            if steps:
                self._begin_steps(steps)
                return None

    def _frame_ahead(self) -> bool | None:
        """The pipelined lockstep: the flight has made the steps of the frame before; the state they
        reached answers the next frame, and goes to ArduPilot at once, before that frame comes
        (:meth:`_send_ahead`), so that ArduPilot finds it waiting when it asks (SIM_JSON sends a
        frame and then reads one datagram: a reply already there spares it the sleep and the
        wake-up, about 20 us a frame on a 2-core VM). That frame's servos then move the flight on
        while ArduPilot computes the frame after it. ArduPilot's outputs act one frame later than
        in the strict lockstep (an actuator delay of one frame period), and the two processes work
        at the same time instead of in turn. A frame is answered when it comes only where no
        answer went ahead of it to its sender: the first, the first after a restart (the initial
        state), one from a new sender, one whose answer could not be sent."""
        if not self._state.ahead and self._state.peer is not None:
            self._send_ahead()
        while True:
            frame = self._next_frame()
            if frame is None:
                return False
            last = self._state.last_count
            if last >= 0 and frame.frame_count == last:  # a resend
                self._take(frame)
                if self._answer_resend():
                    self._send(self._state.sent)
                continue
            if last >= 0 and frame.frame_count < last:  # restarted: answered from the initial conditions
                steps = self._take(frame)
                self._send(self._encoder.encode())
            else:
                if not self._state.ahead:  # no answer went ahead of this frame to where it came from
                    self._send(self._encoder.encode())
                steps = self._take(frame)
            self._state.ahead = False
            if steps:
                self._begin_steps(steps)
                return None
            self._send_ahead()  # a frame without a step: the next is answered with the same state

    def _answer_resend(self) -> bool:
        """Whether a resent frame is answered (with the last reply, again). SIM_JSON resends a frame
        after about 1 s without an answer, and reads one datagram a frame, so an answer it did
        not need stays in its queue and every later frame gets the state one frame older. A resend
        read less than :attr:`RESEND_GAP_S` after the last reply crossed it on the way (jsbnav was
        late: a slow start with resends queued, a stall) and that reply answers it; one read later
        means the reply was lost (a network, a full socket buffer), and it is sent again."""
        return time.monotonic() - self._state.replied_at >= self.RESEND_GAP_S

    def _send_ahead(self) -> None:
        """Pipelined: the state the flight has reached, sent now as the answer to the next frame."""
        if self._send(self._encoder.encode()):
            self._state.ahead = True

    def batch_frames(self, n: int) -> tuple[int, bool]:
        """Up to ``n`` whole frames (each answered, taken and given its one FDM step), as ``n`` calls
        of the frame callable and steps would make them, through the compiled path: (frames made,
        whether the flight goes on). It makes only ordinary frames (the next frame_count, from the
        same ArduPilot, at the rate of one step a frame, within a short wait: ``_lockstep.c``) and
        stops before anything else, which the frame callable then takes as always; (0, True) when
        there is no compiled path or the lockstep is not at such a frame."""
        state = self._state
        if (not self._compiled or self._remaining or state.last_count < 0 or self._announce is not None
                or state.pending is not None or self._clock._per_rate.get(state.rate) != 1.0):
            return 0, True
        frames = state.frames
        try:
            why = state.advance(n)
        finally:  # a step that raised (JSBSim failed) keeps what was made before it
            made = state.frames - frames
            self.steps += made
            self.compiled_frames += made
            self.frame_rates[state.rate] += made
        if state.send_errno:
            self._send_failed(state.send_errno, os.strerror(state.send_errno))
            state.send_errno = 0
        if why == _lockstep.RECV_ERROR:
            raise LinkError(f"{self.listen}: cannot receive ArduPilot's servo frames: {os.strerror(state.recv_errno)}")
        return made, why != _lockstep.ENDED

    def _set_origin(self, origin: Origin) -> None:
        """Where ``position`` is measured from, for both frame paths: the start, or a restart's."""
        self._encoder.origin = origin
        self._state.origin_lat, self._state.origin_lon, self._state.origin_alt = origin

    def _next_frame(self) -> ServoFrame | None:
        """The next servo frame (:meth:`_receive`), once the wait for the first has been announced."""
        if self._announce is not None:  # the t = 0 sample is recorded by now
            self._report(self._announce)
            self._announce = None
            self._started_at = time.monotonic()  # the wait for the first frame (ArduPlane's boot) starts here
        return self._receive()

    def _begin_steps(self, steps: int) -> None:
        """The first of a frame's ``steps`` FDM steps is about to be made; :meth:`_frame` counts the rest."""
        self._remaining = steps - 1
        self.steps += 1

    def _take(self, frame: ServoFrame) -> int:
        """Account for one frame and set the controls; the FDM steps it gets (0: answer at once)."""
        count, last = frame.frame_count, self._state.last_count
        if last < 0:
            self._first_frame_at = time.monotonic()
            self._first_frame_cpu_s = time.process_time()
            self._report(f"ArduPilot connected from {self._state.peer[0]}:{self._state.peer[1]} "
                         f"({frame.frame_rate_hz} Hz frames, {len(frame.pwm_us)} channels)")
        elif count == last:
            self.duplicates += 1
            self._once("duplicate", f"ArduPilot sent frame {count} again (it resends a frame whose reply is late); "
                                    f"no step for it, answered again only when it comes {self.RESEND_GAP_S:g} s or more "
                                    "after the last reply (sooner, it crossed that reply), and counting any more")
            return 0
        elif count < last:
            self._flight.reset()
            self._clock.reset()
            body = self._flight.body_state()
            self._set_origin(Origin(body.latitude_deg, body.longitude_deg, body.altitude_msl_m))
            run_time_s = self.steps * self._clock.fdm_dt_s
            self.restarts.append({"run_time_s": run_time_s, "frame_count_before": last, "frame_count": count})
            self._report(f"ArduPilot restarted (frame_count {last} -> {count}) at {run_time_s:.3f} s of the run: "
                         "the flight is back at its initial conditions")
        elif count > last + 1:
            self.lost += count - last - 1
            self._once("lost", f"frames lost on the way from ArduPilot (frame_count {last} -> {count}); "
                               "each frame received gets its own period, and any more are counted")
        self._state.last_count = count
        self._state.rate = frame.frame_rate_hz
        self._state.frames += 1
        self.frame_rates[frame.frame_rate_hz] += 1
        pwm = frame.pwm_us
        channels = len(pwm)
        for channel, scale, offset, low, high, set_value in self._servos:  # BoundControls.apply("servo", ...), unrolled
            raw = pwm[channel - 1] if channel <= channels else 0
            if raw:  # 0: an output ArduPilot does not drive leaves the property
                v = raw * scale + offset
                set_value(low if v < low else high if v > high else v)  # noqa: FURB136 (ControlInput.value, to the bit)
        steps = self._clock.advance(frame.frame_rate_hz)
        if not steps:
            self.stepless += 1
        # ArduPilot's first frames come at its default rate (1200 Hz in 4.7) before SIM_RATE_HZ applies
        # (SIM_JSON.cpp: frame_rate follows our timestamps): only frames after those say anything.
        if frame.frame_rate_hz > self._fdm_rate_hz * (1 + 1e-9) and self._state.frames > self.SETTLING_FRAMES:
            self._once("stepless", f"{frame.frame_rate_hz} Hz frames are shorter than the FDM step "
                                   f"({self._clock.fdm_dt_s:g} s): some are answered without a step; set SIM_RATE_HZ "
                                   "to the FDM rate or a whole divisor of it")
        return steps

    def _receive(self) -> ServoFrame | None:
        """The next servo packet; None when ArduPilot has been silent for ``timeout_s`` (or has not
        sent its first frame within ``connect_timeout_s``).

        The fast path is one non-blocking ``recvfrom``: ArduPilot on the same machine usually has
        its next frame ready by the time the reply is sent. Only when it has not does :meth:`_wait`
        look at the clock, the stop requests and the launched process."""
        recvfrom, size, state = self._sock.recvfrom, self.RECEIVE_BYTES, self._state
        waiting_since = None
        while True:
            try:
                if state.pending is not None:  # read by the compiled path, which left it to this one
                    (data, sender), state.pending = state.pending, None
                else:
                    data, sender = recvfrom(size)
            except BlockingIOError:
                if waiting_since is None:  # ArduPilot's silence runs from our last reply
                    waiting_since = self._state.replied_at
                    idle_since = time.monotonic()
                if not self._wait(waiting_since):
                    return None
                continue
            except OSError as exc:
                raise LinkError(f"{self.listen}: cannot receive ArduPilot's servo frames: {exc.strerror}") from None
            try:
                frame = decode_servo_packet(data)
            except ServoPacketError as exc:
                self.garbage += 1
                self._once("garbage", f"{self.listen}: ignoring {exc} from {sender[0]}:{sender[1]}, and counting any more")
                continue
            now = time.monotonic()
            if waiting_since is not None:
                self._waited(now - waiting_since)
            if self._first_frame_at is not None:
                if waiting_since is not None:
                    self._state.idle_s += now - idle_since
                turn_s = now - self._state.replied_at
                self._state.peer_s += turn_s
                self._state.turn_s += (turn_s - self._state.turn_s) * self.TURN_WEIGHT
            if sender != state.peer:  # an answer sent ahead went to the one before
                state.peer, state.ahead = sender, False
            return frame

    def _wait(self, waiting_since: float) -> bool:
        """Nothing to read: spin for :attr:`SPIN_S` (a sleeping core takes ~0.1 ms to wake), then block
        in slices, checking the stop requests, the launched ArduPlane, the reports and the timeouts.
        False: the flight ends (the timeout).

        A wait shorter than :attr:`QUICK_WAIT_S` (a frame's turn) blocks without the checks, which
        cost as much as a frame's reply. The spin only while ArduPilot's turns (reply to next frame) average under half of SPIN_S: on a
        machine whose cores are busy its turns grow past that, most of a spin is then wasted, and the
        spin takes CPU from ArduPilot itself (benchmarks/json_lockstep.py with both cores loaded:
        1.1-2x the frame rate without it)."""
        now = time.monotonic()
        silent_s = now - waiting_since
        if silent_s < self.SPIN_S and self._state.turn_s < self.SPIN_S / 2:
            return True
        if silent_s < self.QUICK_WAIT_S and self._state.last_count >= 0:  # the usual wait: a frame's turn
            self._poll((self.QUICK_WAIT_S - silent_s) * 1e3)
            return True
        reason = self._stop_reason()
        if reason is not None:
            raise RunInterrupted(reason)
        if self._launcher is not None:
            self._launcher.check()
        first = self._state.last_count < 0
        timeout_s = self.config.connect_timeout_s if first else self.config.timeout_s
        silence_s = self.config.silence_report_s
        if timeout_s is not None and silent_s >= timeout_s:
            if first:
                raise LinkError(f"no servo frame from ArduPilot within {timeout_s:g} s on {self.listen}")
            self.ended = f"ArduPilot silent for {timeout_s:g} s"
            self._report(f"no servo frames from ArduPilot for {timeout_s:g} s (the timeout): ending the flight")
            return False
        if not self._said_silent and silent_s >= silence_s:
            self._said_silent = True
            if first:
                self._report(f"no servo frame from ArduPilot yet after {silence_s:g} s on {self.listen}; still waiting")
            else:
                self._report(f"no servo frames from ArduPilot for {silence_s:g} s on {self.listen}; still waiting")
        deadlines = ([] if self._said_silent else [silence_s]) + ([] if timeout_s is None else [timeout_s])
        wait_s = min([self.WAIT_SLICE_S] + [deadline - silent_s for deadline in deadlines])
        select.select([self._sock], [], [], max(wait_s, 0.001))
        return True

    def _waited(self, silent_s: float) -> None:
        """A frame came after a wait of ``silent_s``: a silence ends (the wait for the first frame is none)."""
        said, self._said_silent = self._said_silent, False
        if self._state.last_count < 0:
            return
        self._state.longest_silence_s = max(self._state.longest_silence_s, silent_s)
        if said:
            self.silences.append({"run_time_s": self.steps * self._clock.fdm_dt_s, "silent_s": silent_s})
            self._report(f"servo frames from ArduPilot again, after {silent_s:.1f} s of silence")

    def _reply(self) -> None:
        self._state.owed = False
        self._send(self._encoder.encode())

    def _send(self, data: bytes) -> bool:
        """``data`` to the sender of the last frame; False when it could not go (said once)."""
        self._state.sent = data
        self._state.replied_at = time.monotonic()
        try:
            self._sock.sendto(data, self._state.peer)
        except OSError as exc:
            self._send_failed(exc.errno, exc.strerror)
            return False
        self._state.replies += 1
        return True

    def _send_failed(self, errno_: int | None, strerror: str | None) -> None:
        if errno_ in (errno.EAGAIN, errno.EWOULDBLOCK):  # the socket buffer is full: ArduPilot resends the frame, and it is answered again
            self._once("send_full", f"{self.listen}: the reply to ArduPilot could not be sent at once (socket buffer full)")
        else:
            self._once("send", f"{self.listen}: cannot answer ArduPilot at {self._state.peer[0]}:{self._state.peer[1]}: {strerror}")

    def _once(self, kind: str, message: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            self._report(message)


def hand_start_command(host: str, port: int, body: BodyState, defaults: tuple[Path, ...]) -> str:
    """The ArduPlane SITL command line that flies with a jsbnav listening on ``host:port``, from the
    flight's start ``body``: ``--serial0 tcp:0`` so that it runs before a ground station connects
    (without it, it waits on TCP 5760 and sends no frame), ``-w`` and ``defaults`` (absolute: ArduPlane
    reads them relative to its own folder, and a missing one is a PANIC), and the instance whose
    servo port is ``port`` (``-I N``: UDP 9002 + 10 N, its MAVLink ports 5760 + 10 N on), or
    ``--sim-port-out`` for a port that is no instance's."""
    where = "HOST" if host == "0.0.0.0" else host
    step = port - DEFAULT_PORT
    target = (f" -I {step // 10}" if step > 0 else "") if step >= 0 and step % 10 == 0 else f" --sim-port-out {port}"
    listed = ",".join(str(Path(p).absolute()) for p in defaults)
    return (f"arduplane --model JSON:{where} --serial0 tcp:0 --home {home_argument(body)} -w{target}"
            + (f" --defaults {listed}" if listed else ""))


def home_argument(body: BodyState) -> str:
    """ArduPilot's ``--home LAT,LON,ALT,HEADING`` for where the flight starts (MSL metres, degrees)."""
    return f"{body.latitude_deg:.7f},{body.longitude_deg:.7f},{body.altitude_msl_m:.2f},{math.degrees(body.yaw_rad) % 360.0:.1f}"
