"""The external closed loop: jsbnav as the simulator of a HIL autopilot, the way PX4 uses one.

jsbnav serves PX4's simulator link (a TCP server on port 4560 by default, or any connection
string :mod:`jsbnav.mavlink.link` opens) and speaks the simulator's side of PX4's HIL protocol:

* every **frame** (``sensor_rate_hz``, the FDM rate or a divisor of it) it sends HIL_SENSOR
  (``id`` 0; :mod:`jsbnav.sim.sensors` from JSBSim's state with noise) and, when asked,
  HIL_STATE_QUATERNION with the truth, both stamped with the simulator's clock: uint64
  microseconds since a simulated boot 1 s before t = 0 (:func:`boot_time_us`), which PX4 takes as
  its own clock. HIL_GPS carries UTC (PX4 copies it to the fix's time_utc_usec);
* every **receiver sample** HIL_GPS carrying the fault-aware fix (:mod:`jsbnav.sns.model`), the same
  fix the samples table records and the aircraft's property tree holds;
* a HEARTBEAT once a second of simulated time.

It takes HIL_ACTUATOR_CONTROLS, MANUAL_CONTROL and RC_CHANNELS_OVERRIDE and sets JSBSim's control
properties through the aircraft's mapping file (:mod:`jsbnav.sim.controls`).

**Lockstep** (the default) starts the way PX4's own simulators start it, because PX4 sends no
HIL_ACTUATOR_CONTROLS until its start-up has finished, and its start-up needs its clock (which
follows HIL_SENSOR) to move: a simulator that waited for the answer to its first frame would wait
forever (PX4's Gazebo bridge runs freely until the first actuator message, then locks; measured
with PX4 v1.16 main, see ../shared/sitl/README.md):

* **not connected yet**: jsbnav waits up to ``connect_timeout_s`` for a controller, without
  advancing the flight, and sends the first frame again to every controller that connects;
* **start-up**: while connected and not yet answering, frames go out at the wall clock's pace
  (real time, each frame's messages as in lockstep) and the flight advances; the first
  HIL_ACTUATOR_CONTROLS ends the start-up, and the summary's ``lockstep_started_at_s`` says when.
  No answer within ``connect_timeout_s`` of the connection is an error;
* **locked**: after a frame's HIL_SENSOR the simulation waits for the controller's answer, the
  first HIL_ACTUATOR_CONTROLS stamped with that frame's time or later (or unstamped, ``time_usec``
  0). Older answers still set the controls but do not release the frame (``stale_answers``), so a
  controller can never get a frame ahead;
* **silent** for ``timeout_s`` once locked: the run ends as failed, with a one-line error naming
  the time; every sample recorded up to then is kept, as with any failed run;
* **disconnected**: jsbnav waits ``timeout_s`` for it (or another controller) to connect again,
  sends it the frame it is waiting on, and goes on where the flight stopped; otherwise as silent.

**Free-running** (``lockstep = false``): frames go out at the simulation's pace (locked to the
wall clock with ``--realtime``), the newest controls are applied whenever they arrive, and a silent
controller only leaves the controls where they were.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import FlightError, RunInterrupted
from ..mavlink.encode import Encoder
from ..mavlink.stream import Streamer
from ..records.summary import nearest_rank
from ..samples import Sample
from ..sim.controls import BoundControls
from ..sim.flight import Flight
from ..sim.script import whole_steps
from ..sim.sensors import SensorModel, SensorNoise

__all__ = ["BOOT_BEFORE_START_S", "DEFAULT_HIL_URL", "HilConfig", "HilSimulator", "boot_time_us", "steps_per_frame"]

DEFAULT_HIL_URL = "tcpin:127.0.0.1:4560"  # PX4's simulator_mavlink connects here (to localhost); tcpin:0.0.0.0:4560 takes a HIL from the network
_INT16_MAX = 32767  # MANUAL_CONTROL: an axis that is not used
# RC_CHANNELS_OVERRIDE's values that are not a PWM: channels 1-8 take 0 (release to the RC) and
# UINT16_MAX (ignore); channels 9-18 take 0 and UINT16_MAX (ignore) and UINT16_MAX - 1 (release).
_RC_NO_CHANGE_1_8 = (0, 65535)
_RC_NO_CHANGE_9_18 = (0, 65534, 65535)
_WAIT_SLICE_S = 0.1  # how long one wait blocks before the stop request and the peers are looked at
_SPIN_S = 0.0005  # how long a lockstep frame polls for its answer before it blocks
BOOT_BEFORE_START_S = 1.0  # the simulated boot, before t = 0 (boot_time_us)


@dataclass(frozen=True)
class HilConfig:
    url: str = DEFAULT_HIL_URL
    lockstep: bool = True
    # lockstep: send a frame's sensors and step the flight at once, taking the controller's answer
    # to them before the next frame (the controller computes while the flight steps; its controls act
    # one frame later); False: wait for the answer before the frame's steps
    pipelined: bool = False
    timeout_s: float = 5.0  # lockstep: a controller silent (or gone) this long ends the run
    connect_timeout_s: float = 60.0  # lockstep: how long to wait for the first answer
    sensor_rate_hz: float | None = None  # None: every FDM step
    state_quaternion: bool = False  # also send the truth as HIL_STATE_QUATERNION every frame
    controls: str | None = None  # a controls file; None: the aircraft's controls.toml
    noise: SensorNoise = field(default_factory=SensorNoise)
    magnetic_field_ned_gauss: tuple[float, float, float] | None = None  # None: IGRF-2020's dipole
    gps: bool = True  # HIL_GPS at the receiver rate; False: PX4's GPS comes another way (jsbnav px4 --gps: its gps driver)


def boot_time_us(t_s: float) -> int:
    """The simulator's clock, in HIL_SENSOR and HIL_STATE_QUATERNION: microseconds since a simulated
    boot :data:`BOOT_BEFORE_START_S` before t = 0. PX4 in lockstep sets its own monotonic clock to
    HIL_SENSOR's time (px4_clock_settime), as from Gazebo's or SIH's simulated time: a Unix time there
    would put PX4 56 years after its boot, and a 0 is what PX4 reads as "no timestamp"."""
    return round((t_s + BOOT_BEFORE_START_S) * 1e6)


def steps_per_frame(fdm_rate_hz: float, steps_per_sample: int, sensor_rate_hz: float | None) -> int:
    """FDM steps in one HIL frame; a FlightError unless the sensor rate divides the FDM rate and a
    receiver period is a whole number of frames."""
    if sensor_rate_hz is None:
        return 1
    whole = whole_steps(fdm_rate_hz / sensor_rate_hz)
    if whole is None:
        raise FlightError(f"hil.sensor_rate_hz = {sensor_rate_hz:g} Hz must be the FDM rate {fdm_rate_hz:.6g} Hz or a divisor of it")
    if steps_per_sample % whole:
        raise FlightError(f"hil.sensor_rate_hz = {sensor_rate_hz:g} Hz: a receiver period of {steps_per_sample} "
                          f"FDM steps is not a whole number of {whole}-step frames")
    return whole


class HilSimulator:
    """The HIL side of one run: :meth:`frame` before every frame, :meth:`consume` every sample."""

    def __init__(self, config: HilConfig, flight: Flight, streamer: Streamer, controls: BoundControls, seed: int,
                 clock: Callable[[], float] = time.monotonic):
        if streamer.hil_link is None:
            raise ValueError("the streamer has no HIL link")
        self.config = config
        self.flight = flight
        self.streamer = streamer
        self.controls = controls
        self.sensors = SensorModel(config.noise, seed, config.magnetic_field_ned_gauss)
        # Its own encoder: the HIL link's messages have their own sequence numbers, so that neither the
        # controller nor a ground station on an output sees the other's messages as lost packets.
        self.encoder = Encoder(streamer.system_id, streamer.component_id, streamer.start_unix_s, streamer.receiver)
        self.link = streamer.hil_link
        self.clock = clock
        self.steps_per_frame = steps_per_frame(flight.info.fdm_rate_hz, flight.info.steps_per_sample, config.sensor_rate_hz)
        self.stop_reason: Callable[[], str | None] = lambda: None
        self.peer_check: Callable[[], None] = lambda: None  # raises when the controller's process has ended
        streamer.on_hil_message = self._on_message
        self.frames = 0
        self.received: Counter[str] = Counter()
        self.stale_answers = 0
        self.resent_frames = 0
        self.wait_s = array("d")  # lockstep: wall time each frame waited for its answer (8 bytes a frame)
        self.waited_s = 0.0  # lockstep: all the wall time waited for the controller, its start-up included (timing_counters)
        self.locked_wait_s = 0.0  # lockstep: their sum over the frames after the start-up (the controller's share of the wall)
        self.events: list[dict[str, Any]] = []
        self._frame_usec = 0
        self._frame_packets: list[tuple[str, bytes]] = []
        self._last_gps: tuple[float, bytes] = (-1.0, b"")
        self._pending: list[tuple[str, bytes]] = []  # HIL_GPS waiting for the next frame's write
        self._answered = False
        self._ever_answered = False
        self._outstanding_t: float | None = None  # pipelined: the time of the frame whose answer is still to come
        self.lockstep_started_at_s: float | None = None  # simulated time of the first answer (lockstep)
        self.startup_frames = 0  # frames released at the wall clock's pace before the first answer
        self.startup_wall_s: float | None = None  # wall time from the first frame to the first answer
        self.earlier_frame_answers = 0  # free-running: answers to an earlier frame (normal there)
        self._startup_wall0: float | None = None
        self._connected_wall0: float | None = None
        self._connected_sim0 = 0.0
        self._next_heartbeat_s = 0.0
        self._peers = 0

    # -- the runner's FrameDriver -------------------------------------------------------------
    def start(self, flight: Flight, stop_reason: Callable[[], str | None]) -> tuple[Callable[[], None], int]:
        self.stop_reason = stop_reason
        if self.config.lockstep:
            self.streamer.say(f"HIL: waiting up to {self.config.connect_timeout_s:g} s for a controller on {self.link.url} "
                              "(PX4 SITL connects to TCP 4560 + its instance)")
        return self.frame, self.steps_per_frame

    def finish(self) -> None:
        self.flush()

    # -- per frame and per sample --------------------------------------------------------------
    def frame(self) -> None:
        """Send this frame's sensors and, in lockstep, wait until the controller has answered them
        (pipelined: answered the frame before, which it computed while the flight made its steps)."""
        if self._outstanding_t is not None:
            self._await_answer(self._outstanding_t)
            self._outstanding_t = None
        state = self.flight.body_state()
        t = state.time_s
        enc = self.encoder
        packets = []
        if t + 1e-9 >= self._next_heartbeat_s:
            self._next_heartbeat_s = math.floor(t + 1e-9) + 1.0
            packets.append(("HEARTBEAT", enc.heartbeat()))
        boot_us = boot_time_us(t)
        packets.append(("HIL_SENSOR", enc.hil_sensor(boot_us, self.sensors.read(state))))
        if self.config.state_quaternion:
            packets.append(("HIL_STATE_QUATERNION", enc.hil_state_quaternion(boot_us, state)))
        self._frame_usec = boot_us
        self._frame_packets = packets
        self._answered = False
        self.streamer.send_hil(self._pending + packets, t)  # the fix of this time first, as it was made first
        self._pending = []
        self._peers = self._peer_key()  # whoever is connected now has this frame
        self.frames += 1
        if not self.config.lockstep:
            self.streamer.poll(t)
        elif self._ever_answered:
            if self.config.pipelined:
                self._outstanding_t = t  # its answer is taken before the next frame
            else:
                self._await_answer(t)
        else:
            started = self.clock()
            self._start_up(t)
            self.waited_s += self.clock() - started

    def timing_counters(self) -> tuple[float, float]:
        """(0: its FDM steps are the flight's own, s waited for the controller: its start-up at the
        wall clock's pace, then each frame's answer) so far: the run's timing (:mod:`jsbnav.run_timing`)."""
        return 0.0, self.waited_s

    def consume(self, sample: Sample) -> None:
        """HIL_GPS with the receiver's fault-aware fix, at the receiver rate; it goes out with the
        frame that follows (in the same write), or with :meth:`flush` after the last sample."""
        if not self.config.gps:
            return
        fix = sample.fix
        if not fix.withheld:  # a withheld fix (jsbnav.sns.time_faults): nothing goes out
            packet = self.encoder.hil_gps(fix)
            self._pending.append(("HIL_GPS", packet))
            self._last_gps = (fix.time_s, packet)
        if sample.fix2 is not None and not sample.fix2.withheld:  # a second receiver: PX4's GPS 2 (HIL_GPS id 1)
            self._pending.append(("HIL_GPS", self.encoder.hil_gps(sample.fix2, gps_id=1)))

    def flush(self) -> None:
        """Send what waits for a frame that will not come (the last sample's HIL_GPS)."""
        if self._pending:
            self.streamer.send_hil(self._pending, self._last_gps[0])
            self._pending = []

    def _start_up(self, t: float) -> None:
        """Before the controller's first answer: wait for a controller to connect (the flight does not
        advance without one), then release frames at the wall clock's pace until it answers."""
        now = self.clock()
        if self._startup_wall0 is None:  # the very first frame
            self._startup_wall0 = now
        waiting_since = self._startup_wall0 if self._connected_wall0 is None else now  # or since it went away
        while self.link.peers == 0 and not self._ever_answered:
            if (reason := self.stop_reason()) is not None:
                raise RunInterrupted(reason)
            self.peer_check()
            if self.clock() - waiting_since >= self.config.connect_timeout_s:
                raise FlightError(self._timeout_message(t, self.config.connect_timeout_s))
            self.streamer.wait_hil(_WAIT_SLICE_S)
            self.streamer.poll(t)
            self._resend_to_new_peers(t)
        if self._ever_answered:
            return
        now = self.clock()
        if self._connected_wall0 is not None and now - waiting_since > _WAIT_SLICE_S / 2:  # it came back: start-up again
            self._connected_wall0, self._connected_sim0 = now, t
        if self._connected_wall0 is None:
            self._connected_wall0, self._connected_sim0 = now, t
            self.wait_s.append(now - self._startup_wall0)  # frame 0 waited this long for its controller
        elif now - self._connected_wall0 >= self.config.connect_timeout_s:
            raise FlightError(self._startup_timeout_message(t))
        self._resend_to_new_peers(t)
        # Real time: this frame is released one frame period after the previous one.
        due = self._connected_wall0 + (t - self._connected_sim0) + self.steps_per_frame / self.flight.info.fdm_rate_hz
        while not self._ever_answered and (left := due - self.clock()) > 0:
            if (reason := self.stop_reason()) is not None:
                raise RunInterrupted(reason)
            self.peer_check()
            self.streamer.wait_hil(min(_WAIT_SLICE_S, left))
            self.streamer.poll(t)
        self.streamer.poll(t)
        self.startup_frames += 1

    def _startup_timeout_message(self, t: float) -> str:
        return (f"HIL: the controller on {self.link.url} connected but sent no HIL_ACTUATOR_CONTROLS in "
                f"{self.config.connect_timeout_s:g} s of free-running start-up (hil.connect_timeout_s; "
                f"t = {t:.3f} s); is it the autopilot, and does its start-up finish?")

    def _await_answer(self, t: float) -> None:
        started = self.clock()
        self.streamer.poll(t)
        # A controller on the same machine answers in a fraction of a millisecond: look for the answer
        # without sleeping for that long (a sleeping core takes ~0.1 ms to wake), then block.
        spin_until = started + _SPIN_S
        while not self._answered and self.clock() < spin_until:
            self.streamer.poll(t)
        while not self._answered:
            if (reason := self.stop_reason()) is not None:
                raise RunInterrupted(reason)
            self.peer_check()
            self._resend_to_new_peers(t)
            now = self.clock()
            waited = now - started
            limit = self.config.timeout_s
            if waited >= limit:
                raise FlightError(self._timeout_message(t, limit))
            self.streamer.wait_hil(min(_WAIT_SLICE_S, limit - waited))
            self.streamer.poll(t)
        waited = self.clock() - started
        self.wait_s.append(waited)
        self.locked_wait_s += waited
        self.waited_s += waited

    def _peer_key(self) -> int:
        """Changes whenever a controller connects: accepted clients (TCP server), else peers."""
        return getattr(self.link, "accepted", None) or self.link.peers

    def _resend_to_new_peers(self, t: float) -> None:
        """A controller that connected while we waited has not seen the frame it is to answer."""
        key = self._peer_key()
        if key != self._peers:
            self._peers = key
            if self.link.peers:
                self.resent_frames += 1
                gps_t, gps = self._last_gps
                again = list(self._frame_packets)
                if gps and abs(gps_t - t) < 1e-9:  # the fix of this very time went out before it connected
                    again.insert(0, ("HIL_GPS", gps))
                self.streamer.send_hil(again, t)
                self._event(t, "a controller connected; it was sent the frame being waited on")

    def _timeout_message(self, t: float, limit: float) -> str:
        url = self.link.url
        if not self._ever_answered:
            return (f"HIL: no controller answered the first frame on {url} within {limit:g} s "
                    "(hil.connect_timeout_s); is the autopilot running and pointed at it?")
        gone = " (it disconnected and did not come back)" if self.link.peers == 0 else ""
        return (f"HIL lockstep: the controller stopped answering at t = {t:.3f} s: no HIL_ACTUATOR_CONTROLS for "
                f"{limit:g} s (hil.timeout_s){gone}; the samples before it are kept")

    def _event(self, t: float, text: str) -> None:
        self.events.append({"time_s": t, "event": text})

    # -- what the controller sends ------------------------------------------------------------
    def _on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            controls = msg.controls
            self.controls.apply("hil_actuator", lambda i: controls[i])
            self.received[kind] += 1
            if not self._ever_answered:  # the end of its start-up: lockstep from the next frame on
                self._ever_answered = self._answered = True
                if self._startup_wall0 is not None:
                    self.startup_wall_s = self.clock() - self._startup_wall0
                t = self.flight.body_state().time_s
                self.lockstep_started_at_s = t if self.config.lockstep else None
                self._event(t, "the controller answered; lockstep running" if self.config.lockstep
                            else "the controller answered")
            elif msg.time_usec == 0 or msg.time_usec >= self._frame_usec:
                self._answered = True
            elif self.config.lockstep:
                self.stale_answers += 1
            else:
                self.earlier_frame_answers += 1
        elif kind == "MANUAL_CONTROL":
            axes = (msg.x, msg.y, msg.z, msg.r)
            self.controls.apply("manual_control", lambda i: None if axes[i] == _INT16_MAX else axes[i])
            self.received[kind] += 1
        elif kind == "RC_CHANNELS_OVERRIDE":
            if msg.target_system not in (0, self.streamer.system_id):
                return  # meant for another vehicle
            self.controls.apply("rc_override", lambda i: _rc_value(msg, i))
            self.received[kind] += 1

    def close(self) -> None:
        """Nothing of its own to close: the HIL link is the streamer's."""

    def summary(self) -> dict[str, Any]:
        return {"driver": self.driver_summary()}

    def driver_summary(self) -> dict[str, Any]:
        waits = np.frombuffer(self.wait_s, dtype=float) if len(self.wait_s) else None
        pick = (lambda q: nearest_rank(waits, q)) if waits is not None else (lambda q: None)
        return {
            "kind": "px4_hil",
            "url": self.config.url,
            "lockstep": self.config.lockstep,
            "pipelined": self.config.lockstep and self.config.pipelined,
            "timeout_s": self.config.timeout_s,
            "connect_timeout_s": self.config.connect_timeout_s,
            "sensor_rate_hz": self.flight.info.fdm_rate_hz / self.steps_per_frame,
            "fdm_steps_per_frame": self.steps_per_frame,
            "frames": self.frames,
            # lockstep: the simulated time of the controller's first answer, and the frames released at
            # the wall clock's pace before it (its start-up); None when it never answered
            "lockstep_started_at_s": self.lockstep_started_at_s,
            "startup_frames": self.startup_frames,
            "startup_wall_s": self.startup_wall_s,
            "received": dict(self.received),
            # lockstep: answers stamped before the frame waited on (they set the controls, release nothing)
            "stale_answers": self.stale_answers,
            # free-running: answers to an earlier frame than the newest sent, normal when frames outpace them
            "answers_to_earlier_frames": self.earlier_frame_answers,
            "frames_resent_to_new_controllers": self.resent_frames,
            # wall time a frame waited for its answer (the controller's own time plus the round trip)
            "answer_wait_p50_s": pick(0.5),
            "answer_wait_p99_s": pick(0.99),
            "answer_wait_max_s": float(waits.max()) if waits is not None else None,
            # lockstep: all the wall time the frames after the start-up waited for their answers
            "answer_wait_total_s": self.locked_wait_s,
            "events": self.events,
        }


def _rc_value(msg, channel: int) -> float | None:
    raw = getattr(msg, f"chan{channel}_raw", 0)
    return None if raw in (_RC_NO_CHANGE_1_8 if channel <= 8 else _RC_NO_CHANGE_9_18) else float(raw)
