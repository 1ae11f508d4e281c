"""Real SITL flights against their lockstep alone, per phase and per activity; campaign flights per minute on 1 and 2 workers.

Per autopilot, side by side in one run (the machine's load given before and after each part):

1. **The lockstep alone**, as the lockstep benchmarks fly it (their code, imported):
   ArduPlane (``benchmarks/json_lockstep.py``, ``real_arduplane``: SIM_RATE_HZ 400, pipelined,
   disarmed) on the runway and in flight (c172x's reset01, gliding); PX4
   (``benchmarks/px4_lockstep.py``, ``fly``: the bundled 100 Hz runway scenario as shipped, with
   ``takeoff = false``: PX4 up and given its parameters, not armed; disarmed in the air it sends
   zeros and the aircraft falls, so its lockstep alone is the runway's, for every phase).
2. **A real flight**, what ``jsbnav ardupilot`` / ``jsbnav px4`` fly
   (:func:`jsbnav.sitl.fly_ardupilot`, :func:`jsbnav.sitl.fly_px4`) on the bundled
   ``*_gnss_faults`` scenario, with the run's timing kept per sample
   (:class:`jsbnav.run_timing.RunTiming`), split into phases: ``start`` (the run set up, the
   autopilot launched and booted to its first frame; PX4's start-up at the wall clock's pace until
   its first answer), ``runway`` (to the ground station's arming), ``climb`` (armed: the takeoff
   roll and any sample climbing faster than 1 m/s) and ``cruise`` (airborne, climbing less). Each
   phase: simulated seconds, wall seconds, speed (x real time), the lockstep alone's speed for the
   same phase (the runway's: the alone's first seconds, as many as the real flight's runway took,
   :func:`first_seconds`) and the ratio (target >= 0.8), and where its wall time went, as a share of it:
   ``waits`` (for the autopilot: its boot, its turns), ``steps`` (JSBSim's own steps), ``frames``
   (the rest of the lockstep: controls in, state out), ``telem`` (the autopilot's telemetry read
   and recorded), ``gps`` (GPS_INPUT / HIL_GPS and the truth sent), ``gcs`` (jsbnav's ground
   station), ``table`` (the rows to the table's helper), ``rcv`` (the receivers: errors, fixes),
   ``other`` (the rest of the outputs), ``setup``. The lockstep alone's own split follows in the
   same columns.
3. **Campaign flights per minute**: the same flights (seeds) of ``jsbnav campaign --autopilot``
   on 1 worker and then on 2: flights per minute, simulated seconds per wall second, each flight's
   speed (its own run's wall time), and the 2-worker/1-worker ratio.

With ``--rounds N`` the lockstep alone and the real flight alternate N times (the machine's load
falls on both alike) and the per-phase ratios' medians close the autopilot's part.

    JSBNAV_ARDUPLANE=... JSBNAV_ARDUPILOT_DEFAULTS=... JSBNAV_PX4=... python benchmarks/sitl_campaign.py [--flights 4] [--seconds 30] [--rounds 1]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))

import json_lockstep  # noqa: E402  (the lockstep benchmarks' code: reused, not copied)
import px4_lockstep  # noqa: E402

from jsbnav import run_timing  # noqa: E402
from jsbnav.campaigns.campaign import AutopilotFlight, CampaignConfig, run_campaign  # noqa: E402
from jsbnav.errors import JsbnavError  # noqa: E402
from jsbnav.monitors.detectors import MonitorSpec  # noqa: E402
from jsbnav.run_timing import RunTiming  # noqa: E402
from jsbnav.scenario import load_scenario  # noqa: E402
from jsbnav.sitl import fly_ardupilot, fly_px4  # noqa: E402

SCENARIOS = {"ardupilot": REPO / "scenarios" / "ardupilot_gnss_faults.toml", "px4": REPO / "scenarios" / "px4_gnss_faults.toml"}
BINARY_OPTION = {"ardupilot": "arduplane", "px4": "px4"}
ENV = {"ardupilot": "JSBNAV_ARDUPLANE", "px4": "JSBNAV_PX4"}  # the library takes no environment: this script reads it
PHASES = ("start", "runway", "climb", "cruise")
CLIMBING_MPS = 1.0  # climb faster than this: the climb; airborne and slower: the cruise
AIRBORNE_M = 3.0  # true altitude above the start
# The columns of the breakdown: the run's activities (jsbnav.run_timing), grouped
COLUMNS = {
    "waits": (run_timing.WAITS,), "steps": (run_timing.STEPS,), "frames": (run_timing.FRAMES,),
    "telem": (run_timing.TELEMETRY,), "gps": (run_timing.GPS_LINK,), "gcs": ("GroundStation", "Px4GroundStation"),
    "table": ("SamplesWriter",), "rcv": (run_timing.RECEIVERS,), "setup": (run_timing.SETUP, run_timing.CLOSE),
}


def load() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def shares(parts: dict[str, float], wall_s: float) -> str:
    """The breakdown's columns, each a share of ``wall_s``; ``other``: the activities no column names."""
    named = {name for names in COLUMNS.values() for name in names}
    cells = [sum(parts.get(n, 0.0) for n in names) for names in COLUMNS.values()]
    cells.append(sum(v for k, v in parts.items() if k not in named))
    return " ".join(f"{100 * c / wall_s:5.1f}" if wall_s > 0 else f"{'':5s}" for c in cells)


def header() -> str:
    cols = " ".join(f"{c:>5s}" for c in (*COLUMNS, "other"))
    return f"{'':10s} {'phase':8s} {'sim s':>6s} {'wall s':>7s} {'x real':>7s} {'alone x':>7s} {'ratio':>6s}   % of the wall: {cols}"


# -- the lockstep alone ------------------------------------------------------------------------

def locked_parts(timing: RunTiming, locked_at_s: float) -> dict[str, float]:
    """Each activity's wall time over the samples after ``locked_at_s`` (the lockstep's own pace:
    the autopilot's boot and start-up left out, as the lockstep benchmarks time it)."""
    keep = [k for k, t in enumerate(timing.sample_times_s) if t > locked_at_s + 1e-9]
    return {name: sum(series[k] for k in keep) for name, series in timing.per_sample.items()}


def alone_ardupilot(binary: Path, seconds: float, folder: Path) -> dict[str, dict]:
    """json_lockstep's real ArduPlane, pipelined at SIM_RATE_HZ 400: on the runway, in flight."""
    airborne = folder / "airborne.xml"
    airborne.write_text(json_lockstep.RUNWAY.read_text().replace('initialize="reset00"', 'initialize="reset01"'))
    out = {}
    for where, script, label in (("runway", json_lockstep.RUNWAY, ""), ("in flight", airborne, "in flight")):
        timing = RunTiming(series=True)
        out[where] = json_lockstep.real_arduplane(folder, binary, script, 400, seconds, "pipelined", where=label, quiet=True,
                                                  timing=timing)
        out[where]["parts"] = locked_parts(timing, 0.1)  # its first frame comes in the first sample's
        out[where].update(timing=timing, locked_at_s=0.1)
    return {"runway": out["runway"], "climb": out["in flight"], "cruise": out["in flight"]}


def alone_px4(binary: str, seconds: float, folder: Path) -> dict[str, dict]:
    """px4_lockstep's flight as shipped (100 Hz), not armed: PX4's lockstep alone, on the runway."""
    shipped = next(c for c in px4_lockstep.CONFIGS if c.name == "100 Hz, as shipped")
    timing = RunTiming(series=True)
    r = px4_lockstep.fly(shipped, seconds, binary, folder, takeoff=False, timing=timing)
    figures = {"x_real": r["speed"], "parts": locked_parts(timing, r["locked_at_s"]), "timing": timing, "locked_at_s": r["locked_at_s"]}
    return {"runway": figures, "climb": figures, "cruise": figures}


def first_seconds(figures: dict, sim_s: float, period_s: float) -> dict:
    """The lockstep alone over its first ``sim_s`` simulated seconds after its start: the real flight's
    runway phase is those seconds of the autopilot's life, from its first frame to its arming, and an
    autopilot's first seconds are not its twentieth (PX4 alone, 2026-12-25: its first 4.4-4.8 s at
    11.5-12.9x real time against 14.1-14.6x over 20 s at load 1.5-2.2; its first 4.1-6.4 s at
    18.4-30.5x against 9.6-12.2x over 20 s, at load 0.4-1.2, an hour later). All of it if the alone
    flew less."""
    timing, locked = figures["timing"], figures["locked_at_s"]
    keep = [k for k, t in enumerate(timing.sample_times_s) if locked + 1e-9 < t <= locked + sim_s + 1e-9]
    parts = {name: sum(series[k] for k in keep) for name, series in timing.per_sample.items()}
    return {"x_real": len(keep) * period_s / sum(parts.values()), "parts": parts, "window_s": len(keep) * period_s}


# -- a real flight, by phase -------------------------------------------------------------------

def real_flight(kind: str, binary: str, folder: Path, seconds: float | None) -> tuple[dict, RunTiming, Path]:
    """One flight as the command flies it, its timing kept per sample: (its summary, the timing, its run folder)."""
    scenario = load_scenario(SCENARIOS[kind])
    if seconds is not None:
        scenario = dataclasses.replace(scenario, flight=dataclasses.replace(scenario.flight, duration_s=seconds))
    timing = RunTiming(series=True)
    run_dir = folder / f"real-{kind}"
    if kind == "ardupilot":
        result = fly_ardupilot(scenario, run_dir, binary=binary, defaults=os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS"), plot=False,
                               timing=timing)
    else:
        result = fly_px4(scenario, run_dir, binary=binary, plot=False, timing=timing)
    if result.summary["status"] != "completed":
        raise JsbnavError(f"{kind}: the real flight {result.summary['status']}: {result.summary['error']}")
    return result.summary, timing, run_dir


def phase_of_samples(kind: str, summary: dict, timing: RunTiming, run_dir: Path) -> list[str]:
    """Each sample's phase (module docstring), from the ground station's arming and the table's truth."""
    if kind == "ardupilot":
        armed = next(e["time_s"] for e in summary["driver"]["arduplane"]["ground_station"] if e["event"].startswith("armed"))
        started = 1 / summary["flight"]["receiver_rate_hz"]  # ArduPlane's first frame comes in the first sample's frames
    else:
        armed = summary["px4"]["armed_at_s"]
        started = summary["driver"]["lockstep_started_at_s"]
    with (run_dir / "samples.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    altitude0 = float(rows[0]["true_altitude_m"])
    out = []
    for t, row in zip(timing.sample_times_s, rows):
        if t <= started + 1e-9:
            out.append("start")
        elif armed is None or t < armed:
            out.append("runway")
        else:
            airborne = float(row["true_altitude_m"]) - altitude0 > AIRBORNE_M
            out.append("climb" if not airborne or -float(row["true_v_down_mps"]) > CLIMBING_MPS else "cruise")
    return out


def by_phase(timing: RunTiming, phases: list[str], period_s: float) -> dict[str, dict]:
    """Per phase: simulated and wall seconds and each activity's part (setup and close in the start's)."""
    out: dict[str, dict] = {}
    for name, series in timing.per_sample.items():
        for k, phase in enumerate(phases):
            parts = out.setdefault(phase, {"samples": 0, "parts": {}})["parts"]
            parts[name] = parts.get(name, 0.0) + series[k]
    for k, phase in enumerate(phases):
        out[phase]["samples"] += 1
    for phase, figures in out.items():
        if phase == "start":
            figures["parts"][run_timing.SETUP] = timing.totals.get(run_timing.SETUP, 0.0)
        figures["wall_s"] = sum(figures["parts"].values())
        figures["sim_s"] = (figures["samples"] - (1 if phase == "start" else 0)) * period_s  # sample 0 is t = 0
    return out


def print_flight(kind: str, phases: dict[str, dict], alone: dict[str, dict], total_wall_s: float, sim_s: float) -> list[float]:
    ratios = []
    for phase in PHASES:
        if phase not in phases:
            continue
        p = phases[phase]
        x = p["sim_s"] / p["wall_s"] if p["wall_s"] > 0 else float("nan")
        ref = alone.get(phase)
        if ref is not None and phase != "start":
            ratios.append(x / ref["x_real"])
            against = f"{ref['x_real']:7.1f} {x / ref['x_real']:6.2f}"
        else:
            against = f"{'':7s} {'':6s}"
        print(f"{kind:10s} {phase:8s} {p['sim_s']:6.1f} {p['wall_s']:7.2f} {x:7.1f} {against}   {'':14s} {shares(p['parts'], p['wall_s'])}")
    print(f"{kind:10s} {'whole':8s} {sim_s:6.1f} {total_wall_s:7.2f} {sim_s / total_wall_s:7.1f}")
    for where in ("runway", "climb") if kind == "ardupilot" else ("runway",):
        parts = alone[where]["parts"]
        label = f"alone, first {alone[where]['window_s']:.0f} s" if where == "runway" else "alone, in flight"
        print(f"{kind:10s} {label:17s} {'':14s} {alone[where]['x_real']:7.1f} {'':6s}   {'':14s} "
              f"{shares(parts, sum(parts.values()))}")
    return ratios


# -- campaigns ---------------------------------------------------------------------------------

def measure(kind: str, binary: str | None, flights: int, workers: int, folder: Path) -> dict[str, float]:
    flight = AutopilotFlight.resolve(kind, binary or os.environ.get(ENV[kind]), os.environ.get("JSBNAV_ARDUPILOT_DEFAULTS"))
    runs = folder / f"runs-{kind}-{workers}"
    config = CampaignConfig(SCENARIOS[kind], flights, (MonitorSpec("cusum"),), autopilot=flight, keep_runs_dir=runs)
    with tempfile.TemporaryDirectory(prefix="jsbnav-bench-", dir=folder) as out:
        started = time.perf_counter()
        summary, _, outcomes = run_campaign(config, Path(out), workers=workers, quiet=True)
        wall_s = time.perf_counter() - started
    failed = [o for o in outcomes if o.status != "completed"]
    if failed:
        raise JsbnavError(f"{kind}: {len(failed)} flight(s) failed, e.g. seed {failed[0].seed}: {failed[0].status}")
    simulated_s = sum(o.samples - 1 for o in outcomes) / 10.0
    each = []
    for path in sorted(runs.glob("seed*/summary.json")):
        s = json.loads(path.read_text())
        each.append(s["timing"]["speedup_vs_real_time"])
    return {"wall_s": wall_s, "flights_per_min": 60.0 * flights / wall_s, "sim_s_per_wall_s": simulated_s / wall_s,
            "each_x": each}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=4, help="campaign flights per measurement (default 4; 0: no campaigns)")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds of each lockstep-alone flight (default 30)")
    ap.add_argument("--flight-seconds", type=float, help="the real flight's length (default: the scenario's, 90 s)")
    ap.add_argument("--rounds", type=int, default=1, help="lockstep alone and real flight, alternated this many times (default 1)")
    ap.add_argument("--autopilot", choices=("ardupilot", "px4"), action="append", help="default: each whose binary is set")
    ap.add_argument("--arduplane", help="default $JSBNAV_ARDUPLANE")
    ap.add_argument("--px4", help="default $JSBNAV_PX4")
    args = ap.parse_args()
    kinds = args.autopilot or [k for k, env in ENV.items() if getattr(args, BINARY_OPTION[k]) or os.environ.get(env)]
    if not kinds:
        print("no autopilot: set $JSBNAV_ARDUPLANE and/or $JSBNAV_PX4 (or --arduplane/--px4)", file=sys.stderr)
        return 1
    print(f"sitl_campaign.py, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, {load()}")
    try:
        with tempfile.TemporaryDirectory(prefix="jsbnav-sitl-bench-") as tmp:
            folder = Path(tmp)
            for kind in kinds:
                binary = getattr(args, BINARY_OPTION[kind]) or os.environ.get(ENV[kind])
                every: list[list[float]] = []
                for round_ in range(1, args.rounds + 1):
                    print(f"\n{kind}, round {round_} of {args.rounds}: the lockstep alone ({args.seconds:g} s each), then a real "
                          f"flight of {SCENARIOS[kind].name}, {load()}")
                    alone = (alone_ardupilot(Path(binary), args.seconds, folder) if kind == "ardupilot"
                             else alone_px4(binary, args.seconds, folder))
                    summary, timing, run_dir = real_flight(kind, binary, folder, args.flight_seconds)
                    period_s = 1.0 / summary["flight"]["receiver_rate_hz"]
                    phases = by_phase(timing, phase_of_samples(kind, summary, timing, run_dir), period_s)
                    if "runway" in phases:  # the same seconds of the autopilot's life (first_seconds)
                        whole = alone["runway"]
                        alone = {**alone, "runway": first_seconds(whole, phases["runway"]["sim_s"], period_s)}
                        print(f"{kind:10s} the lockstep alone on the runway: {alone['runway']['x_real']:.1f}x real time in its first "
                              f"{alone['runway']['window_s']:.1f} s, {whole['x_real']:.1f}x over its {args.seconds:g} s")
                    print(header())
                    sim_s = (len(timing.sample_times_s) - 1) * period_s
                    ratios = print_flight(kind, phases, alone, timing.wall_s, sim_s)
                    every.append(ratios)
                    print(f"{kind:10s} real / alone per phase: {', '.join(f'{r:.2f}' for r in ratios)} (target >= 0.8); {load()}")
                if args.rounds > 1:
                    medians = [statistics.median(r[i] for r in every) for i in range(min(map(len, every)))]
                    print(f"{kind:10s} real / alone per phase, median of {args.rounds} rounds: {', '.join(f'{r:.2f}' for r in medians)}")
                if args.flights > 0:
                    print(f"{'autopilot':10s} {'workers':>7s} {'wall s':>8s} {'flights/min':>12s} {'sim s/wall s':>13s}  each flight x real")
                    rows = {w: measure(kind, binary, args.flights, w, folder) for w in (1, 2)}
                    for w, r in rows.items():
                        each = ", ".join(f"{x:.1f}" for x in r["each_x"])
                        print(f"{kind:10s} {w:7d} {r['wall_s']:8.1f} {r['flights_per_min']:12.2f} {r['sim_s_per_wall_s']:13.2f}  "
                              f"{each} (median {statistics.median(r['each_x']):.1f})")
                    print(f"{kind:10s} scaling 2 workers / 1 worker: {rows[2]['flights_per_min'] / rows[1]['flights_per_min']:.2f}x; "
                          f"{load()}")
    except JsbnavError as exc:
        print(f"jsbnav: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
