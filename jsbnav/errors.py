"""The project's exceptions: one small hierarchy, so the CLI can turn any of them into one line.

Everything jsbnav raises on purpose derives from :class:`JsbnavError`. Anything else that escapes
to the CLI is a bug and is reported as one.
"""

from __future__ import annotations

__all__ = ["JsbnavError", "ConfigError", "UsageError", "ScenarioError", "SuiteError", "FlightError", "RunInterrupted"]


class JsbnavError(Exception):
    """Base of every error jsbnav raises deliberately."""


class ConfigError(JsbnavError, ValueError):
    """A parameter is out of its domain.

    ``field`` names the parameter with the same dotted path a scenario file uses below its
    channel table (``failure.transition_matrix``), so that the scenario loader can prefix the file
    and the table and the message still names exactly what to fix.
    """

    def __init__(self, field: str, detail: str):
        self.field = field
        self.detail = detail
        super().__init__(f"{field} {detail}")


class UsageError(JsbnavError, ValueError):
    """An argument its caller gave (on the command line: an option) is out of its domain or goes
    against another; the message names the option and the value. The CLI exits 2 for it, as for
    argparse's own usage errors; a bad file is a :class:`ScenarioError` or another error (exit 1)."""


class ScenarioError(JsbnavError):
    """A scenario file cannot be read, parsed or validated; the message names file and key."""


class SuiteError(JsbnavError):
    """A regression suite file cannot be read, parsed or validated; the message names file and key."""


class FlightError(JsbnavError):
    """JSBSim could not load or fly the flight (script, aircraft, divergence)."""


class RunInterrupted(JsbnavError):
    """The run was stopped by SIGINT or SIGTERM; what was recorded up to then is kept."""
