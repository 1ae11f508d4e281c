"""MAVLink streaming: pacing error in real time, and the highest speed-up with two outputs.

1. Pacing. A 10 Hz and a 50 Hz receiver stream in real time (factor 1) over UDP on loopback to a
   consumer in another process, which notes the arrival time of every GPS_RAW_INT (CLOCK_MONOTONIC,
   shared by both processes). Reported: jsbnav's own send-time lateness (how late after its due time
   each sample went out), and the arrival jitter at the consumer (arrival minus the ideal schedule,
   centred on its median), both as p50 / p99 / max. Target (issue 3): p99 at most 1 ms.
2. Speed-up. The same flight as fast as possible, streaming to two UDP consumers in other processes
   that count what arrives; reported: the speed-up over real time and the share of the bytes sent
   that each consumer received (all of it, or the speed-up is not sustained).

    python benchmarks/stream_pacing.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
CRUISE = REPO / "scenarios" / "scripts" / "c172x_cruise_box.xml"

# A consumer: raw UDP socket; stamps each GPS_RAW_INT (MAVLink 2 msgid 24) and counts bytes.
CONSUMER = r"""
import json, socket, sys, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
sock.bind(("127.0.0.1", 0))
print(sock.getsockname()[1], flush=True)
sock.settimeout(3.0)
stamps, total = [], 0
try:
    while True:
        data = sock.recv(65536)
        now = time.monotonic()
        total += len(data)
        if len(data) > 9 and data[0] == 0xFD and data[7] | data[8] << 8 | data[9] << 16 == 24:
            stamps.append(now)
except socket.timeout:
    pass
json.dump({"bytes": total, "gps_raw_int": stamps}, open(sys.argv[1], "w"))
"""


def consumer(out: Path) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, "-c", CONSUMER, str(out)], stdout=subprocess.PIPE, text=True)
    return proc, int(proc.stdout.readline())


def scenario_file(folder: Path, rate_hz: float, seconds: float) -> Path:
    # A 200 Hz copy of the cruise script, so that 10 Hz and 50 Hz both divide the FDM rate.
    script = folder / "cruise_200hz.xml"
    script.write_text(CRUISE.read_text().replace('dt="0.00833333333333333333"', 'dt="0.005"'))
    path = folder / f"pacing_{rate_hz:g}.toml"
    path.write_text(textwrap.dedent(f"""
        [flight]
        script = "{script}"
        receiver_rate_hz = {rate_hz}
        duration_s = {seconds}
        [sns.ground_speed]
        tau_s = 20.0
        [sns.ground_speed.variance]
        std_mps = [0.1]
    """))
    return path


def quantiles(values: list[float]) -> str:
    v = sorted(values)
    pick = lambda q: v[min(len(v) - 1, int(q * len(v)))]  # noqa: E731
    return f"p50 {pick(0.5) * 1e3:6.3f} ms  p99 {pick(0.99) * 1e3:6.3f} ms  max {v[-1] * 1e3:6.3f} ms"


def pacing(folder: Path, rate_hz: float, seconds: float) -> None:
    out = folder / f"rx_{rate_hz:g}.json"
    proc, port = consumer(out)
    scenario = load_scenario(scenario_file(folder, rate_hz, seconds)).with_mavlink([f"udpout:127.0.0.1:{port}"])
    result = run_scenario(scenario, folder / f"run_{rate_hz:g}", plot=False, realtime=1.0, warn=lambda line: None)
    proc.wait(timeout=30)
    stamps = json.loads(out.read_text())["gps_raw_int"]
    ideal = [stamps[0] + k / rate_hz for k in range(len(stamps))]
    offsets = [s - i for s, i in zip(stamps, ideal)]
    centre = statistics.median(offsets)
    jitter = [abs(o - centre) for o in offsets]
    late = result.summary["timing"]["realtime"]
    print(f"{rate_hz:4g} Hz, {seconds:g} s real time, {len(stamps)} GPS_RAW_INT received of {result.summary['ground_truth']['samples']} sent")
    print(f"   send lateness (jsbnav)     p50 {late['lateness_p50_s'] * 1e3:6.3f} ms  p99 {late['lateness_p99_s'] * 1e3:6.3f} ms  max {late['lateness_max_s'] * 1e3:6.3f} ms")
    print(f"   arrival jitter (consumer)  {quantiles(jitter)}")


def speedup(folder: Path, seconds: float) -> None:
    outs = [folder / "fast_a.json", folder / "fast_b.json"]
    consumers = [consumer(o) for o in outs]
    path = scenario_file(folder, 10.0, seconds)
    scenario = load_scenario(path).with_mavlink([f"udpout:127.0.0.1:{port}" for _, port in consumers])
    result = run_scenario(scenario, folder / "run_fast", plot=False, warn=lambda line: None)
    for proc, _ in consumers:
        proc.wait(timeout=30)
    sent = [link["bytes_sent"] for link in result.summary["mavlink"]["links"]]
    got = [json.loads(o.read_text())["bytes"] for o in outs]
    print(f"two UDP outputs, as fast as possible: {result.summary['timing']['speedup_vs_real_time']:.0f}x real time "
          f"({seconds:g} s of flight at 10 Hz, 200 Hz FDM)")
    for i, (s, g) in enumerate(zip(sent, got)):
        print(f"   output {i + 1}: {g}/{s} bytes received ({100.0 * g / s:.2f}%)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for rate in (10.0, 50.0):
            pacing(folder, rate, a.seconds)
        speedup(folder, 600.0)


if __name__ == "__main__":
    main()
