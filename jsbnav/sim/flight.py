"""The flight: one JSBSim run of a script, stepped and sampled at the receiver rate.

:class:`Flight` loads the script (its aircraft found by :mod:`.aircraft`, a variant written by
:mod:`.variant`, JSBSim set up by :mod:`.fdm`) and runs the per-step loop: the truth at t = 0 and
every receiver period, with a lockstep controller's frames between the steps. JSBSim's imperial
units become SI right here (ft -> m, fps -> m/s, rad -> deg), so nothing downstream sees a foot.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import FlightError
from ..samples import RECEIVER_NO_FIX, BodyState, TruthSample
from ..units import FPS_TO_MPS, FT_TO_M, M_TO_FT, MPS_TO_FPS, PSF_TO_PA, RAD_TO_DEG, RANKINE_TO_K
from .aircraft import find_aircraft
from .controls import CONTROLS_FILE, BoundControls, ControlMap, load_controls
from .fdm import JSBSimError, JSBSimLog, JSBSimScratch, load_fdm, one_line, reset_fdm
from .gnss_properties import GNSS_PROPERTIES, fix_readers
from .script import ScriptInfo, expected_samples, flight_property_names, read_script
from .variant import left_out, materialize_aircraft

if TYPE_CHECKING:
    from ..samples import Fix

__all__ = ["FlightInfo", "Flight"]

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


@dataclass(frozen=True)
class FlightInfo:
    """What a flight is, as loaded: its script and aircraft, the FDM and receiver rates flown, and
    what an outside autopilot's flight left out of the aircraft."""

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


def _flight_info(script: Path, receiver_rate_hz: float, output_dir: Path, properties: tuple[tuple[str, float], ...],
                 outside_autopilot: bool) -> tuple[FlightInfo, ScriptInfo, Path]:
    """What the flight will be, before JSBSim loads it: the script read and checked, the receiver
    rate flown, the aircraft found and (a variant) written into ``output_dir/aircraft``; with the
    script's :class:`~jsbnav.sim.script.ScriptInfo` and the folder JSBSim loads the aircraft from."""
    info = read_script(script)
    steps = info.steps_per_sample(receiver_rate_hz)
    flown_rate_hz = info.flown_rate_hz(receiver_rate_hz)
    aircraft_dir = find_aircraft(info.aircraft, script)
    # An outside autopilot flies: the aircraft's own is left out, unless the flight uses it (left_out).
    dropped, kept = left_out(info.aircraft, aircraft_dir, flight_property_names(script, properties)) if outside_autopilot else ((), None)
    load_dir = materialize_aircraft(info.aircraft, aircraft_dir, output_dir / "aircraft", leave_out=bool(dropped))
    flight = FlightInfo(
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
    return flight, info, load_dir


class Flight:
    """One JSBSim run of a script, sampled at the receiver rate.

    ``samples()`` yields the truth at t = 0 (after the initial conditions) and then every receiver
    period, until the script ends or ``duration_s`` is reached. Between two samples a caller may
    read or write JSBSim properties through :attr:`fdm` (the closed loop does).
    JSBSim's own output files (the aircraft's and script's <output> directives) are off unless
    ``jsbsim_output``; when on they go to ``output_dir``, as does anything else JSBSim writes.
    With ``outside_autopilot`` (an outside autopilot flies: ArduPilot, PX4) an aircraft variant
    leaves out its own autopilot (:class:`~jsbnav.sim.variant.OutsideAutopilot`); :attr:`info` says what was left out.
    """

    def __init__(self, script: Path, receiver_rate_hz: float, *, output_dir: Path, duration_s: float | None = None,
                 jsbsim_output: bool = False, properties: Iterable[tuple[str, float]] = (), outside_autopilot: bool = False):
        script = Path(script).resolve()  # JSBSim reads relative paths against its own root
        if not script.is_file():
            raise FlightError(f"JSBSim script {script} not found")
        if duration_s is not None and not (duration_s > 0):
            raise FlightError(f"flight duration must be > 0 s, got {duration_s!r}")
        output_dir = Path(output_dir).absolute()  # JSBSim resolves relative paths against its own root, not ours
        self._properties = tuple(properties)
        self.info, script_info, load_dir = _flight_info(script, receiver_rate_hz, output_dir, self._properties, outside_autopilot)
        # A duration past the script's end means the script's end.
        self.duration_s = None if duration_s is None or duration_s >= script_info.end_s else duration_s
        self.log = JSBSimLog()
        self.step_s = 0.0  # wall time in FDM steps made by samples() itself (a compiled lockstep counts its own)
        self._scratch: JSBSimScratch | None = None
        self.log.install()
        try:
            if jsbsim_output:
                output_dir.mkdir(parents=True, exist_ok=True)
            else:
                self._scratch = JSBSimScratch(output_dir)
            self.fdm = load_fdm(script, load_dir, output_dir if self._scratch is None else self._scratch.path, self.log,
                                jsbsim_output=jsbsim_output, aircraft=script_info.aircraft, properties=self._properties,
                                dt_s=script_info.dt_s)
            self._bind_state(self.fdm.get_property_manager())
        except BaseException:
            self.close()
            raise

    def _bind_state(self, pm) -> None:
        """The property nodes the per-step loop reads and :meth:`publish` writes, looked up once."""
        self._nodes = tuple(pm.get_node(name) for name in _TRUTH_PROPERTIES)
        self._gnss_setters = tuple(pm.get_node(name, True).set_double_value for name in GNSS_PROPERTIES)
        self._body_nodes = tuple((pm.get_node(name).get_double_value, factor) for name, factor in _BODY_PROPERTIES)
        self._time_node = pm.get_node("simulation/sim-time-sec")
        self._fixes = 0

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
        reset_fdm(self.fdm, self.info.script, self._properties)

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
        run, clock = self.fdm.run, time.monotonic  # the steps' wall time: two clock reads a frame (step_s)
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
                    stepped_at = clock()
                    for _ in range(steps):
                        if not run():
                            return
                    self.step_s += clock() - stepped_at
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
                        stepped_at = clock()
                        for _ in range(steps_per_frame):
                            if not run():
                                return
                        self.step_s += clock() - stepped_at
                        left -= 1
                k += 1
                yield self._truth(k)
        except JSBSimError as exc:
            raise FlightError(
                f"{self.info.script}: JSBSim failed at t = {(k + 1) / self.info.receiver_rate_hz:.3f} s: "
                f"{one_line(exc)}; the {k + 1} samples before it are kept"
            ) from None

    def close(self) -> None:
        """Give JSBSim's logger back and drop its scratch output; safe to call twice."""
        if self._scratch is not None:
            self._scratch.remove()
            self._scratch = None
        self.log.restore()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
