"""The inertial, magnetic and air-data sensors a HIL autopilot reads, from JSBSim's state.

JSBSim gives the truth (:class:`~jsbnav.samples.BodyState`); a sensor adds white Gaussian noise of a
stated standard deviation, each sensor from its own random stream (numpy PCG64, seeded from the
scenario's seed and the sensor's name, so adding a sensor never changes another's draws). These
sensors are plausible, not a model of a particular part: no bias drift, no scale factor errors,
no vibration. The GNSS, which is the subject of jsbnav, is the error model of :mod:`jsbnav.sns.model`.

The magnetometer sees the Earth's field as a tilted centred dipole with the IGRF-13 (2020) degree-1
coefficients, rotated into the body axes. A dipole is only the largest part of the field: its
declination is +3.5 deg near JSBSim's scripts in the Gulf of Mexico (the full field: about -1 deg),
but -14 deg at Zurich (the full field: +3 deg). An autopilot that checks its magnetometer against
its own world model (PX4 does) may complain there; give the field of the test area instead
(``SensorModel(field_ned_gauss=...)``, ``[hil.magnetometer]`` in a scenario).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..samples import BodyState
from ..units import DEG_TO_RAD

__all__ = ["SensorNoise", "SensorReading", "SensorModel", "magnetic_field_ned_gauss", "field_from_angles", "body_from_ned"]

# IGRF-13 main-field coefficients for 2020.0, degree 1, in nT (Schmidt semi-normalised).
IGRF2020_G10_NT = -29404.8
IGRF2020_G11_NT = -1450.9
IGRF2020_H11_NT = 4652.5
NT_PER_GAUSS = 1e5


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the white noise on each sensor axis (0 turns a sensor's noise off)."""

    accel_mps2: float = 0.02
    gyro_rad_s: float = 0.002
    mag_gauss: float = 0.002
    pressure_hpa: float = 0.01  # on the absolute and on the differential pressure
    temperature_c: float = 0.05


class SensorReading(NamedTuple):
    """One sample of every sensor, in HIL_SENSOR's units (SI except gauss and hPa)."""

    accel_mps2: tuple[float, float, float]  # specific force, body axes
    gyro_rad_s: tuple[float, float, float]
    mag_gauss: tuple[float, float, float]
    abs_pressure_hpa: float
    diff_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float


def magnetic_field_ned_gauss(latitude_deg: float, longitude_deg: float) -> tuple[float, float, float]:
    """The Earth's field (north, east, down) at the surface: IGRF-2020's tilted dipole.

    With colatitude theta and longitude phi, the degree-1 potential
    V = a [g10 cos(theta) + (g11 cos(phi) + h11 sin(phi)) sin(theta)] gives at r = a
    X = -g10 sin(theta) + (g11 cos(phi) + h11 sin(phi)) cos(theta),  Y = g11 sin(phi) - h11 cos(phi),
    Z = -2 [g10 cos(theta) + (g11 cos(phi) + h11 sin(phi)) sin(theta)]. Geodetic latitude stands in
    for the geocentric one (a fraction of a degree, far below the dipole's own error).
    """
    theta = (90.0 - latitude_deg) * DEG_TO_RAD
    phi = longitude_deg * DEG_TO_RAD
    g10, g11, h11 = IGRF2020_G10_NT, IGRF2020_G11_NT, IGRF2020_H11_NT
    tilt = g11 * math.cos(phi) + h11 * math.sin(phi)
    north = -g10 * math.sin(theta) + tilt * math.cos(theta)
    east = g11 * math.sin(phi) - h11 * math.cos(phi)
    down = -2.0 * (g10 * math.cos(theta) + tilt * math.sin(theta))
    return north / NT_PER_GAUSS, east / NT_PER_GAUSS, down / NT_PER_GAUSS


def field_from_angles(declination_deg: float, inclination_deg: float, strength_gauss: float) -> tuple[float, float, float]:
    """(north, east, down) of a field given as a chart gives it: declination east of true north,
    inclination below the horizontal, total intensity."""
    h = strength_gauss * math.cos(inclination_deg * DEG_TO_RAD)
    return (h * math.cos(declination_deg * DEG_TO_RAD), h * math.sin(declination_deg * DEG_TO_RAD),
            strength_gauss * math.sin(inclination_deg * DEG_TO_RAD))


def body_from_ned(v_ned: tuple[float, float, float], roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """A NED vector in body axes: the 3-2-1 (yaw, pitch, roll) rotation."""
    n, e, d = v_ned
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    x = cp * cy * n + cp * sy * e - sp * d
    y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return x, y, z


class SensorModel:
    """Reads every sensor from a :class:`BodyState`; one random stream per sensor."""

    _SENSORS = ("accelerometer", "gyroscope", "magnetometer", "barometer", "thermometer")
    _BLOCK = 4096  # draws are made in blocks: a numpy call per frame would cost more than the frame

    def __init__(self, noise: SensorNoise, seed: int, field_ned_gauss: tuple[float, float, float] | None = None):
        self.noise = noise
        self.field_ned_gauss = field_ned_gauss  # None: the dipole at the aircraft's position
        self._rngs = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(b"hil-" + s.encode()),))))
                      for s in self._SENSORS]
        self._widths = (3, 3, 3, 2, 1)
        self._rows: list[list[float]] = []  # one read's 12 draws a row, the sensors' in _SENSORS' order
        self._row = 0  # the next read's row
        self._field: tuple[tuple[float, float], tuple[float, float, float]] | None = None

    def _draws(self) -> list[float]:
        """The next read's standard normal draws: each sensor's stream gives its width of them every
        read, made _BLOCK reads at a time (one numpy call per sensor and block: a call per read would
        cost more than the frame), so every sensor's block runs out at the same read."""
        if self._row == len(self._rows):
            self._rows = np.concatenate([rng.standard_normal(self._BLOCK * width).reshape(self._BLOCK, width)
                                         for rng, width in zip(self._rngs, self._widths)], axis=1).tolist()
            self._row = 0
        self._row += 1
        return self._rows[self._row - 1]

    def _earth_field(self, lat: float, lon: float) -> tuple[float, float, float]:
        if self.field_ned_gauss is not None:
            return self.field_ned_gauss
        # The dipole changes by a fraction of a percent over kilometres: recompute every 0.01 deg.
        key = (round(lat, 2), round(lon, 2))
        if self._field is None or self._field[0] != key:
            self._field = (key, magnetic_field_ned_gauss(lat, lon))
        return self._field[1]

    def read(self, s: BodyState) -> SensorReading:
        n = self.noise
        ax, ay, az, gx, gy, gz, mx, my, mz, pa, pd, tc = self._draws()
        field = body_from_ned(self._earth_field(s.latitude_deg, s.longitude_deg), s.roll_rad, s.pitch_rad, s.yaw_rad)
        return SensorReading(
            (s.accel_x_mps2 + n.accel_mps2 * ax, s.accel_y_mps2 + n.accel_mps2 * ay, s.accel_z_mps2 + n.accel_mps2 * az),
            (s.p_rad_s + n.gyro_rad_s * gx, s.q_rad_s + n.gyro_rad_s * gy, s.r_rad_s + n.gyro_rad_s * gz),
            (field[0] + n.mag_gauss * mx, field[1] + n.mag_gauss * my, field[2] + n.mag_gauss * mz),
            s.static_pressure_pa / 100.0 + n.pressure_hpa * pa,
            s.dynamic_pressure_pa / 100.0 + n.pressure_hpa * pd,
            s.pressure_altitude_m,
            s.temperature_k - 273.15 + n.temperature_c * tc,
        )
