"""The command line: a thin layer over :mod:`jsbnav.runner` and :mod:`jsbnav.scenario`.

``main(argv) -> int`` never lets a traceback out for a known error: every
:class:`~jsbnav.errors.JsbnavError` becomes one line on stderr and a non-zero exit code.

Exit codes: 0 done; 1 bad input (a scenario, suite or other file that is missing or wrong, a run
that failed); 2 a usage error: a bad option value or combination, said in one line that names the
option and the value (``jsbnav campaign: --runs must be an integer in 1..1000000 ..., got 1000001``);
74 a record could not be written (a full disk, a file past its size limit, a read-only or vanished
folder: :class:`~jsbnav.errors.WriteError`; the number is sysexits.h's EX_IOERR), what was written
before it whole; 130 interrupted. Every SCENARIO argument is a file or a bundled scenario's name
(:func:`jsbnav.scenario.find_scenario`: a file of that name in the current folder wins).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from . import __version__
from .autopilots.ardupilot_json import LOCKSTEP_MODES
from .autopilots.gcs_forward import TRUTH_SYSTEM_ID
from .autopilots.gps_port import GPS_PROTOCOLS
from .autopilots.px4_hil import DEFAULT_HIL_URL
from .errors import JsbnavError, RunInterrupted, UsageError, WriteError
from .mavlink.link import LinkError, check_url
from .mavlink.stream import MESSAGES, PROFILES
from .runner import warn_stderr
from .scenario import BUNDLED_SCENARIOS_DIR, DEFAULT_RECEIVER_RATE_HZ, Scenario, find_scenario, load_scenario
from .sim.aircraft import PROJECT_AIRCRAFT_DIR, available_aircraft

__all__ = ["main", "DEFAULT_SCENARIO", "EXIT_ERROR", "EXIT_USAGE", "EXIT_WRITE_FAILED", "EXIT_INTERRUPTED"]

DEFAULT_SCENARIO = BUNDLED_SCENARIOS_DIR / "cruise_mean_jump.toml"
ARDUPILOT_SCENARIO = BUNDLED_SCENARIOS_DIR / "ardupilot_runway.toml"
PX4_SCENARIO = BUNDLED_SCENARIOS_DIR / "px4_runway.toml"
GCS_HELP = ("a ground station to watch the flight from (repeatable; pymavlink connection strings): the autopilot's MAVLink "
            f"forwarded both ways, the true aircraft beside it as system {TRUTH_SYSTEM_ID}, e.g. udpout:127.0.0.1:14550 "
            "(QGroundControl, MAVProxy) or tcpin:127.0.0.1:14560; needs the autopilot jsbnav starts")

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_WRITE_FAILED = 74  # sysexits.h's EX_IOERR: a record could not be written (jsbnav.errors.WriteError)
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with its usage errors as one line (the option, the value, where help is)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{_usage_line(self.prog, message)}\n")


def _usage_line(prog: str, message: str) -> str:
    return f"{prog}: {message} (see {prog} --help)".replace("\n", "\\n")  # one line, whatever a value holds


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jsbnav", description="Fault-aware satellite-navigation errors for JSBSim flights.")
    p.add_argument("--version", action="version", version=f"jsbnav {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (_run_parser, _ardupilot_parser, _px4_parser, _validate_parser, _list_parser, _score_parser,
                _monitor_parser, _campaign_parser, _compare_parser, _regress_parser):
        add(sub)
    return p


def _run_parser(sub) -> None:
    run = sub.add_parser("run", help="fly a scenario and write its run folder")
    run.add_argument("scenario", nargs="?", type=_scenario_file, default=DEFAULT_SCENARIO,
                     help="scenario file, or a bundled scenario's name (see jsbnav list; default: cruise_mean_jump.toml)")
    run.add_argument("--seed", type=_seed, help="seed for every random stream (overrides the scenario's)")
    run.add_argument("--out", type=_folder, help="run folder (default: the scenario's output.dir, else runs/NAME-seedN)")
    run.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    run.add_argument("--quiet", action="store_true", help="no progress indicator, no closing line")
    run.add_argument("--mavlink", action="append", type=_connection, metavar="URL",
                     help="stream MAVLink to this connection string (repeatable; replaces the scenario's outputs): "
                          "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, a serial device")
    run.add_argument("--gps", action="append", type=_gps_spec, metavar="PROTOCOL[@HZ]:LINK",
                     help="send the receiver in its own protocol (repeatable; replaces the scenario's [[gps_output]]): "
                          "ubx:pty, nmea@5:tcpin:127.0.0.1:5780, ubx:/dev/ttyUSB0,115200 (docs/receiver-protocols.md)")
    run.add_argument("--profile", choices=tuple(PROFILES), help="the MAVLink message set (overrides the scenario's)")
    run.add_argument("--rate", action="append", type=_rate, metavar="MESSAGE=HZ", default=[],
                     help="override one message's rate, e.g. GPS_RAW_INT=5 or HEARTBEAT=0 (off); repeatable")
    run.add_argument("--realtime", nargs="?", const=1.0, type=_factor, metavar="FACTOR",
                     help="lock simulated time to the wall clock (default factor 1; 2 is twice as fast)")
    run.add_argument("--hil", nargs="?", const=DEFAULT_HIL_URL, type=_connection, metavar="URL",
                     help=f"be the simulator of a HIL autopilot (PX4) on URL (default {DEFAULT_HIL_URL}); "
                          "also on when the scenario has a [hil] table")
    run.add_argument("--free-run", action="store_true", help="HIL without lockstep: do not wait for the controller's answers")
    run.add_argument("--hil-timeout", type=_factor, metavar="S",
                     help="HIL lockstep: end the run when the controller has not answered for S seconds (default 5)")


def _ardupilot_parser(sub) -> None:
    ap = sub.add_parser("ardupilot", help="be the world of an ArduPilot SITL: its JSON physics backend, with GPS over GPS_INPUT")
    ap.add_argument("scenario", nargs="?", type=_scenario_file, default=ARDUPILOT_SCENARIO,
                    help="scenario file, or a bundled scenario's name (default: ardupilot_runway.toml)")
    ap.add_argument("--listen", type=_host_port, default=("127.0.0.1", 9002), metavar="HOST:PORT",
                    help="where ArduPilot's servo frames arrive (UDP; default 127.0.0.1:9002, ArduPilot's --model JSON:127.0.0.1)")
    ap.add_argument("--mavlink", action="append", type=_connection, metavar="URL",
                    help="ArduPilot's MAVLink port, for GPS_INPUT out and its telemetry in (repeatable; replaces the "
                         "scenario's outputs), e.g. tcp:127.0.0.1:5762 (SITL's SERIAL1)")
    ap.add_argument("--controls", type=Path, metavar="FILE",
                    help="the servo mapping ([[servo]] entries; default: the aircraft's controls.toml)")
    ap.add_argument("--timeout", type=_factor, metavar="S",
                    help="end the run when ArduPilot, after its first frame, has sent nothing for S seconds "
                         "(default: wait until Ctrl-C; 10 with --arduplane)")
    ap.add_argument("--connect-timeout", type=_factor, metavar="S",
                    help="fail when ArduPilot's first frame has not come within S seconds (default: wait; 60 with --arduplane)")
    ap.add_argument("--arduplane", metavar="PATH",
                    help="start this ArduPlane SITL binary (default: $JSBNAV_ARDUPLANE; neither: wait for one started by hand)")
    ap.add_argument("--defaults", metavar="FILE[,FILE]",
                    help="ArduPilot defaults files loaded before the aircraft's ardupilot.parm, e.g. ArduPilot's "
                         "Tools/autotest/models/plane.parm (default: $JSBNAV_ARDUPILOT_DEFAULTS)")
    ap.add_argument("--mission", type=Path, metavar="FILE",
                    help="a QGC WPL 110 .waypoints mission: uploaded, then AUTO and armed (needs --arduplane; "
                         "default: the scenario's ardupilot.mission)")
    ap.add_argument("--lockstep", choices=LOCKSTEP_MODES,
                    help="pipelined: send each frame's answer ahead of it, as soon as the steps before it are made, and step "
                         "the flight while ArduPilot computes the next (its servos act one frame later); strict: step, "
                         "then answer (default: the scenario's "
                         "ardupilot.lockstep, pipelined)")
    ap.add_argument("--speedup", type=_factor, metavar="X",
                    help="with --arduplane: SIM_SPEEDUP, how much faster than real time ArduPilot may run (default 100)")
    ap.add_argument("--seed", type=_seed, help="seed for every random stream (overrides the scenario's)")
    ap.add_argument("--out", type=_folder, help="run folder (default: the scenario's output.dir, else runs/NAME-seedN)")
    ap.add_argument("--rate", action="append", type=_rate, metavar="MESSAGE=HZ", default=[],
                    help="override one message's rate, e.g. GPS_INPUT=5; repeatable")
    ap.add_argument("--gcs", action="append", default=[], type=_connection, metavar="URL",
                    help=GCS_HELP)
    ap.add_argument("--gps", choices=GPS_PROTOCOLS,
                    help="ArduPlane's own GPS driver on SERIAL3 gets the receiver's bytes in this protocol instead of "
                         "GPS_INPUT (GPS1_TYPE 2 u-blox, 5 NMEA; needs --arduplane)")
    ap.add_argument("--listen-address", choices=("127.0.0.1", "0.0.0.0"), default="127.0.0.1", metavar="ADDRESS",
                    help="with --arduplane: 127.0.0.1 (default), its serial ports connect to jsbnav on loopback and it "
                         "listens on no TCP port; 0.0.0.0, SITL's own TCP servers on every interface (SERIAL0 5760 + 10 N, "
                         "SERIAL1, SERIAL2: anyone on the network can connect; docs/autopilots.md, What listens where)")
    ap.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    ap.add_argument("--quiet", action="store_true", help="no progress indicator, no closing line")


def _px4_parser(sub) -> None:
    px4 = sub.add_parser("px4", help="fly PX4 SITL: its HIL simulator in lockstep and its ground station (parameters, arm, takeoff)")
    px4.add_argument("scenario", nargs="?", type=_scenario_file, default=PX4_SCENARIO,
                     help="scenario file with a [hil] table, or a bundled scenario's name (default: px4_runway.toml)")
    px4.add_argument("--px4", metavar="PATH", help="the PX4 SITL binary (bin/px4 of a px4_sitl_default build) to start and stop; "
                                                  "default $JSBNAV_PX4; without either, wait for a PX4 started by hand")
    px4.add_argument("--px4-romfs", type=Path, metavar="DIR",
                     help="its ROMFS (default $JSBNAV_PX4_ROMFS, else etc/ beside the binary's bin/)")
    px4.add_argument("--instance", type=_instance, metavar="N",
                     help="PX4 instance (-i N: simulator TCP 4560+N, GCS UDP 18570+N); default: the first with free ports "
                          "when jsbnav starts PX4, else 0")
    px4.add_argument("--params", type=Path, metavar="FILE",
                     help="PX4 parameters to set over MAVLink before arming (default: the aircraft's px4.params)")
    px4.add_argument("--no-takeoff", action="store_true", help="set the parameters but do not arm or take off")
    px4.add_argument("--seed", type=_seed, help="seed for every random stream (overrides the scenario's)")
    px4.add_argument("--out", type=_folder, help="run folder (default: the scenario's output.dir, else runs/NAME-seedN)")
    px4.add_argument("--gcs", action="append", default=[], type=_connection, metavar="URL",
                     help=GCS_HELP)
    px4.add_argument("--gps", choices=GPS_PROTOCOLS,
                     help="PX4's own gps driver on a pseudo-terminal gets the receiver's bytes in this protocol instead "
                          "of HIL_GPS (needs --px4)")
    px4.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    px4.add_argument("--quiet", action="store_true", help="no progress indicator, no closing line")


def _validate_parser(sub) -> None:
    val = sub.add_parser("validate", help="check scenario files without flying them")
    val.add_argument("scenarios", nargs="+", type=_scenario_file, metavar="SCENARIO",
                     help="scenario files (TOML) or bundled scenarios' names; each is reported, and the exit code is 1 "
                          "if any is invalid")


def _list_parser(sub) -> None:
    sub.add_parser("list", help="show the bundled scenarios and the aircraft that can be used")


def _score_parser(sub) -> None:
    sc = sub.add_parser("score", help="score a monitor's alarms against a run's ground truth")
    sc.add_argument("run", type=Path, help="a run folder (samples.csv, summary.json, telemetry.tlog)")
    sc.add_argument("--alarms", type=Path, help="a CSV of alarm times (column time_s); default: the alarms in the run's telemetry log")
    sc.add_argument("--grace", type=_nonnegative, default=0.0, metavar="S",
                    help="an alarm up to S seconds after a failure ended still detects it")
    sc.add_argument("--settle", type=_nonnegative, default=0.0, metavar="S",
                    help="an alarm up to S seconds after a failure ended (the recovery) is no false alarm, nor a detection")
    sc.add_argument("--autopilot", action="store_true",
                    help="score the autopilot's own estimator (ArduPilot EKF3, PX4 EKF2) from its telemetry in the run's log: "
                         "every rule of jsbnav.monitors.autopilot, the time to accept again and the leak")
    _integrity_options(sc)


def _integrity_options(p: argparse.ArgumentParser, campaign: bool = False) -> None:
    """Integrity scoring (issue 28: protection levels, alert limits, Stanford diagrams): docs/integrity.md."""
    from .monitors.integrity import DEFAULT_PROFILE, PROFILES
    from .monitors.protection import DEFAULT_K_HORIZONTAL, DEFAULT_K_VERTICAL, DEFAULT_MISSED_DETECTION_PROBABILITY

    g = p.add_argument_group("integrity (docs/integrity.md)")
    g.add_argument("--integrity", action="store_true",
                   help=("score protection levels against alert limits per epoch, pooled per grid point (aggregate.json 'integrity'): "
                         "the receiver's, the autopilot's (with --autopilot), the chi2 monitor's (when scored); "
                         "writes OUT/stanford-[POINT-]SOURCE-AXIS.png") if campaign else
                        ("score protection levels against alert limits per epoch (Stanford counts, availability, MI/HMI rates, "
                         "time to alert, P_FA/h, P_MD), of the receiver's fix, the autopilot's estimate (with --autopilot) "
                         "or the chi2 monitor (--pl-from chi2); writes RUN/stanford-SOURCE-AXIS.png"))
    g.add_argument("--profile", choices=tuple(PROFILES), default=DEFAULT_PROFILE,
                   help=f"alert limits and TTA (default {DEFAULT_PROFILE}: HAL 40 m, VAL 35 m, TTA 6 s; small-uas: 30.48 m, 45.72 m, 1 s)")
    g.add_argument("--hal", type=float, metavar="M", help="horizontal alert limit (m), instead of the profile's")
    g.add_argument("--val", type=float, metavar="M", help="vertical alert limit (m), instead of the profile's")
    g.add_argument("--tta", type=float, metavar="S", help="time to alert requirement (s), instead of the profile's")
    g.add_argument("--speed-al", type=float, metavar="MPS", help="ground-speed alert limit (m/s), for --pl-from chi2")
    g.add_argument("--k-horizontal", type=float, default=DEFAULT_K_HORIZONTAL, metavar="K",
                   help=f"HPL = K x the reported horizontal accuracy (default {DEFAULT_K_HORIZONTAL}, DO-229 K_H,PA)")
    g.add_argument("--k-vertical", type=float, default=DEFAULT_K_VERTICAL, metavar="K",
                   help=f"VPL = K x the reported vertical accuracy (default {DEFAULT_K_VERTICAL}, DO-229 K_V,PA)")
    g.add_argument("--p-md", type=float, default=DEFAULT_MISSED_DETECTION_PROBABILITY, metavar="P",
                   help=f"the chi2 monitor's allocated missed-detection probability (default {DEFAULT_MISSED_DETECTION_PROBABILITY:g})")
    if not campaign:
        g.add_argument("--pl-from", choices=("receiver", "chi2"), default="receiver",
                       help="whose protection level: the receiver's reported accuracies (default) or the chi2 monitor's (ground speed)")
        g.add_argument("--no-plot", action="store_true", help="with --integrity: no Stanford diagrams")
        g.add_argument("--beside", action="append", default=[], type=Path, metavar="RUN",
                       help="with --integrity and --side-by-side: more runs, each a row of the figure (e.g. PX4's beside ArduPilot's)")
        g.add_argument("--side-by-side", type=Path, metavar="PNG",
                       help="with --integrity: one figure of this run's and the --beside runs' Stanford diagrams (a row per run)")


def _integrity_config(args):
    """The IntegrityOptions of --integrity and its options, or None without --integrity (its options then refused)."""
    from .monitors.integrity import DEFAULT_PROFILE
    from .monitors.integrity_run import IntegrityOptions
    from .monitors.protection import DEFAULT_K_HORIZONTAL, DEFAULT_K_VERTICAL, DEFAULT_MISSED_DETECTION_PROBABILITY

    if not args.integrity:
        given = [flag for flag, value, default in (
            ("--profile", args.profile, DEFAULT_PROFILE), ("--hal", args.hal, None), ("--val", args.val, None), ("--tta", args.tta, None),
            ("--speed-al", args.speed_al, None), ("--k-horizontal", args.k_horizontal, DEFAULT_K_HORIZONTAL),
            ("--k-vertical", args.k_vertical, DEFAULT_K_VERTICAL), ("--p-md", args.p_md, DEFAULT_MISSED_DETECTION_PROBABILITY))
            if value != default]
        if given:
            raise UsageError(f"{given[0]} goes with --integrity")
        return None
    return IntegrityOptions.from_values(args.profile, hal_m=args.hal, val_m=args.val, tta_s=args.tta, speed_al_mps=args.speed_al,
                                        k_horizontal=args.k_horizontal, k_vertical=args.k_vertical, p_md=args.p_md)


# -- issue 6: monitors, campaigns, regression suites (kept apart from the commands above) ---------

def _design_options(p: argparse.ArgumentParser) -> None:
    """A monitor's design, for jsbnav monitor and jsbnav campaign."""
    p.add_argument("--window-s", type=_factor, default=1.0, metavar="S", help="chi2: the window (default 1 s)")
    p.add_argument("--drift", type=_nonnegative, default=0.5, metavar="K", help="cusum: the drift kappa (default 0.5)")
    p.add_argument("--mtbf", type=_factor, metavar="S", help="imm design: mean time between failures (default: the scenario's)")
    p.add_argument("--mttr", type=_factor, metavar="S", help="imm design: mean time to recover (with --mtbf)")
    p.add_argument("--jump-std", type=_nonnegative, metavar="MPS",
                   help="imm design: std of the jump of the mean (default: the scenario's)")
    p.add_argument("--grace", type=_nonnegative, default=0.0, metavar="S", help="as for jsbnav score")
    p.add_argument("--settle", type=_nonnegative, default=0.0, metavar="S", help="as for jsbnav score")


def _monitor_parser(sub) -> None:
    from .monitors.detectors import MONITORS

    mon = sub.add_parser("monitor", help="run an integrity monitor on a run folder, or live on a MAVLink link")
    mon.add_argument("run", nargs="?", type=Path, help="a run folder (offline); or give --mavlink")
    mon.add_argument("--monitor", required=True, choices=MONITORS,
                     help="chi2 (a window of squared innovations), cusum (Page's two-sided CUSUM) or imm (the model-matched GPB2 detector)")
    mon.add_argument("--threshold", type=float, metavar="X",
                     help="chi2: on the window sum of z^2; cusum: h; imm: the posterior probability of an anomaly (default: each monitor's)")
    _design_options(mon)
    mon.add_argument("--alarms-out", type=Path, metavar="CSV", help="where the alarms go (default RUN/alarms-MONITOR.csv)")
    mon.add_argument("--mavlink", type=_connection, metavar="URL",
                     help="online: consume this link (e.g. tcpin:127.0.0.1:14550) and report alarms on it")
    mon.add_argument("--scenario", type=_scenario_file, help="online: the scenario being flown (the monitor's design model; a file or a bundled name)")
    mon.add_argument("--idle-s", type=_factor, default=5.0, metavar="S", help="online: stop after S seconds without data (> 0; default 5)")


def _campaign_parser(sub) -> None:
    from .monitors.detectors import MONITORS

    camp = sub.add_parser("campaign", help="many flights (seeds, or a grid over scenario keys) with every monitor scored")
    camp.add_argument("scenario", type=_scenario_file, help="scenario file, or a bundled scenario's name (see jsbnav list)")
    camp.add_argument("--runs", type=_positive_int, required=True, metavar="N", help="flights per grid point: seeds S, S+1, ... S+N-1")
    camp.add_argument("--seed", type=_seed, help="the first seed (default: the scenario's)")
    camp.add_argument("--workers", type=_positive_int, metavar="W", help="local worker processes (default: one per core)")
    camp.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler instead")
    camp.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                      help="a scenario key and its values, e.g. sns.ground_speed.failure.jump_std_mps=0.5,1 (repeatable: the product)")
    camp.add_argument("--model-only", action="store_true", help="no JSBSim: the error model alone on a true speed")
    camp.add_argument("--true-speed", metavar="MPS|RUN", help="with --model-only: a constant true speed (m/s; default 50) "
                                                               "or a run folder whose recorded true speed to use")
    camp.add_argument("--monitors", default=",".join(MONITORS), metavar="LIST",
                      help="jsbnav monitors to score (default chi2,cusum,imm; 'none' with --autopilot: the autopilot only)")
    camp.add_argument("--threshold", action="append", default=[], metavar="MONITOR=X", help="a monitor's threshold (repeatable)")
    _design_options(camp)
    camp.add_argument("--far", type=_nonnegative, default=1.0, metavar="PER_H",
                      help="compare the monitors at this false-alarm rate per flight hour (default 1)")
    camp.add_argument("--autopilot", choices=("ardupilot", "px4"),
                      help="fly every flight with this SITL autopilot (started and stopped by jsbnav, one instance per worker) "
                           "and score its estimator as a monitor too")
    camp.add_argument("--arduplane", metavar="PATH", help="with --autopilot ardupilot: the ArduPlane SITL binary (default $JSBNAV_ARDUPLANE)")
    camp.add_argument("--defaults", metavar="FILE[,FILE]",
                      help="with --autopilot ardupilot: ArduPilot defaults before the aircraft's (default $JSBNAV_ARDUPILOT_DEFAULTS)")
    camp.add_argument("--px4", metavar="PATH", help="with --autopilot px4: PX4 SITL's bin/px4 (default $JSBNAV_PX4)")
    camp.add_argument("--out", type=_folder, help="results folder (default runs/campaign-NAME)")
    camp.add_argument("--keep-runs", action="store_true", help="keep each flight's run folder under OUT/runs/")
    camp.add_argument("--quiet", action="store_true", help="no progress bar, no closing lines")
    _integrity_options(camp, campaign=True)


def _compare_parser(sub) -> None:
    cmp = sub.add_parser("compare", help="several campaigns over the same faults on one detection figure (e.g. ArduPilot against PX4)")
    cmp.add_argument("campaigns", type=Path, nargs="+", metavar="FOLDER", help="campaign results folders (their aggregate.json)")
    cmp.add_argument("--out", type=Path, required=True, metavar="PNG", help="the figure")


def _regress_parser(sub) -> None:
    reg = sub.add_parser("regress", help="fly a regression suite and check its expectations; JUnit XML report")
    reg.add_argument("suite", type=Path, help="a suite file (TOML); its cases' scenario keys are files beside it or bundled names")
    reg.add_argument("--junit", type=Path, metavar="XML", help="the report (default OUT/junit.xml)")
    reg.add_argument("--out", type=_folder, help="where the flights' run folders go (default runs/regress-NAME)")
    reg.add_argument("--workers", type=_positive_int, metavar="W", help="local worker processes (default: one per core)")
    reg.add_argument("--quiet", action="store_true", help="print only failures and the closing line")


def _positive_int(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _design(args) -> dict:
    if (args.mtbf is None) != (args.mttr is None):
        given = "--mtbf" if args.mttr is None else "--mttr"
        raise UsageError(f"--mtbf and --mttr go together (the failure chain's two dwell times), got only {given}")
    return {"mtbf_s": args.mtbf, "mttr_s": args.mttr, "jump_std_mps": args.jump_std}


def _spec(kind: str, threshold: float | None, args):
    from .errors import ConfigError
    from .monitors.detectors import MonitorSpec

    try:
        return MonitorSpec(kind, threshold, window_s=args.window_s, drift=args.drift)
    except ConfigError as exc:
        raise UsageError(f"--{exc.field.replace('_', '-')} {exc.detail}") from None


def _score_line(result, prefix: str = "", suffix: str = "") -> None:
    f = result["failures"]
    print(
        f"{prefix}{f['detected']}/{f['episodes']} failures detected, {f['missed']} missed, "
        f"{result['false_alarms']} false alarm(s) ({result['false_alarms_per_flight_hour']:.3g} per flight hour){suffix}",
        file=sys.stderr,
    )


def _say_end(run) -> None:
    """How a run that did not complete ended, and the rows read of it (a score of part of a flight says so)."""
    line = run.end_line()
    if line is not None:
        print(f"jsbnav: {line}", file=sys.stderr)


def _cmd_monitor(args) -> int:
    import json

    if (args.run is None) == (args.mavlink is None):
        raise UsageError("give a run folder or --mavlink URL (one of them)")
    spec = _spec(args.monitor, args.threshold, args)
    if args.mavlink is not None:
        return _monitor_online(args, spec)
    from .monitors.monitoring import MONITOR_COLUMNS, load_run, monitor_run, write_alarms
    from .monitors.score import score

    run = load_run(args.run, MONITOR_COLUMNS)
    _say_end(run)
    alarms, stat, model = monitor_run(run, spec, **_design(args))
    out = args.alarms_out or args.run / f"alarms-{spec.kind}.csv"
    write_alarms(out, spec.kind, alarms)
    c = run.columns
    result = score(c["time_s"], c["failure_indicator"], c["variance_state"], alarms, run.sample_period_s, args.grace, args.settle,
                   in_alarm=stat > spec.statistic_threshold(model.sample_period_s))
    print(json.dumps(result, indent=2))
    _score_line(result, f"{spec.kind}: ", f" -> {out}")
    return 0


def _monitor_online(args, spec) -> int:
    from .gnss_time import parse_utc
    from .monitors.monitoring import online_model, serve

    if args.scenario is None:
        raise UsageError("--mavlink needs --scenario FILE: the scenario being flown is the monitor's design model")
    scenario = load_scenario(args.scenario)
    model = online_model(scenario, spec, f"{args.scenario}: ", **_design(args))
    stats = serve(args.mavlink, spec, model, start_unix_s=parse_utc(scenario.mavlink.start_time_utc), idle_s=args.idle_s,
                  report=warn_stderr,
                  ready=lambda: print(f"listening on {args.mavlink}", flush=True))
    print(f"{spec.kind}: {stats.pairs} samples monitored, {len(stats.alarms)} alarm(s) reported"
          + (f", {stats.gaps} gap(s) in the samples ({stats.missing} missing, stepped through)" if stats.gaps else "")
          + (f", {stats.clamped} at 0 m/s stepped through" if stats.clamped else "")
          + (f": {stats.why_nothing(args.mavlink)}" if not stats.pairs else ""), flush=True)
    return 0


# The one place jsbnav reads its configuration from the environment (besides a Dask worker's,
# jsbnav.campaigns.campaign.AutopilotFlight.on_this_worker): the library takes it as arguments. A value read here is checked here, so that an error names the variable it came from.
def _binary(given: str | None, variable: str, what: str):
    """The autopilot binary of an option, else of ``$variable``; None when neither is set."""
    from .autopilots.process import find_binary

    return given or find_binary(os.environ.get(variable), what, f"${variable}")


def _ardupilot_defaults(given: str | None) -> str | None:
    """ArduPilot defaults files (comma-separated) of --defaults, else of $JSBNAV_ARDUPILOT_DEFAULTS."""
    from .autopilots.arduplane import DEFAULTS_ENV, defaults_files

    if given:
        return given
    listed = os.environ.get(DEFAULTS_ENV) or None
    if listed is not None:
        defaults_files(listed, f"${DEFAULTS_ENV}")
    return listed


def _campaign_config(args):
    import dataclasses

    from .autopilots.arduplane import ARDUPLANE_ENV
    from .autopilots.px4_sitl import PX4_ENV
    from .campaigns.campaign import DEFAULT_TRUE_SPEED_MPS, AutopilotFlight, CampaignConfig, parse_grid
    from .errors import ConfigError
    from .monitors.detectors import MONITORS

    autopilot = None
    if args.autopilot is not None and args.scheduler is not None:
        # On a Dask cluster each worker flies its own binary: the path given, else its own
        # $JSBNAV_ARDUPLANE / $JSBNAV_PX4, never this machine's (AutopilotFlight.on_this_worker).
        given = args.arduplane if args.autopilot == "ardupilot" else args.px4
        autopilot = AutopilotFlight.resolve(args.autopilot, given, args.defaults, on_workers=True)
    elif args.autopilot is not None:
        if args.autopilot == "ardupilot":
            binary = _binary(args.arduplane, ARDUPLANE_ENV, "ArduPlane SITL binary")
            defaults = _ardupilot_defaults(args.defaults)
        else:
            binary, defaults = _binary(args.px4, PX4_ENV, "PX4 SITL binary"), args.defaults
        autopilot = AutopilotFlight.resolve(args.autopilot, binary, defaults)
    elif args.arduplane or args.px4 or args.defaults:
        raise UsageError("--arduplane, --px4 and --defaults go with --autopilot ardupilot or --autopilot px4")
    kinds = [] if args.monitors.strip() == "none" and autopilot is not None else [k.strip() for k in args.monitors.split(",") if k.strip()]
    if (not kinds and autopilot is None) or any(k not in MONITORS for k in kinds) or len(set(kinds)) != len(kinds):
        raise UsageError(f"--monitors must list some of {', '.join(MONITORS)} once each, got {args.monitors!r}")
    thresholds = {}
    for item in args.threshold:
        kind, sep, value = item.partition("=")
        try:
            thresholds[kind] = float(value)
        except ValueError:
            sep = ""
        if not sep or kind not in kinds:
            raise UsageError(f"--threshold must be MONITOR=X with MONITOR one of {', '.join(kinds)}, got {item!r}")
    speed, recorded = DEFAULT_TRUE_SPEED_MPS, None
    if args.true_speed is not None:
        if not args.model_only:
            raise UsageError("--true-speed goes with --model-only (a flight has JSBSim's true speed)")
        try:
            speed = float(args.true_speed)
        except ValueError:
            recorded = Path(args.true_speed)
    out = args.out or Path("runs") / f"campaign-{load_scenario(args.scenario).name}"
    try:
        config = CampaignConfig(
            scenario_path=args.scenario, runs=args.runs, monitors=tuple(_spec(k, thresholds.get(k), args) for k in kinds),
            grid=parse_grid(args.grid), model_only=args.model_only, true_speed_mps=speed, true_speed_from=recorded,
            design=tuple(_design(args).items()), grace_s=args.grace, settle_s=args.settle, far_per_hour=args.far,
            first_seed=args.seed, autopilot=autopilot, integrity=_integrity_config(args),
        )
    except ConfigError as exc:
        flag = _CAMPAIGN_FLAGS.get(exc.field, exc.field.replace("_", "-"))
        raise UsageError(f"--{flag} {exc.detail}") from None
    return (dataclasses.replace(config, keep_runs_dir=out / "runs") if args.keep_runs else config), out


# CampaignConfig's fields -> the command-line flags that set them, for its errors
_CAMPAIGN_FLAGS = {"runs": "runs", "true_speed_mps": "true-speed", "grace_s": "grace", "settle_s": "settle", "far_per_hour": "far"}


def _cmd_campaign(args) -> int:
    from .campaigns.campaign import run_campaign

    config, out = _campaign_config(args)
    summary, files, _ = run_campaign(config, out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)

    def fmt(value) -> str:
        return "-" if value is None else f"{value:.3g}"

    if not args.quiet:
        for p in summary["points"]:
            print(f"{p['label']}: {p['runs']} flight(s), {p['flight_hours']:.3g} flight hours")
            for kind, m in p["monitors"].items():
                if ":" in kind:  # an autopilot's rule: no threshold of ours to sweep
                    print(f"  {kind:16s} Pd {fmt(m['detection_probability'])}, {fmt(m['false_alarms_per_flight_hour'])} FA/h, "
                          f"delay mean {fmt(m['delay_mean_s'])} s, accepts again {fmt(m['recovery_mean_s'])} s after the end")
                    continue
                at = m["at_false_alarm_rate"]
                print(f"  {kind:6s} Pd {fmt(m['detection_probability'])}, {fmt(m['false_alarms_per_flight_hour'])} FA/h, "
                      f"delay mean {fmt(m['delay_mean_s'])} s"
                      + (f"; at <= {args.far:g} FA/h: Pd {fmt(at['detection_probability'])}, delay {fmt(at['delay_mean_s'])} s"
                         if at else f"; no threshold swept reaches <= {args.far:g} FA/h"))
            if p.get("drag") and p["drag"]["windows"]:
                d = p["drag"]
                print(f"  {summary['autopilot']} noticed {d['noticed']} of {d['windows']} fault window(s) "
                      f"({', '.join(d['noticed_by']) or 'no rule'}), after {fmt(d['onset_to_alarm_s_mean'])} s; its position error "
                      f"at the end {fmt(d['estimate_error_at_end_m_mean'])} m; moved off its track by up to {fmt(d['cross_track_shift_max_m_max'])} m")
            for source, entry in p.get("integrity", {}).get("sources", {}).items():
                for axis, r in entry["axes"].items():
                    if "unavailable" in r:
                        print(f"  integrity {entry['name']} {axis}: unavailable: {r['unavailable']}")
                        continue
                    c = r["counts"]
                    print(f"  integrity {entry['name']} {axis}: AL {r['alert_limit']:g} {r['unit']}: {c['nominal']} nominal, "
                          f"{c['mi']} MI, {c['hmi']} HMI, {c['unavailable']} unavailable of {r['epochs']}; availability "
                          f"{fmt(r['availability'])}; {r['within_tta']}/{r['episodes']} episodes alerted within "
                          f"{r['tta_requirement_s']:g} s")
            if p.get("leak") and p["leak"]["failures"]:
                leak = p["leak"]
                print(f"  {summary['autopilot']} leak: its ground-speed estimate moved {fmt(leak['leak_mean_mps'])} m/s with a "
                      f"{fmt(leak['fault_mean_mps'])} m/s fault (fraction {fmt(leak['leak_fraction_mean'])})")
        print(f"-> {files['table']}, " + ", ".join(f.name for k, f in files.items() if k != "table"))
    failed = [f for p in summary["points"] for f in p["failed_runs"]]
    for f in failed:
        print(f"jsbnav: seed {f['seed']}: {f['error']}", file=sys.stderr)
    return EXIT_ERROR if failed else 0


def _cmd_compare(args) -> int:
    from .campaigns.campaign import compare

    summaries = compare(args.campaigns, args.out)
    who = ", ".join(s.get("autopilot") or "jsbnav only" for s in summaries)
    print(f"{len(summaries)} campaigns ({who}) over the same faults -> {args.out}")
    return 0


def _cmd_regress(args) -> int:
    import time

    from .campaigns.regress import load_suite, run_suite, write_junit

    suite = load_suite(args.suite)
    out = args.out or Path("runs") / f"regress-{suite.name}"
    junit = args.junit or out / "junit.xml"
    started = time.perf_counter()
    checks = run_suite(suite, out, workers=args.workers, quiet=args.quiet)
    write_junit(junit, suite, checks, time.perf_counter() - started)
    bad = [c for c in checks if c.outcome != "passed"]
    for c in checks:
        if c.outcome != "passed" or not args.quiet:
            word = {"passed": "PASS", "failed": "FAIL", "error": "ERROR"}[c.outcome]
            print(f"{word:5s} {c.case}: {c.expectation.text}" + (f": {c.message}" if c.outcome != "passed" else ""))
    print(f"{suite.name}: {len(checks) - len(bad)}/{len(checks)} expectations met"
          + (f", {sum(c.outcome == 'failed' for c in bad)} failed, {sum(c.outcome == 'error' for c in bad)} error(s)" if bad else "")
          + f" -> {junit}")
    return EXIT_ERROR if bad else 0


def _scenario_file(text: str) -> Path:
    """Every SCENARIO of every command: :func:`jsbnav.scenario.find_scenario` from the current folder."""
    return find_scenario(text)


def _connection(text: str) -> str:
    """A MAVLink connection string jsbnav can open (:func:`jsbnav.mavlink.link.check_url`)."""
    try:
        check_url(text)
    except LinkError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _gps_spec(text: str) -> str:
    """A receiver output PROTOCOL[@HZ]:LINK (:func:`jsbnav.gnss_protocols.config.parse_gps_spec`)."""
    from .errors import ConfigError
    from .gnss_protocols.config import parse_gps_spec

    try:
        parse_gps_spec(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(exc.detail if exc.field == "--gps" else f"{text}: {exc.field} {exc.detail}") from None
    return text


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


def _instance(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        value = -1
    if not 0 <= value <= 249:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..249 (PX4's MAV_SYS_ID is N + 1), got {text!r}")
    return value


def _nonnegative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def _factor(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _scenario_of(args) -> Scenario:
    """The scenario a flying command names, with its --seed."""
    scenario = load_scenario(args.scenario)
    return scenario if args.seed is None else scenario.with_seed(args.seed)


def _cmd_run(args) -> int:
    from .runner import run_scenario

    scenario = _scenario_of(args)
    if args.mavlink or args.profile or args.rate:
        scenario = scenario.with_mavlink(args.mavlink, args.profile, args.rate)
    if args.gps:
        scenario = scenario.with_gps(args.gps)
    if (args.free_run or args.hil_timeout is not None) and args.hil is None and scenario.hil is None:
        raise UsageError("--free-run and --hil-timeout need --hil or a scenario with a [hil] table")
    if args.hil is not None or args.free_run or args.hil_timeout is not None:
        scenario = scenario.with_hil(args.hil, False if args.free_run else None, args.hil_timeout)
    if scenario.px4 is not None:
        warn_stderr(f"{args.scenario}: its [px4] table is for jsbnav px4 (PX4's ground station: parameters, arming, "
                    "the mission); jsbnav run only serves the simulator link")
    result = run_scenario(scenario, args.out, plot=False if args.no_plot else None,
                          progress=None if args.quiet else sys.stderr, realtime=args.realtime)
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
    from .autopilots.arduplane import ARDUPLANE_ENV
    from .sitl import fly_ardupilot

    scenario = _scenario_of(args)
    binary = _binary(args.arduplane, ARDUPLANE_ENV, "ArduPlane SITL binary")
    defaults = _ardupilot_defaults(args.defaults) if binary else args.defaults  # without a binary none is loaded
    result = fly_ardupilot(scenario, args.out, binary=binary, defaults=defaults, mission=args.mission,
                           speedup=args.speedup, listen=args.listen, mavlink=args.mavlink, rates=args.rate,
                           timeout_s=args.timeout, connect_timeout_s=args.connect_timeout, controls=args.controls,
                           lockstep=args.lockstep, gcs=args.gcs, gps=args.gps, listen_address=args.listen_address,
                           plot=False if args.no_plot else None, progress=None if args.quiet else sys.stderr, warn=warn_stderr)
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


def _cmd_px4(args) -> int:
    from .autopilots.px4_sitl import PX4_ENV, PX4_ROMFS_ENV
    from .sitl import fly_px4

    scenario = _scenario_of(args)
    binary = _binary(args.px4, PX4_ENV, "PX4 SITL binary")
    romfs = args.px4_romfs or (Path(os.environ[PX4_ROMFS_ENV]) if os.environ.get(PX4_ROMFS_ENV) else None)
    result = fly_px4(scenario, args.out, binary=binary, romfs=romfs, instance=args.instance, params=args.params,
                     takeoff=not args.no_takeoff, plot=False if args.no_plot else None, gcs=args.gcs, gps=args.gps,
                     progress=None if args.quiet else sys.stderr, warn=warn_stderr)
    if not args.quiet:
        s = result.summary
        gt, p = s["ground_truth"], s["px4"]
        print(f"{scenario.name}: {gt['samples']} samples over {gt['simulated_s']:.1f} s "
              f"({s['timing']['speedup_vs_real_time']:.1f}x real time); PX4 armed at t = {p['armed_at_s']} s, "
              f"takeoff detected at t = {p['takeoff_detected_at_s']} s -> {result.run_dir}")
    return 0


def _cmd_validate(args) -> int:
    from .runner import check_scenario

    bad = 0
    for path in args.scenarios:  # every file is reported, good or bad
        try:
            s = load_scenario(path)
            check_scenario(s)
        except JsbnavError as exc:
            print(f"jsbnav: {exc}", file=sys.stderr, flush=True)
            bad += 1
            continue
        p = s.ground_speed
        asked = s.flight.requested_rate_hz
        rate = f"{s.flight.receiver_rate_hz:.9g} Hz" + (
            "" if (asked or DEFAULT_RECEIVER_RATE_HZ) == s.flight.receiver_rate_hz else
            f" (a period of {p.sample_period_s:.9g} s, whole FDM steps; {asked or DEFAULT_RECEIVER_RATE_HZ:g} Hz"
            f"{' (the default)' if asked is None else ''} asked for)")
        print(
            f"ok: {path}: {s.name}: {s.flight.script_as_written} at {rate}, "
            f"{len(p.variance_states)} variance state(s), "
            f"P(failed) = {_failure_probability(p)}, {len(p.schedule)} scheduled fault(s)", flush=True
        )
    if bad and len(args.scenarios) > 1:
        print(f"jsbnav: {bad} of {len(args.scenarios)} scenario files are invalid", file=sys.stderr)
    return EXIT_ERROR if bad else 0


def _cmd_score(args) -> int:
    import json

    from .monitors.autopilot import AUTOPILOT_COLUMNS
    from .monitors.monitoring import load_run
    from .monitors.score import SCORE_COLUMNS, read_alarm_csv, read_alarm_tlog, score

    if args.autopilot and args.alarms:
        raise UsageError("--autopilot scores the autopilot's own telemetry; --alarms scores a file of alarms: choose one")
    if args.integrity:
        return _score_integrity(args)
    _integrity_config(args)  # its options without --integrity: refused
    run = load_run(args.run, AUTOPILOT_COLUMNS if args.autopilot else SCORE_COLUMNS)
    _say_end(run)
    cols = run.columns
    if args.autopilot:
        from .monitors.autopilot import read_autopilot_telemetry, score_autopilot
        from .monitors.drag import score_drag

        telemetry = read_autopilot_telemetry(args.run / "telemetry.tlog", run.start_unix_s)
        result = score_autopilot(telemetry, cols, run.sample_period_s, args.grace, args.settle)
        result["drag"] = score_drag(args.run, run.summary, run.start_unix_s, run.sample_period_s, telemetry)
        print(json.dumps(result, indent=2))
        for rule, r in result["rules"].items():
            _score_line(r, f"{result['autopilot']}:{rule}: ")
        for leak in result["leaks"]:
            if leak["leak_mean_mps"] is not None:
                print(f"{result['autopilot']} leak over [{leak['onset_s']:g}, {leak['end_s']:g}) s: its ground-speed estimate moved "
                      f"{leak['leak_mean_mps']:.3g} m/s with the {leak['fault_mps']:.3g} m/s fault (fraction {leak['leak_fraction']:.3g})",
                      file=sys.stderr)
        for d in result["drag"]:
            seen = (f"noticed after {d['onset_to_alarm_s']:.3g} s ({d['noticed_by']}), its position error then "
                    f"{_fmt_m(d['estimate_error_at_alarm_m'])}" if d["noticed"] else "never noticed")
            print(f"{result['autopilot']} over [{d['onset_s']:g}, {d['end_s']:g}) s: {seen}; its position error at the end "
                  f"{_fmt_m(d['estimate_error_at_end_m'])} (the fix's offset {_fmt_m(d['fix_offset_at_end_m'])}); the aircraft "
                  f"moved off its track by up to {_fmt_m(d['cross_track_shift_max_m'])} in the window (at most "
                  f"{_fmt_m(d['cross_track_max_m'])} off it), {_fmt_m(d['cross_track_after_max_m'])} off it after", file=sys.stderr)
        return 0
    tlog = args.run / "telemetry.tlog"
    alarms = read_alarm_csv(args.alarms) if args.alarms else read_alarm_tlog(tlog, run.start_unix_s, on_cut=lambda n: print(
        f"jsbnav: {tlog}: dropped its last record, cut short at {n} bytes by the run's end", file=sys.stderr))
    result = score(cols["time_s"], cols["failure_indicator"], cols["variance_state"], alarms, run.sample_period_s, args.grace, args.settle)
    print(json.dumps(result, indent=2))
    _score_line(result)
    return 0


def _score_integrity(args) -> int:
    """jsbnav score --integrity: one source's axes scored (docs/integrity.md), as JSON; a line per axis on stderr."""
    import json

    from .monitors.integrity_run import score_run, summary_lines

    options = _integrity_config(args)
    if args.autopilot and args.pl_from != "receiver":
        raise UsageError("--autopilot scores the autopilot's own accuracy; --pl-from chi2 the chi2 monitor's: choose one")
    which = ("autopilot",) if args.autopilot else (args.pl_from,)
    if args.beside and args.side_by_side is None:
        raise UsageError("--beside goes with --side-by-side PNG")
    result = score_run(args.run, options, which, plot=not args.no_plot)
    if args.side_by_side is not None:
        from .monitors.integrity_run import stanford_side_by_side

        result["side_by_side"] = {"png": str(args.side_by_side),
                                  "panels": stanford_side_by_side(args.side_by_side, [args.run, *args.beside], options,
                                                                  "autopilot" if args.autopilot else args.pl_from)}
    print(json.dumps(result, indent=2))
    for line in summary_lines(result):
        print(line, file=sys.stderr)
    return 0
def _fmt_m(value) -> str:
    return "-" if value is None else f"{value:.3g} m"


def _failure_probability(params) -> str:
    try:
        return f"{params.stationary_failure_probability():.3g}"
    except JsbnavError:  # a reducible failure chain: it has no single stationary probability
        return "set by its initial distribution"


def _cmd_list(args) -> int:
    print("Scenarios (scenarios/):")
    for path in sorted(BUNDLED_SCENARIOS_DIR.glob("*.toml")):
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
    handler = {"run": _cmd_run, "ardupilot": _cmd_ardupilot, "px4": _cmd_px4, "validate": _cmd_validate, "list": _cmd_list,
               "score": _cmd_score, "monitor": _cmd_monitor, "campaign": _cmd_campaign, "compare": _cmd_compare,
               "regress": _cmd_regress}[args.command]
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
    except RunInterrupted as exc:  # a flight stopped by a signal: its folder holds what was recorded
        print(f"jsbnav: {exc}; the samples recorded so far are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except UsageError as exc:  # a bad option value or combination, found after parsing: as argparse says its own
        print(_usage_line(f"jsbnav {args.command}", str(exc)), file=sys.stderr)
        return EXIT_USAGE
    except WriteError as exc:  # a full disk, a read-only or vanished folder: the file and the cause
        print(f"jsbnav: {exc}", file=sys.stderr)
        return EXIT_WRITE_FAILED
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
