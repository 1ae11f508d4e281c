"""Horizontal position channels: north and east position errors with their own instances of the
model (7)-(10), carried in the fix's latitude and longitude, in the table and on the link."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.sns.model import SNSErrorModel
from jsbnav.units import degrees_latitude_per_m, degrees_longitude_per_m

from .helpers import MINIMAL

GLITCH = MINIMAL + """
[sns.north_position]
tau_s = 60.0
[sns.north_position.variance]
std_m = [1.5]
[[sns.north_position.scheduled_failure]]
start_s = 8.0
end_s = 14.0
jump_m = 30.0

[sns.east_position]
tau_s = 30.0
[sns.east_position.variance]
std_m = [0.5, 4.0]
mean_dwell_s = [6.0, 3.0]
"""


RUNS = {"glitch": GLITCH, "plain": MINIMAL}  # the runs fixture (conftest.py)


def test_radii_of_curvature_match_the_wgs84_tables():
    # metres per degree of latitude, the WGS-84 series 111132.954 - 559.822 cos 2phi + 1.175 cos 4phi
    # (to a few centimetres); of longitude, a pi / 180 at the equator and the tabulated
    # 78846.81 m at 45 deg
    for lat in (0.0, 30.0, 45.0, 60.0, 89.0):
        series = 111132.954 - 559.822 * np.cos(np.radians(2 * lat)) + 1.175 * np.cos(np.radians(4 * lat))
        assert 1.0 / degrees_latitude_per_m(lat) == pytest.approx(series, abs=0.05)
    assert 1.0 / degrees_longitude_per_m(0.0) == pytest.approx(6378137.0 * np.pi / 180.0, rel=1e-15)
    assert 1.0 / degrees_longitude_per_m(45.0) == pytest.approx(78846.81, abs=0.05)
    assert degrees_longitude_per_m(90.0) == float("inf")


def test_the_position_errors_are_the_model_and_move_the_fix_by_that_many_metres(runs):
    glitch = runs["glitch"]
    scenario = load_scenario(glitch.run_dir.parent / "scenario.toml")
    c = {k: np.array(v) for k, v in read_samples(glitch.samples_path).items()}
    for name, coordinate, per_m in (("north_position", "latitude", degrees_latitude_per_m),
                                    ("east_position", "longitude", degrees_longitude_per_m)):
        model = SNSErrorModel(scenario.sns[name], scenario.seed, channel=name)
        expected = np.array([model.step().error for _ in range(len(c["time_s"]))])
        assert np.array_equal(c[f"{name}_error_m"], expected)  # bit for bit the model's own stream
        scale = np.array([per_m(lat) for lat in c["true_latitude_deg"]])
        assert np.array_equal(c[f"measured_{coordinate}_deg"], c[f"true_{coordinate}_deg"] + expected * scale)


def test_a_scheduled_jump_of_the_north_position_is_a_glitch(runs):
    glitch = runs["glitch"]
    c = {k: np.array(v) for k, v in read_samples(glitch.samples_path).items()}
    t = c["time_s"]
    inside = (t >= 8.0 - 1e-9) & (t < 14.0 - 1e-9)
    assert np.array_equal(c["north_position_failure_indicator"], inside.astype(int))
    assert np.all(c["north_position_mean_jump_m"][inside] == 30.0)
    jump = c["north_position_error_m"] - c["north_position_fluctuation_m"]
    assert np.allclose(jump[inside], 30.0) and np.all(jump[~inside] == 0.0)
    assert np.all(c["east_position_failure_indicator"] == 0)


def test_adding_position_channels_changes_no_other_number(runs):
    glitch, plain = runs["glitch"], runs["plain"]
    a, b = read_samples(glitch.samples_path), read_samples(plain.samples_path)
    for column in b:
        assert a[column] == b[column], column


def test_every_message_carries_the_corrupted_position_and_its_ground_truth(runs):
    glitch = runs["glitch"]
    c = read_samples(glitch.samples_path)
    log = mavutil.mavlink_connection(str(glitch.run_dir / "telemetry.tlog"), dialect="common")
    raw, position, truth = [], [], {}
    while (m := log.recv_match()) is not None:
        if m.get_type() == "GPS_RAW_INT":
            raw.append(m)
        elif m.get_type() == "GLOBAL_POSITION_INT":
            position.append(m)
        elif m.get_type() == "NAMED_VALUE_FLOAT":
            truth.setdefault(m.name, []).append(m.value)
    assert len(raw) == len(c["time_s"])
    assert [m.lat for m in raw] == [round(v * 1e7) for v in c["measured_latitude_deg"]]
    assert [m.lon for m in raw] == [round(v * 1e7) for v in c["measured_longitude_deg"]]
    assert [(m.lat, m.lon) for m in position] == [(m.lat, m.lon) for m in raw]
    assert truth["pn_lambda"] == [float(v) for v in c["north_position_failure_indicator"]]
    assert np.allclose(truth["pe_error"], c["east_position_error_m"], atol=1e-5)
    assert set(truth) >= {"pn_mean", "pn_vstate", "pe_lambda", "pe_mean", "pe_vstate"}
