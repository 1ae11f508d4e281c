"""Real SITL flights per minute in a campaign, on 1 and on 2 workers, per autopilot (and the scaling ratio).

Each flight is what ``jsbnav campaign --autopilot`` flies: the bundled ``ardupilot_gnss_faults``
(ArduPlane SITL, 90 s from the runway) or ``px4_gnss_faults`` (PX4 SITL, 90 s), started, flown in
lockstep, stopped and scored (the autopilot's rules and jsbnav's CUSUM). The same flights (seeds)
on 1 worker and then on 2, side by side in one run: flights per minute of wall time, simulated
seconds per wall second, and the 2-worker/1-worker ratio (2.0 is perfect scaling; a machine with
two cores shares them between the autopilots and jsbnav, so expect less).

    JSBNAV_ARDUPLANE=... JSBNAV_ARDUPILOT_DEFAULTS=... JSBNAV_PX4=... python benchmarks/sitl_campaign.py [--flights 4]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from jsbnav.campaigns.campaign import AutopilotFlight, CampaignConfig, run_campaign
from jsbnav.errors import JsbnavError
from jsbnav.monitors.detectors import MonitorSpec

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = {"ardupilot": REPO / "scenarios" / "ardupilot_gnss_faults.toml", "px4": REPO / "scenarios" / "px4_gnss_faults.toml"}
BINARY_OPTION = {"ardupilot": "arduplane", "px4": "px4"}
ENV = {"ardupilot": "JSBNAV_ARDUPLANE", "px4": "JSBNAV_PX4"}  # the library takes no environment: this script reads it


def measure(kind: str, binary: str | None, flights: int, workers: int) -> dict[str, float]:
    flight = AutopilotFlight.resolve(kind, binary or os.environ.get(ENV[kind]), os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS"))
    config = CampaignConfig(SCENARIOS[kind], flights, (MonitorSpec("cusum"),), autopilot=flight)
    with tempfile.TemporaryDirectory(prefix="jsbnav-bench-") as out:
        started = time.perf_counter()
        summary, _, outcomes = run_campaign(config, Path(out), workers=workers, quiet=True)
        wall_s = time.perf_counter() - started
    failed = [o for o in outcomes if o.status != "completed"]
    if failed:
        raise JsbnavError(f"{kind}: {len(failed)} flight(s) failed, e.g. seed {failed[0].seed}: {failed[0].status}")
    simulated_s = sum(o.samples for o in outcomes) / 10.0
    return {"wall_s": wall_s, "flights_per_min": 60.0 * flights / wall_s, "sim_s_per_wall_s": simulated_s / wall_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=4, help="flights per measurement (default 4)")
    ap.add_argument("--autopilot", choices=("ardupilot", "px4"), action="append", help="default: each whose binary is set")
    ap.add_argument("--arduplane", help="default $JSBNAV_ARDUPLANE")
    ap.add_argument("--px4", help="default $JSBNAV_PX4")
    args = ap.parse_args()
    kinds = args.autopilot or [k for k, env in ENV.items() if getattr(args, BINARY_OPTION[k]) or os.environ.get(env)]
    if not kinds:
        print("no autopilot: set $JSBNAV_ARDUPLANE and/or $JSBNAV_PX4 (or --arduplane/--px4)", file=sys.stderr)
        return 1
    print(f"{args.flights} real SITL flights a measurement, {os.cpu_count()} cores")
    print(f"{'autopilot':10s} {'workers':>7s} {'wall s':>8s} {'flights/min':>12s} {'sim s/wall s':>13s}")
    try:
        for kind in kinds:
            rows = {w: measure(kind, getattr(args, BINARY_OPTION[kind]), args.flights, w) for w in (1, 2)}
            for w, r in rows.items():
                print(f"{kind:10s} {w:7d} {r['wall_s']:8.1f} {r['flights_per_min']:12.2f} {r['sim_s_per_wall_s']:13.2f}")
            print(f"{kind:10s} scaling 2 workers / 1 worker: {rows[2]['flights_per_min'] / rows[1]['flights_per_min']:.2f}x")
    except JsbnavError as exc:
        print(f"jsbnav: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
