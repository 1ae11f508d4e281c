"""The JSBSim adapter: fly a JSBSim script and sample the true navigation state at the receiver rate.

This is the one place that talks to JSBSim. JSBSim's boolean failures and log messages become
:class:`~jsbnav.errors.FlightError`; its imperial units become SI right here (ft -> m, fps -> m/s,
rad -> deg), so nothing downstream sees a foot.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import jsbsim

from ..errors import FlightError
from ..samples import RECEIVER_NO_FIX, BodyState, TruthSample
from ..tomltable import Table, load_toml
from ..units import FPS_TO_MPS, FT_TO_M, M_TO_FT, MPS_TO_FPS, PSF_TO_PA, RAD_TO_DEG, RANKINE_TO_K
from .controls import CONTROLS_FILE, ControlMap, load_controls

if TYPE_CHECKING:
    from ..samples import Fix, Sample

__all__ = [
    "PROJECT_AIRCRAFT_DIR",
    "Flight",
    "jsbsim_root",
    "resolve_script",
    "script_aircraft",
    "find_aircraft",
    "available_aircraft",
    "AircraftVariant",
    "read_variant",
    "materialize_aircraft",
    "OutsideAutopilot",
    "left_out",
    "flight_property_names",
    "GNSS_PROPERTIES",
    "fix_readers",
    "FixPublisher",
    "BoundControls",
    "expected_samples",
    "whole_steps",
]

def data_dir(name: str) -> Path:
    """A folder the project ships (``scenarios``, ``aircraft_configs``): inside the installed
    package, or at the top of the repository when running from a checkout (editable install)."""
    package = Path(__file__).resolve().parent.parent
    installed = package / name
    return installed if installed.is_dir() else package.parent / name


PROJECT_AIRCRAFT_DIR = data_dir("aircraft_configs")
"""Aircraft of this project; searched before JSBSim's bundled aircraft."""

SCRATCH_DIR = "scratch"  # in the flight's output folder: where JSBSim's disabled output files go, removed at close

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


def jsbsim_root() -> Path:
    return Path(jsbsim.get_default_root_dir())


# JSBSim's properties behind BodyState after time_s, with the factor that makes each SI.
_BODY_PROPERTIES = (
    ("attitude/phi-rad", 1.0),
    ("attitude/theta-rad", 1.0),
    ("attitude/psi-rad", 1.0),
    ("velocities/p-rad_sec", 1.0),
    ("velocities/q-rad_sec", 1.0),
    ("velocities/r-rad_sec", 1.0),
    ("accelerations/a-pilot-x-ft_sec2", FT_TO_M),
    ("accelerations/a-pilot-y-ft_sec2", FT_TO_M),
    ("accelerations/a-pilot-z-ft_sec2", FT_TO_M),
    ("position/lat-geod-deg", 1.0),
    ("position/long-gc-deg", 1.0),
    ("position/geod-alt-ft", FT_TO_M),
    ("position/h-sl-ft", FT_TO_M),
    ("velocities/v-north-fps", FPS_TO_MPS),
    ("velocities/v-east-fps", FPS_TO_MPS),
    ("velocities/v-down-fps", FPS_TO_MPS),
    ("velocities/vtrue-fps", FPS_TO_MPS),
    ("velocities/vc-fps", FPS_TO_MPS),
    ("atmosphere/P-psf", PSF_TO_PA),
    ("aero/qbar-psf", PSF_TO_PA),
    ("atmosphere/T-R", RANKINE_TO_K),
    ("atmosphere/pressure-altitude", FT_TO_M),
)


# The JSBSim properties behind TruthSample, in its order after time_s (converted in _truth).
_TRUTH_PROPERTIES = (
    "velocities/vg-fps",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "flight-path/psi-gt-rad",
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/geod-alt-ft",
    "position/h-sl-ft",
)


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


def _aircraft_dirs() -> tuple[Path, ...]:
    return (PROJECT_AIRCRAFT_DIR, jsbsim_root() / "aircraft")


VARIANT_FILE = "variant.toml"


@dataclass(frozen=True)
class AircraftVariant:
    """An aircraft of ``aircraft_configs/`` that is another aircraft plus systems of its own.

    ``aircraft_configs/NAME/variant.toml`` names the ``base`` aircraft and the ``systems`` (files
    in the same folder) to add. At load time jsbnav writes NAME.xml: the base's XML with
    ``<system file=...>`` elements for them before ``</fdm_config>``; every other file the base
    refers to (its engines, systems, autopilot and initial conditions) is reused from the base by
    reference, never copied into the project. Files of the variant's folder (its own initial
    conditions, :mod:`jsbnav.sim.controls` mapping) shadow the base's files of the same name.
    """

    name: str
    folder: Path  # aircraft_configs/NAME
    base: str
    base_dir: Path  # the folder holding BASE/BASE.xml
    systems: tuple[str, ...]
    description: str
    outside_autopilot: OutsideAutopilot | None = None


@dataclass(frozen=True)
class OutsideAutopilot:
    """``[outside_autopilot]`` of a variant: what the aircraft leaves out when an outside autopilot
    flies it (ArduPilot's JSON backend, PX4's HIL or SITL: a run with a lockstep driver or [hil]).

    ``leave_out`` names elements of the base's XML by their file (``<system file="NAME">`` or
    ``<autopilot file="NAME">``): the aircraft's own autopilot, which an outside autopilot never
    engages but JSBSim would still run every step. ``hold_zero`` are the properties the base's
    flight controls read from them: a system put in their place declares them at 0, what the
    disengaged autopilot gives. The flight is then the same to the bit (tests/test_closed_loop.py
    flies both), at a third less CPU a step for c172x (benchmarks/fdm_step_in_lockstep.py).
    Nothing is left out when the script or the scenario's [flight.properties] name a property the
    left-out files define (a script that engages the aircraft's own autopilot keeps it).
    """

    leave_out: tuple[str, ...]
    hold_zero: tuple[str, ...]


def _read_outside_autopilot(top: Table) -> OutsideAutopilot | None:
    t = top.table("outside_autopilot")
    if t is None:
        return None
    lists = {}
    for key in ("leave_out", "hold_zero"):
        raw = t.raw(key, [])
        if not isinstance(raw, list) or not all(isinstance(x, str) and x.strip() == x and x for x in raw):
            raise t.error(f"{t.name(key)} must be a list of names, got {raw!r}")
        lists[key] = tuple(raw)
    t.done()
    if not lists["leave_out"]:
        raise t.error(f"{t.name('leave_out')} is empty: name the base's systems an outside autopilot does not need")
    return OutsideAutopilot(lists["leave_out"], lists["hold_zero"])


def read_variant(folder: Path) -> AircraftVariant:
    path = folder / VARIANT_FILE
    top = Table(load_toml(path, "aircraft variant", FlightError), "", str(path), FlightError)
    base = top.string("base", required=True)
    description = top.string("description", default="")
    raw = top.raw("systems", [])
    if not isinstance(raw, list) or not all(isinstance(x, str) and x for x in raw):
        raise top.error(f"systems must be a list of file names in {folder}, got {raw!r}")
    outside = _read_outside_autopilot(top)
    top.done()
    if base == folder.name:
        raise top.error(f"base must be another aircraft, got its own name {base!r}")
    base_dir = find_aircraft(base)
    if (base_dir / base / VARIANT_FILE).is_file() and not (base_dir / base / f"{base}.xml").is_file():
        raise top.error(f"base {base!r} is itself a variant; give the aircraft it is built on")
    for name in raw:
        if Path(name).name != name or not (folder / name).is_file():
            raise top.error(f"systems: {name!r} is not a file in {folder}")
    return AircraftVariant(folder.name, folder, base, base_dir, tuple(raw), description, outside)


def _has_aircraft(d: Path, name: str) -> bool:
    return (d / name / f"{name}.xml").is_file() or (d == PROJECT_AIRCRAFT_DIR and (d / name / VARIANT_FILE).is_file())


def find_aircraft(name: str, script: Path | None = None) -> Path:
    """The aircraft folder holding NAME/NAME.xml (or a NAME/variant.toml): ``aircraft_configs/`` first."""
    for d in _aircraft_dirs():
        if _has_aircraft(d, name):
            return d
    where = f"{script}: " if script is not None else ""
    raise FlightError(f"{where}aircraft {name!r} not found (looked for {name}/{name}.xml in: {', '.join(map(str, _aircraft_dirs()))})")


def available_aircraft() -> list[tuple[str, Path]]:
    """(name, folder) of every aircraft, project ones first; a bundled one of the same name is shadowed."""
    seen: dict[str, Path] = {}
    for d in _aircraft_dirs():
        if d.is_dir():
            for sub in sorted(d.iterdir()):
                if sub.is_dir() and _has_aircraft(d, sub.name) and sub.name not in seen:
                    seen[sub.name] = d
    return list(seen.items())


def _link_or_copy(target: Path, link: Path) -> None:
    try:
        link.symlink_to(target, target_is_directory=target.is_dir())
    except OSError:  # a file system without symbolic links
        if target.is_dir():
            shutil.copytree(target, link)
        else:
            shutil.copy2(target, link)


_PROPERTY_TOKEN = re.compile(r"[A-Za-z_][\w\-.\[\]]*(?:/[\w\-.\[\]]+)+")  # a JSBSim property name: has a slash


def _element_pattern(file: str) -> re.Pattern:
    """``<system file="FILE" .../>``, ``<system file="FILE">...</system>`` or the same of ``<autopilot>``."""
    return re.compile(rf'<(system|autopilot)\b[^>]*\bfile="{re.escape(file)}"[^>]*?(/>|>.*?</\1\s*>)', re.DOTALL)


def _defined_names(text: str) -> set[str]:
    """The properties a JSBSim system file defines: its components' names, outputs and declared properties."""
    names = set(re.findall(r'\bname="([^"]+)"', text))
    names.update(re.findall(r"<output>\s*([^<\s]+)\s*</output>", text))
    names.update(re.findall(r"<property\b[^>]*>\s*([^<\s]+)\s*</property>", text))
    return {n for n in names if "/" in n}


def _system_file(base_folder: Path, file: str) -> Path | None:
    """Where JSBSim finds a system or autopilot file an aircraft names: its folder, its Systems/, JSBSim's systems/."""
    for d in (base_folder, base_folder / "Systems", jsbsim_root() / "systems"):
        if (d / f"{file}.xml").is_file():
            return d / f"{file}.xml"
    return None


def _left_out_elements(variant: AircraftVariant, base_xml: str) -> tuple[list[tuple[int, int, str, str]], set[str]]:
    """Where the base's XML has each ``[outside_autopilot] leave_out`` element (start, end, its tag,
    its file), in the order they come, and the property names those elements and their files
    define, ``hold_zero`` included."""
    outside = variant.outside_autopilot
    base_path = variant.base_dir / variant.base / f"{variant.base}.xml"
    spans, defined = [], set(outside.hold_zero)
    for file in outside.leave_out:
        found = list(_element_pattern(file).finditer(base_xml))
        if len(found) != 1:
            raise FlightError(f"{variant.folder / VARIANT_FILE}: outside_autopilot.leave_out: {base_path} has "
                              f"{len(found)} <system file=\"{file}\"> or <autopilot file=\"{file}\"> elements, not one")
        path = _system_file(variant.base_dir / variant.base, file)
        if path is None:
            raise FlightError(f"{variant.folder / VARIANT_FILE}: outside_autopilot.leave_out: {file}.xml, which "
                              f"{base_path.name} names, is not found")
        defined |= _defined_names(path.read_text(encoding="utf-8")) | _defined_names(found[0].group(0))
        spans.append((*found[0].span(), found[0].group(1), file))
    return sorted(spans), defined


def _without_own_autopilot(variant: AircraftVariant, xml: str) -> str:
    """The aircraft's XML with its ``[outside_autopilot] leave_out`` elements taken out: the first
    replaced by a system declaring the ``hold_zero`` properties at 0, the others by a comment."""
    outside = variant.outside_autopilot
    hold = "".join(f'\n      <property value="0">{p}</property>' for p in outside.hold_zero)
    put = (f'<system name="jsbnav: left out for an outside autopilot: {", ".join(outside.leave_out)}">'
           f"<!-- {variant.folder / VARIANT_FILE} [outside_autopilot]; what they fed the flight controls, at 0 -->{hold}\n    </system>")
    parts, at = [], 0
    for i, (a, b, tag, file) in enumerate(_left_out_elements(variant, xml)[0]):
        parts += [xml[at:a], put if i == 0 else f"<!-- jsbnav: the {tag} of {file}.xml, left out -->"]
        at = b
    return "".join(parts + [xml[at:]])


def materialize_aircraft(name: str, aircraft_dir: Path, into: Path, leave_out: bool = False) -> Path:
    """The folder to give JSBSim for aircraft ``name`` found in ``aircraft_dir``.

    A plain aircraft is used where it is. A variant is written to ``into/NAME/`` (see
    :class:`AircraftVariant`), so the run folder shows exactly what JSBSim flew; with
    ``leave_out`` (:func:`left_out` says whether) without its ``[outside_autopilot]`` systems.
    """
    folder = aircraft_dir / name
    if (folder / f"{name}.xml").is_file():
        return aircraft_dir
    variant = read_variant(folder)
    base_folder = variant.base_dir / variant.base
    base_xml = (base_folder / f"{variant.base}.xml").read_text(encoding="utf-8")
    close = base_xml.rfind("</fdm_config>")
    if close < 0:
        raise FlightError(f"{base_folder / variant.base}.xml: not a JSBSim aircraft (no </fdm_config>)")
    added = "".join(
        f'    <system file="{Path(s).stem}"/>  <!-- jsbnav variant {name}: {folder / s} -->\n' for s in variant.systems
    )
    header = f"<!-- jsbnav: aircraft variant {name}, written from {folder / VARIANT_FILE}; base {base_folder}. -->\n"
    text = base_xml[:close] + added + base_xml[close:]
    if leave_out and variant.outside_autopilot is not None:
        text = _without_own_autopilot(variant, text)
        header += f"<!-- jsbnav: flown by an outside autopilot: {', '.join(variant.outside_autopilot.leave_out)} left out. -->\n"
    text = re.sub(r"^(<\?xml[^>]*\?>\s*)?", lambda m: (m.group(0) or "") + header, text, count=1)
    out = into / name
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    own = {p.name for p in folder.iterdir()} - {VARIANT_FILE}
    for entry in base_folder.iterdir():
        if entry.name != f"{variant.base}.xml" and entry.name not in own:
            _link_or_copy(entry, out / entry.name)
    for entry in sorted(own):
        _link_or_copy(folder / entry, out / entry)
    (out / f"{name}.xml").write_text(text, encoding="utf-8")
    return into


def left_out(name: str, aircraft_dir: Path, uses: Iterable[str]) -> tuple[tuple[str, ...], str | None]:
    """What aircraft ``name`` leaves out when an outside autopilot flies it (its variant's
    ``[outside_autopilot] leave_out``), given the property names the flight uses
    (:func:`flight_property_names`); and, when it keeps them because the flight names a property
    they define, why (otherwise None)."""
    folder = aircraft_dir / name
    if (folder / f"{name}.xml").is_file():
        return (), None
    variant = read_variant(folder)
    if variant.outside_autopilot is None:
        return (), None
    base_xml = (variant.base_dir / variant.base / f"{variant.base}.xml").read_text(encoding="utf-8")
    named = sorted(set(uses) & _left_out_elements(variant, base_xml)[1])
    if named:
        return (), (f"kept {', '.join(variant.outside_autopilot.leave_out)}: the flight names {named[0]!r}, "
                    "which the aircraft's own autopilot defines")
    return variant.outside_autopilot.leave_out, None


def flight_property_names(script: Path, properties: Iterable[tuple[str, float]] = ()) -> set[str]:
    """Every property name a script's text and a scenario's [flight.properties] mention."""
    return set(_PROPERTY_TOKEN.findall(Path(script).read_text(encoding="utf-8"))) | {name for name, _ in properties}


GNSS_PREFIX = "jsbnav/gnss/"  # the receiver's fix in the property tree (GNSS_PROPERTIES)


def fix_readers(script: Path, aircraft_folder: Path) -> tuple[str, ...]:
    """The files of a flight that name a property of the receiver's fix (:data:`GNSS_PROPERTIES`):
    the script, and every XML file of the aircraft's folder as JSBSim loads it (a variant's own
    systems and its base's files, which it links to). A flight none of them names does not fly on
    the fix, and its run needs no fix in its own process (:class:`jsbnav.records.table.HelperReceivers`)."""
    readers = []
    files = [Path(script)]
    for folder, _, names in os.walk(aircraft_folder, followlinks=True):
        files += sorted(Path(folder) / name for name in names if name.lower().endswith(".xml"))
    for path in files:
        try:
            if GNSS_PREFIX in path.read_text(encoding="utf-8", errors="replace"):
                readers.append(str(path))
        except OSError:
            continue  # JSBSim says it if it needed the file
    return tuple(readers)


def expected_samples(script_end_s: float, duration_s: float | None, receiver_rate_hz: float) -> int:
    """Samples a flight gives when JSBSim flies it to the script's end or to ``duration_s``:
    t = 0 and every receiver period up to the end, inclusive."""
    end = script_end_s if duration_s is None else min(duration_s, script_end_s)
    return math.floor(end * receiver_rate_hz + 1e-9) + 1


class _Log(jsbsim.FGLogger):
    """Collects JSBSim's log records instead of letting them reach the terminal."""

    def __init__(self):
        super().__init__()
        self.records: list[tuple[int, str]] = []
        self._level = 0
        self._parts: list[str] = []

    def set_level(self, level):
        self._level = int(level)
        self._parts = []

    def file_location(self, filename, line):
        self._parts.append(f"{filename}:{line}: ")

    def message(self, message):
        self._parts.append(message)

    def format(self, format):  # colours and emphasis mean nothing in a log file
        pass

    def flush(self):
        text = "".join(self._parts).strip()
        if text:
            self.records.append((self._level, text))
        self._parts = []

    def last_error(self) -> str | None:
        for level, text in reversed(self.records):
            if level >= int(jsbsim.LogLevel.WARN):
                return " ".join(text.split())
        return None

    def text(self) -> str:
        names = {int(v): v.name for v in jsbsim.LogLevel}
        return "".join(f"[{names.get(level, level)}] {text}\n" for level, text in self.records)


@dataclass(frozen=True)
class FlightInfo:
    script: Path
    aircraft: str
    aircraft_dir: Path  # where the aircraft was found (aircraft_configs/ or JSBSim's)
    fdm_rate_hz: float
    receiver_rate_hz: float  # as flown: steps_per_sample FDM steps a period (ScriptInfo.flown_rate_hz)
    steps_per_sample: int
    script_end_s: float
    requested_rate_hz: float | None = None  # as asked for, when it differs from the flown rate
    left_out: tuple[str, ...] = ()  # the aircraft's own autopilot, left out for an outside one (OutsideAutopilot)
    kept_own_autopilot: str | None = None  # why it was not, when the flight uses it
    fix_read_by: tuple[str, ...] = ()  # the files that name jsbnav/gnss/* (fix_readers): the aircraft may fly on the fix

    @property
    def reads_fix(self) -> bool:
        """Whether the flight may read the receiver's fix from the property tree (the embedded closed loop)."""
        return bool(self.fix_read_by)

    @property
    def receiver_period_s(self) -> float:
        """The receiver period flown: a whole number of FDM steps, on JSBSim's clock."""
        return 1.0 / self.receiver_rate_hz


class Flight:
    """One JSBSim run of a script, sampled at the receiver rate.

    ``samples()`` yields the truth at t = 0 (after the initial conditions) and then every receiver
    period, until the script ends or ``duration_s`` is reached. Between two samples a caller may
    read or write JSBSim properties through :attr:`fdm` (the closed loop does).
    JSBSim's own output files (the aircraft's and script's <output> directives) are off unless
    ``jsbsim_output``; when on they go to ``output_dir``, as does anything else JSBSim writes.
    With ``outside_autopilot`` (an outside autopilot flies: ArduPilot, PX4) an aircraft variant
    leaves out its own autopilot (:class:`OutsideAutopilot`); :attr:`info` says what was left out.
    """

    def __init__(self, script: Path, receiver_rate_hz: float, *, output_dir: Path, duration_s: float | None = None,
                 jsbsim_output: bool = False, properties: Iterable[tuple[str, float]] = (), outside_autopilot: bool = False):
        script = Path(script).resolve()  # JSBSim reads relative paths against its own root
        if not script.is_file():
            raise FlightError(f"JSBSim script {script} not found")
        if duration_s is not None and not (duration_s > 0):
            raise FlightError(f"flight duration must be > 0 s, got {duration_s!r}")
        output_dir = Path(output_dir).absolute()  # JSBSim resolves relative paths against its own root, not ours
        info = read_script(script)
        steps = info.steps_per_sample(receiver_rate_hz)
        flown_rate_hz = info.flown_rate_hz(receiver_rate_hz)
        aircraft_dir = find_aircraft(info.aircraft, script)
        properties = tuple(properties)
        # An outside autopilot flies: the aircraft's own is left out, unless the flight uses it (left_out).
        dropped, kept = left_out(info.aircraft, aircraft_dir, flight_property_names(script, properties)) if outside_autopilot else ((), None)
        load_dir = materialize_aircraft(info.aircraft, aircraft_dir, output_dir / "aircraft", leave_out=bool(dropped))
        self.log = _Log()
        self._scratch: Path | None = None
        self._made_output_dir = False
        self._previous_logger = jsbsim.get_logger()
        jsbsim.set_logger(self.log)
        try:
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if jsbsim_output:
                output_dir.mkdir(parents=True, exist_ok=True)
                fdm.set_output_path(str(output_dir))
            else:
                # JSBSim opens its output files while loading, before they can be disabled: into a scratch
                # folder inside the run's (what a kill -9 leaves behind stays with the run, not in /tmp).
                scratch = output_dir / SCRATCH_DIR
                self._made_output_dir = not output_dir.exists()
                try:
                    if scratch.exists():
                        shutil.rmtree(scratch)
                    scratch.mkdir(parents=True)
                except OSError as exc:
                    raise FlightError(f"{scratch}: cannot make JSBSim's scratch folder: {exc.strerror}") from None
                self._scratch = scratch
                fdm.set_output_path(str(scratch))
            fdm.set_aircraft_path(str(load_dir))
            try:
                loaded = fdm.load_script(str(script))
            except (jsbsim.BaseError, OSError) as exc:
                raise FlightError(f"{script}: JSBSim could not load it: {' '.join(str(exc).split())}") from None
            if not loaded:
                raise FlightError(f"{script}: JSBSim could not load it: {self.log.last_error() or 'no reason given'}")
            if not jsbsim_output:
                fdm.disable_output()
            if not fdm.run_ic():
                raise FlightError(f"{script}: JSBSim could not apply the initial conditions: {self.log.last_error() or 'no reason given'}")
            pm = fdm.get_property_manager()
            self._properties = properties
            for name, value in self._properties:  # the scenario's [flight.properties], after the ICs
                if not pm.hasNode(name):
                    raise FlightError(f"flight.properties: aircraft {info.aircraft!r} has no JSBSim property {name!r}")
                fdm.set_property_value(name, value)
            if abs(fdm.get_delta_t() - info.dt_s) > 1e-12 * info.dt_s:
                raise FlightError(f"{script}: JSBSim flies it at dt = {fdm.get_delta_t()!r} s, not the script's {info.dt_s!r} s")
            self.fdm = fdm
            self.info = FlightInfo(
                script=script,
                aircraft=info.aircraft,
                aircraft_dir=aircraft_dir,
                fdm_rate_hz=info.fdm_rate_hz,
                receiver_rate_hz=flown_rate_hz,
                steps_per_sample=steps,
                script_end_s=info.end_s,
                requested_rate_hz=None if flown_rate_hz == receiver_rate_hz else float(receiver_rate_hz),
                left_out=dropped,
                kept_own_autopilot=kept,
                fix_read_by=fix_readers(script, Path(load_dir) / info.aircraft),
            )
            # A duration past the script's end means the script's end.
            self.duration_s = None if duration_s is None or duration_s >= info.end_s else duration_s
            self._nodes = tuple(pm.get_node(name) for name in _TRUTH_PROPERTIES)
            self._gnss_setters = tuple(pm.get_node(name, True).set_double_value for name in GNSS_PROPERTIES)
            self._body_nodes = tuple((pm.get_node(name).get_double_value, factor) for name, factor in _BODY_PROPERTIES)
            self._time_node = pm.get_node("simulation/sim-time-sec")
            self._fixes = 0
        except BaseException:
            self.close()
            raise

    @property
    def expected_samples(self) -> int:
        """Samples the flight gives if JSBSim flies it to the end (or to ``duration_s``)."""
        return expected_samples(self.info.script_end_s, self.duration_s, self.info.receiver_rate_hz)

    def _truth(self, k: int) -> TruthSample:
        vg, vn, ve, vd, psi, lat, lon, alt, alt_msl = self._nodes  # in _TRUTH_PROPERTIES' order
        t = k / self.info.receiver_rate_hz
        truth = TruthSample(
            t,
            vg.get_double_value() * FPS_TO_MPS,
            vn.get_double_value() * FPS_TO_MPS,
            ve.get_double_value() * FPS_TO_MPS,
            vd.get_double_value() * FPS_TO_MPS,
            (psi.get_double_value() * RAD_TO_DEG) % 360.0,
            lat.get_double_value(),
            lon.get_double_value(),
            alt.get_double_value() * FT_TO_M,
            alt_msl.get_double_value() * FT_TO_M,
        )
        if not math.isfinite(sum(truth)):  # inf - inf is nan: one test catches both
            raise FlightError(
                f"{self.info.script}: the JSBSim run diverged (a non-finite state) at t = {t:.3f} s; "
                f"the {k} samples before it are kept"
            )
        return truth

    @property
    def time_s(self) -> float:
        """JSBSim's simulated time now."""
        return self._time_node.get_double_value()

    def body_state(self) -> BodyState:
        """The sensors' view of the aircraft now (at JSBSim's current time, between any two steps)."""
        return BodyState(self._time_node.get_double_value(), *[get() * factor for get, factor in self._body_nodes])

    def body_readers(self, fields: Iterable[str]) -> tuple[tuple[Callable[[], float], float], ...]:
        """(read, factor) for some of :meth:`body_state`'s fields, by name: ``read() * factor`` is
        exactly what that field would hold (``time_s``: JSBSim's clock, factor 1). For a frame path
        that needs a few of them every FDM step, where building the whole BodyState costs more than
        the values it uses; each read is one property node's ``get_double_value``, looked up once."""
        by_name = dict(zip(BodyState._fields[1:], self._body_nodes))
        by_name["time_s"] = (self._time_node.get_double_value, 1.0)
        missing = [name for name in fields if name not in by_name]
        if missing:
            raise ValueError(f"BodyState has no field {missing[0]!r}")
        return tuple(by_name[name] for name in fields)

    def publish(self, fix: "Fix", fix_type: int = 3) -> None:
        """Write the receiver's fix into JSBSim's property tree (:data:`GNSS_PROPERTIES`), so that
        the aircraft's systems can fly on what the receiver says. The truth stays where JSBSim keeps it.
        Without a fix (an outage) only the fix type changes: the last fix is held, as a receiver's
        output is, and ``fix-count`` does not move."""
        t, count, gs_mps, gs_fps, course, vn, ve, vd, lat, lon, alt, kind = self._gnss_setters  # GNSS_PROPERTIES' order
        kind(fix_type)
        if fix.state == RECEIVER_NO_FIX:
            return
        self._fixes += 1
        t(fix.time_s)
        count(self._fixes)
        gs_mps(fix.ground_speed_mps)
        gs_fps(fix.ground_speed_mps * MPS_TO_FPS)
        course(fix.course_deg)
        vn(fix.v_north_mps * MPS_TO_FPS)
        ve(fix.v_east_mps * MPS_TO_FPS)
        vd(fix.v_down_mps * MPS_TO_FPS)
        lat(fix.latitude_deg)
        lon(fix.longitude_deg)
        alt(fix.altitude_msl_m * M_TO_FT)

    def controls_file(self) -> Path | None:
        """The aircraft's :mod:`jsbnav.sim.controls` mapping (``controls.toml`` in its folder), if it has one."""
        path = self.info.aircraft_dir / self.info.aircraft / CONTROLS_FILE
        return path if path.is_file() else None

    def load_controls(self, path: Path | str | None, outputs: str, source: str, give: str) -> tuple["BoundControls", Path]:
        """The mapping an outside controller flies this aircraft through, bound to its properties:
        ``path``, else the aircraft's ``controls.toml``. ``outputs`` names what it maps and ``give``
        how to name another file (both for the errors); it must map at least one ``source`` input."""
        path = Path(path) if path else self.controls_file()
        if path is None:
            raise FlightError(f"aircraft {self.info.aircraft!r} has no {CONTROLS_FILE} in {self.info.aircraft_dir / self.info.aircraft} "
                              f"to map {outputs}; give one {give}")
        mapping = load_controls(path)
        if not mapping.of(source):
            raise FlightError(f"{path}: no [[{source}]] entries: {outputs} would move nothing")
        return self.bind_controls(mapping), path

    def bind_controls(self, mapping: ControlMap) -> "BoundControls":
        """``mapping``'s properties looked up in this aircraft; a FlightError names any it lacks."""
        pm = self.fdm.get_property_manager()
        missing = [p for p in mapping.properties() if not pm.hasNode(p)]
        if missing:
            raise FlightError(f"{mapping.path}: {self.info.aircraft} has no JSBSim property {missing[0]!r}")
        return BoundControls(mapping, {p: pm.get_node(p) for p in mapping.properties()})

    def property(self, name: str) -> float:
        return self.fdm.get_property_value(name)

    def reset(self) -> None:
        """Back to the initial conditions, as when the flight was loaded: JSBSim's
        ``reset_to_initial_conditions`` (JSBSim's clock back to 0, the script's events armed again)
        and the scenario's properties set again. A lockstep controller that restarted calls this
        between two frames; the samples keep counting (their times are the run's, not JSBSim's)."""
        try:
            self.fdm.reset_to_initial_conditions(0)
        except jsbsim.BaseError as exc:
            raise FlightError(f"{self.info.script}: JSBSim could not reset to the initial conditions: {' '.join(str(exc).split())}") from None
        for name, value in self._properties:
            self.fdm.set_property_value(name, value)

    def samples(self, frame: Callable[[], bool | None] | None = None, steps_per_frame: int = 1,
                batch: Callable[[int], tuple[int, bool]] | None = None) -> Iterator[TruthSample]:
        """The truth at t = 0 and then every receiver period.

        With ``frame``, the FDM advances in frames of ``steps_per_frame`` steps and ``frame()`` is
        called before each one (a lockstep controller answers there); a receiver period must then
        be a whole number of frames. ``frame()`` returning False ends the flight there, as the
        script's end does (the controller has gone). ``batch(n)``, where the controller has one
        (:meth:`~jsbnav.autopilots.ardupilot_json.ArduPilotJSON.batch_frames`), makes up to n of
        the period's frames with their steps itself and says how many, and whether the flight goes
        on; ``frame()`` and the steps make the next one, and ``batch`` is asked again.
        """
        run = self.fdm.run
        steps = self.info.steps_per_sample
        frames, rest = divmod(steps, steps_per_frame)
        if frame is not None and (steps_per_frame < 1 or rest):
            raise FlightError(
                f"a frame of {steps_per_frame} FDM steps does not divide the receiver period of {steps} steps "
                f"({self.info.fdm_rate_hz:.6g} Hz FDM, {self.info.receiver_rate_hz:g} Hz receiver)"
            )
        last = None if self.duration_s is None else int(math.floor(self.duration_s * self.info.receiver_rate_hz + 1e-9))
        k = 0
        yield self._truth(0)
        try:
            while last is None or k < last:
                if frame is None:
                    for _ in range(steps):
                        if not run():
                            return
                else:
                    left = frames
                    while left:
                        if batch is not None:
                            made, more = batch(left)
                            if not more:
                                return
                            left -= made
                            if not left:
                                break
                        if frame() is False:
                            return
                        for _ in range(steps_per_frame):
                            if not run():
                                return
                        left -= 1
                k += 1
                yield self._truth(k)
        except jsbsim.BaseError as exc:
            raise FlightError(
                f"{self.info.script}: JSBSim failed at t = {(k + 1) / self.info.receiver_rate_hz:.3f} s: "
                f"{' '.join(str(exc).split())}; the {k + 1} samples before it are kept"
            ) from None

    def close(self) -> None:
        """Give JSBSim's logger back and drop its scratch output; safe to call twice."""
        if self._scratch is not None:
            shutil.rmtree(self._scratch, ignore_errors=True)  # JSBSim's unused output files: ours alone
            if self._made_output_dir and not any(self._scratch.parent.iterdir()):
                self._scratch.parent.rmdir()  # made for the scratch alone: nothing of it stays
            self._scratch = None
        if self._previous_logger is not None:
            jsbsim.set_logger(self._previous_logger)
            self._previous_logger = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# The receiver's fix in JSBSim's property tree, written by Flight.publish every receiver sample.
# JSBSim's own units (ft, ft/s) except where the name says otherwise; in Flight.publish's order.
GNSS_PROPERTIES = (
    "jsbnav/gnss/time-sec",  # simulated time of the fix
    "jsbnav/gnss/fix-count",  # fixes so far: a system can tell a new fix from a held one
    "jsbnav/gnss/ground-speed-mps",  # W_m(k) of (5), never negative
    "jsbnav/gnss/ground-speed-fps",
    "jsbnav/gnss/course-deg",  # course over ground (the true course: the model corrupts the speed)
    "jsbnav/gnss/v-north-fps",
    "jsbnav/gnss/v-east-fps",
    "jsbnav/gnss/v-down-fps",
    "jsbnav/gnss/latitude-deg",
    "jsbnav/gnss/longitude-deg",
    "jsbnav/gnss/altitude-msl-ft",
    "jsbnav/gnss/fix-type",  # GPS_FIX_TYPE: 3 a 3D fix, 2 a 2D fix, 0-1 none (the other values held from the last fix)
)


class FixPublisher:
    """The embedded closed loop as an output of the run (:mod:`jsbnav.pipeline`): every sample's
    fix into the flight's property tree, where the aircraft's systems read it (:meth:`Flight.publish`)."""

    def __init__(self, flight: Flight, nominal_fix_type: int = 3):
        self._publish = flight.publish
        self._nominal_fix_type = nominal_fix_type

    def consume(self, sample: "Sample") -> None:
        fix = sample.fix
        self._publish(fix, self._nominal_fix_type if fix.quality is None else fix.quality.fix_type)

    def close(self) -> None:
        pass

    def summary(self) -> dict:
        return {}


class BoundControls:
    """A :class:`~jsbnav.sim.controls.ControlMap` bound to one loaded aircraft's property nodes."""

    def __init__(self, mapping: ControlMap, nodes: Mapping[str, object]):
        self.mapping = mapping
        self._inputs = {source: tuple((i, nodes[i.property]) for i in mapping.of(source))
                        for source in {i.source for i in mapping.inputs}}
        self._by_source = {source: tuple((i.index, i.value, node) for i, node in inputs) for source, inputs in self._inputs.items()}

    def linear(self, source: str) -> tuple[tuple[int, float, float, float, float, Callable[[float], None]], ...]:
        """``source``'s inputs as (index, scale, offset, min, max, set_value) for a caller that applies
        them every frame itself: ``set_value(min(max(raw * scale + offset, min), max))``, as
        :meth:`apply` would (the same arithmetic, :meth:`ControlInput.value`), without a call per input."""
        return tuple((i.index, i.scale, i.offset, i.minimum, i.maximum, node.set_double_value)
                     for i, node in self._inputs.get(source, ()))

    def apply(self, source: str, values: Callable[[int], float | None]) -> int:
        """Set every property mapped from ``source``; ``values(index)`` gives the raw input or None
        for "leave it". Returns how many properties were set."""
        n = 0
        for index, convert, node in self._by_source.get(source, ()):
            raw = values(index)
            if raw is not None:
                node.set_double_value(convert(raw))
                n += 1
        return n
