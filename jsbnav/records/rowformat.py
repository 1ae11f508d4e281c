"""The samples table's columns, and the helper process that turns packed rows into CSV text.

Formatting a row of 19 doubles with ``repr`` costs several microseconds of Python, as much as
everything else the simulation loop does per sample together, and JSBSim holds the interpreter
while it runs. So the loop only packs each row into 8-byte binary fields (a fraction of a
microsecond) and a helper process, on the other core, formats and writes them:

    python -m jsbnav.records.rowformat PATH [--channels CH,...] [--receiver FIX,SATS] [--drift]
                                             [--second CH,... [--second-receiver FIX,SATS] [--second-drift]]
                                             [--tlog TLOG CONFIG.json SUMMARY.json [--fixes]]   < rows

    python -m jsbnav.records.rowformat PATH --receivers STAGE.pickle --summary SUMMARY.json   < truths

``--channels`` names the extra channels whose columns follow the ground-speed ones. With
``--tlog`` it also writes the run's telemetry log from the same rows (a run that streams live
writes its log itself, with what it really sent and received). A receiver whose fix depends on
more than its own sample (events, random outages, latency), or a second receiver, makes a fix the
row's columns cannot give back: with ``--fixes`` every row ends with the fixes themselves
(:data:`FIX_FIELDS`, the first receiver's then the second's), which the log is encoded from and
the table does not show.

With ``--receivers`` the helper is the run's receivers and all their records: its input is the
flight's truth, one :data:`TRUTH` record a sample, and it runs the receivers
(:class:`jsbnav.sns.stage.ReceiverStage`, from the receivers pickled in STAGE), the table, the
telemetry log and the ground truth's counts, whose sections of the summary it writes to SUMMARY
at the end (:class:`jsbnav.records.table.HelperReceivers`, the run's side).

The helper runs in a session of its own, so a Ctrl-C on the terminal (which signals the whole
foreground process group) does not reach it, not even in the milliseconds before it can ignore
signals; it also ignores SIGINT and SIGTERM sent to it. It writes every row it was sent and exits
when its input closes, so an interrupted run keeps its table whole.
This module imports nothing heavy unless asked for the telemetry log or the receivers, so the
helper starts in a few tens of milliseconds (a few hundred with them: numpy, pymavlink).
"""

from __future__ import annotations

import signal
import struct
import sys
from operator import attrgetter
from pathlib import Path

from ..samples import TruthSample
from ..sns.channels import CHANNELS, Channel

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
                    "fix_type", "satellites")
# A receiver with events adds its state and what it reported, after every channel's columns.
RECEIVER_COLUMNS: tuple[tuple[str, str, str], ...] = (("receiver_state", "B", "%d"), ("fix_type", "B", "%d"), ("satellites", "B", "%d"))
# A receiver whose position integrates its velocity (position_follows_velocity) adds the drift, after those.
DRIFT_COLUMNS: tuple[tuple[str, str, str], ...] = (("north_drift_m", "d", "%r"), ("east_drift_m", "d", "%r"))


# A Fix as the rows carry it for the telemetry log (--fixes), in the order of jsbnav.samples.Fix:
# its 11 doubles and speed_clamped, whether it has a quality of its own, that quality (zeros when
# it has none: the receiver's nominal one), and the receiver's state. Doubles pack to the bit, inf included.
FIX_FIELDS = "ddddddddddd?" + "?" + "BBdddd" + "B"
_NO_QUALITY = (0, 0, 0.0, 0.0, 0.0, 0.0)


# The flight's truth at one sample, as a run whose receivers are in the helper sends it (--receivers):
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
                                               nominal(second.receiver), second.receiver.position_follows_velocity),
        "drift": scenario.receiver.position_follows_velocity,
    }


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


_TRUTH_INDEX = {name: i for i, name in enumerate(TruthSample._fields)}  # a TruthSample field's index, for Layout.pack
_TRUTH_AFTER_ERROR = ("v_north_mps", "v_east_mps", "v_down_mps", "course_deg", "latitude_deg", "longitude_deg",
                      "altitude_m", "altitude_msl_m")  # TruthSample fields in the columns after the error's


SECOND_PREFIX = "gps2_"  # the second receiver's columns: its ground speed, its channels, its state


def second_receiver_columns(extra_channels: tuple[str, ...], receiver_nominal: tuple[int, int] | None,
                            drift: bool = False) -> tuple:
    """The columns a second receiver adds after the first's: those of the first but the truth, prefixed."""
    own = (COLUMNS[2:11] + tuple(col for name in extra_channels for col in channel_columns(CHANNELS[name]))
           + (RECEIVER_COLUMNS if receiver_nominal is not None else ()) + (DRIFT_COLUMNS if drift else ()))
    return tuple((SECOND_PREFIX + name, code, fmt) for name, code, fmt in own)


class Layout:
    """The table's columns for a run with these extra channels (beyond ground speed), and the one
    place that maps a sample (TruthSample, {channel: ErrorSample}) to a row and back."""

    def __init__(self, extra_channels: tuple[str, ...] = (), receiver_nominal: tuple[int, int] | None = None,
                 second: tuple | None = None,
                 fixes: bool = False, drift: bool = False):
        """``receiver_nominal``: (fix type, satellites) of the receiver's nominal fix, for a receiver
        with events, whose state and report then follow in every row; None for one without.
        ``second``: (extra channels, receiver_nominal[, drift]) of a second receiver, whose columns follow.
        ``fixes``: every row ends with the receivers' fixes (:data:`FIX_FIELDS`), not in the table.
        ``drift``: the receiver's position integrates its velocity: its drift's columns follow its own."""
        self.extra_channels = tuple(extra_channels)
        self.fixes = fixes
        self._drift = drift
        if second is not None and len(second) == 2:
            second = (*second, False)
        self._measures = tuple(CHANNELS[name].measure for name in self.extra_channels)
        self._receiver_nominal = receiver_nominal
        self._second = None if second is None else (
            tuple(second[0]), tuple(CHANNELS[name].measure for name in second[0]), second[1], second[2])
        self.columns = (COLUMNS + tuple(col for name in self.extra_channels for col in channel_columns(CHANNELS[name]))
                        + (RECEIVER_COLUMNS if receiver_nominal is not None else ()) + (DRIFT_COLUMNS if drift else ())
                        + (second_receiver_columns(*second) if second is not None else ()))
        self.fix_count = (2 if second is not None else 1) if fixes else 0
        self.row = struct.Struct("<" + "".join(code for _, code, _ in self.columns) + FIX_FIELDS * self.fix_count)
        self.header = ",".join(name for name, _, _ in self.columns) + "\n"
        self.row_format = ",".join(fmt for _, _, fmt in self.columns) + "\n"
        # attrgetter reads many fields in one C call: the main loop packs a row every sample
        self._error_fields = attrgetter("error", "failure_indicator", "mean_jump", "variance_state", "variance",
                                        "fluctuation", "failure_scheduled", "variance_scheduled")
        self._truth_after = attrgetter(*_TRUTH_AFTER_ERROR)
        # Where each receiver's columns start in an unpacked row, for split()
        base = (len(COLUMNS) + 9 * len(self.extra_channels) + (len(RECEIVER_COLUMNS) if receiver_nominal is not None else 0)
                + (len(DRIFT_COLUMNS) if drift else 0))
        self._second_at = base if second is not None else None
        self._fixes_at = len(self.columns)
        self.pack = self._compile_pack()

    def _compile_pack(self):
        """:meth:`reference_pack` as one generated function of this layout: every field read by its
        index, no loops, no intermediate tuples (the main loop packs a row every sample; with every
        receiver feature on this is a third of the cost). tests/test_channels.py holds the two equal."""
        g = "errors['ground_speed']"
        lines = [f"g = {g}", "c = truth"]
        # ErrorSample (lambda, m, state, theta, xi, eps, f_sched, v_sched) -> the table's order, eps first
        def error_fields(e):
            return [f"{e}[5]", *(f"{e}[{i}]" for i in (0, 1, 2, 3, 4, 6, 7))]
        args = ["c[0]", "c[1]", "measured_mps", *error_fields("g"), *(f"c[{i}]" for i in range(2, 10))]
        env = {"_NO_QUALITY": _NO_QUALITY, "row_pack": self.row.pack}

        def measured(channel: Channel, e: str) -> str:
            """Channel.measure(truth, eps) written out, the same operations in the same order (no
            call, no getattr: six a sample with every channel on)."""
            value = f"c[{_TRUTH_INDEX[channel.corrupts]}]"
            if channel.per_unit is None:
                return f"{value} + {e}[5]"
            env[f"per_unit_{e}"] = channel.per_unit
            return f"{value} + {e}[5] * per_unit_{e}(c[{_TRUTH_INDEX['latitude_deg']}])"

        def receiver(prefix, errors_name, fix_name, channels, nominal, drift):
            for i, name in enumerate(channels):
                e = f"{prefix}{i}"
                lines.append(f"{e} = {errors_name}[{name!r}]")
                args.extend([measured(CHANNELS[name], e), *error_fields(e)])
            if nominal is not None:
                env[f"nominal_{prefix}"] = nominal
                lines.append(f"q_{prefix} = nominal_{prefix} if {fix_name}[12] is None else {fix_name}[12][:2]")
                args.extend([f"{fix_name}[13]", f"q_{prefix}[0]", f"q_{prefix}[1]"])
            if drift:
                args.extend([f"{fix_name}[14]", f"{fix_name}[15]"])

        receiver("a", "errors", "fix", self.extra_channels, self._receiver_nominal, self._drift)
        if self._second is not None:
            channels, _, nominal, drift = self._second
            lines.append("g2 = errors2['ground_speed']")
            args.extend(["c[1] + g2[5]", *error_fields("g2")])  # W_m(k) = W(k) + eps(k) (5)
            receiver("b", "errors2", "fix2", channels, nominal, drift)
        for i, f in enumerate(("fix", "fix2")[: self.fix_count]):  # FIX_FIELDS: 12 values, has quality, quality, state
            lines.append(f"q{i} = {f}[12]")
            args.extend([*(f"{f}[{j}]" for j in range(12)), f"q{i} is not None", f"*(_NO_QUALITY if q{i} is None else q{i})",
                         f"{f}[13]"])
        source = ("def pack(truth, errors, measured_mps, fix=None, errors2=None, fix2=None):\n"
                  + "".join(f"    {line}\n" for line in lines) + f"    return row_pack({', '.join(args)})\n")
        exec(compile(source, f"<jsbnav.records.rowformat.Layout.pack {self.header[:40]}...>", "exec"), env)
        return env["pack"]

    def pack_sample(self, sample) -> bytes:
        """The row of one :class:`~jsbnav.samples.Sample`, with W_m(k) = W(k) + eps(k) (5) as the model gives it."""
        truth, errors = sample.truth, sample.errors
        return self.pack(truth, errors, truth.ground_speed_mps + errors["ground_speed"].error, sample.fix, sample.errors2,
                         sample.fix2)

    def reference_pack(self, truth, errors, measured_mps: float, fix=None, errors2=None, fix2=None) -> bytes:
        """One packed row: ``truth`` a TruthSample, ``errors`` channel -> ErrorSample, ``fix`` the
        receiver's Fix where the row has the receiver's columns, ``errors2`` and ``fix2`` the second
        receiver's (duck-typed: this module stays free of jsbsim and numpy). The readable definition
        of a row; :attr:`pack` is the same, generated for speed."""
        extra = self._receiver_part(truth, errors, fix, self.extra_channels, self._measures, self._receiver_nominal, self._drift)
        if self._second is not None:
            channels, measures, nominal, drift = self._second
            speed = errors2["ground_speed"]
            extra += (truth.ground_speed_mps + speed.error, *self._error_fields(speed),  # W_m(k) = W(k) + eps(k) (5)
                      *self._receiver_part(truth, errors2, fix2, channels, measures, nominal, drift))
        if self.fix_count:
            extra += _fix_fields(fix)
            if self.fix_count == 2:
                extra += _fix_fields(fix2)
        return self.row.pack(truth.time_s, truth.ground_speed_mps, measured_mps, *self._error_fields(errors["ground_speed"]),
                             *self._truth_after(truth), *extra)

    def _receiver_part(self, truth, errors, fix, channels, measures, nominal, drift) -> list:
        """One receiver's extra channels, then its state and report if it has events, then its drift."""
        fields = self._error_fields
        extra = []
        for name, measure in zip(channels, measures):
            c = errors[name]
            extra += (measure(truth, c.error), *fields(c))
        if nominal is not None:
            q = fix.quality
            extra += (fix.state, *(nominal if q is None else (q.fix_type, q.satellites)))
        if drift:
            extra += (fix.north_drift_m, fix.east_drift_m)
        return extra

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
            fixes[i] = (*f[:12], f[13:19] if f[12] else None, f[19])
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


def _fix_fields(fix) -> tuple:
    """A Fix as :data:`FIX_FIELDS` packs it."""
    q = fix.quality
    return (*fix[:12], False, *_NO_QUALITY, fix.state) if q is None else (*fix[:12], True, *q, fix.state)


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


class _TelemetryLog:
    """The run's telemetry log when nothing streams live: the helper encodes every row's messages
    exactly as a streaming run would send them (jsbnav.mavlink.stream, loaded only for this): from
    the fixes the rows end with (``layout.fixes``), else from fixes made again from the row."""

    def __init__(self, layout: Layout, tlog_path: str, config_path: str, summary_path: str):
        import json

        from ..mavlink.stream import MavlinkConfig, Streamer
        from ..samples import ErrorSample, Fix, ReceiverQuality, TruthSample
        from ..sns.receiver import receiver_config_from_dict

        with open(config_path, encoding="utf-8") as fh:
            c = json.load(fh)
        m = c["mavlink"]
        mavlink = MavlinkConfig(**{**m, "outputs": tuple(m["outputs"]), "rates_hz": tuple(tuple(r) for r in m["rates_hz"])})
        second = c.get("second_receiver")
        self._streamer = Streamer(mavlink, receiver_config_from_dict(c["receiver"]), c["nominal_speed_std_mps"],
                                  c["receiver_rate_hz"], Path(tlog_path), report=lambda line: None,
                                  second_receiver=None if second is None else receiver_config_from_dict(second))
        self._truth, self._error, self._fix, self._quality = TruthSample, ErrorSample, Fix, ReceiverQuality
        self._layout = layout
        self._summary_path = summary_path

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
        *values, quality, state = fields
        return self._fix(*values, None if quality is None else self._quality(*quality), state)

    def close(self) -> None:
        import json

        self._streamer.close()
        with open(self._summary_path, "w", encoding="utf-8") as fh:
            json.dump(self._streamer.mavlink_summary(), fh)


class _TableFile:
    """The samples table written by the helper itself (``--receivers``): each sample's row packed as
    the run's :class:`~jsbnav.records.table.SamplesWriter` packs it, the rows formatted a block at a time."""

    def __init__(self, out, layout: Layout):
        self._out, self._layout, self._pack = out, layout, layout.pack_sample
        self._pending: list[bytes] = []

    def consume(self, sample) -> None:
        self._pending.append(self._pack(sample))

    def flush(self) -> None:
        """Write the rows so far: a reader (or a crash) sees every sample the run has handed over."""
        if self._pending:
            self._out.write(self._layout.format_rows(b"".join(self._pending)))
            self._out.flush()
            self._pending.clear()

    def close(self) -> None:
        self.flush()

    def summary(self) -> dict:
        return {}


def _receivers(path: str, job_path: str, summary_path: str, source) -> int:
    """``--receivers``: the flight's truth in; the receivers, the table, the telemetry log and the
    ground truth's counts of the run here, in the order the run's own process would run them
    (:func:`jsbnav.runner.outputs`); their summary sections to ``summary_path`` at the end."""
    import pickle

    from ..sns.stage import ReceiverStage
    from .summary import ground_truth_counts, write_json

    with open(job_path, "rb") as fh:
        job = pickle.load(fh)
    receivers, rate_hz = job["receivers"], job["receiver_rate_hz"]  # jsbnav.sns.stage.Receivers: none of jsbnav.scenario
    layout = Layout(**scenario_layout(receivers))
    stage = ReceiverStage(receivers, rate_hz)
    with open(path, "w", encoding="ascii", newline="\n") as out:
        out.write(layout.header)
        out.flush()
        table = _TableFile(out, layout)
        outputs: list = [table]  # in the order of the run's pipeline (jsbnav.pipeline), whose protocol they follow
        if job["tlog"] is not None:
            from ..mavlink.stream import Streamer

            second = receivers.second_receiver
            outputs.append(Streamer(job["mavlink"], receivers.receiver, receivers.ground_speed.nominal_std,
                                    rate_hz, Path(job["tlog"]), report=lambda line: None,
                                    second_receiver=None if second is None else second.receiver))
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
    summary: dict = {}
    for output in outputs:  # their sections are their own: none shares one
        summary.update(output.summary())
    write_json(Path(summary_path), summary)
    if records.left:
        print(f"jsbnav.records.rowformat: input ended inside a sample ({records.left} of {TRUTH.size} bytes)", file=sys.stderr)
        return 1
    return 0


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


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    import argparse

    ap = argparse.ArgumentParser(prog="python -m jsbnav.records.rowformat", description="packed rows on stdin -> CSV (and a .tlog)")
    ap.add_argument("path")
    ap.add_argument("--channels", default="", help="extra channels, comma-separated, in the table's order")
    ap.add_argument("--tlog", nargs=3, metavar=("TLOG", "CONFIG", "SUMMARY"))
    ap.add_argument("--receiver", help="FIX_TYPE,SATELLITES of the nominal fix: the rows end with the receiver's columns")
    ap.add_argument("--second", metavar="CH,...", help="a second receiver's extra channels ('' for none): its columns follow")
    ap.add_argument("--second-receiver", help="FIX_TYPE,SATELLITES of the second receiver's nominal fix, if it has events")
    ap.add_argument("--fixes", action="store_true", help="the rows end with the receivers' fixes, for the telemetry log")
    ap.add_argument("--drift", action="store_true", help="the receiver's drift columns follow (position_follows_velocity)")
    ap.add_argument("--second-drift", action="store_true", help="the same for the second receiver")
    ap.add_argument("--receivers", metavar="STAGE", help="the run's receivers, pickled: the input is the flight's truth")
    ap.add_argument("--summary", metavar="SUMMARY", help="with --receivers: where the summary's sections go")
    a = ap.parse_args(argv)
    if a.receivers:
        return _receivers(a.path, a.receivers, a.summary, sys.stdin.buffer)
    receiver = tuple(int(v) for v in a.receiver.split(",")) if a.receiver else None
    second = None
    if a.second is not None:
        second = (tuple(c for c in a.second.split(",") if c),
                  tuple(int(v) for v in a.second_receiver.split(",")) if a.second_receiver else None, a.second_drift)
    layout = Layout(tuple(c for c in a.channels.split(",") if c), receiver, second, fixes=a.fixes, drift=a.drift)
    telemetry = None
    records = _Records(sys.stdin.buffer, layout.row.size)
    with open(a.path, "w", encoding="ascii", newline="\n") as out:
        out.write(layout.header)
        out.flush()
        if a.tlog:
            telemetry = _TelemetryLog(layout, *a.tlog)
        for block in records:
            out.write(layout.format_rows(block))
            out.flush()  # a reader (or a crash) sees every row the run has handed over
            if telemetry is not None:
                telemetry.add(block)
    if telemetry is not None:
        telemetry.close()
    if records.left:
        print(f"jsbnav.records.rowformat: input ended inside a row ({records.left} of {layout.row.size} bytes)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
