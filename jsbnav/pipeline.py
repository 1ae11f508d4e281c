"""The run's per-sample pipeline: every output of a run is a consumer of its samples.

Each receiver sample is made once (the flight's truth, each channel's error, the receiver's fix:
a :class:`~jsbnav.samples.Sample`) and handed to the run's consumers in order. A consumer is any
object with

- ``consume(sample)``: called once per sample, in the pipeline's order (``consume = None`` for
  an output that has nothing to do per sample, such as the telemetry log the table's helper writes);
- ``close()``: called once when the flight has ended, however it ended: the last chance to write
  what it holds; it may raise :class:`~jsbnav.errors.JsbnavError`;
- ``summary()``: its part of ``summary.json``, as ``{section: value}``, read after ``close()``.

When the run's receivers are in the table's helper (:class:`jsbnav.records.table.HelperReceivers`:
nothing in the run's process needs a fix), this process's samples carry only the truth, with
``errors`` and ``fix`` None, and its pipeline holds only outputs that need no more: the helper's
feed, the pacing, the progress line, the callback. The helper runs the table, the log and the
counts on full samples, with the same protocol.

The outputs are the table (:mod:`jsbnav.records.table`), the ground truth's counts
(:mod:`jsbnav.records.summary`), the live MAVLink stream (:mod:`jsbnav.mavlink.stream`), the
property-tree publish of the embedded closed loop (:mod:`jsbnav.sim.gnss_properties`) and a lockstep
controller (:mod:`jsbnav.autopilots`); the pacing to the wall clock and the progress line below
are consumers too. :func:`jsbnav.runner.run_scenario` builds the list from the scenario: adding an
output is one class and one line there.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable
from typing import Any, Protocol, TextIO

from .errors import JsbnavError
from .records.summary import nearest_rank
from .samples import Sample

__all__ = ["Consumer", "Pipeline", "Pacing", "Progress", "SampleCallback"]


class Consumer(Protocol):
    consume: Callable[[Sample], None] | None

    def close(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


class Pipeline:
    """The consumers of one run, in the order each sample reaches them.

    Consumers added with ``close=False`` belong to the caller (a lockstep driver the command line
    opened): they take every sample and give their summary, but the caller closes them.
    """

    def __init__(self):
        self._consumers: list[Consumer] = []
        self._owned: list[Consumer] = []

    def add(self, consumer: Consumer, *, close: bool = True) -> Consumer:
        self._consumers.append(consumer)
        if close:
            self._owned.append(consumer)
        return consumer

    def named_consumers(self) -> tuple[tuple[str, Consumer], ...]:
        """The consumers with a per-sample call, in order (what the run's loop calls for every sample),
        each with its class name (the run's timing: :mod:`jsbnav.run_timing`)."""
        return tuple((type(c).__name__, c) for c in self._consumers if c.consume is not None)

    def close(self) -> JsbnavError | None:
        """Close every consumer the run owns, in order, each one even when an earlier one failed
        (whatever the links did, the table gets its last rows); returns the first failure."""
        first: JsbnavError | None = None
        owned, self._owned = self._owned, []
        for consumer in owned:
            try:
                consumer.close()
            except JsbnavError as exc:
                first = first or exc
        return first

    def summary(self, into: dict[str, Any]) -> dict[str, Any]:
        """Merge the consumers' parts of the summary into ``into`` and return it: a section that is
        a dict on both sides is merged key by key (``timing.realtime`` into the run's ``timing``)."""
        for consumer in self._consumers:
            for section, value in consumer.summary().items():
                if isinstance(value, dict) and isinstance(into.get(section), dict):
                    into[section] = {**into[section], **value}
                else:
                    into[section] = value
        return into


class Pacing:
    """Locks simulated time to the wall clock: sample t goes out at start + t / factor.

    As a consumer it holds each sample back until its time; a free-running lockstep driver is
    paced frame by frame instead (:meth:`paced`), and then it takes no samples.
    """

    def __init__(self, factor: float, stop_reason: Callable[[], str | None]):
        self.factor = factor
        self._stop_reason = stop_reason
        self.start: float | None = None
        self.lateness_s = array("d")  # one a sample, or one a frame when a free-running driver is paced
        self.last: tuple[float, float] = (0.0, 0.0)  # (simulated t, wall clock) of the last sample
        self.consume: Callable[[Sample], None] | None = self._consume

    def _consume(self, sample: Sample) -> None:
        self.wait(sample.truth.time_s)

    def paced(self, frame: Callable[[], bool | None], time_s: Callable[[], float]) -> Callable[[], bool | None]:
        """``frame`` released at its simulated time ``time_s()`` on the wall clock, instead of the samples."""
        self.consume = None

        def paced_frame() -> bool | None:
            self.wait(time_s())
            return frame()
        return paced_frame

    def wait(self, t_s: float) -> None:
        now = time.perf_counter()
        if self.start is None:
            self.start = now - t_s / self.factor
        target = self.start + t_s / self.factor
        stop = self._stop_reason
        while target - now > 0.002 and stop() is None:
            time.sleep(min(target - now - 0.001, 0.05))  # sleep most of the way, then spin: sleep overshoots
            now = time.perf_counter()
        while (now := time.perf_counter()) < target and stop() is None:
            pass
        self.lateness_s.append(now - target)
        self.last = (t_s, now)

    def close(self) -> None:
        pass

    def summary(self) -> dict[str, Any]:
        achieved = None
        if len(self.lateness_s) > 1:
            (t_last, wall_last), wall_first = self.last, self.start + self.lateness_s[0]
            achieved = t_last / (wall_last - wall_first) if wall_last > wall_first else None
        late = self.lateness_s
        pick = (lambda q: nearest_rank(late, q)) if late else (lambda q: None)
        # Lateness: how far after its due time each sample was released to be encoded and sent.
        return {"timing": {"realtime": {
            "factor": self.factor, "achieved_factor": achieved, "samples": len(late), "lateness_p50_s": pick(0.5),
            "lateness_p99_s": pick(0.99), "lateness_max_s": max(late) if late else None}}}


class Progress:
    """A one-line progress indicator on a terminal, updated at most four times a second."""

    def __init__(self, stream: TextIO, total_s: float):
        self.stream = stream
        self.total_s = total_s
        self.start = time.perf_counter()
        self.next_update = self.start

    def consume(self, sample: Sample) -> None:
        if sample.index & 63:
            return
        now = time.perf_counter()
        if now < self.next_update:
            return
        self.next_update = now + 0.25
        sim_s = sample.truth.time_s
        wall = now - self.start
        speed = f"{sim_s / wall:6.0f}x real time" if wall > 0 else ""
        pct = 100.0 * sim_s / self.total_s if self.total_s > 0 else 100.0
        self._write(f"\r  t = {sim_s:8.1f} / {self.total_s:.1f} s  {pct:5.1f}%  {speed}")

    def close(self) -> None:
        self._write("\r" + " " * 60 + "\r")

    def _write(self, text: str) -> None:
        """A terminal that has closed ends the progress line, not the flight."""
        if self.stream is None:
            return
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            self.stream = None

    def summary(self) -> dict[str, Any]:
        return {}


class SampleCallback:
    """``callback(k)`` after sample k has reached every output before it (tests interrupt runs with it)."""

    def __init__(self, callback: Callable[[int], None]):
        self._callback = callback

    def consume(self, sample: Sample) -> None:
        self._callback(sample.index)

    def close(self) -> None:
        pass

    def summary(self) -> dict[str, Any]:
        return {}
