"""The run's pictures, drawn from its samples table in bounded memory.

- ``ground_speed.png`` (:func:`plot_run`): true and measured ground speed with the failures
  shaded, the variance state below.
- ``track.png`` (:func:`plot_track`), for a run with positions: where the aircraft went (the
  truth), where the receiver said it was, and, when an autopilot flew, where the autopilot thought
  it was (its GLOBAL_POSITION_INT in the run's telemetry log), north and east in metres from the
  first true position; the fault windows marked on the true track.

Both read the table a block of rows at a time (:func:`jsbnav.records.reading.iter_blocks`) and
keep only what a pixel can show (:mod:`jsbnav.records.decimate`: each bucket's first, last,
smallest and largest values; bands at least a pixel wide), so a flight of days plots in the memory
of one of minutes.

**The track's plane.** North and east are a flat-earth local tangent plane at the first true
position (phi0, lambda0): north = (phi - phi0) / (dphi/dm), east = (lambda - lambda0) / (dlambda/dm),
with the WGS-84 metres-per-degree at phi0 (meridian radius M = a (1 - e^2) / (1 - e^2 sin^2 phi0)^1.5,
prime-vertical radius N = a / sqrt(1 - e^2 sin^2 phi0), times cos phi0 for east:
:func:`jsbnav.units.degrees_latitude_per_m`, the conversion the position channels use), on the
ellipsoid. Its scale error grows with the distance from the start (about 0.2 % of east at 10 km
north at mid latitudes): a picture, not a geodetic tool. The receiver's position is the truth plus
its position error in metres (``north_position_error_m``, ``east_position_error_m``, and the drift
``north_drift_m``, ``east_drift_m`` of a receiver that integrates its velocity): exactly what it
added to the true latitude and longitude (:func:`jsbnav.sns.receiver.make_fix`); rows without a
fix (``receiver_state`` 2) are left out. A run has positions when a receiver has a position error
(a ``north_position``/``east_position`` channel, or ``position_follows_velocity``) or an
autopilot's estimate is in its telemetry log; a run without makes no track plot.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import JsbnavError
from ..samples import RECEIVER_DEGRADED, RECEIVER_NO_FIX
from ..units import degrees_latitude_per_m, degrees_longitude_per_m
from .decimate import Envelope, Spans
from .reading import iter_blocks, last_row_time_s, table_header
from .rowformat import SECOND_PREFIX

__all__ = ["plot_run", "plot_track", "read_track", "autopilot_estimate", "PIXEL_COLUMNS", "BUCKETS"]

PIXEL_COLUMNS = 1210  # the plots' width: 11 in at 110 dpi
BUCKETS = 2 * PIXEL_COLUMNS  # envelope buckets along the time axis: two per pixel column
_DPI = 110
_NO_FIX, _DEGRADED = RECEIVER_NO_FIX, RECEIVER_DEGRADED  # receiver_state
_SECOND = SECOND_PREFIX  # the second receiver's columns
_MAX_LABELS = 12  # fault windows labelled with their start time on the track; more are marked, not labelled


def _span_s(samples: Path, first_s: float) -> float:
    last = last_row_time_s(samples)
    return (last if last is not None else first_s) - first_s


def plot_run(path: Path, title: str, samples: Path, variance_states: Sequence[float], sample_period_s: float) -> None:
    """Draw ground_speed.png of the table ``samples``; on data matplotlib cannot draw it raises
    (ValueError, OverflowError...) quietly. A receiver with events has its outages and degraded
    spells shaded too."""
    names = ["time_s", "true_ground_speed_mps", "measured_ground_speed_mps", "failure_indicator", "variance_state", "receiver_state"]
    envelope = failure = no_fix = degraded = None
    for _, b in iter_blocks(samples, names):
        t = b["time_s"]
        if envelope is None:
            start_s = float(t[0])
            span_s = _span_s(samples, start_s)
            pixel_s = span_s / PIXEL_COLUMNS
            envelope = Envelope(start_s, start_s + span_s, BUCKETS, 3)
            failure, no_fix, degraded = (Spans(sample_period_s, pixel_s) for _ in range(3))
        envelope.add(t, b["true_ground_speed_mps"], b["measured_ground_speed_mps"], b["variance_state"])
        failure.add(t, b["failure_indicator"] == 1)
        if "receiver_state" in b:
            no_fix.add(t, b["receiver_state"] == _NO_FIX)
            degraded.add(t, b["receiver_state"] == _DEGRADED)
    if envelope is None:
        raise ValueError(f"{samples}: no samples to plot")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow chatter on extreme data; the caller reports failures
        _plot(path, title, envelope.rows(), failure.spans(), no_fix.spans(), degraded.spans(), variance_states)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; never a window
    import matplotlib.pyplot as plt

    return plt


def _plot(path: Path, title: str, rows, failures, no_fix, degraded, variance_states) -> None:
    plt = _pyplot()
    time_s, true_mps, measured_mps, state = rows
    fig, (ax_w, ax_s) = plt.subplots(
        2, 1, sharex=True, figsize=(PIXEL_COLUMNS / _DPI, 6.5), gridspec_kw={"height_ratios": [3, 1]}, constrained_layout=True
    )
    try:
        for i, (a, b) in enumerate(failures):
            for ax in (ax_w, ax_s):
                ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0, label="failure (λ = 1)" if (i == 0 and ax is ax_w) else None)
        for spans, color, label in ((no_fix, "tab:gray", "no fix (outage)"), (degraded, "tab:orange", "degraded fix")):
            for i, (a, b) in enumerate(spans):
                ax_w.axvspan(a, b, color=color, alpha=0.25, lw=0, hatch="//", label=label if i == 0 else None)
        ax_w.plot(time_s, measured_mps, color="tab:blue", lw=0.7, label="measured W_m (SNS)")
        ax_w.plot(time_s, true_mps, color="black", lw=1.2, label="true W (JSBSim)")
        ax_w.set_ylabel("ground speed (m/s)")
        ax_w.set_title(title)
        ax_w.grid(alpha=0.3)
        ax_w.legend(loc="best", fontsize=8)
        ax_s.step(time_s, state, where="post", color="tab:purple", lw=1.0)
        ax_s.set_yticks(range(len(variance_states)))
        ax_s.set_yticklabels([f"{i}: σ={math.sqrt(v):.3g}" for i, v in enumerate(variance_states)], fontsize=8)
        ax_s.set_ylim(-0.5, len(variance_states) - 0.5)
        ax_s.set_ylabel("variance state")
        ax_s.set_xlabel("time (s)")
        ax_s.grid(alpha=0.3)
        fig.savefig(path, dpi=_DPI)
    finally:
        plt.close(fig)


# -- the track ------------------------------------------------------------------------------------

class _Plane:
    """The flat-earth local tangent plane at (latitude0, longitude0) of the module docstring."""

    def __init__(self, latitude0_deg: float, longitude0_deg: float):
        self.latitude0_deg, self.longitude0_deg = latitude0_deg, longitude0_deg
        self.m_per_deg_north = 1.0 / degrees_latitude_per_m(latitude0_deg)
        self.m_per_deg_east = 1.0 / degrees_longitude_per_m(latitude0_deg)

    def north_east_m(self, latitude_deg, longitude_deg) -> tuple[np.ndarray, np.ndarray]:
        d_lon = (np.asarray(longitude_deg, dtype=float) - self.longitude0_deg + 180.0) % 360.0 - 180.0  # across the antimeridian
        return (np.asarray(latitude_deg, dtype=float) - self.latitude0_deg) * self.m_per_deg_north, d_lon * self.m_per_deg_east


def _receivers(header: Sequence[str]) -> list[tuple[str, str]]:
    """(column prefix, label) of each receiver with a position error of its own."""
    second = any(name.startswith(_SECOND) for name in header)
    out = []
    for prefix, label in (("", "GPS 1" if second else "receiver"), (_SECOND, "GPS 2")):
        if any(f"{prefix}{what}" in header for what in ("north_position_error_m", "east_position_error_m", "north_drift_m", "east_drift_m")):
            out.append((prefix, label))
    return out


def _failure_columns(header: Sequence[str], prefix: str) -> list[str]:
    """A receiver's failure indicators, every channel's (not the reference speed's: no part of the receiver)."""
    if prefix:
        return [n for n in header if n.startswith(prefix) and n.endswith("failure_indicator")]
    return [n for n in header if n.endswith("failure_indicator") and not n.startswith((_SECOND, "reference_speed_"))]


class _Marks:
    """A fault window's marks on the track: the true track inside it (an envelope, NaN outside:
    its gaps), and where each window began (the first few, for their labels)."""

    def __init__(self, start_s: float, end_s: float, label: str, color: str, sample_period_s: float):
        self.label, self.color = label, color
        self.envelope = Envelope(start_s, end_s, BUCKETS, 2)
        self.spans = Spans(sample_period_s, (end_s - start_s) / PIXEL_COLUMNS)  # the same windows in time
        self.onsets: list[tuple[float, float, float]] = []  # (time_s, north_m, east_m)
        self.windows = 0
        self._active = False

    def add(self, t, north_m, east_m, active) -> None:
        self.envelope.add(t, np.where(active, north_m, np.nan), np.where(active, east_m, np.nan))
        self.spans.add(t, active)
        rises = np.flatnonzero(np.diff(active.astype(np.int8), prepend=np.int8(self._active)) > 0)
        self.windows += rises.size
        for k in rises[: max(_MAX_LABELS - len(self.onsets), 0)].tolist():
            self.onsets.append((float(t[k]), float(north_m[k]), float(east_m[k])))
        self._active = bool(active[-1])


def plot_track(path: Path, title: str, samples: Path, tlog: Path | None = None,
               warn: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """Draw track.png of the table ``samples`` if the run has positions (module docstring), with
    the autopilot's estimate from ``tlog`` (the run's telemetry log, given when an autopilot flew).
    Returns what the summary's ``files`` say of it: ``{"track": file name or None}``, with
    ``track_error`` when matplotlib could not draw it (said once through ``warn``, never fatal)."""
    path = Path(path)
    try:
        if not _receivers(table_header(samples)) and tlog is None:
            return {"track": None}
        track = read_track(samples)
        estimate = None
        if tlog is not None and Path(tlog).is_file() and track is not None:
            try:
                estimate = autopilot_estimate(tlog, track["plane"], track["span_s"])
            except JsbnavError as exc:  # a log pymavlink cannot read (its readers say so too): the track goes on without it
                warn(f"{tlog}: no autopilot estimate on the track ({type(exc).__name__}: {' '.join(str(exc).split())})")
        if track is None or (not track["measured"] and not estimate):
            return {"track": None}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _draw_track(path, title, track, estimate or {})
    except (ValueError, OverflowError, RuntimeError, MemoryError) as exc:  # matplotlib on extreme data
        warn(f"{path}: no track plot ({type(exc).__name__}: {' '.join(str(exc).split())})")
        return {"track": None, "track_error": f"{type(exc).__name__}: {exc}"}
    return {"track": path.name}


def read_track(samples: Path) -> dict[str, Any] | None:
    """What track.png draws of a samples table, decimated (None: a table without rows): ``plane``
    (its :class:`_Plane`), ``span_s`` (first to last sample), ``true`` (time_s, north_m, east_m),
    ``measured`` and ``error`` (per receiver with a position error: (label, (time_s, north_m,
    east_m)) and (label, (time_s, horizontal error m))), ``marks`` (the fault windows)."""
    header = table_header(samples)
    receivers = _receivers(header)
    fault_columns = {prefix: _failure_columns(header, prefix) for prefix in ("", _SECOND)}
    states = [n for n in (f"{p}receiver_state" for p in ("", _SECOND)) if n in header]
    names = ["time_s", "true_latitude_deg", "true_longitude_deg", *states, *fault_columns[""], *fault_columns[_SECOND],
             *(f"{p}{what}" for p, _ in receivers for what in ("north_position_error_m", "east_position_error_m",
                                                               "north_drift_m", "east_drift_m"))]
    plane = true = None
    measured: dict[str, Envelope] = {}
    error: dict[str, Envelope] = {}
    marks: list[tuple[_Marks, Callable[[dict], np.ndarray]]] = []  # each mark and its window's rows
    for _, b in iter_blocks(samples, names):
        t = b["time_s"]
        if plane is None:
            plane = _Plane(float(b["true_latitude_deg"][0]), float(b["true_longitude_deg"][0]))
            start_s = float(t[0])
            span_s = _span_s(samples, start_s)
            end_s = start_s + span_s
            true = Envelope(start_s, end_s, BUCKETS, 2)
            measured = {prefix: Envelope(start_s, end_s, BUCKETS, 2) for prefix, _ in receivers}
            two = any(n.startswith(_SECOND) for n in header)
            error = {prefix: Envelope(start_s, end_s, BUCKETS, 1) for prefix, _ in receivers}
            period_s = float(t[1] - t[0]) if t.size > 1 else 0.0
            marks = [(_Marks(start_s, end_s, "GPS 1 failure (λ = 1)" if two else "failure (λ = 1)", "tab:red", period_s),
                      lambda b: _any_equal(b, fault_columns[""], 1))]
            if two:
                marks.append((_Marks(start_s, end_s, "GPS 2 failure (λ = 1)", "tab:purple", period_s),
                              lambda b: _any_equal(b, fault_columns[_SECOND], 1)))
            if states:
                marks += [(_Marks(start_s, end_s, "no fix (outage)", "tab:gray", period_s), lambda b: _any_equal(b, states, _NO_FIX)),
                          (_Marks(start_s, end_s, "degraded fix", "tab:orange", period_s), lambda b: _any_equal(b, states, _DEGRADED))]
        north, east = plane.north_east_m(b["true_latitude_deg"], b["true_longitude_deg"])
        true.add(t, north, east)
        for prefix, _ in receivers:
            n_m = north + sum(b[f"{prefix}{w}"] for w in ("north_position_error_m", "north_drift_m") if f"{prefix}{w}" in b)
            e_m = east + sum(b[f"{prefix}{w}"] for w in ("east_position_error_m", "east_drift_m") if f"{prefix}{w}" in b)
            state = b.get(f"{prefix}receiver_state")
            if state is not None:  # no fix: the receiver said nothing
                n_m, e_m = np.where(state == _NO_FIX, np.nan, n_m), np.where(state == _NO_FIX, np.nan, e_m)
            measured[prefix].add(t, n_m, e_m)
            error[prefix].add(t, np.hypot(n_m - north, e_m - east))
        for mark, window in marks:
            mark.add(t, north, east, window(b))
    if plane is None:
        return None
    return {"plane": plane, "span_s": span_s, "true": true.rows(), "measured": [(label, measured[p].rows()) for p, label in receivers],
            "error": [(label, error[p].rows()) for p, label in receivers], "marks": [mark for mark, _ in marks]}


def _any_equal(block: dict, names: Sequence[str], value: int) -> np.ndarray:
    """Rows where any of the columns ``names`` equals ``value``."""
    rows = next(iter(block.values())).shape
    return np.logical_or.reduce([block[n] == value for n in names]) if names else np.zeros(rows, dtype=bool)


def autopilot_estimate(tlog: Path, plane: _Plane, span_s: float) -> dict[str, tuple[np.ndarray, ...]]:
    """label -> (time_s, north_m, east_m) of each autopilot's position estimate in a telemetry log:
    GLOBAL_POSITION_INT (lat, lon in degE7) of every source whose HEARTBEAT names ArduPilot or PX4,
    on ``plane``, decimated over ``span_s`` from its first message; fixes at (0, 0), which an
    estimator sends before it has a position, left out. Read one message at a time."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from ..mavlink.tlog import read_tlog

    names = {mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot", mavlink2.MAV_AUTOPILOT_PX4: "PX4"}
    autopilots: dict[tuple[int, int], str] = {}
    envelopes: dict[tuple[int, int], Envelope] = {}
    pending: dict[tuple[int, int], list[tuple[float, float, float]]] = {}

    def flush(source, rows) -> None:
        t, lat, lon = (np.array(c, dtype=float) for c in zip(*rows))
        north, east = plane.north_east_m(lat * 1e-7, lon * 1e-7)
        if source not in envelopes:
            envelopes[source] = Envelope(float(t[0]), float(t[0]) + span_s, BUCKETS, 2)
        envelopes[source].add(t, north, east)
        rows.clear()

    for m in read_tlog(tlog, ["HEARTBEAT", "GLOBAL_POSITION_INT"], dialect="ardupilotmega"):
        source = (m.get_srcSystem(), m.get_srcComponent())
        if m.get_type() == "HEARTBEAT":
            if m.autopilot in names:
                autopilots.setdefault(source, names[m.autopilot])
        elif m.lat or m.lon:
            rows = pending.setdefault(source, [])
            rows.append((m._timestamp, m.lat, m.lon))
            if len(rows) >= 4096:
                flush(source, rows)
    for source, rows in pending.items():
        if rows:
            flush(source, rows)
    several = len([s for s in autopilots if s in envelopes]) > 1
    return {f"{autopilots[s]} estimate" + (f" ({s[0]}:{s[1]})" if several else ""): e.rows()
            for s, e in envelopes.items() if s in autopilots}


def _draw_track(path: Path, title: str, track: dict[str, Any], estimate: dict[str, tuple[np.ndarray, ...]]) -> None:
    """The track above (north up, east right, equal scales); below, each receiver's horizontal
    position error against time, where metres show that the track's kilometres hide."""
    plt = _pyplot()
    errors = track["error"]
    fig, axes = plt.subplots(2 if errors else 1, 1, figsize=(PIXEL_COLUMNS / _DPI, 10.0 if errors else 8.0), constrained_layout=True,
                             gridspec_kw={"height_ratios": [3, 1]} if errors else None, squeeze=False)
    ax = axes[0][0]
    receiver_colors = ("tab:blue", "tab:cyan")
    try:
        _, true_n, true_e = track["true"]
        for mark in track["marks"]:
            _, n, e = mark.envelope.rows()
            if mark.windows:
                ax.plot(e, n, color=mark.color, lw=7, alpha=0.4, solid_capstyle="butt", label=f"{mark.label}: {mark.windows} window(s)")
            for t, on, oe in mark.onsets:
                ax.plot(oe, on, marker="o", ms=5, color=mark.color, mec="black", mew=0.5)
                ax.annotate(f"{t:g} s", (oe, on), textcoords="offset points", xytext=(6, 6), fontsize=7, color="black")
        ax.plot(true_e, true_n, color="black", lw=1.2, label="true (JSBSim)")
        for (label, (_, n, e)), color in zip(track["measured"], receiver_colors):
            ax.plot(e, n, color=color, lw=0.7, label=f"{label}: measured")
        for (label, (_, n, e)), color in zip(estimate.items(), ("tab:green", "tab:olive", "tab:brown")):
            ax.plot(e, n, color=color, lw=1.0, ls="--", label=label)
        ax.plot([0.0], [0.0], marker="^", ms=9, color="black", ls="none", label="start")
        if true_n.size:
            ax.plot([true_e[-1]], [true_n[-1]], marker="s", ms=7, color="black", mfc="white", ls="none", label="end")
        plane = track["plane"]
        ax.set_title(f"{title}\nnorth and east of {plane.latitude0_deg:.6f}°, {plane.longitude0_deg:.6f}° (flat earth, WGS-84)",
                     fontsize=10)
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if errors:
            ax_err = axes[1][0]
            for mark in track["marks"]:
                for a, b in mark.spans.spans():
                    ax_err.axvspan(a, b, color=mark.color, alpha=0.2, lw=0)
            for (label, (t, distance_m)), color in zip(errors, receiver_colors):
                ax_err.plot(t, distance_m, color=color, lw=0.8, label=f"{label}: |measured - true|")
            ax_err.set_xlabel("time (s)")
            ax_err.set_ylabel("horizontal error (m)")
            ax_err.grid(alpha=0.3)
            ax_err.legend(loc="upper left", fontsize=8)
        fig.savefig(path, dpi=_DPI)
    finally:
        plt.close(fig)
