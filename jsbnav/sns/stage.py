"""The run's receivers as one stage of its pipeline: a truth in, a :class:`~jsbnav.samples.Sample` out.

Each channel of each receiver has its error model (:mod:`.model`, eqs. (5)-(10)) with its own
random streams, and each receiver turns the truth and its channels' errors into a fix
(:mod:`.receiver`). The stage holds them all, so that the same stage runs wherever the run puts
it: in the run's own process, between the flight's samples, when something there needs the fixes
(a live stream, a lockstep autopilot, an aircraft flying on them), or in the table's helper process,
on the other core, when only the records do (:class:`jsbnav.records.table.HelperReceivers`). Both
give the same samples to the bit: the streams are keyed by seed and channel, never by process.
"""

from __future__ import annotations

import math

from ..samples import Sample, TruthSample
from .model import SNSErrorModel
from .receiver import Receiver

__all__ = ["ReceiverStage", "SECOND_RECEIVER"]

SECOND_RECEIVER = "receiver2"  # a second receiver's scenario table, and the key of its random streams ("receiver2.ground_speed", ...)


class ReceiverStage:
    """The error models and receivers of a scenario; :attr:`sample` ``(k, truth)`` makes sample k."""

    def __init__(self, scenario, receiver_rate_hz: float):
        """``scenario``: a :class:`jsbnav.scenario.Scenario` (its seed, channels, receiver and second
        receiver); ``receiver_rate_hz``: the rate flown (:attr:`jsbnav.sim.flight.FlightInfo.receiver_rate_hz`)."""
        # One model per channel, each with its own random streams (the channel name is in their seed).
        self._steps = tuple((name, SNSErrorModel(p, scenario.seed, channel=name).step) for name, p in scenario.sns.items())
        self._fix = Receiver(scenario.receiver, math.sqrt(scenario.ground_speed.variance_states[0]), receiver_rate_hz,
                             scenario.seed).fix
        second = scenario.second_receiver
        self.sample = self._one
        if second is not None:  # its own models: its channels' streams are keyed "receiver2.NAME"
            self._steps2 = tuple((name, SNSErrorModel(p, scenario.seed, channel=f"{SECOND_RECEIVER}.{name}").step)
                                 for name, p in second.sns.items())
            self._fix2 = Receiver(second.receiver, math.sqrt(second.ground_speed.variance_states[0]), receiver_rate_hz,
                                  scenario.seed, name=SECOND_RECEIVER, explicit_quality=True).fix
            self.sample = self._two

    def _one(self, k: int, truth: TruthSample) -> Sample:
        errors = {name: step() for name, step in self._steps}
        return Sample(k, truth, errors, self._fix(truth, errors))

    def _two(self, k: int, truth: TruthSample) -> Sample:
        errors = {name: step() for name, step in self._steps}
        errors2 = {name: step() for name, step in self._steps2}
        return Sample(k, truth, errors, self._fix(truth, errors), errors2, self._fix2(truth, errors2))
