"""The monitors of :mod:`jsbnav.monitors.detectors` put to work: on a run folder offline, on a MAVLink link online.

Offline (``jsbnav monitor RUN``): the residual is measured_ground_speed_mps minus
measured_reference_speed_mps from the samples table, the design model comes from the run's
``summary.json``, and the alarms go to a CSV that ``jsbnav score --alarms`` reads.

Online (``jsbnav monitor --mavlink URL --scenario FILE``): a MAVLink consumer. It takes

- the GNSS ground speed from GPS_RAW_INT or HIL_GPS (``vel``, cm/s) or GPS_INPUT (|(vn, ve)|), timed
  by ``time_usec`` against the epoch that SYSTEM_TIME gives (time_unix_usec - time_boot_ms), and
- the reference speed from NAMED_VALUE_FLOAT ``ref_speed`` of component 26, timed by ``time_boot_ms``,

pairs them by sample (k = round(t / period): both times are rounded to the microsecond or the
millisecond on the link, and at 7.5 Hz or 30 Hz their milliseconds disagree), runs the monitor on
each pair in sample order, stepping its filters through any sample that never came (lost on the
link, or half of it lost: :meth:`~jsbnav.monitors.detectors._Online.skip`), and reports every alarm
back on the same link as jsbnav.monitors.score reads it: NAMED_VALUE_INT ``sns_alarm`` = 1 with
``time_boot_ms`` the alarm's sample time, followed by a STATUSTEXT ``JSBNAV ALARM ...`` for people,
from system 1, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER). The ground truth (component 25) is
never read. The link's quantization of the speed to 1 cm/s is in the design model as white noise
of variance (0.01 m/s)^2 / 12.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import development as mavlink2  # common and more (jsbnav.mavlink.encode)

from ..errors import ConfigError, JsbnavError
from ..mavlink.encode import REFERENCE_COMPONENT_ID, REFERENCE_NAME, TRUTH_COMPONENT_ID, pack_message
from ..mavlink.link import open_link
from ..mavlink.stream import MessageReader
from ..records.runfolder import RunEnd
from ..samples import RECEIVER_NO_FIX
from ..sns.channels import GROUND_SPEED, REFERENCE_SPEED
from .detectors import LINK_QUANTUM_MPS, MonitorSpec, ResidualModel, make_monitor, params_from_resolved, run_monitor
from .score import ALARM_NAME, ALARM_TEXT, SCORE_COLUMNS

__all__ = ["RunFolder", "MONITOR_COLUMNS", "load_run", "model_for", "monitor_run", "measured_samples", "online_model", "write_alarms",
           "LinkMonitor", "serve", "MONITOR_COMPONENT_ID"]

MONITOR_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


@dataclass(frozen=True)
class RunFolder:
    path: Path
    summary: dict[str, Any]
    columns: dict[str, np.ndarray]  # the columns read (:func:`load_run`), numpy arrays
    sample_period_s: float
    start_unix_s: float
    end: RunEnd | None = None  # how the run ended (jsbnav.records.runfolder.run_end)
    cut_rows: int = 0  # a last row cut short by the run's end, dropped (jsbnav.records.reading.cut_rows)

    def end_line(self) -> str | None:
        """What a reader says of a run that did not complete, or whose last row was cut; None: nothing to say."""
        if (self.end is None or self.end.state == "completed") and not self.cut_rows:
            return None
        rows = next(iter(self.columns.values())).size if self.columns else 0
        state = "no end recorded" if self.end is None else self.end.state + (f" ({self.end.detail})" if self.end.detail else "")
        return (f"{self.path}: the run {state}; read {rows} whole rows"
                + (f", dropped {self.cut_rows} cut short at the end" if self.cut_rows else ""))


MONITOR_COLUMNS = (*SCORE_COLUMNS, GROUND_SPEED.measured_column, REFERENCE_SPEED.measured_column, "receiver_state")
"""What a monitor on a run folder reads of its table (:func:`monitor_run`, :func:`measured_samples`) and scores it with."""


_OPTIONAL_COLUMNS = ("receiver_state", REFERENCE_SPEED.measured_column)
"""Columns only some runs have: a receiver with events, a reference speed (whose absence the
monitor's design says in its own words, from the summary)."""


def load_run(folder: Path, columns: Iterable[str] | None = None) -> RunFolder:
    """A run folder's summary and the ``columns`` of its samples table that it has (None: all of
    them), as numpy arrays; a JsbnavError naming what is missing. The table is read a block of rows
    at a time (:func:`jsbnav.records.reading.read_columns`) and every column of every block is
    checked (:class:`_BlockCheck`) before the columns wanted are kept: what is held is those columns."""
    from ..gnss_time import parse_utc
    from ..records.reading import cut_rows, read_columns
    from ..records.runfolder import read_run_summary

    folder = Path(folder)
    samples = folder / "samples.csv"
    if not samples.is_file():
        raise JsbnavError(f"{folder}: not a run folder (needs samples.csv and summary.json or manifest.json)")
    # a run that saw no clean end (killed, cut) has its manifest: the scenario as its summary would have it
    summary, end = read_run_summary(folder)
    summary_path = folder / ("summary.json" if end.clean else "manifest.json")
    try:
        period = summary["scenario"]["sns"]["ground_speed"]["sample_period_s"]
        start = parse_utc(summary["scenario"]["mavlink"]["start_time_utc"])
    except (ValueError, KeyError, TypeError) as exc:
        raise JsbnavError(f"{summary_path}: not a jsbnav summary ({type(exc).__name__}: {exc})") from None
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not (math.isfinite(period) and period > 0):
        raise JsbnavError(f"{summary_path}: scenario.sns.ground_speed.sample_period_s must be a time > 0 s, got {period!r}")
    wanted = None if columns is None else tuple(columns)
    try:
        cols = read_columns(samples, None if wanted is None else ("time_s", *wanted), check=_BlockCheck(samples))
    except (ValueError, UnicodeDecodeError) as exc:
        raise JsbnavError(f"{samples}: not a jsbnav samples table ({type(exc).__name__}: {exc})") from None
    if "time_s" not in cols or cols["time_s"].size == 0:
        raise JsbnavError(f"{samples}: has no samples")
    missing = [name for name in wanted or () if name not in cols and name not in _OPTIONAL_COLUMNS]
    if missing:
        raise JsbnavError(f"{samples}: not a jsbnav samples table: no column {', '.join(missing)}")
    if wanted is not None and "time_s" not in wanted:
        del cols["time_s"]
    return RunFolder(folder, summary, cols, period, start, end, cut_rows(samples))


class _BlockCheck:
    """What a monitor or a score reads must be what a run writes: finite numbers, times
    increasing, labels in range; else one line naming the column and the row (a NaN would make
    a monitor silently blind). Called with each block of the table's rows, every column, in order."""

    def __init__(self, path: Path):
        self.path = path
        self._last_time: np.ndarray = np.empty(0)  # the previous block's last time: times increase across blocks too

    def __call__(self, first_row: int, block: dict[str, np.ndarray]) -> None:
        path = self.path
        for name, a in block.items():
            # a measured value may be missing (empty or NaN: no measurement, which the monitors step through)
            if name.endswith(_MAY_BE_MINUS_INF):  # J/S of no jammer is -inf dB (jsbnav.sns.jamming)
                bad = np.flatnonzero(np.isnan(a) | (a == np.inf))
                if bad.size:
                    raise JsbnavError(f"{path}: {name} must be finite or -inf, got {a[bad[0]].item()!r} on data row {first_row + bad[0] + 1}")
                continue
            bad = np.flatnonzero(np.isinf(a) if _MAY_BE_MISSING(name) else ~np.isfinite(a))
            if bad.size:
                raise JsbnavError(f"{path}: {name} must be finite{' or empty' if _MAY_BE_MISSING(name) else ''}, "
                                  f"got {a[bad[0]].item()!r} on data row {first_row + bad[0] + 1}")
            if name.endswith("failure_indicator") or name.endswith("_scheduled"):
                bad = np.flatnonzero((a != 0) & (a != 1))
                if bad.size:
                    raise JsbnavError(f"{path}: {name} must be 0 or 1, got {a[bad[0]].item()!r} on data row {first_row + bad[0] + 1}")
            if name.endswith("variance_state"):
                bad = np.flatnonzero((a < 0) | (a != np.round(a)))
                if bad.size:
                    raise JsbnavError(f"{path}: {name} must be a state index >= 0, got {a[bad[0]].item()!r} "
                                      f"on data row {first_row + bad[0] + 1}")
        if "time_s" not in block:
            return
        t = np.concatenate((self._last_time, block["time_s"]))
        offset = first_row - self._last_time.size  # t[i] is data row offset + i + 1
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise JsbnavError(f"{path}: time_s must increase, got {t[bad[0] + 1].item()!r} after {t[bad[0]].item()!r} "
                              f"on data row {offset + bad[0] + 2}")
        self._last_time = t[-1:]


_MAY_BE_MINUS_INF = ("jam_js_db",)  # column names (a second receiver's too) whose "none" is -inf


def _MAY_BE_MISSING(name: str) -> bool:
    # what the receiver reported is NaN where it reported nothing (no fix, a withheld fix: docs/faults.md)
    return name.startswith(("measured_", "gps2_measured_", "reported_", "gps2_reported_"))


FAILURE_MODEL_HINT = "give the detector one (--mtbf, --mttr, --jump-std; in a suite mtbf_s, mttr_s, jump_std_mps)"


def model_for(sns, reference, *, kinds: Sequence[str] = (), mtbf_s=None, mttr_s=None, jump_std_mps=None,
              measurement_variance_m2ps2=0.0, label: str = "") -> ResidualModel:
    """The design model from the two channels' params, with the command line's overrides, checked
    for what the monitors ``kinds`` need; a JsbnavError that says where the missing piece goes."""
    if reference is None:
        raise JsbnavError(f"{label}has no reference speed: a monitor needs one; give the scenario a [sns.reference_speed] table")
    try:
        model = ResidualModel.from_params(sns, reference, mean_time_between_failures_s=mtbf_s, mean_time_to_recover_s=mttr_s,
                                          jump_std_mps=jump_std_mps, measurement_variance_m2ps2=measurement_variance_m2ps2)
    except ConfigError as exc:
        raise JsbnavError(f"{label}monitor design: {exc}") from None
    if "imm" in kinds:
        try:
            model.check_failure_model()
        except ConfigError as exc:
            raise JsbnavError(f"{label}sns.ground_speed.{exc.field} {exc.detail}: {FAILURE_MODEL_HINT}") from None
    return model


def monitor_run(run: RunFolder, spec: MonitorSpec, **design) -> tuple[list[float], np.ndarray, ResidualModel]:
    """(alarm times, statistic per sample, design model) of a monitor on a run folder."""
    sns = run.summary["scenario"]["sns"]
    try:
        reference = params_from_resolved(sns[REFERENCE_SPEED.name]) if REFERENCE_SPEED.name in sns else None
        ground = params_from_resolved(sns[GROUND_SPEED.name])
    except ConfigError as exc:
        raise JsbnavError(f"{run.path / 'summary.json'}: {exc}") from None
    model = model_for(ground, reference, kinds=(spec.kind,), label=f"{run.path}: ", **design)
    c = run.columns
    if REFERENCE_SPEED.measured_column not in c:
        raise JsbnavError(f"{run.path / 'samples.csv'}: not a jsbnav samples table: no column {REFERENCE_SPEED.measured_column}, "
                          "though its summary's scenario has a reference speed")
    alarms, stat = run_monitor(spec, model, c["time_s"], c[GROUND_SPEED.measured_column], c[REFERENCE_SPEED.measured_column],
                               measured_samples(c))
    return alarms, stat, model


def measured_samples(columns: dict[str, np.ndarray]) -> np.ndarray | None:
    """Which rows are measurements a monitor may use (None: all of them). A row is not one when the
    receiver had no fix (``receiver_state`` 2: it reported no speed, whatever the table's model
    column says the speed error was) or when either speed is missing (an empty field or NaN)."""
    gnss = np.asarray(columns[GROUND_SPEED.measured_column], dtype=float)
    reference = np.asarray(columns[REFERENCE_SPEED.measured_column], dtype=float)
    ok = ~np.isnan(gnss) & ~np.isnan(reference)
    if "receiver_state" in columns:
        ok &= np.asarray(columns["receiver_state"]) != RECEIVER_NO_FIX
    return None if ok.all() else ok


def online_model(scenario, spec: MonitorSpec, label: str, **design) -> ResidualModel:
    """The live monitor's design: the scenario being flown, and the link's 1 cm/s quantization as
    white noise of variance q^2 / 12."""
    return model_for(scenario.ground_speed, scenario.sns.get(REFERENCE_SPEED.name), kinds=(spec.kind,), label=label,
                     measurement_variance_m2ps2=LINK_QUANTUM_MPS**2 / 12.0, **design)


def write_alarms(path: Path, kind: str, alarms: list[float]) -> None:
    try:
        with Path(path).open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["time_s", "monitor"])
            for t in alarms:
                w.writerow([repr(float(t)), kind])
    except OSError as exc:
        raise JsbnavError(f"{path}: cannot write the alarms: {exc.strerror}") from None


# -- online ------------------------------------------------------------------------------------

@dataclass
class LinkStats:
    pairs: int = 0
    alarms: list[float] = field(default_factory=list)
    gaps: int = 0  # consecutive pairs further apart than one sample period
    missing: int = 0  # samples in those gaps, stepped through (at most MAX_SKIPPED_SAMPLES a gap)
    gnss_messages: int = 0  # GPS_RAW_INT, HIL_GPS, GPS_INPUT with a speed
    reference_messages: int = 0  # NAMED_VALUE_FLOAT ref_speed from component 26
    garbage_bytes: int = 0  # bytes on the link that were not MAVLink

    def why_nothing(self, url: str) -> str:
        """Why no sample was monitored, for the closing line."""
        if not self.messages:
            what = f"{self.garbage_bytes} bytes that are not MAVLink" if self.garbage_bytes else "nothing"
            return f"{what} arrived on {url} (is the run streaming to it?)"
        if not self.gnss_messages:
            return f"{self.messages} MAVLink message(s) but no GNSS speed (GPS_RAW_INT, HIL_GPS or GPS_INPUT)"
        if not self.reference_messages:
            return (f"{self.gnss_messages} GNSS speed(s) but no NAMED_VALUE_FLOAT ref_speed from component 26: "
                    "the scenario flown needs [sns.reference_speed]")
        return "the GNSS and reference speeds never fell on the same sample (a different receiver rate?)"
    messages: int = 0
    clamped: int = 0  # pairs left out: the receiver reported 0 m/s, its clamp of a negative W_m


MAX_SKIPPED_SAMPLES = 100_000
"""A gap longer than this is stepped through this many samples only: by then every filter has long
forgotten the samples before the gap (its time constants are seconds), and a link that comes back
after a day must not cost a day of predictions."""


MAX_PENDING_HALVES = 1000  # samples waiting for their other half, per half


class LinkMonitor:
    """Turns received messages into monitor updates and alarm packets (no transport: testable)."""

    def __init__(self, monitor, sample_period_s: float, start_unix_s: float, system_id: int = 1,
                 component_id: int = MONITOR_COMPONENT_ID):
        self.monitor = monitor
        self.period_s = sample_period_s
        self.epoch_us = round(start_unix_s * 1e6)  # until SYSTEM_TIME says otherwise
        self._gnss: dict[int, float] = {}  # by sample index k
        self._ref: dict[int, float] = {}
        self._last_k: int | None = None
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.stats = LinkStats()

    def _pack(self, message) -> bytes:
        return pack_message(message, self._mav)

    def handle(self, msg) -> list[bytes]:
        """One received message; returns the packets to send back (alarms)."""
        kind = msg.get_type()
        comp = msg.get_srcComponent()
        self.stats.messages += 1
        if comp == TRUTH_COMPONENT_ID:
            return []  # the ground truth is for scoring, never for the monitor
        if kind == "SYSTEM_TIME" and msg.time_unix_usec:
            self.epoch_us = msg.time_unix_usec - msg.time_boot_ms * 1000  # to the ms: time_boot_ms is rounded
        elif kind == "GPS_RAW_INT" or (kind == "HIL_GPS" and msg.id == 0):  # GPS 1: a second receiver's is HIL_GPS id 1
            if msg.vel == 65535 or msg.fix_type < 2:  # no fix, no speed
                return []
            self.stats.gnss_messages += 1
            self._gnss[self._sample((msg.time_usec - self.epoch_us) / 1e6)] = msg.vel / 100.0
        elif kind == "GPS_INPUT" and msg.gps_id == 0:
            if msg.fix_type < 2:
                return []
            self.stats.gnss_messages += 1
            self._gnss[self._sample((msg.time_usec - self.epoch_us) / 1e6)] = math.hypot(msg.vn, msg.ve)
        elif kind == "NAMED_VALUE_FLOAT" and comp == REFERENCE_COMPONENT_ID and msg.name == REFERENCE_NAME:
            self.stats.reference_messages += 1
            self._ref[self._sample(msg.time_boot_ms / 1e3)] = msg.value
        else:
            return []
        return self._run_pairs()

    def _sample(self, t_s: float) -> int:
        """The sample a time on the link belongs to (its rounding, a ms at most, is far below half a period)."""
        return round(t_s / self.period_s)

    def _run_pairs(self) -> list[bytes]:
        out = []
        for k in sorted(set(self._gnss) & set(self._ref)):
            w_sns, w_ref = self._gnss.pop(k), self._ref.pop(k)
            if self._last_k is not None and k <= self._last_k:
                continue  # older than what the monitor has seen: it cannot go back
            missing = 0 if self._last_k is None else k - self._last_k - 1
            if missing > 0:
                self.stats.gaps += 1
                for _ in range(min(missing, MAX_SKIPPED_SAMPLES)):
                    self.monitor.skip()
                self.stats.missing += missing
            self._last_k = k
            if w_sns == 0.0:
                # A receiver never reports a negative speed (jsbnav.sns.receiver): a 0 stands for any W_m <= 0,
                # and feeding it would bias the residual near standstill. Such a sample is stepped through, as a lost one.
                self.stats.clamped += 1
                self.monitor.skip()
                continue
            self.stats.pairs += 1
            t_s = k * self.period_s
            if self.monitor.update(t_s, w_sns, w_ref):
                self.stats.alarms.append(t_s)
                out.append(self._pack(mavlink2.MAVLink_named_value_int_message(round(t_s * 1e3), ALARM_NAME.encode("ascii"), 1)))
                text = f"{ALARM_TEXT} {self.monitor.kind} t={t_s:.1f}s stat={self.monitor.statistic:.3g}"
                out.append(self._pack(mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_WARNING, text[:50].encode("ascii"))))
        for pending in (self._gnss, self._ref):
            if self._last_k is not None:  # halves of pairs that can no longer complete
                for k in [k for k in pending if k <= self._last_k]:
                    del pending[k]
            while len(pending) > MAX_PENDING_HALVES:  # one half never comes (no reference on the link): bounded
                del pending[min(pending)]
        return out


def serve(url: str, spec: MonitorSpec, model: ResidualModel, *, start_unix_s: float, idle_s: float = 5.0,
          report: Callable[[str], None] = print, ready: Callable[[], None] | None = None,
          clock: Callable[[], float] = time.monotonic) -> LinkStats:
    """Run the monitor on a link until it has been idle for ``idle_s`` after data arrived."""
    link = open_link(url, lambda u, m: report(f"{u}: {m}"), clock)
    consumer = LinkMonitor(make_monitor(spec, model), model.sample_period_s, start_unix_s)
    reader = MessageReader()
    last = None
    try:
        if ready is not None:
            ready()
        while True:
            chunks = link.receive_chunks()
            now = clock()
            if not chunks:
                if last is not None and now - last > idle_s:
                    break
                time.sleep(0.002)
                continue
            last = now
            for peer, data in chunks:
                messages, garbage = reader.decode(peer, data)
                consumer.stats.garbage_bytes += garbage
                for msg in messages:
                    for packet in consumer.handle(msg):
                        link.send(packet)
    finally:
        link.close()
    return consumer.stats
