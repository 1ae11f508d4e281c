"""Lockstep with the real PX4 SITL: simulated seconds per wall second, who uses the CPU, what limits it.

Flies scenarios/px4_runway.toml (c172x_gnss from the runway, PX4 airframe 1030 with the c172x
parameters, armed and taking off) for --seconds of simulated time, with PX4 started by jsbnav
(the binary from --px4 or $JSBNAV_PX4), in three configurations, one after the other and again
(--rounds), so that the machine's load falls on each alike:

* ``250 Hz, PX4 as it starts``: the FDM at 250 Hz and a HIL_SENSOR every step, PX4 with all it
  starts by itself (its ULog logger, its four MAVLink links): the lockstep before issue 10's work;
* ``100 Hz, PX4 as it starts``: the bundled scenario's rate (the FDM at 100 Hz, a HIL_SENSOR
  every step), PX4 as above: what the rate alone gives;
* ``100 Hz, as shipped``: the bundled scenario as it is (px4.ulog = false, px4.gcs_link_only =
  true): what ``jsbnav px4`` runs;
* ``100 Hz, shipped, pipelined``: the same with hil.pipelined = true (PX4 computes its answer
  while the flight steps).

Then the same flights free-running with no controller: jsbnav's own work a frame (FDM step,
sensors, encoding, the table), the ceiling a lockstep cannot pass. Figures per configuration (the
median of the rounds): the lockstep's speed after PX4's start-up (frames / wall time from the
first answer on) and its wall time a frame, split into PX4's answer (what jsbnav waited: PX4's
work up to its HIL_ACTUATOR_CONTROLS plus the loopback round trip) and jsbnav's turn (the rest);
PX4's CPU (a share of one core over the flight, a frame, a simulated second: its work after the
answer included) and jsbnav's (its main process: its 0.5 ms poll for the answer included) and its
own work a frame from the free run. The limit is whichever of PX4's CPU a frame and jsbnav's own
work a frame is larger; what a frame's wall time holds beyond both is time waiting for a core.

    JSBNAV_PX4=.../px4-sitl/bin/px4 python benchmarks/px4_lockstep.py [--seconds 60] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import socket
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from jsbnav.runner import run_scenario  # noqa: E402
from jsbnav.scenario import load_scenario  # noqa: E402
from jsbnav.sitl import fly_px4  # noqa: E402

SCENARIO = REPO / "scenarios" / "px4_runway.toml"
SCRIPT = REPO / "scenarios" / "scripts" / "c172x_gnss_runway_px4.xml"


@dataclass(frozen=True)
class Config:
    name: str
    fdm_dt_s: float | None  # None: the bundled script's (a HIL_SENSOR every FDM step either way)
    stock_px4: bool  # PX4's ULog and all its MAVLink links (px4.ulog = true, gcs_link_only = false)
    pipelined: bool = False  # hil.pipelined: PX4 computes its answer while the flight steps


CONFIGS = (
    Config("250 Hz, PX4 as it starts", 0.004, True),
    Config("100 Hz, PX4 as it starts", None, True),
    Config("100 Hz, as shipped", None, False),
    Config("100 Hz, shipped, pipelined", None, False, pipelined=True),
)


def scenario_file(config: Config, seconds: float, folder: Path) -> Path:
    """The bundled scenario in ``config``'s form, written to ``folder``."""
    text = SCENARIO.read_text()
    script = SCRIPT
    if config.fdm_dt_s is not None:
        script = folder / "script.xml"
        script.write_text(re.sub(r'dt="[0-9.]+"', f'dt="{config.fdm_dt_s}"', SCRIPT.read_text()))
    text = re.sub(r'script = "[^"]+"', f'script = "{script}"', text)
    text = re.sub(r"duration_s = [0-9.]+", f"duration_s = {seconds}", text)
    if config.pipelined:
        text = re.sub(r"^\[hil\].*$", lambda m: m.group(0) + "\npipelined = true", text, count=1, flags=re.MULTILINE)
    if config.stock_px4:
        text = re.sub(r"^\[px4\].*$", lambda m: m.group(0) + "\nulog = true\ngcs_link_only = false", text, count=1,
                      flags=re.MULTILINE)
    path = folder / "scenario.toml"
    path.write_text(text)
    return path


def cpu_self_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def fly(config: Config, seconds: float, binary: str | None, tmp: Path, takeoff: bool = True, timing=None) -> dict:
    """One flight of ``config``; ``takeoff`` False: PX4 up and given its parameters, not armed
    (on the runway: the lockstep alone, as benchmarks/sitl_campaign.py sets it beside a real flight);
    ``timing``: a :class:`jsbnav.run_timing.RunTiming` the run fills in."""
    folder = Path(tempfile.mkdtemp(dir=tmp))
    scenario = load_scenario(scenario_file(config, seconds, folder))
    self0 = cpu_self_s()
    result = fly_px4(scenario, folder / "run", binary=binary, plot=False, takeoff=takeoff, timing=timing)
    jsbnav_cpu_s = cpu_self_s() - self0
    s = result.summary
    if s["status"] != "completed":
        raise SystemExit(f"{config.name}: the flight {s['status']}: {s['error']}")
    d = s["driver"]
    frames = d["frames"]
    locked = frames - d["startup_frames"]
    flight_wall_s = s["timing"]["flight_wall_s"]
    locked_wall_s = flight_wall_s - (d["startup_wall_s"] or 0.0)
    px4_cpu_s = s["px4_process"]["cpu_s"]
    return {
        "frame_hz": d["sensor_rate_hz"], "frames": frames,
        "speed": locked / d["sensor_rate_hz"] / locked_wall_s,
        "px4_core": px4_cpu_s / flight_wall_s, "px4_us_frame": 1e6 * px4_cpu_s / frames,
        "px4_ms_sim_s": 1e3 * px4_cpu_s / seconds,
        "jsbnav_core": jsbnav_cpu_s / flight_wall_s, "jsbnav_us_frame": 1e6 * jsbnav_cpu_s / frames,
        "answer_us": 1e6 * d["answer_wait_total_s"] / locked,
        "turn_us": 1e6 * (locked_wall_s - d["answer_wait_total_s"]) / locked,
        "locked_at_s": d["lockstep_started_at_s"],
    }


def alone(config: Config, seconds: float, tmp: Path) -> dict:
    folder = Path(tempfile.mkdtemp(dir=tmp))
    scenario = load_scenario(scenario_file(config, seconds, folder))
    with socket.socket() as sock:  # a port nobody connects to: free-running, no controller
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    free = scenario.with_hil(f"tcpin:127.0.0.1:{port}", lockstep=False)
    t0 = time.perf_counter()
    result = run_scenario(free, folder / "run", plot=False, warn=lambda line: None)
    wall_s = time.perf_counter() - t0
    frames = result.summary["driver"]["frames"]
    return {"speed": seconds / wall_s, "us_frame": 1e6 * wall_s / frames}


def median(runs: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in runs)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds a flight (default 60)")
    ap.add_argument("--rounds", type=int, default=2, help="flights of each configuration, interleaved (default 2)")
    ap.add_argument("--px4", help="PX4 SITL binary (default $JSBNAV_PX4)")
    a = ap.parse_args()
    if not (a.px4 or os.environ.get("JSBNAV_PX4")):
        print("give the PX4 SITL binary with --px4 or $JSBNAV_PX4", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    flights: dict[str, list[dict]] = {c.name: [] for c in CONFIGS}
    free: dict[str, list[dict]] = {c.name: [] for c in CONFIGS}
    with tempfile.TemporaryDirectory(prefix="jsbnav-px4-bench-") as tmp:
        for _ in range(a.rounds):
            for c in CONFIGS:
                flights[c.name].append(fly(c, a.seconds, a.px4 or os.environ["JSBNAV_PX4"], Path(tmp)))
        for _ in range(a.rounds):
            for c in CONFIGS:
                free[c.name].append(alone(c, a.seconds, Path(tmp)))
    print(f"PX4 lockstep, scenarios/px4_runway.toml, {a.seconds:g} s simulated a flight, median of {a.rounds} rounds; "
          f"machine: {os.cpu_count()} cores, load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after")
    print(f"{'':26} {'speed':>6} {'frame wall':>10} {'PX4 answer':>10} {'jsbnav turn':>11} {'PX4 CPU':>15} "
          f"{'PX4 CPU':>8} {'jsbnav CPU':>15} {'jsbnav own':>10} {'jsbnav alone':>12}  limit")
    print(f"{'':26} {'x real':>6} {'us':>10} {'us':>10} {'us':>11} {'core, us/frame':>15} {'ms/sim s':>8} "
          f"{'core, us/frame':>15} {'us/frame':>10} {'x real':>12}")
    for c in CONFIGS:
        runs, solo = flights[c.name], free[c.name]
        answer, turn = median(runs, "answer_us"), median(runs, "turn_us")
        px4_us, own_us = median(runs, "px4_us_frame"), median(solo, "us_frame")
        print(f"{c.name:26} {median(runs, 'speed'):5.1f}x {answer + turn:10.0f} {answer:10.0f} {turn:11.0f} "
              f"{100 * median(runs, 'px4_core'):4.0f}% {px4_us:7.0f} us {median(runs, 'px4_ms_sim_s'):8.0f} "
              f"{100 * median(runs, 'jsbnav_core'):4.0f}% {median(runs, 'jsbnav_us_frame'):7.0f} us {own_us:10.0f} "
              f"{median(solo, 'speed'):11.1f}x  {'PX4' if px4_us > own_us else 'jsbnav'} ({runs[0]['frame_hz']:g} Hz frames)")
    base, shipped = flights[CONFIGS[0].name], flights[CONFIGS[-2].name]
    print(f"as shipped / 250 Hz as PX4 starts: {median(shipped, 'speed') / median(base, 'speed'):.2f}x the speed, "
          f"{median(shipped, 'px4_ms_sim_s') / median(base, 'px4_ms_sim_s'):.2f}x PX4's CPU a simulated second")
    pipelined = flights[CONFIGS[-1].name]
    print(f"pipelined / strict lockstep (100 Hz as shipped): {median(pipelined, 'speed') / median(shipped, 'speed'):.2f}x the speed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
