"""The autopilot as an integrity monitor: alarms from its own navigation filter, read from the run's telemetry log.

An autopilot's estimator decides whether a GNSS measurement gets into the aircraft's state: it
tests each one against its prediction (the innovation test ratio: the squared innovation over
its gate times its variance; above 1 the measurement is rejected) and says so on MAVLink. From
the autopilot's own messages in the run's ``telemetry.tlog`` this module derives, on the run's
sample times, a per-sample *rejecting* state for each rule below; an alarm is the sample where a
rule's state turns on (an event, as for jsbnav's monitors), scored by :mod:`jsbnav.monitors.score`.

Rules (``RULES``; each message held until the next of its kind, as a ground station shows it):

- ``velocity``: the GNSS velocity test ratio is at least 1. ArduPilot (EKF3): EKF_STATUS_REPORT
  ``velocity_variance``, which is sqrt(velTestRatio) of the primary core (AP_NavEKF3_Outputs.cpp
  ``getVariances``). PX4 (EKF2): ESTIMATOR_STATUS ``vel_ratio``, the square root of the largest
  GNSS velocity test ratio (``Ekf::get_innovation_test_status``), as EKF3's is.
- ``position``: the horizontal position test ratio is at least 1 (``pos_horiz_variance``;
  ``pos_horiz_ratio``).
- ``glitch_flag``: the estimator's own "GNSS faulty" flag (``GLITCH_FLAGS``): EKF_STATUS_REPORT's
  EKF_GPS_GLITCHING (ArduPilot sets it about 1 s after the test ratios stop passing and clears it
  after 10 s of passing), ESTIMATOR_STATUS's ESTIMATOR_GPS_GLITCH (PX4).
- ``position_lost``: the estimator no longer has an absolute horizontal position (the flag
  EKF_POS_HORIZ_ABS / ESTIMATOR_POS_HORIZ_ABS, on since it first had one, is off): it dead-reckons
  or holds a constant position (EKF3 sets EKF_CONST_POS_MODE then), having lost or dropped the GNSS.
- ``gps_fix``: the autopilot's own GPS_RAW_INT (its GPS driver's view, not jsbnav's fix) says less
  than a 3D fix: it has declared its GPS fix lost (jamming, an outage).
- ``messages``: a STATUSTEXT that says the estimator distrusts or lost the GNSS (``MESSAGES``:
  ArduPilot's lane switch, "stopped aiding", resets, "EKF variance", "GPS n: Bad fix"; PX4's "GNSS
  data fusion stopped", its spoofing and jamming texts and failsafe texts); the sample it arrived in
  is rejecting. Neither autopilot says anything when it merely rejects a GNSS velocity (EKF3 and
  EKF2 have no such text), so this rule is for losses.
- ``any``: any of them: the autopilot noticed.

Beside the rules, the autopilot's own position estimate (GLOBAL_POSITION_INT lat, lon: its
filter's) and what it says of its GPS (GPS_RAW_INT fix type), which :mod:`jsbnav.monitors.drag`
scores against the truth: how far a fault dragged its estimate and the aircraft.

Beside the alarms, the *leak* (:func:`leaks`): how far the autopilot's own ground-speed
estimate (GLOBAL_POSITION_INT vx, vy: its filter's NED velocity) moved from the true ground
speed during each failure, in the direction of the fault, against the fault the receiver showed
(the table's measured minus true speed). A filter that rejects the GNSS speed keeps its leak
near 0; one that accepts it follows the fault (leak fraction near 1).

Times are the run's: a message's tlog stamp minus the run's start (jsbnav logs it when it reads
it, at most a sample period after the autopilot sent it, in simulated time).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import JsbnavError
from ..sns.channels import GROUND_SPEED
from .score import SCORE_COLUMNS, GroundTruth, score_truth

__all__ = ["AUTOPILOTS", "AUTOPILOT_COLUMNS", "RULES", "MESSAGES", "GLITCH_FLAGS", "REJECT_RATIO", "THREE_D_FIX",
           "AutopilotTelemetry", "read_autopilot_telemetry", "rule_states", "alarms_from_state", "recovery_times", "leaks",
           "score_autopilot"]

AUTOPILOTS = {3: "ardupilot", 12: "px4"}  # HEARTBEAT.autopilot: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
AUTOPILOT_COLUMNS = (*SCORE_COLUMNS, "true_ground_speed_mps", GROUND_SPEED.measured_column)  # what score_autopilot reads of a table
RULES = ("velocity", "position", "glitch_flag", "position_lost", "gps_fix", "messages", "any")
THREE_D_FIX = 3  # GPS_FIX_TYPE_3D_FIX: below it (GPS_RAW_INT fix_type) the autopilot has no 3D fix
REJECT_RATIO = 1.0  # an innovation test ratio at or above this: the measurement is rejected

# The STATUSTEXTs that say the estimator distrusts or lost the GNSS, per autopilot (regular
# expressions, searched case-sensitively; read from the sources of the versions in ../shared/sitl).
MESSAGES: dict[str, tuple[str, ...]] = {
    "ardupilot": (
        r"EKF3 lane switch",        # AP_NavEKF3.cpp: "EKF3 lane switch %u": the primary core changed
        r"EKF3 IMU\d+ stopped aiding",  # AP_NavEKF3_Control.cpp: no position or velocity source left
        r"EKF3 IMU\d+ forced reset",    # AP_NavEKF3_core.cpp: the core re-initialised
        r"EKF3 IMU\d+ emergency yaw reset",  # AP_NavEKF3_Control.cpp: yaw reset from the GSF, the GNSS velocity innovations failing
        r"GPS \d+: Bad fix",            # AP_Arming (its GPS check, "PreArm: GPS 1: Bad fix"): sent while disarmed only
        r"EKF variance",            # ArduPlane/ekf_check.cpp: its EKF failsafe (VTOL modes only)
        r"AHRS: DCM active",        # AP_AHRS.cpp: the EKF given up for DCM
    ),
    "px4": (  # commander's HealthAndArmingChecks/checks/estimatorCheck.cpp and failsafe/framework.cpp
        r"GNSS data fusion stopped",
        r"GNSS signal (?:spoofed|jammed)",
        r"GPS signal spoofed",          # estimatorCheck.cpp: sensor_gps.spoofing_state
        r"GPS reports critical jamming state",
        r"Navigation error: No valid (?:global )?position estimate",  # navigator: the position estimate lost
        r"Position estimate has low accuracy",
        r"Estimated position error is approaching",
        r"Failsafe activated",
    ),
}
# The estimator's own "GNSS is faulty" flag, per autopilot: (message, field, bit). ArduPilot's
# EKF_STATUS_REPORT EKF_GPS_GLITCHING (set about 1 s after the velocity or position test stops
# passing, cleared after 10 s of ratios <= 0.7: AP_NavEKF3_VehicleStatus.cpp); PX4's
# ESTIMATOR_STATUS ESTIMATOR_GPS_GLITCH (EKF2: a GNSS velocity or position test ratio above 1).
GLITCH_FLAGS = {"ardupilot": ("EKF_STATUS_REPORT", "flags", 32768), "px4": ("ESTIMATOR_STATUS", "flags", 1024)}
# The same message's flag of an absolute horizontal position (EKF_POS_HORIZ_ABS; ESTIMATOR_POS_HORIZ_ABS):
# the rules start counting once the estimator first has one (see rule_states).
HORIZONTAL_ABSOLUTE = 16

_RATIOS = {  # (message, field) of each ratio rule, per autopilot
    "ardupilot": {"velocity": ("EKF_STATUS_REPORT", "velocity_variance"), "position": ("EKF_STATUS_REPORT", "pos_horiz_variance")},
    "px4": {"velocity": ("ESTIMATOR_STATUS", "vel_ratio"), "position": ("ESTIMATOR_STATUS", "pos_horiz_ratio")},
}


@dataclass(frozen=True)
class AutopilotTelemetry:
    """What an autopilot said about its estimator during a run (times in run seconds)."""

    autopilot: str  # "ardupilot" or "px4"
    source: tuple[int, int]  # its (system, component)
    ratios: dict[str, tuple[np.ndarray, np.ndarray]]  # rule -> (time_s, test ratio)
    glitch: tuple[np.ndarray, np.ndarray]  # time_s, the GNSS glitch flag (0 or 1)
    ready_s: float | None  # when its estimator first had an absolute horizontal position (None: never)
    texts: tuple[tuple[float, str], ...]  # every STATUSTEXT it sent
    velocity_ned: tuple[np.ndarray, np.ndarray, np.ndarray]  # GLOBAL_POSITION_INT: time_s, north and east velocity (m/s)
    counts: dict[str, int] = field(default_factory=dict)  # messages read, by type
    # GLOBAL_POSITION_INT: time_s, latitude and longitude (deg) of the autopilot's own position estimate
    position: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.empty(0), np.empty(0), np.empty(0))
    horizontal_absolute: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty(0))  # time_s, the flag (0 or 1)
    gps_fix_type: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty(0))  # its GPS_RAW_INT: time_s, fix_type


def _find_source(heartbeats: dict[tuple[int, int], int], wanted: str | None, path: Path) -> tuple[tuple[int, int], str]:
    found = {src: AUTOPILOTS[ap] for src, ap in heartbeats.items() if ap in AUTOPILOTS}
    if wanted is not None:
        found = {src: name for src, name in found.items() if name == wanted}
    if not found:
        what = wanted or " or ".join(AUTOPILOTS.values())
        raise JsbnavError(f"{path}: no {what} autopilot in this telemetry log (no HEARTBEAT of one): "
                          "was the run flown with jsbnav ardupilot or jsbnav px4?")
    if len(found) > 1:
        raise JsbnavError(f"{path}: more than one autopilot in this telemetry log ({sorted(found)}): cannot tell which to score")
    return next(iter(found.items()))


def read_autopilot_telemetry(path: Path, start_unix_s: float, autopilot: str | None = None) -> AutopilotTelemetry:
    """The autopilot's own messages in a run's telemetry log: the one source whose HEARTBEAT names
    ArduPilot or PX4 (``autopilot`` picks one of them when given). One-line errors for a missing,
    unreadable or autopilot-less log."""
    from ..mavlink.tlog import read_tlog

    path = Path(path)
    if autopilot is not None and autopilot not in MESSAGES:
        raise JsbnavError(f"autopilot must be one of {', '.join(MESSAGES)}, got {autopilot!r}")
    wanted = ["HEARTBEAT", "EKF_STATUS_REPORT", "ESTIMATOR_STATUS", "STATUSTEXT", "GLOBAL_POSITION_INT", "GPS_RAW_INT"]
    by_source: dict[tuple[int, int], list] = {}
    heartbeats: dict[tuple[int, int], int] = {}
    for m in read_tlog(path, wanted, dialect="ardupilotmega"):
        src = (m.get_srcSystem(), m.get_srcComponent())
        if m.get_type() == "HEARTBEAT":
            heartbeats.setdefault(src, m.autopilot)
        by_source.setdefault(src, []).append((round(m._timestamp - start_unix_s, 6), m))
    source, name = _find_source(heartbeats, autopilot, path)
    msgs = by_source[source]
    counts: dict[str, int] = {}
    for _, m in msgs:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    ratios = {}
    for rule, (kind, attr) in _RATIOS[name].items():
        rows = [(t, float(getattr(m, attr))) for t, m in msgs if m.get_type() == kind]
        ratios[rule] = (np.array([r[0] for r in rows], dtype=float), np.array([r[1] for r in rows], dtype=float))
    kind, attr, bit = GLITCH_FLAGS[name]
    flags = [(t, float(bool(getattr(m, attr) & bit))) for t, m in msgs if m.get_type() == kind]
    glitch = (np.array([r[0] for r in flags], dtype=float), np.array([r[1] for r in flags], dtype=float))
    ready = [t for t, m in msgs if m.get_type() == kind and getattr(m, attr) & HORIZONTAL_ABSOLUTE]
    texts = tuple((t, m.text) for t, m in msgs if m.get_type() == "STATUSTEXT" and isinstance(m.text, str))
    pos = [(t, m.vx / 100.0, m.vy / 100.0, m.lat * 1e-7, m.lon * 1e-7)  # cm/s -> m/s, degE7 -> deg
           for t, m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    velocity = tuple(np.array([p[i] for p in pos], dtype=float) for i in range(3))
    position = tuple(np.array([p[i] for p in pos], dtype=float) for i in (0, 3, 4))
    absolute = [(t, float(bool(getattr(m, attr) & HORIZONTAL_ABSOLUTE))) for t, m in msgs if m.get_type() == kind]
    fixes = [(t, float(m.fix_type)) for t, m in msgs if m.get_type() == "GPS_RAW_INT"]
    return AutopilotTelemetry(name, source, ratios, glitch, min(ready) if ready else None, texts, velocity, counts, position,
                              _series(absolute), _series(fixes))


def _series(rows: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([r[0] for r in rows], dtype=float), np.array([r[1] for r in rows], dtype=float)


def _held(times: np.ndarray, values: np.ndarray, sample_times: np.ndarray, fill: float) -> np.ndarray:
    """Each sample's value: the last message at or before its time (``fill`` before the first)."""
    if times.size == 0:
        return np.full(sample_times.shape, fill)
    order = np.argsort(times, kind="stable")
    times, values = times[order], values[order]
    i = np.searchsorted(times, sample_times + 1e-9, side="right") - 1
    return np.where(i >= 0, values[np.clip(i, 0, None)], fill)


def _message_samples(texts: Sequence[tuple[float, str]], patterns: Sequence[str], time_s: np.ndarray,
                     sample_period_s: float) -> tuple[np.ndarray, list[tuple[float, str]]]:
    """Per sample: did a matching STATUSTEXT arrive in it ([t_k, t_k + period))? And the matches."""
    state = np.zeros(time_s.shape, dtype=bool)
    hits = []
    regex = re.compile("|".join(f"(?:{p})" for p in patterns)) if patterns else None
    for t, text in texts:
        if regex is None or not regex.search(text):
            continue
        hits.append((t, text))
        k = int(np.searchsorted(time_s, t + 1e-9, side="right")) - 1
        if 0 <= k < time_s.size and t < time_s[k] + sample_period_s + 1e-9:
            state[k] = True
    return state, hits


def rule_states(telemetry: AutopilotTelemetry, time_s: Sequence[float], sample_period_s: float) -> dict[str, np.ndarray]:
    """Per rule (:data:`RULES`), the per-sample rejecting state on the run's sample times.

    Every rule is off until the estimator first has an absolute horizontal position
    (:attr:`AutopilotTelemetry.ready_s`): while it boots and aligns, an autopilot says things
    ("AHRS: DCM active" before EKF3 runs) that are no verdict on the GNSS."""
    t = np.asarray(time_s, dtype=float)
    booting = t < (telemetry.ready_s if telemetry.ready_s is not None else math.inf)
    states = {rule: _held(*telemetry.ratios[rule], t, 0.0) >= REJECT_RATIO for rule in ("velocity", "position")}
    states["glitch_flag"] = _held(*telemetry.glitch, t, 0.0) > 0.5
    states["position_lost"] = _held(*telemetry.horizontal_absolute, t, 1.0) < 0.5  # no report: no verdict
    states["gps_fix"] = _held(*telemetry.gps_fix_type, t, float(THREE_D_FIX)) < THREE_D_FIX
    states["messages"], _ = _message_samples(telemetry.texts, MESSAGES[telemetry.autopilot], t, sample_period_s)
    states["any"] = np.logical_or.reduce([states[rule] for rule in RULES if rule != "any"])
    return {rule: state & ~booting for rule, state in states.items()}


def alarms_from_state(time_s: Sequence[float], state: Sequence[bool]) -> np.ndarray:
    """The samples where ``state`` turns on (an alarm is an event, as for jsbnav's monitors)."""
    t = np.asarray(time_s, dtype=float)
    s = np.asarray(state, dtype=bool)
    return t[s & ~np.concatenate(([False], s[:-1]))]


def recovery_times(truth: GroundTruth, time_s: Sequence[float], state: Sequence[bool]) -> list[float | None]:
    """Per failure episode, how long after its end the rule accepted again: the first sample at
    or after the end with the state off, minus the end (0 when it already accepted at the end;
    None when it rejected to the end of the run)."""
    t = np.asarray(time_s, dtype=float)
    s = np.asarray(state, dtype=bool)
    out: list[float | None] = []
    for e in truth.failures:
        k = int(np.searchsorted(t, e.end_s - 1e-9, side="left"))
        off = np.flatnonzero(~s[k:])
        out.append(float(t[k + off[0]] - e.end_s) if off.size and k < t.size else (0.0 if k >= t.size else None))
    return out


def leaks(telemetry: AutopilotTelemetry, truth: GroundTruth, time_s: Sequence[float], true_speed_mps: Sequence[float],
          measured_speed_mps: Sequence[float]) -> list[dict[str, Any]]:
    """Per failure episode, the autopilot's ground-speed estimate against the truth (module docstring).

    ``fault_mps``: the mean of measured minus true speed over the episode (what the receiver
    showed); ``leak_mean_mps`` / ``leak_max_mps``: the mean and the largest of the estimate's
    error projected on the fault's sign (positive: it moved with the fault); ``leak_fraction``:
    leak_mean / fault. Before the episode, ``baseline_mps``: the mean absolute error of the
    estimate over the 10 s before the onset (its noise when nothing is wrong)."""
    t = np.asarray(time_s, dtype=float)
    true = np.asarray(true_speed_mps, dtype=float)
    measured = np.asarray(measured_speed_mps, dtype=float)
    vt, vn, ve = telemetry.velocity_ned
    if vt.size == 0:
        return [{"onset_s": e.onset_s, "end_s": e.end_s, "fault_mps": None, "leak_mean_mps": None, "leak_max_mps": None,
                 "leak_fraction": None, "baseline_mps": None} for e in truth.failures]
    estimate = _held(vt, np.hypot(vn, ve), t, math.nan)
    error = estimate - true
    rows = []
    for e in truth.failures:
        inside = (t >= e.onset_s) & (t < e.end_s) & np.isfinite(error) & (t >= vt.min())
        before = (t >= e.onset_s - 10.0) & (t < e.onset_s) & np.isfinite(error) & (t >= vt.min())
        fault = float(np.mean(measured[inside] - true[inside])) if inside.any() else None
        row = {"onset_s": e.onset_s, "end_s": e.end_s, "fault_mps": fault, "leak_mean_mps": None, "leak_max_mps": None,
               "leak_fraction": None, "baseline_mps": float(np.mean(np.abs(error[before]))) if before.any() else None}
        if fault is not None:
            sign = 1.0 if fault >= 0 else -1.0
            along = sign * error[inside]
            row.update(leak_mean_mps=float(np.mean(along)), leak_max_mps=float(np.max(along)),
                       leak_fraction=float(np.mean(along) / abs(fault)) if abs(fault) > 1e-9 else None)
        rows.append(row)
    return rows


def score_autopilot(telemetry: AutopilotTelemetry, columns: dict[str, Sequence[float]], sample_period_s: float,
                    grace_s: float = 0.0, settle_s: float = 0.0) -> dict[str, Any]:
    """Every rule scored against the run's ground truth (:func:`jsbnav.monitors.score.score_truth`),
    with each failure's time to accept again (``recovery_s``), and the leaks; JSON-ready.
    ``columns``: at least :data:`AUTOPILOT_COLUMNS` of the run's table."""
    t = np.asarray(columns["time_s"], dtype=float)
    truth = GroundTruth.from_samples(t, columns["failure_indicator"], columns["variance_state"], sample_period_s)
    out: dict[str, Any] = {"autopilot": telemetry.autopilot, "source": list(telemetry.source), "messages_read": telemetry.counts,
                           "reject_ratio": REJECT_RATIO, "rules": {}}
    _, hits = _message_samples(telemetry.texts, MESSAGES[telemetry.autopilot], t, sample_period_s)
    out["matched_texts"] = [{"time_s": when, "text": text} for when, text in hits]
    out["ready_s"] = telemetry.ready_s
    for rule, state in rule_states(telemetry, t, sample_period_s).items():
        alarms = alarms_from_state(t, state)
        result = score_truth(truth, alarms, grace_s, settle_s)
        result["alarm_times_s"] = alarms.tolist()
        recovery = recovery_times(truth, t, state)
        for row, r in zip(result["failures"]["per_episode"], recovery):
            row["recovery_s"] = r
        result["rejecting_fraction"] = float(np.mean(state)) if state.size else None
        out["rules"][rule] = result
    out["leaks"] = leaks(telemetry, truth, t, columns["true_ground_speed_mps"], columns[GROUND_SPEED.measured_column])
    return out
