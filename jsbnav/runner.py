"""``jsbnav run``: fly a scenario, corrupt its truth with the error model, write the run folder.

One run is a short pipeline (:mod:`jsbnav.pipeline`): the flight (:mod:`jsbnav.sim.flight`) gives
the truth at every receiver sample, the receivers' stage (:mod:`jsbnav.sns.stage`: each channel's
error model and each receiver's fix) makes the sample, and the run hands it to each of its outputs
in turn: the property-tree publish, the wall-clock pacing, a lockstep controller, the live MAVLink
stream, the table, the ground truth's counts, the progress line. :func:`outputs` is the one place
that decides, from the scenario, which of them a run has, and where the receivers run: in this
process when something here needs the fixes, else with the records in the table's helper process
on the other core (:class:`~jsbnav.records.table.HelperReceivers`), this process sending it the truth.

The run folder holds ``samples.csv`` (one row per receiver sample, :mod:`jsbnav.records.table`),
``summary.json``, ``ground_speed.png`` (and ``track.png`` for a run with positions: :mod:`jsbnav.records.plot`), ``jsbsim/`` (JSBSim's own log and output files) and
``telemetry.tlog`` (:mod:`jsbnav.mavlink.stream`): written by this process when it streams live, by the
table's helper process otherwise (from the rows, which then carry the receivers' fixes where the
table's columns cannot give them back: events, latency, a second receiver).
Whatever stops a run (the end of the script, Ctrl-C or SIGTERM, a JSBSim divergence), the rows
recorded so far and a summary saying how it ended are written before the error goes up.

A :class:`FrameDriver` (ArduPilot's JSON SITL, :mod:`jsbnav.autopilots.ardupilot_json`; PX4's HIL,
:mod:`jsbnav.autopilots.px4_hil`) flies the same loop in lockstep with an outside controller: its
hook is called before every frame of FDM steps and decides when the flight may advance, so the
receiver samples, the error models and the records are those of a scripted run, timed by the flight.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

from . import run_timing
from .autopilots.px4_hil import HilSimulator
from .errors import JsbnavError, RunInterrupted, WriteError
from .gnss_protocols.output import ReceiverOutputs, can_hand_over, open_outputs
from .gnss_time import parse_utc
from .mavlink.stream import Streamer
from .pipeline import Consumer, Pacing, Pipeline, Progress, SampleCallback
from .records.rowformat import Layout, scenario_layout
from .records.runfolder import (
    FORMAT_VERSION,
    JSBSIM_DIR,
    OWNED_GLOBS,
    PLOT_FILE,
    SAMPLES_FILE,
    SUMMARY_FILE,
    TLOG_FILE,
    TRACK_FILE,
    previous_run,
    release_reserve,
    write_manifest,
)
from .records.summary import GroundTruthCounts, ground_truth_counts, package_versions, write_json
from .records.table import HelperReceivers, SamplesWriter, telemetry_job
from .run_timing import RunTiming
from .samples import Sample, TruthSample
from .scenario import Scenario
from .sim.controls import BoundControls
from .sim.flight import Flight
from .sim.gnss_properties import FixPublisher
from .sns.stage import ReceiverStage

__all__ = ["RunResult", "FrameDriver", "run_scenario", "check_scenario", "check_run_folder", "outputs", "default_run_dir",
           "warn_stderr"]



@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]

    @property
    def samples_path(self) -> Path:
        return self.run_dir / SAMPLES_FILE


class FrameDriver(Protocol):
    """An outside controller in lockstep with the flight, and an output of the run.

    ``start(flight, stop_reason)`` is called once, after the flight is loaded and before its first
    step, and returns the hook :meth:`Flight.samples` calls before each frame together with the
    frame's size in FDM steps. The hook blocks until the controller lets the flight advance,
    returns False to end the flight (the controller has gone), and raises
    :class:`~jsbnav.errors.RunInterrupted` when ``stop_reason()`` says so while it waits.
    ``consume(sample)`` takes every receiver sample before it is streamed (None: nothing per
    sample); ``finish()`` is called when the flight has ended normally (answer what is owed);
    ``summary()`` gives the run's summary its ``driver`` section. A driver may also have
    ``batch_frames(n)``, its own loop over ordinary frames (:meth:`Flight.samples`' ``batch``).
    The HIL simulator (:class:`~jsbnav.autopilots.px4_hil.HilSimulator`) is one, made here from a
    scenario's [hil]; a driver passed to :func:`run_scenario` is the caller's to close.
    """

    consume: Callable[[Sample], None] | None

    def start(self, flight: Flight, stop_reason: Callable[[], str | None]) -> tuple[Callable[[], bool | None], int]: ...

    def finish(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


def default_run_dir(scenario: Scenario) -> Path:
    return Path(scenario.output.dir) if scenario.output.dir else Path("runs") / f"{scenario.name}-seed{scenario.seed}"


class _StopRequests:
    """Ctrl-C and SIGTERM during a run, taken between samples rather than in the middle of one.

    The first signal only sets :attr:`reason`; the loop checks it before each sample, so the
    table, the summary and the telemetry log always end on the same whole sample. A second Ctrl-C
    interrupts at once (the way out of anything that hangs). Main thread only; elsewhere signals
    are left alone. :meth:`fail` stops the run the same way on a failure found elsewhere.
    """

    def __init__(self):
        self.reason: str | None = None
        self.failure: JsbnavError | None = None  # a record that could not be written, a helper that died
        self._previous: dict[int, Any] = {}

    def fail(self, exc: JsbnavError) -> None:
        """Stop the run on a failure found outside its loop (the table's helper, from its watch
        thread): the loop raises it before the next sample, a driver waiting stops waiting."""
        if self.failure is None:
            self.failure = exc
            if self.reason is None:
                self.reason = str(exc)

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


def _hil_controls(scenario: Scenario, flight: Flight) -> BoundControls:
    """The HIL controller's mapping: the scenario's hil.controls, else the aircraft's controls.toml."""
    return flight.load_controls(scenario.hil.controls, "the HIL controller's outputs", "hil_actuator", "as hil.controls")[0]


def warn_stderr(line: str) -> None:
    """The command line's reporter: one line on stderr, as jsbnav says everything. A reader that
    has gone (``jsbnav px4 2>&1 | head``) does not end the flight: what follows is said to nobody,
    and the run folder still gets all of it."""
    try:
        print(f"jsbnav: {line}", file=sys.stderr, flush=True)
    except OSError:  # BrokenPipeError, or a terminal that has closed
        silence_stderr()


def silence_stderr() -> None:
    """Point stderr at /dev/null: its reader has gone, and a write (the interpreter's last flush
    included) must not raise in the middle of a run."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stderr.fileno())
    except (OSError, ValueError):  # no file descriptor behind sys.stderr: nothing is written anyway
        pass
    finally:
        os.close(devnull)



def check_run_folder(run_dir: Path) -> None:
    """A JsbnavError unless ``run_dir`` is, or can be made, a folder this process may write in."""
    import os

    path = Path(run_dir).absolute()
    try:
        if path.exists() and not path.is_dir():
            raise JsbnavError(f"{str(run_dir)!r}: cannot be the run folder: it is a file")
        existing = next(p for p in (path, *path.parents) if p.exists())
        if not existing.is_dir():
            raise JsbnavError(f"{str(run_dir)!r}: cannot create the run folder: {str(existing)!r} is a file")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise JsbnavError(f"{str(run_dir)!r}: cannot create the run folder: {str(existing)!r} is not writable")
    except (OSError, ValueError) as exc:
        raise JsbnavError(f"{str(run_dir)!r}: cannot be the run folder: {getattr(exc, 'strerror', None) or exc}") from None


def check_scenario(scenario: Scenario, run_dir: Path | None = None) -> None:
    """What a run would refuse that reading the file cannot tell (``jsbnav validate``): the run
    folder (``run_dir``, else the scenario's own, from here), and what only JSBSim can say: the
    script, its aircraft and initial conditions loaded, [flight.properties] set, a [hil] controls
    mapping bound. JSBSim's files go to a scratch folder that is removed again."""
    import tempfile

    check_run_folder(run_dir if run_dir is not None else default_run_dir(scenario))
    check_autopilot_files(scenario)
    with tempfile.TemporaryDirectory(prefix="jsbnav-validate-") as scratch:
        try:
            with Flight(scenario.flight.script, scenario.flight.receiver_rate_hz, output_dir=Path(scratch),
                        duration_s=scenario.flight.duration_s, properties=scenario.flight.properties,
                        outside_autopilot=scenario.hil is not None) as flight:
                if scenario.hil is not None:
                    _hil_controls(scenario, flight)
        except JsbnavError as exc:
            raise JsbnavError(f"{scenario.path}: {exc}") from None


def check_autopilot_files(scenario: Scenario) -> None:
    """The scenario's mission and PX4 parameter file read as the flight reads them (the one parser of
    each, :func:`~jsbnav.autopilots.arduplane.read_waypoints`, :func:`~jsbnav.autopilots.px4_sitl.load_px4_params`):
    what is in them, not only that they exist."""
    from .autopilots.arduplane import read_waypoints
    from .autopilots.px4_sitl import load_px4_params

    if scenario.ardupilot.mission is not None:
        read_waypoints(scenario.ardupilot.mission)
    if scenario.px4 is not None and scenario.px4.params_file is not None:
        load_px4_params(Path(scenario.px4.params_file))


def in_lockstep(scenario: Scenario, driver: FrameDriver | None) -> bool:
    """Whether an outside controller sets the run's pace (a lockstep driver, or a lockstep [hil]):
    the flight's time is then the controller's."""
    return driver is not None or (scenario.hil is not None and scenario.hil.lockstep)


def outputs(
    scenario: Scenario,
    flight: Flight,
    run_dir: Path,
    *,
    stop_reason: Callable[[], str | None],
    warn: Callable[[str], None],
    realtime: float | None = None,
    driver: FrameDriver | None = None,
    progress: TextIO | None = None,
    on_sample: Callable[[int], None] | None = None,
    companions: Sequence[Callable[[Streamer], Consumer]] = (),
    autopilot_check: Callable[[], None] | None = None,
    receivers_in_helper: bool = True,
    on_failure: Callable[[JsbnavError], None] | None = None,
) -> tuple[Pipeline, FrameDriver | None, GroundTruthCounts | HelperReceivers, Pacing | None, ReceiverStage | None]:
    """The run's outputs for this scenario, in the order every sample reaches them.

    Returns the pipeline, the run's frame driver (``driver``, or the HIL simulator of a scenario
    with [hil]), the ground truth's counts (what counts the samples), the pacing (with
    ``realtime``) and the receivers' stage, which makes each sample's errors and fixes in this
    process; None when nothing here needs them (nothing streams live, no autopilot flies in
    lockstep, the flight does not read ``jsbnav/gnss/*``) and ``receivers_in_helper``: the
    receivers then run, with the records, in the table's helper process on the other core
    (:class:`HelperReceivers`), and the samples here carry only the truth. What fails while
    they are made closes what was made before it. ``companions`` make more outputs on the live
    stream's links and log (PX4's ground station, :mod:`jsbnav.autopilots.px4_sitl`), after it;
    ``autopilot_check`` raises when an autopilot process the caller started has ended (the HIL
    simulator calls it while it waits for answers); ``on_failure`` is told the moment the table's
    helper ends before its time (it could not write; it was killed).
    """
    pipeline = Pipeline()
    rate_hz = flight.info.receiver_rate_hz
    live = bool(scenario.mavlink.outputs) or scenario.hil is not None or driver is not None
    # Receiver outputs on pseudo-terminals of a run that nobody paces go with the receivers to the
    # table's helper (their bytes cost this loop nothing); on other links, or paced, they stay here.
    handed_gps = realtime is None and can_hand_over(scenario.gps_outputs)
    try:
        if receivers_in_helper and not live and not flight.info.reads_fix and (handed_gps or not scenario.gps_outputs):
            pacing = pipeline.add(Pacing(realtime, stop_reason)) if realtime is not None else None
            gps = _open_gps_outputs(scenario, rate_hz, warn) if scenario.gps_outputs else None
            try:
                counts = pipeline.add(HelperReceivers(run_dir / SAMPLES_FILE, scenario, rate_hz,
                                                      run_dir / TLOG_FILE if scenario.mavlink.tlog else None, on_failure,
                                                      gps=gps, warn=warn))
            finally:
                if gps is not None:
                    gps.close()  # this process's copies of the pseudo-terminals: the helper has its own
            _add_watchers(pipeline, flight, progress, on_sample)
            return pipeline, None, counts, pacing, None
        pipeline.add(FixPublisher(flight, scenario.receiver.fix_type))  # the embedded closed loop: the aircraft's systems read jsbnav/gnss/*
        pacing = pipeline.add(Pacing(realtime, stop_reason)) if realtime is not None else None
        streamer = None
        if scenario.mavlink.outputs or scenario.hil is not None:  # live: this process encodes, sends, and logs what it sent and received
            streamer, driver = _live(pipeline, scenario, flight, run_dir, warn, realtime, driver, companions, autopilot_check)
        elif driver is not None:
            pipeline.add(driver, close=False)  # the caller's: it closes it
        if scenario.gps_outputs:  # receivers in their own protocols (UBX, NMEA) on their links
            pipeline.add(_open_gps_outputs(scenario, rate_hz, warn))
        counts = _records(pipeline, scenario, run_dir, rate_hz, offline_log=streamer is None and scenario.mavlink.tlog,
                          on_failure=on_failure)
        _add_watchers(pipeline, flight, progress, on_sample)
    except BaseException:
        pipeline.close()
        raise
    return pipeline, driver, counts, pacing, ReceiverStage(scenario.receivers, rate_hz)


def _open_gps_outputs(scenario: Scenario, rate_hz: float, warn: Callable[[str], None]) -> ReceiverOutputs:
    """The scenario's receiver outputs, open (each named on stdout: :func:`~jsbnav.gnss_protocols.output.open_outputs`)."""
    return open_outputs(scenario.gps_outputs, rate_hz, parse_utc(scenario.mavlink.start_time_utc), scenario.receiver.nominal_quality,
                        scenario.second_receiver.receiver.nominal_quality if scenario.second_receiver else None, warn)


def _live(pipeline: Pipeline, scenario: Scenario, flight: Flight, run_dir: Path, warn: Callable[[str], None],
          realtime: float | None, driver: FrameDriver | None, companions: Sequence[Callable[[Streamer], Consumer]],
          autopilot_check: Callable[[], None] | None) -> tuple[Streamer, FrameDriver | None]:
    """The live stream's outputs: the frame driver (the caller's, or the HIL simulator of a scenario
    with [hil]) before the stream, so a HIL_GPS goes out with the frame that follows its sample; the
    stream; then the companions on its links and log. Returns the stream and the driver."""
    if scenario.mavlink.outputs:
        _warn_about_ardupilot(scenario, realtime, warn, lockstep=driver is not None)
        if realtime is None and driver is None and scenario.hil is None:
            for url in scenario.mavlink.outputs:
                if url.startswith(("udpout:", "udpin:", "udp:")):
                    warn(f"{url}: as fast as possible, a consumer that reads slower than the run loses datagrams "
                         "unnoticed (UDP has no flow control): use --realtime, or a TCP link")
    controls = _hil_controls(scenario, flight) if scenario.hil is not None else None
    second = scenario.second_receiver
    streamer = Streamer(
        scenario.mavlink, scenario.receiver, scenario.ground_speed.nominal_std, flight.info.receiver_rate_hz,
        run_dir / TLOG_FILE if scenario.mavlink.tlog else None, warn,
        hil_url=scenario.hil.url if scenario.hil is not None else None,
        second_receiver=second.receiver if second is not None else None, realtime=realtime,
        in_flight_time=in_lockstep(scenario, driver),
    )
    if scenario.hil is not None:  # jsbnav as a HIL autopilot's simulator: the run's frame driver
        try:
            driver = pipeline.add(HilSimulator(scenario.hil, flight, streamer, controls, scenario.seed))
        except BaseException:
            streamer.close()
            raise
        if autopilot_check is not None:
            driver.peer_check = autopilot_check
    elif driver is not None:
        pipeline.add(driver, close=False)  # the caller's: it closes it
    pipeline.add(streamer)
    for make in companions:
        pipeline.add(make(streamer))
    return streamer, driver


def _records(pipeline: Pipeline, scenario: Scenario, run_dir: Path, rate_hz: float, offline_log: bool,
             on_failure: Callable[[JsbnavError], None] | None = None) -> GroundTruthCounts:
    """The table (with the telemetry log when nothing streams live: ``offline_log``, encoded by the
    table's helper from the rows, on the other core) and the ground truth's counts; returns the
    first receiver's counts."""
    telemetry = telemetry_job(run_dir / TLOG_FILE, scenario.mavlink, scenario, rate_hz) if offline_log else None
    # A fix that depends on more than its own sample (events, outages, latency), or a second
    # receiver's, cannot be made again from the row: the rows carry the fixes to the helper.
    ship_fixes = telemetry is not None and (scenario.receiver.has_state or scenario.second_receiver is not None)
    pipeline.add(SamplesWriter(run_dir / SAMPLES_FILE, **scenario_layout(scenario), telemetry=telemetry, fixes=ship_fixes,
                               on_failure=on_failure))
    return [pipeline.add(c) for c in ground_truth_counts(scenario, rate_hz)][0]


def _add_watchers(pipeline: Pipeline, flight: Flight, progress: TextIO | None, on_sample: Callable[[int], None] | None) -> None:
    """The last of the outputs, which need only the sample's index and time: the progress line, the callback."""
    if progress is not None and progress.isatty():
        pipeline.add(Progress(progress, (flight.expected_samples - 1) / flight.info.receiver_rate_hz))
    if on_sample is not None:
        pipeline.add(SampleCallback(on_sample))


_ACTIVITY = {"Streamer": run_timing.GPS_LINK}  # an output's name in the run's timing, where its class name is not enough


def _truth_only(k: int, truth: TruthSample) -> Sample:
    """Sample k as the run's own process has it when its receivers are in the table's helper."""
    return Sample(k, truth, None, None)


def _clear_owned(run_dir: Path) -> None:
    import shutil

    for pattern in OWNED_GLOBS:
        for path in run_dir.glob(pattern):
            if path.is_file() or path.is_symlink():
                path.unlink()
    if (run_dir / JSBSIM_DIR).is_dir() and not (run_dir / JSBSIM_DIR).is_symlink():
        shutil.rmtree(run_dir / JSBSIM_DIR)


def _write_setup_failure(run_dir: Path, scenario: Scenario, exc: Exception, flight: Flight | None = None) -> None:
    """The summary of a run that failed before its first sample: what failed, and what was asked for."""
    if flight is not None:
        _write_jsbsim_log(run_dir, flight)
    release_reserve(run_dir)
    write_json(run_dir / SUMMARY_FILE, {
        "format": FORMAT_VERSION, "status": _status(exc), "error": str(exc), "seed": scenario.seed, "scenario": scenario.resolved(),
        "flight": None, "ground_truth": None, "files": {"samples": None, "jsbsim_log": f"{JSBSIM_DIR}/jsbsim.log" if flight else None},
        "versions": package_versions(), "command": sys.argv,
    })


def _check_run(scenario: Scenario, realtime: float | None, driver: FrameDriver | None) -> None:
    """What no run can be asked for: a bad real-time factor, a wall clock and a lockstep at once, two controllers."""
    if realtime is not None and not (realtime > 0 and math.isfinite(realtime)):
        raise JsbnavError(f"the real-time factor must be > 0, got {realtime!r}")
    if realtime is not None and in_lockstep(scenario, driver):
        raise JsbnavError("a lockstep controller sets the pace of the run: it cannot also be locked to the wall clock")
    if driver is not None and scenario.hil is not None:
        raise JsbnavError("one outside controller per run: the scenario's [hil] and another lockstep driver were both given")


def _prepare_run_folder(run_dir: Path, warn: Callable[[str], None]) -> Path:
    """The run folder, made, with what an earlier run wrote there removed (:data:`OWNED_GLOBS`);
    an earlier run that did not end cleanly is said (``warn``) before it is replaced, and a run
    still writing there is refused (:func:`jsbnav.records.runfolder.previous_run`)."""
    check_run_folder(run_dir)
    found = previous_run(run_dir)
    if found is not None:
        warn(found)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        _clear_owned(run_dir)
    except (OSError, ValueError) as exc:
        raise JsbnavError(f"{str(run_dir)!r}: cannot create the run folder: {getattr(exc, 'strerror', None) or exc}") from None
    return run_dir


def _status(exc: Exception) -> str:
    """The summary's status of a run that ``exc`` ended (jsbnav.records.runfolder.END_STATES)."""
    if isinstance(exc, RunInterrupted):
        return "interrupted"
    return "disk full" if isinstance(exc, WriteError) and exc.disk_full else "failed"


def _fly(flight: Flight, pipeline: Pipeline, driver: FrameDriver | None, pacing: Pacing | None, stage: ReceiverStage | None,
         stop: _StopRequests, timing: RunTiming) -> tuple[str, str | None, Exception | None]:
    """The per-sample loop: every sample to every output, until the flight ends or something stops
    it (a signal, a failure :meth:`_StopRequests.fail` was told of); then the pipeline closed,
    whatever happened. Returns (status, error text, the exception to raise once the run folder is
    written). ``timing`` gets the wall time of each part (:mod:`jsbnav.run_timing`)."""
    stop_reason = lambda: stop.reason  # noqa: E731
    status, error_text, failure = "completed", None, None
    loop = None
    try:
        frame, steps_per_frame = driver.start(flight, stop_reason) if driver is not None else (None, 1)
        # A driver's own loop over ordinary frames (ArduPilotJSON.batch_frames), unless every frame is paced.
        batch = getattr(driver, "batch_frames", None)
        if pacing is not None and frame is not None:  # a free-running driver: the wall clock paces every frame
            frame = pacing.paced(frame, lambda: flight.time_s)
            batch = None
        named = [(_ACTIVITY.get(name, name), c) for name, c in pipeline.named_consumers()]
        counters = getattr(driver, "timing_counters", None)  # a compiled lockstep's own (steps s, waits s)

        def flight_counters() -> tuple[float, float]:  # once a sample: (steps s, waits s) so far
            if counters is None:
                return flight.step_s, 0.0
            steps_s, waits_s = counters()
            return flight.step_s + steps_s, waits_s

        loop = timing.loop(named, flight_counters)
        consumers, clock, sample_done = loop.calls, run_timing.clock, loop.sample_done
        # The sample: the truth, each channel's error, the fix (the receivers in the helper: the truth alone)
        make_sample = stage.sample if stage is not None else _truth_only
        for k, truth in enumerate(flight.samples(frame, steps_per_frame, batch)):
            loop.flight(clock())
            if (reason := stop_reason()) is not None:
                raise RunInterrupted(reason)
            sample = make_sample(k, truth)
            loop.receivers(clock())
            for index, consume in enumerate(consumers):
                consume(sample)
                loop.output(index, clock())
            sample_done(truth.time_s)
        if driver is not None:
            driver.finish()
    except KeyboardInterrupt:
        failure = RunInterrupted("interrupted by Ctrl-C (SIGINT)")
    except JsbnavError as exc:  # interrupted; JSBSim failed; a record could not be written (a full disk)
        failure = exc
    finally:
        closing = loop.last if loop is not None else run_timing.clock()  # the flight's end and driver.finish() in it
        if loop is None:
            timing.add(run_timing.SETUP, closing - timing.started)
        closed = pipeline.close()  # whatever the links or the log did, the table gets its last rows
        timing.ended = run_timing.clock()
        timing.add(run_timing.CLOSE, timing.ended - closing)
    if stop.failure is not None:  # what stopped the run from outside its loop (the table's helper)
        failure = stop.failure
    failure = failure or closed  # the table or a link failed at the end
    if failure is not None:
        status, error_text = _status(failure), str(failure)
    return status, error_text, failure


def _summary(scenario: Scenario, flight: Flight, status: str, error_text: str | None, flight_wall_s: float, simulated_s: float,
             receivers_in: str) -> dict[str, Any]:
    """The run's summary before its outputs add their sections (ground truth, mavlink, driver, realtime)."""
    return {
        "format": FORMAT_VERSION,  # the run folder's (jsbnav.records.runfolder)
        "status": status,
        "error": error_text,
        "seed": scenario.seed,
        "scenario": scenario.resolved(),
        "flight": {
            "script": str(flight.info.script),
            "aircraft": flight.info.aircraft,
            "aircraft_dir": str(flight.info.aircraft_dir),
            "fdm_rate_hz": flight.info.fdm_rate_hz,
            "receiver_rate_hz": flight.info.receiver_rate_hz,  # as flown: whole FDM steps a period
            "receiver_rate_hz_requested": scenario.flight.requested_rate_hz,  # the scenario's (None: the default)
            "receiver_period_s": flight.info.receiver_period_s,  # the dt of the error model, f = exp(-dt / tau) (8)
            "fdm_steps_per_sample": flight.info.steps_per_sample,
            "samples_expected": flight.expected_samples,
            # an outside autopilot flies: the aircraft's own, left out ([outside_autopilot] of its variant.toml)
            "left_out": list(flight.info.left_out),
            "kept_own_autopilot": flight.info.kept_own_autopilot,
            "fix_read_by": list(flight.info.fix_read_by),  # the files naming jsbnav/gnss/*: the aircraft may fly on the fix
        },
        "ground_truth": None,  # the outputs' sections fill these in
        "ground_truth_other_channels": None,
        "timing": {
            "flight_wall_s": flight_wall_s,
            "receivers_in": receivers_in,  # which process made the errors and fixes
            "speedup_vs_real_time": simulated_s / flight_wall_s if flight_wall_s > 0 else None,
            "plot_s": None,
            "realtime": None,
        },
        "mavlink": None,
        "driver": None,
        "files": {
            "samples": SAMPLES_FILE,
            "plot": None,
            "track": None,
            "jsbsim_log": f"{JSBSIM_DIR}/jsbsim.log",
            "telemetry_log": TLOG_FILE if scenario.mavlink.tlog else None,
        },
        "versions": package_versions(),
        "command": sys.argv,
    }


def _plots(run_dir: Path, scenario: Scenario, summary: dict[str, Any], autopilot_flew: bool, warn: Callable[[str], None]) -> None:
    """ground_speed.png and, for a run with positions, track.png, drawn from the table streamed (and
    the autopilot's estimate from the telemetry log when one flew); what they are or why not goes
    into the summary's ``files`` and ``timing``."""
    from .records.plot import plot_run, plot_track

    params = scenario.ground_speed
    title = f"{scenario.name} (seed {scenario.seed})"
    plot_started = time.perf_counter()
    try:
        plot_run(run_dir / PLOT_FILE, title, run_dir / SAMPLES_FILE, params.variance_states, params.sample_period_s)
    except OSError as exc:  # a full disk, a folder gone read-only: the run's records are whole, the plot is not
        summary["files"]["plot_error"] = f"{type(exc).__name__}: {exc}"
        raise WriteError.from_os_error(run_dir / PLOT_FILE, exc) from None
    except (ValueError, OverflowError, RuntimeError, MemoryError) as exc:  # matplotlib on extreme data
        summary["files"]["plot_error"] = f"{type(exc).__name__}: {exc}"
        warn(f"{run_dir / PLOT_FILE}: no plot ({type(exc).__name__}: {' '.join(str(exc).split())})")
    else:
        summary["timing"]["plot_s"] = time.perf_counter() - plot_started
        summary["files"]["plot"] = PLOT_FILE
    summary["files"].update(plot_track(run_dir / TRACK_FILE, title, run_dir / SAMPLES_FILE,
                                       run_dir / TLOG_FILE if autopilot_flew else None, warn))  # None: no autopilot flew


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
    companions: Sequence[Callable[[Streamer], Consumer]] = (),
    autopilot_check: Callable[[], None] | None = None,
    receivers_in_helper: bool = True,
    timing: RunTiming | None = None,
) -> RunResult:
    """Fly ``scenario`` and write its run folder; returns the folder and the summary.

    Raises :class:`RunInterrupted` (Ctrl-C, SIGTERM) or :class:`FlightError` after writing what was
    recorded. ``on_sample(k)`` is called after each sample is recorded (tests use it to interrupt).
    ``realtime`` locks simulated time to the wall clock at that factor (2.0: twice as fast);
    None runs as fast as possible. ``warn`` receives one line per link problem (default: stderr).
    ``driver`` flies the run in lockstep with an outside controller (:class:`FrameDriver`); the
    caller owns it (opens and closes it). ``companions``, ``autopilot_check`` and
    ``receivers_in_helper`` (False: the receivers in this process whatever the outputs; the
    samples are the same): see :func:`outputs`. ``timing``: where the wall time goes, filled in
    (:class:`~jsbnav.run_timing.RunTiming`; a benchmark gives one with ``series=True`` for each
    sample's parts); the summary's ``timing`` has its totals either way.
    """
    _check_run(scenario, realtime, driver)
    warn = warn or warn_stderr
    run_dir = _prepare_run_folder(Path(run_dir) if run_dir is not None else default_run_dir(scenario), warn)
    # The manifest before anything else: from here on the folder is readable however the run ends
    lock = write_manifest(run_dir, scenario, Layout(**scenario_layout(scenario)).header.rstrip("\n").split(","))
    try:
        return _run(scenario, run_dir, plot=scenario.output.plot if plot is None else plot, progress=progress,
                    on_sample=on_sample, realtime=realtime, warn=warn, driver=driver, companions=companions,
                    autopilot_check=autopilot_check, receivers_in_helper=receivers_in_helper,
                    timing=timing if timing is not None else RunTiming())
    finally:
        release_reserve(run_dir)  # no scratch stays behind a run that ends
        lock.release()


def _run(scenario: Scenario, run_dir: Path, *, plot: bool, progress: TextIO | None, on_sample: Callable[[int], None] | None,
         realtime: float | None, warn: Callable[[str], None], driver: FrameDriver | None,
         companions: Sequence[Callable[[Streamer], Consumer]], autopilot_check: Callable[[], None] | None,
         receivers_in_helper: bool, timing: RunTiming) -> RunResult:
    """:func:`run_scenario` in its prepared folder, under its manifest."""
    params = scenario.ground_speed
    timing.started = started = run_timing.clock()
    try:
        flight = Flight(
            scenario.flight.script,
            scenario.flight.receiver_rate_hz,
            output_dir=run_dir / JSBSIM_DIR,
            duration_s=scenario.flight.duration_s,
            jsbsim_output=scenario.flight.jsbsim_output,
            properties=scenario.flight.properties,
            outside_autopilot=driver is not None or scenario.hil is not None,
        )
    except JsbnavError as exc:
        _write_setup_failure(run_dir, scenario, exc)
        raise
    with flight, _StopRequests() as stop:  # from here on, JSBSim's logger and scratch folder are given back whatever happens
        try:
            pipeline, driver, counts, pacing, stage = outputs(
                scenario, flight, run_dir, stop_reason=lambda: stop.reason, warn=warn, realtime=realtime, driver=driver,
                progress=progress, on_sample=on_sample, companions=companions, autopilot_check=autopilot_check,
                receivers_in_helper=receivers_in_helper, on_failure=stop.fail)
        except JsbnavError as exc:  # a link that cannot be opened, a controls file that does not fit
            _write_setup_failure(run_dir, scenario, exc, flight)
            raise
        status, error_text, failure = _fly(flight, pipeline, driver, pacing, stage, stop, timing)
        flown = timing.ended
        log_error = _write_jsbsim_log(run_dir, flight)

    simulated_s = max(counts.samples - 1, 0) * params.sample_period_s
    summary = _summary(scenario, flight, status, error_text, flown - started, simulated_s,
                       receivers_in="run" if stage is not None else "table helper")
    pipeline.summary(into=summary)
    summary["timing"].update(timing.summary())  # where the wall time went (jsbnav.run_timing)
    if log_error is not None:
        summary["files"]["jsbsim_log"] = None
        summary["files"]["jsbsim_log_error"] = str(log_error)
        failure = failure or log_error
    release_reserve(run_dir)  # the room kept for this summary, on a disk that may be full
    try:
        write_json(run_dir / SUMMARY_FILE, summary)  # before the plot: nothing the plot does can lose it
    except WriteError:
        if failure is not None:  # the folder that failed the run fails its summary too (gone, read-only): say the first
            raise failure from None
        raise

    if plot and counts.samples >= 2 and status != "interrupted" and not isinstance(failure, WriteError):
        try:
            _plots(run_dir, scenario, summary, autopilot_flew=driver is not None, warn=warn)
        finally:
            write_json(run_dir / SUMMARY_FILE, summary)
    if failure is not None:
        raise failure
    return RunResult(run_dir, summary)


def _write_jsbsim_log(run_dir: Path, flight: Flight) -> WriteError | None:
    """``jsbsim/jsbsim.log``: JSBSim's messages; a write that fails is returned, not raised: the summary comes first."""
    path = run_dir / JSBSIM_DIR / "jsbsim.log"
    try:
        path.parent.mkdir(exist_ok=True)
        path.write_text(flight.log.text(), encoding="utf-8")
    except OSError as exc:
        return WriteError.from_os_error(path, exc)
    return None
