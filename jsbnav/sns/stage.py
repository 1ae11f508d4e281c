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

from dataclasses import dataclass

from ..samples import Sample, TruthSample
from .channels import GROUND_SPEED
from .model import SNSErrorModel, SNSErrorParams
from .receiver import Receiver, ReceiverConfig

__all__ = ["ReceiverStage", "Receivers", "SecondReceiver", "SECOND_RECEIVER"]

SECOND_RECEIVER = "receiver2"  # a second receiver's scenario table, and the key of its random streams ("receiver2.ground_speed", ...)


@dataclass(frozen=True)
class SecondReceiver:
    """A second, independent GNSS receiver (``[receiver2]``): GPS 2 of the autopilot.

    Its own channels (``[receiver2.sns.*]``, ground speed required, the reference speed not: it
    is no part of a receiver), with their own random streams, and its own ``[receiver]`` keys,
    events included. It sees the same truth as the first."""

    sns: dict[str, SNSErrorParams]
    receiver: ReceiverConfig = ReceiverConfig()

    @property
    def ground_speed(self) -> SNSErrorParams:
        return self.sns[GROUND_SPEED.name]


@dataclass(frozen=True)
class Receivers:
    """What a run's receivers take of its scenario (:attr:`jsbnav.scenario.Scenario.receivers`):
    the seed, the first receiver's channels and configuration, and a second receiver. All of it
    from this subpackage, so that the table's helper, which is sent it, needs nothing else of jsbnav's."""

    seed: int
    sns: dict[str, SNSErrorParams]  # channel name -> its error model; ground_speed always, first
    receiver: ReceiverConfig = ReceiverConfig()
    second_receiver: SecondReceiver | None = None

    @property
    def ground_speed(self) -> SNSErrorParams:
        return self.sns[GROUND_SPEED.name]


class ReceiverStage:
    """The error models and receivers of a run; :attr:`sample` ``(k, truth)`` makes sample k."""

    def __init__(self, scenario: Receivers, receiver_rate_hz: float):
        """``scenario``: its :class:`Receivers` (a :class:`jsbnav.scenario.Scenario` has the same
        fields); ``receiver_rate_hz``: the rate flown (:attr:`jsbnav.sim.flight.FlightInfo.receiver_rate_hz`)."""
        # One model per channel, each with its own random streams (the channel name is in their seed).
        self._steps = tuple((name, SNSErrorModel(p, scenario.seed, channel=name).step) for name, p in scenario.sns.items())
        self._fix = Receiver(scenario.receiver, scenario.ground_speed.nominal_std, receiver_rate_hz,
                             scenario.seed).fix
        second = scenario.second_receiver
        self.sample = self._one
        if second is not None:  # its own models: its channels' streams are keyed "receiver2.NAME"
            self._steps2 = tuple((name, SNSErrorModel(p, scenario.seed, channel=f"{SECOND_RECEIVER}.{name}").step)
                                 for name, p in second.sns.items())
            self._fix2 = Receiver(second.receiver, second.ground_speed.nominal_std, receiver_rate_hz,
                                  scenario.seed, name=SECOND_RECEIVER, explicit_quality=True).fix
            self.sample = self._two

    def _one(self, k: int, truth: TruthSample) -> Sample:
        errors = {name: step() for name, step in self._steps}
        return Sample(k, truth, errors, self._fix(truth, errors))

    def _two(self, k: int, truth: TruthSample) -> Sample:
        errors = {name: step() for name, step in self._steps}
        errors2 = {name: step() for name, step in self._steps2}
        return Sample(k, truth, errors, self._fix(truth, errors), errors2, self._fix2(truth, errors2))
