"""What one JSBSim step costs where jsbnav runs it: a bare loop, a plain run, the ArduPilot lockstep.

The same 400 Hz runway script (scenarios/scripts/c172x_gnss_runway.xml) is stepped
  * in a bare ``fdm.run()`` loop,
  * in a plain ``jsbnav run`` (the error model, the table, the telemetry log between samples),
  * in the JSON lockstep with the stand-in ArduPilot of ``json_lockstep.py`` (400 Hz frames, one
    step a frame), strict and pipelined,
and each step is timed with ``time.thread_time`` around ``fdm.run()``: the CPU of the step itself,
not of what runs between steps. In the lockstep the step was measured at about twice its cost in
the other two (README, the JSON lockstep's figures): this script reproduces that.

    python benchmarks/fdm_step_in_lockstep.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import json_lockstep as jl

from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario
from jsbnav.sim import flight as flight_module
from jsbnav.sim.flight import Flight


class _TimedFdm:
    """The flight's FGFDMExec with its ``run`` timed (thread CPU), everything else passed through."""

    def __init__(self, fdm, totals: dict):
        self._fdm, self._totals = fdm, totals

    def __getattr__(self, name):
        return getattr(self._fdm, name)

    def run(self):
        c0 = time.thread_time()
        ok = self._fdm.run()
        self._totals["cpu_s"] += time.thread_time() - c0
        self._totals["steps"] += 1
        return ok


def timed_samples(totals: dict):
    plain = Flight.samples

    def samples(self, frame=None, steps_per_frame=1):
        fdm, self.fdm = self.fdm, _TimedFdm(self.fdm, totals)
        try:
            yield from plain(self, frame, steps_per_frame)
        finally:
            self.fdm = fdm

    return plain, samples


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        with Flight(jl.RUNWAY, 10.0, output_dir=folder / "bare") as f:
            run, steps = f.fdm.run, round(a.seconds * f.info.fdm_rate_hz)
            c0 = time.thread_time()
            for _ in range(steps):
                run()
            print(f"{'bare fdm.run() loop':34s} {(time.thread_time() - c0) / steps * 1e6:6.1f} us of CPU a step ({steps} steps)")
        for label, how in (("plain jsbnav run", None), ("JSON lockstep, strict", "strict"), ("JSON lockstep, pipelined", "pipelined")):
            totals = {"cpu_s": 0.0, "steps": 0}
            plain, samples = timed_samples(totals)
            flight_module.Flight.samples = samples
            try:
                if how is None:
                    path = jl.scenario(folder, jl.RUNWAY, a.seconds, "plain")
                    run_scenario(load_scenario(path), folder / "plain", plot=False, warn=lambda line: None)
                else:
                    jl.lockstep(folder, jl.RUNWAY, 400, a.seconds, "400 Hz frames", how)
            finally:
                flight_module.Flight.samples = plain
            print(f"{label:34s} {totals['cpu_s'] / totals['steps'] * 1e6:6.1f} us of CPU a step ({totals['steps']} steps)")


if __name__ == "__main__":
    main()
