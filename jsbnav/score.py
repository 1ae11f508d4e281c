"""Scoring a monitor's alarms against a run's ground truth: what no GNSS simulator can tell you.

A *failure episode* is a maximal stretch of samples with lambda = 1 (7): it starts at the onset
sample's time and ends at the first normal sample's time. An alarm *detects* an episode when it
falls in [onset, end + grace); the detection delay is the first such alarm's time minus the
onset. Alarms that detect nothing are *false alarms*. Variance failures are scored the same way
per variance state s >= 1: an episode is a stretch in state s (state 0 is the nominal one).

Alarms come from a CSV with a ``time_s`` column, or from the run's telemetry log: a consumer
reports an alarm as NAMED_VALUE_INT ``sns_alarm`` with value 1 (its ``time_boot_ms`` is the
simulated time) or as a STATUSTEXT starting with ``JSBNAV ALARM`` (timed by the log's stamp).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import JsbnavError

__all__ = ["Episode", "episodes", "score", "read_alarm_csv", "read_alarm_tlog", "ALARM_NAME", "ALARM_TEXT"]

ALARM_NAME = "sns_alarm"  # NAMED_VALUE_INT name, value 1
ALARM_TEXT = "JSBNAV ALARM"  # STATUSTEXT prefix


@dataclass(frozen=True)
class Episode:
    onset_s: float
    end_s: float  # first sample after the episode (or the last sample's time + one period)


def episodes(time_s: Sequence[float], active: Sequence[bool], sample_period_s: float) -> list[Episode]:
    """Maximal stretches of samples where ``active`` holds."""
    out, start = [], None
    for t, a in zip(time_s, active):
        if a and start is None:
            start = t
        elif not a and start is not None:
            out.append(Episode(start, t))
            start = None
    if start is not None:
        out.append(Episode(start, time_s[-1] + sample_period_s))
    return out


def _nearest_rank(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[max(0, math.ceil(q * len(v)) - 1)]


def _score_episodes(eps: list[Episode], alarms: list[float], grace_s: float) -> tuple[dict[str, Any], set[int]]:
    used: set[int] = set()
    rows, delays = [], []
    for e in eps:
        hits = [i for i, a in enumerate(alarms) if e.onset_s <= a < e.end_s + grace_s]
        used.update(hits)
        first = alarms[hits[0]] if hits else None
        delay = first - e.onset_s if first is not None else None
        if delay is not None:
            delays.append(delay)
        rows.append({"onset_s": e.onset_s, "end_s": e.end_s, "first_alarm_s": first, "delay_s": delay})
    detected = sum(1 for r in rows if r["delay_s"] is not None)
    return {
        "episodes": len(eps),
        "detected": detected,
        "missed": len(eps) - detected,
        "detection_probability": detected / len(eps) if eps else None,
        "delay_mean_s": sum(delays) / len(delays) if delays else None,
        "delay_p95_s": _nearest_rank(delays, 0.95) if delays else None,
        "delay_max_s": max(delays) if delays else None,
        "per_episode": rows,
    }, used


def score(time_s: Sequence[float], failure: Sequence[int], variance_state: Sequence[int], alarms: Sequence[float],
          sample_period_s: float, grace_s: float = 0.0) -> dict[str, Any]:
    """The figures of the module docstring, as a dict (JSON-ready)."""
    if not time_s:
        raise JsbnavError("no samples to score")
    if grace_s < 0 or not math.isfinite(grace_s):
        raise JsbnavError(f"grace must be a finite time >= 0 s, got {grace_s!r}")
    alarms = sorted(float(a) for a in alarms)
    flight_h = (time_s[-1] - time_s[0] + sample_period_s) / 3600.0
    result, used = _score_episodes(episodes(time_s, [bool(x) for x in failure], sample_period_s), alarms, grace_s)
    by_state = {}
    for s in sorted(set(variance_state) - {0}):
        by_state[str(s)], hits = _score_episodes(episodes(time_s, [v == s for v in variance_state], sample_period_s), alarms, grace_s)
        used |= hits
    false_alarms = [a for i, a in enumerate(alarms) if i not in used]
    return {
        "flight_hours": flight_h,
        "alarms": len(alarms),
        "grace_s": grace_s,
        "failures": result,
        "variance_states": by_state,
        "false_alarms": len(false_alarms),
        "false_alarms_per_flight_hour": len(false_alarms) / flight_h,
        "false_alarm_times_s": false_alarms,
    }


def read_alarm_csv(path: Path) -> list[float]:
    """Alarm times from a CSV with a ``time_s`` column (other columns are ignored)."""
    try:
        with Path(path).open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or "time_s" not in reader.fieldnames:
                raise JsbnavError(f"{path}: an alarm table needs a time_s column")
            out = []
            for n, row in enumerate(reader, start=2):
                try:
                    t = float(row["time_s"])
                except (TypeError, ValueError):
                    raise JsbnavError(f"{path}: line {n}: time_s must be a number, got {row['time_s']!r}") from None
                if not math.isfinite(t):
                    raise JsbnavError(f"{path}: line {n}: time_s must be finite, got {row['time_s']!r}")
                out.append(t)
            return out
    except FileNotFoundError:
        raise JsbnavError(f"{path}: alarm file not found") from None
    except UnicodeDecodeError:
        raise JsbnavError(f"{path}: not a text CSV") from None


def read_alarm_tlog(path: Path, start_unix_s: float) -> list[float]:
    """Alarm times reported by consumers in a telemetry log (see the module docstring)."""
    from pymavlink import mavutil

    if not Path(path).is_file():
        raise JsbnavError(f"{path}: telemetry log not found")
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := log.recv_match(type=["NAMED_VALUE_INT", "STATUSTEXT"])) is not None:
        if m.get_type() == "NAMED_VALUE_INT" and m.name == ALARM_NAME and m.value == 1:
            out.append(m.time_boot_ms / 1000.0)
        elif m.get_type() == "STATUSTEXT" and m.text.startswith(ALARM_TEXT):
            out.append(round(m._timestamp - start_unix_s, 6))
    return out
