"""Exact unit conversions, in one place. Inside jsbnav everything is SI; convert at the borders."""

from __future__ import annotations

import math

__all__ = ["FT_TO_M", "FPS_TO_MPS", "MPS_TO_FPS", "M_TO_FT", "RAD_TO_DEG", "DEG_TO_RAD"]

FT_TO_M = 0.3048  # international foot, exact
FPS_TO_MPS = FT_TO_M
RAD_TO_DEG = 180.0 / math.pi
DEG_TO_RAD = math.pi / 180.0
MPS_TO_FPS = 1.0 / FT_TO_M
M_TO_FT = 1.0 / FT_TO_M
