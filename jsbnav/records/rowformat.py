"""The samples table's columns, and the helper process that turns packed rows into CSV text.

Formatting a row of 19 doubles with ``repr`` costs several microseconds of Python, as much as
everything else the simulation loop does per sample together, and JSBSim holds the interpreter
while it runs. So the loop only packs each row into 8-byte binary fields (a fraction of a
microsecond) and a helper process, on the other core, formats and writes them.

The helper has one protocol, ``python -m jsbnav.records.rowformat`` with no arguments:

- on its standard input, first its :class:`HelperJob`, pickled and preceded by the pickle's length
  (8 bytes, little-endian; this jsbnav's own objects, read by this jsbnav's helper), then the
  records to the end of the input: packed rows (:class:`Layout`), or with ``HelperJob.receivers``
  the flight's truth, one :data:`TRUTH` record a sample;
- on its standard output, when its input has ended and everything is written, the sections of the
  run's summary it made, as one JSON object (``{}`` when it made none);
- on its standard error, what went wrong, its last line the cause.

A job with ``telemetry`` also has the helper write the run's telemetry log from the same rows (a
run that streams live writes its log itself, with what it really sent and received). A receiver
whose fix depends on more than its own sample (events, random outages, latency), or a second
receiver, makes a fix the row's columns cannot give back: with ``Layout(fixes=True)`` every row
ends with the fixes themselves (:data:`FIX_FIELDS`, the first receiver's then the second's), which
the log is encoded from and the table does not show.

A job with ``receivers`` makes the helper the run's receivers and all their records: it runs the
receivers (:class:`jsbnav.sns.stage.ReceiverStage`), the table, the telemetry log and the ground
truth's counts from the flight's truth (:class:`jsbnav.records.table.HelperReceivers`, the run's side).

The helper runs in a session of its own, so a Ctrl-C on the terminal (which signals the whole
foreground process group) does not reach it, not even in the milliseconds before it can ignore
signals; it also ignores SIGINT and SIGTERM sent to it. It writes every row it was sent and exits
when its input closes, so an interrupted run keeps its table whole.
This module imports nothing heavy unless its job needs the telemetry log or the receivers, so the
helper starts in a few tens of milliseconds (a few hundred with them: numpy, pymavlink).
"""

from __future__ import annotations

import errno
import json
import math
import os
import pickle
import signal
import struct
import sys
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import WriteError
from ..samples import RECEIVER_NO_FIX, TruthSample
from ..sns.channels import CHANNELS, Channel

if TYPE_CHECKING:
    from ..gnss_protocols.output import HandedOutputs
    from ..mavlink.stream import MavlinkConfig
    from ..sns.receiver import ReceiverConfig
    from ..sns.stage import Receivers

# (name, struct code, text format), in the table's order. "d": a double written with repr (the
# shortest text that reads back to the same double); "B"/"?": small integers and flags.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("time_s", "d", "%r"),
    ("true_ground_speed_mps", "d", "%r"),
    ("measured_ground_speed_mps", "d", "%r"),
    ("error_mps", "d", "%r"),
    ("failure_indicator", "B", "%d"),
    ("mean_jump_mps", "d", "%r"),
    ("variance_state", "B", "%d"),
    ("variance_m2ps2", "d", "%r"),
    ("fluctuation_mps", "d", "%r"),
    ("failure_scheduled", "?", "%d"),
    ("variance_scheduled", "?", "%d"),
    ("true_v_north_mps", "d", "%r"),
    ("true_v_east_mps", "d", "%r"),
    ("true_v_down_mps", "d", "%r"),
    ("true_course_deg", "d", "%r"),
    ("true_latitude_deg", "d", "%r"),
    ("true_longitude_deg", "d", "%r"),
    ("true_altitude_m", "d", "%r"),
    ("true_altitude_msl_m", "d", "%r"),
)
INTEGER_SUFFIXES = ("failure_indicator", "variance_state", "failure_scheduled", "variance_scheduled", "receiver_state",
                    "fix_type", "satellites", "reported_withheld", "spoofing_phase", "spoofing_state", "time_fault", "week_offset",
                    "leap_seconds_error_s", "jam_state", "jam_indicator")
# A receiver with events adds its state and what it reported, after every channel's columns.
RECEIVER_COLUMNS: tuple[tuple[str, str, str], ...] = (("receiver_state", "B", "%d"), ("fix_type", "B", "%d"), ("satellites", "B", "%d"))
# A receiver whose position integrates its velocity (position_follows_velocity) adds the drift, after those.
DRIFT_COLUMNS: tuple[tuple[str, str, str], ...] = (("north_drift_m", "d", "%r"), ("east_drift_m", "d", "%r"))
# A jammed receiver ([receiver.jamming], jsbnav.sns.jamming) adds the jamming's ground truth and the receiver's
# jamming indicators, after those: J/S (-inf: none), the effective C/N0, the jamming state (0-3) and jamInd
# (0-255) it reports, and the noise the jamming added to the fix's position and velocity.
JAMMING_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("jam_js_db", "d", "%r"), ("jam_cn0_dbhz", "d", "%r"), ("jam_state", "B", "%d"), ("jam_indicator", "B", "%d"),
    ("jam_noise_north_m", "d", "%r"), ("jam_noise_east_m", "d", "%r"), ("jam_noise_down_m", "d", "%r"),
    ("jam_noise_v_north_mps", "d", "%r"), ("jam_noise_v_east_mps", "d", "%r"), ("jam_noise_v_down_mps", "d", "%r"))
# A receiver whose output differs from the model's W + eps at the sample's time (latency, spoofing, time and output
# faults: ReceiverConfig.shows_output) adds the fix as it went out, after those: its time stamp (time_s plus the
# time fault's offset), whether it was withheld (nothing sent), and what it reported (NaN: withheld or no fix).
REPORTED_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("reported_time_s", "d", "%r"), ("reported_withheld", "?", "%d"), ("reported_ground_speed_mps", "d", "%r"),
    ("reported_course_deg", "d", "%r"), ("reported_latitude_deg", "d", "%r"), ("reported_longitude_deg", "d", "%r"),
    ("reported_altitude_msl_m", "d", "%r"), ("reported_altitude_m", "d", "%r"), ("reported_v_north_mps", "d", "%r"),
    ("reported_v_east_mps", "d", "%r"), ("reported_v_down_mps", "d", "%r"))
_NOT_REPORTED = (math.nan,) * 9
# A spoofed receiver (jsbnav.sns.spoofing) adds the attack's ground truth and the flag it reported, after those.
SPOOFING_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("spoofing_phase", "B", "%d"), ("spoof_offset_north_m", "d", "%r"), ("spoof_offset_east_m", "d", "%r"),
    ("spoof_offset_down_m", "d", "%r"), ("spoofing_state", "B", "%d"))
# A receiver with time or output faults (jsbnav.sns.time_faults) adds their ground truth and its reported time states.
TIME_FAULT_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("time_fault", "B", "%d"), ("time_fault_offset_s", "d", "%r"), ("week_offset", "h", "%d"), ("leap_seconds_error_s", "b", "%d"))


# A Fix as the rows carry it for the telemetry log (--fixes), in the order of jsbnav.samples.Fix:
# its 11 doubles and speed_clamped, whether it has a quality of its own, that quality (zeros when
# it has none: the receiver's nominal one), and the receiver's state; its drift, its indicators
# (ReceiverIndicators, in order), whether it was withheld, its faults' truth (ReceiverFaultTruth, in order),
# whether it has a jamming truth and that truth (JammingTruth, zeros when none). Doubles pack to the bit, inf included.
FIX_FIELDS = "ddddddddddd?" + "?" + "BBdddd" + "B" + "dd" + "BBBddii" + "?" + "BdddBd" + "?" + "dddddddd"
_NO_QUALITY = (0, 0, 0.0, 0.0, 0.0, 0.0)
_NO_JAMMING = (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


# The flight's truth at one sample, as a run whose receivers are in the helper sends it (HelperJob.receivers):
# the TruthSample's fields in order, to the bit.
TRUTH = struct.Struct("<" + "d" * len(TruthSample._fields))


def scenario_layout(scenario) -> dict:
    """:class:`Layout`'s arguments (and :class:`~jsbnav.records.table.SamplesWriter`'s) for a run
    of ``scenario`` (a :class:`jsbnav.scenario.Scenario`, or its :class:`jsbnav.sns.stage.Receivers`):
    its channels beyond ground speed, the state columns of a receiver with events, a second
    receiver's, and the drift of a receiver whose position integrates its velocity."""
    def nominal(receiver) -> tuple[int, int] | None:  # (fix type, satellites) of a receiver with events
        return (receiver.fix_type, receiver.satellites) if receiver.has_events else None

    second = scenario.second_receiver
    return {
        "extra_channels": tuple(name for name in scenario.sns if name != "ground_speed"),
        "receiver_nominal": nominal(scenario.receiver),
        "second": None if second is None else (tuple(name for name in second.sns if name != "ground_speed"),
                                               nominal(second.receiver), second.receiver.position_follows_velocity,
                                               second.receiver.jamming is not None),
        "drift": scenario.receiver.position_follows_velocity,
        "jamming": scenario.receiver.jamming is not None,
        **_fault_layout(scenario.receiver, second.receiver if second is not None else None),
    }


def _fault_layout(receiver, second) -> dict:
    """``faults`` and ``faults2`` of :class:`Layout` for a receiver with spoofing, time faults or latency (and a second)."""
    def flags(r) -> tuple[bool, bool, bool] | None:
        return (True, r.has_spoofing, r.has_time_faults) if r is not None and r.shows_output else None

    out = {}
    if flags(receiver) is not None:
        out["faults"] = flags(receiver)
    if flags(second) is not None:
        out["faults2"] = flags(second)
    return out


def fault_columns(faults: tuple[bool, bool, bool] | None) -> tuple[tuple[str, str, str], ...]:
    """The columns of a receiver's output and faults: (reported, spoofing, time faults) flags (None: none)."""
    if faults is None:
        return ()
    reported, spoofing, time_faults = faults
    return ((REPORTED_COLUMNS if reported else ()) + (SPOOFING_COLUMNS if spoofing else ())
            + (TIME_FAULT_COLUMNS if time_faults else ()))


def channel_columns(c: Channel) -> tuple[tuple[str, str, str], ...]:
    """The columns an extra channel adds: its measured value, then its error with every label."""
    u, n = c.unit, c.name
    return (
        (c.measured_column, "d", "%r"),
        (f"{n}_error_{u}", "d", "%r"),
        (f"{n}_failure_indicator", "B", "%d"),
        (f"{n}_mean_jump_{u}", "d", "%r"),
        (f"{n}_variance_state", "B", "%d"),
        (f"{n}_variance_{c.squared}", "d", "%r"),
        (f"{n}_fluctuation_{u}", "d", "%r"),
        (f"{n}_failure_scheduled", "?", "%d"),
        (f"{n}_variance_scheduled", "?", "%d"),
    )



SECOND_PREFIX = "gps2_"  # the second receiver's columns: its ground speed, its channels, its state


def second_receiver_columns(extra_channels: tuple[str, ...], receiver_nominal: tuple[int, int] | None,
                            drift: bool = False, jamming: bool = False) -> tuple:
    """The columns a second receiver adds after the first's: those of the first but the truth, prefixed."""
    own = (COLUMNS[2:11] + tuple(col for name in extra_channels for col in channel_columns(CHANNELS[name]))
           + (RECEIVER_COLUMNS if receiver_nominal is not None else ()) + (DRIFT_COLUMNS if drift else ())
           + (JAMMING_COLUMNS if jamming else ()))
    return tuple((SECOND_PREFIX + name, code, fmt) for name, code, fmt in own)


class Layout:
    """The table's columns for a run with these extra channels (beyond ground speed), and the one
    place that maps a sample (TruthSample, {channel: ErrorSample}) to a row and back."""

    def __init__(self, extra_channels: tuple[str, ...] = (), receiver_nominal: tuple[int, int] | None = None,
                 second: tuple | None = None,
                 fixes: bool = False, drift: bool = False, faults: tuple[bool, bool, bool] | None = None,
                 faults2: tuple[bool, bool, bool] | None = None, jamming: bool = False):
        """``receiver_nominal``: (fix type, satellites) of the receiver's nominal fix, for a receiver
        with events, whose state and report then follow in every row; None for one without.
        ``second``: (extra channels, receiver_nominal[, drift[, jamming]]) of a second receiver, whose columns follow.
        ``fixes``: every row ends with the receivers' fixes (:data:`FIX_FIELDS`), not in the table.
        ``drift``: the receiver's position integrates its velocity: its drift's columns follow its own.
        ``jamming``: the receiver is jammed: the jamming's columns follow (:data:`JAMMING_COLUMNS`).
        ``faults``: (reported, spoofing, time faults) of a receiver whose output the table shows
        (:func:`fault_columns`, after its own columns); ``faults2`` the second receiver's, after all of its."""
        self.extra_channels = tuple(extra_channels)
        self.fixes = fixes
        self._drift = drift
        self._jamming = jamming
        if second is not None:
            second = (*second, False, False)[:4]  # (channels, nominal, drift, jamming), the last two optional
        self._measures = tuple(CHANNELS[name].measure for name in self.extra_channels)
        self._receiver_nominal = receiver_nominal
        if second is not None:  # (extra channels, receiver_nominal[, drift[, jamming]])
            second = (*second, False, False)[:4]
        self._second = None if second is None else (
            tuple(second[0]), tuple(CHANNELS[name].measure for name in second[0]), second[1], second[2], second[3])
        self.columns = (COLUMNS + tuple(col for name in self.extra_channels for col in channel_columns(CHANNELS[name]))
                        + (RECEIVER_COLUMNS if receiver_nominal is not None else ()) + (DRIFT_COLUMNS if drift else ())
                        + (JAMMING_COLUMNS if jamming else ())
                        + fault_columns(faults)
                        + (second_receiver_columns(*second) if second is not None else ())
                        + (tuple((SECOND_PREFIX + name, code, fmt) for name, code, fmt in fault_columns(faults2))
                           if second is not None else ()))
        self._faults = faults
        self._faults2 = faults2 if second is not None else None
        self.fix_count = (2 if second is not None else 1) if fixes else 0
        self.row = struct.Struct("<" + "".join(code for _, code, _ in self.columns) + FIX_FIELDS * self.fix_count)
        self.header = ",".join(name for name, _, _ in self.columns) + "\n"
        self.row_format = ",".join(fmt for _, _, fmt in self.columns) + "\n"
        self._first_has_more = bool(self.extra_channels) or receiver_nominal is not None or drift or jamming or faults is not None
        # Where each receiver's columns start in an unpacked row, for split()
        base = (len(COLUMNS) + 9 * len(self.extra_channels) + (len(RECEIVER_COLUMNS) if receiver_nominal is not None else 0)
                + (len(DRIFT_COLUMNS) if drift else 0) + (len(JAMMING_COLUMNS) if jamming else 0) + len(fault_columns(faults)))
        self._second_at = base if second is not None else None
        self._fixes_at = len(self.columns)

    def pack_sample(self, sample) -> bytes:
        """The row of one :class:`~jsbnav.samples.Sample`, with W_m(k) = W(k) + eps(k) (5) as the model gives it."""
        truth, errors = sample.truth, sample.errors
        return self.pack(truth, errors, truth.ground_speed_mps + errors["ground_speed"].error, sample.fix, sample.errors2,
                         sample.fix2)

    def pack(self, truth, errors, measured_mps: float, fix=None, errors2=None, fix2=None) -> bytes:
        """One packed row: ``truth`` a TruthSample, ``errors`` channel -> ErrorSample, ``fix`` the
        receiver's Fix where the row has the receiver's columns, ``errors2`` and ``fix2`` the second
        receiver's (duck-typed: this module stays free of jsbsim and numpy). The main loop packs a
        row every sample: fields are read by index, in one C call a group (itemgetter, slices)."""
        # the truth's time and ground speed, W_m(k) = W(k) + eps(k) (5), the error's fields, the rest of the truth
        row = [truth[0], truth[1], measured_mps, *_ERROR_COLUMNS(errors["ground_speed"]), *truth[2:]]
        if self._first_has_more:
            _receiver_part(row, truth, errors, fix, self.extra_channels, self._measures, self._receiver_nominal, self._drift,
                           self._jamming)
            if self._faults is not None:
                _fault_part(row, fix, self._faults)
        if self._second is not None:
            channels, measures, nominal, drift, jamming = self._second
            speed = errors2["ground_speed"]
            row += (truth[1] + speed[5], *_ERROR_COLUMNS(speed))  # W_m(k) = W(k) + eps(k) (5)
            _receiver_part(row, truth, errors2, fix2, channels, measures, nominal, drift, jamming)
            if self._faults2 is not None:
                _fault_part(row, fix2, self._faults2)
        if self.fix_count:
            row += _fix_fields(fix)
            if self.fix_count == 2:
                row += _fix_fields(fix2)
        return self.row.pack(*row)

    def split(self, row: tuple) -> tuple[tuple, dict[str, tuple]]:
        """The inverse of :meth:`pack` for an unpacked row: (TruthSample fields, {channel: ErrorSample fields})."""
        truth = (row[0], row[1], *row[11:19])
        return truth, _split_errors(row, 3, 19, self.extra_channels)

    def split_receivers(self, row: tuple) -> tuple[dict[str, tuple] | None, tuple | None, tuple | None]:
        """The rest of the inverse of :meth:`pack`: (the second receiver's {channel: ErrorSample
        fields} or None, the first receiver's Fix fields, the second's), the fixes None in a row
        without them. A fix's quality is None (nominal) or the ReceiverQuality fields."""
        errors2 = None
        if self._second_at is not None:
            errors2 = _split_errors(row, self._second_at + 1, self._second_at + 9, self._second[0])
        fixes = [None, None]
        at = self._fixes_at
        for i in range(self.fix_count):
            f = row[at: at + _FIX_SIZE]
            # Fix's fields: the 12 first, quality, state, drift, indicators, withheld, fault truth, jamming
            fixes[i] = (*f[:12], f[13:19] if f[12] else None, f[19], f[20], f[21], f[22:29], f[29], f[30:36],
                        f[37:45] if f[36] else None)
            at += _FIX_SIZE
        return errors2, fixes[0], fixes[1]

    def format_rows(self, packed: bytes) -> str:
        """CSV lines for a whole number of packed rows (without the fixes some rows end with)."""
        fmt = self.row_format
        if self.fix_count:
            n = len(self.columns)
            return "".join([fmt % row[:n] for row in self.row.iter_unpack(packed)])
        return "".join([fmt % row for row in self.row.iter_unpack(packed)])


_FIX_SIZE = len(FIX_FIELDS)
_ERROR_COLUMNS = itemgetter(5, 0, 1, 2, 3, 4, 6, 7)  # an ErrorSample's fields in the table's order: the error eps first


def _receiver_part(row: list, truth, errors, fix, channels, measures, nominal, drift, jamming=False) -> None:
    """Append one receiver's extra channels to ``row``, then its state and report if it has events, then its
    drift, then its jamming."""
    for name, measure in zip(channels, measures):
        c = errors[name]
        row += (measure(truth, c[5]), *_ERROR_COLUMNS(c))
    if nominal is not None:
        q = fix.quality
        row += (fix.state, *(nominal if q is None else (q.fix_type, q.satellites)))
    if drift:
        row += (fix.north_drift_m, fix.east_drift_m)
    if jamming:
        j, ind = fix.jamming, fix.indicators
        row += (j.js_db, j.cn0_dbhz, ind.jamming_state, ind.jamming_indicator, *j[2:])


def _fault_part(row: list, fix, faults: tuple[bool, bool, bool]) -> None:
    """Append the receiver's output (REPORTED_COLUMNS) and its faults' truth (SPOOFING_COLUMNS, TIME_FAULT_COLUMNS)."""
    reported, spoofing, time_faults = faults
    ind = fix.indicators
    if reported:
        row += (fix.time_s + ind.time_offset_s, fix.withheld)
        row += _NOT_REPORTED if fix.withheld or fix.state == RECEIVER_NO_FIX else (
            fix.ground_speed_mps, fix.course_deg, fix.latitude_deg, fix.longitude_deg, fix.altitude_msl_m, fix.altitude_m,
            fix.v_north_mps, fix.v_east_mps, fix.v_down_mps)
    truth = fix.fault_truth
    if spoofing:
        row += (truth.spoofing_phase, truth.spoof_offset_north_m, truth.spoof_offset_east_m, truth.spoof_offset_down_m,
                ind.spoofing_state)
    if time_faults:
        row += (truth.time_fault, truth.time_fault_offset_s, ind.week_offset, ind.leap_seconds_error_s)


def _fix_fields(fix) -> tuple:
    """A Fix as :data:`FIX_FIELDS` packs it."""
    q, j = fix.quality, fix.jamming
    return (*fix[:12], *((False, *_NO_QUALITY) if q is None else (True, *q)), fix.state, fix.north_drift_m, fix.east_drift_m,
            *fix.indicators, fix.withheld, *fix.fault_truth, *(_NO_JAMMING if j is None else (True, *j)))


def _split_errors(row: tuple, ground_speed_at: int, channels_at: int, channels: tuple[str, ...]) -> dict[str, tuple]:
    """{channel: ErrorSample fields} of one receiver: its ground speed's 8 fields at ``ground_speed_at``
    (error first, as packed), then 9 columns per extra channel (measured value first) from ``channels_at``."""
    eps, lam, m, state, theta, xi, f_sched, v_sched = row[ground_speed_at: ground_speed_at + 8]
    errors = {"ground_speed": (lam, m, state, theta, xi, eps, f_sched, v_sched)}
    for i, name in enumerate(channels):
        c_eps, c_lam, c_m, c_state, c_theta, c_xi, c_f, c_v = row[channels_at + 1 + 9 * i: channels_at + 9 + 9 * i]
        errors[name] = (c_lam, c_m, c_state, c_theta, c_xi, c_eps, c_f, c_v)
    return errors


ROWS_PER_READ = 512
JOB_LENGTH = struct.Struct("<Q")  # the pickled job's length, ahead of it on the helper's input


@dataclass(frozen=True)
class TelemetryJob:
    """The run's telemetry log, to be encoded in the helper exactly as a streaming run would send it."""

    tlog_path: str
    mavlink: MavlinkConfig
    receiver: ReceiverConfig
    second_receiver: ReceiverConfig | None
    nominal_speed_std_mps: float
    receiver_rate_hz: float

    def streamer(self):
        """The :class:`jsbnav.mavlink.stream.Streamer` that writes the log (and sends nothing)."""
        from ..mavlink.stream import Streamer

        return Streamer(self.mavlink, self.receiver, self.nominal_speed_std_mps, self.receiver_rate_hz, Path(self.tlog_path),
                        report=lambda line: None, second_receiver=self.second_receiver)


@dataclass(frozen=True)
class HelperJob:
    """What the table's helper process is to do: write the table at ``path`` from packed rows of
    this ``layout`` (:class:`Layout`'s arguments), or, with ``receivers`` (a
    :class:`jsbnav.sns.stage.Receivers`, flown at ``receiver_rate_hz``), from the flight's truth
    through those receivers; with ``telemetry``, the telemetry log too; with ``gps``, the receivers'
    fixes in their own protocols too, on the run's pseudo-terminals (what their links report comes
    back in the summary's :data:`GPS_WARNINGS`, which the run says)."""

    path: str
    layout: dict[str, Any] | None = None
    telemetry: TelemetryJob | None = None
    receivers: Receivers | None = None
    receiver_rate_hz: float = 0.0
    gps: HandedOutputs | None = None  # with receivers: the run's receiver outputs, on pseudo-terminals it inherits

    def encode(self) -> bytes:
        """The job as the helper's input starts with it."""
        job = pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)
        return JOB_LENGTH.pack(len(job)) + job


def read_job(source) -> HelperJob:
    """The :class:`HelperJob` at the start of ``source`` (a binary stream)."""
    head = source.read(JOB_LENGTH.size)
    if len(head) != JOB_LENGTH.size:
        raise ValueError("the input ended before the job")
    (length,) = JOB_LENGTH.unpack(head)
    job = pickle.loads(source.read(length))
    if not isinstance(job, HelperJob):
        raise ValueError(f"the input starts with a {type(job).__name__}, not a HelperJob")
    return job


class _TelemetryLog:
    """The run's telemetry log when nothing streams live: the helper encodes every row's messages
    exactly as a streaming run would send them (jsbnav.mavlink.stream, loaded only for this): from
    the fixes the rows end with (``layout.fixes``), else from fixes made again from the row."""

    def __init__(self, layout: Layout, job: TelemetryJob):
        from ..samples import ErrorSample, Fix, JammingTruth, ReceiverFaultTruth, ReceiverIndicators, ReceiverQuality, TruthSample

        self._streamer = job.streamer()
        self._truth, self._error, self._fix, self._quality = TruthSample, ErrorSample, Fix, ReceiverQuality
        self._indicators, self._fault_truth, self._jamming = ReceiverIndicators, ReceiverFaultTruth, JammingTruth
        self._layout = layout

    def add(self, packed: bytes) -> None:
        truth_sample, error_sample, emit, split = self._truth, self._error, self._streamer.emit, self._layout.split
        if not self._layout.fix_count:
            for row in self._layout.row.iter_unpack(packed):
                truth, errors = split(row)
                emit(truth_sample(*truth), {name: error_sample(*e) for name, e in errors.items()})
            return
        split_receivers, make_fix = self._layout.split_receivers, self._make_fix
        for row in self._layout.row.iter_unpack(packed):
            truth, errors = split(row)
            errors2, fix, fix2 = split_receivers(row)
            emit(truth_sample(*truth), {name: error_sample(*e) for name, e in errors.items()}, make_fix(fix),
                 None if errors2 is None else {name: error_sample(*e) for name, e in errors2.items()},
                 None if fix2 is None else make_fix(fix2))

    def _make_fix(self, fields: tuple):
        *values, quality, state, north_drift_m, east_drift_m, indicators, withheld, fault_truth, jamming = fields
        return self._fix(*values, None if quality is None else self._quality(*quality), state, north_drift_m, east_drift_m,
                         indicators=self._indicators(*indicators), withheld=withheld, fault_truth=self._fault_truth(*fault_truth),
                         jamming=None if jamming is None else self._jamming(*jamming))

    def close(self) -> None:
        self._streamer.close()

    def summary(self) -> dict:
        return {"mavlink": self._streamer.mavlink_summary()}


class _TableFile:
    """The samples table written by the helper itself (a job with ``receivers``): each sample's row
    packed as the run's :class:`~jsbnav.records.table.SamplesWriter` packs it, the rows formatted a
    block at a time."""

    def __init__(self, out: "_TableOut", layout: Layout):
        self._out, self._layout, self._pack = out, layout, layout.pack_sample
        self._pending: list[bytes] = []

    def consume(self, sample) -> None:
        self._pending.append(self._pack(sample))

    def flush(self) -> None:
        """Write the rows so far: a reader (or a crash) sees every sample the run has handed over."""
        if self._pending:
            self._out.write(self._layout.format_rows(b"".join(self._pending)))
            self._pending.clear()

    def close(self) -> None:
        self.flush()

    def summary(self) -> dict:
        return {}


def _receivers(job: HelperJob, source) -> tuple[dict, int]:
    """A job with ``receivers``: the flight's truth in; the receivers, the table, the telemetry log
    and the ground truth's counts of the run here, in the order the run's own process would run
    them (:func:`jsbnav.runner.outputs`). Returns their summary sections and the length of a record
    the input cut short (0: none)."""
    from ..sns.stage import ReceiverStage
    from .summary import ground_truth_counts

    receivers, rate_hz = job.receivers, job.receiver_rate_hz  # jsbnav.sns.stage.Receivers: none of jsbnav.scenario
    warnings: list[str] = []
    layout = Layout(**scenario_layout(receivers))
    stage = ReceiverStage(receivers, rate_hz)
    with _TableOut(job.path) as out:
        out.write(layout.header)
        table = _TableFile(out, layout)
        outputs: list = [table]  # in the order of the run's pipeline (jsbnav.pipeline), whose protocol they follow
        if job.telemetry is not None:
            outputs.append(job.telemetry.streamer())
        if job.gps is not None:  # the receivers' own protocols on the run's pseudo-terminals (jsbnav.gnss_protocols)
            outputs.append(job.gps.open(warnings.append))
        outputs += ground_truth_counts(receivers, rate_hz)
        consumers, make, truth_sample = tuple(o.consume for o in outputs), stage.sample, TruthSample._make
        records, k = _Records(source, TRUTH.size), 0
        try:
            for block in records:
                for values in TRUTH.iter_unpack(block):
                    sample = make(k, truth_sample(values))
                    k += 1
                    for consume in consumers:
                        consume(sample)
                table.flush()
        finally:
            for output in outputs:  # the table first: whatever else fails, it has every row
                output.close()
    summary: dict = {GPS_WARNINGS: warnings} if job.gps is not None else {}
    for output in outputs:  # their sections are their own: none shares one
        summary.update(output.summary())
    return summary, records.left


def _rows(job: HelperJob, source) -> tuple[dict, int]:
    """A job of packed rows: the table, and the telemetry log from the same rows with ``telemetry``.
    Returns the log's summary section and the length of a row the input cut short (0: none)."""
    layout = Layout(**job.layout)
    telemetry = None
    records = _Records(source, layout.row.size)
    with _TableOut(job.path) as out:
        out.write(layout.header)
        if job.telemetry is not None:
            telemetry = _TelemetryLog(layout, job.telemetry)
        for block in records:
            out.write(layout.format_rows(block))  # a reader (or a crash) sees every row the run has handed over
            if telemetry is not None:
                telemetry.add(block)
    if telemetry is None:
        return {}, records.left
    telemetry.close()
    return telemetry.summary(), records.left


class _TableOut:
    """The samples table as the helper writes it: each block of whole rows written through at once
    (a reader, or a crash, sees every row handed over), and any write that fails (a full disk, a file
    past its size limit, a folder gone read-only) a :class:`~jsbnav.errors.WriteError` at that
    write, after which nothing more is written: the file stays a prefix of the table, at worst cut
    inside its last row (which the readers drop, :mod:`jsbnav.records.reading`). A table whose
    folder was deleted under it (its file unlinked) is refused at the next block too: its rows
    would go nowhere."""

    def __init__(self, path: str):
        self.path = path
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise WriteError.from_os_error(path, exc) from None
        self._whole = 0  # bytes written in whole blocks of rows

    def write(self, text: str) -> None:
        data = memoryview(text.encode("ascii"))
        try:
            while data:
                data = data[os.write(self._fd, data):]  # a short write: the rest again (its error, if any, comes then)
            if os.fstat(self._fd).st_nlink == 0:
                raise WriteError(self.path, errno.ENOENT, "the file was removed from its folder (the run folder deleted?)")
        except OSError as exc:
            self._cut_to(self._whole)
            raise WriteError.from_os_error(self.path, exc) from None
        self._whole += len(text)

    def _cut_to(self, size: int) -> None:
        """Back to the end of the last whole block (a short write before the error left part of a
        row): the table ends on a whole row. Shrinking a file needs no room on a full disk."""
        try:
            os.ftruncate(self._fd, size)
        except OSError:  # a folder gone read-only: the readers drop the cut row (jsbnav.records.reading)
            pass

    def __enter__(self) -> "_TableOut":
        return self

    def __exit__(self, *exc) -> None:
        os.close(self._fd)


class _Records:
    """The whole records of ``size`` bytes on ``source``, a block at a time, until it ends; then
    :attr:`left` is the length of a record cut short (0: none)."""

    def __init__(self, source, size: int):
        self._source, self._size, self.left = source, size, 0

    def __iter__(self):
        pending = b""
        while chunk := self._source.read1(self._size * ROWS_PER_READ):
            pending += chunk
            whole = len(pending) - len(pending) % self._size
            if whole:
                yield pending[:whole]
                pending = pending[whole:]
        self.left = len(pending)


GPS_WARNINGS = "gps_warnings"
"""The key of the helper's summary under which the receiver outputs it ran give their links'
reports, one line each (the run says them and keeps them out of summary.json)."""

WRITE_FAILED = 3
"""The helper's exit status when a record could not be written; its standard output then has
``{"write_failed": {"path", "errno", "cause"}}`` instead of the summary's sections."""


def _answer(data: dict) -> None:
    """The helper's one answer on its standard output; a run that has gone does not read it."""
    try:
        sys.stdout.write(json.dumps(data, allow_nan=False, default=str))  # as the run's write_json has it
        sys.stdout.flush()
    except BrokenPipeError:  # and the interpreter's last flush must not try again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if argv:
        print("python -m jsbnav.records.rowformat takes no arguments: its job comes on its input", file=sys.stderr)
        return 2
    source = sys.stdin.buffer
    try:
        job = read_job(source)
    except (ValueError, EOFError, pickle.UnpicklingError) as exc:
        print(f"jsbnav.records.rowformat: {exc}", file=sys.stderr)
        return 1
    try:
        summary, left = (_receivers if job.receivers is not None else _rows)(job, source)
    except WriteError as exc:  # the table or the log could not be written: said to the run, which stops at once
        _answer({"write_failed": {"path": exc.path, "errno": exc.errno, "cause": exc.cause}})
        print(f"jsbnav.records.rowformat: {exc}", file=sys.stderr)
        return WRITE_FAILED
    _answer(summary)
    if left:
        what = "sample" if job.receivers is not None else "row"
        print(f"jsbnav.records.rowformat: input ended inside a {what} ({left} bytes of a record)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    # Run as the package's module, not as __main__: the job's classes are jsbnav.records.rowformat's.
    from jsbnav.records.rowformat import main as _main

    sys.exit(_main(sys.argv[1:]))
