"""`jsbnav run` on an hour-long flight against a bare loop of fdm.run() over the same script.

Both run in this process, alternating, on the same script with JSBSim's output files off; the
figure is the median over the repeats. The run's PNG plot is excluded from the ratio and its time
reported separately. Target (issue 2): run / bare <= 1.10.

    python benchmarks/run_overhead.py [--repeats 3] [--scenario scenarios/long_stochastic_failures.toml]
                                      [--also benchmarks/receiver_everything.toml]...

``--also`` flies more scenarios of the same script in the same rounds, each against the same bare
loops (issue 13: every receiver feature on, against the same target). Each run's CPU is given
beside its wall time: this process's (JSBSim, the flight's truth, and the receivers when they run
here) and the table's helper's (the table, the telemetry log, and the receivers when nothing in
the run needs their fixes: ``timing.receivers_in`` of the summary). On two cores the run takes
about the longer of the two: the run's time (``timing.flight_wall_s``) ends when the pipeline is
closed, which waits for the helper to have written every row and the log, so a helper that falls
behind lengthens it by as much. Besides the medians it prints the fastest run over the fastest bare
loop (the least disturbed of each) and each round's ratio.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

import jsbsim

from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent


def bare_loop(script: Path, scratch: str) -> tuple[float, int]:
    jsbsim.set_logger(jsbsim.DefaultLogger(jsbsim.LogLevel.FATAL))
    start = time.perf_counter()  # loading counts on both sides: jsbnav run's time includes it too
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.set_output_path(scratch)
    fdm.load_script(str(script))
    fdm.disable_output()
    fdm.run_ic()
    steps = 0
    run = fdm.run
    while run():
        steps += 1
    return time.perf_counter() - start, steps


def timed_run(scenario, run_dir: Path, plot: bool):
    """``jsbnav run`` of ``scenario``, with the CPU of this process and of its helper processes
    (the table's: it writes the table and the log, and runs the receivers when nothing here needs them)."""
    own0, kids0 = time.process_time(), resource.getrusage(resource.RUSAGE_CHILDREN)
    result = run_scenario(scenario, run_dir, plot=plot)
    own, kids = time.process_time() - own0, resource.getrusage(resource.RUSAGE_CHILDREN)
    return result, own, (kids.ru_utime + kids.ru_stime) - (kids0.ru_utime + kids0.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "long_stochastic_failures.toml")
    ap.add_argument("--also", type=Path, action="append", default=[], help="another scenario of the same script, in the same rounds")
    a = ap.parse_args()
    scenario = load_scenario(a.scenario)
    others = [load_scenario(path) for path in a.also]
    bare, runs, plots, cpu = [], [], [], []
    also = {path: [] for path in a.also}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeats):
            t, steps = bare_loop(scenario.flight.script, tmp)
            bare.append(t)
            result, own, helper = timed_run(scenario, Path(tmp) / f"run{i}", plot=(i == 0))
            runs.append(result.summary["timing"]["flight_wall_s"])
            cpu.append((own - (result.summary["timing"]["plot_s"] or 0.0), helper))
            if result.summary["timing"]["plot_s"] is not None:
                plots.append(result.summary["timing"]["plot_s"])
            for path, other in zip(a.also, others):
                other_result, own, helper = timed_run(other, Path(tmp) / f"{path.stem}{i}", plot=False)
                also[path].append((other_result.summary["timing"]["flight_wall_s"], own, helper,
                                   other_result.summary["timing"]["receivers_in"]))
    b, r = statistics.median(bare), statistics.median(runs)
    sim_s = result.summary["ground_truth"]["simulated_s"]
    print(f"{a.scenario.name}: {sim_s:.0f} s simulated, {steps} FDM steps at {result.summary['flight']['fdm_rate_hz']:.0f} Hz, "
          f"{result.summary['ground_truth']['samples']} receiver samples; median of {a.repeats}")
    print(f"bare fdm.run() loop: {b:6.2f} s  ({sim_s / b:5.0f}x real time, {b / steps * 1e6:.1f} us/step)")
    print(f"jsbnav run         : {r:6.2f} s  ({sim_s / r:5.0f}x real time), plot excluded; CPU: this process "
          f"{statistics.median(c[0] for c in cpu):5.2f} s, the table's helper {statistics.median(c[1] for c in cpu):5.2f} s; "
          f"receivers in the {result.summary['timing']['receivers_in']} process")
    print(f"PNG plot           : {plots[0]:6.2f} s  (separately)")
    print(f"run / bare = {r / b:.3f}  (target <= 1.10: {'met' if r / b <= 1.10 else 'NOT met'}); "
          f"fastest / fastest = {min(runs) / min(bare):.3f}; each round {_rounds(runs, bare)}")
    for path, times in also.items():
        o = statistics.median(t[0] for t in times)
        print(f"{path.name}: {o:6.2f} s, / bare = {o / b:.3f} (target <= 1.10: {'met' if o / b <= 1.10 else 'NOT met'}), "
              f"/ {a.scenario.name} = {o / r:.3f}; CPU: this process {statistics.median(t[1] for t in times):5.2f} s, "
              f"the table's helper {statistics.median(t[2] for t in times):5.2f} s; receivers in the {times[0][3]} process")
        print(f"    fastest / fastest bare = {min(t[0] for t in times) / min(bare):.3f}; each round {_rounds([t[0] for t in times], bare)}")


def _rounds(runs: list[float], bare: list[float]) -> str:
    """Each round's run over the same round's bare loop: a machine whose speed moves between
    minutes (this one's does, by more than the target's 10%) shows it here first."""
    return " ".join(f"{run / b:.3f}" for run, b in zip(runs, bare))


if __name__ == "__main__":
    main()
