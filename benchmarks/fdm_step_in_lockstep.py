"""What one JSBSim step costs where jsbnav runs it: a bare loop, a plain run, the ArduPilot lockstep.

The same 400 Hz runway script (scenarios/scripts/c172x_gnss_runway.xml) is stepped
  * in a bare ``fdm.run()`` loop, of the whole aircraft and of the aircraft an outside autopilot
    flies (c172x's own autopilot left out: ``[outside_autopilot]`` of its variant.toml),
  * in a plain ``jsbnav run`` (the error model, the table, the telemetry log between samples; the
    whole aircraft),
  * in the JSON lockstep with the stand-in ArduPilot of ``json_lockstep.py`` (400 Hz frames, one
    step a frame), strict and pipelined, through the Python frame path (the compiled one,
    jsbnav/autopilots/_lockstep.c, calls each step itself, where no wrapper can time it),
and each step is timed with ``time.thread_time`` around ``fdm.run()``: the CPU of the step itself,
not of what runs between steps. In the lockstep the step was measured at about twice its cost in
the other two (README, the JSON lockstep's figures): this script reproduces that. Last, the frame
path's pieces alone in a hot loop and in turn once a frame (:func:`frame_pieces`).

    python benchmarks/fdm_step_in_lockstep.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import socket
import struct
import tempfile
import time
import timeit
from pathlib import Path

import json_lockstep as jl

from jsbnav.autopilots.ardupilot_json import Origin, StateEncoder, decode_servo_packet
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario
from jsbnav.sim import flight as flight_module
from jsbnav.sim.flight import Flight


class _TimedFdm:
    """The flight's FGFDMExec with its ``run`` timed (thread CPU), everything else passed through."""

    def __init__(self, fdm, totals: dict):
        self._fdm, self._totals = fdm, totals

    def __getattr__(self, name):
        return getattr(self._fdm, name)

    def run(self):
        c0 = time.thread_time()
        ok = self._fdm.run()
        self._totals["cpu_s"] += time.thread_time() - c0
        self._totals["steps"] += 1
        return ok


def timed_samples(totals: dict):
    plain = Flight.samples

    def samples(self, frame=None, steps_per_frame=1, batch=None):
        fdm, self.fdm = self.fdm, _TimedFdm(self.fdm, totals)
        try:
            yield from plain(self, frame, steps_per_frame, batch)
        finally:
            self.fdm = fdm

    return plain, samples


def frame_pieces(folder: Path, frames: int) -> None:
    """The frame path's pieces (a step, the reply's encoding, a datagram out and in, a servo frame's
    decoding) timed twice in one process, no peer: each alone in a hot loop, and all of them in turn
    once a frame, as the lockstep runs them. The ratio is what the caches cost a piece when every
    frame runs all of them once."""
    with Flight(jl.RUNWAY, 10.0, output_dir=folder / "pieces", outside_autopilot=True) as f:
        body = f.body_state()
        encoder = StateEncoder(f, Origin(body.latitude_deg, body.longitude_deg, body.altitude_msl_m))
        out, into = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with out, into:
            into.bind(("127.0.0.1", 0))
            into.setblocking(False)
            to, servo = into.getsockname(), struct.pack("<HHI16H", 18458, 400, 1, *([1500] * 16))
            reply = encoder.encode()
            pieces = {"FDM step": f.fdm.run, "reply encoded": encoder.encode,
                      "reply sent and read": lambda: (out.sendto(reply, to), into.recvfrom(2048)),
                      "servo frame decoded": lambda: decode_servo_packet(servo)}
            hot = {name: min(timeit.repeat(piece, number=frames // 4, repeat=3)) / (frames // 4) for name, piece in pieces.items()}
            cold = dict.fromkeys(pieces, 0.0)
            for _ in range(frames):
                for name, piece in pieces.items():
                    c0 = time.thread_time()
                    piece()
                    cold[name] += time.thread_time() - c0
    print("a frame's pieces, one process: alone in a hot loop / in turn once a frame (us of CPU; the latter includes a clock read)")
    for name in pieces:
        print(f"  {name:32s} {hot[name] * 1e6:6.1f} / {cold[name] / frames * 1e6:6.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # The two bare loops in turns of 200 steps, so that both see the same moments of a busy machine.
        labels = {False: "bare fdm.run() loop", True: "the same, own autopilot left out"}
        with Flight(jl.RUNWAY, 10.0, output_dir=folder / "whole") as whole, \
                Flight(jl.RUNWAY, 10.0, output_dir=folder / "outside", outside_autopilot=True) as outside:
            cpu_s, steps = {False: 0.0, True: 0.0}, round(a.seconds * whole.info.fdm_rate_hz) // 200 * 200
            for _ in range(steps // 200):
                for left_out, f in ((False, whole), (True, outside)):
                    run, c0 = f.fdm.run, time.thread_time()
                    for _ in range(200):
                        run()
                    cpu_s[left_out] += time.thread_time() - c0
        for left_out, label in labels.items():
            print(f"{label:34s} {cpu_s[left_out] / steps * 1e6:6.1f} us of CPU a step ({steps} steps)")
        for label, how in (("plain jsbnav run", None), ("JSON lockstep, strict", "strict"), ("JSON lockstep, pipelined", "pipelined")):
            totals = {"cpu_s": 0.0, "steps": 0}
            plain, samples = timed_samples(totals)
            flight_module.Flight.samples = samples
            try:
                if how is None:
                    path = jl.scenario(folder, jl.RUNWAY, a.seconds, "plain")
                    run_scenario(load_scenario(path), folder / "plain", plot=False, warn=lambda line: None)
                else:
                    # the Python frame path: the compiled one calls each step itself, untimed
                    jl.lockstep(folder, jl.RUNWAY, 400, a.seconds, "400 Hz frames", how, compiled=False)
            finally:
                flight_module.Flight.samples = plain
            print(f"{label:34s} {totals['cpu_s'] / totals['steps'] * 1e6:6.1f} us of CPU a step ({totals['steps']} steps)")
        frame_pieces(folder, round(a.seconds * 400))


if __name__ == "__main__":
    main()
