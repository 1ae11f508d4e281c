"""Watching a flight: the autopilot's MAVLink link forwarded to the user's ground stations (``--gcs``).

``jsbnav ardupilot --gcs URL`` and ``jsbnav px4 --gcs URL`` (:func:`jsbnav.sitl.fly_ardupilot`,
:func:`jsbnav.sitl.fly_px4`) give QGroundControl, MAVProxy or any MAVLink ground station a real
link to the autopilot jsbnav flies, and show the true aircraft beside it:

- **A link of its own on the autopilot.** The forwarder talks to a MAVLink port of the autopilot
  that nothing else of jsbnav uses: ArduPlane SITL's SERIAL2 (TCP 5763 + 10 N), PX4 SITL's second
  MAVLink instance, which jsbnav starts for it (UDP :data:`~jsbnav.autopilots.px4_sitl.px4_ports`
  ``forward_udp``, sending to jsbnav's ``forward_peer_udp``, without forwarding between PX4's
  links). Both autopilots answer a request on the link it came from (a COMMAND_ACK, PARAM_VALUE,
  the mission protocol), so what the user's ground station asks for and is answered never reaches
  jsbnav's own ground station (SERIAL0, PX4's GCS link), which uploads the mission and arms as
  without one. (PX4 sends every COMMAND_ACK on all its links: jsbnav's ground station keeps only
  those of the commands it sent.) The ground station sees the real autopilot: its HEARTBEAT,
  telemetry, parameters, mission and modes; it may change them, as on any link.
- **Packets as they are.** What the autopilot sends is split into whole packets by their headers
  (:class:`PacketSplitter`; the CRC checked where the dialect knows the message), never decoded
  or encoded again, and sent to every ground station (up to :data:`DATAGRAM_BYTES` a datagram).
  What a ground station sends is parsed with pymavlink and its packets go to the autopilot as
  received, except those addressed to the true aircraft, which answers them itself.
- **The true aircraft**, system :data:`TRUTH_SYSTEM_ID` (outside 1..250, the system ids of PX4's
  instances and ArduPilot's default 1; 255 is the ground stations'), component 1: a HEARTBEAT
  (MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC: QGroundControl makes a vehicle of a component-1
  HEARTBEAT that is not a GCS, gimbal, ADS-B or onboard controller, pymavlink and MAVProxy of one
  whose autopilot is not INVALID) at 1 Hz and GLOBAL_POSITION_INT of JSBSim's true state at
  :data:`TRUTH_RATE_HZ`, in simulated time, with its true course over ground as ``hdg`` (a
  receiver sample carries the navigation state, not the attitude). Only on the ground stations'
  links, never to the autopilot; first after the autopilot's first HEARTBEAT, so that a ground
  station takes the autopilot as its first vehicle. A STATUSTEXT :data:`TRUTH_LABEL` names it
  when it first appears and on each link the first time its ground station is heard from. It
  answers what a ground station asks of a vehicle at connection the way a sensor would, so that
  none waits for it: COMMAND_LONG/INT with COMMAND_ACK UNSUPPORTED, a mission list with
  MISSION_COUNT 0, and its parameters are one, read-only, that says what it is:
  :data:`TRUTH_PARAMETER` = 1.

A ground station that is absent never holds up the flight: links never block
(:mod:`jsbnav.mavlink.link`), and the flight goes on. Each says so in one line: a TCP one that is
down or gone when it happens, one that nobody has spoken on (UDP with no listener) at the end.
The forwarder is an output of the run (its consume/close/summary protocol), stepped at every
receiver sample: latency is at most one sample of flight time. What forwarding costs the flight,
measured on this machine: 0.21 s of CPU over a 120 s ArduPlane flight (15,300 packets to a ground
station asking 4 Hz streams), 0.30 s over PX4's 200 s (12,400 packets); ``gcs_forward.cpu_s`` in
the summary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as dialect

from ..errors import JsbnavError
from ..mavlink.link import Link, LinkError, open_link
from ..mavlink.packets import PacketSplitter, packet_header
from ..mavlink.stream import text_field
from ..samples import Sample, TruthSample

__all__ = ["TRUTH_SYSTEM_ID", "TRUTH_COMPONENT_ID", "TRUTH_PARAMETER", "TRUTH_RATE_HZ", "TRUTH_LABEL", "DATAGRAM_BYTES",
           "PacketSplitter", "TruthVehicle", "GcsForwarder"]

TRUTH_SYSTEM_ID = 251
TRUTH_COMPONENT_ID = dialect.MAV_COMP_ID_AUTOPILOT1
TRUTH_PARAMETER = "JSBNAV_TRUTH"  # the true aircraft's one parameter (1.0): what a ground station downloads of it
TRUTH_RATE_HZ = 4.0  # GLOBAL_POSITION_INT of the truth, per second of flight time
TRUTH_LABEL = f"jsbnav truth: the true aircraft, system {TRUTH_SYSTEM_ID}"  # at most 50 characters (STATUSTEXT)
DATAGRAM_BYTES = 1400  # whole packets per datagram, under an Ethernet MTU
READ_BUDGET = 1 << 18  # bytes read from a link per sample: a flood cannot stall the run

class TruthVehicle:
    """The true aircraft as a MAVLink vehicle of its own (module docstring): its messages due at a
    sample, and its answers to what a ground station asks of it. Pure: packets out, no transport."""

    def __init__(self, system_id: int = TRUTH_SYSTEM_ID):
        self.system_id = system_id
        self._mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=TRUTH_COMPONENT_ID)
        self._next_heartbeat_s = 0.0
        self._next_position_s = 0.0
        self._home_alt_msl_m: float | None = None

    def label(self) -> bytes:
        return self._mav.statustext_encode(dialect.MAV_SEVERITY_NOTICE, TRUTH_LABEL.encode()).pack(self._mav)

    def due(self, truth: TruthSample) -> list[bytes]:
        """HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT at TRUTH_RATE_HZ of flight time, on the first
        sample at or after each period's start."""
        t = truth.time_s
        if self._home_alt_msl_m is None:
            self._home_alt_msl_m = truth.altitude_msl_m  # the start point: the autopilot's home
        out = []
        if t + 1e-9 >= self._next_heartbeat_s:
            self._next_heartbeat_s = math.floor(t + 1e-9) + 1.0
            out.append(self._mav.heartbeat_encode(dialect.MAV_TYPE_FIXED_WING, dialect.MAV_AUTOPILOT_GENERIC, 0, 0,
                                                  dialect.MAV_STATE_ACTIVE).pack(self._mav))
        if t + 1e-9 >= self._next_position_s:
            self._next_position_s = (math.floor(t * TRUTH_RATE_HZ + 1e-9) + 1) / TRUTH_RATE_HZ
            out.append(self._global_position_int(truth))
        return out

    def _global_position_int(self, truth: TruthSample) -> bytes:
        # SI to MAVLink's units right here: degE7, mm, cm/s, cdeg, ms of flight time
        hdg_cdeg = round(truth.course_deg * 100.0) % 36000
        return self._mav.global_position_int_encode(
            round(truth.time_s * 1000.0) & 0xFFFFFFFF, round(truth.latitude_deg * 1e7), round(truth.longitude_deg * 1e7),
            round(truth.altitude_msl_m * 1000.0), round((truth.altitude_msl_m - self._home_alt_msl_m) * 1000.0),
            _cm_s(truth.v_north_mps), _cm_s(truth.v_east_mps), _cm_s(truth.v_down_mps), hdg_cdeg).pack(self._mav)

    def answer(self, msg) -> list[bytes]:
        """What the true aircraft says to a ground station's ``msg`` addressed to it."""
        kind = msg.get_type()
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return [self._mav.command_ack_encode(msg.command, dialect.MAV_RESULT_UNSUPPORTED, 0, 0, *to).pack(self._mav)]
        if kind == "MISSION_REQUEST_LIST":
            return [self._mav.mission_count_encode(*to, 0, msg.mission_type).pack(self._mav)]
        if kind == "PARAM_REQUEST_LIST" or kind == "PARAM_REQUEST_READ" and (
                msg.param_index == 0 or msg.param_index < 0 and text_field(msg.param_id) == TRUTH_PARAMETER) \
                or kind == "PARAM_SET" and text_field(msg.param_id) == TRUTH_PARAMETER:  # read-only: its value again
            return [self._mav.param_value_encode(TRUTH_PARAMETER.encode(), 1.0, dialect.MAV_PARAM_TYPE_REAL32, 1, 0)
                    .pack(self._mav)]
        return []


def _cm_s(speed_mps: float) -> int:
    return max(-32768, min(32767, round(speed_mps * 100.0)))


class _Gcs:
    """One ground station's link, its parser, and whether it has been heard from."""

    def __init__(self, link: Link):
        self.link = link
        self.parsers: dict[object, Any] = {}
        self.heard = False
        self.packets_in = 0

    def parser(self, peer: object):
        parser = self.parsers.get(peer)
        if parser is None:
            parser = self.parsers[peer] = dialect.MAVLink(None)
            parser.robust_parsing = True
        return parser


class GcsForwarder:
    """Forwards an autopilot's MAVLink link to ground stations and back, with the true aircraft
    beside it (module docstring): an output of the run, stepped at every receiver sample.

    ``autopilot_url`` is the autopilot's link of its own (a connection string of
    :func:`~jsbnav.mavlink.link.open_link`, or ``pty:PATH``, a pseudo-terminal pair whose
    :attr:`autopilot_device` the autopilot opens), opened at the first sample unless ``open_now`` (a UDP
    port the autopilot sends to, or a pseudo-terminal, must be there before it starts); ``gcs_urls`` the ground stations,
    opened here, so that a bad one fails before the flight. ``report`` takes one line per problem.
    """

    def __init__(self, autopilot_url: str, gcs_urls: Sequence[str], report: Callable[[str], None], *,
                 open_now: bool = False):
        if not gcs_urls:
            raise JsbnavError("a ground-station forwarder needs at least one --gcs URL")
        self.autopilot_url = autopilot_url
        self._report = report
        self.events: list[dict[str, Any]] = []
        self._t = 0.0
        self._gcs: list[_Gcs] = []
        self._autopilot: Link | None = None
        self._autopilot_heard = False  # its link's problems are said once it has been up (it starts with the flight)
        self._splitter = PacketSplitter()
        self.truth: TruthVehicle | None = TruthVehicle()  # None if the autopilot turns out to have its system id
        self._truth_started = False
        self.autopilot_system: int | None = None  # from its first HEARTBEAT
        self.packets_to_gcs = 0
        self.packets_to_autopilot = 0
        self.dropped_to_autopilot = 0  # a ground station's packets before the autopilot's link was up
        self.truth_packets = 0
        self.truth_answers = 0
        self.cpu_s = 0.0  # this process's CPU time in consume: what forwarding costs the flight
        self._closed = False
        try:
            for url in gcs_urls:
                self._gcs.append(_Gcs(open_link(url, self._link_report, time.monotonic)))
            if open_now:
                self._open_autopilot()
        except LinkError as exc:
            self.close()
            raise JsbnavError(f"--gcs: {exc}") from None
        except BaseException:
            self.close()
            raise

    def _open_autopilot(self) -> None:
        # A TCP client to the autopilot retries every second of its time, which is the flight's; pty:PATH is
        # a pseudo-terminal pair the autopilot opens (autopilot_device), as a receiver link's
        from ..gnss_protocols.link import open_receiver_link

        self._autopilot = open_receiver_link(self.autopilot_url, self._link_report, lambda: self._t, "s of flight time")

    @property
    def autopilot_device(self) -> str | None:
        """The device the autopilot opens, when its link is a pseudo-terminal (``pty:PATH``) opened already."""
        return getattr(self._autopilot, "device", None)

    def _link_report(self, url: str, message: str) -> None:
        self._event(f"{url}: {message}", said=url != self.autopilot_url or self._autopilot_heard)

    def _event(self, text: str, said: bool = True) -> None:
        self.events.append({"time_s": self._t, "event": text})
        if said:
            self._report(f"ground-station forwarding: {text}")

    # -- the run's output ---------------------------------------------------------------------------
    def consume(self, sample: Sample) -> None:
        started = time.process_time()
        try:
            self._step(sample)
        finally:
            self.cpu_s += time.process_time() - started

    def _step(self, sample: Sample) -> None:
        self._t = sample.truth.time_s
        if self._autopilot is None:
            self._open_autopilot()
        out = self._from_autopilot()
        if self.truth is not None:
            truth = self.truth.due(sample.truth)  # every sample: its home is the flight's start, as the autopilot's
            if self._truth_started:
                self.truth_packets += len(truth)
                out += truth
        if out:
            for gcs in self._gcs:
                _send_packets(gcs.link, out)
        self._from_ground_stations()

    def _from_autopilot(self) -> list[bytes]:
        packets: list[bytes] = []
        budget = READ_BUDGET
        while budget > 0 and (data := self._autopilot.receive()):
            budget -= len(data)
            packets += self._splitter.split(data)
        self.packets_to_gcs += len(packets)
        self._autopilot_heard = self._autopilot_heard or bool(packets)
        if packets and not self._truth_started:
            for packet in packets:
                system, component, msg_id = packet_header(packet)
                if msg_id == dialect.MAVLINK_MSG_ID_HEARTBEAT and component == dialect.MAV_COMP_ID_AUTOPILOT1:
                    self.autopilot_system = system
                    self._truth_started = True
                    if self.truth is not None and system == self.truth.system_id:
                        self._event(f"the autopilot is system {system}, the true aircraft's: the true aircraft is left out")
                        self.truth = None
                    if self.truth is not None:
                        self._event(f"the autopilot (system {system}) is on the link; the true aircraft is system "
                                    f"{self.truth.system_id}")
                        packets.append(self.truth.label())
                    break
        return packets

    def _from_ground_stations(self) -> None:
        to_autopilot: list[bytes] = []
        for gcs in self._gcs:
            budget = READ_BUDGET
            while budget > 0 and (chunks := gcs.link.receive_chunks()):
                for peer, data in chunks:
                    budget -= len(data)
                    for msg in gcs.parser(peer).parse_buffer(data) or ():
                        if msg.get_type() == "BAD_DATA":
                            continue
                        gcs.packets_in += 1
                        if not gcs.heard:
                            gcs.heard = True
                            self._event(f"{gcs.link.url}: a ground station (system {msg.get_srcSystem()}) is on the link")
                            if self.truth is not None and self._truth_started:
                                _send_packets(gcs.link, [self.truth.label()])
                        if self.truth is not None and getattr(msg, "target_system", None) == self.truth.system_id:
                            answers = self.truth.answer(msg)
                            self.truth_answers += len(answers)
                            if answers:
                                _send_packets(gcs.link, answers)
                            continue
                        to_autopilot.append(bytes(msg.get_msgbuf()))
        if to_autopilot:
            if self._autopilot.peers:
                self.packets_to_autopilot += len(to_autopilot)
                _send_packets(self._autopilot, to_autopilot)
            else:
                self.dropped_to_autopilot += len(to_autopilot)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for gcs in self._gcs:
            if not gcs.heard and not gcs.link.problem_counts:  # a UDP link to nobody says nothing on its own
                self._event(f"{gcs.link.url}: no ground station was heard from on it ({gcs.link.bytes_sent} bytes sent)")
        for gcs in self._gcs:
            gcs.link.close()
        if self._autopilot is not None:
            self._autopilot.close()

    def summary(self) -> dict[str, Any]:
        return {"gcs_forward": {
            "autopilot_link": self.autopilot_url,
            "autopilot_system_id": self.autopilot_system,
            "truth_system_id": self.truth.system_id if self.truth is not None else None,
            "packets_to_gcs": self.packets_to_gcs,
            "packets_to_autopilot": self.packets_to_autopilot,
            "dropped_to_autopilot": self.dropped_to_autopilot,
            "garbage_bytes_from_autopilot": self._splitter.garbage_bytes,
            "truth_packets": self.truth_packets,
            "truth_answers": self.truth_answers,
            "cpu_s": self.cpu_s,
            "ground_stations": [{"url": g.link.url, "heard": g.heard, "packets_in": g.packets_in, "bytes_sent": g.link.bytes_sent,
                                 "problems": dict(g.link.problem_counts)} for g in self._gcs],
            "events": self.events,
        }}


def _send_packets(link: Link, packets: list[bytes]) -> None:
    """Whole packets, up to DATAGRAM_BYTES a send (one datagram on UDP), in order."""
    chunk: list[bytes] = []
    size = 0
    for packet in packets:
        if chunk and size + len(packet) > DATAGRAM_BYTES:
            link.send(b"".join(chunk))
            chunk, size = [], 0
        chunk.append(packet)
        size += len(packet)
    if chunk:
        link.send(b"".join(chunk))
