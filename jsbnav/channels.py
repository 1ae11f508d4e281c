"""The navigation parameters that can carry an error model, each its own instance of (4)-(10).

Ground speed is the paper's example channel (5) and always present. Vertical speed and altitude
may take their own models; without one they pass through from the truth. Every channel has its
own random streams (the channel name is part of their seed), so adding one leaves the others'
numbers unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Channel", "CHANNELS", "GROUND_SPEED"]


@dataclass(frozen=True)
class Channel:
    name: str  # its table under [sns] and its random streams' key
    unit: str  # the suffix of its keys and columns: "mps" or "m"
    squared: str  # the suffix of its variances: "m2ps2" or "m2"
    unit_text: str  # for messages: "m/s"
    corrupts: str  # the TruthSample field its error is added to
    truth_prefix: str  # NAMED_VALUE_FLOAT names on the link: PREFIX_lambda, PREFIX_mean, ...


GROUND_SPEED = Channel("ground_speed", "mps", "m2ps2", "m/s", "ground_speed_mps", "gt")
CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in (
        GROUND_SPEED,
        Channel("vertical_speed", "mps", "m2ps2", "m/s", "v_down_mps", "vs"),
        Channel("altitude", "m", "m2", "m", "altitude_msl_m", "alt"),
    )
}
