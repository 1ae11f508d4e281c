"""HIL lockstep frames per second with the reference controller, at the 120 Hz FDM rate.

Three runs of the same scenario (scenarios/hil_px4_cruise.toml on a free loopback port), side by
side in this process:

1. lockstep with the reference controller (tests/peers/hil_controller.py) in its own process,
   over TCP: the figure of issue 4 (target: at least 20x real time);
2. free-running with no controller connected: jsbnav's own cost per frame (JSBSim, the sensors,
   encoding, sending, the samples table), the ceiling the lockstep cannot pass;
3. the controller's share: the wall time each frame waited for its answer (summary.json's
   answer_wait_*), which is the controller's own work plus two loopback TCP hops.

    python benchmarks/hil_lockstep.py [--seconds 120]
"""

from __future__ import annotations

import argparse
import dataclasses
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from jsbnav.runner import run_scenario  # noqa: E402
from jsbnav.scenario import load_scenario  # noqa: E402


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(seconds: float, lockstep: bool, scratch: Path) -> dict:
    port = free_tcp_port()
    scenario = load_scenario(REPO / "scenarios" / "hil_px4_cruise.toml")
    scenario = dataclasses.replace(
        scenario,
        flight=dataclasses.replace(scenario.flight, duration_s=seconds),
        hil=dataclasses.replace(scenario.hil, url=f"tcpin:127.0.0.1:{port}", lockstep=lockstep),
    )
    peer = None
    if lockstep:
        peer = subprocess.Popen([sys.executable, "-m", "tests.peers.hil_controller", f"127.0.0.1:{port}",
                                 "--report", str(scratch / f"report-{port}.json")], cwd=REPO)
    start = time.perf_counter()
    result = run_scenario(scenario, scratch / f"run-{port}", plot=False, warn=lambda line: None)
    wall = time.perf_counter() - start
    if peer is not None:
        peer.wait(timeout=30)
    hil = result.summary["driver"]
    waits = hil["answer_wait_p50_s"]
    return {"wall_s": wall, "frames": hil["frames"], "fps": hil["frames"] / wall, "x_real_time": seconds / wall,
            "wait_p50_ms": None if waits is None else 1e3 * waits,
            "wait_p99_ms": None if hil["answer_wait_p99_s"] is None else 1e3 * hil["answer_wait_p99_s"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per run")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        lock = fly(a.seconds, True, scratch)
        free = fly(a.seconds, False, scratch)
    per_frame_us = 1e6 * lock["wall_s"] / lock["frames"]
    own_us = 1e6 * free["wall_s"] / free["frames"]
    print(f"{a.seconds:g} s simulated at 120 Hz ({lock['frames']} frames), including start-up")
    print(f"  lockstep, reference controller: {lock['fps']:7.0f} frames/s = {lock['x_real_time']:5.1f}x real time "
          f"({per_frame_us:.0f} us per frame; answer wait p50 {lock['wait_p50_ms']:.3f} ms, p99 {lock['wait_p99_ms']:.3f} ms)")
    print(f"  free-running, no controller:    {free['fps']:7.0f} frames/s = {free['x_real_time']:5.1f}x real time "
          f"({own_us:.0f} us per frame: jsbnav's own share)")
    print(f"  the controller and the round trip take {per_frame_us - own_us:.0f} us of each lockstep frame "
          f"({100 * (per_frame_us - own_us) / per_frame_us:.0f}%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
