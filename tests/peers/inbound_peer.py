"""What a consumer sends back to jsbnav, from its own process: a flood, or an autopilot's telemetry.

    python -m tests.peers.inbound_peer flood TCP_PORT UDP_PORT
    python -m tests.peers.inbound_peer telemetry UDP_PORT SECONDS

``flood`` connects to jsbnav's ``tcpin`` on TCP_PORT (retrying until it listens) and sends valid
MAVLink (HEARTBEATs of system 42) as fast as the TCP socket takes it, and UDP datagrams of 20 of them
to jsbnav's ``udpin`` on UDP_PORT as fast as it can, until SIGTERM; then it prints one JSON line:
``{"datagrams": N, "datagram_bytes": B, "tcp_bytes": T}`` (what it sent).

``telemetry`` sends a HEARTBEAT of system 43 to UDP_PORT every 50 ms until jsbnav answers (then
its ``udpin`` link is open), then for SECONDS an autopilot's telemetry at a brisk rate: every 20 ms
an ATTITUDE, a GLOBAL_POSITION_INT, a VFR_HUD and a SYS_STATUS, one datagram each (200 messages,
7.8 KB a second); then it prints ``{"ATTITUDE": n, ...}`` (what it sent) and exits.
"""

import json
import selectors
import signal
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

PERIOD_S = 0.02  # of the telemetry


def flood(tcp_port: int, udp_port: int) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
    heartbeat = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    datagram = heartbeat * 20
    stream = heartbeat * 200
    sent = {"datagrams": 0, "datagram_bytes": len(datagram), "tcp_bytes": 0}
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.setblocking(False)
    tcp = None
    print("ready", flush=True)
    while not stopping:
        if tcp is None:
            tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            if tcp.connect_ex(("127.0.0.1", tcp_port)) != 0:  # jsbnav is not listening yet
                tcp.close()
                tcp = None
            else:
                tcp.setblocking(False)
        if tcp is not None:
            try:
                sent["tcp_bytes"] += tcp.send(stream)
            except BlockingIOError:
                pass
            except OSError:  # jsbnav closed the link at the end of its run
                tcp.close()
                tcp = None
        for _ in range(20):
            try:
                udp.sendto(datagram, ("127.0.0.1", udp_port))
                sent["datagrams"] += 1
            except OSError:  # not listening yet (or any more), or the send buffer is full
                break
        time.sleep(0)  # let the other process have the core when it needs it
    print(json.dumps(sent), flush=True)


def telemetry(udp_port: int, seconds: float) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=43, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", udp_port))
    selector = selectors.DefaultSelector()
    selector.register(sock, selectors.EVENT_READ)
    print("ready", flush=True)
    while True:  # until jsbnav answers: its link is open and has heard us
        try:
            sock.send(mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav))
        except ConnectionRefusedError:
            pass
        if selector.select(0.05):
            try:
                sock.recv(65536)
                break
            except ConnectionRefusedError:
                pass
    sent = {"ATTITUDE": 0, "GLOBAL_POSITION_INT": 0, "VFR_HUD": 0, "SYS_STATUS": 0}
    start = time.monotonic()
    k = 0
    while (due := start + k * PERIOD_S) < start + seconds:
        time.sleep(max(due - time.monotonic(), 0.0))
        t_ms = round(k * PERIOD_S * 1e3)
        for message in (mavlink2.MAVLink_attitude_message(t_ms, 0.01, 0.02, 1.5, 0.0, 0.0, 0.0),
                        mavlink2.MAVLink_global_position_int_message(t_ms, 473977420, 85455940, 500000, 100000, 5000, 0, 0, 9000),
                        mavlink2.MAVLink_vfr_hud_message(50.0, 50.0, 90, 60, 500.0, 0.0),
                        mavlink2.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0)):
            sock.send(message.pack(mav))
            sent[message.get_type()] += 1
        k += 1
    print(json.dumps(sent), flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "flood":
        flood(int(sys.argv[2]), int(sys.argv[3]))
    else:
        telemetry(int(sys.argv[2]), float(sys.argv[3]))
