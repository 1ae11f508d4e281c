"""Where aircraft are found: the project's ``aircraft_configs/`` first, then JSBSim's bundled ones.

An aircraft of either folder is ``NAME/NAME.xml``; one of ``aircraft_configs/`` may instead be a
variant of another aircraft, ``NAME/variant.toml`` (:mod:`.variant` writes its XML for a flight).
:func:`data_dir` finds the folders the project ships, in the installed package or in a checkout.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import FlightError
from .fdm import jsbsim_root

__all__ = ["data_dir", "PROJECT_AIRCRAFT_DIR", "VARIANT_FILE", "find_aircraft", "available_aircraft"]


def data_dir(name: str) -> Path:
    """A folder the project ships (``scenarios``, ``aircraft_configs``): inside the installed
    package, or at the top of the repository when running from a checkout (editable install)."""
    package = Path(__file__).resolve().parent.parent
    installed = package / name
    return installed if installed.is_dir() else package.parent / name


PROJECT_AIRCRAFT_DIR = data_dir("aircraft_configs")
"""Aircraft of this project; searched before JSBSim's bundled aircraft."""

VARIANT_FILE = "variant.toml"  # what makes a folder of aircraft_configs/ an aircraft variant


def _aircraft_dirs() -> tuple[Path, ...]:
    return (PROJECT_AIRCRAFT_DIR, jsbsim_root() / "aircraft")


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
