"""Nothing open to the network unless asked: the listening sockets of a real run's process tree
(jsbnav and the autopilot it starts), read from /proc, are on loopback, but for what an autopilot
cannot be told (docs/autopilots.md, "What listens where"), which must be exactly that list.

A socket of the tree is an inode in /proc/PID/fd of one of its processes; it listens when
/proc/net/tcp{,6} has it in state LISTEN, or /proc/net/udp{,6} has it unconnected (no remote
address: it takes datagrams from anyone who reaches its address).
"""

from __future__ import annotations

import ipaddress
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jsbnav.autopilots import arduplane, px4_sitl
from jsbnav.autopilots.px4_hil import DEFAULT_HIL_URL
from jsbnav.errors import UsageError
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_ardupilot

from .helpers import REPO, SCENARIOS, free_port, sitl_binary

TCP_LISTEN = "0A"


def _tree(root: int) -> set[int]:
    """``root`` and every process below it."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, grew = {root}, True
    while grew:
        more = {pid for pid, ppid in parents.items() if ppid in tree} - tree
        tree |= more
        grew = bool(more)
    return tree


def _inodes(pids: set[int]) -> set[int]:
    found = set()
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                found.add(int(target[8:-1]))
    return found


def _address(hex_address: str) -> tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int]:
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    # /proc/net prints the address as 32-bit words in the host's byte order
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4)) if sys.byteorder == "little" else raw
    return ipaddress.ip_address(words), int(port, 16)


def listening(root: int) -> set[tuple[str, str, int]]:
    """(protocol, address, port) of every socket of ``root``'s process tree that listens."""
    inodes = _inodes(_tree(root))
    out = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{proto}").read_text().splitlines()[1:]:
            fields = line.split()
            local, remote, state, inode = fields[1], fields[2], fields[3], int(fields[9])
            if inode not in inodes:
                continue
            listens = state == TCP_LISTEN if proto.startswith("tcp") else _address(remote)[1] == 0
            if listens:
                address, port = _address(local)
                out.add((proto.rstrip("6"), str(address), port))
    return out


def _loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    return ip.is_loopback or (isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None and ip.ipv4_mapped.is_loopback)


_EPHEMERAL = range(*map(int, Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()))


def beyond_loopback(sockets: set[tuple[str, str, int]]) -> set[tuple[str, int]]:
    """(protocol, port) of the sockets not on loopback; an ephemeral port (the kernel's choice, for a
    socket that sends before it is bound) as port 0."""
    return {(proto, 0 if port in _EPHEMERAL else port) for proto, address, port in sockets if not _loopback(address)}


def _watch(argv: list[str], ready, timeout_s: float = 240.0, settle_s: float = 3.0) -> set[tuple[str, str, int]]:
    """Start ``jsbnav ARGV``, wait until ``ready(sockets)`` (the listeners of interest are up), wait
    ``settle_s`` more for the rest, and return the tree's listening sockets; the run is then
    interrupted (Ctrl-C) and waited for."""
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", *argv], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout_s
        sockets: set = set()
        while time.monotonic() < deadline and proc.poll() is None:
            sockets = listening(proc.pid)
            if ready(sockets):
                time.sleep(settle_s)
                return sockets | listening(proc.pid)
            time.sleep(0.2)
        err = proc.stderr.read() if proc.poll() is not None else ""
        pytest.fail(f"jsbnav {' '.join(argv)}: not ready within {timeout_s:g} s (exit {proc.poll()}); listening: {sorted(sockets)}; "
                    f"stderr: {err[-2000:]}")
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _port_free(port: int, kind=socket.SOCK_STREAM) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_arduplanes_serial_ports_connect_to_jsbnav_on_loopback_unless_the_network_is_asked_for():
    p = arduplane.ports(3)
    assert arduplane.serial_args(3) == ["--serial0", f"tcpclient:127.0.0.1:{p.serial0_tcp}",
                                        "--serial1", f"tcpclient:127.0.0.1:{p.serial1_tcp}", "--serial2", "none"]
    assert arduplane.serial_args(3, station=False, gcs=True, gps=True) == [
        "--serial0", "none", "--serial1", f"tcpclient:127.0.0.1:{p.serial1_tcp}",
        "--serial2", f"tcpclient:127.0.0.1:{p.serial2_tcp}", "--serial3", f"tcpclient:127.0.0.1:{p.serial3_tcp}"]
    assert arduplane.serial_args(3, "0.0.0.0", gcs=True, gps=True) == ["--serial0", "tcp:0", "--serial3", f"tcp:{p.serial3_tcp}"]
    with pytest.raises(UsageError, match=r"^--listen-address must be 127\.0\.0\.1 .* or 0\.0\.0\.0 .*got '192\.168\.1\.2'$"):
        arduplane.serial_args(3, "192.168.1.2")


def test_the_network_for_an_arduplane_started_by_hand_is_one_line(tmp_path):
    with pytest.raises(UsageError, match=r"^--listen-address is where the ArduPlane jsbnav starts has its serial ports"):
        fly_ardupilot(load_scenario(SCENARIOS / "ardupilot_runway.toml"), tmp_path / "run", listen_address="0.0.0.0")
    assert not (tmp_path / "run").exists()


def test_the_hil_default_is_loopback():
    assert DEFAULT_HIL_URL == "tcpin:127.0.0.1:4560"


def test_jsbnav_run_hil_listens_on_loopback_only(tmp_path):
    """The default --hil where its port is free here; else (another run's HIL has it) the same on a
    free loopback port, which tries the rest of jsbnav's sockets all the same."""
    port, url = int(DEFAULT_HIL_URL.rsplit(":", 1)[1]), []
    if not _port_free(port):
        port = free_port(socket.SOCK_STREAM)
        url = [f"tcpin:127.0.0.1:{port}"]
    scenario = (SCENARIOS / "px4_runway.toml").read_text().replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    (tmp_path / "s.toml").write_text(scenario)
    sockets = _watch(["run", str(tmp_path / "s.toml"), "--hil", *url, "--out", str(tmp_path / "run"), "--quiet", "--no-plot"],
                     ready=lambda s: any(p == port for _, _, p in s), settle_s=1.0)
    assert ("tcp", "127.0.0.1", port) in sockets
    assert beyond_loopback(sockets) == set(), sorted(sockets)


_RC_IN = range(arduplane.RC_IN_UDP_PORT, arduplane.RC_IN_UDP_PORT + 10 * arduplane.INSTANCES, 10)


def _rc_in(sockets) -> int | None:
    """The instance whose RC input port (UDP 5501 + 10 N, bound by ArduPlane at its start) is among ``sockets``."""
    return next(((p - arduplane.RC_IN_UDP_PORT) // 10 for proto, _, p in sockets if proto == "udp" and p in _RC_IN), None)


@pytest.mark.slow
@pytest.mark.parametrize("listen_address", [arduplane.LOOPBACK, arduplane.NETWORK])
def test_jsbnav_ardupilot_opens_nothing_beyond_loopback_but_what_arduplane_cannot_restrict(tmp_path, listen_address,
                                                                                         reserve_port):
    """By default ArduPlane's serial ports connect to jsbnav's listeners on loopback (SERIAL0 its
    ground station, SERIAL1 the run's link) and ArduPlane listens on no TCP port; --listen-address
    0.0.0.0 gives SITL's own TCP servers on every interface."""
    binary = sitl_binary(arduplane.ARDUPLANE_ENV, "ArduPlane SITL binary")
    loopback = listen_address == arduplane.LOOPBACK
    gcs = ["--gcs", f"udpout:127.0.0.1:{reserve_port()}"] if loopback else []  # SERIAL2 too, through the forwarder
    sockets = _watch(["ardupilot", "--arduplane", str(binary), "--listen-address", listen_address, *gcs,
                      "--out", str(tmp_path / "run"), "--quiet", "--no-plot"],
                     ready=lambda s: _rc_in(s) is not None and sum(proto == "tcp" for proto, _, _ in s) >= 3)
    n = _rc_in(sockets)
    p = arduplane.ports(n)
    if loopback:  # jsbnav's, which ArduPlane connected to: its ground station, the run's link, the forwarder
        ours = {p.serial0_tcp, p.serial1_tcp, p.serial2_tcp}
        assert {("tcp", "127.0.0.1", port) for port in ours} <= sockets, sorted(sockets)
        assert {port for proto, _, port in sockets if proto == "tcp"} == ours, sorted(sockets)
    assert beyond_loopback(sockets) == set(arduplane.unrestricted_listeners(n, listen_address)), sorted(sockets)


@pytest.mark.slow
def test_jsbnav_px4_opens_nothing_beyond_loopback(tmp_path, reserve_port):
    """PX4's MAVLink links, the ground station's and with --gcs the user's ground stations', are on
    jsbnav's pseudo-terminals: no port. Ready once its simulator link has connected to jsbnav's
    (4560 + N) and its start-up script has had time for its links (PX4 starts them next)."""
    binary = sitl_binary(px4_sitl.PX4_ENV, "PX4 SITL binary")
    sim = range(px4_sitl.SIM_TCP_PORT, px4_sitl.SIM_TCP_PORT + px4_sitl.INSTANCES)
    run = tmp_path / "run"
    sockets = _watch(["px4", "--px4", str(binary), "--gcs", f"udpout:127.0.0.1:{reserve_port()}", "--out", str(run),
                      "--quiet", "--no-plot"],
                     ready=lambda s: any(proto == "tcp" and p in sim for proto, _, p in s)
                     and (run / "px4" / "px4.log").is_file() and (run / "px4" / "px4.log").read_text().count("[mavlink] mode:") >= 2)
    n = next(p for proto, _, p in sockets if proto == "tcp" and p in sim) - px4_sitl.SIM_TCP_PORT
    assert ("tcp", "127.0.0.1", px4_sitl.px4_ports(n)["simulator_tcp"]) in sockets, sorted(sockets)  # jsbnav's HIL link
    links = (run / "px4" / "px4.log").read_text()
    assert links.count("B/s on /dev/pts/") == 2 and "udp port" not in links, links
    assert beyond_loopback(sockets) == set(px4_sitl.unrestricted_listeners(n)) == set(), sorted(sockets)
