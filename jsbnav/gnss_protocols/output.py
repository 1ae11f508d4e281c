"""The run's receiver outputs: a receiver's fixes as UBX or NMEA bytes on a link, at its rate,
and its answers to the driver at the other end.

A :class:`ReceiverOutput` is one receiver (the scenario's, or its second) speaking one protocol on
one link. At each of the receiver's samples it first reads what the driver sent and answers it
(:mod:`.configuration`: ACK-ACK, MON-VER, polls; garbage counted by :mod:`.frames`), then, at a
navigation epoch, sends the epoch's messages: every message whose rate (every how many epochs;
the output's configuration, then whatever the driver set) falls on it. The epochs are every
``measurement period x receiver rate`` samples (the scenario's ``rate_hz`` at first; a driver's
CFG-RATE, CFG-VALSET ``CFG_RATE_MEAS`` or ``PMTK220`` changes it, to the nearest whole number of
samples, at least one). Between samples :meth:`ReceiverOutput.service` answers the driver without
sending a fix (a lockstep driver calls it per frame, so a driver's configuration is answered
within a frame). :class:`ReceiverOutputs` is the pipeline's consumer of all of a run's outputs.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..mavlink.link import Link
from ..samples import Fix, ReceiverQuality, Sample
from .config import GpsOutputConfig
from .configuration import NmeaConfiguration, UbxConfiguration
from .frames import FrameSplitter, NmeaSentence, UbxFrame
from .link import PtyLink, link_kind, open_receiver_link
from .nmea import NMEA_SENTENCES, NmeaEncoder
from .ubx import UBX_MESSAGES, UbxEncoder

__all__ = ["ReceiverOutput", "ReceiverOutputs", "HandedOutputs", "default_rates", "can_hand_over"]

_MONITORS = ("MON-RF", "MON-HW", "SEC-SIG")  # a u-blox's monitors: once a second, as drivers configure them


def default_rates(catalogue: Sequence[str], names: Sequence[str], rate_hz: float) -> dict[str, int]:
    """Every how many epochs each message of the protocol's ``catalogue`` goes out at first: those of
    ``names`` (the output's), the navigation messages and the NMEA sentences every epoch, the monitors
    once a second (at least every epoch); the others not at all (0) until a driver turns them on."""
    once_a_second = max(1, round(rate_hz))
    return {name: (once_a_second if name in _MONITORS else 1) if name in names else 0 for name in catalogue}


class ReceiverOutput:
    """One receiver's bytes on one link (the module docstring). ``announce`` gets one line when the
    link is open (a pseudo-terminal's device: the driver is to open it); ``report`` the link's
    problems, once each."""

    def __init__(self, config: GpsOutputConfig, receiver_rate_hz: float, start_unix_s: float, nominal: ReceiverQuality,
                 report: Callable[[str, str], None], announce: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, link: Link | None = None):
        """``link``: the output's link, already open (a pseudo-terminal handed over to the table's
        helper: :meth:`~jsbnav.gnss_protocols.link.PtyLink.hand_over`); None: opened here."""
        self.config = config
        self.receiver_rate_hz = receiver_rate_hz
        rate_hz = receiver_rate_hz / config.decimation(receiver_rate_hz)
        names = config.names
        meas_ms = round(1000.0 / rate_hz)
        catalogue = UBX_MESSAGES if config.protocol == "ubx" else NMEA_SENTENCES
        rates = default_rates(catalogue, names, rate_hz)
        if config.protocol == "ubx":
            self._encoder = UbxEncoder(start_unix_s, nominal)
            self.configuration: UbxConfiguration | NmeaConfiguration = UbxConfiguration(
                rates, meas_ms, config.baud, "ubx", latest=self._latest)
        else:
            self._encoder = NmeaEncoder(start_unix_s, nominal, config.talker)
            self.configuration = NmeaConfiguration(rates, meas_ms, config.baud)
        self._order = catalogue  # the epoch's order, whatever the driver enables
        self._splitter = FrameSplitter()
        self._last: tuple[Fix, float] | None = None
        self.epochs = 0
        self.withheld = 0  # epochs whose fix the receiver withheld (sent nothing)
        self.sent = Counter()  # message name -> how many went out
        self.answers = Counter()  # "poll", "set", "refused", "unknown", "ignored"
        self._countdown = 0  # samples until the next epoch
        self.link = link if link is not None else open_receiver_link(config.link, report, clock)
        device = getattr(self.link, "device", None)
        self.device = device if device is not None else config.link
        if announce is not None:
            where = getattr(self.link, "symlink", None)
            announce(f"{config.protocol} receiver on {self.device}" + (f" ({where})" if where else "")
                     + f" at {rate_hz:g} Hz")

    def _latest(self, name: str) -> bytes | None:
        if self._last is None or name not in self._order:
            return None
        fix, sample_time_s = self._last
        return self._encoder.epoch(fix, (name,), sample_time_s)

    def service(self) -> None:
        """Read what the driver sent and answer it; nothing of the fix goes out."""
        data = self.link.receive()
        if not data:
            return
        config = self.configuration
        replies = []
        for message in self._splitter.feed(data):
            if isinstance(message, UbxFrame):
                if self.config.protocol != "ubx":
                    self.answers["ignored"] += 1  # UBX to an NMEA receiver: it does not read it
                    continue
                answer = config.answer(message)
            elif isinstance(message, NmeaSentence):
                if self.config.protocol == "ubx":
                    answer = config.answer_sentence(message)  # a u-blox reads NMEA commands too (PUBX,41)
                else:
                    answer = config.answer(message)
            else:
                continue
            self.answers[answer.kind] += 1
            if answer.reply:
                replies.append(answer.reply)
        if replies:
            self.link.send(b"".join(replies))
        if config.baud_change is not None:
            set_baud = getattr(self.link, "set_baud", None)
            if set_baud is not None:
                set_baud(config.baud_change)  # after the acknowledgement, as a receiver switches
            config.baud_change = None

    def consume(self, fix: Fix, sample_time_s: float) -> None:
        self.service()
        self._last = (fix, sample_time_s)
        if self._countdown > 0:
            self._countdown -= 1
            return
        self._countdown = max(1, round(self.configuration.meas_rate_ms * 1e-3 * self.receiver_rate_hz)) - 1
        rates, epoch = self.configuration.rates, self.epochs
        names = tuple(name for name in self._order if rates.get(name, 0) and epoch % rates[name] == 0)
        self.epochs += 1
        if fix.withheld:  # an output fault (jsbnav.sns.time_faults): the receiver sends nothing this epoch
            self.withheld += 1
            return
        if names:
            self.link.send(self._encoder.epoch(fix, names, sample_time_s))
            for name in names:
                self.sent[name] += 1

    def close(self) -> None:
        self.link.close()

    def summary(self) -> dict[str, Any]:
        splitter, config = self._splitter, self.configuration
        return {
            "protocol": self.config.protocol, "link": self.config.link, "device": self.device, "receiver": self.config.receiver,
            "epochs": self.epochs, "epochs_withheld": self.withheld, "messages_sent": dict(self.sent), "bytes_sent": self.link.bytes_sent,
            "bytes_received": self.link.bytes_received,
            "received": {"ubx_frames": splitter.frames, "nmea_sentences": splitter.sentences, "garbage_bytes": splitter.garbage_bytes,
                         "bad_checksums": splitter.bad_checksums},
            "answers": dict(self.answers), "configuration": dict(config.counts),
            "measurement_period_ms": config.meas_rate_ms, "rates": dict(config.rates), "baud": config.baud,
            "clamped": dict(getattr(self._encoder, "clamped", {})),
            "link_problems": dict(self.link.problem_counts),
        }


class ReceiverOutputs:
    """The pipeline's consumer of a run's receiver outputs (:class:`jsbnav.pipeline.Consumer`)."""

    def __init__(self, outputs: Sequence[ReceiverOutput]):
        self.outputs = tuple(outputs)
        self._first = tuple(o for o in self.outputs if o.config.receiver == 1)
        self._second = tuple(o for o in self.outputs if o.config.receiver == 2)

    def consume(self, sample: Sample) -> None:
        t = sample.truth.time_s
        for output in self._first:
            output.consume(sample.fix, t)
        if sample.fix2 is not None:
            for output in self._second:
                output.consume(sample.fix2, t)

    def service(self) -> None:
        for output in self.outputs:
            output.service()

    def close(self) -> None:
        for output in self.outputs:
            output.close()

    def summary(self) -> dict[str, Any]:
        return {"gps_outputs": [o.summary() for o in self.outputs]}


def can_hand_over(configs: Sequence[GpsOutputConfig]) -> bool:
    """Whether these outputs can move to another process once open: every link a pseudo-terminal,
    whose two descriptors are all of it (a socket or a serial port is an object of this process's)."""
    return bool(configs) and all(link_kind(config.link) == "pty" for config in configs)


@dataclass(frozen=True)
class HandedOutputs:
    """A run's receiver outputs, open, as the table's helper process takes them over (a run whose
    fixes nothing in its own process needs: :class:`jsbnav.records.table.HelperReceivers`): what
    :func:`open_outputs` was given, and each output's pseudo-terminal (:meth:`PtyLink.hand_over`),
    whose descriptors the helper inherits (:attr:`fds`). The helper's outputs are those the run
    opened and named: the same devices, the same bytes, sent as the helper makes the fixes."""

    configs: tuple[GpsOutputConfig, ...]
    receiver_rate_hz: float
    start_unix_s: float
    nominal: ReceiverQuality
    nominal_second: ReceiverQuality | None
    handles: tuple[tuple[int, int, str, str | None], ...]

    @property
    def fds(self) -> tuple[int, ...]:
        return tuple(fd for master, slave, _, _ in self.handles for fd in (master, slave))

    def remove_symlinks(self) -> None:
        """The pseudo-terminals' symbolic links, removed: for a hand-over that did not happen."""
        for _, _, _, symlink in self.handles:
            if symlink is not None:
                try:
                    os.unlink(symlink)
                except OSError:
                    pass  # already gone

    def open(self, report: Callable[[str], None]) -> ReceiverOutputs:
        """The outputs again, on the inherited links (in the helper); ``report`` as :func:`open_outputs`' ``warn``."""
        outputs = []
        for config, handles in zip(self.configs, self.handles):
            quality = self.nominal if config.receiver == 1 or self.nominal_second is None else self.nominal_second
            problem = (lambda url, message: report(f"gps {url}: {message}"))
            outputs.append(ReceiverOutput(config, self.receiver_rate_hz, self.start_unix_s, quality, problem,
                                          link=PtyLink(config.link, problem, handles)))
        return ReceiverOutputs(outputs)


def hand_over(outputs: ReceiverOutputs, receiver_rate_hz: float, start_unix_s: float, nominal: ReceiverQuality,
              nominal_second: ReceiverQuality | None) -> HandedOutputs:
    """``outputs`` (of :func:`open_outputs`, before any sample, every link a pty: :func:`can_hand_over`)
    as another process takes them over; this side closes only its copies of the descriptors, once
    the other has them (``outputs.close()``)."""
    return HandedOutputs(tuple(o.config for o in outputs.outputs), receiver_rate_hz, start_unix_s, nominal, nominal_second,
                         tuple(o.link.hand_over() for o in outputs.outputs))


def announce_stdout(line: str) -> None:
    """Where a run names its receivers' links: a line on stdout, before the flight starts (a driver,
    or the person starting it, reads the pseudo-terminal's name there)."""
    try:
        print(f"jsbnav: {line}", flush=True)
    except OSError:  # stdout's reader has gone: the run goes on
        pass


def open_outputs(configs: Sequence[GpsOutputConfig], receiver_rate_hz: float, start_unix_s: float, nominal: ReceiverQuality,
                 nominal_second: ReceiverQuality | None, warn: Callable[[str], None],
                 announce: Callable[[str], None] = announce_stdout) -> ReceiverOutputs:
    """Open every output of a run (what fails to open closes those opened before it)."""
    outputs: list[ReceiverOutput] = []
    try:
        for config in configs:
            quality = nominal if config.receiver == 1 or nominal_second is None else nominal_second
            outputs.append(ReceiverOutput(config, receiver_rate_hz, start_unix_s, quality,
                                          lambda url, message: warn(f"gps {url}: {message}"), announce))
    except BaseException:
        for output in outputs:
            output.close()
        raise
    return ReceiverOutputs(outputs)
