"""Exact unit conversions, in one place. Inside jsbnav everything is SI; convert at the borders."""

from __future__ import annotations

import math

__all__ = ["FT_TO_M", "FPS_TO_MPS", "MPS_TO_FPS", "M_TO_FT", "RAD_TO_DEG", "DEG_TO_RAD", "PSF_TO_PA", "RANKINE_TO_K", "STANDARD_GRAVITY_MPS2"]

FT_TO_M = 0.3048  # international foot, exact
FPS_TO_MPS = FT_TO_M
RAD_TO_DEG = 180.0 / math.pi
DEG_TO_RAD = math.pi / 180.0
MPS_TO_FPS = 1.0 / FT_TO_M
M_TO_FT = 1.0 / FT_TO_M
LB_TO_KG = 0.45359237  # international avoirdupois pound, exact
STANDARD_GRAVITY_MPS2 = 9.80665  # exact
PSF_TO_PA = LB_TO_KG * STANDARD_GRAVITY_MPS2 / FT_TO_M**2  # pound-force per square foot
RANKINE_TO_K = 5.0 / 9.0
