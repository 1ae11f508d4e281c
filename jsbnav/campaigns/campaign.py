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

from ..errors import ConfigError, JsbnavError, ScenarioError
from ..monitors.detectors import MonitorSpec, ResidualModel, statistic_alarms
from ..monitors.score import GroundTruth, score_truth
from ..records.summary import nearest_rank
from ..scenario import Scenario, load_scenario
from ..sns.channels import GROUND_SPEED, REFERENCE_SPEED

__all__ = ["CampaignConfig", "Task", "RunOutcome", "parse_grid", "plan", "run_task", "run_campaign", "aggregate", "safe_name",
           "write_outputs", "TABLE_COLUMNS", "DEFAULT_TRUE_SPEED_MPS"]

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
            raise JsbnavError(f"--grid {item!r}: expected KEY=V1,V2,... e.g. sns.ground_speed.failure.jump_std_mps=0.5,1,2")
        if any(k == key for k, _ in grid):
            raise JsbnavError(f"--grid {key}: given twice")
        parsed = tuple(_value(v) for v in _split_values(values))
        if any(v == "" for v in parsed):
            raise JsbnavError(f"--grid {item!r}: an empty value")
        grid.append((key, parsed))
    return tuple(grid)


def expected_samples(scenario: Scenario) -> int:
    """The samples a flight of the scenario gives when JSBSim flies it to its end (as Flight counts them)."""
    from ..sim.flight import expected_samples as flight_samples
    from ..sim.flight import read_script

    return flight_samples(read_script(scenario.flight.script).end_s, scenario.flight.duration_s, scenario.flight.receiver_rate_hz)


def _recorded_speed(path: Path) -> tuple[float, ...]:
    from ..records.table import read_samples

    table = Path(path) / "samples.csv" if Path(path).is_dir() else Path(path)
    if not table.is_file():
        raise JsbnavError(f"{path}: no samples table to take the true speed from")
    try:
        speed = read_samples(table)["true_ground_speed_mps"]
    except (KeyError, ValueError, UnicodeDecodeError):
        raise JsbnavError(f"{table}: not a jsbnav samples table (no true_ground_speed_mps column)") from None
    if not speed:
        raise JsbnavError(f"{table}: has no samples")
    return tuple(speed)


def _design_model(scenario: Scenario, config: CampaignConfig, label: str) -> ResidualModel:
    from ..monitors.monitoring import model_for

    return model_for(scenario.ground_speed, scenario.sns.get(REFERENCE_SPEED.name), kinds=[m.kind for m in config.monitors],
                     label=label, **dict(config.design))


def plan(config: CampaignConfig) -> list[Task]:
    """Every task of the campaign, validated here (a bad grid value fails before anything runs)."""
    base = load_scenario(config.scenario_path)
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
            raise JsbnavError(f"--grid {given}: {exc}") from None
        if scenario.hil is not None:
            raise JsbnavError(f"{label}a campaign flies without outside controllers, but the scenario has a [hil] table "
                              "(it would wait for a HIL autopilot on every flight)")
        # Campaign flights stream nothing and log nothing: the table and the monitors are the output.
        scenario = dataclasses.replace(scenario, mavlink=dataclasses.replace(scenario.mavlink, outputs=(), tlog=False))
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
                              config.true_speed_mps, recorded, config.grace_s, config.settle_s, keep))
    return tasks


# -- one task (runs in a worker) -----------------------------------------------------------------

def _flights(task: Task) -> Iterable[tuple[int, str, dict[str, np.ndarray] | None]]:
    """(seed, status, columns) per flight: time_s, true and measured speeds, failure, variance state."""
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
            yield seed, "completed", cols
        return
    from ..records.table import read_samples
    from ..runner import run_scenario

    for seed in task.seeds:
        scenario = task.scenario.with_seed(seed)
        if task.keep_dir is not None:
            run_dir, scratch = Path(task.keep_dir) / f"seed{seed}", None
        else:
            scratch = tempfile.mkdtemp(prefix="jsbnav-campaign-")
            run_dir = Path(scratch) / "run"
        try:
            run_scenario(scenario, run_dir, plot=False, warn=lambda line: None)
            cols = read_samples(run_dir / "samples.csv")
        except JsbnavError as exc:
            yield seed, f"failed: {exc}", None
            continue
        finally:
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
        yield seed, "completed", {name: np.array(cols[name]) for name in (
            "time_s", "true_ground_speed_mps", GROUND_SPEED.measured_column, REFERENCE_SPEED.measured_column,
            "failure_indicator", "variance_state") if name in cols}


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
    done = [(seed, cols) for seed, status, cols in flights if cols is not None]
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
    for seed, status, cols in flights:
        outcome = RunOutcome(task.point, seed, status)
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
        if task.keep_series:
            outcome.series = {"time_s": time_s.tolist(), "true_ground_speed_mps": cols["true_ground_speed_mps"].tolist()}
        j += 1
    for outcome in outcomes:
        outcome.wall_s = (time.perf_counter() - started) / len(outcomes)
    return outcomes


# -- running -----------------------------------------------------------------------------------

def _progress(total: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", desc="campaign", file=sys.stderr, disable=quiet or not sys.stderr.isatty(),
                dynamic_ncols=True, leave=False)


def execute(tasks: Sequence[Task], workers: int | None = None, scheduler: str | None = None,
            quiet: bool = False) -> list[RunOutcome]:
    """Run the tasks on a local process pool, or on the Dask cluster at ``scheduler``; outcomes in task order."""
    results: list[list[RunOutcome] | None] = [None] * len(tasks)
    bar = _progress(sum(len(t.seeds) for t in tasks), quiet)
    try:
        if scheduler is not None:
            _on_dask(tasks, scheduler, results, bar)
        else:
            _on_pool(tasks, workers, results, bar)
    finally:
        bar.close()
    return [o for r in results for o in r]


def _on_pool(tasks, workers, results, bar) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    workers = workers or os.cpu_count() or 1
    # forkserver: workers fork from a clean server process that has imported jsbnav once (fast to
    # start), never from this one, whose threads (the progress bar's) a fork would not carry.
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["jsbnav.campaigns.campaign", "jsbnav.runner"])
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
        futures = {}
        try:  # from the first submission on: a signal while thousands are submitted must cancel them too
            for t in tasks:
                futures[pool.submit(run_task, t)] = t.index
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update(len(tasks[futures[future]].seeds))
        except BaseException:  # Ctrl-C, SIGTERM (main turns it into KeyboardInterrupt) or a failure
            # Stop the workers now: leaving the pool would wait for the flights they are on (a block of
            # model-only flights takes many seconds). The executor offers no public way before Python 3.14;
            # it then fails every pending future as a broken pool (cancelling them first would make its
            # manager thread trip over the cancelled ones).
            processes = list((getattr(pool, "_processes", None) or {}).values())
            for process in processes:
                process.terminate()
            for process in processes:  # gone before this process is (a worker still starting reads its state)
                process.join(timeout=5.0)
            raise


def _on_dask(tasks, scheduler, results, bar) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise JsbnavError("--scheduler needs Dask: pip install 'jsbnav[campaign]'") from None
    host, _, port = scheduler.removeprefix("tcp://").rpartition(":")
    try:  # a refused connection is said at once, not after the client's time-out
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5.0).close()
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise JsbnavError(f"--scheduler {scheduler}: cannot reach a Dask scheduler ({type(exc).__name__}: {exc})") from None
    try:
        futures = client.map(run_task, tasks, key=[f"jsbnav-task-{t.index}-{time.time_ns()}" for t in tasks])
        index = {f.key: t.index for f, t in zip(futures, tasks)}
        for future in as_completed(futures):
            results[index[future.key]] = future.result()
            bar.update(len(tasks[index[future.key]].seeds))
    finally:
        client.close()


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


def aggregate(outcomes: Sequence[RunOutcome], config: CampaignConfig) -> dict[str, Any]:
    """Pooled figures per grid point and monitor, their ROC curves and their operating points at
    the campaign's false-alarm rate; every sum taken in the table's order (deterministic)."""
    points: dict[tuple, list[RunOutcome]] = {}
    for o in outcomes:
        points.setdefault(o.point, []).append(o)
    out = {"scenario": str(config.scenario_path), "runs_per_point": config.runs, "model_only": config.model_only,
           "grace_s": config.grace_s, "settle_s": config.settle_s, "far_per_hour": config.far_per_hour, "points": []}
    for point, runs in points.items():
        ok = [o for o in runs if o.status == "completed"]
        hours = math.fsum(o.flight_hours for o in ok)
        entry = {"point": {k: v for k, v in point}, "label": _point_label(point), "runs": len(runs),
                 "failed_runs": [{"seed": o.seed, "error": o.status} for o in runs if o.status != "completed"],
                 "flight_hours": hours, "monitors": {}}
        for spec in config.monitors:
            k = spec.kind
            scores = [o.scores[k] for o in ok]
            episodes = sum(s["failures"]["episodes"] for s in scores)
            detected = sum(s["failures"]["detected"] for s in scores)
            false_alarms = sum(s["false_alarms"] for s in scores)
            delays = [e["delay_s"] for s in scores for e in s["failures"]["per_episode"] if e["delay_s"] is not None]
            var_eps = sum(v["episodes"] for s in scores for v in s["variance_states"].values())
            var_det = sum(v["detected"] for s in scores for v in s["variance_states"].values())
            roc = _roc(ok, k, episodes, hours)
            entry["monitors"][k] = {
                "threshold": ok[0].thresholds[k] if ok else None,
                "episodes": episodes, "detected": detected, "missed": episodes - detected,
                "detection_probability": detected / episodes if episodes else None,
                "false_alarms": false_alarms, "false_alarms_per_flight_hour": false_alarms / hours if hours else None,
                **_pooled(delays),
                "variance_episodes": var_eps, "variance_detected": var_det,
                "roc": roc,
                "at_false_alarm_rate": _operating_point(roc, config.far_per_hour),
            }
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
                 "alarms_before_first_failure", "variance_episodes", "variance_detected")


def table_rows(outcomes: Sequence[RunOutcome], monitors: Sequence[MonitorSpec]) -> list[dict[str, Any]]:
    rows = []
    for o in outcomes:
        for spec in monitors:
            s = o.scores.get(spec.kind)
            row = {"point": _point_label(o.point), "seed": o.seed, "monitor": spec.kind, "status": o.status,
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
            rows.append(row)
    return rows


def write_outputs(out_dir: Path, outcomes: Sequence[RunOutcome], summary: dict[str, Any], config: CampaignConfig) -> dict[str, Path]:
    """campaign.csv, aggregate.json and roc-MONITOR.png in ``out_dir``."""
    import csv

    from ..records.summary import write_json

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        table = out_dir / "campaign.csv"
        with table.open("w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS, lineterminator="\n")
            w.writeheader()
            for row in table_rows(outcomes, config.monitors):
                # float() first: numpy's floats are floats whose repr (numpy 2) is np.float64(...), not a number
                w.writerow({k: ("" if v is None else repr(float(v)) if isinstance(v, float) else v) for k, v in row.items()})
        files = {"table": table, "aggregate": out_dir / "aggregate.json"}
        write_json(files["aggregate"], summary)
    except OSError as exc:
        raise JsbnavError(f"{out_dir}: cannot write the campaign's results: {exc.strerror}") from None
    for spec in config.monitors:
        files[f"roc_{spec.kind}"] = out_dir / f"roc-{spec.kind}.png"
        plot_roc(files[f"roc_{spec.kind}"], spec.kind, summary)
    return files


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
    tasks = plan(config)
    outcomes = execute(tasks, workers, scheduler, quiet)
    summary = aggregate(outcomes, config)
    return summary, write_outputs(out_dir, outcomes, summary, config), outcomes
