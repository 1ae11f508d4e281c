"""What a flooding consumer costs a --realtime run: with the time budget for reading, and without.

A consumer in another process (tests/peers/inbound_peer.py) floods a ``tcpin`` and a ``udpin``
link with valid MAVLink as fast as it can while a 10 Hz receiver streams in real time (factor 1).
The same run twice, side by side: as jsbnav reads (a quarter of each sample's wall-clock period,
Streamer.READ_SHARE), then with the byte budget alone (64 KiB a link and sample, READ_SHARE made
infinite: how every paced run read before the time budget). Reported for each: how late after its
due time each sample was released (p50 / p99 / max), the most time spent reading in one sample,
what was read, what the kernel dropped (UDP) or was left unread (TCP), and the telemetry log's size.

    python benchmarks/inbound_flood.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import json_lockstep as jl

from jsbnav.mavlink.stream import Streamer
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
CRUISE = REPO / "scenarios" / "scripts" / "c172x_cruise_box.xml"


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def flooded_run(folder: Path, seconds: float) -> dict:
    tcp_port, udp_port = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_DGRAM)
    # the lockstep benchmarks' scenario, on the cruise script, streaming to the two links the consumer floods
    scenario = load_scenario(jl.scenario(folder, CRUISE, seconds, "scenario")).with_mavlink(
        [f"tcpin:127.0.0.1:{tcp_port}", f"udpin:127.0.0.1:{udp_port}"])
    peer = subprocess.Popen([sys.executable, "-m", "tests.peers.inbound_peer", "flood", str(tcp_port), str(udp_port)],
                            cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert peer.stdout.readline().strip() == "ready"
    try:
        result = run_scenario(scenario, folder / "run", plot=False, realtime=1.0, warn=lambda line: None)
    finally:
        peer.terminate()
    peer.communicate(timeout=30)
    mav, late = result.summary["mavlink"], result.summary["timing"]["realtime"]
    tcp, udp = mav["links"]
    return {"late_ms": [1e3 * late[k] for k in ("lateness_p50_s", "lateness_p99_s", "lateness_max_s")],
            "read_max_ms": 1e3 * mav["inbound"]["read_s_max"], "read_s": mav["inbound"]["read_s"], "tcp_read_kb": tcp["bytes_received"] / 1e3,
            "tcp_unread_kb": tcp["unread_bytes"] / 1e3, "udp_read_kb": udp["bytes_received"] / 1e3,
            "udp_dropped": udp["dropped_datagrams"], "tlog_mb": (folder / "run" / "telemetry.tlog").stat().st_size / 1e6,
            "samples": late["samples"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    share = Streamer.READ_SHARE
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, read_share in (("time budget", share), ("bytes only", 1e9)):
            Streamer.READ_SHARE = read_share
            folder = Path(tmp) / name.replace(" ", "_")
            folder.mkdir()
            rows[name] = flooded_run(folder, a.seconds)
    Streamer.READ_SHARE = share
    print(f"{a.seconds:g} s at 10 Hz, real time, a consumer flooding a TCP and a UDP link "
          f"(load average {os.getloadavg()[0]:.1f} after)")
    print(f"{'':12} {'late p50/p99/max ms':>22} {'read max ms':>11} {'TCP read/unread kB':>19} {'UDP read kB':>11} "
          f"{'UDP dropped':>11} {'tlog MB':>7}")
    for name, r in rows.items():
        late = "/".join(f"{x:.1f}" for x in r["late_ms"])
        print(f"{name:12} {late:>22} {r['read_max_ms']:>11.1f} {r['tcp_read_kb']:>9.0f}/{r['tcp_unread_kb']:<9.0f} "
              f"{r['udp_read_kb']:>11.0f} {r['udp_dropped']:>11} {r['tlog_mb']:>7.2f}")
    budget = rows["time budget"]
    read_kb = budget["tcp_read_kb"] + budget["udp_read_kb"]
    print(f"with the time budget: {read_kb / budget['read_s']:.0f} kB parsed per second of reading, "
          f"{read_kb / a.seconds:.0f} kB/s of the run")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
