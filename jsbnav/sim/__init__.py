"""Everything that talks to JSBSim: the flight and its true state, the aircraft, the sensors, the controls.

One module a job, in the order a flight uses them:

- :mod:`.script`: a JSBSim script read before it is flown (its aircraft, run, FDM step, the
  receiver periods it can be sampled at, the property names it mentions);
- :mod:`.aircraft`: where aircraft are found (``aircraft_configs/``, then JSBSim's), and the
  folders the project ships;
- :mod:`.variant`: aircraft variants of ``aircraft_configs/``, their XML written into the run
  folder (read with a parser, :mod:`.jsbsim_xml`);
- :mod:`.fdm`: the JSBSim adapter: FGFDMExec made and loaded, JSBSim's failures as FlightError;
- :mod:`.flight`: the flight, stepped and sampled at the receiver rate (the per-step loop);
- :mod:`.gnss_properties`: the receiver's fix published into the property tree;
- :mod:`.sensors`: IMU, magnetometer and air data from the flight's state, with seeded noise;
- :mod:`.controls`: mapping files from a controller's outputs onto JSBSim's control properties.

The public names of each module are listed here once (:data:`EXPORTS`) and may be imported from
the package (``from jsbnav.sim import Flight``); they load on first use, as :mod:`jsbnav`'s do.
Inside jsbnav each module imports a name from the module that defines it.
"""

from __future__ import annotations

import importlib
from typing import Any

# module -> its public names (each module's __all__, which tests/test_flight.py holds to this)
EXPORTS: dict[str, tuple[str, ...]] = {
    "script": ("MIN_FDM_DT_S", "RECEIVER_PERIOD_TOLERANCE", "WHOLE_STEPS_TOLERANCE", "ScriptInfo", "resolve_script",
               "read_script", "script_aircraft", "whole_steps", "expected_samples", "flight_property_names"),
    "aircraft": ("data_dir", "PROJECT_AIRCRAFT_DIR", "VARIANT_FILE", "find_aircraft", "available_aircraft"),
    "variant": ("AircraftVariant", "OutsideAutopilot", "read_variant", "materialize_aircraft", "left_out"),
    "jsbsim_xml": ("XmlElement", "XmlText", "read_xml", "defined_names"),
    "fdm": ("JSBSimError", "jsbsim_root", "one_line", "JSBSimLog", "SCRATCH_DIR", "JSBSimScratch", "load_fdm", "reset_fdm"),
    "flight": ("FlightInfo", "Flight"),
    "gnss_properties": ("GNSS_PREFIX", "GNSS_PROPERTIES", "fix_readers", "FixPublisher"),
    "sensors": ("SensorNoise", "SensorReading", "SensorModel", "magnetic_field_ned_gauss", "field_from_angles", "body_from_ned"),
    "controls": ("CONTROLS_FILE", "SOURCES", "ControlInput", "ControlMap", "load_controls", "BoundControls"),
}

_MODULE_OF = {name: module for module, names in EXPORTS.items() for name in names}

__all__ = list(_MODULE_OF)


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:  # also how `from jsbnav.sim import flight` finds the submodule
        raise AttributeError(f"module 'jsbnav.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
