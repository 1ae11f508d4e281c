"""A campaign's journal: each task's outcomes, kept the moment the task ends, in the campaign's
folder (``journal/``). With it a campaign killed or cut resumes where it was: ``jsbnav campaign``
into the same folder reads the tasks done (the same grid point, seeds, scenario as resolved,
monitors and scoring: :func:`task_key`) instead of flying them again, and flies the rest.

A task's file is written atomically (a temporary file renamed over it): a campaign killed while it
writes one leaves the task not done, never half a record. A file that cannot be read (of another
jsbnav, or damaged) is a task not done: it is flown again.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import WriteError

__all__ = ["JOURNAL_DIR", "Journal", "scenario_digest", "task_key"]

JOURNAL_DIR = "journal"


def task_key(task: Any, digest: str | None = None) -> str:
    """What makes a task's outcomes the same: everything it flies and scores with (its index in
    the plan aside: a grid grown by a value keeps the tasks it had). ``digest``: the task's
    :func:`scenario_digest`, when the caller has it already."""
    what = [task.point, task.seeds, digest or scenario_digest(task.scenario), [repr(m) for m in task.monitors],
            repr(task.model), task.model_only, task.true_speed_mps, task.recorded_speed_mps, task.grace_s, task.settle_s,
            task.keep_series, repr(task.autopilot)]
    return hashlib.sha256(json.dumps(what, default=repr, sort_keys=True).encode()).hexdigest()[:24]


def scenario_digest(scenario: Any) -> str:
    """A digest of the scenario as resolved (every task of a grid point shares it: it is worked out
    once a point, not once a task; a million-flight campaign has 15,625 tasks)."""
    return hashlib.sha256(json.dumps(scenario.resolved(), default=repr, sort_keys=True).encode()).hexdigest()


class Journal:
    """The journal of the campaign in ``out_dir``: :meth:`done` reads a task's outcomes back,
    :meth:`record` keeps them."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / JOURNAL_DIR
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError.from_os_error(self.path, exc) from None
        self.resumed = 0  # tasks read back instead of flown
        # The tasks recorded before this campaign began, by file name: one listing, so that a new
        # campaign (none) starts its first flight without working out every task's key first.
        self._recorded = {p.name for p in self.path.glob("task-*.pickle")}
        self._digests: dict[int, tuple[Any, str]] = {}  # id(scenario) -> (the scenario, kept alive; its digest)

    def _file(self, task: Any) -> Path:
        known = self._digests.get(id(task.scenario))
        if known is None:
            known = self._digests[id(task.scenario)] = (task.scenario, scenario_digest(task.scenario))
        return self.path / f"task-{task_key(task, known[1])}.pickle"

    def done(self, task: Any) -> list | None:
        """The task's outcomes from an earlier campaign into this folder; None: not done."""
        if not self._recorded:
            return None
        path = self._file(task)
        if path.name not in self._recorded:
            return None
        try:
            with path.open("rb") as fh:
                outcomes = pickle.load(fh)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, ValueError):
            return None
        if not isinstance(outcomes, list) or len(outcomes) != len(task.seeds):
            return None
        self.resumed += 1
        return outcomes

    def record(self, task: Any, outcomes: Sequence) -> None:
        """Keep the task's outcomes (only completed flights: a failed one is flown again on resume)."""
        if any(o.status != "completed" for o in outcomes):
            return
        path = self._file(task)
        tmp = path.with_name(path.name + ".tmp")
        try:
            with tmp.open("wb") as fh:
                pickle.dump(list(outcomes), fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except OSError as exc:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # the folder has gone or turned read-only
                pass
            raise WriteError.from_os_error(path, exc) from None
