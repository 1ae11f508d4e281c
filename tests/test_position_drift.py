"""``position_follows_velocity``: a receiver whose position integrates its velocity, so that a
speed failure drifts the position too (jsbnav.sns.receiver): the drift against its exact
recurrence, in the table, in the fix on the link, and a scenario without it unchanged."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.units import degrees_latitude_per_m, degrees_longitude_per_m

from .helpers import MINIMAL

JUMP = MINIMAL + """
[[sns.ground_speed.scheduled_failure]]
start_s = 5.0
end_s = 12.0
jump_mps = 3.0

[sns.north_position]
tau_s = 60.0
[sns.north_position.variance]
std_m = [1.5]
"""
DRIFTING = JUMP + "\n[receiver]\nposition_follows_velocity = true\n"


RUNS = {"plain": JUMP, "drift": DRIFTING}  # the runs fixture (conftest.py)


def test_the_drift_integrates_the_speed_error_along_the_true_track(runs):
    drift = runs["drift"]
    c = read_samples(drift.samples_path)
    dt = drift.summary["flight"]["receiver_period_s"]
    n, e = c["north_drift_m"], c["east_drift_m"]
    previous_n = previous_e = 0.0
    for k in range(len(n)):
        course = math.radians(c["true_course_deg"][k])
        # D(k) - D(k-1) = eps(k) dt (cos chi(k), sin chi(k)), to the rounding of one addition
        assert n[k] - previous_n == pytest.approx(c["error_mps"][k] * dt * math.cos(course), rel=1e-9, abs=1e-12)
        assert e[k] - previous_e == pytest.approx(c["error_mps"][k] * dt * math.sin(course), rel=1e-9, abs=1e-12)
        previous_n, previous_e = n[k], e[k]
    # the +3 m/s jump over 7 s moves the position about 21 m along the track, and then it stays
    start, end = c["time_s"].index(5.0) - 1, c["time_s"].index(12.0)
    assert math.hypot(n[end] - n[start], e[end] - e[start]) == pytest.approx(21.0, abs=1.0)


def test_the_fix_carries_the_drift_beside_the_position_channels_error(runs):
    drift = runs["drift"]
    c = read_samples(drift.samples_path)
    log = mavutil.mavlink_connection(str(drift.run_dir / "telemetry.tlog"), dialect="common")
    raw = []
    while (m := log.recv_match(type="GPS_RAW_INT")) is not None:
        raw.append(m)
    assert len(raw) == len(c["time_s"])
    for k, m in enumerate(raw):
        lat, lon = c["true_latitude_deg"][k], c["true_longitude_deg"][k]
        north_m = c["north_position_error_m"][k] + c["north_drift_m"][k]
        assert m.lat == round((lat + north_m * degrees_latitude_per_m(lat)) * 1e7)
        assert m.lon == round((lon + c["east_drift_m"][k] * degrees_longitude_per_m(lat)) * 1e7)
        # the table's measured latitude stays the channel's own (truth + its error)
        assert c["measured_latitude_deg"][k] == lat + c["north_position_error_m"][k] * degrees_latitude_per_m(lat)


def test_without_it_every_number_is_the_same(runs):
    plain, drift = runs["plain"], runs["drift"]
    p, d = read_samples(plain.samples_path), read_samples(drift.samples_path)
    assert "north_drift_m" not in p and set(d) - set(p) == {"north_drift_m", "east_drift_m"}
    for name, values in p.items():
        assert d[name] == values, name  # the option adds its columns and moves the fix; no model number changes
    assert max(abs(v) for v in d["north_drift_m"]) > 5.0  # and it did move it


def test_the_key_must_be_a_boolean(write_scenario):
    from jsbnav.errors import ScenarioError

    with pytest.raises(ScenarioError, match="position_follows_velocity"):
        load_scenario(write_scenario(JUMP + "\n[receiver]\nposition_follows_velocity = 1\n"))
