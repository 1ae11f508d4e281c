"""The start command jsbnav prints for an autopilot started by hand is one that works: started as
printed (the binary's name replaced by its path), the real ArduPlane SITL flies with jsbnav."""

from __future__ import annotations

import shlex
import signal
import subprocess
import threading
import time

import pytest

from jsbnav.autopilots import arduplane
from jsbnav.scenario import load_scenario
from jsbnav.sitl import fly_ardupilot

from .helpers import SCENARIOS

pytestmark = pytest.mark.sitl


def test_the_printed_arduplane_command_flies(arduplane_binary, tmp_path):
    claim = arduplane.claim_instance(first=7)  # a free instance, held against the other tests' claims
    ports = arduplane.ports(claim.number)
    scenario = load_scenario(SCENARIOS / "ardupilot_runway.toml", {"flight.duration_s": 6.0})
    lines: list[str] = []
    outcome: dict = {}

    def fly():
        try:
            outcome["result"] = fly_ardupilot(scenario, tmp_path / "run", listen=("127.0.0.1", ports.servo_udp),
                                              mavlink=[f"tcp:127.0.0.1:{ports.serial1_tcp}"], connect_timeout_s=60.0,
                                              timeout_s=20.0, plot=False, warn=lines.append)
        except Exception as exc:  # the assertion below shows it
            outcome["error"] = exc

    flight = threading.Thread(target=fly)
    flight.start()
    autopilot = None
    try:
        deadline = time.monotonic() + 60.0
        while not any("start it in an empty folder" in line for line in lines) and flight.is_alive():
            assert time.monotonic() < deadline, lines
            time.sleep(0.05)
        hint = next(line for line in lines if "start it in an empty folder" in line)
        command = shlex.split(hint.split("): ", 1)[1])
        assert command[0] == "arduplane" and "--serial0" in command and "-I" in command, hint
        assert command[command.index("-I") + 1] == str(claim.number), hint
        folder = tmp_path / "by-hand"
        folder.mkdir()
        claim.release()  # the ports are the hand-started ArduPlane's now
        autopilot = subprocess.Popen([str(arduplane_binary), *command[1:]], cwd=folder, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        flight.join(timeout=120.0)
        assert not flight.is_alive(), "the flight did not end"
    finally:
        if autopilot is not None:
            autopilot.send_signal(signal.SIGKILL)  # it ignores SIGTERM while it waits for frames
            autopilot.wait()
        flight.join(timeout=30.0)
    assert "error" not in outcome, outcome.get("error")
    summary = outcome["result"].summary
    assert summary["status"] == "completed"
    assert summary["driver"]["frames"] > 6.0 * 400 * 0.9  # 400 Hz frames for 6 s of flight
    assert summary["mavlink"]["sent"]["GPS_INPUT"] >= 50  # and its GPS went to the SERIAL1 the command opened
