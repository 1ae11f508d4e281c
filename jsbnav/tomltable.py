"""Reading TOML configuration files: typed getters whose errors name the file, the key, the bound
and the value, and a final unknown-key check that suggests the key meant (``did you mean ...?``).

Scenarios (:mod:`jsbnav.scenario`), aircraft variants and control mappings (:mod:`jsbnav.sim.controls`)
all read their files through :class:`Table`, so every configuration error reads the same way.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import JsbnavError, ScenarioError

__all__ = ["Table", "load_toml"]


def load_toml(path: Path, what: str = "scenario file", error: type[JsbnavError] = ScenarioError) -> dict[str, Any]:
    """The parsed file; ``error`` (one line naming the file) for anything unreadable or not TOML."""
    label = str(path)
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise error(f"{label}: {what} not found") from None
    except IsADirectoryError:
        raise error(f"{label}: is a directory, not a {what}") from None
    except OSError as exc:
        raise error(f"{label}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{label}: not valid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise error(f"{label}: not valid TOML: nested too deeply") from None
    except UnicodeDecodeError:
        raise error(f"{label}: not valid TOML: not UTF-8 text") from None


class Table:
    """A TOML table being read: typed getters that name the key, and a final unknown-key check."""

    def __init__(self, data: Any, key: str, file: str, error: type[JsbnavError] = ScenarioError):
        self.key = key
        self.file = file
        self._error = error
        if not isinstance(data, dict):
            raise self.error(f"{key or 'the file'} must be a table, got {type(data).__name__}")
        self.data = data
        self.used: set[str] = set()
        self.known: set[str] = set()  # every key asked for, present or not: the hints for typos

    def name(self, k: str) -> str:
        shown = k if k.isidentifier() else repr(k)  # a key with a newline must not break the line
        return f"{self.key}.{shown}" if self.key else shown

    def error(self, message: str) -> JsbnavError:
        return self._error(f"{self.file}: {message}")

    def has(self, k: str) -> bool:
        self.known.add(k)
        return k in self.data

    def raw(self, k: str, default: Any = None) -> Any:
        self.used.add(k)
        self.known.add(k)
        return self.data.get(k, default)

    def table(self, k: str, required: bool = False) -> "Table | None":
        self.known.add(k)
        if k not in self.data:
            if required:
                raise self.error(f"missing table [{self.name(k)}]")
            return None
        return Table(self.raw(k), self.name(k), self.file, self._error)

    def tables(self, k: str) -> list["Table"]:
        value = self.raw(k, [])
        if not isinstance(value, list):
            raise self.error(f"{self.name(k)} must be an array of tables ([[{self.name(k)}]]), got {type(value).__name__}")
        return [Table(v, f"{self.name(k)}[{i}]", self.file, self._error) for i, v in enumerate(value)]

    def _absent(self, k: str, required: bool) -> bool:
        """True when ``k`` is not given (an error if it must be)."""
        self.known.add(k)
        if k in self.data:
            return False
        if required:
            raise self.error(f"missing key {self.name(k)}")
        return True

    def string(self, k: str, default: str | None = None, required: bool = False) -> str | None:
        if self._absent(k, required):
            return default
        v = self.raw(k)
        if not isinstance(v, str):
            raise self.error(f"{self.name(k)} must be a string, got {v!r}")
        if "\x00" in v:
            raise self.error(f"{self.name(k)} must not contain a NUL character, got {v!r}")
        return v

    def boolean(self, k: str, default: bool) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise self.error(f"{self.name(k)} must be true or false, got {v!r}")
        return v

    def number(self, k: str, default: float | None = None, required: bool = False, minimum: float | None = None,
               positive: bool = False, allow_inf: bool = False, maximum: float | None = None) -> float | None:
        if self._absent(k, required):
            return default
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(f"{self.name(k)} must be a number, got {v!r}")
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise self.error(f"{self.name(k)} must be a finite number, got {v!r}")
        if positive and not v > 0:
            raise self.error(f"{self.name(k)} must be > 0, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(f"{self.name(k)} must be >= {minimum:g}, got {v!r}")
        if maximum is not None and v > maximum:
            raise self.error(f"{self.name(k)} must be <= {maximum:g}, got {v!r}")
        return v

    def integer(self, k: str, default: int | None = None, required: bool = False, minimum: int | None = None) -> int | None:
        if self._absent(k, required):
            return default
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"{self.name(k)} must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(f"{self.name(k)} must be >= {minimum}, got {v!r}")
        return v

    def numbers(self, k: str, minimum: float | None = None, positive: bool = False, allow_inf: bool = False) -> list[float]:
        v = self.raw(k)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v]
        if not isinstance(v, list) or not v or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            raise self.error(f"{self.name(k)} must be a non-empty list of numbers, got {v!r}")
        out = [float(x) for x in v]
        for i, x in enumerate(out):
            if math.isnan(x) or (math.isinf(x) and not allow_inf):
                raise self.error(f"{self.name(k)}[{i}] must be a finite number, got {x!r}")
            if positive and not x > 0:
                raise self.error(f"{self.name(k)}[{i}] must be > 0, got {x!r}")
            if minimum is not None and x < minimum:
                raise self.error(f"{self.name(k)}[{i}] must be >= {minimum:g}, got {x!r}")
        return out

    def matrix(self, k: str) -> list[list[float]]:
        v = self.raw(k)
        if not isinstance(v, list) or not all(isinstance(row, list) for row in v):
            raise self.error(f"{self.name(k)} must be a matrix: a list of rows, e.g. [[0.99, 0.01], [0.1, 0.9]]; got {v!r}")
        for i, row in enumerate(v):
            if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in row):
                raise self.error(f"{self.name(k)} row {i} must hold numbers only, got {row!r}")
        return [[float(x) for x in row] for row in v]

    def exclusive(self, *keys: str) -> str | None:
        self.known.update(keys)
        present = [k for k in keys if k in self.data]
        if len(present) > 1:
            raise self.error(f"give only one of {', '.join(self.name(k) for k in present)}")
        return present[0] if present else None

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            close = difflib.get_close_matches(k, sorted(self.known), n=1)
            hint = f" (did you mean {self.name(close[0])}?)" if close else ""
            raise self.error(f"unknown key {self.name(k)}{hint}")
