"""ArduPilot JSON lockstep: servo frames per second through jsbnav's JSON backend, as multiples of real time.

A sender in another process plays ArduPilot's side at its leanest (raw UDP, 16-channel servo
packets, the next frame as soon as the reply is in: lockstep, no checks), while jsbnav flies the
bundled runway scenario's 400 Hz c172x_gnss with everything a real run does: the error model, the
samples table, GPS_INPUT at 10 Hz to a UDP listener, the telemetry log. Reported for ArduPlane's
50 Hz frames (8 FDM steps each), 400 Hz frames (SIM_RATE_HZ = 400: one step each), and 400 Hz
frames on a 120 Hz copy of the script (the policy for a rate above the FDM rate: 3 frames in 10
get a step, the others are answered at once), next to the bare FDM loop of the same script. The
50 and 400 Hz locksteps run in both modes (``lockstep``: strict, then pipelined, where jsbnav
sends a frame's answer as soon as the steps before it are made, before it comes, and steps the
flight while the peer computes the next one). The 400 Hz
rows, whose frames get one FDM step each, are measured twice, side by side: through the compiled
ordinary frames (jsbnav/autopilots/_lockstep.c) and with every frame in Python ("(python)").

With the real ArduPlane SITL (``--arduplane PATH`` or ``$JSBNAV_ARDUPLANE``; ArduPilot's own
defaults from ``$JSBNAV_ARDUPILOT_DEFAULTS`` if set), the same flight is flown in lockstep with it,
started by jsbnav as ``jsbnav ardupilot`` does, in both modes at SIM_RATE_HZ 50 and 400 (on the runway, disarmed:
ArduPlane's per-frame work is the same in the air), and once more pipelined at 400 Hz in flight
(the same script from JSBSim's c172x reset01, 4000 ft and 100 kt, gliding: a JSBSim step costs a
quarter less without the gear's ground contacts, where a mission spends most of its frames): real-time factor, the CPU of jsbnav and of
ArduPlane as shares of one core and per frame (ArduPlane's from its first frame on), and each
frame's wall time split into jsbnav's turn (frame in to reply out) and ArduPlane's (reply out to
next frame in); the compiled 400 Hz rows after a bare loop of their own script, and as a share of
it. Then "ArduPlane alone": the same ArduPlane answered by a peer with no physics and
no recording, the ceiling ArduPlane itself sets; a lockstep whose figure nears it is
ArduPlane-limited. Twice at 400 Hz: each answer sent as its frame comes (ArduPlane sleeps in its
read until it does: strict's ceiling) and each sent ahead of its frame (the pipelined lockstep's:
ArduPlane finds it waiting). Measure on a quiet machine: with its cores busy, the wake-ups dominate.

    python benchmarks/json_lockstep.py [--seconds 60] [--arduplane PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from jsbnav.autopilots.ardupilot_json import LOCKSTEP_MODES, ArduPilotJSON, JsonBackendConfig
from jsbnav.autopilots.arduplane import (
    ARDUPLANE_ENV,
    DEFAULTS_ENV,
    LOOPBACK,
    NETWORK,
    ArduPlaneConfig,
    ArduPlaneLauncher,
    free_instance,
    ports,
)
from jsbnav.autopilots.process import find_binary
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario
from jsbnav.sim.flight import Flight

REPO = Path(__file__).resolve().parent.parent
RUNWAY = REPO / "scenarios" / "scripts" / "c172x_gnss_runway.xml"

# ArduPilot's side: lockstep servo frames until jsbnav's flight ends (a frame left unanswered),
# timed from the first send to the last reply.
SENDER = r"""
import json, socket, struct, sys, time
port, rate = int(sys.argv[1]), int(sys.argv[2])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
pwm = [1500] * 16
pwm[2] = 1000
pack = struct.Struct("<HHI16H").pack
answered, count, start, last = 0, 0, time.perf_counter(), None
sock.settimeout(120.0)  # the first reply waits for jsbnav to load the flight (under valgrind too)
while True:
    sock.sendto(pack(18458, rate, count, *pwm), ("127.0.0.1", port))
    try:
        sock.recv(65536)
    except socket.timeout:
        break
    count += 1  # the next frame: a frame_count sent twice is a resend (SIM_JSON's, after 1 s without an answer)
    if last is None:
        start = time.perf_counter()  # from the first reply on: jsbnav's loading is not lockstep
        sock.settimeout(1.0)
    else:
        answered += 1
    last = time.perf_counter()
print(json.dumps({"frames": answered, "wall_s": last - start}))
"""


def scenario(folder: Path, script: Path, seconds: float, name: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(f"""
        [flight]
        script = "{script}"
        duration_s = {seconds}
        receiver_rate_hz = 10.0
        [sns.ground_speed]
        tau_s = 20.0
        [sns.ground_speed.variance]
        std_mps = [0.1]
    """))
    return path


def lockstep(folder: Path, script: Path, frame_rate_hz: int, seconds: float, label: str, mode: str = "strict",
             compiled: bool = True) -> None:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # GPS_INPUT's listener: it need not read
    sink.bind(("127.0.0.1", 0))
    label = f"{label}, {mode}{path_label(compiled)}"
    with ArduPilotJSON(JsonBackendConfig(port=0, lockstep=mode, compiled=compiled), lambda line: None) as backend:
        sender = subprocess.Popen([sys.executable, "-c", SENDER, str(backend.address[1]), str(frame_rate_hz)],
                                  stdout=subprocess.PIPE, text=True)
        path = scenario(folder, script, seconds, label.replace(" ", "_").replace(",", ""))
        sc = load_scenario(path).with_mavlink([f"udpout:127.0.0.1:{sink.getsockname()[1]}"], "ardupilot")
        result = run_scenario(sc, folder / path.stem, plot=False, warn=lambda line: None, driver=backend)
        timing = json.loads(sender.communicate(timeout=300)[0])
    sink.close()
    d = result.summary["driver"]
    asked_s = timing["frames"] / frame_rate_hz  # the time the frames answered in the timed window asked for
    print(f"{label:44s} {timing['frames'] / timing['wall_s']:8.0f} frames/s  {asked_s / timing['wall_s']:6.1f}x real time  "
          f"({turns(d, 'the sender')}; {d['frames']} frames, {d['fdm_steps']} FDM steps, {d['stepless_frames']} without a step, "
          f"{d['fdm_steps'] * d['fdm_dt_s']:g} s flown)")


def path_label(compiled: bool) -> str:
    """The frame path, as the rows say it: the compiled one (jsbnav/autopilots/_lockstep.c) unless "python"."""
    return "" if compiled else " (python)"


def turns(d: dict, peer: str) -> str:
    """A frame's wall time split into jsbnav's turn (frame in -> reply out: the controls, the FDM steps,
    the state's reply; pipelined, the reply is the next frame's answer, sent ahead of it) and the
    peer's (reply out -> next frame in: its work and the wake-ups both ways), per frame; and
    jsbnav's CPU, a share of the wall time and per frame. jsbnav's CPU includes its poll for the next frame (ArduPilotJSON.SPIN_S), which overlaps the peer's turn.
    The split is by wall clock: when the reply's send wakes the peer on jsbnav's own core, the
    peer may run inside that send (its turn then counts as jsbnav's); the CPU figures do not move."""
    wall_s, peer_s, cpu_s, frames = d["lockstep_wall_s"], d["lockstep_peer_s"], d["lockstep_cpu_s"], d["frames"]
    idle_s = d["lockstep_idle_s"]
    return (f"jsbnav's turn {(wall_s - peer_s) / frames * 1e6:4.0f} us, {peer}'s {peer_s / frames * 1e6:4.0f} us, "
            f"jsbnav idle {idle_s / frames * 1e6:4.0f} us a frame; "
            f"jsbnav CPU {cpu_s / wall_s:4.0%} of a core, {cpu_s / frames * 1e6:4.0f} us a frame")


def cpu_of(pid: int) -> float:
    """A process's CPU time so far, s (/proc/PID/stat utime + stime); nan when it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


class _TimedLauncher(ArduPlaneLauncher):
    """Reads ArduPlane's CPU time when its first frame comes (:meth:`mark`) and just before it is
    stopped: ``cpu_s``, its CPU over the lockstep, without its boot."""

    cpu_s: float | None = None
    _at_first_frame_s = 0.0

    def mark(self, line: str) -> None:  # the backend's report: "ArduPilot connected ..." is its first frame
        if line.startswith("ArduPilot connected") and self.process is not None:
            self._at_first_frame_s = cpu_of(self.process.pid)

    def stop(self) -> None:
        if self.process is not None and self.cpu_s is None:
            self.cpu_s = cpu_of(self.process.pid) - self._at_first_frame_s
        super().stop()


def arduplane_config(folder: Path, binary: Path, frame_rate_hz: int, listen_address: str = LOOPBACK) -> ArduPlaneConfig:
    """ArduPilot's own defaults (if given), the c172x_gnss parameters, SIM_RATE_HZ; SIM_SPEEDUP 1000,
    so that ArduPlane's pacing (SIM_Aircraft::sync_frame_time) never sleeps. ``listen_address``: its
    serial ports connecting to jsbnav on loopback (as jsbnav ardupilot runs it), or SITL's own servers
    (NETWORK: what a run nobody connects to needs, since a serial port connecting to nobody ends ArduPlane)."""
    parm = REPO / "aircraft_configs" / "c172x_gnss" / "ardupilot.parm"
    rate = folder / f"rate{frame_rate_hz}.parm"
    rate.write_text(f"SIM_RATE_HZ {frame_rate_hz}\n")
    own = [Path(p) for p in os.environ.get(DEFAULTS_ENV, "").split(",") if p.strip()]
    return ArduPlaneConfig(binary, tuple(own) + (parm, rate), speedup=1000.0, listen_address=listen_address)


# The physics-free peer's reply: at rest on the ground, level, north; only the timestamp moves.
_AT_REST = ('\n{"timestamp":%.12g,"imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.80665]},"position":[0,0,0],'
            '"velocity":[0,0,0],"attitude":[0,0,0],"airspeed":0}\n')


def arduplane_alone(folder: Path, binary: Path, frame_rate_hz: int, seconds: float, ahead: bool = False) -> None:
    """ArduPlane's own ceiling: its frames answered at once by a peer with no physics and no
    recording (a formatted timestamp, a blocking socket), timed after its first 2 s of frames.
    ``ahead``: one answer more is sent at the start of the timing, so that every frame's answer is
    waiting when ArduPlane asks for it, as jsbnav's pipelined lockstep sends it ahead; otherwise
    each is sent when its frame comes, and ArduPlane sleeps until it does (strict's ceiling)."""
    instance = free_instance()
    run_dir = folder / f"alone{frame_rate_hz}{'ahead' if ahead else ''}"
    (run_dir / "arduplane").mkdir(parents=True)
    launcher = ArduPlaneLauncher(arduplane_config(folder, binary, frame_rate_hz, NETWORK), run_dir, instance, lambda line: None)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ports(instance).servo_udp))
    sock.settimeout(60.0)
    dt_s, warmup, frames = 1.0 / frame_rate_hz, 2 * frame_rate_hz, round(seconds * frame_rate_hz)
    try:
        launcher.start("29.7595260,-95.1638390,1.31,0")
        t_s = 0.0
        for n in range(warmup + frames):
            if n == warmup:
                wall0, own0, its0 = time.perf_counter(), time.process_time(), cpu_of(launcher.process.pid)
            _, sender = sock.recvfrom(2048)
            t_s += dt_s
            sock.sendto((_AT_REST % t_s).encode("ascii"), sender)
            if ahead and n == warmup - 1:  # from here on, the answer to the next frame is already there
                t_s += dt_s
                sock.sendto((_AT_REST % t_s).encode("ascii"), sender)
        wall_s, own_s, its_s = time.perf_counter() - wall0, time.process_time() - own0, cpu_of(launcher.process.pid) - its0
    finally:
        sock.close()
        launcher.stop()
    label = f"ArduPlane alone, SIM_RATE_HZ {frame_rate_hz}{', answered ahead' if ahead else ''}"
    print(f"{label:44s} {frames / wall_s:8.0f} frames/s  {frames * dt_s / wall_s:6.1f}x real time  "
          f"(ArduPlane CPU {its_s / wall_s:4.0%}, {its_s / frames * 1e6:4.0f} us a frame; the peer {own_s / wall_s:4.0%}; "
          f"{frames} frames: what ArduPlane allows)")


def real_arduplane(folder: Path, binary: Path, script: Path, frame_rate_hz: int, seconds: float, mode: str,
                   compiled: bool = True, where: str = "", bare_x: float | None = None, quiet: bool = False,
                   timing=None) -> dict:
    """One lockstep with the real ArduPlane; ``bare_x``: the bare loop's real-time factor on the same
    script just before, which the row is also given as a share of: how fast the machine was then
    (its speed moves by a third between minutes, and within one too: the shares of 2026-12-15
    ranged 0.31-0.66). Returns the figures (``x_real``: simulated seconds a wall second from the
    first frame on; the run's ``timing``); ``quiet``: without the printed row
    (benchmarks/sitl_campaign.py prints them beside a real flight's); ``timing``: a
    :class:`jsbnav.run_timing.RunTiming` the run fills in."""
    config = arduplane_config(folder, binary, frame_rate_hz)
    instance = free_instance()
    label = f"real ArduPlane{' ' + where if where else ''}, SIM_RATE_HZ {frame_rate_hz}, {mode}{path_label(compiled)}"
    run_dir = folder / f"arduplane{frame_rate_hz}{mode}{compiled}{where.replace(' ', '_')}"
    launcher = _TimedLauncher(config, run_dir, instance, lambda line: None)
    sc = load_scenario(scenario(folder, script, seconds, f"ap{frame_rate_hz}{mode}")).with_mavlink(
        [f"tcpin:127.0.0.1:{ports(instance).serial1_tcp}"], "ardupilot")  # SERIAL1 connects to it (LOOPBACK)
    backend_config = JsonBackendConfig(port=ports(instance).servo_udp, timeout_s=10.0, connect_timeout_s=60.0, lockstep=mode,
                                       compiled=compiled)
    with ArduPilotJSON(backend_config, launcher.mark, launcher) as backend:
        try:
            result = run_scenario(sc, run_dir, plot=False, warn=lambda line: None, driver=backend, timing=timing)
        finally:
            launcher.stop()
    d = result.summary["driver"]
    wall_s = d["lockstep_wall_s"]
    flown_s = d["fdm_steps"] * d["fdm_dt_s"]
    figures = {"x_real": flown_s / wall_s, "frames": d["frames"], "flown_s": flown_s, "wall_s": wall_s,
               "timing": result.summary["timing"]}
    if quiet:
        return figures
    print(f"{label:44s} {d['frames'] / wall_s:8.0f} frames/s  {flown_s / wall_s:6.1f}x real time  "
          f"({turns(d, 'ArduPlane')}; ArduPlane CPU {launcher.cpu_s / wall_s:4.0%}, {launcher.cpu_s / d['frames'] * 1e6:4.0f} us a frame; "
          f"{d['frames']} frames, {flown_s:g} s flown{'' if bare_x is None else f'; {flown_s / wall_s / bare_x:.2f} of the bare loop'})")
    return figures


def bare(script: Path, seconds: float, label: str = "bare fdm.run() loop, same script") -> float:
    """The script's FDM steps in a plain loop: its real-time factor, printed and returned."""
    with tempfile.TemporaryDirectory() as tmp, Flight(script, 10.0, output_dir=Path(tmp)) as flight:
        steps = round(seconds * flight.info.fdm_rate_hz)
        run = flight.fdm.run
        start = time.perf_counter()
        for _ in range(steps):
            run()
        wall = time.perf_counter() - start
    print(f"{label:44s} {steps / wall:8.0f} steps/s   {seconds / wall:6.1f}x real time  ({steps} FDM steps)")
    return seconds / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per measurement")
    ap.add_argument("--arduplane", help=f"ArduPlane SITL binary (default ${ARDUPLANE_ENV}; neither: the stand-in only)")
    a = ap.parse_args()
    binary = find_binary(a.arduplane or os.environ.get(ARDUPLANE_ENV), "ArduPlane SITL binary",
                         "--arduplane" if a.arduplane else f"${ARDUPLANE_ENV}")
    seconds = a.seconds
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        script_120 = folder / "runway_120hz.xml"
        script_120.write_text(RUNWAY.read_text().replace('dt="0.0025"', 'dt="0.00833333333333333333"'))
        airborne = folder / "airborne.xml"  # c172x's reset01: 4000 ft, 100 kt; disarmed, ArduPlane lets it glide
        airborne.write_text(RUNWAY.read_text().replace('initialize="reset00"', 'initialize="reset01"'))
        print(f"ArduPilot JSON lockstep, {seconds:g} s of flight each (c172x_gnss on the runway, 10 Hz receiver, GPS_INPUT over UDP)")
        for mode in LOCKSTEP_MODES:
            lockstep(folder, RUNWAY, 50, seconds, "50 Hz frames, 400 Hz FDM", mode)
            for compiled in (True, False):  # one FDM step a frame: the compiled path's frames, and the Python path's
                lockstep(folder, RUNWAY, 400, seconds, "400 Hz frames, 400 Hz FDM", mode, compiled)
        lockstep(folder, script_120, 400, seconds, "400 Hz frames, 120 Hz FDM (policy)")
        if binary is not None:
            for mode in LOCKSTEP_MODES:
                real_arduplane(folder, binary, RUNWAY, 50, seconds, mode)
                for compiled in (True, False):
                    runway_x = bare(RUNWAY, seconds, "  bare loop, the runway script") if compiled else None
                    real_arduplane(folder, binary, RUNWAY, 400, seconds, mode, compiled, bare_x=runway_x)
            air_x = bare(airborne, seconds, "  bare loop, the in-flight script")
            real_arduplane(folder, binary, airborne, 400, seconds, "pipelined", where="in flight", bare_x=air_x)
            arduplane_alone(folder, binary, 50, seconds)
            arduplane_alone(folder, binary, 400, seconds)
            arduplane_alone(folder, binary, 400, seconds, ahead=True)
        bare(RUNWAY, seconds)


if __name__ == "__main__":
    main()
