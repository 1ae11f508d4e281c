"""Lockstep speed of a real autopilot on its own GPS driver against the MAVLink door, on the same flight.

``jsbnav ardupilot --gps ubx`` (ArduPlane's u-blox driver on SERIAL3, jsbnav's UBX over TCP) against
GPS_INPUT, and ``jsbnav px4 --gps ubx`` (PX4's gps driver on a pseudo-terminal, which configures the
receiver at boot) against HIL_GPS: the bundled ``ardupilot_gnss_faults`` / ``px4_gnss_faults``
(90 s from the runway, the same seed), each door flown ``--repeats`` times, interleaved (A B B A ...)
so that both see the same load, side by side in one run. Per flight: simulated seconds per wall second
of the flight (``timing.speedup_vs_real_time``: from the first sample to the last), the whole call's
wall time (start, boot, flight, stop), the autopilot's share (ArduPilot: ``driver.lockstep_peer_s``
of the lockstep's wall; PX4: its CPU seconds), and the CPU a simulated second of jsbnav's process and
of its children (the autopilot, the table's helper), which depends less on what else the machine runs.

    JSBNAV_ARDUPLANE=... JSBNAV_ARDUPILOT_DEFAULTS=... JSBNAV_PX4=... python benchmarks/gps_door_speed.py [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from jsbnav.errors import JsbnavError
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_ardupilot, fly_px4

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = {"ardupilot": REPO / "scenarios" / "ardupilot_gnss_faults.toml", "px4": REPO / "scenarios" / "px4_gnss_faults.toml"}
MAVLINK_DOOR = {"ardupilot": "GPS_INPUT", "px4": "HIL_GPS"}
ENV = {"ardupilot": "JSBNAV_ARDUPLANE", "px4": "JSBNAV_PX4"}  # the library takes no environment: this script reads it


def fly(kind: str, binary: str, gps: str | None, out: Path) -> dict[str, float]:
    scenario = load_scenario(SCENARIOS[kind])
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    if kind == "ardupilot":
        result = fly_ardupilot(scenario, out, binary=binary, defaults=os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS"), plot=False, gps=gps)
    else:
        result = fly_px4(scenario, out, binary=binary, plot=False, gps=gps)
    call_s = time.perf_counter() - started
    own_after, children_after = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    s = result.summary
    if s["status"] != "completed":
        raise JsbnavError(f"{kind} --gps {gps}: {s['status']}: {s['error']}")
    peer_s = s["driver"].get("lockstep_peer_s") if kind == "ardupilot" else s["px4_process"].get("cpu_s")
    simulated_s = s["timing"]["speedup_vs_real_time"] * s["timing"]["flight_wall_s"]
    return {"speed": s["timing"]["speedup_vs_real_time"], "flight_wall_s": s["timing"]["flight_wall_s"], "call_s": call_s,
            "peer_s": peer_s if peer_s is not None else float("nan"),
            # CPU a simulated second: this process (jsbnav's loop) and its children (the autopilot, the table's helper)
            "own_cpu_ms": 1e3 * (own_after.ru_utime + own_after.ru_stime - own.ru_utime - own.ru_stime) / simulated_s,
            "children_cpu_ms": 1e3 * (children_after.ru_utime + children_after.ru_stime - children.ru_utime - children.ru_stime)
            / simulated_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="flights per door (default 2)")
    ap.add_argument("--autopilot", choices=("ardupilot", "px4"), action="append", help="default: each whose binary is set")
    args = ap.parse_args()
    kinds = args.autopilot or [k for k, env in ENV.items() if os.environ.get(env)]
    if not kinds:
        print("no autopilot: set $JSBNAV_ARDUPLANE and/or $JSBNAV_PX4", file=sys.stderr)
        return 1
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'autopilot':10s} {'GPS door':10s} {'flights':>7s} {'sim s/wall s':>13s} {'flight wall s':>14s} {'call s':>7s} "
          f"{'peer s':>7s} {'CPU ms/sim s':>13s} {'children':>9s}   (medians; peer: ArduPilot's lockstep turns, PX4's CPU;"
          " CPU: jsbnav's process, its children: the autopilot and the table's helper)")
    try:
        for kind in kinds:
            doors = (None, "ubx")
            order = [doors[(i + i // 2) % 2] for i in range(2 * args.repeats)]  # A B B A A B ...
            found: dict[str | None, list[dict[str, float]]] = {door: [] for door in doors}
            with tempfile.TemporaryDirectory(prefix="jsbnav-gps-door-") as tmp:
                for n, door in enumerate(order):
                    found[door].append(fly(kind, os.environ[ENV[kind]], door, Path(tmp) / f"{n}"))
            speeds = {}
            for door in doors:
                rows = found[door]
                med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
                speeds[door] = med["speed"]
                name = MAVLINK_DOOR[kind] if door is None else f"--gps {door}"
                each = ", ".join(f"{r['speed']:.1f}" for r in rows)
                print(f"{kind:10s} {name:10s} {len(rows):7d} {med['speed']:13.1f} {med['flight_wall_s']:14.1f} {med['call_s']:7.1f} "
                      f"{med['peer_s']:7.1f} {med['own_cpu_ms']:13.0f} {med['children_cpu_ms']:9.0f}   (each: {each})")
            cpu = {door: statistics.median(r["own_cpu_ms"] + r["children_cpu_ms"] for r in found[door]) for door in doors}
            print(f"{kind:10s} --gps ubx / {MAVLINK_DOOR[kind]}: {speeds['ubx'] / speeds[None]:.2f} of the MAVLink door's speed, "
                  f"{cpu['ubx'] / cpu[None]:.2f} of its CPU a simulated second")
    except JsbnavError as exc:
        print(f"jsbnav: {exc}", file=sys.stderr)
        return 1
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
