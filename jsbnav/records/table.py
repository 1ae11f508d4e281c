"""The run folder's samples table (CSV): its writer, an output of the run (read back by :mod:`jsbnav.records.reading`).

The samples table has one row per receiver sample; its columns are :data:`SAMPLE_COLUMNS`
(documented in README.md, "Output columns"). Floats are written with Python's ``repr``, the
shortest text that reads back to the same double, so a table is exact and the same run gives the
same bytes. Rows are handed to a formatting helper process as they come (see
:mod:`jsbnav.records.rowformat` for why): an interrupted or failed run keeps every row it had.
When nothing streams live, the same helper encodes the run's telemetry log from the rows
(:class:`OfflineTelemetryLog`), on the other core; where a fix cannot be made again from its row
(a receiver with events or latency, a second receiver), the rows carry the fixes too. When nothing
in the run's own process needs a fix at all, the helper runs the receivers themselves, from the
flight's truth (:class:`HelperReceivers`), and with them the log and the ground truth's counts.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import JsbnavError
from ..samples import Sample
from .rowformat import COLUMNS, TRUTH, Layout
from .summary import write_json

if TYPE_CHECKING:
    from ..mavlink.stream import MavlinkConfig
    from ..sns.receiver import ReceiverConfig

__all__ = ["SAMPLE_COLUMNS", "SamplesWriter", "HelperReceivers", "OfflineTelemetryLog", "read_samples"]

_PACKAGE_PARENT = str(Path(__file__).resolve().parents[2])
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux

SAMPLE_COLUMNS: tuple[tuple[str, bool], ...] = tuple((name, fmt == "%d") for name, _, fmt in COLUMNS)
"""(name, is_integer) of the columns every samples.csv has, in order; extra channels add theirs after."""

ROWS_PER_SEND = 256  # rows packed before they go to the helper: 25.6 s of data at 10 Hz


class _TableHelper:
    """The formatting helper process (:mod:`jsbnav.records.rowformat`) of a run's table, fed through
    a pipe a block of packed records at a time.

    ``close()`` hands over the last records and waits until the helper has written them all; it is
    safe to call twice. A helper that fails is a :class:`~jsbnav.errors.JsbnavError`.
    """

    def __init__(self, path: Path, options: list[str]):
        self.path = path
        self.rows = 0
        try:
            path.open("w").close()  # fail here, clearly, rather than in the helper
        except OSError as exc:
            raise JsbnavError(f"{path}: cannot write the samples table: {exc.strerror}") from None
        self._pending: list[bytes] = []
        try:
            self._helper: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-m", "jsbnav.records.rowformat", str(path.resolve()), *options],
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

    def _add(self, record: bytes) -> None:
        self._pending.append(record)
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


class SamplesWriter(_TableHelper):
    """Appends rows to samples.csv through the formatting helper (:mod:`jsbnav.records.rowformat`)."""

    def __init__(self, path: Path, extra_channels: tuple[str, ...] = (), telemetry: tuple[Path, Path, Path] | None = None,
                 receiver_nominal: tuple[int, int] | None = None,
                 second: tuple | None = None,
                 fixes: bool = False, drift: bool = False):
        """``extra_channels``: channels beyond ground speed whose columns follow;
        ``telemetry``: (log, config JSON, summary JSON) to have the helper write the telemetry log too;
        ``fixes``: with ``telemetry``, every row carries the receivers' fixes for the log (a receiver
        whose fix the row's columns cannot give back: events, latency, or a second receiver);
        ``receiver_nominal``: (fix type, satellites) of a receiver with events, whose columns follow;
        ``second``: (extra channels, receiver_nominal[, drift]) of a second receiver, whose columns follow;
        ``drift``: the receiver's position integrates its velocity: its drift's columns follow.
        (:func:`~jsbnav.records.rowformat.scenario_layout` gives all but the telemetry of a scenario's.)"""
        fixes = fixes and telemetry is not None
        self._pack = Layout(extra_channels, receiver_nominal, second, fixes=fixes, drift=drift).pack_sample
        options = ["--channels", ",".join(extra_channels)] if extra_channels else []
        if receiver_nominal is not None:
            options += ["--receiver", "%d,%d" % receiver_nominal]
        if drift:
            options += ["--drift"]
        if second is not None:
            options += [f"--second={','.join(second[0])}"]
            if second[1] is not None:
                options += ["--second-receiver", "%d,%d" % second[1]]
            if len(second) > 2 and second[2]:
                options += ["--second-drift"]
        if telemetry:
            options += ["--tlog", *(str(Path(p).resolve()) for p in telemetry)]
            if fixes:
                options += ["--fixes"]
        super().__init__(path, options)

    def consume(self, sample: Sample) -> None:
        """The run's output: one row per sample, with W_m(k) = W(k) + eps(k) (5) as the model gives it."""
        self._add(self._pack(sample))

    def summary(self) -> dict[str, Any]:
        return {}


class HelperReceivers(_TableHelper):
    """The run's receivers and every record of their samples, in the table's helper process.

    When nothing in the run's own process needs a fix (nothing streams live, no autopilot flies in
    lockstep, the aircraft does not fly on ``jsbnav/gnss/*``), the run hands the helper only the
    flight's truth (:data:`~jsbnav.records.rowformat.TRUTH`, 80 bytes a sample), and the helper runs,
    on the other core, what the run would otherwise run between JSBSim's steps: the receivers
    (:class:`~jsbnav.sns.stage.ReceiverStage`), the table, the telemetry log and the ground truth's
    counts (:func:`~jsbnav.records.summary.ground_truth_counts`), with the same bits. Their sections
    of the summary come back when it is closed (:meth:`summary`); :attr:`samples` counts the samples
    handed over, each of which the helper records before it exits, however the run ends.
    """

    def __init__(self, path: Path, scenario, receiver_rate_hz: float, tlog_path: Path | None, scratch_dir: Path):
        """``scenario``: the run's :class:`jsbnav.scenario.Scenario`; ``receiver_rate_hz``: the rate flown;
        ``tlog_path``: the telemetry log, if the run has one; ``scratch_dir``: for the helper's two scratch files."""
        import pickle

        self._job, self._summary_path = scratch_dir / ".receivers.pickle", scratch_dir / ".receivers-summary.json"
        try:
            scratch_dir.mkdir(exist_ok=True)
            self._summary_path.unlink(missing_ok=True)
            with self._job.open("wb") as fh:  # this jsbnav's own objects, read by this jsbnav's helper
                pickle.dump({"receivers": scenario.receivers, "mavlink": scenario.mavlink, "receiver_rate_hz": receiver_rate_hz,
                             "tlog": None if tlog_path is None else str(Path(tlog_path).resolve())}, fh)
        except OSError as exc:
            raise JsbnavError(f"{self._job}: cannot write the receivers for the table's helper: {exc.strerror or exc}") from None
        self._truth = TRUTH.pack
        self._summary: dict[str, Any] = {}
        super().__init__(path, ["--receivers", str(self._job.resolve()), "--summary", str(self._summary_path.resolve())])

    def consume(self, sample: Sample) -> None:
        """The flight's truth of the sample (the sample has no errors and no fix in this process)."""
        self._add(self._truth(*sample.truth))

    @property
    def samples(self) -> int:
        return self.rows

    def close(self) -> None:
        try:
            super().close()
        finally:
            try:
                self._summary = json.loads(self._summary_path.read_text(encoding="utf-8"))
            except (OSError, ValueError):  # the helper failed before it finished: close() says why
                pass
            for scratch in (self._job, self._summary_path):
                scratch.unlink(missing_ok=True)

    def summary(self) -> dict[str, Any]:
        return self._summary


class OfflineTelemetryLog:
    """The telemetry log of a run that streams nothing: the table's helper encodes it from the rows.

    Made before the table (whose helper it configures through :attr:`helper_files`) and closed
    after it: the helper writes what it sent when its input ends, which becomes the summary's
    ``mavlink`` section here, and the two scratch files go.
    """

    consume = None  # nothing per sample in this process: the rows reach the helper through the table

    def __init__(self, tlog_path: Path, scratch_dir: Path, mavlink: "MavlinkConfig", receiver: "ReceiverConfig",
                 nominal_speed_std_mps: float, receiver_rate_hz: float, second_receiver: "ReceiverConfig | None" = None):
        self.helper_files = (tlog_path, scratch_dir / ".telemetry-config.json", scratch_dir / ".telemetry-summary.json")
        scratch_dir.mkdir(exist_ok=True)
        write_json(self.helper_files[1], {
            "mavlink": dataclasses.asdict(mavlink),
            "receiver": dataclasses.asdict(receiver),
            "second_receiver": None if second_receiver is None else dataclasses.asdict(second_receiver),
            "nominal_speed_std_mps": nominal_speed_std_mps,
            "receiver_rate_hz": receiver_rate_hz,
        })
        self._summary: dict[str, Any] | None = None

    def close(self) -> None:
        _, config, summary = self.helper_files
        try:
            self._summary = json.loads(summary.read_text(encoding="utf-8"))
        except (OSError, ValueError):  # the helper failed before it finished the log: the table says why
            self._summary = None
        for scratch in (config, summary):
            scratch.unlink(missing_ok=True)

    def summary(self) -> dict[str, Any]:
        return {"mavlink": self._summary}


def read_samples(path: Path) -> dict[str, list[float]]:
    """Every column of a samples table as Python lists (ints in the integer columns): a short table
    at a glance, and tests. It holds a Python object per field; the readers of a run's table, of
    any length, read numpy columns a block at a time (:func:`jsbnav.records.reading.read_columns`,
    which this reads with). An empty float field reads as NaN; an empty integer field is a ValueError."""
    from .reading import read_columns

    return {name: values.tolist() for name, values in read_columns(path).items()}
