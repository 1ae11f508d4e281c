"""The run folder's records: the samples table (CSV) and the summary (JSON).

The samples table has one row per receiver sample; its columns are :data:`SAMPLE_COLUMNS`
(documented in README.md, "Output columns"). Floats are written with Python's ``repr``, the
shortest text that reads back to the same double, so a table is exact and the same run gives the
same bytes. Rows are written as they come: an interrupted or failed run keeps every row it had.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from .flight import TruthSample
from .model import ErrorSample

__all__ = ["SAMPLE_COLUMNS", "SamplesWriter", "RunStats", "write_json", "read_samples"]

# (name, is_integer): the order of the columns in samples.csv.
SAMPLE_COLUMNS: tuple[tuple[str, bool], ...] = (
    ("time_s", False),
    ("true_ground_speed_mps", False),
    ("measured_ground_speed_mps", False),
    ("error_mps", False),
    ("failure_indicator", True),
    ("mean_jump_mps", False),
    ("variance_state", True),
    ("variance_m2ps2", False),
    ("fluctuation_mps", False),
    ("failure_scheduled", True),
    ("variance_scheduled", True),
    ("true_v_north_mps", False),
    ("true_v_east_mps", False),
    ("true_v_down_mps", False),
    ("true_course_deg", False),
    ("true_latitude_deg", False),
    ("true_longitude_deg", False),
    ("true_altitude_m", False),
    ("true_altitude_msl_m", False),
)

_ROW_FORMAT = ",".join("%d" if is_int else "%r" for _, is_int in SAMPLE_COLUMNS) + "\n"


class SamplesWriter:
    """Appends rows to samples.csv; ``close()`` flushes, and is safe to call twice."""

    def __init__(self, path: Path):
        self.path = path
        self._fh: TextIO | None = path.open("w", encoding="ascii", newline="\n", buffering=1 << 20)
        self._fh.write(",".join(name for name, _ in SAMPLE_COLUMNS) + "\n")
        self.rows = 0

    def write(self, truth: TruthSample, error: ErrorSample, measured_mps: float) -> None:
        self._fh.write(
            _ROW_FORMAT
            % (
                truth.time_s,
                truth.ground_speed_mps,
                measured_mps,
                error.error,
                error.failure_indicator,
                error.mean_jump,
                error.variance_state,
                error.variance,
                error.fluctuation,
                error.failure_scheduled,
                error.variance_scheduled,
                truth.v_north_mps,
                truth.v_east_mps,
                truth.v_down_mps,
                truth.course_deg,
                truth.latitude_deg,
                truth.longitude_deg,
                truth.altitude_m,
                truth.altitude_msl_m,
            )
        )
        self.rows += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


@dataclass
class RunStats:
    """Ground-truth statistics gathered sample by sample, and the series the plot needs."""

    sample_period_s: float
    n_states: int
    samples: int = 0
    failures: int = 0  # onsets of lambda = 1 (a failure present at t = 0 counts)
    failed_samples: int = 0
    scheduled_failure_samples: int = 0
    state_samples: list[int] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    true_mps: list[float] = field(default_factory=list)
    measured_mps: list[float] = field(default_factory=list)
    failure: list[int] = field(default_factory=list)
    state: list[int] = field(default_factory=list)
    _last_failure: int = 0

    def __post_init__(self):
        self.state_samples = [0] * self.n_states

    def add(self, truth: TruthSample, error: ErrorSample, measured_mps: float) -> None:
        lam = error.failure_indicator
        if lam and not self._last_failure:
            self.failures += 1
        self._last_failure = lam
        self.failed_samples += lam
        self.scheduled_failure_samples += error.failure_scheduled
        self.state_samples[error.variance_state] += 1
        self.samples += 1
        self.time_s.append(truth.time_s)
        self.true_mps.append(truth.ground_speed_mps)
        self.measured_mps.append(measured_mps)
        self.failure.append(lam)
        self.state.append(error.variance_state)

    def summary(self, variance_states: Sequence[float]) -> dict[str, Any]:
        n = max(self.samples, 1)
        return {
            "samples": self.samples,
            "simulated_s": (self.samples - 1) * self.sample_period_s if self.samples else 0.0,
            "failures": self.failures,
            "time_failed_s": self.failed_samples * self.sample_period_s,
            "time_failed_scheduled_s": self.scheduled_failure_samples * self.sample_period_s,
            "fraction_failed": self.failed_samples / n,
            "variance_state_occupancy": [
                {
                    "state": i,
                    "std_mps": math.sqrt(v),
                    "samples": c,
                    "time_s": c * self.sample_period_s,
                    "fraction": c / n,
                }
                for i, (v, c) in enumerate(zip(variance_states, self.state_samples))
            ],
        }


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically (a temporary file renamed over the target): a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, allow_nan=False, default=str)
        fh.write("\n")
    os.replace(tmp, path)


def read_samples(path: Path) -> dict[str, list[float]]:
    """Read a samples table back into columns (for tests, plots and scoring)."""
    with Path(path).open(encoding="ascii") as fh:
        header = fh.readline().rstrip("\n").split(",")
        columns: dict[str, list[float]] = {name: [] for name in header}
        kinds = dict(SAMPLE_COLUMNS)
        for line in fh:
            for name, text in zip(header, line.rstrip("\n").split(",")):
                columns[name].append(int(text) if kinds.get(name) else float(text))
    return columns
