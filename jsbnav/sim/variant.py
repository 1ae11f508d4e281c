"""Aircraft variants: an aircraft of ``aircraft_configs/`` that is another aircraft plus systems of
its own (``NAME/variant.toml``), written for a flight into its run folder.

:func:`materialize_aircraft` writes the variant's XML (the base's, with the variant's systems added
and, when an outside autopilot flies it, the base's own autopilot left out: :func:`left_out` says
whether) beside links to every other file of the base. The base's XML is read with a parser
(:mod:`.jsbsim_xml`) and edited at the elements' spans: every other byte stays the base's.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ..errors import FlightError
from ..tomltable import Table, load_toml
from .aircraft import VARIANT_FILE, find_aircraft
from .fdm import jsbsim_root
from .jsbsim_xml import XmlElement, XmlText, defined_names, read_xml

__all__ = ["AircraftVariant", "OutsideAutopilot", "read_variant", "materialize_aircraft", "left_out"]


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


def _link_or_copy(target: Path, link: Path) -> None:
    try:
        link.symlink_to(target, target_is_directory=target.is_dir())
    except OSError:  # a file system without symbolic links
        if target.is_dir():
            shutil.copytree(target, link)
        else:
            shutil.copy2(target, link)



def _read_aircraft_xml(path: Path) -> XmlText:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FlightError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise FlightError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return read_xml(text, path)


def _system_file(base_folder: Path, file: str) -> Path | None:
    """Where JSBSim finds a system or autopilot file an aircraft names: its folder, its Systems/, JSBSim's systems/."""
    for d in (base_folder, base_folder / "Systems", jsbsim_root() / "systems"):
        if (d / f"{file}.xml").is_file():
            return d / f"{file}.xml"
    return None


def _left_out_elements(variant: AircraftVariant, base: XmlText) -> tuple[list[XmlElement], set[str]]:
    """The base's ``[outside_autopilot] leave_out`` elements (``<system file=...>`` or
    ``<autopilot file=...>``), in the order they come, and the property names those elements and
    their files define, ``hold_zero`` included."""
    outside = variant.outside_autopilot
    base_path = variant.base_dir / variant.base / f"{variant.base}.xml"
    elements, defined = [], set(outside.hold_zero)
    for file in outside.leave_out:
        found = [e for e in base.elements if e.tag in ("system", "autopilot") and e.attributes.get("file") == file]
        if len(found) != 1:
            raise FlightError(f"{variant.folder / VARIANT_FILE}: outside_autopilot.leave_out: {base_path} has "
                              f"{len(found)} <system file=\"{file}\"> or <autopilot file=\"{file}\"> elements, not one")
        path = _system_file(variant.base_dir / variant.base, file)
        if path is None:
            raise FlightError(f"{variant.folder / VARIANT_FILE}: outside_autopilot.leave_out: {file}.xml, which "
                              f"{base_path.name} names, is not found")
        defined |= defined_names(_read_aircraft_xml(path).elements) | defined_names(base.within(found[0]))
        elements.append(found[0])
    return sorted(elements, key=lambda e: e.start), defined


def _own_autopilot_left_out(variant: AircraftVariant, base: XmlText) -> list[tuple[int, int, str]]:
    """The edits (start, end, new text) that take the base's ``[outside_autopilot] leave_out``
    elements out: the first replaced by a system declaring the ``hold_zero`` properties at 0, the
    others by a comment."""
    outside = variant.outside_autopilot
    hold = "".join(f'\n      <property value="0">{p}</property>' for p in outside.hold_zero)
    put = (f'<system name="jsbnav: left out for an outside autopilot: {", ".join(outside.leave_out)}">'
           f"<!-- {variant.folder / VARIANT_FILE} [outside_autopilot]; what they fed the flight controls, at 0 -->{hold}\n    </system>")
    return [(e.start, e.end, put if i == 0 else f"<!-- jsbnav: the {e.tag} of {e.attributes['file']}.xml, left out -->")
            for i, e in enumerate(_left_out_elements(variant, base)[0])]


def _variant_xml(variant: AircraftVariant, leave_out: bool) -> str:
    """The variant's aircraft XML: the base's, with a comment saying so after the XML declaration,
    ``<system file=...>`` elements for the variant's systems before ``</fdm_config>`` and, with
    ``leave_out``, without its ``[outside_autopilot]`` elements; every other byte the base's."""
    base_folder = variant.base_dir / variant.base
    base = _read_aircraft_xml(base_folder / f"{variant.base}.xml")
    if base.root.tag != "fdm_config" or base.root.end_tag is None:
        raise FlightError(f"{base_folder / variant.base}.xml: not a JSBSim aircraft (no </fdm_config>)")
    header = f"<!-- jsbnav: aircraft variant {variant.name}, written from {variant.folder / VARIANT_FILE}; base {base_folder}. -->\n"
    edits = []
    if leave_out and variant.outside_autopilot is not None:
        edits = _own_autopilot_left_out(variant, base)
        header += f"<!-- jsbnav: flown by an outside autopilot: {', '.join(variant.outside_autopilot.leave_out)} left out. -->\n"
    added = "".join(f'    <system file="{Path(s).stem}"/>  <!-- jsbnav variant {variant.name}: {variant.folder / s} -->\n'
                    for s in variant.systems)
    edits = [(base.prolog_end, base.prolog_end, header), *edits, (base.root.end_tag, base.root.end_tag, added)]
    parts, at = [], 0
    for start, end, new in edits:  # in the order they come in the base: the header, the root's inside, its end
        parts += [base.data[at:start], new.encode("utf-8")]
        at = end
    return b"".join(parts + [base.data[at:]]).decode("utf-8")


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
    text = _variant_xml(variant, leave_out)
    base_folder = variant.base_dir / variant.base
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
    (:func:`~jsbnav.sim.script.flight_property_names`); and, when it keeps them because the flight
    names a property they define, why (otherwise None)."""
    folder = aircraft_dir / name
    if (folder / f"{name}.xml").is_file():
        return (), None
    variant = read_variant(folder)
    if variant.outside_autopilot is None:
        return (), None
    base = _read_aircraft_xml(variant.base_dir / variant.base / f"{variant.base}.xml")
    named = sorted(set(uses) & _left_out_elements(variant, base)[1])
    if named:
        return (), (f"kept {', '.join(variant.outside_autopilot.leave_out)}: the flight names {named[0]!r}, "
                    "which the aircraft's own autopilot defines")
    return variant.outside_autopilot.leave_out, None
