"""The run folder's records: the samples table (CSV) and the summary (JSON).

The samples table has one row per receiver sample; its columns are :data:`SAMPLE_COLUMNS`
(documented in README.md, "Output columns"). Floats are written with Python's ``repr``, the
shortest text that reads back to the same double, so a table is exact and the same run gives the
same bytes. Rows are handed to a formatting helper process as they come (see
:mod:`jsbnav._csvwriter` for why): an interrupted or failed run keeps every row it had.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._csvwriter import COLUMNS, INTEGER_SUFFIXES, Layout
from .errors import JsbnavError
from .flight import TruthSample
from .model import ErrorSample

__all__ = ["SAMPLE_COLUMNS", "SamplesWriter", "RunStats", "write_json", "read_samples"]

_PACKAGE_PARENT = str(Path(__file__).resolve().parent.parent)
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux

SAMPLE_COLUMNS: tuple[tuple[str, bool], ...] = tuple((name, fmt == "%d") for name, _, fmt in COLUMNS)
"""(name, is_integer) of the columns every samples.csv has, in order; extra channels add theirs after."""

ROWS_PER_SEND = 256  # rows packed before they go to the helper: 25.6 s of data at 10 Hz


class SamplesWriter:
    """Appends rows to samples.csv through the formatting helper (:mod:`jsbnav._csvwriter`).

    ``close()`` hands over the last rows and waits until the helper has written them all; it is
    safe to call twice. A helper that fails is a :class:`~jsbnav.errors.JsbnavError`.
    """

    def __init__(self, path: Path, extra_channels: tuple[str, ...] = (), telemetry: tuple[Path, Path, Path] | None = None):
        """``extra_channels``: channels beyond ground speed whose columns follow;
        ``telemetry``: (log, config JSON, summary JSON) to have the helper write the telemetry log too."""
        self.path = path
        self.rows = 0
        try:
            path.open("w").close()  # fail here, clearly, rather than in the helper
        except OSError as exc:
            raise JsbnavError(f"{path}: cannot write the samples table: {exc.strerror}") from None
        self._pack = Layout(extra_channels).pack
        self._pending: list[bytes] = []
        options = ["--channels", ",".join(extra_channels)] if extra_channels else []
        if telemetry:
            options += ["--tlog", *(str(Path(p).resolve()) for p in telemetry)]
        try:
            self._helper: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-m", "jsbnav._csvwriter", str(path.resolve()), *options],
                stdin=subprocess.PIPE,
                stderr=subprocess.PIPE,
                cwd=_PACKAGE_PARENT,  # so that -m finds this jsbnav, installed or not
                start_new_session=True,  # a Ctrl-C on the terminal must not reach it while it starts up
            )
        except OSError as exc:
            raise JsbnavError(f"{path}: cannot start the table writer: {exc.strerror}") from None
        try:  # room for ~9000 rows: the loop runs on while the helper starts up (it imports pymavlink)
            fcntl.fcntl(self._helper.stdin.fileno(), _F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass  # a smaller pipe only means the loop may wait for the helper at the start

    def write(self, truth: TruthSample, errors: Mapping[str, ErrorSample], measured_mps: float) -> None:
        self._pending.append(self._pack(truth, errors, measured_mps))
        self.rows += 1
        if len(self._pending) >= ROWS_PER_SEND:
            self._send()

    def _send(self) -> None:
        # Ctrl-C or SIGTERM is held back until the block is handed over: a block cut in the
        # middle would leave half a row in the pipe, or rows counted but never written.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            data = b"".join(self._pending)
            self._pending.clear()
            self._helper.stdin.write(data)
            self._helper.stdin.flush()
        except (BrokenPipeError, OSError):
            self._fail("stopped accepting rows")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def _fail(self, what: str) -> None:
        helper, self._helper = self._helper, None
        helper.kill()
        _, err = helper.communicate()
        detail = err.decode("utf-8", "replace").strip().splitlines()
        raise JsbnavError(f"{self.path}: the table writer {what}{': ' + detail[-1] if detail else ''}")

    def close(self) -> None:
        if self._helper is None:
            return
        if self._pending:
            self._send()
        helper = self._helper
        try:
            _, err = helper.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self._fail("did not finish within 60 s")
        self._helper = None
        if helper.returncode != 0:
            detail = err.decode("utf-8", "replace").strip().splitlines()
            raise JsbnavError(f"{self.path}: the table writer failed (exit {helper.returncode}){': ' + detail[-1] if detail else ''}")


@dataclass
class RunStats:
    """Ground-truth counts gathered sample by sample (the plot reads its series from the table)."""

    sample_period_s: float
    n_states: int
    samples: int = 0
    failures: int = 0  # onsets of lambda = 1 (a failure present at t = 0 counts)
    failed_samples: int = 0
    scheduled_failure_samples: int = 0
    state_samples: list[int] = field(default_factory=list)
    _last_failure: int = 0

    def __post_init__(self):
        self.state_samples = [0] * self.n_states

    def add(self, error: ErrorSample) -> None:
        lam = error.failure_indicator
        if lam and not self._last_failure:
            self.failures += 1
        self._last_failure = lam
        self.failed_samples += lam
        self.scheduled_failure_samples += error.failure_scheduled
        self.state_samples[error.variance_state] += 1
        self.samples += 1

    def summary(self, variance_states: Sequence[float], unit: str = "mps") -> dict[str, Any]:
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
                    f"std_{unit}": math.sqrt(v),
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
        integer = [name.endswith(INTEGER_SUFFIXES) for name in header]
        for line in fh:
            for name, is_int, text in zip(header, integer, line.rstrip("\n").split(",")):
                columns[name].append(int(text) if is_int else float(text))
    return columns
