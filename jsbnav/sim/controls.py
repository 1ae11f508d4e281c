"""Control mappings: what an external controller's outputs do to a JSBSim aircraft.

One file per aircraft, ``aircraft_configs/NAME/controls.toml``, maps every input an outside
controller can send onto a JSBSim control property. Every entry is linear and clipped::

    property = clip(input * scale + offset, min, max)

The inputs, each an array of tables in the file:

``[[hil_actuator]]``
    HIL_ACTUATOR_CONTROLS ``controls[index]`` (index 0-15). With control allocation (PX4 v1.14 on)
    index i is PX4's output channel i + 1, whose function ``PWM_MAIN_FUNC<i+1>`` sets (SITL; HITL:
    ``HIL_ACT_FUNC<i+1>``): motors 0..1, servos -1..1 with + the positive torque, and all 0 while
    PX4 is disarmed (PX4's pwm_out_sim/PWMSim.cpp, simulator_mavlink actuator_controls_from_outputs).
``[[manual_control]]``
    MANUAL_CONTROL axes, index 0-3 = x (pitch), y (roll), z (thrust), r (yaw); -1000..1000
    (z 0..1000 by convention). An axis sent as INT16_MAX is "not used" and leaves the property.
``[[rc_override]]``
    RC_CHANNELS_OVERRIDE ``chanN_raw``, index N = 1-18, in microseconds of PWM. 0 and UINT16_MAX
    mean "no change" (MAVLink: release to the RC, or ignore) and leave the property as it is.
``[[servo]]``
    ArduPilot's JSON SITL servo outputs (:mod:`jsbnav.autopilots.ardupilot_json`), by ``channel`` 1-32 with
    ``pwm_min``/``pwm_max``, ``min``/``max`` and ``reversed`` instead of scale and offset:
    ``pwm_min`` gives ``min`` (``max`` when reversed), ``pwm_max`` gives ``max``.

Parsing is pure; :class:`BoundControls` is a mapping bound to a loaded aircraft's property nodes
(:meth:`jsbnav.sim.flight.Flight.bind_controls` looks them up).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import FlightError
from ..tomltable import Table, load_toml

__all__ = ["CONTROLS_FILE", "SOURCES", "ControlInput", "ControlMap", "load_controls", "BoundControls"]

CONTROLS_FILE = "controls.toml"

# source -> (valid indices, what the index is called in the file)
SOURCES: dict[str, tuple[range, str]] = {
    "hil_actuator": (range(16), "index"),
    "manual_control": (range(4), "index"),
    "rc_override": (range(1, 19), "index"),
    "servo": (range(1, 33), "channel"),
}


@dataclass(frozen=True)
class ControlInput:
    """One input of a source mapped onto one JSBSim property: ``clip(raw * scale + offset, min, max)``."""

    source: str
    index: int  # controls[] index, MANUAL_CONTROL axis, RC channel (1-based) or servo channel (1-based)
    property: str
    scale: float = 1.0
    offset: float = 0.0
    minimum: float = -math.inf
    maximum: float = math.inf

    def value(self, raw: float) -> float:
        v = raw * self.scale + self.offset
        return self.minimum if v < self.minimum else self.maximum if v > self.maximum else v


@dataclass(frozen=True)
class ControlMap:
    """Every mapped input of one aircraft, by source."""

    path: Path | None
    inputs: tuple[ControlInput, ...]

    def of(self, source: str) -> tuple[ControlInput, ...]:
        return tuple(i for i in self.inputs if i.source == source)

    def properties(self) -> list[str]:
        return sorted({i.property for i in self.inputs})


def _entry(t: Table, source: str) -> ControlInput:
    indices, index_key = SOURCES[source]
    index = t.integer(index_key, required=True)
    if index not in indices:
        raise t.error(f"{t.name(index_key)} must be in {indices.start}..{indices.stop - 1}, got {index!r}")
    prop = t.string("property", required=True)
    if not prop or any(c.isspace() for c in prop):
        raise t.error(f"{t.name('property')} must be a JSBSim property name such as fcs/aileron-cmd-norm, got {prop!r}")
    lo = t.number("min", default=-math.inf)
    hi = t.number("max", default=math.inf)
    if source == "servo":
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise t.error(f"{t.name('min')} and {t.name('max')} are required for a servo: the property's range")
        pwm_lo = t.number("pwm_min", default=1000.0, minimum=0.0, maximum=65535.0)
        pwm_hi = t.number("pwm_max", default=2000.0, minimum=0.0, maximum=65535.0)
        if not pwm_hi > pwm_lo:
            raise t.error(f"{t.name('pwm_max')} must be > pwm_min = {pwm_lo:g}, got {pwm_hi:g}")
        reversed_ = t.boolean("reversed", False)
        scale = (hi - lo) / (pwm_hi - pwm_lo)
        offset = lo - pwm_lo * scale
        if reversed_:  # pwm_min -> max, pwm_max -> min
            scale, offset = -scale, hi + pwm_lo * scale
    else:
        scale = t.number("scale", default=1.0)
        offset = t.number("offset", default=0.0)
    if lo > hi:
        raise t.error(f"{t.name('max')} must be >= min = {lo:g}, got {hi:g}")
    t.done()
    return ControlInput(source, index, prop, scale, offset, min(lo, hi), max(lo, hi))


def load_controls(path: Path) -> ControlMap:
    """Read and check a controls file; a :class:`FlightError` naming the file and key otherwise."""
    top = Table(load_toml(path, "controls file", FlightError), "", str(path), FlightError)
    top.string("description", default="")
    inputs: list[ControlInput] = []
    for source in SOURCES:
        # One input may drive several properties (PX4's rudder output also steers the nose wheel, as a
        # C172's pedals do), but a property takes one input of a source: two would overwrite each other.
        setters: dict[str, tuple[int, str]] = {}
        for t in top.tables(source):
            entry = _entry(t, source)
            if entry.property in setters:
                index, key = setters[entry.property]
                what = SOURCES[source][1]
                raise t.error(f"{entry.property} is mapped twice from {source} ({what} {entry.index}, and {what} {index} in {key})")
            setters[entry.property] = (entry.index, t.key)
            inputs.append(entry)
    top.done()
    return ControlMap(Path(path), tuple(inputs))


class BoundControls:
    """A :class:`ControlMap` bound to one loaded aircraft's property nodes."""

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
