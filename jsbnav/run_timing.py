"""Where a run's wall time goes: per activity, and (when asked) per sample.

The run's loop (:func:`jsbnav.runner.run_scenario`) reads the clock at each boundary between its
activities, so the parts add up to the run's wall time (each part runs from the clock read that
ended the one before): a few ``perf_counter`` calls a receiver sample (about 0.1 us each), nothing
per FDM step in Python. The activities:

- ``setup``: from the run's start to its first sample (JSBSim loaded, the outputs opened, the
  table's helper started);
- per sample: ``steps`` (the FDM steps, JSBSim's own time: :attr:`jsbnav.sim.flight.Flight.step_s`
  and a lockstep driver's compiled frames), ``waits`` (a lockstep driver waiting for its
  controller: ArduPilot's next servo frame, PX4's answer, PX4's start-up at the wall clock's pace),
  ``frames`` (the rest of the flight's advance: the controls set, the state encoded and sent, the
  frames' bookkeeping), ``receivers`` (each channel's error and the receiver's fix), then each
  output of the run by its class (:mod:`jsbnav.pipeline`), the live stream's named ``GPS link``
  (what jsbnav sends: GPS_INPUT, the truth), and ``telemetry``: the autopilot's telemetry read
  and recorded, taken out of the outputs that read it (the live stream, PX4's ground station);
- ``close``: the outputs closed (the table's helper finishing its rows and the telemetry log).

The totals go into the summary (``timing.activities_s``). A :class:`RunTiming` made with
``series=True`` and given to the run also keeps each sample's part of each activity (8 bytes an
activity a sample), which a benchmark splits by phase of flight (``benchmarks/sitl_campaign.py``).
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["RunTiming", "SETUP", "STEPS", "WAITS", "FRAMES", "RECEIVERS", "CLOSE", "GPS_LINK", "TELEMETRY"]

SETUP, STEPS, WAITS, FRAMES, RECEIVERS, CLOSE = "setup", "steps", "waits", "frames", "receivers", "close"
GPS_LINK, TELEMETRY = "GPS link", "telemetry"

clock = time.perf_counter


class RunTiming:
    """The run's activities' wall time (s): totals, and with ``series`` each sample's parts."""

    def __init__(self, series: bool = False):
        self.series = series
        self.totals: dict[str, float] = {}
        self.per_sample: dict[str, array] = {}  # activity -> its part in each sample (series only)
        self.sample_times_s: array = array("d")  # each sample's simulated time (series only)
        self.started: float | None = None
        self.ended: float | None = None

    def add(self, name: str, seconds: float) -> None:
        self.totals[name] = self.totals.get(name, 0.0) + seconds

    @property
    def wall_s(self) -> float:
        """From the run's start to its outputs closed: what the parts add up to."""
        return (self.ended or clock()) - (self.started or clock())

    def loop(self, consumers: Sequence[tuple[str, Any]], flight_counters: Callable[[], tuple[float, float]]) -> "_Loop":
        """The per-sample accounting of one run's loop over ``consumers`` ((name, output) pairs, in
        the pipeline's order); ``flight_counters()`` gives (steps s, waits s) so far."""
        return _Loop(self, consumers, flight_counters)

    def summary(self) -> dict[str, Any]:
        return {"wall_s": self.wall_s, "activities_s": dict(self.totals)}


class _Loop:
    """The clock reads of one run's loop: the flight's advance to a sample, then the sample's
    receivers and outputs, each from the clock read that ended the part before. An output that
    reads an autopilot's telemetry times that itself (its ``telemetry_s``: the live stream, PX4's
    ground station), and that time is taken out of its part into ``telemetry``."""

    def __init__(self, timing: RunTiming, consumers: Sequence[tuple[str, Any]], flight_counters: Callable[[], tuple[float, float]]):
        self._timing = timing
        self.calls = [output.consume for _, output in consumers]
        self._counters = flight_counters
        self._steps_s, self._waits_s = flight_counters()
        # steps, waits, frames, receivers, then the outputs, then the telemetry read
        self._names = [STEPS, WAITS, FRAMES, RECEIVERS, *(name for name, _ in consumers), TELEMETRY]
        self._parts = [0.0] * len(self._names)
        self._readers = [(4 + i, output, output.telemetry_s) for i, (_, output) in enumerate(consumers) if hasattr(output, "telemetry_s")]
        if timing.series:
            for name in self._names:
                timing.per_sample.setdefault(name, array("d"))
        self.last = clock()
        timing.add(SETUP, self.last - timing.started)

    def flight(self, now: float) -> None:
        """The flight has advanced to the next sample at ``now``: split its time."""
        steps_s, waits_s = self._counters()
        steps, waits = steps_s - self._steps_s, waits_s - self._waits_s
        self._steps_s, self._waits_s = steps_s, waits_s
        parts = self._parts
        parts[0], parts[1], parts[2] = steps, waits, now - self.last - steps - waits
        self.last = now

    def receivers(self, now: float) -> None:
        self._parts[3] = now - self.last
        self.last = now

    def output(self, index: int, now: float) -> None:
        self._parts[4 + index] = now - self.last
        self.last = now

    def sample_done(self, time_s: float) -> None:
        """Add the sample's parts to the totals (and, with series, to each activity's series)."""
        timing, parts, names = self._timing, self._parts, self._names
        if self._readers:
            readers = []
            for index, output, before in self._readers:
                now = output.telemetry_s
                parts[index] -= now - before
                parts[-1] += now - before
                readers.append((index, output, now))
            self._readers = readers
        totals = timing.totals
        for name, part in zip(names, parts):
            totals[name] = totals.get(name, 0.0) + part
        if timing.series:
            per = timing.per_sample
            for name, part in zip(names, parts):
                per[name].append(part)
            timing.sample_times_s.append(time_s)
        for i in range(len(parts)):
            parts[i] = 0.0
