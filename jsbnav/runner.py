"""``jsbnav run``: fly a scenario, corrupt its truth with the error model, write the run folder.

The run folder holds ``samples.csv`` (one row per receiver sample, :mod:`jsbnav.records`),
``summary.json``, ``ground_speed.png``, ``jsbsim/`` (JSBSim's own log and output files) and
``telemetry.tlog`` (:mod:`jsbnav.stream`): written by this process when it streams live, by the
table's helper process otherwise.
Whatever stops a run (the end of the script, Ctrl-C or SIGTERM, a JSBSim divergence), the rows
recorded so far and a summary saying how it ended are written before the error goes up.

A :class:`FrameDriver` (ArduPilot's JSON SITL, :mod:`jsbnav.ardupilot`; PX4's HIL, :mod:`jsbnav.hil`)
flies the same loop in lockstep with an outside controller: its hook is called before every frame of FDM steps and
decides when the flight may advance, so the receiver samples, the error models and the records
are those of a scripted run, timed by the flight.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from array import array
import json
import math
import platform
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

from . import __version__
from .channels import CHANNELS, GROUND_SPEED
from .errors import JsbnavError, RunInterrupted
from .flight import BoundControls, Flight
from .hil import HilSimulator
from .model import SNSErrorModel
from .receiver import Fix, make_fix
from .records import RunStats, SamplesWriter, read_samples, write_json
from .scenario import Scenario
from .score import nearest_rank
from .stream import Streamer

__all__ = ["RunResult", "FrameDriver", "run_scenario", "default_run_dir", "package_versions", "warn_stderr"]

SAMPLES_FILE = "samples.csv"
SUMMARY_FILE = "summary.json"
PLOT_FILE = "ground_speed.png"
TLOG_FILE = "telemetry.tlog"
JSBSIM_DIR = "jsbsim"


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]

    @property
    def samples_path(self) -> Path:
        return self.run_dir / SAMPLES_FILE


class FrameDriver(Protocol):
    """An outside controller in lockstep with the flight.

    ``start(flight, stop_reason)`` is called once, after the flight is loaded and before its first
    step, and returns the hook :meth:`Flight.samples` calls before each frame together with the
    frame's size in FDM steps. The hook blocks until the controller lets the flight advance,
    returns False to end the flight (the controller has gone), and raises
    :class:`~jsbnav.errors.RunInterrupted` when ``stop_reason()`` says so while it waits.
    ``on_sample(fix)`` is called with every receiver sample's fix, before it is streamed;
    ``finish()`` is called when the flight has ended normally (answer what is owed);
    ``summary()`` goes into the run's summary under ``driver``.
    The HIL simulator (:class:`~jsbnav.hil.HilSimulator`) is one, made here from a scenario's [hil].
    """

    def start(self, flight: Flight, stop_reason: Callable[[], str | None]) -> tuple[Callable[[], bool | None], int]: ...

    def on_sample(self, fix: Fix) -> None: ...

    def finish(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


def default_run_dir(scenario: Scenario) -> Path:
    return Path(scenario.output.dir) if scenario.output.dir else Path("runs") / f"{scenario.name}-seed{scenario.seed}"


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "jsbnav": __version__}
    for name in ("jsbsim", "numpy", "pymavlink", "matplotlib"):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


class _StopRequests:
    """Ctrl-C and SIGTERM during a run, taken between samples rather than in the middle of one.

    The first signal only sets :attr:`reason`; the loop checks it before each sample, so the
    table, the summary and the telemetry log always end on the same whole sample. A second Ctrl-C
    interrupts at once (the way out of anything that hangs). Main thread only; elsewhere signals
    are left alone.
    """

    def __init__(self):
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def _handler(self, signum, frame):
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if self.reason is None:
            self.reason = "interrupted by Ctrl-C (SIGINT)" if signum == signal.SIGINT else "terminated by SIGTERM"

    def __enter__(self) -> "_StopRequests":
        try:
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handler)
        except ValueError:  # not the main thread
            pass
        return self

    def __exit__(self, *exc) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)


def _warn_about_ardupilot(scenario: Scenario, realtime: float | None, warn: Callable[[str], None], lockstep: bool = False) -> None:
    """What ArduPilot's GPS_INPUT handling needs: about 5 Hz or more, and GPS time at the pace of
    ArduPilot's clock: the wall clock, unless ArduPilot runs in lockstep with this flight."""
    rates = scenario.mavlink.rates(scenario.flight.receiver_rate_hz)
    if "GPS_INPUT" in rates and rates["GPS_INPUT"] < 5.0:
        warn(f"GPS_INPUT at {rates['GPS_INPUT']:g} Hz: ArduPilot counts such a GPS healthy only at about 5 Hz or faster")
    if scenario.mavlink.profile == "ardupilot" and realtime != 1.0 and not lockstep:
        warn("the ardupilot profile streams GPS time from the simulation; ArduPilot expects it at wall-clock pace: use --realtime 1")


def _paced(frame: Callable[[], bool | None], flight: Flight, pacing: "_Pacing", stop: "_StopRequests") -> Callable[[], bool | None]:
    """``frame`` released at its simulated time on the wall clock."""
    def paced() -> bool | None:
        pacing.wait(flight.time_s, stop)
        return frame()
    return paced


def _hil_controls(scenario: Scenario, flight: Flight) -> BoundControls:
    """The HIL controller's mapping: the scenario's hil.controls, else the aircraft's controls.toml."""
    return flight.load_controls(scenario.hil.controls, "the HIL controller's outputs", "hil_actuator", "as hil.controls")[0]


def warn_stderr(line: str) -> None:
    """The command line's reporter: one line on stderr, as jsbnav says everything."""
    print(f"jsbnav: {line}", file=sys.stderr, flush=True)


class _Pacing:
    """Locks simulated time to the wall clock: sample t goes out at start + t / factor."""

    def __init__(self, factor: float):
        self.factor = factor
        self.start: float | None = None
        self.lateness_s = array("d")  # one a sample, or one a frame when a free-running driver is paced
        self.last: tuple[float, float] = (0.0, 0.0)  # (simulated t, wall clock) of the last sample

    def wait(self, t_s: float, stop: "_StopRequests") -> None:
        now = time.perf_counter()
        if self.start is None:
            self.start = now - t_s / self.factor
        target = self.start + t_s / self.factor
        while target - now > 0.002 and stop.reason is None:
            time.sleep(min(target - now - 0.001, 0.05))  # sleep most of the way, then spin: sleep overshoots
            now = time.perf_counter()
        while (now := time.perf_counter()) < target and stop.reason is None:
            pass
        self.lateness_s.append(now - target)
        self.last = (t_s, now)

    def summary(self) -> dict[str, Any]:
        achieved = None
        if len(self.lateness_s) > 1:
            (t_last, wall_last), wall_first = self.last, self.start + self.lateness_s[0]
            achieved = t_last / (wall_last - wall_first) if wall_last > wall_first else None
        late = self.lateness_s
        pick = (lambda q: nearest_rank(late, q)) if late else (lambda q: None)
        # Lateness: how far after its due time each sample was released to be encoded and sent.
        return {"factor": self.factor, "achieved_factor": achieved, "samples": len(late), "lateness_p50_s": pick(0.5),
                "lateness_p99_s": pick(0.99), "lateness_max_s": max(late) if late else None}


class _Progress:
    """A one-line progress indicator on a terminal; silent elsewhere."""

    def __init__(self, stream: TextIO | None, total_s: float):
        self.stream = stream if stream is not None and stream.isatty() else None
        self.total_s = total_s
        self.start = time.perf_counter()
        self.next_update = self.start

    def update(self, sim_s: float) -> None:
        now = time.perf_counter()
        if now < self.next_update:
            return
        self.next_update = now + 0.25
        wall = now - self.start
        speed = f"{sim_s / wall:6.0f}x real time" if wall > 0 else ""
        pct = 100.0 * sim_s / self.total_s if self.total_s > 0 else 100.0
        self.stream.write(f"\r  t = {sim_s:8.1f} / {self.total_s:.1f} s  {pct:5.1f}%  {speed}")
        self.stream.flush()

    def finish(self) -> None:
        if self.stream is not None:
            self.stream.write("\r" + " " * 60 + "\r")
            self.stream.flush()


def run_scenario(
    scenario: Scenario,
    run_dir: Path | None = None,
    *,
    plot: bool | None = None,
    progress: TextIO | None = None,
    on_sample: Callable[[int], None] | None = None,
    realtime: float | None = None,
    warn: Callable[[str], None] | None = None,
    driver: FrameDriver | None = None,
) -> RunResult:
    """Fly ``scenario`` and write its run folder; returns the folder and the summary.

    Raises :class:`RunInterrupted` (Ctrl-C, SIGTERM) or :class:`FlightError` after writing what was
    recorded. ``on_sample(k)`` is called after each sample is recorded (tests use it to interrupt).
    ``realtime`` locks simulated time to the wall clock at that factor (2.0: twice as fast);
    None runs as fast as possible. ``warn`` receives one line per link problem (default: stderr).
    ``driver`` flies the run in lockstep with an outside controller (:class:`FrameDriver`); the
    caller owns it (opens and closes it).
    """
    if realtime is not None and not (realtime > 0 and math.isfinite(realtime)):
        raise JsbnavError(f"the real-time factor must be > 0, got {realtime!r}")
    lockstep = driver is not None or (scenario.hil is not None and scenario.hil.lockstep)
    if realtime is not None and lockstep:
        raise JsbnavError("a lockstep controller sets the pace of the run: it cannot also be locked to the wall clock")
    if driver is not None and scenario.hil is not None:
        raise JsbnavError("one outside controller per run: the scenario's [hil] and another lockstep driver were both given")
    run_dir = Path(run_dir) if run_dir is not None else default_run_dir(scenario)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as exc:
        raise JsbnavError(f"{str(run_dir)!r}: cannot create the run folder: {getattr(exc, 'strerror', None) or exc}") from None
    plot = scenario.output.plot if plot is None else plot
    params = scenario.ground_speed
    started = time.perf_counter()
    flight = Flight(
        scenario.flight.script,
        scenario.flight.receiver_rate_hz,
        output_dir=run_dir / JSBSIM_DIR,
        duration_s=scenario.flight.duration_s,
        jsbsim_output=scenario.flight.jsbsim_output,
        properties=scenario.flight.properties,
    )
    with flight:  # from here on, JSBSim's logger and scratch folder are given back whatever happens
        # One model per channel, each with its own random streams (the channel name is in their seed).
        models = {name: SNSErrorModel(p, scenario.seed, channel=name) for name, p in scenario.sns.items()}
        extra_channels = tuple(name for name in scenario.sns if name != GROUND_SPEED.name)
        nominal_std_mps = math.sqrt(params.variance_states[0])
        streamer = None
        offline_log = None
        if scenario.mavlink.outputs or scenario.hil is not None:  # live: this process sends, and logs what it sent and received
            if scenario.mavlink.outputs:
                _warn_about_ardupilot(scenario, realtime, warn or warn_stderr, lockstep=driver is not None)
            controls = _hil_controls(scenario, flight) if scenario.hil is not None else None
            streamer = Streamer(
                scenario.mavlink, scenario.receiver, nominal_std_mps, flight.info.receiver_rate_hz,
                run_dir / TLOG_FILE if scenario.mavlink.tlog else None,
                warn or warn_stderr,
                hil_url=scenario.hil.url if scenario.hil is not None else None,
            )
            if scenario.hil is not None:  # jsbnav as a HIL autopilot's simulator: the run's frame driver
                try:
                    driver = HilSimulator(scenario.hil, flight, streamer, controls, scenario.seed)
                except BaseException:
                    streamer.close()
                    raise
        elif scenario.mavlink.tlog:  # nothing live: the table's helper encodes the log, on the other core
            offline_log = (run_dir / TLOG_FILE, run_dir / JSBSIM_DIR / ".telemetry-config.json", run_dir / JSBSIM_DIR / ".telemetry-summary.json")
            (run_dir / JSBSIM_DIR).mkdir(exist_ok=True)
            write_json(offline_log[1], {
                "mavlink": dataclasses.asdict(scenario.mavlink),
                "receiver": dataclasses.asdict(scenario.receiver),
                "nominal_speed_std_mps": nominal_std_mps,
                "receiver_rate_hz": flight.info.receiver_rate_hz,
            })
        try:
            writer = SamplesWriter(run_dir / SAMPLES_FILE, extra_channels, telemetry=offline_log)
        except BaseException:
            if streamer is not None:
                streamer.close()
            raise
        stats = {name: RunStats(sample_period_s=p.sample_period_s, n_states=len(p.variance_states)) for name, p in scenario.sns.items()}
        expected = flight.expected_samples
        meter = _Progress(progress, (expected - 1) / flight.info.receiver_rate_hz)
        status, error_text, failure = "completed", None, None
        pacing = _Pacing(realtime) if realtime is not None else None
        try:
            with _StopRequests() as stop:
                steps = tuple((name, m.step) for name, m in models.items())
                adds = tuple((name, s.add) for name, s in stats.items())
                write = writer.write
                publish = flight.publish
                receiver = scenario.receiver
                frame, steps_per_frame = driver.start(flight, lambda: stop.reason) if driver is not None else (None, 1)
                pace_samples = pacing is not None
                if pacing is not None and frame is not None:  # a free-running driver: the wall clock paces every frame
                    frame = _paced(frame, flight, pacing, stop)
                    pace_samples = False
                on_fix = driver.on_sample if driver is not None else None
                for truth in flight.samples(frame, steps_per_frame):
                    if stop.reason is not None:
                        raise RunInterrupted(stop.reason)
                    errors = {name: step() for name, step in steps}
                    measured = truth.ground_speed_mps + errors["ground_speed"].error  # W_m(k) = W(k) + eps(k) (5)
                    fix = make_fix(truth, errors, receiver, nominal_std_mps)
                    publish(fix)  # the embedded closed loop: the aircraft's systems read jsbnav/gnss/*
                    if pace_samples:
                        pacing.wait(truth.time_s, stop)
                    if on_fix is not None:
                        on_fix(fix)
                    if streamer is not None:
                        streamer.emit(truth, errors, fix)
                        streamer.poll(truth.time_s)
                    write(truth, errors, measured)
                    for name, add in adds:
                        add(errors[name])
                    if meter.stream is not None and not (writer.rows & 63):
                        meter.update(truth.time_s)
                    if on_sample is not None:
                        on_sample(writer.rows - 1)
                if driver is not None:
                    driver.finish()
        except KeyboardInterrupt:
            status, error_text = "interrupted", "interrupted by Ctrl-C (SIGINT)"
            failure = RunInterrupted(error_text)
        except RunInterrupted as exc:
            status, error_text, failure = "interrupted", str(exc), exc
        except JsbnavError as exc:  # JSBSim failed, or a record could not be written (a full disk)
            status, error_text, failure = "failed", str(exc), exc
        finally:
            meter.finish()
            try:
                if streamer is not None:
                    streamer.close()
            finally:
                writer.close()  # whatever the links or the log did, the table gets its last rows
        flown = time.perf_counter()
        mavlink_summary = streamer.summary() if streamer is not None else None
        if offline_log is not None:
            mavlink_summary = json.loads(offline_log[2].read_text(encoding="utf-8"))
            for helper_file in offline_log[1:]:
                helper_file.unlink()
        (run_dir / JSBSIM_DIR).mkdir(exist_ok=True)
        (run_dir / JSBSIM_DIR / "jsbsim.log").write_text(flight.log.text(), encoding="utf-8")

    speed_stats = stats[GROUND_SPEED.name]
    simulated_s = max(speed_stats.samples - 1, 0) * params.sample_period_s
    flight_wall_s = flown - started
    summary = {
        "status": status,
        "error": error_text,
        "seed": scenario.seed,
        "scenario": scenario.resolved(),
        "flight": {
            "script": str(flight.info.script),
            "aircraft": flight.info.aircraft,
            "aircraft_dir": str(flight.info.aircraft_dir),
            "fdm_rate_hz": flight.info.fdm_rate_hz,
            "receiver_rate_hz": flight.info.receiver_rate_hz,
            "fdm_steps_per_sample": flight.info.steps_per_sample,
            "samples_expected": expected,
        },
        "ground_truth": speed_stats.summary(params.variance_states),
        "ground_truth_other_channels": {
            name: stats[name].summary(scenario.sns[name].variance_states, CHANNELS[name].unit) for name in extra_channels
        },
        "timing": {
            "flight_wall_s": flight_wall_s,
            "speedup_vs_real_time": simulated_s / flight_wall_s if flight_wall_s > 0 else None,
            "plot_s": None,
            "realtime": pacing.summary() if pacing is not None else None,
        },
        "mavlink": mavlink_summary,
        "driver": driver.summary() if driver is not None else None,
        "files": {
            "samples": SAMPLES_FILE,
            "plot": None,
            "jsbsim_log": f"{JSBSIM_DIR}/jsbsim.log",
            "telemetry_log": TLOG_FILE if scenario.mavlink.tlog else None,
        },
        "versions": package_versions(),
        "command": sys.argv,
    }
    write_json(run_dir / SUMMARY_FILE, summary)  # before the plot: nothing the plot does can lose it

    if plot and speed_stats.samples >= 2 and status != "interrupted":
        from .plot import plot_run

        plot_started = time.perf_counter()
        cols = read_samples(run_dir / SAMPLES_FILE)
        try:
            plot_run(
                run_dir / PLOT_FILE,
                f"{scenario.name} (seed {scenario.seed})",
                cols["time_s"], cols["true_ground_speed_mps"], cols["measured_ground_speed_mps"],
                cols["failure_indicator"], cols["variance_state"], params.variance_states, params.sample_period_s,
            )
        except (ValueError, OverflowError, RuntimeError, MemoryError) as exc:  # matplotlib on extreme data
            summary["files"]["plot_error"] = f"{type(exc).__name__}: {exc}"
            (warn or warn_stderr)(f"{run_dir / PLOT_FILE}: no plot ({type(exc).__name__}: {' '.join(str(exc).split())})")
        else:
            summary["timing"]["plot_s"] = time.perf_counter() - plot_started
            summary["files"]["plot"] = PLOT_FILE
        write_json(run_dir / SUMMARY_FILE, summary)
    if failure is not None:
        raise failure
    return RunResult(run_dir, summary)
