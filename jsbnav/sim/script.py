"""What jsbnav knows of a JSBSim script before flying it: where it is, its aircraft, its run and
FDM step, the receiver periods it can be sampled at, and the property names it mentions.

Pure reading of the file (ElementTree): nothing here runs JSBSim (its data folder is asked of
:mod:`jsbnav.sim.fdm`, for a script named relative to it).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ..errors import FlightError
from .fdm import jsbsim_root

__all__ = [
    "MIN_FDM_DT_S",
    "RECEIVER_PERIOD_TOLERANCE",
    "WHOLE_STEPS_TOLERANCE",
    "ScriptInfo",
    "resolve_script",
    "read_script",
    "script_aircraft",
    "whole_steps",
    "expected_samples",
    "flight_property_names",
]

WHOLE_STEPS_TOLERANCE = 1e-9  # relative: how far a rate may be from whole FDM steps to count as exact
RECEIVER_PERIOD_TOLERANCE = 1e-4
"""Relative: how far a receiver period may be from a whole number of FDM steps and still be flown as
those whole steps. JSBSim's own scripts write 1/120 s as 0.008333, 0.0083333, 0.00833333 (a 0.1 s
period is then 12.0005, 12.00005, ... steps): such a period is flown as 12 steps, the period actually
flown (12 x dt) is the one the error model uses and the summary reports, and the samples stay on
JSBSim's clock. 1e-4 is 10 us in a 0.1 s period; a real rate mismatch (13.3 steps) is still refused."""


MIN_FDM_DT_S = 1e-5  # 100 kHz: ten times JSBSim's fastest bundled script; below that, a runaway


def whole_steps(steps: float, tolerance: float = WHOLE_STEPS_TOLERANCE) -> int | None:
    """``steps`` as a whole number >= 1 of FDM steps, or None when it is not one (to ``tolerance``,
    relative): the one test of every rate against the FDM rate."""
    whole = round(steps) if math.isfinite(steps) else 0
    return int(whole) if whole >= 1 and abs(steps - whole) <= tolerance * steps else None


def resolve_script(script: str | Path, base_dir: Path | None = None) -> Path:
    """Find a JSBSim script: as given (absolute), relative to ``base_dir``, then in JSBSim's root.

    So ``scripts/c1723.xml`` finds the script bundled with the jsbsim package, and a scenario can
    name ``scripts/my_flight.xml`` beside itself.
    """
    try:
        p = Path(script).expanduser()
    except RuntimeError:  # ~user that does not exist
        p = Path(script)
    candidates = [p] if p.is_absolute() else ([base_dir / p] if base_dir else []) + [jsbsim_root() / p]
    for c in candidates:
        try:
            if c.is_file():
                return c.resolve()
        except (OSError, ValueError):  # a name the file system cannot hold (NUL, too long)
            continue
    raise FlightError(f"JSBSim script {str(script)!r} not found (looked in: {', '.join(repr(str(c)) for c in candidates)})")


@dataclass(frozen=True)
class ScriptInfo:
    """What jsbnav needs to know of a JSBSim script before flying it."""

    path: Path
    aircraft: str
    start_s: float
    end_s: float
    dt_s: float  # the FDM step

    @property
    def fdm_rate_hz(self) -> float:
        return 1.0 / self.dt_s

    def steps_per_sample(self, receiver_rate_hz: float) -> int:
        """FDM steps in one receiver period; a FlightError unless it is a whole number
        (to :data:`RECEIVER_PERIOD_TOLERANCE`)."""
        if not (math.isfinite(receiver_rate_hz) and receiver_rate_hz > 0):
            raise FlightError(f"receiver rate must be > 0 Hz, got {receiver_rate_hz!r}")
        steps = 1.0 / (receiver_rate_hz * self.dt_s)
        whole = whole_steps(steps, RECEIVER_PERIOD_TOLERANCE)
        if whole is None and not math.isfinite(steps):
            raise FlightError(f"{self.path}: a receiver period of {1.0 / receiver_rate_hz:.6g} s is not a number of FDM steps of {self.dt_s!r} s")
        if whole is None:
            near = sorted({max(1, math.floor(steps)), max(1, math.ceil(steps))})
            rates = " or ".join(f"{self.flown_rate_hz_for(n):.6g} Hz ({n} step{'s' if n > 1 else ''})" for n in near)
            raise FlightError(
                f"{self.path}: a receiver period of {1.0 / receiver_rate_hz:.6g} s is {steps:.6g} FDM steps of {self.dt_s!r} s; "
                f"it must be a whole number of them (the nearest receiver rates are {rates}; the FDM rate is {self.fdm_rate_hz:.6g} Hz)"
            )
        return whole

    def flown_rate_hz_for(self, steps: int) -> float:
        return 1.0 / (steps * self.dt_s)

    def flown_rate_hz(self, receiver_rate_hz: float) -> float:
        """The receiver rate actually flown for ``receiver_rate_hz``: the same number when its period
        is whole FDM steps exactly, else 1 / (steps x dt), the period JSBSim's clock gives."""
        steps = self.steps_per_sample(receiver_rate_hz)
        exact = whole_steps(1.0 / (receiver_rate_hz * self.dt_s)) is not None
        return float(receiver_rate_hz) if exact else self.flown_rate_hz_for(steps)

    def nearest_flown_rate_hz(self, receiver_rate_hz: float) -> float:
        """The flown rate of the whole number of FDM steps nearest to ``receiver_rate_hz``'s period
        (the default receiver rate on a script whose FDM rate it does not divide)."""
        steps = 1.0 / (receiver_rate_hz * self.dt_s)
        if whole_steps(steps, RECEIVER_PERIOD_TOLERANCE) is not None:
            return self.flown_rate_hz(receiver_rate_hz)
        return self.flown_rate_hz_for(max(1, round(steps)))


def read_script(script: Path) -> ScriptInfo:
    """Parse a JSBSim script's ``<use aircraft>`` and ``<run start end dt>`` and check them."""
    try:
        root = ET.parse(script).getroot()
    except ET.ParseError as exc:
        raise FlightError(f"{script}: not a readable JSBSim script: {exc}") from None
    except OSError as exc:
        raise FlightError(f"{script}: cannot read: {exc.strerror}") from None
    use = root.find("use")
    if root.tag != "runscript" or use is None or not use.get("aircraft"):
        raise FlightError(f"{script}: not a JSBSim script (no <runscript> with <use aircraft=...>)")
    run = root.find("run")
    if run is None:
        raise FlightError(f"{script}: not a JSBSim script (no <run start=... end=... dt=...>)")
    values = {}
    for attr, default in (("start", "0"), ("end", None), ("dt", None)):
        try:
            values[attr] = float(run.get(attr, default))
        except (TypeError, ValueError):
            raise FlightError(f"{script}: <run> needs a numeric {attr}=, got {run.get(attr)!r}") from None
        if not math.isfinite(values[attr]):
            raise FlightError(f"{script}: <run {attr}=...> must be finite, got {values[attr]!r}")
    if not values["dt"] > 0:
        raise FlightError(f"{script}: <run dt=...> must be > 0 s, got {values['dt']!r}")
    if values["dt"] < MIN_FDM_DT_S:  # JSBSim would take gigabytes and hours, deaf to SIGTERM inside a sample
        raise FlightError(f"{script}: <run dt=...> must be >= {MIN_FDM_DT_S:g} s (an FDM rate of at most "
                          f"{1 / MIN_FDM_DT_S:g} Hz), got {values['dt']!r}")
    if not values["end"] > values["start"]:
        raise FlightError(f"{script}: <run end=...> must be after start={values['start']!r}, got {values['end']!r}")
    if values["start"] != 0.0:
        raise FlightError(f"{script}: <run start=...> must be 0 (jsbnav's times count from the start of the simulation), got {values['start']!r}")
    return ScriptInfo(script, use.get("aircraft"), values["start"], values["end"], values["dt"])


def script_aircraft(script: Path) -> str:
    """The aircraft a JSBSim script flies: its ``<use aircraft="...">``."""
    return read_script(script).aircraft


_PROPERTY_TOKEN = re.compile(r"[A-Za-z_][\w\-.\[\]]*(?:/[\w\-.\[\]]+)+")  # a JSBSim property name: has a slash


def flight_property_names(script: Path, properties: Iterable[tuple[str, float]] = ()) -> set[str]:
    """Every property name a script's text and a scenario's [flight.properties] mention (anywhere in
    the text, comments too: a name this finds keeps what defines it, which is the safe side)."""
    return set(_PROPERTY_TOKEN.findall(Path(script).read_text(encoding="utf-8"))) | {name for name, _ in properties}


def expected_samples(script_end_s: float, duration_s: float | None, receiver_rate_hz: float) -> int:
    """Samples a flight gives when JSBSim flies it to the script's end or to ``duration_s``:
    t = 0 and every receiver period up to the end, inclusive."""
    end = script_end_s if duration_s is None else min(duration_s, script_end_s)
    return math.floor(end * receiver_rate_hz + 1e-9) + 1
