"""What the SNS receiver reports: the truth corrupted by the channels' errors, as one fix.

Ground speed always has an error model (5); vertical speed and altitude take theirs when the
scenario gives one (:mod:`jsbnav.sns.channels`), and otherwise, like the horizontal position, pass
through from the truth. The measured ground speed W_m goes into the horizontal velocity along the true course,
vn = W_m cos(course), ve = W_m sin(course), so that every velocity field of every message agrees
with W_m. A receiver never reports a negative speed: where W_m < 0 (near standstill) the fix
carries 0 and ``speed_clamped`` says so; the samples table keeps the model's W_m.

The accuracies a receiver reports are, by default, the nominal ones: the paper's failures are the
kind the receiver does not flag, which is what a monitor must catch. With ``accuracy_follows_variance``
the speed accuracy follows the current variance state instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ..samples import ErrorSample, Fix, TruthSample
from .channels import EAST_POSITION, NORTH_POSITION
from ..units import DEG_TO_RAD

__all__ = ["ReceiverConfig", "make_fix"]


@dataclass(frozen=True)
class ReceiverConfig:
    """The receiver's self-reported quality (all nominal: it does not see the failures)."""

    fix_type: int = 3  # GPS_FIX_TYPE_3D_FIX
    satellites: int = 12
    hdop: float = 0.8
    vdop: float = 1.2
    horizontal_accuracy_m: float = 1.5
    vertical_accuracy_m: float = 2.5
    speed_accuracy_mps: float | None = None  # None: the std of variance state 0 of the speed channel
    accuracy_follows_variance: bool = False


def make_fix(truth: TruthSample, errors: Mapping[str, ErrorSample], config: ReceiverConfig, nominal_speed_std_mps: float) -> Fix:
    """The fix for one sample; ``errors`` maps channel names to their error samples."""
    speed_error = errors["ground_speed"]
    measured = truth.ground_speed_mps + speed_error.error  # W_m(k) = W(k) + eps(k) (5)
    clamped = measured < 0.0
    speed = 0.0 if clamped else measured
    course = truth.course_deg * DEG_TO_RAD
    if config.accuracy_follows_variance:
        accuracy = math.sqrt(speed_error.variance)
    elif config.speed_accuracy_mps is not None:
        accuracy = config.speed_accuracy_mps
    else:
        accuracy = nominal_speed_std_mps
    vertical = errors.get("vertical_speed")
    altitude = errors.get("altitude")
    altitude_error = altitude.error if altitude is not None else 0.0
    north = errors.get("north_position")
    east = errors.get("east_position")
    return Fix(
        truth.time_s,
        NORTH_POSITION.measure(truth, north.error) if north is not None else truth.latitude_deg,
        EAST_POSITION.measure(truth, east.error) if east is not None else truth.longitude_deg,
        truth.altitude_msl_m + altitude_error,
        truth.altitude_m + altitude_error,
        speed,
        truth.course_deg,
        speed * math.cos(course),
        speed * math.sin(course),
        truth.v_down_mps + vertical.error if vertical is not None else truth.v_down_mps,
        accuracy,
        clamped,
    )
