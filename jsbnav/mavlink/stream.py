"""Streaming a run as MAVLink: which messages at which rates, to which links, and the telemetry log.

A profile chooses the message set (:data:`PROFILES`); each message's rate can be overridden
(0 turns it off). Rates are in Hz, at most the receiver rate: a message goes out on the first
receiver sample at or after the start of each of its periods. Everything sent, and every valid message
received from a consumer, goes into the run's ``telemetry.tlog`` with the simulated time as its
timestamp. Received messages are known by pymavlink's ``ardupilotmega`` dialect (``common`` and
ArduPilot's own messages, such as EKF_STATUS_REPORT), so an autopilot's telemetry is logged rather
than counted as garbage; what the outputs' consumers send is recorded without decoding (split into
packets by their headers, CRC checked: :mod:`jsbnav.mavlink.packets`), and decoded only where
jsbnav reads it (a STATUSTEXT for the summary, a request it answers); the HIL link's messages are
decoded, for the HIL simulator reads them all. Bytes that do not parse as MAVLink are counted and reported once per link.

What consumers send is read once a sample (:meth:`Streamer.poll`), in pieces of at most
``READ_PIECE`` bytes, at most ``READ_BUDGET`` bytes a link. A run paced to the wall clock
(``realtime``) also gives reading a time budget: ``READ_SHARE`` of the sample's wall-clock period,
shared among the links (link i may read until i + 1 of n shares of it are used). Reading stops at
the first piece that would start after its share, once every link has parsed one piece in the sample
(none is starved), so reading takes at most the budget plus n + 1 pieces (each a read of the link
and the parse of at most READ_PIECE bytes); what is left waits in the socket, where the kernel
drops UDP datagrams once its receive buffer is full (counted per link) and TCP holds the sender
back. A run that is not paced (as fast as possible, lockstep) reads up to the byte budget: an
autopilot's telemetry is never cut there.

A ground station's standard requests get the answers a sensor gives (:meth:`Encoder.answer
<jsbnav.mavlink.encode.Encoder.answer>`): PARAM_REQUEST_LIST and PARAM_REQUEST_READ one PARAM_VALUE
with param_count 0 (no parameters), MISSION_REQUEST_LIST a MISSION_COUNT of 0 (of the mission type
asked for), COMMAND_LONG and COMMAND_INT a COMMAND_ACK with MAV_RESULT_UNSUPPORTED (jsbnav carries
out no command), FILE_TRANSFER_PROTOCOL a NAK with "unknown command" (no FTP server). A request is
jsbnav's when its target is jsbnav's system and one of its components that send a HEARTBEAT on the
links (the profile's component; the ground truth's 25, and 27 with a second receiver, when the truth
goes on the links), which answers; speaking as the aircraft itself (component 1, the generic
profile) jsbnav's system is its own, and what is broadcast to it (target system 0 or jsbnav's,
target component 0) is answered by component 1. As a GPS inside an autopilot's system (component
220: the ardupilot and px4 profiles) it answers only what is addressed to it: the autopilot answers
for its system. Answers go out on the link the request came in on, at once (in the sample that read
it: simulated time), and into the telemetry log after the request; nothing else is read on the HIL
link. Without requests nothing of this runs: a sample's cost is what it was.
"""

from __future__ import annotations

import math
import select
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2_received
from pymavlink.dialects.v20 import development as mavlink2  # common and more (jsbnav.mavlink.encode)

from ..errors import ConfigError
from ..gnss_time import DEFAULT_START_UTC, parse_utc
from ..samples import RECEIVER_NO_FIX, ErrorSample, Fix, Sample, TruthSample
from ..sns.channels import REFERENCE_SPEED
from ..sns.receiver import ReceiverConfig, make_fix
from .encode import ANSWERED, SECOND_TRUTH_COMPONENT_ID, TRUTH_COMPONENT_ID, Encoder
from .link import Link, LinkError, check_url, open_link
from .packets import PacketSplitter, message_class, packet_header
from .tlog import TlogWriter

__all__ = ["PROFILES", "MESSAGES", "MavlinkConfig", "MessageReader", "Streamer", "text_field"]

RECEIVER_RATE = None  # in PROFILES: "at the receiver rate"
PROFILES: dict[str, dict[str, float | None]] = {
    # A ground station, an integrity monitor, MAVSDK: raw GPS, the receiver's jamming and spoofing states, a position.
    "generic": {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": RECEIVER_RATE, "GNSS_INTEGRITY": RECEIVER_RATE,
                "GLOBAL_POSITION_INT": RECEIVER_RATE},
    # ArduPilot's external GPS (GPS1_TYPE = 14): healthy only at about 5 Hz or faster.
    "ardupilot": {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "GPS_INPUT": RECEIVER_RATE},
    # PX4 SITL/HIL: HIL_GPS as simulator_mavlink reads it.
    "px4": {"HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0, "HIL_GPS": RECEIVER_RATE},
}
MESSAGES = ("HEARTBEAT", "SYSTEM_TIME", "GPS_RAW_INT", "GNSS_INTEGRITY", "GPS_INPUT", "HIL_GPS", "GLOBAL_POSITION_INT")
_FIX_MESSAGES = frozenset({"GPS_RAW_INT", "GNSS_INTEGRITY", "GPS_INPUT", "HIL_GPS", "GLOBAL_POSITION_INT"})  # not sent of a withheld fix
# The source component each profile speaks as: the vehicle itself, or a GPS inside it.
DEFAULT_COMPONENT = {"generic": mavlink2.MAV_COMP_ID_AUTOPILOT1, "ardupilot": mavlink2.MAV_COMP_ID_GPS, "px4": mavlink2.MAV_COMP_ID_GPS}



@dataclass(frozen=True)
class MavlinkConfig:
    profile: str = "generic"
    outputs: tuple[str, ...] = ()
    system_id: int = 1
    component_id: int | None = None  # None: the profile's
    start_time_utc: str = DEFAULT_START_UTC
    ground_truth: bool = True
    # The ground truth (and SYSTEM_TIME) on the links, or in the telemetry log only. None: the
    # profile's choice, off for ``ardupilot``: its outputs are the autopilot's GPS port, and ArduPilot
    # forwards what arrives there to its ground stations as if the vehicle had said it.
    ground_truth_on_links: bool | None = None
    rates_hz: tuple[tuple[str, float], ...] = ()  # overrides of the profile's rates
    tlog: bool = True  # every run writes telemetry.tlog unless this is false

    def __post_init__(self):
        if self.profile not in PROFILES:
            raise ConfigError("profile", f"must be one of {', '.join(PROFILES)}, got {self.profile!r}")
        if not 1 <= self.system_id <= 255:
            raise ConfigError("system_id", f"must be in 1..255, got {self.system_id!r}")
        if self.component_id is not None and not 1 <= self.component_id <= 255:
            raise ConfigError("component_id", f"must be in 1..255, got {self.component_id!r}")
        parse_utc(self.start_time_utc)
        for url in self.outputs:  # what the run would refuse, refused when the scenario is read
            try:
                check_url(url)
            except LinkError as exc:
                raise ConfigError("outputs", f"has {exc}") from None
        for name, rate in self.rates_hz:
            if name not in MESSAGES:
                raise ConfigError(f"rates_hz.{name}", f"is not a message jsbnav sends (one of {', '.join(MESSAGES)})")
            if not rate >= 0:
                raise ConfigError(f"rates_hz.{name}", f"must be >= 0 Hz (0 turns it off), got {rate!r}")

    @property
    def truth_on_links(self) -> bool:
        return self.profile != "ardupilot" if self.ground_truth_on_links is None else self.ground_truth_on_links

    def rates(self, receiver_rate_hz: float) -> dict[str, float]:
        """Message -> rate in Hz after the profile and the overrides; messages turned off are left out.

        A message is sent on the first receiver sample at or after each multiple of its period, so
        a rate need not divide the receiver rate, but it cannot exceed it.
        """
        # The profile's rates, capped at the receiver rate (a 0.5 Hz receiver beats at 0.5 Hz) ...
        rates = {name: receiver_rate_hz if rate is None else min(rate, receiver_rate_hz) for name, rate in PROFILES[self.profile].items()}
        for name, rate in self.rates_hz:  # ... and the overrides, which must fit
            # 1e-4: the receiver rate flown may be a hair below the one asked for (whole FDM steps, jsbnav.sim.script)
            if rate > receiver_rate_hz * (1 + 1e-4):
                raise ConfigError(f"rates_hz.{name}", f"cannot exceed the receiver rate {receiver_rate_hz:g} Hz (there is no newer fix to send), got {rate:g} Hz")
            rates[name] = min(rate, receiver_rate_hz)
        return {name: float(rate) for name, rate in rates.items() if rate > 0}


@dataclass
class StreamStats:
    sent: Counter = field(default_factory=Counter)
    received: Counter = field(default_factory=Counter)
    garbage_bytes: int = 0  # bytes that did not parse, and frames of unknown messages (no CRC check possible)
    speed_clamped_samples: int = 0  # W_m < 0 sent as 0 (near standstill)
    received_not_logged: int = 0  # valid messages past a link's LOG_BUDGET in one sample: counted, not logged
    # Reading under a time budget (paced runs): wall-clock seconds spent reading in all, in the
    # sample that spent most, in the longest single step (one read of a link and one piece parsed),
    # and how many samples stopped at the budget with something left to read.
    read_s: float = 0.0
    read_s_max: float = 0.0
    read_step_s_max: float = 0.0
    read_stopped_samples: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)
    statustext: list[dict[str, Any]] = field(default_factory=list)  # the first STATUSTEXT_KEPT received


class MessageReader:
    """Decodes what arrives into MAVLink messages, with one robust parser per source (a link and a
    peer on it), so that two streams never mix: pymavlink's own framing (``MAVLink.parse_buffer`` of
    a parser with ``robust_parsing``, which turns what is not MAVLink into BAD_DATA instead of
    raising). The ardupilotmega dialect, a superset of common, knows what autopilots send
    (EKF_STATUS_REPORT); frames that do not parse, and frames of ids it does not know (whose CRC
    cannot be checked), are garbage."""

    def __init__(self):
        self._parsers: dict[object, Any] = {}

    def decode(self, source: object, data: bytes) -> tuple[list, int]:
        """(the valid messages, the garbage bytes) in ``data`` from ``source``."""
        parser = self._parsers.get(source)
        if parser is None:
            parser = self._parsers[source] = mavlink2_received.MAVLink(None)
            parser.robust_parsing = True
        try:
            messages = parser.parse_buffer(data) or ()
        except mavlink2_received.MAVError:  # robust parsing makes BAD_DATA of what does not parse: not expected
            return [], len(data)
        good, garbage = [], 0
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                garbage += len(msg.get_msgbuf())
            else:
                good.append(msg)
        return good, garbage


class Streamer:
    """Encodes each receiver sample's messages, sends them on every link, logs both directions."""

    def __init__(self, config: MavlinkConfig, receiver: ReceiverConfig, nominal_speed_std_mps: float,
                 receiver_rate_hz: float, tlog_path: Path | None, report: Callable[[str], None],
                 clock: Callable[[], float] = time.monotonic, hil_url: str | None = None,
                 second_receiver: ReceiverConfig | None = None, realtime: float | None = None,
                 in_flight_time: bool = False):
        """``second_receiver``: the configuration of a second receiver, whose fixes go out as GPS 2
        (GPS2_RAW, GPS_INPUT gps_id 1, HIL_GPS id 1) with its ground truth from component 27.
        ``realtime``: the run is paced to the wall clock at this factor, and reading what consumers
        send gets ``READ_SHARE`` of each sample's wall-clock period (see the module docstring).
        ``in_flight_time``: the outputs' peer is an autopilot in lockstep with the flight, whose time
        is the flight's: a TCP client among them retries its connection every second of that, not of
        ``clock`` (at 60x real time a wall second is a minute of the autopilot's, which flew that long
        without jsbnav's GPS). The HIL link keeps ``clock``: the flight waits for it."""
        self.config = config
        self.receiver = receiver
        self.nominal_std = nominal_speed_std_mps
        self.start_unix_s = parse_utc(config.start_time_utc)
        component = config.component_id or DEFAULT_COMPONENT[config.profile]
        self.encoder = Encoder(config.system_id, component, self.start_unix_s, receiver)
        self.rates_hz = config.rates(receiver_rate_hz)
        self._sent_periods = {name: 0 for name in self.rates_hz}  # periods started so far, per message
        self.stats = StreamStats()
        self._report_line = report
        self._sim_t = 0.0
        self._log_budget = self.LOG_BUDGET
        self._receiver_rate_hz = receiver_rate_hz
        # None: not paced, no time budget. Else seconds of wall clock per sample for reading.
        self.read_budget_s = None if realtime is None else self.READ_SHARE / (receiver_rate_hz * realtime)
        self._window = -1  # the receiver sample whose time budget is being spent
        self._window_read_s = 0.0
        self._window_stopped = False
        self.system_id, self.component_id = config.system_id, component
        self.links: list[Link] = []
        # The simulator link of PX4's HIL (jsbnav.autopilots.px4_hil): its own messages, not the profile's.
        self.hil_link: Link | None = None
        self.on_hil_message: Callable[[Any], None] | None = None
        self.tlog = None
        # Per link: what was read and not parsed yet ([peer, bytes, offset]; parsed first next time),
        # the last sample in which it parsed a piece (each link parses one in every sample), and
        # at close what it left unread (read and not parsed, or waiting in a TCP socket).
        self._pending: list[deque] = []
        self._stepped: list[int] = []
        self._unread_bytes: list[int] = []
        self._closed = False
        try:  # the links first: a bad connection string leaves no half-made log behind
            outputs_clock, unit = ((lambda: self._sim_t), "s of flight time") if in_flight_time else (clock, "s")
            for url in config.outputs:
                self.links.append(open_link(url, self._report, outputs_clock, unit))
            if hil_url is not None:  # it carries the lockstep itself: the flight's time stands still until it is up
                self.hil_link = open_link(hil_url, self._report, clock)
            self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        except BaseException:
            self.close()
            raise
        self._reader = MessageReader()  # one parser per link and peer: streams never mix
        self._splitters: dict[tuple[int, object], PacketSplitter] = {}  # the outputs' packets, per link and peer (_record)
        self._pending = [deque() for _ in self._all_links()]
        self._stepped = [-1] * len(self._pending)
        self._unread_bytes = [0] * len(self._pending)
        # The components whose HEARTBEAT goes out on the links, which answer requests addressed to them; as the
        # aircraft itself (component 1) jsbnav's system is its own and answers what is broadcast to it too
        truth = config.ground_truth and config.truth_on_links
        self._own_components = frozenset({component, *((TRUTH_COMPONENT_ID,) if truth else ()),
                                          *((SECOND_TRUTH_COMPONENT_ID,) if truth and second_receiver is not None else ())})
        self._answers_broadcasts = component == mavlink2.MAV_COMP_ID_AUTOPILOT1
        self._home_alt_msl_m: float | None = None
        self.telemetry_s = 0.0  # wall time reading what the links sent, a sample at a time (jsbnav.run_timing)
        self._logged: list[bytes] = []
        self._receiver_truth = receiver.has_events  # the receiver's events are ground truth too
        self._second_truth = second_receiver is not None and second_receiver.has_events
        # Spoofing, time and output faults' ground truth (jsbnav.sns.spoofing, jsbnav.sns.time_faults): (spoofing, time faults)
        self._fault_truth = (receiver.has_spoofing, receiver.has_time_faults)
        self._second_fault_truth = (False, False) if second_receiver is None else (second_receiver.has_spoofing,
                                                                                   second_receiver.has_time_faults)
        self._jamming_truth = receiver.jamming is not None  # a jammed receiver's jamming is ground truth too
        self._second_jamming_truth = second_receiver is not None and second_receiver.jamming is not None

    def say(self, line: str) -> None:
        """One line to the run's reporter (stderr for ``jsbnav run``), recorded in the summary's events."""
        self.stats.events.append({"time_s": self._sim_t, "link": None, "event": line})
        self._report_line(line)

    def _report(self, url: str, message: str) -> None:
        self.stats.events.append({"time_s": self._sim_t, "link": url, "event": message})
        self._report_line(f"{url}: {message}")

    def _send(self, name: str, packet: bytes, on_links: bool = True) -> None:
        """On every link (unless not ``on_links``: the log only), and into the log (at the end of
        :meth:`emit`, with the sample's other packets, in the order sent)."""
        if on_links:
            for link in self.links:
                link.send(packet)
        self._logged.append(packet)
        self.stats.sent[name] += 1

    def _send_many(self, name: str, packets: list[bytes], on_links: bool = True) -> None:
        """As many :meth:`_send` calls, in order (the ground truth: four messages a channel a sample)."""
        if on_links:
            for link in self.links:
                for packet in packets:
                    link.send(packet)
        self._logged += packets
        self.stats.sent[name] += len(packets)

    def _send_output(self, fix: Fix, fix2: Fix | None, name: str, encode: Callable[[Fix], bytes],
                     name2: str, encode2: Callable[[Fix], bytes]) -> None:
        """A receiver message of each receiver's fix, the first receiver's as ``name`` and the second's
        (if any) as ``name2``; a withheld fix (an output fault, jsbnav.sns.time_faults) sends none."""
        if not fix.withheld:
            self._send(name, encode(fix))
        if fix2 is not None and not fix2.withheld:
            self._send(name2, encode2(fix2))

    def _due(self, name: str, t_s: float) -> bool:
        """True on the first sample at or after the start of each of the message's periods."""
        n = self._sent_periods[name]
        if t_s + 1e-9 < n / self.rates_hz[name]:
            return False
        self._sent_periods[name] = int(t_s * self.rates_hz[name] + 1e-9) + 1
        return True

    # -- the run's output (jsbnav.pipeline) ------------------------------------------------------
    def consume(self, sample: Sample) -> None:
        """One receiver sample: send the messages due, then read what the consumers sent (a stream
        without links, the log of the table's helper, has nothing to read)."""
        self.emit(sample.truth, sample.errors, sample.fix, sample.errors2, sample.fix2)
        if self._pending:
            reading = time.perf_counter()
            self.poll(sample.truth.time_s)
            self.telemetry_s += time.perf_counter() - reading

    def summary(self) -> dict[str, Any]:
        return {"mavlink": self.mavlink_summary()}

    def emit(self, truth: TruthSample, errors: Mapping[str, ErrorSample], fix: Fix | None = None,
             errors2: Mapping[str, ErrorSample] | None = None, fix2: Fix | None = None) -> None:
        """Send the messages due at this sample; ``errors`` maps channel names to their error samples,
        ``fix`` is the receiver's fix made from them (made here when not given); ``errors2`` and
        ``fix2`` are a second receiver's, sent as GPS 2 beside each GPS message of the first."""
        t = truth.time_s
        self._sim_t = t
        stamp = self.encoder.unix_us(t)
        if self._home_alt_msl_m is None:
            self._home_alt_msl_m = truth.altitude_msl_m
        if fix is None:
            fix = make_fix(truth, errors, self.receiver, self.nominal_std)
        self.stats.speed_clamped_samples += fix.speed_clamped
        enc = self.encoder
        truth_on_links = self.config.truth_on_links
        self._logged = logged = []  # what _send sends, for the log: one write a sample (they share the stamp)
        # The profile's messages go out on the outputs. A HIL run with none encodes none: its log keeps
        # what was sent (the HIL link's) and the truth. Without any link (the offline log of a run
        # that streams nothing) they are encoded as if streamed.
        for name in self.rates_hz if self.links or self.hil_link is None else ():
            if fix.withheld and (fix2 is None or fix2.withheld) and name in _FIX_MESSAGES:
                continue  # the receivers output nothing (jsbnav.sns.time_faults): the next fix output goes out
            if not self._due(name, t):
                continue
            if name == "HEARTBEAT":
                self._send(name, enc.heartbeat())
                if self.config.ground_truth:
                    self._send(name, enc.truth_heartbeat(), truth_on_links)
                    if fix2 is not None:
                        self._send(name, enc.truth_heartbeat(second=True), truth_on_links)
            elif name == "SYSTEM_TIME":
                self._send(name, enc.system_time(t), truth_on_links)
            elif name == "GPS_RAW_INT":
                self._send_output(fix, fix2, name, enc.gps_raw_int, "GPS2_RAW", enc.gps2_raw)
            elif name == "GNSS_INTEGRITY":  # the second receiver's as id 1, as GPS2_RAW is its GPS_RAW_INT
                self._send_output(fix, fix2, name, enc.gnss_integrity, name, lambda f: enc.gnss_integrity(f, receiver_id=1))
            elif name == "GPS_INPUT":
                self._send_output(fix, fix2, name, enc.gps_input, name, lambda f: enc.gps_input(f, gps_id=1))
            elif name == "HIL_GPS":
                self._send_output(fix, fix2, name, enc.hil_gps, name, lambda f: enc.hil_gps(f, gps_id=1))
            elif name == "GLOBAL_POSITION_INT":
                if fix.state != RECEIVER_NO_FIX and not fix.withheld:  # no fix, no position to give
                    self._send(name, enc.global_position_int(fix, self._home_alt_msl_m))
        reference = errors.get(REFERENCE_SPEED.name)
        if reference is not None:  # a measurement, not truth: sent whether or not the truth is
            self._send("NAMED_VALUE_FLOAT", enc.reference_speed(t, getattr(truth, REFERENCE_SPEED.corrupts) + reference.error),
                       truth_on_links)
        if self.config.ground_truth:
            self._send_many("NAMED_VALUE_FLOAT", enc.ground_truth(t, errors), truth_on_links)
            if self._receiver_truth:
                self._send("NAMED_VALUE_FLOAT", enc.receiver_truth(t, fix.state), truth_on_links)
            spoofing, time_faults = self._fault_truth
            if spoofing:
                self._send_many("NAMED_VALUE_FLOAT", enc.spoofing_truth(t, fix), truth_on_links)
            if time_faults:
                self._send_many("NAMED_VALUE_FLOAT", enc.time_fault_truth(t, fix), truth_on_links)
            if self._jamming_truth:
                self._send_many("NAMED_VALUE_FLOAT", enc.jamming_truth(t, fix), truth_on_links)
            if errors2 is not None:
                self._send_many("NAMED_VALUE_FLOAT", enc.ground_truth(t, errors2, second=True), truth_on_links)
                if self._second_truth:
                    self._send("NAMED_VALUE_FLOAT", enc.receiver_truth(t, fix2.state, second=True), truth_on_links)
                spoofing, time_faults = self._second_fault_truth
                if spoofing:
                    self._send_many("NAMED_VALUE_FLOAT", enc.spoofing_truth(t, fix2, second=True), truth_on_links)
                if time_faults:
                    self._send_many("NAMED_VALUE_FLOAT", enc.time_fault_truth(t, fix2, second=True), truth_on_links)
                if self._second_jamming_truth:
                    self._send_many("NAMED_VALUE_FLOAT", enc.jamming_truth(t, fix2, second=True), truth_on_links)
        if self.tlog is not None and logged:
            self.tlog.write_many(stamp, logged)

    READ_BUDGET = 1 << 16  # bytes read per link per sample: a consumer that floods cannot stall the run
    READ_PIECE = 1 << 10  # bytes parsed at once (about 1 ms here): the step in which a time budget is kept
    READ_SHARE = 0.25  # of each sample's wall-clock period, for reading when paced; the rest for the flight and outputs
    LOG_BUDGET = 1 << 14  # bytes of received messages logged per link per sample: a flood cannot fill the disk
    STATUSTEXT_KEPT = 200  # received STATUSTEXT kept in the summary (an autopilot's pre-arm reasons)

    def send_hil(self, packets: list[tuple[str, bytes]], t_s: float) -> None:
        """Send (name, packet) pairs on the HIL link only (HIL_SENSOR and company), in one write,
        and log each: a lockstep frame's messages cost one system call, not three."""
        self.hil_link.send(b"".join(packet for _, packet in packets))
        stamp = self.encoder.unix_us(t_s)
        for name, packet in packets:
            if self.tlog is not None:
                self.tlog.write(stamp, packet)
            self.stats.sent[name] += 1

    def wait_hil(self, timeout_s: float) -> None:
        """Block until the HIL link has something to read, or ``timeout_s`` passes."""
        waitables = self.hil_link.selectables()
        if waitables:
            select.select(waitables, [], [], timeout_s)
        else:  # a TCP client not connected yet: nothing to wait on but the clock
            time.sleep(timeout_s)

    def _all_links(self) -> list[Link]:
        return self.links if self.hil_link is None else [*self.links, self.hil_link]

    def poll(self, t_s: float) -> None:
        """Read what the consumers sent, without blocking; log the valid messages, stamped t_s.

        Paced, within the sample's time budget (the module docstring): several polls in one receiver
        period (a HIL run's frames) share it.
        """
        self._sim_t = t_s
        stamp = self.encoder.unix_us(t_s)
        links = self._all_links()
        if self.read_budget_s is None:
            for index, link in enumerate(links):
                self._read(index, link, stamp, None)
            return
        window = math.floor(t_s * self._receiver_rate_hz + 1e-6)
        if window != self._window:
            self._window, self._window_read_s, self._window_stopped = window, 0.0, False
        left_s = max(self.read_budget_s - self._window_read_s, 0.0)
        start = time.perf_counter()
        for index, link in enumerate(links):
            self._read(index, link, stamp, start + left_s * (index + 1) / len(links))
        self.stats.read_s_max = max(self.stats.read_s_max, self._window_read_s)

    def _read(self, index: int, link: Link, stamp: int, deadline: float | None) -> None:
        """Parse what ``link`` has, a piece at a time: what was left last time first, then new reads,
        until nothing is left, the byte budget is read or (paced) ``deadline`` passes on perf_counter."""
        pending = self._pending[index]
        budget = self.READ_BUDGET
        self._log_budget = self.LOG_BUDGET
        piece = self.READ_PIECE
        stats = self.stats
        if deadline is not None:
            clock = time.perf_counter
            max_bytes = 4 * piece  # a stream is read in small parts when paced: the rest waits in its socket
        else:
            max_bytes = self.READ_BUDGET
        while True:
            if deadline is not None:
                now = clock()
                if now >= deadline and self._stepped[index] == self._window:
                    if pending or link.waiting():
                        if not self._window_stopped:
                            self._window_stopped = True
                            stats.read_stopped_samples += 1
                        link.problem("flood", f"a consumer sends more than jsbnav reads in its time budget "
                                              f"({self.READ_SHARE:.0%} of each sample's wall-clock period when paced); the rest waits "
                                              "in the socket (mavlink.inbound)")
                    return
            if not pending:
                if budget <= 0:
                    link.problem("flood", f"a consumer sends more than jsbnav reads ({self.READ_BUDGET // 1024} KiB per sample); the rest waits")
                    return
                chunks = link.receive_chunks(max_bytes)
                if not chunks:
                    return
                pending.extend([peer, data, 0] for peer, data in chunks)
            item = pending[0]
            peer, data, offset = item
            if offset == 0 and len(data) <= piece:
                part = data
                pending.popleft()
            else:
                part = data[offset:offset + piece]
                item[2] = offset + piece
                if item[2] >= len(data):
                    pending.popleft()
            budget -= len(part)
            self._parse(index, link, peer, part, stamp)
            if deadline is not None:
                self._stepped[index] = self._window
                step_s = clock() - now
                stats.read_s += step_s
                self._window_read_s += step_s
                stats.read_step_s_max = max(stats.read_step_s_max, step_s)

    def _parse(self, index: int, link: Link, peer: object, data: bytes, stamp: int) -> None:
        if link is not self.hil_link:
            self._record(index, link, peer, data, stamp)
            return
        messages, garbage = self._reader.decode((index, peer), data)  # the HIL simulator reads every message
        if garbage:
            self._garbage(link, garbage)
        for msg in messages:
            kind = msg.get_type()
            self.stats.received[kind] += 1
            if kind == "STATUSTEXT":
                self._keep_statustext(msg)
            self._log_received(link, stamp, msg.get_msgbuf())
            if self.on_hil_message is not None:
                self.on_hil_message(msg)

    def _keep_statustext(self, msg: Any) -> None:
        """A STATUSTEXT for the summary, the first STATUSTEXT_KEPT of them."""
        if len(self.stats.statustext) < self.STATUSTEXT_KEPT:
            self.stats.statustext.append({"time_s": self._sim_t, "system": msg.get_srcSystem(), "severity": msg.severity,
                                          "text": text_field(msg.text)})

    def _log_received(self, link: Link, stamp: int, packet: bytes) -> None:
        """A received packet into the telemetry log, within the sample's LOG_BUDGET; past it, counted."""
        if self.tlog is None:
            return
        if len(packet) <= self._log_budget:
            self._log_budget -= len(packet)
            self.tlog.write(stamp, packet)
        else:
            self.stats.received_not_logged += 1
            link.problem("log_flood", f"a consumer sends more than jsbnav logs ({self.LOG_BUDGET // 1024} KiB per sample); "
                                      "the rest is counted (mavlink.received_not_logged), not logged")

    def _garbage(self, link: Link, count: int) -> None:
        self.stats.garbage_bytes += count
        link.problem("garbage", "bytes that are not MAVLink arrived; ignoring them")

    def _record(self, index: int, link: Link, peer: object, data: bytes, stamp: int) -> None:
        """What an output's consumer sent (an autopilot's telemetry), recorded without decoding: split
        into whole packets by their headers, CRC checked (:class:`~jsbnav.mavlink.packets.PacketSplitter`),
        counted by name and logged as received; only a STATUSTEXT kept for the summary and a request
        jsbnav answers are decoded. What the dialect does not know is garbage, as in :meth:`_parse`'s
        decoding (the HIL link's, whose every message the HIL simulator reads)."""
        splitter = self._splitters.get((index, peer))
        if splitter is None:
            splitter = self._splitters[(index, peer)] = PacketSplitter()
        before = splitter.garbage_bytes
        stats = self.stats
        garbage = 0
        for packet in splitter.split(data):
            known = message_class(packet_header(packet)[2])
            if known is None:
                garbage += len(packet)
                continue
            kind = known.msgname
            stats.received[kind] += 1
            if kind == "STATUSTEXT" and len(stats.statustext) < self.STATUSTEXT_KEPT:
                msg = self._decode(index, packet)
                if msg is not None:
                    self._keep_statustext(msg)
            self._log_received(link, stamp, packet)
            if kind in ANSWERED:
                msg = self._decode(index, packet)
                if msg is not None:
                    self._answer(link, msg, stamp)
        garbage += splitter.garbage_bytes - before
        if garbage:
            self._garbage(link, garbage)

    def _decode(self, index: int, packet: bytes) -> Any:
        """One whole packet decoded (pymavlink), or None when its fields do not parse."""
        messages, _ = self._reader.decode(("one packet", index), packet)
        return messages[0] if messages else None

    def _answer(self, link: Link, request: Any, stamp: int) -> None:
        """Answer a ground station's request that is jsbnav's (the module docstring), on the link it
        came in on, and log the answer as sent."""
        system, component = request.target_system, request.target_component
        if system == self.system_id and component in self._own_components:
            source = component
        elif self._answers_broadcasts and system in (0, self.system_id) and component == 0:
            source = self.component_id
        else:
            return
        packet = self.encoder.answer(source, request)
        if packet is None:
            return
        link.send(packet)
        if self.tlog is not None:
            self.tlog.write(stamp, packet)
        self.stats.sent[ANSWERED[request.get_type()]] += 1

    def mavlink_summary(self) -> dict[str, Any]:
        """The summary's ``mavlink`` section: what went out and came in, per message and link."""
        return {
            "profile": self.config.profile,
            "outputs": list(self.config.outputs),
            "system_id": self.system_id,
            "component_id": self.component_id,
            "start_time_utc": self.config.start_time_utc,
            "ground_truth_on_links": self.config.truth_on_links,
            "sent": dict(self.stats.sent),
            "received": dict(self.stats.received),
            "garbage_bytes": self.stats.garbage_bytes,
            "received_not_logged": self.stats.received_not_logged,
            "inbound": {"read_budget_s": self.read_budget_s, "read_s": self.stats.read_s, "read_s_max": self.stats.read_s_max,
                        "read_step_s_max": self.stats.read_step_s_max, "read_stopped_samples": self.stats.read_stopped_samples},
            "clamped": dict(self.encoder.clamped),
            "speed_clamped_samples": self.stats.speed_clamped_samples,
            "rates_hz": self.rates_hz,
            "link_events": self.stats.events,
            "statustext": self.stats.statustext,
            "links": [self._link_summary(index, link) for index, link in enumerate(self.links)],
            "hil_link": None if self.hil_link is None else self._link_summary(len(self.links), self.hil_link),
        }

    def _link_summary(self, index: int, link: Link) -> dict[str, Any]:
        return {"url": link.url, "bytes_sent": link.bytes_sent, "bytes_received": link.bytes_received,
                "dropped_datagrams": link.dropped_datagrams, "unread_bytes": self._unread_bytes[index],
                "problems": dict(link.problem_counts)}

    def close(self) -> None:
        """Close the links and the log; safe to call twice (the summary stays available)."""
        for index, link in enumerate(self._all_links()):
            if not self._closed and index < len(self._pending):  # what the run leaves unread
                self._unread_bytes[index] = link.unread_bytes() + sum(len(data) - offset for _, data, offset in self._pending[index])
            link.close()
        self._closed = True
        if self.tlog is not None:
            self.tlog.close()


def text_field(value: bytes | str) -> str:
    """A MAVLink char[] field as text (pymavlink gives bytes or str, NUL-padded)."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value.rstrip("\x00")
