"""Lockstep with the real PX4 SITL: simulated seconds per wall second, and who uses the CPU.

Flies scenarios/px4_runway.toml (c172x_gnss from the runway, HIL_SENSOR at 250 Hz, PX4 airframe
1030 with the c172x parameters, armed and taking off) for --seconds of simulated time with PX4
started by jsbnav (the binary from --px4 or $JSBNAV_PX4), then the same flight free-running
with no controller: jsbnav's own cost per frame, the ceiling a lockstep cannot pass.

Figures: the lockstep's speed after PX4's start-up (frames / wall time from the first answer on),
the whole run's, the wall time each frame waited for PX4's answer (PX4's own work plus the
loopback round trip), and the CPU of jsbnav's main process, its table helper and PX4, each as a
share of one core over the flight.

    JSBNAV_PX4=.../px4-sitl/bin/px4 python benchmarks/px4_lockstep.py [--seconds 120]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import socket
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from jsbnav.runner import run_scenario  # noqa: E402
from jsbnav.sitl import fly_px4  # noqa: E402
from jsbnav.scenario import load_scenario  # noqa: E402


def cpu_self_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def cpu_children_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds to fly (default 120)")
    ap.add_argument("--px4", help="PX4 SITL binary (default $JSBNAV_PX4)")
    a = ap.parse_args()
    if not (a.px4 or os.environ.get("JSBNAV_PX4")):
        print("give the PX4 SITL binary with --px4 or $JSBNAV_PX4", file=sys.stderr)
        return 2
    scenario = load_scenario(REPO / "scenarios" / "px4_runway.toml")
    scenario = dataclasses.replace(scenario, flight=dataclasses.replace(scenario.flight, duration_s=a.seconds))
    with tempfile.TemporaryDirectory() as tmp:
        self0, child0, wall0 = cpu_self_s(), cpu_children_s(), time.perf_counter()
        result = fly_px4(scenario, Path(tmp) / "px4", binary=a.px4, plot=False)
        wall = time.perf_counter() - wall0
        s = result.summary
        d, proc = s["driver"], s["px4_process"]
        jsbnav_cpu = cpu_self_s() - self0
        children_cpu = cpu_children_s() - child0  # PX4 (reaped after its stop) and the table helper
        px4_cpu = proc["cpu_s"]
        locked_frames = d["frames"] - d["startup_frames"]
        locked_wall = s["timing"]["flight_wall_s"] - (d["startup_wall_s"] or 0.0)
        frame_s = 1.0 / d["sensor_rate_hz"]
        print(f"PX4 lockstep, {a.seconds:g} s simulated at {d['sensor_rate_hz']:g} Hz frames ({d['frames']} frames), "
              f"status {s['status']}, PX4 armed at t = {s['px4']['armed_at_s']} s")
        print(f"  start-up (connect + PX4's boot, real time): {d['startup_wall_s']:.2f} s wall, "
              f"lockstep from t = {d['lockstep_started_at_s']:.3f} s")
        print(f"  lockstep after the start-up: {locked_frames / locked_wall:.0f} frames/s = "
              f"{locked_frames * frame_s / locked_wall:.1f}x real time; the whole run {a.seconds / wall:.1f}x")
        print(f"  PX4's answer: p50 {1e3 * d['answer_wait_p50_s']:.2f} ms, p99 {1e3 * d['answer_wait_p99_s']:.2f} ms a frame")
        print(f"  CPU over {wall:.1f} s wall: jsbnav {100 * jsbnav_cpu / wall:.0f}% of a core, PX4 {100 * px4_cpu / wall:.0f}%, "
              f"table helper {100 * max(children_cpu - px4_cpu, 0.0) / wall:.0f}%")
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        free = dataclasses.replace(scenario, hil=dataclasses.replace(scenario.hil, lockstep=False, url=f"tcpin:127.0.0.1:{port}"))
        t0 = time.perf_counter()
        alone = run_scenario(free, Path(tmp) / "free", plot=False, warn=lambda line: None)
        alone_wall = time.perf_counter() - t0
        frames = alone.summary["driver"]["frames"]
        print(f"  jsbnav alone (free-running, no controller): {frames / alone_wall:.0f} frames/s = "
              f"{a.seconds / alone_wall:.1f}x real time ({1e6 * alone_wall / frames:.0f} us a frame)")
        print(f"  machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
