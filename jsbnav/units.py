"""Exact unit conversions, in one place. Inside jsbnav everything is SI; convert at the borders."""

from __future__ import annotations

import math

__all__ = ["FT_TO_M", "FPS_TO_MPS", "RAD_TO_DEG", "DEG_TO_RAD"]

FT_TO_M = 0.3048  # international foot, exact
FPS_TO_MPS = FT_TO_M
RAD_TO_DEG = 180.0 / math.pi
DEG_TO_RAD = math.pi / 180.0
