"""The navigation parameters that can carry an error model, each its own instance of (4)-(10).

Ground speed is the paper's example channel (5) and always present. Vertical speed and altitude
may take their own models; without one they pass through from the truth. Every channel has its
own random streams (the channel name is part of their seed), so adding one leaves the others'
numbers unchanged.

``reference_speed`` is not part of the SNS: it is a second, independent ground-speed meter (a
Doppler or inertial ground speed) with its own error per (4)-(10), the redundancy an integrity
monitor needs (:mod:`jsbnav.monitors.detectors`). Its value goes into the samples table and onto the link
(NAMED_VALUE_FLOAT ``ref_speed`` from its own component, :mod:`jsbnav.mavlink.encode`), never into the
receiver's fix (:func:`jsbnav.sns.receiver.make_fix` reads ground speed, vertical speed and altitude).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Channel", "CHANNELS", "GROUND_SPEED", "REFERENCE_SPEED"]


@dataclass(frozen=True)
class Channel:
    name: str  # its table under [sns] and its random streams' key
    unit: str  # the suffix of its keys and columns: "mps" or "m"
    squared: str  # the suffix of its variances: "m2ps2" or "m2"
    unit_text: str  # for messages: "m/s"
    corrupts: str  # the TruthSample field its error is added to
    truth_prefix: str  # NAMED_VALUE_FLOAT names on the link: PREFIX_lambda, PREFIX_mean, ...
    measured_column: str  # the samples table's column of its measured value (truth + error)


GROUND_SPEED = Channel("ground_speed", "mps", "m2ps2", "m/s", "ground_speed_mps", "gt", "measured_ground_speed_mps")
REFERENCE_SPEED = Channel("reference_speed", "mps", "m2ps2", "m/s", "ground_speed_mps", "ref", "measured_reference_speed_mps")
CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in (  # the order of the extra channels' columns in the samples table
        GROUND_SPEED,
        Channel("vertical_speed", "mps", "m2ps2", "m/s", "v_down_mps", "vs", "measured_v_down_mps"),
        Channel("altitude", "m", "m2", "m", "altitude_msl_m", "alt", "measured_altitude_msl_m"),
        REFERENCE_SPEED,
    )
}
