"""The run folder's samples table (CSV): its writer, an output of the run (read back by :mod:`jsbnav.records.reading`).

The samples table has one row per receiver sample; its columns are :data:`SAMPLE_COLUMNS`
(documented in README.md, "Output columns"). Floats are written with Python's ``repr``, the
shortest text that reads back to the same double, so a table is exact and the same run gives the
same bytes. Rows are handed to a formatting helper process as they come (see
:mod:`jsbnav.records.rowformat` for why): an interrupted or failed run keeps every row it had.
When nothing streams live, the same helper encodes the run's telemetry log from the rows
(:func:`telemetry_job`), on the other core; where a fix cannot be made again from its row
(a receiver with events or latency, a second receiver), the rows carry the fixes too. When nothing
in the run's own process needs a fix at all, the helper runs the receivers themselves, from the
flight's truth (:class:`HelperReceivers`), and with them the log and the ground truth's counts.
"""

from __future__ import annotations

import fcntl
import json
import os
import selectors
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import JsbnavError, WriteError
from ..samples import Sample
from .rowformat import COLUMNS, GPS_WARNINGS, TRUTH, WRITE_FAILED, HelperJob, Layout, TelemetryJob

if TYPE_CHECKING:
    from ..mavlink.stream import MavlinkConfig

__all__ = ["SAMPLE_COLUMNS", "SamplesWriter", "HelperReceivers", "telemetry_job", "read_samples"]

_PACKAGE_PARENT = str(Path(__file__).resolve().parents[2])
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux

SAMPLE_COLUMNS: tuple[tuple[str, bool], ...] = tuple((name, fmt == "%d") for name, _, fmt in COLUMNS)
"""(name, is_integer) of the columns every samples.csv has, in order; extra channels add theirs after."""

ROWS_PER_SEND = 256  # rows packed before they go to the helper: 25.6 s of data at 10 Hz


class _TableHelper:
    """The formatting helper process (:mod:`jsbnav.records.rowformat`) of a run's table: its job
    first, then a block of packed records at a time, through a pipe; the summary sections it made
    come back on its standard output when its input ends.

    Each side notices the other's end at once: the helper's input ends when this process does
    (however it ends), and a thread here waits on the helper's output, which ends when the helper
    does. A helper that ends before it was told to (it could not write a record: a
    :class:`~jsbnav.errors.WriteError`; it was killed) is reported to ``on_failure`` the moment it
    ends (the run stops on it) and is the error of the next :meth:`_send` and of :meth:`close`.

    ``close()`` hands over the last records and waits until the helper has written them all; it is
    safe to call twice. A helper that fails is a :class:`~jsbnav.errors.JsbnavError`.
    """

    def __init__(self, path: Path, job: HelperJob, on_failure: Callable[[JsbnavError], None] | None = None,
                 pass_fds: tuple[int, ...] = ()):
        """``pass_fds``: descriptors the helper inherits (the pseudo-terminals of receiver outputs it takes over)."""
        self.path = path
        self.rows = 0
        self.helper_summary: dict[str, Any] | None = None  # what the helper said at its end; None: it did not finish
        self.failure: JsbnavError | None = None  # the helper ended before it was told to: why
        self._on_failure = on_failure
        self._closing = False
        self._ended = threading.Event()
        self._answer: tuple[bytes, bytes] = (b"", b"")  # the helper's standard output and error, once it has ended
        try:
            path.open("w").close()  # fail here, clearly, rather than in the helper
        except OSError as exc:
            raise WriteError.from_os_error(path, exc) from None
        self._pending: list[bytes] = [job.encode()]
        try:
            self._helper: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-m", "jsbnav.records.rowformat"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                cwd=_PACKAGE_PARENT,  # so that -m finds this jsbnav, installed or not
                start_new_session=True,  # a Ctrl-C on the terminal must not reach it while it starts up
                pass_fds=pass_fds,
            )
        except OSError as exc:
            raise JsbnavError(f"{path}: cannot start the table writer: {exc.strerror}") from None
        try:  # room for ~9000 rows: the loop runs on while the helper starts up (it imports pymavlink)
            fcntl.fcntl(self._helper.stdin.fileno(), _F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass  # a smaller pipe only means the loop may wait for the helper at the start
        # The watch thread starts with Ctrl-C and SIGTERM blocked (a thread keeps the mask it is made
        # with): they are always taken by the main thread, never in the middle of a _send.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            threading.Thread(target=self._watch, args=(self._helper,), name="jsbnav-table-watch", daemon=True).start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        self._send()  # the job: the helper starts on it while the run loads its flight

    def _watch(self, helper: subprocess.Popen) -> None:
        """Read the helper's output and error to their ends (its exit), reap it, and say so."""
        chunks: dict[int, list[bytes]] = {helper.stdout.fileno(): [], helper.stderr.fileno(): []}
        with selectors.DefaultSelector() as selector:
            for fd in chunks:
                selector.register(fd, selectors.EVENT_READ)
            while selector.get_map():
                for key, _ in selector.select():
                    data = os.read(key.fd, 1 << 16)
                    if data:
                        chunks[key.fd].append(data)
                    else:
                        selector.unregister(key.fd)
        helper.wait()
        self._answer = (b"".join(chunks[helper.stdout.fileno()]), b"".join(chunks[helper.stderr.fileno()]))
        if not self._closing:
            self.failure = self._helper_failure(helper.returncode, "ended before the run did")
            if self._on_failure is not None:
                self._on_failure(self.failure)
        self._ended.set()

    def _helper_failure(self, returncode: int, what: str) -> JsbnavError:
        """The error of a helper that ended with ``returncode``: its write error, or what it said."""
        out, err = self._answer
        if returncode == WRITE_FAILED:
            try:
                w = json.loads(out)["write_failed"]
                return WriteError(w["path"], w["errno"], w["cause"])
            except (ValueError, KeyError, TypeError):
                pass
        if returncode < 0:
            try:
                name = signal.Signals(-returncode).name
            except ValueError:
                name = f"signal {-returncode}"
            return JsbnavError(f"{self.path}: the table writer {what}: killed by {name}")
        detail = err.decode("utf-8", "replace").strip().splitlines()
        return JsbnavError(f"{self.path}: the table writer {what} (exit {returncode}){': ' + detail[-1] if detail else ''}")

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
            self._fail()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def _fail(self) -> None:
        """The helper has stopped reading: the error it ended with."""
        helper, self._helper = self._helper, None
        if not self._ended.wait(timeout=10.0):  # its input is closed, its output not: it hangs
            helper.kill()
            self._ended.wait()
        raise self.failure or self._helper_failure(helper.returncode, "stopped accepting rows")

    def close(self) -> None:
        if self._helper is None:
            if self.failure is not None:
                raise self.failure
            return
        if self._pending:
            self._send()
        helper, self._helper = self._helper, None
        self._closing = True
        try:
            helper.stdin.close()
        except OSError:  # it has gone: its error says why
            pass
        if not self._ended.wait(timeout=60.0):
            helper.kill()
            self._ended.wait()
            raise JsbnavError(f"{self.path}: the table writer did not finish within 60 s")
        if self.failure is not None:
            raise self.failure
        try:
            self.helper_summary = json.loads(self._answer[0])
        except ValueError:  # it failed before it finished: its exit code and error say why
            self.helper_summary = None
        if helper.returncode != 0:
            raise self._helper_failure(helper.returncode, "failed")


class SamplesWriter(_TableHelper):
    """Appends rows to samples.csv through the formatting helper (:mod:`jsbnav.records.rowformat`);
    with ``telemetry``, the helper writes the run's telemetry log from the same rows, and the
    summary's ``mavlink`` section comes from it."""

    def __init__(self, path: Path, extra_channels: tuple[str, ...] = (), telemetry: TelemetryJob | None = None,
                 receiver_nominal: tuple[int, int] | None = None,
                 second: tuple | None = None,
                 fixes: bool = False, drift: bool = False, faults: tuple[bool, bool, bool] | None = None,
                 faults2: tuple[bool, bool, bool] | None = None, jamming: bool = False,
                 on_failure: Callable[[JsbnavError], None] | None = None):
        """``extra_channels``: channels beyond ground speed whose columns follow;
        ``telemetry``: the telemetry log for the helper to write too (a run that streams nothing);
        ``fixes``: with ``telemetry``, every row carries the receivers' fixes for the log (a receiver
        whose fix the row's columns cannot give back: events, latency, or a second receiver);
        ``receiver_nominal``: (fix type, satellites) of a receiver with events, whose columns follow;
        ``second``: (extra channels, receiver_nominal[, drift]) of a second receiver, whose columns follow;
        ``drift``: the receiver's position integrates its velocity: its drift's columns follow;
        ``jamming``: the receiver is jammed: the jamming's columns follow;
        ``faults``, ``faults2``: what the receivers output and their spoofing and time faults, whose
        columns follow (:func:`~jsbnav.records.rowformat.fault_columns`);
        ``on_failure``: told the moment the helper ends before it was told to (:class:`_TableHelper`).
        (:func:`~jsbnav.records.rowformat.scenario_layout` gives all but the telemetry of a scenario's.)"""
        layout = {"extra_channels": tuple(extra_channels), "receiver_nominal": receiver_nominal, "second": second,
                  "fixes": fixes and telemetry is not None, "drift": drift, "jamming": jamming,
                  **({"faults": faults} if faults is not None else {}), **({"faults2": faults2} if faults2 is not None else {})}
        self._pack = Layout(**layout).pack_sample
        self._telemetry = telemetry is not None
        super().__init__(path, HelperJob(str(path.resolve()), layout=layout, telemetry=telemetry), on_failure)

    def consume(self, sample: Sample) -> None:
        """The run's output: one row per sample, with W_m(k) = W(k) + eps(k) (5) as the model gives it."""
        self._add(self._pack(sample))

    def summary(self) -> dict[str, Any]:
        if not self._telemetry:
            return {}
        return {"mavlink": None if self.helper_summary is None else self.helper_summary.get("mavlink")}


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

    def __init__(self, path: Path, scenario, receiver_rate_hz: float, tlog_path: Path | None,
                 on_failure: Callable[[JsbnavError], None] | None = None, gps=None, warn: Callable[[str], None] | None = None):
        """``scenario``: the run's :class:`jsbnav.scenario.Scenario`; ``receiver_rate_hz``: the rate flown;
        ``tlog_path``: the telemetry log, if the run has one; ``on_failure``: as :class:`SamplesWriter`'s.
        ``gps``: the run's receiver outputs, open on pseudo-terminals, for the helper to take over and
        feed (:class:`jsbnav.gnss_protocols.output.HandedOutputs`; the caller then closes its copies);
        what their links report is said to ``warn`` when the helper ends."""
        receivers = scenario.receivers
        telemetry = None if tlog_path is None else telemetry_job(tlog_path, scenario.mavlink, receivers, receiver_rate_hz)
        self._truth = TRUTH.pack
        self._warn = warn
        handed = None
        if gps is not None:
            from ..gnss_protocols.output import hand_over
            from ..gnss_time import parse_utc

            second = scenario.second_receiver
            handed = hand_over(gps, receiver_rate_hz, parse_utc(scenario.mavlink.start_time_utc), scenario.receiver.nominal_quality,
                               second.receiver.nominal_quality if second is not None else None)
        try:
            super().__init__(path, HelperJob(str(path.resolve()), telemetry=telemetry, receivers=receivers,
                                             receiver_rate_hz=receiver_rate_hz, gps=handed), on_failure,
                             pass_fds=handed.fds if handed is not None else ())
        except BaseException:
            if handed is not None:
                handed.remove_symlinks()  # nobody took them over
            raise

    def consume(self, sample: Sample) -> None:
        """The flight's truth of the sample (the sample has no errors and no fix in this process)."""
        self._add(self._truth(*sample.truth))

    @property
    def samples(self) -> int:
        return self.rows

    def summary(self) -> dict[str, Any]:
        summary = dict(self.helper_summary or {})
        for line in summary.pop(GPS_WARNINGS, ()):  # what the receiver outputs' links reported in the helper
            if self._warn is not None:
                self._warn(line)
        return summary


def telemetry_job(tlog_path: Path, mavlink: "MavlinkConfig", receivers, receiver_rate_hz: float) -> TelemetryJob:
    """The telemetry log of a run that streams nothing, for the table's helper to encode: ``receivers``
    the run's :class:`~jsbnav.sns.stage.Receivers` (or its scenario: the same attributes)."""
    second = receivers.second_receiver
    return TelemetryJob(str(Path(tlog_path).resolve()), mavlink, receivers.receiver,
                        None if second is None else second.receiver, receivers.ground_speed.nominal_std, receiver_rate_hz)


def read_samples(path: Path) -> dict[str, list[float]]:
    """Every column of a samples table as Python lists (ints in the integer columns): a short table
    at a glance, and tests. It holds a Python object per field; the readers of a run's table, of
    any length, read numpy columns a block at a time (:func:`jsbnav.records.reading.read_columns`,
    which this reads with). An empty float field reads as NaN; an empty integer field is a ValueError."""
    from .reading import read_columns

    return {name: values.tolist() for name, values in read_columns(path).items()}
