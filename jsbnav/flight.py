"""The JSBSim adapter: fly a JSBSim script and sample the true navigation state at the receiver rate.

This is the one place that talks to JSBSim. JSBSim's boolean failures and log messages become
:class:`~jsbnav.errors.FlightError`; its imperial units become SI right here (ft -> m, fps -> m/s,
rad -> deg), so nothing downstream sees a foot.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jsbsim

from .errors import FlightError
from .units import FPS_TO_MPS, FT_TO_M, RAD_TO_DEG

__all__ = [
    "PROJECT_AIRCRAFT_DIR",
    "TruthSample",
    "Flight",
    "jsbsim_root",
    "resolve_script",
    "script_aircraft",
    "find_aircraft",
    "available_aircraft",
]

def data_dir(name: str) -> Path:
    """A folder the project ships (``scenarios``, ``aircraft_configs``): inside the installed
    package, or at the top of the repository when running from a checkout (editable install)."""
    here = Path(__file__).resolve().parent
    installed = here / name
    return installed if installed.is_dir() else here.parent / name


PROJECT_AIRCRAFT_DIR = data_dir("aircraft_configs")
"""Aircraft of this project; searched before JSBSim's bundled aircraft."""

WHOLE_STEPS_TOLERANCE = 1e-9  # relative: how far a receiver period may be from whole FDM steps


def jsbsim_root() -> Path:
    return Path(jsbsim.get_default_root_dir())


class TruthSample(NamedTuple):
    """The true navigation state at one receiver sample (SI, NED, WGS-84)."""

    time_s: float
    ground_speed_mps: float  # W(k) of (5): horizontal speed over ground
    v_north_mps: float
    v_east_mps: float
    v_down_mps: float
    course_deg: float  # course over ground, [0, 360) from north
    latitude_deg: float  # geodetic
    longitude_deg: float
    altitude_m: float  # above the WGS-84 ellipsoid
    altitude_msl_m: float  # above JSBSim's sea level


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
        """FDM steps in one receiver period; a FlightError unless it is a whole number."""
        if not (math.isfinite(receiver_rate_hz) and receiver_rate_hz > 0):
            raise FlightError(f"receiver rate must be > 0 Hz, got {receiver_rate_hz!r}")
        steps = 1.0 / (receiver_rate_hz * self.dt_s)
        whole = round(steps) if math.isfinite(steps) else 0
        if whole < 1 or abs(steps - whole) > WHOLE_STEPS_TOLERANCE * steps:
            raise FlightError(
                f"{self.path}: a receiver period of {1.0 / receiver_rate_hz:.6g} s is {steps:.6g} FDM steps of {self.dt_s!r} s; "
                f"it must be a whole number (choose a receiver rate that divides the FDM rate {self.fdm_rate_hz:.6g} Hz)"
            )
        return int(whole)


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


def find_aircraft(name: str, script: Path | None = None) -> Path:
    """The aircraft folder holding NAME/NAME.xml: this project's ``aircraft_configs/`` first."""
    for d in _aircraft_dirs():
        if (d / name / f"{name}.xml").is_file():
            return d
    where = f"{script}: " if script is not None else ""
    raise FlightError(f"{where}aircraft {name!r} not found (looked for {name}/{name}.xml in: {', '.join(map(str, _aircraft_dirs()))})")


def available_aircraft() -> list[tuple[str, Path]]:
    """(name, folder) of every aircraft, project ones first; a bundled one of the same name is shadowed."""
    seen: dict[str, Path] = {}
    for d in _aircraft_dirs():
        if d.is_dir():
            for sub in sorted(d.iterdir()):
                if (sub / f"{sub.name}.xml").is_file() and sub.name not in seen:
                    seen[sub.name] = d
    return list(seen.items())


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
    aircraft_dir: Path
    fdm_rate_hz: float
    receiver_rate_hz: float
    steps_per_sample: int
    script_end_s: float


class Flight:
    """One JSBSim run of a script, sampled at the receiver rate.

    ``samples()`` yields the truth at t = 0 (after the initial conditions) and then every receiver
    period, until the script ends or ``duration_s`` is reached. Between two samples a caller may
    read or write JSBSim properties through :attr:`fdm` (the closed loop does).
    JSBSim's own output files (the aircraft's and script's <output> directives) are off unless
    ``jsbsim_output``; when on they go to ``output_dir``, as does anything else JSBSim writes.
    """

    def __init__(self, script: Path, receiver_rate_hz: float, *, output_dir: Path, duration_s: float | None = None,
                 jsbsim_output: bool = False):
        script = Path(script).resolve()  # JSBSim reads relative paths against its own root
        if not script.is_file():
            raise FlightError(f"JSBSim script {script} not found")
        if duration_s is not None and not (duration_s > 0):
            raise FlightError(f"flight duration must be > 0 s, got {duration_s!r}")
        info = read_script(script)
        steps = info.steps_per_sample(receiver_rate_hz)
        aircraft_dir = find_aircraft(info.aircraft, script)
        self.log = _Log()
        self._scratch: tempfile.TemporaryDirectory | None = None
        self._previous_logger = jsbsim.get_logger()
        jsbsim.set_logger(self.log)
        try:
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if jsbsim_output:
                output_dir.mkdir(parents=True, exist_ok=True)
                fdm.set_output_path(str(output_dir))
            else:
                # JSBSim opens its output files while loading, before they can be disabled.
                self._scratch = tempfile.TemporaryDirectory(prefix="jsbnav-jsbsim-")
                fdm.set_output_path(self._scratch.name)
            fdm.set_aircraft_path(str(aircraft_dir))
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
            if abs(fdm.get_delta_t() - info.dt_s) > 1e-12 * info.dt_s:
                raise FlightError(f"{script}: JSBSim flies it at dt = {fdm.get_delta_t()!r} s, not the script's {info.dt_s!r} s")
            self.fdm = fdm
            self.info = FlightInfo(
                script=script,
                aircraft=info.aircraft,
                aircraft_dir=aircraft_dir,
                fdm_rate_hz=info.fdm_rate_hz,
                receiver_rate_hz=float(receiver_rate_hz),
                steps_per_sample=steps,
                script_end_s=info.end_s,
            )
            # A duration past the script's end means the script's end.
            self.duration_s = None if duration_s is None or duration_s >= info.end_s else duration_s
            pm = fdm.get_property_manager()
            self._nodes = tuple(pm.get_node(name) for name in _TRUTH_PROPERTIES)
        except BaseException:
            self.close()
            raise

    @property
    def expected_samples(self) -> int:
        """Samples the flight gives if JSBSim flies it to the end (or to ``duration_s``)."""
        end = self.info.script_end_s if self.duration_s is None else min(self.duration_s, self.info.script_end_s)
        return int(math.floor(end * self.info.receiver_rate_hz + 1e-9)) + 1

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

    def samples(self) -> Iterator[TruthSample]:
        run = self.fdm.run
        steps = self.info.steps_per_sample
        last = None if self.duration_s is None else int(math.floor(self.duration_s * self.info.receiver_rate_hz + 1e-9))
        k = 0
        yield self._truth(0)
        try:
            while last is None or k < last:
                for _ in range(steps):
                    if not run():
                        return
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
            self._scratch.cleanup()
            self._scratch = None
        if self._previous_logger is not None:
            jsbsim.set_logger(self._previous_logger)
            self._previous_logger = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
