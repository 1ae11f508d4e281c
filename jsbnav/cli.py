"""The command line: a thin layer over :mod:`jsbnav.runner` and :mod:`jsbnav.scenario`.

``main(argv) -> int`` never lets a traceback out for a known error: every
:class:`~jsbnav.errors.JsbnavError` becomes one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from . import __version__
from .errors import JsbnavError, RunInterrupted
from .flight import PROJECT_AIRCRAFT_DIR, available_aircraft, data_dir
from .scenario import load_scenario
from .hil import DEFAULT_HIL_URL
from .stream import MESSAGES, PROFILES

__all__ = ["main", "SCENARIOS_DIR", "DEFAULT_SCENARIO"]

SCENARIOS_DIR = data_dir("scenarios")
DEFAULT_SCENARIO = SCENARIOS_DIR / "cruise_mean_jump.toml"
ARDUPILOT_SCENARIO = SCENARIOS_DIR / "ardupilot_runway.toml"

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jsbnav", description="Fault-aware satellite-navigation errors for JSBSim flights.")
    p.add_argument("--version", action="version", version=f"jsbnav {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="fly a scenario and write its run folder")
    run.add_argument("scenario", nargs="?", type=Path, default=DEFAULT_SCENARIO,
                     help="scenario file (default: the bundled scenarios/cruise_mean_jump.toml)")
    run.add_argument("--seed", type=_seed, help="seed for every random stream (overrides the scenario's)")
    run.add_argument("--out", type=_folder, help="run folder (default: the scenario's output.dir, else runs/NAME-seedN)")
    run.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    run.add_argument("--quiet", action="store_true", help="no progress indicator, no closing line")
    run.add_argument("--mavlink", action="append", metavar="URL",
                     help="stream MAVLink to this connection string (repeatable; replaces the scenario's outputs): "
                          "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, a serial device")
    run.add_argument("--profile", choices=tuple(PROFILES), help="the MAVLink message set (overrides the scenario's)")
    run.add_argument("--rate", action="append", type=_rate, metavar="MESSAGE=HZ", default=[],
                     help="override one message's rate, e.g. GPS_RAW_INT=5 or HEARTBEAT=0 (off); repeatable")
    run.add_argument("--realtime", nargs="?", const=1.0, type=_factor, metavar="FACTOR",
                     help="lock simulated time to the wall clock (default factor 1; 2 is twice as fast)")
    run.add_argument("--hil", nargs="?", const=DEFAULT_HIL_URL, metavar="URL",
                     help=f"be the simulator of a HIL autopilot (PX4) on URL (default {DEFAULT_HIL_URL}); "
                          "also on when the scenario has a [hil] table")
    run.add_argument("--free-run", action="store_true", help="HIL without lockstep: do not wait for the controller's answers")
    run.add_argument("--hil-timeout", type=_factor, metavar="S",
                     help="HIL lockstep: end the run when the controller has not answered for S seconds (default 5)")

    ap = sub.add_parser("ardupilot", help="be the world of an ArduPilot SITL: its JSON physics backend, with GPS over GPS_INPUT")
    ap.add_argument("scenario", nargs="?", type=Path, default=ARDUPILOT_SCENARIO,
                    help="scenario file (default: the bundled scenarios/ardupilot_runway.toml)")
    ap.add_argument("--listen", type=_host_port, default=("127.0.0.1", 9002), metavar="HOST:PORT",
                    help="where ArduPilot's servo frames arrive (UDP; default 127.0.0.1:9002, ArduPilot's --model JSON:127.0.0.1)")
    ap.add_argument("--mavlink", action="append", metavar="URL",
                    help="ArduPilot's MAVLink port, for GPS_INPUT out and its telemetry in (repeatable; replaces the "
                         "scenario's outputs), e.g. tcp:127.0.0.1:5762 (SITL's SERIAL1)")
    ap.add_argument("--controls", type=Path, metavar="FILE",
                    help="the servo mapping ([[servo]] entries; default: the aircraft's controls.toml)")
    ap.add_argument("--timeout", type=_factor, metavar="S",
                    help="end the run when ArduPilot has sent nothing for S seconds (default: wait until Ctrl-C)")
    ap.add_argument("--seed", type=_seed, help="seed for every random stream (overrides the scenario's)")
    ap.add_argument("--out", type=_folder, help="run folder (default: the scenario's output.dir, else runs/NAME-seedN)")
    ap.add_argument("--rate", action="append", type=_rate, metavar="MESSAGE=HZ", default=[],
                    help="override one message's rate, e.g. GPS_INPUT=5; repeatable")
    ap.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    ap.add_argument("--quiet", action="store_true", help="no progress indicator, no closing line")

    val = sub.add_parser("validate", help="check scenario files without flying them")
    val.add_argument("scenarios", nargs="+", type=Path)

    sub.add_parser("list", help="show the bundled scenarios and the aircraft that can be used")

    sc = sub.add_parser("score", help="score a monitor's alarms against a run's ground truth")
    sc.add_argument("run", type=Path, help="a run folder (samples.csv, summary.json, telemetry.tlog)")
    sc.add_argument("--alarms", type=Path, help="a CSV of alarm times (column time_s); default: the alarms in the run's telemetry log")
    sc.add_argument("--grace", type=float, default=0.0, metavar="S", help="an alarm up to S seconds after a failure ended still detects it")
    return p


def _seed(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def _folder(text: str) -> Path:
    if not text or "\x00" in text:
        raise argparse.ArgumentTypeError(f"must name a folder, got {text!r}")
    return Path(text)


def _rate(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        rate = float(value)
    except ValueError:
        rate = float("nan")
    if not sep or name not in MESSAGES or not rate >= 0 or rate == float("inf"):
        raise argparse.ArgumentTypeError(f"must be MESSAGE=HZ with MESSAGE one of {', '.join(MESSAGES)} and HZ >= 0, got {text!r}")
    return name, rate


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"must be HOST:PORT with PORT in 0..65535, e.g. 127.0.0.1:9002, got {text!r}")
    return host, int(port)


def _factor(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _cmd_run(args) -> int:
    from .runner import run_scenario

    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.with_seed(args.seed)
    if args.mavlink or args.profile or args.rate:
        scenario = scenario.with_mavlink(args.mavlink, args.profile, args.rate)
    if (args.free_run or args.hil_timeout is not None) and args.hil is None and scenario.hil is None:
        print("jsbnav run: --free-run and --hil-timeout need --hil or a scenario with a [hil] table", file=sys.stderr)
        return EXIT_USAGE
    if args.hil is not None or args.free_run or args.hil_timeout is not None:
        scenario = scenario.with_hil(args.hil, False if args.free_run else None, args.hil_timeout)
    try:
        result = run_scenario(scenario, args.out, plot=False if args.no_plot else None,
                              progress=None if args.quiet else sys.stderr, realtime=args.realtime)
    except RunInterrupted as exc:
        print(f"jsbnav: {exc}; the samples recorded so far are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        s = result.summary
        gt = s["ground_truth"]
        print(
            f"{scenario.name}: {gt['samples']} samples over {gt['simulated_s']:.1f} s "
            f"({s['timing']['speedup_vs_real_time']:.0f}x real time), "
            f"{gt['failures']} failure(s), {gt['time_failed_s']:.1f} s failed -> {result.run_dir}"
        )
    return 0


def _cmd_ardupilot(args) -> int:
    from .ardupilot import ArduPilotJSON, JsonBackendConfig
    from .runner import run_scenario

    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.with_seed(args.seed)
    scenario = scenario.with_mavlink(args.mavlink, "ardupilot", args.rate)
    if not scenario.mavlink.outputs:
        raise JsbnavError(f"{args.scenario}: no MAVLink output for GPS_INPUT: give ArduPilot's MAVLink port with --mavlink, "
                          "e.g. --mavlink tcp:127.0.0.1:5762")
    host, port = args.listen
    config = JsonBackendConfig(host=host, port=port, timeout_s=args.timeout, controls=args.controls)
    with ArduPilotJSON(config, _say) as backend:
        try:
            result = run_scenario(scenario, args.out, plot=False if args.no_plot else None,
                                  progress=None if args.quiet else sys.stderr, warn=_say, driver=backend)
        except RunInterrupted as exc:
            print(f"jsbnav: {exc}; the samples recorded so far are kept", file=sys.stderr)
            return EXIT_INTERRUPTED
    if not args.quiet:
        s = result.summary
        gt, d = s["ground_truth"], s["driver"]
        ended = f"; {d['ended']}" if d["ended"] else ""
        print(
            f"{scenario.name}: {gt['samples']} samples over {gt['simulated_s']:.1f} s, {d['frames']} frames from ArduPilot "
            f"({d['lost_frames']} lost, {d['duplicate_frames']} repeated, {len(d['restarts'])} restart(s)){ended}, "
            f"{gt['failures']} failure(s) -> {result.run_dir}"
        )
    return 0


def _say(line: str) -> None:
    print(f"jsbnav: {line}", file=sys.stderr, flush=True)


def _cmd_validate(args) -> int:
    for path in args.scenarios:
        s = load_scenario(path)
        p = s.ground_speed
        print(
            f"ok: {path}: {s.name}: {s.flight.script_as_written} at {s.flight.receiver_rate_hz:g} Hz, "
            f"{len(p.variance_states)} variance state(s), "
            f"P(failed) = {_failure_probability(p)}, {len(p.schedule)} scheduled fault(s)"
        )
    return 0


def _cmd_score(args) -> int:
    import json

    from .records import read_samples
    from .score import read_alarm_csv, read_alarm_tlog, score
    from .stream import parse_utc

    samples, summary_path = args.run / "samples.csv", args.run / "summary.json"
    if not samples.is_file() or not summary_path.is_file():
        raise JsbnavError(f"{args.run}: not a run folder (needs samples.csv and summary.json)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        period = summary["scenario"]["sns"]["ground_speed"]["sample_period_s"]
        start = parse_utc(summary["scenario"]["mavlink"]["start_time_utc"])
    except (ValueError, KeyError, TypeError) as exc:
        raise JsbnavError(f"{summary_path}: not a jsbnav summary ({type(exc).__name__}: {exc})") from None
    cols = read_samples(samples)
    alarms = read_alarm_csv(args.alarms) if args.alarms else read_alarm_tlog(args.run / "telemetry.tlog", start)
    result = score(cols["time_s"], cols["failure_indicator"], cols["variance_state"], alarms, period, args.grace)
    f = result["failures"]
    print(json.dumps(result, indent=2))
    print(
        f"{f['detected']}/{f['episodes']} failures detected, {f['missed']} missed, "
        f"{result['false_alarms']} false alarm(s) ({result['false_alarms_per_flight_hour']:.3g} per flight hour)",
        file=sys.stderr,
    )
    return 0


def _failure_probability(params) -> str:
    try:
        return f"{params.stationary_failure_probability():.3g}"
    except JsbnavError:  # a reducible failure chain: it has no single stationary probability
        return "set by its initial distribution"


def _cmd_list(args) -> int:
    print("Scenarios (scenarios/):")
    for path in sorted(SCENARIOS_DIR.glob("*.toml")):
        try:
            s = load_scenario(path)
            print(f"  {path.name:34s} {s.description.splitlines()[0] if s.description else s.name}")
        except JsbnavError as exc:
            print(f"  {path.name:34s} INVALID: {exc}")
    print("Aircraft (aircraft_configs/ first, then JSBSim's bundled aircraft):")
    for name, folder in available_aircraft():
        origin = "aircraft_configs" if folder == PROJECT_AIRCRAFT_DIR else "jsbsim"
        print(f"  {name:20s} {origin}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its usage line already
        return EXIT_USAGE if exc.code else 0
    handler = {"run": _cmd_run, "ardupilot": _cmd_ardupilot, "validate": _cmd_validate, "list": _cmd_list,
               "score": _cmd_score}[args.command]
    try:  # SIGTERM before a run has taken over the signals (loading, checking) ends like Ctrl-C
        previous_sigterm = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        previous_sigterm = None
    try:
        return handler(args)
    except BrokenPipeError:  # `jsbnav list | head`: the reader has all it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the interpreter's final flush stays quiet
        return 0
    except KeyboardInterrupt:
        print("jsbnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except JsbnavError as exc:
        print(f"jsbnav: {exc}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)


def _terminate(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
