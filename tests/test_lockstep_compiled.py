"""The JSON lockstep's compiled ordinary frames (jsbnav/autopilots/_lockstep.c) against its Python path.

The compiled path must be the Python path made faster and nothing else: the same replies to the
byte, the same flight, the same counts, through every kind of trouble a peer makes (each of which
hands the frame back to Python). Both paths fly the same scenario against the ArduPilot stand-in
in its own process, at 400 Hz frames on the 400 Hz script: one FDM step a frame, the rate the
compiled path takes.

Without a C compiler the package installs without the module and these tests are skipped, saying
so; JSBNAV_REQUIRE_COMPILED=1 (.ci/run sets it) makes that a failure.
"""

from __future__ import annotations

import math
import os
import random
import re
import socket
import struct

import pytest

from jsbnav.autopilots import ardupilot_json
from jsbnav.autopilots.ardupilot_json import LOCKSTEP_MODES, Origin, StateEncoder
from jsbnav.errors import FlightError
from jsbnav.records.table import read_samples

from .helpers import fly_with_peer, scenario_text

_lockstep = ardupilot_json._lockstep
if _lockstep is None and os.environ.get("JSBNAV_REQUIRE_COMPILED") == "1":
    pytest.fail("jsbnav.autopilots._lockstep is not built (JSBNAV_REQUIRE_COMPILED=1): a C compiler and Python's headers "
                "are needed at install", pytrace=False)
pytestmark = pytest.mark.skipif(_lockstep is None, reason="jsbnav.autopilots._lockstep is not built (no C compiler at install)")

TROUBLE = ("--duplicate-at", "300", "--duplicate-at", "301", "--lose-at", "500", "--garbage-at", "700",
           "--pause-at", "900", "--pause-s", "0.3", "--restart-at", "1500")
SERVOS = ("--pwm", "1=1600", "--pwm", "2=1450", "--pwm", "3=1700", "--pwm", "4=1540")
COUNTS = ("frames", "replies", "fdm_steps", "frame_rates_hz", "duplicate_frames", "lost_frames", "stepless_frames",
          "garbage_datagrams", "ended")


@pytest.mark.parametrize("channels", [16, 32])
@pytest.mark.parametrize("lockstep", LOCKSTEP_MODES)
def test_the_compiled_frames_are_the_python_frames_to_the_byte(tmp_path, air_script, lockstep, channels):
    path = tmp_path / "s.toml"
    path.write_text(scenario_text(air_script, 5.0))
    runs = {}
    for compiled in (True, False):
        folder = tmp_path / ("compiled" if compiled else "python")
        folder.mkdir()
        result, report, lines = fly_with_peer(folder, path, "--rate", "400", "--frames", "2000", "--channels", str(channels),
                                              *SERVOS, *TROUBLE, "--replies", str(folder / "replies.txt"),
                                              silence_report_s=0.2, lockstep=lockstep, compiled=compiled)
        assert report["failures"] == [], report["failures"]
        runs[compiled] = result, (folder / "replies.txt").read_bytes(), lines
    (fast, fast_replies, fast_lines), (slow, slow_replies, slow_lines) = runs[True], runs[False]
    d, e = fast.summary["driver"], slow.summary["driver"]
    assert (d["frame_path"], e["frame_path"]) == ("compiled", "python")
    # The compiled path took the ordinary frames, the Python path the rest (each trouble, and the frames around it).
    assert e["compiled_frames"] == 0 and 0.95 * d["frames"] < d["compiled_frames"] < d["frames"]
    assert {k: d[k] for k in COUNTS} == {k: e[k] for k in COUNTS}
    assert d["frames"] == 2000 and d["duplicate_frames"] == 2 and d["lost_frames"] == 1 and d["garbage_datagrams"] == 2
    assert [(r["frame_count_before"], r["frame_count"]) for r in d["restarts"]] == [(1500, 0)] == [
        (r["frame_count_before"], r["frame_count"]) for r in e["restarts"]]
    assert len(d["silences"]) == len(e["silences"]) == 1
    # The same replies to the byte, so the same flight: every servo frame moved it alike, and got one answer.
    assert fast_replies == slow_replies and fast_replies.count(b"\n") == d["frames"]
    assert fast.samples_path.read_bytes() == slow.samples_path.read_bytes()
    # What it said, said alike (the ports are each run's own, a silence's length the wall clock's).
    def said(lines):
        # each run's ports, in the start hint too (-I N for a port of an instance's, else --sim-port-out PORT)
        lines = [re.sub(r"(-I \d+|--sim-port-out \d+)", "--sim-port-out PORT", line) for line in lines]
        return [re.sub(r"(:|--sim-port-out )\d+", r"\1PORT", line.split(" after ")[0]) for line in lines]
    assert said(fast_lines) == said(slow_lines)
    assert read_samples(fast.samples_path)["time_s"][-1] == 5.0


@pytest.mark.parametrize("lockstep", LOCKSTEP_MODES)
def test_an_install_without_the_compiled_module_flies_the_same_frames(tmp_path, air_script, lockstep, monkeypatch):
    """As installed without a C compiler: no _lockstep, the state PythonLockstepState, every frame in
    Python; the same replies and table as the compiled path's, through the same trouble."""
    path = tmp_path / "s.toml"
    path.write_text(scenario_text(air_script, 3.0))
    runs = {}
    for built in (True, False):
        if not built:
            monkeypatch.setattr(ardupilot_json, "_lockstep", None)
            monkeypatch.setattr(ardupilot_json, "LockstepState", ardupilot_json.PythonLockstepState)
        folder = tmp_path / ("built" if built else "not-built")
        folder.mkdir()
        result, report, lines = fly_with_peer(folder, path, "--rate", "400", "--frames", "1200", *SERVOS, *TROUBLE[:8],
                                              "--replies", str(folder / "replies.txt"), silence_report_s=0.2,
                                              lockstep=lockstep)
        assert report["failures"] == [], report["failures"]
        runs[built] = result, (folder / "replies.txt").read_bytes(), lines
    (fast, fast_replies, _), (slow, slow_replies, slow_lines) = runs[True], runs[False]
    assert (fast.summary["driver"]["frame_path"], slow.summary["driver"]["frame_path"]) == ("compiled", "python")
    assert any("installed without its compiled lockstep" in line for line in slow_lines), slow_lines
    assert {k: fast.summary["driver"][k] for k in COUNTS} == {k: slow.summary["driver"][k] for k in COUNTS}
    assert fast_replies == slow_replies and fast.samples_path.read_bytes() == slow.samples_path.read_bytes()


def _python_encoder(readers, origin) -> StateEncoder:
    encoder = StateEncoder.__new__(StateEncoder)
    encoder.readers, encoder.origin = readers, origin
    return encoder


def _bound(fd: int, readers, servos=(), run=lambda: True):
    fast = _lockstep.FramePath()
    fast.bind(fd, True, readers, servos, run, 0.0005, 0.01, 0.01)
    return fast


def _frame_path(readers, origin: Origin):
    fast = _bound(-1, readers)
    fast.origin_lat, fast.origin_lon, fast.origin_alt = origin
    return fast


def _value(rng: random.Random) -> float:
    kind = rng.random()
    if kind < 0.1:
        return rng.choice([0.0, -0.0, 1.0, -1.0, 5e-324, 1e-300, 123456789.123456789])
    if kind < 0.3:
        return rng.uniform(-1, 1) * 10.0 ** rng.randint(-12, 12)
    return struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] if kind < 0.35 else rng.gauss(0, 100)


def test_the_compiled_reply_is_state_json_to_the_byte_for_any_state():
    """The reply text and the arithmetic behind it (the NED position from the origin, the
    longitude's wrap, the equivalent airspeed), for states no flight gives: tiny, huge, signed
    zeros, both sides of the antimeridian and of the poles' cosine floor."""
    rng = random.Random(20261215)
    checked = 0
    for _ in range(4000):
        values = [_value(rng) for _ in range(17)]
        values[14] = rng.uniform(-90, 90)  # latitude
        values[15] = rng.choice([rng.uniform(-180, 180), 179.9999 + rng.random() * 1e-4, -179.9999 - rng.random() * 1e-4])
        factors = [rng.choice([1.0, 0.3048, 1 / 0.3048, 47.88025898]) for _ in range(17)]
        readers = tuple((lambda v=v: v, f) for v, f in zip(values, factors))
        origin = Origin(rng.choice([rng.uniform(-90, 90), 89.99999, -89.99999]), rng.choice([179.99, -179.99, rng.uniform(-180, 180)]),
                        rng.uniform(-100, 5000))
        expected = None
        try:
            expected = _python_encoder(readers, origin).encode()
        except FlightError:
            pass
        assert _frame_path(readers, origin).encode() == expected, (values, factors, origin)
        checked += expected is not None
    assert checked > 3000  # most states are finite: the text is compared, not only the refusal


def test_a_state_that_is_not_finite_is_left_to_the_python_path_to_refuse():
    for bad in (math.inf, -math.inf, math.nan):
        readers = tuple((lambda v=(bad if i == 5 else 1.0): v, 1.0) for i in range(17))
        assert _frame_path(readers, Origin(28.0, -80.0, 0.0)).encode() is None
        with pytest.raises(FlightError, match="not finite"):
            _python_encoder(readers, Origin(28.0, -80.0, 0.0)).encode()


def test_a_state_that_turns_not_finite_in_a_step_is_not_sent_ahead():
    """Pipelined, the compiled path sends the state a step reached right after the step: a state
    that is not finite then stops it before anything is sent (the Python path raises the flight's
    error from there), with that frame counted as made."""
    jsbnav_side, peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        jsbnav_side.bind(("127.0.0.1", 0))
        peer.bind(("127.0.0.1", 0))
        state = [1.0]
        readers = tuple((lambda: state[0], 1.0) for _ in range(17))

        def step() -> bool:
            state[0] = math.nan
            return True

        fast = _bound(jsbnav_side.fileno(), readers, run=step)
        fast.origin_lat, fast.origin_lon, fast.origin_alt = 28.0, -80.0, 0.0
        fast.last_count, fast.rate, fast.ahead, fast.due, fast.made, fast.peer = 7, 400, 1, 0.0, 0, peer.getsockname()
        peer.sendto(struct.pack("<HHI16H", 18458, 400, 8, *([1500] * 16)), jsbnav_side.getsockname())
        assert fast.advance(5) == _lockstep.NOT_FINITE
        assert (fast.frames, fast.replies, fast.last_count, fast.ahead) == (1, 0, 8, 0)
        peer.setblocking(False)
        with pytest.raises(BlockingIOError):
            peer.recv(2048)  # nothing was sent
    finally:
        jsbnav_side.close()
        peer.close()


def test_a_broken_setup_is_refused_by_the_compiled_path_in_one_line():
    readers = tuple((lambda: 1.0, 1.0) for _ in range(17))
    with pytest.raises(ValueError, match="17"):
        _bound(-1, readers[:5])
    with pytest.raises(ValueError, match="channels count from 1"):
        _bound(-1, readers, ((0, 1.0, 0.0, -1.0, 1.0, lambda v: None),))
    with pytest.raises(RuntimeError, match=r"bind\(\) first"):
        _lockstep.FramePath().advance(1)


def test_the_python_stand_in_of_the_lockstep_state_has_the_compiled_states_fields_and_start():
    """One lockstep state for both frame paths: the compiled struct's members (the declaration), or,
    without _lockstep, PythonLockstepState with the same fields and values before the first frame."""
    compiled, python = _lockstep.FramePath(), ardupilot_json.PythonLockstepState()
    members = sorted(name for name, value in vars(_lockstep.FramePath).items() if type(value).__name__ == "member_descriptor")
    assert members == sorted(ardupilot_json.PythonLockstepState.__slots__)
    assert {name: getattr(compiled, name) for name in members} == {name: getattr(python, name) for name in members}
    assert ardupilot_json.LockstepState is _lockstep.FramePath
