"""What one JSBSim step costs where jsbnav runs it: a bare loop, a plain run, the ArduPilot lockstep.

The same 400 Hz runway script (scenarios/scripts/c172x_gnss_runway.xml) is stepped
  * in a bare ``fdm.run()`` loop, of the whole aircraft and of the aircraft an outside autopilot
    flies (c172x's own autopilot left out: ``[outside_autopilot]`` of its variant.toml),
  * in a plain ``jsbnav run`` (the error model, the table, the telemetry log between samples; the
    whole aircraft),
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
        # The two bare loops in turns of 200 steps, so that both see the same moments of a busy machine.
        labels = {False: "bare fdm.run() loop", True: "the same, own autopilot left out"}
        with Flight(jl.RUNWAY, 10.0, output_dir=folder / "whole") as whole, \
                Flight(jl.RUNWAY, 10.0, output_dir=folder / "outside", outside_autopilot=True) as outside:
            cpu_s, steps = {False: 0.0, True: 0.0}, round(a.seconds * whole.info.fdm_rate_hz) // 200 * 200
            for _ in range(steps // 200):
                for left_out, f in ((False, whole), (True, outside)):
                    run, c0 = f.fdm.run, time.thread_time()
                    for _ in range(200):
                        run()
                    cpu_s[left_out] += time.thread_time() - c0
        for left_out, label in labels.items():
            print(f"{label:34s} {cpu_s[left_out] / steps * 1e6:6.1f} us of CPU a step ({steps} steps)")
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
