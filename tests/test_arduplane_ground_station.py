"""jsbnav's ground station for ArduPlane (``GroundStation``) against a stand-in SERIAL0: a real TCP
socket this test listens on and speaks ArduPilot's side of, one exchange at a time, while it steps
the station sample by sample as the run does. The station works in the flight's time only: what it
sends, retries and gives up on follows the samples' times, never the wall clock (the real ArduPlane
flights in test_arduplane_sitl.py check the same at two speeds)."""

from __future__ import annotations

import select
import socket
import time
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from jsbnav.autopilots.arduplane import PLANE_MODE_AUTO, GroundStation, MissionItem
from jsbnav.autopilots.process import AutopilotError

MISSION = [MissionItem(0, 16, (0.0, 0.0, 0.0, 0.0), 29.75, -95.16, 1.3, 1),
           MissionItem(3, 16, (0.0, 0.0, 0.0, 0.0), 29.78, -95.16, 100.0, 1)]
MANUAL = 0


def sample(t: float):
    return SimpleNamespace(truth=SimpleNamespace(time_s=t))  # all the station reads of a sample


class StandIn:
    """ArduPilot's SERIAL0, spoken by the test: it sends what it is told and reads what came."""

    def __init__(self):
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.bind(("127.0.0.1", 0))  # the kernel's choice: no port chosen first and taken meanwhile
        self.port = self.server.getsockname()[1]
        self.server.listen(1)
        self.conn: socket.socket | None = None
        self.queued = b""
        self.mav = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mav.MAVLink(None)

    def accept(self) -> None:
        self.server.settimeout(5.0)
        self.conn, _ = self.server.accept()
        self.conn.settimeout(5.0)
        self.conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def send(self, message) -> None:
        self.raw(message.pack(self.mav))

    def raw(self, data: bytes) -> None:
        self.queued += data  # sent at the station's next step, as one segment

    def deliver(self, station: GroundStation) -> None:
        """Send what was queued and wait until the station can read it (the kernel's delivery is
        not instant): one small segment arrives whole."""
        if self.queued:
            self.conn.sendall(self.queued)
            self.queued = b""
            assert select.select(station.link.selectables(), [], [], 5.0)[0], "the stand-in's bytes never reached the station"

    def heartbeat(self, mode: int = MANUAL, armed: bool = False) -> None:
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                                | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0), mode, 0, 3))

    def received(self, expected: int) -> list:
        """The next ``expected`` messages from the station (a TCP stream: they may come in pieces)."""
        out: list = []
        while len(out) < expected:
            data = self.conn.recv(65536)
            assert data, f"the station closed SERIAL0 after {[m.get_type() for m in out]}"
            out += self.parser.parse_buffer(data) or []
        return out

    def nothing_more(self) -> bool:
        self.conn.settimeout(0.05)
        try:
            return self.conn.recv(65536) == b""
        except TimeoutError:
            return True
        finally:
            self.conn.settimeout(5.0)

    def close(self) -> None:
        for s in (self.conn, self.server):
            if s is not None:
                s.close()


@pytest.fixture
def peer():
    p = StandIn()
    yield p
    p.close()


def step(station: GroundStation, t: float, peer: StandIn | None = None) -> None:
    """One sample of the run at ``t``, once what ``peer`` sent can be read by the station."""
    if peer is not None:
        peer.deliver(station)
    station.consume(sample(t))


def heard(peer: StandIn, mission: list, timeout_s: float = 60.0) -> GroundStation:
    """A station that has connected, heard ArduPilot's first HEARTBEAT and asked to upload: the
    stand-in has read its REQUEST_DATA_STREAM and MISSION_COUNT (at t = 0.1 s)."""
    station = GroundStation(peer.port, mission, lambda line: None, timeout_s=timeout_s)
    step(station, 0.0, peer)
    peer.accept()
    peer.heartbeat()
    step(station, 0.1, peer)
    assert [m.get_type() for m in peer.received(2)] == ["REQUEST_DATA_STREAM", "MISSION_COUNT"]
    return station


def test_the_mission_goes_up_and_arming_is_asked_at_each_heartbeat_in_the_flights_time(peer):
    said = []
    station = GroundStation(peer.port, MISSION, said.append, timeout_s=60.0)
    step(station, 0.0, peer)  # connects
    peer.accept()
    peer.send(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_INFO, b"ArduPlane V4.7.0-dev"))
    peer.raw(b"line noise, not MAVLink \x00\x01\x02")  # skipped
    peer.heartbeat()
    step(station, 0.1, peer)
    streams, count = peer.received(2)
    assert streams.get_type() == "REQUEST_DATA_STREAM" and streams.start_stop == 0  # SERIAL0's own streams off
    assert count.get_type() == "MISSION_COUNT" and count.count == 2
    # Right after boot ArduPilot refuses ("no space"): the count goes again at its next HEARTBEAT, not before
    peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_NO_SPACE, mav.MAV_MISSION_TYPE_MISSION))
    for t in (0.2, 0.3, 0.9):
        step(station, t, peer)
    assert peer.nothing_more()
    peer.heartbeat()
    step(station, 1.1, peer)
    assert peer.received(1)[0].get_type() == "MISSION_COUNT"
    for seq in (0, 1):
        peer.send(mav.MAVLink_mission_request_int_message(255, 190, seq, mav.MAV_MISSION_TYPE_MISSION))
        step(station, 1.1 + 0.1 * (seq + 1), peer)
        item = peer.received(1)[0]
        assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq and item.z == pytest.approx(MISSION[seq].altitude_m, abs=1e-6)  # float32
        assert item.x == round(MISSION[seq].latitude_deg * 1e7) and item.frame == MISSION[seq].frame
    peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION))
    step(station, 1.4, peer)
    assert station.events == [{"time_s": 1.4, "event": "uploaded the mission (2 items)"}]
    mode = peer.received(1)[0]  # AUTO asked for at once
    assert mode.command == mav.MAV_CMD_DO_SET_MODE and mode.param2 == PLANE_MODE_AUTO
    for t in (1.5, 1.6):  # then only at ArduPilot's HEARTBEATs
        step(station, t, peer)
    assert peer.nothing_more()
    peer.heartbeat(mode=PLANE_MODE_AUTO)
    step(station, 2.1, peer)
    arm = peer.received(1)[0]
    assert arm.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and arm.param1 == 1
    peer.send(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_CRITICAL, b"PreArm: EKF3 waiting for GPS config data"))
    peer.heartbeat(mode=PLANE_MODE_AUTO)
    step(station, 3.1, peer)
    assert peer.received(1)[0].command == mav.MAV_CMD_COMPONENT_ARM_DISARM  # asked again, a second of ArduPilot's later
    peer.heartbeat(mode=PLANE_MODE_AUTO, armed=True)
    step(station, 4.1, peer)
    assert station.done and station.events[-1] == {"time_s": 4.1, "event": "armed in AUTO: ArduPilot flies the mission"}
    assert said == ["t = 1.4 s: ground station: uploaded the mission (2 items)",
                    "t = 4.1 s: ground station: armed in AUTO: ArduPilot flies the mission"]
    assert peer.conn.recv(65536) == b""  # it let go of SERIAL0
    step(station, 4.2, peer)  # and stays out of the way
    station.close()


def test_the_count_is_said_again_when_arduPilot_does_not_ask_for_an_item(peer):
    station = heard(peer, MISSION)
    step(station, 0.1 + GroundStation.COUNT_RETRY_S - 0.1, peer)
    assert peer.nothing_more()
    step(station, 0.1 + GroundStation.COUNT_RETRY_S, peer)
    assert peer.received(1)[0].get_type() == "MISSION_COUNT"
    station.close()


def test_what_it_cannot_do_by_its_timeout_of_flight_time_is_one_line(peer, reserve_port):
    # Nobody listens: the connection is retried every second of the flight's time, quietly
    quiet = GroundStation(reserve_port(socket.SOCK_STREAM), MISSION, lambda line: None, timeout_s=5.0)
    for k in range(51):
        step(quiet, k * 0.1)
    with pytest.raises(AutopilotError, match=r"^jsbnav's ground station on tcp:127\.0\.0\.1:\d+: could not hear ArduPilot "
                                             r"\(no HEARTBEAT on SERIAL0\) by t = 5 s of flight time$"):
        step(quiet, 5.1)
    quiet.close()
    # ArduPilot answers, takes the mission, then refuses to arm: its reason is in the line
    station = heard(peer, MISSION[:1], timeout_s=5.0)
    peer.send(mav.MAVLink_mission_request_int_message(255, 190, 0, mav.MAV_MISSION_TYPE_MISSION))
    step(station, 0.2, peer)
    peer.received(1)
    peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION))
    peer.send(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_CRITICAL, b"PreArm: GPS 1: Bad fix"))
    step(station, 0.3, peer)
    with pytest.raises(AutopilotError, match=r"could not arm in AUTO by t = 5 s of flight time "
                                             r"\(ArduPilot's last word: 'PreArm: GPS 1: Bad fix'\)$"):
        step(station, 5.2, peer)
    station.close()


def test_a_request_for_an_item_the_mission_does_not_have_is_one_line(peer):
    station = heard(peer, MISSION)
    peer.send(mav.MAVLink_mission_request_int_message(255, 190, 7, mav.MAV_MISSION_TYPE_MISSION))
    with pytest.raises(AutopilotError, match=r"ArduPilot asked for mission item 7 of 2$"):
        step(station, 0.2, peer)
    station.close()


def test_a_station_closed_before_any_sample_or_connection_is_quiet(reserve_port):
    """A campaign's Ctrl-C can end a flight before its ground station has had a sample, or while it
    still tries SERIAL0: closing it then raises nothing."""
    GroundStation(reserve_port(socket.SOCK_STREAM), MISSION, lambda line: None, timeout_s=5.0).close()
    station = GroundStation(reserve_port(socket.SOCK_STREAM), MISSION, lambda line: None, timeout_s=5.0)
    started = time.monotonic()
    for k in range(30):
        step(station, k * 0.1)  # refused, retried each second of flight time; never blocks
    assert time.monotonic() - started < 5.0
    station.close()
    station.close()


def test_a_mission_arduPilot_keeps_refusing_is_one_line_with_its_answer(peer):
    station = heard(peer, MISSION, timeout_s=3.0)
    peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_NO_SPACE, mav.MAV_MISSION_TYPE_MISSION))
    for k in range(2, 31):
        if k % 10 == 0:
            peer.heartbeat()  # each HEARTBEAT brings the count again, and gets the same refusal
        step(station, k * 0.1, peer)
        if k % 10 == 0:
            assert [m.get_type() for m in peer.received(1)] == ["MISSION_COUNT"]
            peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_NO_SPACE, mav.MAV_MISSION_TYPE_MISSION))
        elif k % 10 == 9:
            assert peer.nothing_more()
    with pytest.raises(AutopilotError, match=r"could not upload the mission \(ArduPilot answers MAV_MISSION_NO_SPACE\) "
                                             r"by t = 3 s of flight time$"):
        step(station, 3.1, peer)
    station.close()



def test_the_station_arduplane_connects_to_listens_before_it_starts(peer, reserve_port):
    """On loopback ArduPlane's SERIAL0 connects to the station (``tcpclient:127.0.0.1:PORT``,
    arduplane.serial_args): the station listens from ``open()`` on, before ArduPlane starts (it
    gives up on a refused connection within seconds), and lets go after arming, as over SITL's server."""
    port = reserve_port(socket.SOCK_STREAM)
    station = GroundStation(port, MISSION[:1], lambda line: None, timeout_s=60.0, listen=True)
    assert station.url == f"tcpin:127.0.0.1:{port}" and station.link is None
    station.open()
    peer.conn = socket.create_connection(("127.0.0.1", port), timeout=5.0)  # ArduPlane's side, as its tcpclient connects
    peer.heartbeat()
    step(station, 0.1, peer)
    assert [m.get_type() for m in peer.received(2)] == ["REQUEST_DATA_STREAM", "MISSION_COUNT"]
    peer.send(mav.MAVLink_mission_request_int_message(255, 190, 0, mav.MAV_MISSION_TYPE_MISSION))
    step(station, 0.2, peer)
    assert peer.received(1)[0].get_type() == "MISSION_ITEM_INT"
    peer.send(mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION))
    peer.heartbeat(mode=PLANE_MODE_AUTO)
    step(station, 0.3, peer)
    assert peer.received(1)[0].command == mav.MAV_CMD_COMPONENT_ARM_DISARM
    peer.heartbeat(mode=PLANE_MODE_AUTO, armed=True)
    step(station, 0.4, peer)
    assert station.done and peer.conn.recv(65536) == b""  # it let go of SERIAL0
    station.close()
