"""What the test modules share that is not a fixture: paths, scenario texts, and plain functions.

Fixtures live in conftest.py; a test module imports constants and functions from here, never from
another test module (so that running one module alone, or deselecting one, changes no other).
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil

from jsbnav.autopilots.ardupilot_json import ArduPilotJSON, JsonBackendConfig
from jsbnav.gnss_time import parse_utc
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
CRUISE_SCRIPT = SCENARIOS / "scripts" / "c172x_cruise_box.xml"

MINIMAL = f"""
[flight]
script = "{CRUISE_SCRIPT}"
duration_s = 20.0

[sns.ground_speed]
tau_s = 20.0

[sns.ground_speed.variance]
std_mps = [0.1]
"""

# A second receiver for MINIMAL (tests/test_two_receivers.py): its own speed jump over [6, 12) s,
# a north position channel and an outage over [15, 17) s.
SECOND_RECEIVER = """
[receiver2]
satellites = 9
hdop = 1.1

[receiver2.sns.ground_speed]
tau_s = 10.0
[receiver2.sns.ground_speed.variance]
std_mps = [0.2]
[[receiver2.sns.ground_speed.scheduled_failure]]
start_s = 6.0
end_s = 12.0
jump_mps = 5.0

[receiver2.sns.north_position]
tau_s = 30.0
[receiver2.sns.north_position.variance]
std_m = [1.0]

[[receiver2.event]]
kind = "outage"
start_s = 15.0
end_s = 17.0
"""


def free_port(kind=socket.SOCK_DGRAM) -> int:
    """A loopback port free a moment ago (bind-then-close). Any other process may take it before it
    is used, so this is for a server in this process that binds it at once and cannot share it
    (jsbnav's udpin). A server of the test's own binds port 0 and says which port it got; a port a
    server started later takes, or one nobody may answer on, is :func:`reserved_port`'s."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def reserved_port(kind=socket.SOCK_DGRAM) -> Iterator[int]:
    """A loopback port that is the test's for the block, held by a socket that answers nothing:
    TCP, bound and never listening (a connection is refused, ECONNREFUSED); UDP, bound and
    connected to port 9 (a datagram from anyone else finds no socket: port unreachable). No other
    process's bind, and no connection's automatic port, can take it meanwhile; a server that binds
    with SO_REUSEADDR (pymavlink's tcpin and udpin, jsbnav's tcpin) binds it beside the hold,
    whenever it starts, and is then the one that answers. (Linux semantics; tests/conftest.py's
    ``reserve_port`` fixture holds one for a test.)"""
    with socket.socket(socket.AF_INET, kind) as hold:
        hold.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        hold.bind(("127.0.0.1", 0))
        if kind == socket.SOCK_DGRAM:
            hold.connect(("127.0.0.1", 9))
        yield hold.getsockname()[1]


def processes_working_in(folder: Path) -> dict[int, Path]:
    """pid -> working directory of every process working in ``folder`` or below it (a SITL binary
    jsbnav started runs in its run folder); read from /proc."""
    found = {}
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (cwd := Path(os.readlink(entry / "cwd"))).is_relative_to(folder):
                found[int(entry.name)] = cwd
        except OSError:
            continue
    return found


# -- ArduPlane SITL flights (test_arduplane_sitl, test_arduplane_receivers) ---------------------------

ARDUPLANE_START_S = parse_utc("2026-01-01T00:00:00Z")  # the scenarios' mavlink.start_time_utc
ARDUPLANE_HOME = (29.7595260, -95.1638390)

# A box from the runway at 100 m: north 2.5 km (takeoff on the way), east 1.5 km, back south.
_D_LAT, _D_LON = 2500 / 110860.0, 1500 / 96740.0
ARDUPLANE_BOX_MISSION = "\n".join([
    "QGC WPL 110",
    f"0\t1\t0\t16\t0\t0\t0\t0\t{ARDUPLANE_HOME[0]:.7f}\t{ARDUPLANE_HOME[1]:.7f}\t1.31\t1",
    f"1\t0\t3\t22\t10\t0\t0\t0\t{ARDUPLANE_HOME[0] + 0.004:.7f}\t{ARDUPLANE_HOME[1]:.7f}\t60\t1",
    f"2\t0\t3\t16\t0\t0\t0\t0\t{ARDUPLANE_HOME[0] + _D_LAT:.7f}\t{ARDUPLANE_HOME[1]:.7f}\t100\t1",
    f"3\t0\t3\t16\t0\t0\t0\t0\t{ARDUPLANE_HOME[0] + _D_LAT:.7f}\t{ARDUPLANE_HOME[1] + _D_LON:.7f}\t100\t1",
    f"4\t0\t3\t16\t0\t0\t0\t0\t{ARDUPLANE_HOME[0]:.7f}\t{ARDUPLANE_HOME[1] + _D_LON:.7f}\t100\t1",
    "5\t0\t0\t177\t2\t-1\t0\t0\t0\t0\t0\t1", ""])


def arduPilot_messages(tlog: Path) -> list:
    """ArduPilot's own messages in the run's log, each with ``t`` its run time (s)."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out = []
    while (msg := log.recv_match()) is not None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1):
            msg.t = msg._timestamp - ARDUPLANE_START_S
            out.append(msg)
    return out


# -- PX4 SITL flights (test_px4_sitl, test_px4_receivers) ---------------------------------------------


def px4_tlog(path: Path) -> dict[str, list]:
    """Messages by type, each with ._t: the simulated time it was logged at."""
    start_unix = parse_utc(load_scenario(SCENARIOS / "px4_runway.toml").mavlink.start_time_utc)
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    out: dict[str, list] = {}
    while (msg := conn.recv_match()) is not None:
        msg._t = msg._timestamp - start_unix
        out.setdefault(msg.get_type(), []).append(msg)
    return out


def px4_links_and_logger(run_dir: Path) -> tuple[list[tuple[str, int | str]], bool]:
    """The MAVLink links PX4 started (mode, its UDP port or its serial device) and whether it wrote a
    ULog, from its own output ("[mavlink] mode: Normal, data rate: ... on udp port 18570 ...", or
    "... on /dev/pts/3 @ 3000000B") and its rootfs."""
    log = (run_dir / "px4" / "px4.log").read_text()
    started = re.findall(r"\[mavlink\] mode: (\w+), data rate: \d+ B/s on (?:udp port (\d+)|(/dev/\S+))", log)
    links = [(mode, int(port) if port else device) for mode, port, device in started]
    ulog = "[logger]" in log or any((run_dir / "px4" / "rootfs").rglob("*.ulg"))
    return links, ulog


# -- the ArduPilot stand-in (tests/peers/ardupilot_peer.py; test_ardupilot, test_lockstep_compiled) ---

# c172x_gnss in the air (JSBSim's reset01: 100 kt at 4000 ft), engine running, nothing engaged:
# the servos fly it. 400 Hz, so that 50 Hz frames are 8 whole steps.
AIR_SCRIPT = """<?xml version="1.0"?>
<runscript name="c172x_gnss in the air, for the JSON backend tests">
  <use aircraft="c172x_gnss" initialize="reset01"/>
  <run start="0.0" end="600" dt="0.0025">
    <event name="Engine">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="fcs/mixture-cmd-norm" value="1.0"/>
      <set name="propulsion/magneto_cmd" value="3"/>
    </event>
  </run>
</runscript>
"""


RUNWAY_SCRIPT = SCENARIOS / "scripts" / "c172x_gnss_runway.xml"


def arduplane_runway(name: str, duration_s: float, *parts: str) -> str:
    """A scenario ArduPlane flies from its runway (armed about 24 s in): seed 1, a 10 Hz receiver
    with a 0.1 m/s speed error (tau 20 s), the ardupilot profile; ``parts`` (TOML) after that."""
    return "\n".join([f"""
[scenario]
name = "{name}"
seed = 1

[flight]
script = "{RUNWAY_SCRIPT}"
receiver_rate_hz = 10.0
duration_s = {duration_s}

[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.1]

[mavlink]
profile = "ardupilot"
""", *parts])


def north_glitch(start_s: float, end_s: float, jump_m: float, std_m: float = 0.3, table: str = "sns") -> str:
    """A north position channel (tau 60 s) whose mean jumps by ``jump_m`` over [start_s, end_s)."""
    return f"""
[{table}.north_position]
tau_s = 60.0
[{table}.north_position.variance]
std_m = [{std_m}]
[[{table}.north_position.scheduled_failure]]
start_s = {start_s}
end_s = {end_s}
jump_m = {jump_m}
"""


def receiver_outage(start_s: float, end_s: float, time_to_fix_s: float = 0.0) -> str:
    return f"""
[[receiver.event]]
kind = "outage"
start_s = {start_s}
end_s = {end_s}
time_to_fix_s = {time_to_fix_s}
"""


def degraded_fix(start_s: float, end_s: float, satellites: int, hdop: float) -> str:
    """A 2D fix of ``satellites`` at ``hdop`` over [start_s, end_s)."""
    return f"""
[[receiver.event]]
kind = "degraded"
start_s = {start_s}
end_s = {end_s}
fix_type = 2
satellites = {satellites}
hdop = {hdop}
"""


SPEED_ONLY_SECOND_RECEIVER = """
[receiver2]
[receiver2.sns.ground_speed]
tau_s = 20.0
[receiver2.sns.ground_speed.variance]
std_mps = [0.1]
"""


def gps_output_scenario(folder: Path, outputs: str, duration_s: float = 30.0, events: str = "") -> Path:
    """``gps.toml`` in ``folder``: a cruise of ``duration_s`` at 10 Hz (ground speed std 0.5 m/s) with
    the receiver's ``events`` (``[[receiver.event]]`` tables) and its ``outputs`` (``[[gps_output]]``)."""
    path = folder / "gps.toml"
    path.write_text(f"""
[scenario]
name = "gps"
[flight]
script = "{CRUISE_SCRIPT}"
duration_s = {duration_s}
receiver_rate_hz = 10.0
[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.5]
{events}{outputs}
""")
    return path


def px4_runway(duration_s: float, jump: bool = True) -> str:
    """scenarios/px4_runway.toml's text for a copy in a test's folder: its script's path absolute, its
    ``duration_s`` replaced and, with ``jump`` False, its ground-speed jump left out."""
    text = (SCENARIOS / "px4_runway.toml").read_text().replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    text = re.sub(r"duration_s = [0-9.]+", f"duration_s = {duration_s}", text)
    if not jump:
        text = re.sub(r"\[\[sns\.ground_speed\.scheduled_failure\]\]\n(?:[a-z_]+ = [^\n]*\n)+", "", text)
    return text


def scenario_text(script: Path, duration_s: float, fault: str = "") -> str:
    return f"""
[flight]
script = "{script}"
duration_s = {duration_s}

[sns.ground_speed]
tau_s = 20.0

[sns.ground_speed.variance]
std_mps = [0.1]
{fault}
"""


def fly_with_peer(tmp_path, scenario_path: Path, *peer_args: str, silence_report_s: float = 5.0, timeout_s: float = 5.0,
                  lockstep: str = "strict", compiled: bool = True):
    """jsbnav in this process, the ArduPilot stand-in in its own; (run result, peer report, jsbnav's lines).
    The timeout ends the run when the peer has given up (a failed check) instead of waiting for ever.
    ``compiled=False``: every frame through the backend's Python path (JsonBackendConfig.compiled)."""
    lines: list[str] = []
    config = JsonBackendConfig(port=0, silence_report_s=silence_report_s, timeout_s=timeout_s, lockstep=lockstep,
                               compiled=compiled)
    if lockstep == "pipelined":
        peer_args = (*peer_args, "--pipelined")
    with ArduPilotJSON(config, lines.append) as backend:  # bound before the peer sends its first frame
        peer = subprocess.Popen(
            [sys.executable, "-m", "tests.peers.ardupilot_peer", "--json", f"127.0.0.1:{backend.address[1]}",
             "--out", str(tmp_path / "peer.json"), *peer_args],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            said, _, port = peer.stdout.readline().partition(" ")
            assert said == "ready", peer.stderr.read()
            mavlink_port = int(port)  # the stand-in's SERIAL1, bound by it (no port chosen here and taken there later)
            scenario = load_scenario(scenario_path).with_mavlink([f"tcp:127.0.0.1:{mavlink_port}"], "ardupilot")
            result = run_scenario(scenario, tmp_path / "run", plot=False, warn=lines.append, driver=backend)
            _, err = peer.communicate(timeout=60)
        finally:
            if peer.poll() is None:
                peer.kill()
                peer.wait()
    assert peer.returncode == 0, err
    return result, json.loads((tmp_path / "peer.json").read_text()), lines


def sitl_binary(env_var: str, what: str) -> Path:
    """The autopilot binary a test flies, from ``env_var``. Unset: the test skips, naming the variable,
    unless JSBNAV_REQUIRE_SITL=1 (CI), where it fails; set to something that is not an executable
    file: it fails (a misconfigured run must not pass as a skip)."""
    value = os.environ.get(env_var)
    if not value:
        reason = f"${env_var} is not set: no {what} to test against (CI sets it from ../shared/sitl)"
        if os.environ.get("JSBNAV_REQUIRE_SITL") == "1":
            pytest.fail(f"{reason}, and JSBNAV_REQUIRE_SITL=1 requires it")
        pytest.skip(reason)
    path = Path(value)
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.fail(f"${env_var} = {value}: not an executable {what}")
    return path
