"""Two receivers in one scenario: each its own channels, streams and events, sent as GPS 1 and GPS 2."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from jsbnav.errors import ScenarioError
from jsbnav.records.table import read_samples
from jsbnav.scenario import load_scenario
from jsbnav.sns.model import SNSErrorModel

from .helpers import MINIMAL, SECOND_RECEIVER

RUNS = {  # the runs fixture (conftest.py)
    "generic": MINIMAL + SECOND_RECEIVER,
    "ardupilot": MINIMAL + SECOND_RECEIVER + '\n[mavlink]\nprofile = "ardupilot"\n',
    "px4": MINIMAL + SECOND_RECEIVER + '\n[mavlink]\nprofile = "px4"\n',
    "one": MINIMAL,
}


def _messages(run):
    log = mavutil.mavlink_connection(str(run.run_dir / "telemetry.tlog"), dialect="common")
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


def test_the_second_receiver_is_its_own_model_and_leaves_the_first_alone(runs):
    two, one = read_samples(runs["generic"].samples_path), read_samples(runs["one"].samples_path)
    for column in one:
        assert two[column] == one[column], column  # the first receiver's table as without a second
    scenario = load_scenario(runs["generic"].run_dir.parent / "scenario.toml")
    for name, column in (("ground_speed", "gps2_error_mps"), ("north_position", "gps2_north_position_error_m")):
        model = SNSErrorModel(scenario.second_receiver.sns[name], scenario.seed, channel=f"receiver2.{name}")
        assert two[column] == [model.step().error for _ in two["time_s"]]
    t = np.array(two["time_s"])
    assert two["gps2_failure_indicator"] == ((t >= 6.0 - 1e-9) & (t < 12.0 - 1e-9)).astype(int).tolist()
    assert np.array_equal(np.array(two["gps2_measured_ground_speed_mps"]),
                          np.array(two["true_ground_speed_mps"]) + np.array(two["gps2_error_mps"]))
    outage = (t >= 15.0 - 1e-9) & (t < 17.0 - 1e-9)
    assert two["gps2_receiver_state"] == (2 * outage.astype(int)).tolist()  # 2: no fix
    summary = runs["generic"].summary
    assert summary["ground_truth_receiver2"]["ground_speed"]["failures"] == 1
    assert summary["ground_truth_receiver2_events"]["outages"] == 1
    assert summary["ground_truth"]["failures"] == 0


def test_gps1_and_gps2_on_the_wire_each_with_its_own_fix_and_truth(runs):
    c = read_samples(runs["generic"].samples_path)
    msgs = _messages(runs["generic"])
    raw1 = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    raw2 = [m for m in msgs if m.get_type() == "GPS2_RAW"]
    assert len(raw1) == len(raw2) == len(c["time_s"])
    assert [m.vel for m in raw1] == [round(max(v, 0.0) * 100) for v in c["measured_ground_speed_mps"]]
    state2 = c["gps2_receiver_state"]
    assert [m.vel for m, s in zip(raw2, state2) if s == 0] == [
        round(max(v, 0.0) * 100) for v, s in zip(c["gps2_measured_ground_speed_mps"], state2) if s == 0]
    assert all(m.satellites_visible == 9 and m.eph == 110 for m, s in zip(raw2, state2) if s == 0)
    assert all(m.fix_type == 1 and m.lat == 0 for m, s in zip(raw2, state2) if s == 2)
    assert all(m.satellites_visible == 12 for m in raw1)
    truth = {}
    for m in msgs:
        if m.get_type() == "NAMED_VALUE_FLOAT":
            truth.setdefault((m.get_srcComponent(), m.name), []).append(m.value)
    assert truth[(25, "gt_lambda")] == [float(v) for v in c["failure_indicator"]]
    assert truth[(27, "gt_lambda")] == [float(v) for v in c["gps2_failure_indicator"]]
    assert truth[(27, "rx_state")] == [float(v) for v in state2]
    assert (25, "rx_state") not in truth  # the first receiver has no events


def test_ardupilot_and_px4_get_two_gps_devices(runs):
    for profile, kind, id_field in (("ardupilot", "GPS_INPUT", "gps_id"), ("px4", "HIL_GPS", "id")):
        c = read_samples(runs[profile].samples_path)
        gps = [m for m in _messages(runs[profile]) if m.get_type() == kind]
        by_id = {i: [m for m in gps if getattr(m, id_field) == i] for i in (0, 1)}
        assert len(by_id[0]) == len(by_id[1]) == len(c["time_s"]), profile
        during = [k for k, t in enumerate(c["time_s"]) if 7.0 <= t < 11.0]
        speed = (lambda m: (m.vn ** 2 + m.ve ** 2) ** 0.5) if kind == "GPS_INPUT" else (lambda m: m.vel / 100.0)
        for k in during:  # the second one fails (+5 m/s), the first stays good
            assert speed(by_id[1][k]) - speed(by_id[0][k]) == pytest.approx(
                c["gps2_measured_ground_speed_mps"][k] - c["measured_ground_speed_mps"][k], abs=0.02)
            assert speed(by_id[1][k]) - speed(by_id[0][k]) > 3.5


@pytest.mark.parametrize("text, message", [
    ("[receiver2]\nsatellites = 9\n", r"missing table \[receiver2\.sns\]"),
    ("[receiver2.sns.vertical_speed]\ntau_s = 5.0\n[receiver2.sns.vertical_speed.variance]\nstd_mps = [0.1]\n",
     r"missing table \[receiver2\.sns\.ground_speed\]"),
    ("[receiver2.sns.ground_speed]\ntau_s = 5.0\n[receiver2.sns.ground_speed.variance]\nstd_mps = [0.1]\n"
     "[receiver2.sns.reference_speed]\ntau_s = 5.0\n[receiver2.sns.reference_speed.variance]\nstd_mps = [0.1]\n",
     "the reference speed is a meter of its own"),
    ("[receiver2.sns.ground_speed]\ntau_s = 5.0\n[receiver2.sns.ground_speed.variance]\nstd_mps = [0.1]\n"
     "[receiver2]\nbogus = 1\n", "bogus"),
])
def test_a_bad_second_receiver_names_the_key(write_scenario, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write_scenario(MINIMAL + text))


def test_the_live_monitor_reads_gps1_only_and_no_lost_fix(runs):
    from jsbnav.monitors.monitoring import LinkMonitor

    for profile in ("ardupilot", "px4", "generic"):
        c = read_samples(runs[profile].samples_path)
        consumer = LinkMonitor(None, 0.1, 1767225600.0)
        for m in _messages(runs[profile]):
            consumer.handle(m)
        speeds = [consumer._gnss[k] for k in range(len(c["time_s"]))]  # GPS 1's, never GPS 2's
        assert speeds == pytest.approx([max(v, 0.0) for v in c["measured_ground_speed_mps"]], abs=0.006), profile
