"""Campaigns: many flights of a scenario, the monitors scored on every one, in one table.

A campaign is a Monte Carlo over seeds (seed, seed + 1, ..., seed + N - 1, from the scenario's
seed) at every point of an optional grid over scenario keys (the cartesian product of each key's
values). Each flight is a *task* (a block of flights in the error-model-only mode) run on a local
process pool, or on a Dask distributed cluster when given its scheduler's address. A task's result
depends on nothing but its inputs, and results are gathered in task order, so the same seeds give
the same table and the same aggregate wherever they ran.

Per flight and monitor the table has the figures of :mod:`jsbnav.monitors.score` at the monitor's threshold,
and for a sweep of thresholds the counts a ROC curve needs (failures detected, false alarms, the
sum of the delays). The aggregate pools them over the seeds of each grid point.

With an autopilot in the loop (``autopilot``: ArduPlane SITL or PX4 SITL, :class:`AutopilotFlight`)
every flight is a real lockstep SITL flight started and stopped by jsbnav (:func:`jsbnav.sitl.fly_ardupilot`,
:func:`jsbnav.sitl.fly_px4`), each worker's on an instance of its own, and the autopilot is
scored as a monitor too: its estimator's rules (:mod:`jsbnav.monitors.autopilot`, named
``AUTOPILOT:RULE``) on the same ground truth, with the time it took to accept the GNSS again after
each failure and the *leak* of the fault into its own ground-speed estimate.

The error-model-only mode flies nothing: the true ground speed is a constant or the one recorded in a
run folder, and the errors of both meters are the model's own for each seed. The monitors see the
residual, in which the true speed cancels (:mod:`jsbnav.monitors.detectors`), so with the recorded speed of
a flight this mode gives that flight's alarms exactly; with a constant one, the same up to the last
bit of the residual.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import shutil
import socket
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, JsbnavError, ScenarioError, UsageError
from ..monitors.detectors import MonitorSpec, ResidualModel, statistic_alarms
from ..monitors.score import GroundTruth, score_truth
from ..records.summary import json_safe, nearest_rank
from ..scenario import Scenario, load_scenario
from ..sns.channels import GROUND_SPEED, REFERENCE_SPEED

__all__ = ["CampaignConfig", "AutopilotFlight", "Task", "RunOutcome", "parse_grid", "plan", "run_task", "run_campaign",
           "aggregate", "monitor_kinds", "faults_fingerprint", "compare", "safe_name", "write_outputs", "fault_axis",
           "detection_curves", "plot_detection", "TABLE_COLUMNS", "DEFAULT_TRUE_SPEED_MPS"]

DEFAULT_TRUE_SPEED_MPS = 50.0  # about a c172 in cruise
MODEL_ONLY_BLOCK = (16, 64)  # flights per task in the error-model-only mode, at least and at most: the
MODEL_ONLY_TASKS = 8  # filters step in Python, so a task costs per sample more than per flight; and at
                      # least this many tasks when there are flights enough, to share among workers


def model_only_block(runs: int) -> int:
    """Flights per task: a function of the number of runs only, never of the workers, so that the
    pool and a Dask cluster of any size run the very same tasks."""
    low, high = MODEL_ONLY_BLOCK
    return max(1, min(runs, high, max(low, math.ceil(runs / MODEL_ONLY_TASKS))))


MAX_RUNS = 1_000_000  # flights per grid point: a million ten-minute flights is 19 years of flying; more is a typo
MAX_GRID_POINTS = 10_000  # a grid's points (the product of its keys' values): each is planned, flown and aggregated
MAX_FLIGHTS = 1_000_000  # runs x grid points: what a campaign holds a task and an outcome for


@dataclass(frozen=True)
class CampaignConfig:
    scenario_path: Path
    runs: int
    monitors: tuple[MonitorSpec, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    model_only: bool = False
    true_speed_mps: float = DEFAULT_TRUE_SPEED_MPS
    true_speed_from: Path | None = None  # a run folder or samples.csv: its true_ground_speed_mps
    design: tuple[tuple[str, Any], ...] = ()  # ResidualModel.from_params overrides (mtbf_s, mttr_s, jump_std_mps)
    grace_s: float = 0.0
    settle_s: float = 0.0
    far_per_hour: float = 1.0  # the false-alarm rate at which the monitors are compared
    keep_runs_dir: Path | None = None  # JSBSim flights: keep their run folders here
    first_seed: int | None = None  # None: the scenario's seed
    autopilot: "AutopilotFlight | None" = None  # every flight flown by a SITL autopilot
    integrity: Any = None  # jsbnav.monitors.integrity_run.IntegrityOptions: score protection levels (docs/integrity.md)

    def __post_init__(self):
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or not 1 <= self.runs <= MAX_RUNS:
            raise ConfigError("runs", f"must be an integer in 1..{MAX_RUNS} (flights per grid point), got {self.runs!r}")
        if not (math.isfinite(self.true_speed_mps) and self.true_speed_mps >= 0):
            raise ConfigError("true_speed_mps", f"must be a finite speed >= 0, got {self.true_speed_mps!r}")
        for name in ("grace_s", "settle_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(name, f"must be a finite time >= 0 s, got {getattr(self, name)!r}")
        if not (math.isfinite(self.far_per_hour) and self.far_per_hour >= 0):
            raise ConfigError("far_per_hour", f"must be >= 0, got {self.far_per_hour!r}")
        points = grid_points(self.grid)
        if self.runs * points > MAX_FLIGHTS:
            raise ConfigError("runs", f"{self.runs} x {points} grid points = {self.runs * points} flights, more than a campaign "
                                      f"holds ({MAX_FLIGHTS}): fewer runs or a smaller grid")


@dataclass(frozen=True)
class AutopilotFlight:
    """Who flies a campaign's flights: ``kind`` "ardupilot" (ArduPlane SITL through the JSON backend,
    the scenario's [ardupilot] mission) or "px4" (PX4 SITL on the HIL link, the scenario's [px4]),
    the binary's path and, for ArduPilot, its defaults files (comma-separated, before the aircraft's
    ardupilot.parm). On a Dask cluster the binary is the worker's: the path given (the same on every
    worker) or, with none given, each worker's own ``$JSBNAV_ARDUPLANE`` / ``$JSBNAV_PX4``
    (:meth:`on_this_worker`)."""

    kind: str
    binary: Path | None  # None: each worker's own configuration (a Dask cluster's workers)
    defaults: str | None = None

    KINDS = ("ardupilot", "px4")

    @classmethod
    def resolve(cls, kind: str, binary: str | Path | None, defaults: str | None = None, *,
                on_workers: bool = False) -> "AutopilotFlight":
        """From what the caller gives (the command line: options, or their environment variables
        $JSBNAV_ARDUPLANE, $JSBNAV_ARDUPILOT_DEFAULTS, $JSBNAV_PX4 as :mod:`jsbnav.cli` reads them);
        no binary, or a missing one, is a one-line error. ``on_workers`` (a Dask cluster): the binary
        is looked for on each worker when it flies, not here, and may be left to the workers."""
        from ..autopilots.process import find_binary

        if kind not in cls.KINDS:
            raise UsageError(f"--autopilot must be one of {', '.join(cls.KINDS)}, got {kind!r}")
        defaults = (defaults or None) if kind == "ardupilot" else None
        if on_workers:
            return cls(kind, Path(binary).expanduser() if binary else None, defaults)
        env, what, option = _binary_of(kind)
        found = find_binary(binary, what)
        if found is None:
            raise JsbnavError(f"--autopilot {kind}: jsbnav starts the autopilot of every flight: give its binary with {option} PATH "
                              f"or ${env}")
        return cls(kind, found, defaults)

    def on_this_worker(self) -> "AutopilotFlight":
        """This flight's autopilot as the worker running it has it: the binary given, checked here,
        or this worker's own ``$JSBNAV_ARDUPLANE`` / ``$JSBNAV_PX4`` (and ``$JSBNAV_ARDUPILOT_DEFAULTS``):
        besides :mod:`jsbnav.cli`, the one place jsbnav reads its environment, as a Dask worker has
        no command line of its own. None found is an :class:`AutopilotError` naming the worker."""
        from ..autopilots.arduplane import DEFAULTS_ENV
        from ..autopilots.process import AutopilotError, find_binary

        env, what, option = _binary_of(self.kind)
        where = _worker_name()
        if self.binary is not None:
            return dataclasses.replace(self, binary=find_binary(self.binary, what, f"{option} on worker {where}"))
        found = find_binary(os.environ.get(env), what, f"${env} on worker {where}")
        if found is None:
            raise AutopilotError(f"worker {where}: no {what}: set ${env} in the worker's environment "
                                 f"(or give {option} PATH, the same path on every worker)")
        defaults = os.environ.get(DEFAULTS_ENV) or None if self.kind == "ardupilot" else None
        return dataclasses.replace(self, binary=found, defaults=self.defaults or defaults)


def _binary_of(kind: str) -> tuple[str, str, str]:
    """The autopilot's binary: (its environment variable, what it is, the option that gives it)."""
    from ..autopilots.arduplane import ARDUPLANE_ENV
    from ..autopilots.px4_sitl import PX4_ENV

    return (ARDUPLANE_ENV, "ArduPlane SITL binary", "--arduplane") if kind == "ardupilot" else (PX4_ENV, "PX4 SITL binary", "--px4")


def _worker_name() -> str:
    """The Dask worker running this (its address), else this host's name."""
    if "distributed" in sys.modules:  # a Dask worker has it imported (importing it to find out takes a second)
        from distributed import get_worker

        try:
            return get_worker().address
        except ValueError:  # not in a Dask worker's task
            pass
    return socket.gethostname()


@dataclass(frozen=True)
class Task:
    """One unit of work: flights of one grid point (one flight with JSBSim, a block without)."""

    index: int
    point: tuple[tuple[str, Any], ...]
    scenario: Scenario
    seeds: tuple[int, ...]
    monitors: tuple[MonitorSpec, ...]
    model: ResidualModel | None  # None: no monitors (a regression case that checks the flight only)
    model_only: bool
    true_speed_mps: float
    recorded_speed_mps: tuple[float, ...] | None
    grace_s: float
    settle_s: float
    keep_dir: str | None
    keep_series: bool = False  # return each flight's time and true speed (regression suites check them)
    autopilot: AutopilotFlight | None = None
    integrity: Any = None  # IntegrityOptions: each flight's integrity tallies (jsbnav.campaigns.integrity)
    journal_dir: str | None = None  # the campaign's journal (jsbnav.campaigns.journal): a pool worker marks its task there


@dataclass
class RunOutcome:
    point: tuple[tuple[str, Any], ...]
    seed: int
    status: str  # completed, or the flight's error
    flight_hours: float = 0.0
    samples: int = 0
    scores: dict[str, dict[str, Any]] = field(default_factory=dict)  # monitor -> jsbnav.monitors.score figures
    alarms: dict[str, list[float]] = field(default_factory=dict)
    roc: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # monitor -> thresholds, detected, ...
    thresholds: dict[str, float] = field(default_factory=dict)  # monitor -> the threshold its scores are at
    series: dict[str, list[float]] | None = None
    wall_s: float = 0.0  # this flight's share of its task's time in the worker
    leaks: list[dict[str, Any]] = field(default_factory=list)  # with an autopilot: per failure (jsbnav.monitors.autopilot.leaks)
    integrity: dict[str, Any] = field(default_factory=dict)  # with integrity scoring: tallies by source (jsbnav.campaigns.integrity)
    drag: list[dict[str, Any]] = field(default_factory=list)  # with an autopilot: per fault window (jsbnav.monitors.drag)


# -- planning ----------------------------------------------------------------------------------

def _split_values(text: str) -> list[str]:
    """v1,v2,... split on the commas outside brackets and quotes."""
    out, depth, quote, current = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(current)
            current = ""
            continue
        current += ch
    out.append(current)
    return [v.strip() for v in out]


def _value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def parse_grid(items: Iterable[str]) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """KEY=V1,V2,... (values as TOML: 0.5, true, "text", [1, 2]) -> ((key, values), ...)."""
    grid = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise UsageError(f"--grid {item!r}: expected KEY=V1,V2,... e.g. sns.ground_speed.failure.jump_std_mps=0.5,1,2")
        if any(k == key for k, _ in grid):
            raise UsageError(f"--grid {key}: given twice")
        parsed = tuple(_value(v) for v in _split_values(values))
        if any(v == "" for v in parsed):
            raise UsageError(f"--grid {item!r}: an empty value")
        seen: dict[str, Any] = {}
        for v in parsed:
            same = seen.setdefault(_grid_identity(v), v)
            if same is not v:  # one point flown and counted twice otherwise
                raise UsageError(f"--grid {key}: the values {same!r} and {v!r} are the same value, given twice")
        grid.append((key, parsed))
        points = grid_points(grid)
        if points > MAX_GRID_POINTS:
            raise UsageError(f"--grid {key}: the grid has {points} points, more than {MAX_GRID_POINTS} (a campaign plans, "
                             "flies and aggregates each)")
    return tuple(grid)


def grid_points(grid) -> int:
    """The points of a grid ((key, values), ...): the product of its values' counts."""
    return math.prod(len(values) for _, values in grid)


def _grid_identity(value: Any) -> str:
    """What makes two grid values the same point: their value as the scenario loader sees it (20 and
    20.0 are one number; true and 1 are not the same, a boolean and a number), spelled canonically."""
    if isinstance(value, bool):
        return f"bool:{value}"
    if isinstance(value, (int, float)):
        return f"number:{float(value)!r}"
    if isinstance(value, list):
        return "[" + ",".join(_grid_identity(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k!r}:{_grid_identity(v)}" for k, v in sorted(value.items())) + "}"
    return f"{type(value).__name__}:{value!r}"


def expected_samples(scenario: Scenario) -> int:
    """The samples a flight of the scenario gives when JSBSim flies it to its end (as Flight counts them)."""
    from ..sim.script import expected_samples as flight_samples
    from ..sim.script import read_script

    return flight_samples(read_script(scenario.flight.script).end_s, scenario.flight.duration_s, scenario.flight.receiver_rate_hz)


def _recorded_speed(path: Path) -> tuple[float, ...]:
    from ..records.reading import read_columns

    table = Path(path) / "samples.csv" if Path(path).is_dir() else Path(path)
    if not table.is_file():
        raise JsbnavError(f"{path}: no samples table to take the true speed from")
    try:
        speed = read_columns(table, ["true_ground_speed_mps"]).get("true_ground_speed_mps")
    except (ValueError, UnicodeDecodeError) as exc:
        raise JsbnavError(f"{table}: not a jsbnav samples table ({exc})") from None
    if speed is None:
        raise JsbnavError(f"{table}: not a jsbnav samples table (no true_ground_speed_mps column)")
    if not speed.size:
        raise JsbnavError(f"{table}: has no samples")
    bad = np.flatnonzero(~(np.isfinite(speed) & (speed >= 0)))
    if bad.size:  # an empty cell reads as NaN, which would blind every monitor from there on
        raise JsbnavError(f"{table}: true_ground_speed_mps must be a finite speed >= 0, got {speed[bad[0]].item()!r} "
                          f"on data row {bad[0] + 1}")
    return tuple(speed.tolist())


def _design_model(scenario: Scenario, config: CampaignConfig, label: str) -> ResidualModel:
    from ..monitors.monitoring import model_for

    return model_for(scenario.ground_speed, scenario.sns.get(REFERENCE_SPEED.name), kinds=[m.kind for m in config.monitors],
                     label=label, **dict(config.design))


def plan(config: CampaignConfig) -> list[Task]:
    """Every task of the campaign, validated here (a bad grid value fails before anything runs)."""
    base = load_scenario(config.scenario_path)
    if config.autopilot is not None and config.model_only:
        raise UsageError("--autopilot flies every flight with a SITL autopilot; --model-only flies none: choose one")
    if config.integrity is not None and config.model_only:
        raise UsageError("--integrity scores the receiver's fix and reported accuracies of each flight; --model-only flies none "
                         "and has neither: choose one")
    first = base.seed if config.first_seed is None else config.first_seed
    seeds = list(range(first, first + config.runs))
    recorded = _recorded_speed(config.true_speed_from) if config.true_speed_from is not None else None
    keys = [k for k, _ in config.grid]
    points = [tuple(zip(keys, combo)) for combo in itertools.product(*(v for _, v in config.grid))] or [()]
    tasks = []
    for point_index, point in enumerate(points):
        label = f"{config.scenario_path}: " + (" ".join(f"{k}={v!r}" for k, v in point) + ": " if point else "")
        try:
            scenario = load_scenario(config.scenario_path, dict(point)) if point else base
        except ScenarioError as exc:
            given = " ".join(f"{k}={v!r}" for k, v in point)
            raise UsageError(f"--grid {given}: {exc}") from None
        ap = config.autopilot
        if ap is None and scenario.hil is not None:
            raise JsbnavError(f"{label}a campaign flies without outside controllers, but the scenario has a [hil] table "
                              "(it would wait for a HIL autopilot on every flight; --autopilot px4 flies PX4 SITL)")
        if ap is not None and ap.kind == "px4" and (scenario.hil is None or not scenario.hil.lockstep):
            raise JsbnavError(f"{label}--autopilot px4 needs a lockstep [hil] table (PX4 SITL's simulator link), "
                              "as scenarios/px4_runway.toml has")
        if ap is not None and ap.kind == "ardupilot" and scenario.ardupilot.mission is None:
            raise JsbnavError(f"{label}--autopilot ardupilot needs a mission to fly: [ardupilot] mission = FILE.waypoints, "
                              "as scenarios/ardupilot_runway.toml has")
        if ap is None:  # flights stream nothing and log nothing (but the receiver's reported accuracies for integrity scoring)
            scenario = dataclasses.replace(scenario, mavlink=dataclasses.replace(scenario.mavlink, outputs=(),
                                                                                 tlog=config.integrity is not None))
        else:  # the autopilot's own telemetry is what scores it: the telemetry log stays on
            scenario = dataclasses.replace(scenario, mavlink=dataclasses.replace(scenario.mavlink, tlog=True))
        model = _design_model(scenario, config, label) if config.monitors else None
        if config.model_only:
            size = model_only_block(len(seeds))
            blocks = [tuple(seeds[i:i + size]) for i in range(0, len(seeds), size)]
        else:
            blocks = [(s,) for s in seeds]
        keep = None
        if config.keep_runs_dir is not None and not config.model_only:  # OUT/seedN, or OUT/NNN-POINT/seedN for a grid
            # the point's index first: two labels that differ only past safe_name's cut never share a folder
            keep = str(config.keep_runs_dir / f"{point_index:03d}-{safe_name(_point_label(point))}" if len(points) > 1 else config.keep_runs_dir)
        for block in blocks:
            tasks.append(Task(len(tasks), point, scenario, block, config.monitors, model, config.model_only,
                              config.true_speed_mps, recorded, config.grace_s, config.settle_s, keep, autopilot=config.autopilot,
                              integrity=config.integrity))
    return tasks


# -- one task (runs in a worker) -----------------------------------------------------------------

def _flights(task: Task) -> Iterable[tuple[int, str, dict[str, np.ndarray] | None, dict[str, Any] | None, dict[str, Any]]]:
    """(seed, status, columns, autopilot, integrity) per flight: the columns time_s, true and measured speeds,
    failure, variance state; with the task's SITL autopilot, its score (:func:`_fly`), else None;
    with integrity scoring, the flight's tallies (:func:`jsbnav.campaigns.integrity.flight_tallies`), else {}."""
    if task.model_only:
        from ..sns.model import simulate

        scenario = task.scenario
        if task.recorded_speed_mps is not None:
            true = np.array(task.recorded_speed_mps)
        else:
            true = np.full(expected_samples(scenario), task.true_speed_mps)
        n = true.size
        time_s = np.arange(n) / scenario.flight.receiver_rate_hz  # t = k / rate, as the flight samples it
        gnss = simulate(scenario.sns[GROUND_SPEED.name], n, seeds=task.seeds, channel=GROUND_SPEED.name)
        ref = None
        if REFERENCE_SPEED.name in scenario.sns:
            ref = simulate(scenario.sns[REFERENCE_SPEED.name], n, seeds=task.seeds, channel=REFERENCE_SPEED.name)
        for j, seed in enumerate(task.seeds):
            cols = {"time_s": time_s, "true_ground_speed_mps": true,
                    GROUND_SPEED.measured_column: true + gnss.error[:, j],  # W_m = W + eps (5)
                    "failure_indicator": gnss.failure_indicator[:, j], "variance_state": gnss.variance_state[:, j]}
            if ref is not None:
                cols[REFERENCE_SPEED.measured_column] = true + ref.error[:, j]
            yield seed, "completed", cols, None, {}
        return
    from ..records.reading import read_columns

    for seed in task.seeds:
        scenario = task.scenario.with_seed(seed)
        if task.keep_dir is not None:
            run_dir, scratch = Path(task.keep_dir) / f"seed{seed}", None
        else:
            scratch = tempfile.mkdtemp(prefix="jsbnav-campaign-")
            run_dir = Path(scratch) / "run"
        try:
            autopilot = _fly(task, scenario, run_dir)
            cols = read_columns(run_dir / "samples.csv", ("time_s", "true_ground_speed_mps", GROUND_SPEED.measured_column,
                                                          REFERENCE_SPEED.measured_column, "failure_indicator", "variance_state"))
            integrity = {}
            if task.integrity is not None:
                from .integrity import flight_tallies

                integrity = flight_tallies(run_dir, task.integrity, task.autopilot.kind if task.autopilot else None, task.monitors)
        except JsbnavError as exc:
            yield seed, f"failed: {exc}", None, None, {}
            continue
        finally:
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
        yield seed, "completed", cols, autopilot, integrity


def _fly(task: Task, scenario: Scenario, run_dir: Path) -> dict[str, Any] | None:
    """One flight into ``run_dir``: JSBSim alone, or with the task's SITL autopilot (then its score,
    :func:`jsbnav.monitors.autopilot.score_autopilot`, read back from the run's telemetry log, and
    how far its faults dragged it, ``"drag"``: :func:`jsbnav.monitors.drag.score_drag`).
    A flight that did not complete is a :class:`JsbnavError` with the run's own error."""
    from ..runner import run_scenario

    if task.autopilot is None:
        run_scenario(scenario, run_dir, plot=False, warn=lambda line: None)
        return None
    ap = task.autopilot.on_this_worker()
    from ..monitors.autopilot import AUTOPILOT_COLUMNS, read_autopilot_telemetry, score_autopilot
    from ..monitors.drag import score_drag
    from ..monitors.monitoring import load_run
    from ..sitl import fly_ardupilot, fly_px4

    if ap.kind == "ardupilot":
        result = fly_ardupilot(scenario, run_dir, binary=ap.binary, defaults=ap.defaults, plot=False)
    else:
        result = fly_px4(scenario, run_dir, binary=ap.binary, plot=False)
    if result.summary.get("status") != "completed":
        raise JsbnavError(f"{ap.kind} flight {result.summary.get('status')}: {result.summary.get('error')}")
    run = load_run(run_dir, AUTOPILOT_COLUMNS)
    telemetry = read_autopilot_telemetry(run_dir / "telemetry.tlog", run.start_unix_s, ap.kind)
    result = score_autopilot(telemetry, run.columns, run.sample_period_s, task.grace_s, task.settle_s)
    result["drag"] = score_drag(run_dir, run.summary, run.start_unix_s, run.sample_period_s, telemetry)
    return result


def _roc_counts(truth: GroundTruth, time_s: np.ndarray, alarms: np.ndarray, grace_s: float, settle_s: float) -> dict[str, list[float]]:
    """Per threshold (alarms' last axis): failures detected, false alarms, the sums of the delays and of their squares."""
    detected, false_alarms, delay_sum, delay_sq = [], [], [], []
    which, sample = np.nonzero(alarms.T)  # by threshold, then by time: each threshold's alarms in one slice
    bounds = np.searchsorted(which, np.arange(alarms.shape[-1] + 1))
    for j in range(alarms.shape[-1]):
        s = score_truth(truth, time_s[sample[bounds[j]:bounds[j + 1]]], grace_s, settle_s)
        f = s["failures"]
        delays = [e["delay_s"] for e in f["per_episode"] if e["delay_s"] is not None]
        detected.append(f["detected"])
        false_alarms.append(s["false_alarms"])
        delay_sum.append(math.fsum(delays))
        delay_sq.append(math.fsum(d * d for d in delays))
    return {"detected": detected, "false_alarms": false_alarms, "delay_sum_s": delay_sum, "delay_sq_sum_s2": delay_sq}


def run_task(task: Task) -> list[RunOutcome]:
    """Fly (or simulate) the task's flights and score every monitor on each; runs in a worker."""
    started = time.perf_counter()
    period = task.scenario.ground_speed.sample_period_s
    flights = list(_flights(task))
    outcomes = []
    done = [(seed, cols) for seed, status, cols, _, _ in flights if cols is not None]
    residual = None
    if done and task.monitors:
        residual = np.column_stack([c[GROUND_SPEED.measured_column] - c[REFERENCE_SPEED.measured_column] for _, c in done])
    per_monitor, thresholds_used = {}, {}
    for spec in task.monitors:
        if residual is None:
            break
        default = spec.statistic_threshold(period)
        sweep = spec.sweep(period)
        thresholds = np.append(sweep, default)
        _, alarms = statistic_alarms(spec, residual, task.model, thresholds)  # (n, R, T + 1)
        per_monitor[spec.kind] = (alarms, sweep)
        thresholds_used[spec.kind] = default
    j = 0
    for seed, status, cols, autopilot, integrity in flights:
        outcome = RunOutcome(task.point, seed, status, integrity=integrity)
        outcomes.append(outcome)
        if cols is None:
            continue
        time_s = cols["time_s"]
        truth = GroundTruth.from_samples(time_s, cols["failure_indicator"], cols["variance_state"], period)
        outcome.flight_hours, outcome.samples = truth.flight_hours, int(time_s.size)
        for kind, (alarms, sweep) in per_monitor.items():
            a = alarms[:, j]
            times = time_s[a[:, -1]]
            outcome.alarms[kind] = times.tolist()
            outcome.thresholds[kind] = float(thresholds_used[kind])
            outcome.scores[kind] = score_truth(truth, times, task.grace_s, task.settle_s)
            outcome.roc[kind] = {"thresholds": sweep.tolist(), **_roc_counts(truth, time_s, a[:, :-1], task.grace_s, task.settle_s)}
        if autopilot is not None:
            for rule, result in autopilot["rules"].items():
                kind = f"{autopilot['autopilot']}:{rule}"
                outcome.scores[kind] = result
                outcome.alarms[kind] = result["alarm_times_s"]
            outcome.leaks = autopilot["leaks"]
            outcome.drag = autopilot["drag"]
        if task.keep_series:
            outcome.series = {"time_s": time_s.tolist(), "true_ground_speed_mps": cols["true_ground_speed_mps"].tolist()}
        j += 1
    for outcome in outcomes:
        outcome.wall_s = (time.perf_counter() - started) / len(outcomes)
    return outcomes


# -- running -----------------------------------------------------------------------------------

def _progress(total: int, quiet: bool):
    """The campaign's progress bar on stderr (a terminal only): flights done of all, the rate, the
    time left and, as they come, the failed flights (:func:`_done`)."""
    from tqdm import tqdm

    bar = tqdm(total=total, unit="flight", desc="campaign", file=sys.stderr, disable=quiet or not sys.stderr.isatty(),
               dynamic_ncols=True, leave=False)
    bar.failed = 0
    return bar


def _done(bar, outcomes: list[RunOutcome]) -> None:
    """A task's flights are done: on the progress bar, with how many of all failed so far."""
    failed = sum(o.status != "completed" for o in outcomes)
    if failed:
        bar.failed += failed
        bar.set_postfix_str(f"{bar.failed} failed", refresh=False)
    bar.update(len(outcomes))


class CampaignCut(JsbnavError):
    """The campaign could not go on (its Dask scheduler was lost): ``outcomes`` has every flight,
    those never flown marked so, for :func:`run_campaign` to write before it says why."""

    def __init__(self, message: str, outcomes: list[RunOutcome]):
        super().__init__(message)
        self.outcomes = outcomes


def execute(tasks: Sequence[Task], workers: int | None = None, scheduler: str | None = None,
            quiet: bool = False, journal=None, warn=None) -> list[RunOutcome]:
    """Run the tasks on a local process pool, or on the Dask cluster at ``scheduler``; outcomes in task order.

    With a ``journal`` (:class:`jsbnav.campaigns.journal.Journal`), the tasks it has done are read
    back instead of flown, and each task is kept in it the moment it ends. A pool worker that dies
    mid-flight (kill -9, the OOM killer) loses its own task's flights only: they are reported as
    lost (``warn``, and their status), every other task unfinished is flown on a new pool. A lost
    Dask scheduler is a :class:`CampaignCut` holding the flights done and the rest as not flown."""
    results: list[list[RunOutcome] | None] = [None] * len(tasks)
    if journal is not None:
        tasks = [dataclasses.replace(t, journal_dir=str(journal.path)) for t in tasks]
        for t in tasks:
            results[t.index] = journal.done(t)
    bar = _progress(sum(len(t.seeds) for t in tasks), quiet)
    bar.update(sum(len(t.seeds) for t in tasks if results[t.index] is not None))
    try:
        if scheduler is not None:
            lost = _on_dask(tasks, scheduler, results, bar, journal)
            if lost is not None:
                for t in tasks:
                    if results[t.index] is None:
                        results[t.index] = _failed(t, f"not flown: {lost}")
                raise CampaignCut(f"--scheduler {scheduler}: {lost}; "
                                  f"{sum(o.status == 'completed' for r in results for o in r)} flight(s) done",
                                  [o for r in results for o in r])
        else:
            _on_pool(tasks, workers, results, bar, journal, warn or (lambda line: None))
    finally:
        bar.close()
    return [o for r in results for o in r]


def _failed(task: Task, why: str) -> list[RunOutcome]:
    """The task's flights, each failed for ``why`` (their worker or the scheduler lost)."""
    return [RunOutcome(task.point, seed, f"failed: {why}") for seed in task.seeds]


def _running_marker(journal_dir: str, index: int) -> Path:
    return Path(journal_dir) / f"running-{index}"


def _on_pool(tasks, workers, results, bar, journal=None, warn=lambda line: None) -> None:
    from concurrent.futures.process import BrokenProcessPool

    pending = [t for t in tasks if results[t.index] is None]
    while pending:
        try:
            _on_one_pool(pending, workers, results, bar, journal)
            return
        except BrokenProcessPool:
            # Every worker has exited now (the pool joins them); a task's marker stays only when its
            # worker died without unwinding (SIGKILL): that task's flights are lost, no other's.
            for t in pending:
                if results[t.index] is None and t.journal_dir is not None and _running_marker(t.journal_dir, t.index).exists():
                    _running_marker(t.journal_dir, t.index).unlink()
                    results[t.index] = _failed(t, "lost: its campaign worker died mid-flight (killed); flown again by a resumed campaign")
                    warn(f"jsbnav campaign: a worker died mid-flight: seed(s) {', '.join(map(str, t.seeds))} of "
                         f"{_point_label(t.point)} lost; the other flights go on")
                    _done(bar, results[t.index])
            left = [t for t in pending if results[t.index] is None]
            if journal is None or len(left) == len(pending):  # nothing to tell the lost task from the others by
                raise JsbnavError("a campaign worker died mid-flight (killed?): the campaign's pool broke") from None
            pending = left


def _on_one_pool(tasks, workers, results, bar, journal) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    workers = workers or os.cpu_count() or 1
    # forkserver: workers fork from a clean server process that has imported jsbnav once (fast to
    # start), never from this one, whose threads (the progress bar's) a fork would not carry.
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["jsbnav.campaigns.campaign", "jsbnav.runner"])
    workers = min(workers, len(tasks))
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_pool_worker_start) as pool:
        # At most two tasks a worker submitted at a time (each has its next one queued): a million-flight
        # campaign is 15,625 tasks, and submitting them all first took half a minute before a flight.
        waiting = iter(tasks)
        futures = {}
        try:  # from the first submission on: a signal must stop the workers too
            for t in itertools.islice(waiting, 2 * workers):
                futures[pool.submit(_pool_task, t)] = t
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    t = futures.pop(future)
                    results[t.index] = future.result()
                    if journal is not None:
                        journal.record(t, results[t.index])
                    _done(bar, results[t.index])
                    following = next(waiting, None)
                    if following is not None:
                        futures[pool.submit(_pool_task, following)] = following
        except BrokenProcessPool:  # a worker died: the pool has stopped the others (_on_pool sorts it out)
            raise
        except BaseException:  # Ctrl-C, SIGTERM (main turns it into KeyboardInterrupt) or a failure
            # Stop the workers now: leaving the pool would wait for the flights they are on (a block of
            # model-only flights takes many seconds). The executor offers no public way before Python 3.14;
            # it then fails every pending future as a broken pool (cancelling them first would make its
            # manager thread trip over the cancelled ones).
            processes = list((getattr(pool, "_processes", None) or {}).values())
            for process in processes:
                process.terminate()
            for process in processes:  # gone before this process is (a worker still starting reads its state)
                process.join(timeout=10.0)  # a worker stops its SITL autopilot first (SIGKILL after a grace)
            raise


WORKER_INTERRUPTED = 130  # a pool worker stopped mid-flight ends with this status


def _worker_terminated(signum, frame):
    raise KeyboardInterrupt


def _pool_worker_start() -> None:
    """In each pool worker: SIGTERM (the campaign stopping its workers) unwinds as Ctrl-C does, so that
    a SITL autopilot the worker started is stopped by jsbnav.sitl's ``finally``, not orphaned. During
    the run itself the runner's own handler does this (the run ends as interrupted, its records
    kept); this covers the moments around it (an autopilot starting, a flight being scored)."""
    import signal

    signal.signal(signal.SIGTERM, _worker_terminated)


def _pool_task(task: Task) -> list[RunOutcome]:
    """:func:`run_task` in a pool worker; interrupted, the worker ends once the flight has unwound.
    While it runs, its marker in the journal says so: a worker that dies without unwinding (SIGKILL)
    leaves it, and the campaign knows which flights were lost (:func:`_on_pool`)."""
    marker = _running_marker(task.journal_dir, task.index) if task.journal_dir is not None else None
    if marker is not None:
        marker.write_text(f"{os.getpid()}\n")
    try:
        return run_task(task)
    except KeyboardInterrupt:
        if marker is not None:
            marker.unlink(missing_ok=True)
        os._exit(WORKER_INTERRUPTED)
    finally:
        if marker is not None:
            marker.unlink(missing_ok=True)


def _on_dask(tasks, scheduler, results, bar, journal=None) -> str | None:
    """The tasks not done yet on the Dask scheduler at ``scheduler``, into ``results`` (and the
    ``journal``). A worker lost mid-task (the scheduler gave up on the task: its ``allowed-failures``,
    3 by default, were used up) fails that task's flights only, saying which worker, and they are
    not journaled (a resumed campaign flies them again). Returns None, or why the campaign could not
    go on (the scheduler lost), leaving the tasks not done as None."""
    import logging

    try:
        from distributed import Client, KilledWorker, as_completed
        from distributed.client import FutureCancelledError
    except ImportError:
        raise JsbnavError("--scheduler needs Dask: pip install 'jsbnav[campaign]'") from None
    host, _, port = scheduler.removeprefix("tcp://").rpartition(":")
    try:  # a refused connection is said at once, not after the client's time-out
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5.0).close()
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise JsbnavError(f"--scheduler {scheduler}: cannot reach a Dask scheduler ({type(exc).__name__}: {exc})") from None
    # The client logs a lost scheduler as an error with its traceback, on stderr: what happened is
    # this function's to say, in one line.
    quiet_loggers = [logging.getLogger(name) for name in ("distributed.client", "distributed.batched", "distributed.core")]
    levels = [logger.level for logger in quiet_loggers]
    for logger in quiet_loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        tasks = [dataclasses.replace(t, journal_dir=None) for t in tasks if results[t.index] is None]  # the journal is here, not there
        futures = client.map(run_task, tasks, key=[f"jsbnav-task-{t.index}-{time.time_ns()}" for t in tasks])
        index = {f.key: t for f, t in zip(futures, tasks)}
        for future in as_completed(futures):
            t = index[future.key]
            try:
                results[t.index] = future.result()
            except KilledWorker as exc:
                results[t.index] = _failed(t, f"its worker was lost ({_killed_worker(exc)})")
            except FutureCancelledError:
                return "lost the Dask scheduler mid-campaign"
            else:
                if journal is not None:
                    journal.record(t, results[t.index])
            _done(bar, results[t.index])
        return None
    finally:
        client.close()
        for logger, level in zip(quiet_loggers, levels):
            logger.setLevel(level)


def _killed_worker(exc: Exception) -> str:
    """The worker that a :class:`distributed.KilledWorker` names, or its message."""
    last = getattr(exc, "last_worker", None)
    address = getattr(last, "address", None)
    return f"worker {address} died while flying it" if address else str(exc).splitlines()[0]


# -- aggregate ---------------------------------------------------------------------------------

def safe_name(text: str) -> str:
    """``text`` as a folder name."""
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in text)[:120] or "point"


def _point_label(point) -> str:
    return " ".join(f"{k}={v}" for k, v in point) or "all"


def _pooled(values: list[float]) -> dict[str, float | None]:
    v = sorted(values)
    return {"delay_mean_s": math.fsum(v) / len(v) if v else None,
            "delay_p95_s": nearest_rank(v, 0.95) if v else None,
            "delay_max_s": v[-1] if v else None}


def monitor_kinds(config: CampaignConfig) -> list[str]:
    """What a campaign scores, in the table's order: jsbnav's monitors, then the autopilot's rules (``AUTOPILOT:RULE``)."""
    from ..monitors.autopilot import RULES

    kinds = [m.kind for m in config.monitors]
    if config.autopilot is not None:
        kinds += [f"{config.autopilot.kind}:{rule}" for rule in RULES]
    return kinds


def faults_fingerprint(scenario_path: Path, point: tuple[tuple[str, Any], ...]) -> str:
    """A digest of what decides a grid point's faults: its error model ([sns], resolved: chains,
    schedules, jumps) and the receiver's rate. Two campaigns with the same digest and seeds put the
    same errors on every sample, whatever flies them (:func:`compare`)."""
    import hashlib
    import json

    resolved = load_scenario(scenario_path, dict(point)).resolved()
    # non-finite floats spelled as the run folder's JSON spells them ("inf"): the digest of earlier aggregates
    text = json.dumps(json_safe({"sns": resolved["sns"], "receiver_rate_hz": resolved["flight"]["receiver_rate_hz"]}), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def compare(folders: Sequence[Path], out_png: Path) -> list[dict[str, Any]]:
    """The detection figure (:func:`plot_detection`) of several campaigns' ``aggregate.json`` on one
    chart: one curve per autopilot and per jsbnav monitor. They must have flown the same faults (the
    same grid, seeds and :func:`faults_fingerprint` at every point), else a one-line error names the
    first difference. Returns the aggregates."""
    from .aggregate_file import match_points, read_aggregate

    summaries = [read_aggregate(folder) for folder in folders]
    first = summaries[0]
    for folder, other in zip(folders[1:], summaries[1:]):
        if other.get("grid") != first.get("grid"):
            raise JsbnavError(f"{folder}: its grid {other.get('grid')} is not {folders[0]}'s {first.get('grid')}: not the same faults")
    for same in match_points(folders, summaries):
        a = same[0]
        for folder, b in zip(folders[1:], same[1:]):
            if a.get("seeds") != b.get("seeds"):
                raise JsbnavError(f"{folder}: {b['label']}: seeds {b.get('seeds')}, {folders[0]} flew {a.get('seeds')}: not the same faults")
            if a.get("faults_sha256") is None or b.get("faults_sha256") is None:
                raise JsbnavError(f"{folder if b.get('faults_sha256') is None else folders[0]}: an aggregate without faults_sha256 "
                                  "(an older jsbnav's): cannot tell that the faults are the same; run the campaign again")
            if a["faults_sha256"] != b["faults_sha256"]:
                raise JsbnavError(f"{folder}: {b['label']}: its error model ([sns]) differs from {folders[0]}'s: not the same faults")
    out_png = Path(out_png)
    if out_png.is_dir():
        raise JsbnavError(f"--out {out_png}: a folder; give the figure's file name, e.g. {out_png / 'compare.png'}")
    try:
        out_png.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise JsbnavError(f"--out {out_png}: cannot make its folder: {exc.strerror}") from None
    plot_detection(Path(out_png), summaries)
    return summaries


def _pooled_leaks(runs: list[RunOutcome]) -> dict[str, Any]:
    """The autopilot's leaks pooled over a point's flights: means over the failures with a figure."""
    rows = [r for o in runs for r in o.leaks if r["leak_mean_mps"] is not None]
    if not rows:
        return {"failures": 0, "fault_mean_mps": None, "leak_mean_mps": None, "leak_max_mps": None, "leak_fraction_mean": None}
    fractions = [r["leak_fraction"] for r in rows if r["leak_fraction"] is not None]
    return {"failures": len(rows),
            "fault_mean_mps": math.fsum(r["fault_mps"] for r in rows) / len(rows),
            "leak_mean_mps": math.fsum(r["leak_mean_mps"] for r in rows) / len(rows),
            "leak_max_mps": max(r["leak_max_mps"] for r in rows),
            "leak_fraction_mean": math.fsum(fractions) / len(fractions) if fractions else None}


def _pooled_drag(runs: list[RunOutcome]) -> dict[str, Any]:
    """How far the faults dragged the autopilot, pooled over a point's fault windows
    (:func:`jsbnav.monitors.drag.drag_effects`): the share noticed, and means and largest of the
    figures that every window has."""
    rows = [r for o in runs for r in o.drag]
    out: dict[str, Any] = {"windows": len(rows), "noticed": sum(r["noticed"] for r in rows),
                           "noticed_in_window": sum(r["alarm_in_window"] for r in rows),
                           "noticed_by": sorted({r["noticed_by"] for r in rows if r["noticed_by"] is not None})}
    for name in DRAG_FIGURES:
        values = [r[name] for r in rows if r.get(name) is not None]
        out[f"{name}_mean"] = math.fsum(values) / len(values) if values else None
        out[f"{name}_max"] = max(values) if values else None
    return out


DRAG_FIGURES = ("onset_to_alarm_s", "estimate_error_at_alarm_m", "estimate_error_at_end_m", "estimate_error_max_m",
                "fix_offset_at_end_m", "cross_track_before_m", "cross_track_max_m", "cross_track_after_max_m",
                "cross_track_shift_max_m", "js_at_alarm_db", "receiver_fix_lost_s")
"""The per-window figures of :mod:`jsbnav.monitors.drag` that a campaign's table and aggregate carry."""


def aggregate(outcomes: Sequence[RunOutcome], config: CampaignConfig) -> dict[str, Any]:
    """Pooled figures per grid point and monitor, their ROC curves and their operating points at
    the campaign's false-alarm rate; every sum taken in the table's order (deterministic). With an
    autopilot, its rules are monitors without a threshold sweep (no ROC), with the time it took
    to accept the GNSS again (``recovery_*``), and the point has the autopilot's pooled ``leak``."""
    grouped: dict[tuple, tuple[tuple, list[RunOutcome]]] = {}  # by the point's identity: a value may be a list (unhashable)
    for o in outcomes:
        grouped.setdefault(tuple((k, _grid_identity(v)) for k, v in o.point), (o.point, []))[1].append(o)
    out = {"scenario": str(config.scenario_path), "runs_per_point": config.runs, "model_only": config.model_only,
           "grace_s": config.grace_s, "settle_s": config.settle_s, "far_per_hour": config.far_per_hour,
           "autopilot": config.autopilot.kind if config.autopilot is not None else None,
           "grid": {k: list(v) for k, v in config.grid}, "points": []}
    for point, runs in grouped.values():
        ok = [o for o in runs if o.status == "completed"]
        hours = math.fsum(o.flight_hours for o in ok)
        entry = {"point": {k: v for k, v in point}, "label": _point_label(point), "runs": len(runs),
                 "seeds": [o.seed for o in runs], "faults_sha256": faults_fingerprint(config.scenario_path, point),
                 "failed_runs": [{"seed": o.seed, "error": o.status} for o in runs if o.status != "completed"],
                 "flight_hours": hours, "monitors": {}}
        for k in monitor_kinds(config):
            scores = [o.scores[k] for o in ok]
            episodes = sum(s["failures"]["episodes"] for s in scores)
            detected = sum(s["failures"]["detected"] for s in scores)
            false_alarms = sum(s["false_alarms"] for s in scores)
            delays = [e["delay_s"] for s in scores for e in s["failures"]["per_episode"] if e["delay_s"] is not None]
            var_eps = sum(v["episodes"] for s in scores for v in s["variance_states"].values())
            var_det = sum(v["detected"] for s in scores for v in s["variance_states"].values())
            swept = bool(ok) and k in ok[0].roc
            roc = _roc(ok, k, episodes, hours) if swept else []
            entry["monitors"][k] = {
                "threshold": ok[0].thresholds[k] if swept else None,
                "episodes": episodes, "detected": detected, "missed": episodes - detected,
                "detection_probability": detected / episodes if episodes else None,
                "false_alarms": false_alarms, "false_alarms_per_flight_hour": false_alarms / hours if hours else None,
                **_pooled(delays),
                "variance_episodes": var_eps, "variance_detected": var_det,
                "roc": roc,
                "at_false_alarm_rate": _operating_point(roc, config.far_per_hour) if swept else None,
            }
            if ":" in k:  # an autopilot's rule: how long it kept rejecting after each failure
                recovery = sorted(e["recovery_s"] for s in scores for e in s["failures"]["per_episode"]
                                  if e.get("recovery_s") is not None)
                entry["monitors"][k].update(
                    recovery_mean_s=math.fsum(recovery) / len(recovery) if recovery else None,
                    recovery_max_s=recovery[-1] if recovery else None)
        if config.autopilot is not None:
            entry["leak"] = _pooled_leaks(ok)
            entry["drag"] = _pooled_drag(ok)
        if config.integrity is not None:
            from .integrity import pooled_point

            entry["integrity"] = pooled_point(ok, config.integrity)
        out["points"].append(entry)
    return out


def _roc(runs: list[RunOutcome], kind: str, episodes: int, hours: float) -> list[dict[str, Any]]:
    if not runs:
        return []
    thresholds = runs[0].roc[kind]["thresholds"]
    rows = []
    for j, h in enumerate(thresholds):
        det = sum(o.roc[kind]["detected"][j] for o in runs)
        fa = sum(o.roc[kind]["false_alarms"][j] for o in runs)
        delay = math.fsum(o.roc[kind]["delay_sum_s"][j] for o in runs)
        square = math.fsum(o.roc[kind]["delay_sq_sum_s2"][j] for o in runs)
        mean = delay / det if det else None
        rows.append({"threshold": h, "detected": det, "false_alarms": fa,
                     "detection_probability": det / episodes if episodes else None,
                     "false_alarms_per_flight_hour": fa / hours if hours else None,
                     "delay_mean_s": mean,
                     "delay_std_s": math.sqrt(max(0.0, square / det - mean * mean) * det / (det - 1)) if det > 1 else None})
    return rows


def _operating_point(roc: list[dict[str, Any]], far: float) -> dict[str, Any] | None:
    """The sweep's most sensitive threshold whose false-alarm rate is at most ``far`` per hour."""
    fits = [r for r in roc if r["false_alarms_per_flight_hour"] is not None and r["false_alarms_per_flight_hour"] <= far]
    if not fits:
        return None
    return max(fits, key=lambda r: (r["detected"], -r["false_alarms"], -r["threshold"]))


# -- outputs -----------------------------------------------------------------------------------

TABLE_COLUMNS = ("point", "seed", "monitor", "status", "samples", "flight_hours", "alarms", "episodes", "detected", "missed",
                 "delay_mean_s", "delay_max_s", "time_to_alarm_mean_s", "false_alarms", "false_alarms_per_flight_hour",
                 "alarms_before_first_failure", "variance_episodes", "variance_detected",
                 # an autopilot's rules only: how long it kept rejecting after the failures ended, and its leak
                 "recovery_mean_s", "fault_mean_mps", "leak_mean_mps", "leak_fraction",
                 # ... and how far the fault dragged it (jsbnav.monitors.drag; the first fault window's): the
                 # rule that noticed first, this rule's alarm, the estimate's and the fix's errors, the cross-track
                 "noticed_by", "onset_to_alarm_s", "estimate_error_at_alarm_m", "estimate_error_at_end_m", "fix_offset_at_end_m",
                 "cross_track_max_m", "cross_track_after_max_m", "cross_track_shift_max_m")


def _mean(values: list[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def table_rows(outcomes: Sequence[RunOutcome], kinds: Sequence[str]) -> list[dict[str, Any]]:
    """One row per flight and monitor (``kinds``: :func:`monitor_kinds`)."""
    rows = []
    for o in outcomes:
        for kind in kinds:
            s = o.scores.get(kind)
            row = {"point": _point_label(o.point), "seed": o.seed, "monitor": kind, "status": o.status,
                   "samples": o.samples, "flight_hours": o.flight_hours}
            if s is not None:
                f = s["failures"]
                row.update(alarms=s["alarms"], episodes=f["episodes"], detected=f["detected"], missed=f["missed"],
                           delay_mean_s=f["delay_mean_s"], delay_max_s=f["delay_max_s"],
                           time_to_alarm_mean_s=f["time_to_alarm_mean_s"], false_alarms=s["false_alarms"],
                           false_alarms_per_flight_hour=s["false_alarms_per_flight_hour"],
                           alarms_before_first_failure=s["alarms_before_first_failure"],
                           variance_episodes=sum(v["episodes"] for v in s["variance_states"].values()),
                           variance_detected=sum(v["detected"] for v in s["variance_states"].values()))
                if ":" in kind:
                    leaks = [r for r in o.leaks if r["leak_mean_mps"] is not None]
                    row.update(recovery_mean_s=_mean([e["recovery_s"] for e in f["per_episode"] if e.get("recovery_s") is not None]),
                               fault_mean_mps=_mean([r["fault_mps"] for r in leaks]),
                               leak_mean_mps=_mean([r["leak_mean_mps"] for r in leaks]),
                               leak_fraction=_mean([r["leak_fraction"] for r in leaks if r["leak_fraction"] is not None]))
                    if o.drag:
                        rule, d = kind.split(":", 1)[1], o.drag[0]
                        when = d["first_alarm_by_rule_s"][rule]
                        row.update(noticed_by=d["noticed_by"], onset_to_alarm_s=when - d["onset_s"] if when is not None else None,
                                   estimate_error_at_alarm_m=d["estimate_error_at_alarm_by_rule_m"][rule],
                                   **{k: d[k] for k in ("estimate_error_at_end_m", "fix_offset_at_end_m", "cross_track_max_m",
                                                        "cross_track_after_max_m", "cross_track_shift_max_m")})
            rows.append(row)
    return rows


def write_outputs(out_dir: Path, outcomes: Sequence[RunOutcome], summary: dict[str, Any], config: CampaignConfig) -> dict[str, Path]:
    """campaign.csv, aggregate.json, roc-MONITOR.png per jsbnav monitor and, over a numeric grid key
    (the fault's size), detection.png (:func:`plot_detection`) in ``out_dir``."""
    import csv

    from ..records.summary import write_json

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        table = out_dir / "campaign.csv"
        with (out_dir / "campaign.csv.tmp").open("w", newline="", encoding="utf-8") as fh:  # renamed over: a reader sees a whole table
            w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS, lineterminator="\n")
            w.writeheader()
            for row in table_rows(outcomes, monitor_kinds(config)):
                # float() first: numpy's floats are floats whose repr (numpy 2) is np.float64(...), not a number
                w.writerow({k: ("" if v is None else repr(float(v)) if isinstance(v, float) else v) for k, v in row.items()})
        os.replace(out_dir / "campaign.csv.tmp", table)
        files = {"table": table, "aggregate": out_dir / "aggregate.json"}
        if config.integrity is not None:  # before the summary is written: each figure names its diagram
            from .integrity import stanford_files

            files.update(stanford_files(out_dir, outcomes, summary, config.integrity,
                                        lambda i, p: f"{i:03d}-{safe_name(p['label'])}"))
        write_json(files["aggregate"], summary)
    except OSError as exc:
        raise JsbnavError(f"{out_dir}: cannot write the campaign's results: {exc.strerror}") from None
    for spec in config.monitors:
        files[f"roc_{spec.kind}"] = out_dir / f"roc-{spec.kind}.png"
        plot_roc(files[f"roc_{spec.kind}"], spec.kind, summary)
    if fault_axis(summary) is not None and (config.monitors or config.autopilot is not None):
        files["detection"] = out_dir / "detection.png"
        plot_detection(files["detection"], [summary])
    return files


def fault_axis(summary: dict[str, Any]) -> str | None:
    """The grid key a detection figure puts on its x axis: the first whose values are all finite numbers
    (a fault's size: its jump, its duration, a variance state), preferring one that ends in
    ``jump_mps``; None when the grid has none."""
    numeric = [k for k, values in summary.get("grid", {}).items()
               if values and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)]
    jumps = [k for k in numeric if k.endswith("jump_mps")]
    return (jumps or numeric or [None])[0]


DETECTION_RULE = "any"  # the autopilot rule a detection figure shows: it noticed, by any of its rules


def detection_curves(summaries: Sequence[dict[str, Any]]) -> tuple[str, list[dict[str, Any]]]:
    """The curves of :func:`plot_detection`: per campaign, its autopilot's :data:`DETECTION_RULE` and
    every jsbnav monitor (of the first campaign only when several fly the same faults: they see
    the same residual), each over the fault axis and the other grid keys' values."""
    key = fault_axis(summaries[0])
    if key is None:
        raise JsbnavError(f"{summaries[0]['scenario']}: the campaign's grid has no numeric key to draw against (e.g. --grid "
                          "sns.ground_speed.scheduled_failure.0.jump_mps=0.5,1,2,5,10)")
    curves: dict[tuple[str, str], dict[str, Any]] = {}
    for n, summary in enumerate(summaries):
        if fault_axis(summary) != key:
            raise JsbnavError(f"{summary['scenario']}: its grid has no {key}: compare campaigns over the same fault grid")
        for entry in summary["points"]:
            rest = " ".join(f"{k}={v}" for k, v in entry["point"].items() if k != key)
            x = entry["point"][key]
            for kind, m in entry["monitors"].items():
                is_rule = ":" in kind
                if (is_rule and not kind.endswith(f":{DETECTION_RULE}")) or (not is_rule and n > 0):
                    continue
                name = kind.split(":")[0] if is_rule else f"jsbnav {kind}"
                c = curves.setdefault((name, rest), {"name": name, "rest": rest, "x": [], "detection": [], "leak": []})
                c["x"].append(x)
                c["detection"].append(m["detection_probability"])
                c["leak"].append(entry["leak"]["leak_fraction_mean"] if is_rule and "leak" in entry else None)
    for c in curves.values():
        order = sorted(range(len(c["x"])), key=lambda i: c["x"][i])
        for field_name in ("x", "detection", "leak"):
            c[field_name] = [c[field_name][i] for i in order]
    return key, list(curves.values())


def plot_detection(path: Path, summaries: Sequence[dict[str, Any]]) -> None:
    """Detection probability, and the autopilots' leak fraction, against the fault's size: one
    curve per autopilot and per jsbnav monitor, on the same faults (``summaries``: the aggregates of
    one or more campaigns over the same grid)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, curves = detection_curves(summaries)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
    try:
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for n, c in enumerate(curves):  # one colour per curve in both panels
            label = c["name"] + (f" ({c['rest']})" if c["rest"] else "")
            style = {"color": colors[n % len(colors)], "lw": 1.4, "label": label}
            pts = [(x, y) for x, y in zip(c["x"], c["detection"]) if y is not None]
            if pts:
                top.plot(*zip(*pts), marker="o", **style)
            pts = [(x, y) for x, y in zip(c["x"], c["leak"]) if y is not None]
            if pts:
                bottom.plot(*zip(*pts), marker="s", **style)
        xs = [x for c in curves for x in c["x"]]
        if xs and min(xs) > 0 and max(xs) >= 10 * min(xs):  # 0.5 to 10 m/s: each size its room
            bottom.set_xscale("log")
            bottom.set_xticks(sorted(set(xs)), [f"{x:g}" for x in sorted(set(xs))])
        top.set_ylabel("detection probability (failures)")
        top.set_ylim(-0.03, 1.03)
        top.grid(alpha=0.3)
        if top.get_legend_handles_labels()[0]:  # no curve has a detection point (matplotlib warns of an empty legend)
            top.legend(fontsize=8, loc="lower right")
        names = ", ".join(sorted({Path(s["scenario"]).name for s in summaries}))
        runs = summaries[0]["runs_per_point"]
        top.set_title(f"Who notices the GNSS fault ({names}; {runs} seed(s) a point)\n"
                      f"autopilots: their estimator rejected or flagged the GNSS (rule '{DETECTION_RULE}'); "
                      "jsbnav's monitors at their thresholds", fontsize=10)
        bottom.axhline(1.0, color="grey", lw=0.8, ls="--")
        bottom.axhline(0.0, color="grey", lw=0.8)
        bottom.set_ylabel("leak: estimate's error / fault")
        bottom.set_xlabel("jump of the GNSS ground-speed mean (m/s)  [" + key + "]" if key.endswith("jump_mps") else key)
        bottom.grid(alpha=0.3)
        if any(y is not None for c in curves for y in c["leak"]):
            bottom.legend(fontsize=8, loc="best")
        else:
            bottom.text(0.5, 0.5, "no autopilot in these campaigns: no estimate to leak into", ha="center",
                        transform=bottom.transAxes, color="grey")
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def plot_roc(path: Path, kind: str, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    try:
        for entry in summary["points"]:
            roc = [r for r in entry["monitors"][kind]["roc"] if r["detection_probability"] is not None]
            if not roc:
                continue
            ax.plot([r["false_alarms_per_flight_hour"] for r in roc], [r["detection_probability"] for r in roc],
                    marker=".", lw=1.2, label=entry["label"])
        ax.axvline(summary["far_per_hour"], color="grey", lw=0.8, ls="--", label=f"{summary['far_per_hour']:g} false alarms / h")
        ax.set_xscale("symlog", linthresh=0.1)  # linear near 0: a rate of 0 has a place
        ax.set_xlim(left=0.0)
        ax.set_xlabel("false alarms per flight hour")
        ax.set_ylabel("detection probability (failures, lambda = 1)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"ROC of the {kind} monitor over its threshold ({Path(summary['scenario']).name})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def run_campaign(config: CampaignConfig, out_dir: Path, *, workers: int | None = None, scheduler: str | None = None,
                 quiet: bool = False) -> tuple[dict[str, Any], dict[str, Path], list[RunOutcome]]:
    from .journal import Journal

    tasks = plan(config)
    journal = Journal(out_dir)  # a campaign into this folder before: its tasks done are not flown again
    try:
        outcomes = execute(tasks, workers, scheduler, quiet, journal=journal, warn=lambda line: print(line, file=sys.stderr))
    except CampaignCut as cut:  # the flights done are kept, in a whole table, before the campaign says why it stopped
        summary = aggregate(cut.outcomes, config)
        files = write_outputs(out_dir, cut.outcomes, summary, config)
        raise JsbnavError(f"{cut}: they are in {files['table']}") from None
    if journal.resumed and not quiet:
        print(f"jsbnav campaign: resumed in {out_dir}: {journal.resumed} of {len(tasks)} task(s) done before, not flown again",
              file=sys.stderr)
    summary = aggregate(outcomes, config)
    return summary, write_outputs(out_dir, outcomes, summary, config), outcomes
