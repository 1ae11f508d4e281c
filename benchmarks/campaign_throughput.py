"""Campaign throughput: JSBSim flights per minute on 1 and 2 workers (the scaling ratio), and the
error-model-only mode in samples per second, each with the three monitors scored on every flight.

Both sides run the same campaign (scenarios/monitor_comparison.toml, seeds from 1000) through
jsbnav.campaigns.campaign.run_campaign, as `jsbnav campaign` does, timed from the first task submitted to the
last result written. Target (issue 6): a scaling ratio of at least 1.8 from 1 to 2 workers.

    python benchmarks/campaign_throughput.py [--flights 8] [--duration-s 300] [--model-only-runs 256]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from jsbnav.campaigns.campaign import CampaignConfig, run_campaign
from jsbnav.monitors.detectors import MonitorSpec

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "monitor_comparison.toml"
MONITORS = (MonitorSpec("chi2"), MonitorSpec("cusum"), MonitorSpec("imm"))


def timed(config: CampaignConfig, workers: int) -> tuple[float, int]:
    with tempfile.TemporaryDirectory(prefix="jsbnav-bench-") as out:
        start = time.perf_counter()
        _, _, outcomes = run_campaign(config, Path(out), workers=workers, quiet=True)
        elapsed = time.perf_counter() - start
    bad = [o for o in outcomes if o.status != "completed"]
    if bad:
        raise SystemExit(f"seed {bad[0].seed}: {bad[0].status}")
    return elapsed, sum(o.samples for o in outcomes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=8, help="JSBSim flights per measurement (default 8)")
    ap.add_argument("--duration-s", type=float, default=300.0, help="simulated seconds per flight (default 300)")
    ap.add_argument("--model-only-runs", type=int, default=256, help="flights of the model-only measurement (default 256)")
    a = ap.parse_args()
    print(f"{os.cpu_count()} cores; {SCENARIO.name}, monitors chi2, cusum and imm on every flight")

    flights = CampaignConfig(SCENARIO, runs=a.flights, monitors=MONITORS, grid=(("flight.duration_s", (a.duration_s,)),))
    timed(CampaignConfig(SCENARIO, runs=2, monitors=MONITORS, grid=(("flight.duration_s", (10.0,)),)), 2)  # warm the caches
    rate = {}
    for workers in (1, 2):
        elapsed, samples = timed(flights, workers)
        rate[workers] = a.flights / elapsed * 60.0
        print(f"JSBSim flights, {workers} worker(s): {a.flights} x {a.duration_s:g} s in {elapsed:6.2f} s = "
              f"{rate[workers]:6.1f} flights/min ({samples / elapsed:,.0f} samples/s)")
    ratio = rate[2] / rate[1]
    print(f"scaling 1 -> 2 workers: {ratio:.2f}  (target >= 1.80: {'met' if ratio >= 1.8 else 'NOT met'})")

    model_only = CampaignConfig(SCENARIO, runs=a.model_only_runs, monitors=MONITORS, model_only=True)
    for workers in (1, 2):
        elapsed, samples = timed(model_only, workers)
        print(f"model-only, {workers} worker(s): {a.model_only_runs} x 600 s ({samples:,} samples) in {elapsed:6.2f} s = "
              f"{samples / elapsed:,.0f} samples/s ({a.model_only_runs / elapsed * 60:,.0f} flights/min)")


if __name__ == "__main__":
    main()
