"""The spoofing, meaconing, time and output faults' scenario keys (jsbnav.fault_keys): a bad value
is one line naming the key, from load_scenario, from `jsbnav validate` and from `jsbnav run`."""

from __future__ import annotations

import pytest

from jsbnav import cli
from jsbnav.errors import ScenarioError
from jsbnav.scenario import load_scenario

from .helpers import MINIMAL

PULL_OFF = """
[[receiver.spoofing]]
start_s = 4.0
end_s = 10.0
bearing_deg = 10.0
speed_mps = 1.0
"""


def time_fault(kind: str, *keys: str) -> str:
    """A [[receiver.time_fault]] of ``kind`` over [1, 2) s, with ``keys`` ("name = value") added."""
    return "\n".join(["", "[[receiver.time_fault]]", f'kind = "{kind}"', "start_s = 1.0", "end_s = 2.0", *keys, ""])


BAD = {
    "nan speed": (PULL_OFF.replace("speed_mps = 1.0", "speed_mps = nan"), "receiver.spoofing[0].speed_mps must be a finite number"),
    "inf acceleration": (PULL_OFF.replace("speed_mps = 1.0", "acceleration_mps2 = inf"),
                         "receiver.spoofing[0].acceleration_mps2 must be a finite number"),
    "nan vertical ramp": (PULL_OFF + "down_speed_mps = nan\n", "receiver.spoofing[0].down_speed_mps must be a finite number"),
    "both profiles": (PULL_OFF + "acceleration_mps2 = 0.1\n", "give only one of receiver.spoofing[0].speed_mps"),
    "no profile": (PULL_OFF.replace("speed_mps = 1.0", ""), "receiver.spoofing[0] needs speed_mps"),
    "negative detection delay": (PULL_OFF + "detection_delay_s = -1.0\n", "receiver.spoofing[0].detection_delay_s must be >= 0"),
    "negative meaconing delay": ("""
[[receiver.spoofing]]
kind = "meaconing"
start_s = 4.0
end_s = 10.0
delay_s = -2.0
""", "receiver.spoofing[0].delay_s must be > 0"),
    "bearing 360": (PULL_OFF.replace("bearing_deg = 10.0", "bearing_deg = 360.0"),
                    "receiver.spoofing[0].bearing_deg must be in [0, 360)"),
    "negative bearing": (PULL_OFF.replace("bearing_deg = 10.0", "bearing_deg = -5.0"),
                         "receiver.spoofing[0].bearing_deg must be in [0, 360)"),
    "capture as long as the window": (PULL_OFF + "capture_s = 6.0\n", "receiver.spoofing[0].capture_s must be < end_s - start_s"),
    "state without a delay": (PULL_OFF + 'detected_state = "indicated"\n', "receiver.spoofing[0].detected_state needs"),
    "a meaconing key on a pull-off": (PULL_OFF + "delay_s = 1.0\n", "unknown key receiver.spoofing[0].delay_s"),
    "overlapping spoofing windows": (PULL_OFF + PULL_OFF.replace("start_s = 4.0", "start_s = 9.0").replace("end_s = 10.0", "end_s = 12.0"),
                                     "receiver.spoofing[1].start_s = 9 s is inside receiver.spoofing[0] [4, 10) s"),
    "spoofing inside an outage": (PULL_OFF + """
[[receiver.event]]
kind = "outage"
start_s = 2.0
end_s = 5.0
""", "receiver.spoofing[0].start_s = 4 s is inside receiver.event[0] [2, 5) s"),
    "a time fault inside a spoofing window": (PULL_OFF + """
[[receiver.time_fault]]
kind = "frozen"
start_s = 8.0
end_s = 12.0
""", "receiver.time_fault[0].start_s = 8 s is inside receiver.spoofing[0]"),
    "an unknown time fault": (time_fault("slow"), "receiver.time_fault[0].kind must be one of"),
    "a rate above the receiver's": (time_fault("rate_drop", "rate_hz = 10.0"), "receiver.time_fault[0].rate_hz must be below the receiver rate (10 Hz)"),
    "a zero week offset": (time_fault("week_rollover", "week_offset = 0"), "receiver.time_fault[0].week_offset must be a non-zero number of weeks"),
    "a nan time jump": (time_fault("time_jump", "offset_s = nan"), "receiver.time_fault[0].offset_s must be a finite number"),
    "a second receiver's bad bearing": ("""
[receiver2.sns.ground_speed]
tau_s = 10.0
[receiver2.sns.ground_speed.variance]
std_mps = [0.2]
""" + PULL_OFF.replace("receiver.", "receiver2.").replace("bearing_deg = 10.0", "bearing_deg = 400.0"),
        "receiver2.spoofing[0].bearing_deg must be in [0, 360)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_fault_key_is_one_line_naming_it(tmp_path, case, capsys):
    fragment, expected = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL + fragment)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and expected in message and "\n" not in message
    for command in (["validate", str(path)], ["run", str(path), "--out", str(tmp_path / "runs")]):
        capsys.readouterr()
        code = cli.main(command)
        err = capsys.readouterr().err
        assert code != 0 and expected in err and "Traceback" not in err, (command, code, err)
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


@pytest.mark.parametrize("name", ["spoofing_drag.toml", "meaconing.toml", "time_faults.toml"])
def test_the_bundled_fault_scenarios_validate(name):
    from .helpers import SCENARIOS

    scenario = load_scenario(SCENARIOS / name)
    assert scenario.receiver.has_spoofing or scenario.receiver.has_time_faults
    assert scenario.flight.duration_s <= 300.0
