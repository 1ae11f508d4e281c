"""The navigation parameters that can carry an error model, each its own instance of (4)-(10).

Ground speed is the paper's example channel (5) and always present. Vertical speed, altitude and
the horizontal position (north and east, in metres) may take their own models; without one they
pass through from the truth. A position channel's error moves the fix's latitude or longitude by
that many metres (:func:`jsbnav.units.degrees_latitude_per_m`): a jump of its mean (9) is a GPS
"glitch", a rise of its variance (10) a noisier position. Every channel has its
own random streams (the channel name is part of their seed), so adding one leaves the others'
numbers unchanged.

``reference_speed`` is not part of the SNS: it is a second, independent ground-speed meter (a
Doppler or inertial ground speed) with its own error per (4)-(10), the redundancy an integrity
monitor needs (:mod:`jsbnav.monitors.detectors`). Its value goes into the samples table and onto the link
(NAMED_VALUE_FLOAT ``ref_speed`` from its own component, :mod:`jsbnav.mavlink.encode`), never into the
receiver's fix (:func:`jsbnav.sns.receiver.make_fix` reads ground speed, vertical speed and altitude).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..units import degrees_latitude_per_m, degrees_longitude_per_m

__all__ = ["Channel", "CHANNELS", "GROUND_SPEED", "REFERENCE_SPEED", "NORTH_POSITION", "EAST_POSITION"]


@dataclass(frozen=True)
class Channel:
    name: str  # its table under [sns] and its random streams' key
    unit: str  # the suffix of its keys and columns: "mps" or "m"
    squared: str  # the suffix of its variances: "m2ps2" or "m2"
    unit_text: str  # for messages: "m/s"
    corrupts: str  # the TruthSample field its error is added to
    truth_prefix: str  # NAMED_VALUE_FLOAT names on the link: PREFIX_lambda, PREFIX_mean, ...
    measured_column: str  # the samples table's column of its measured value (truth + error)
    # The corrupted field's units per unit of the error at this latitude (deg per m for a position
    # channel); None: the same unit, the error is added as it is.
    per_unit: Callable[[float], float] | None = None

    def measure(self, truth, error: float) -> float:
        """The measured value: the corrupted truth field plus the error, in the field's unit."""
        value = getattr(truth, self.corrupts)
        return value + error if self.per_unit is None else value + error * self.per_unit(truth.latitude_deg)


GROUND_SPEED = Channel("ground_speed", "mps", "m2ps2", "m/s", "ground_speed_mps", "gt", "measured_ground_speed_mps")
REFERENCE_SPEED = Channel("reference_speed", "mps", "m2ps2", "m/s", "ground_speed_mps", "ref", "measured_reference_speed_mps")
NORTH_POSITION = Channel("north_position", "m", "m2", "m", "latitude_deg", "pn", "measured_latitude_deg", degrees_latitude_per_m)
EAST_POSITION = Channel("east_position", "m", "m2", "m", "longitude_deg", "pe", "measured_longitude_deg", degrees_longitude_per_m)
CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in (  # the order of the extra channels' columns in the samples table
        GROUND_SPEED,
        Channel("vertical_speed", "mps", "m2ps2", "m/s", "v_down_mps", "vs", "measured_v_down_mps"),
        Channel("altitude", "m", "m2", "m", "altitude_msl_m", "alt", "measured_altitude_msl_m"),
        REFERENCE_SPEED,
        NORTH_POSITION,
        EAST_POSITION,
    )
}
