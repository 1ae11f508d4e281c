"""Instructions a receiver sample, counted by callgrind: load-independent, for each process of a run.

Timings on a shared machine move with the load; instruction counts do not. This flies a scenario
twice under ``valgrind --tool=callgrind --trace-children=yes`` (``jsbnav run --no-plot --quiet``),
for two durations, and a bare ``fdm.run()`` loop over the same script for the same two durations;
the difference between the two lengths divided by the difference in receiver samples is the cost
of a sample with everything that happens once (imports, loading the aircraft, writing the summary)
cancelled out. Reported per process: the run's main process (JSBSim and the per-sample pipeline)
and the table's helper (:mod:`jsbnav.records.rowformat`: samples.csv, and telemetry.tlog when
nothing streams live), which runs on the other core.

    python benchmarks/callgrind_per_sample.py [--scenario benchmarks/receiver_everything.toml]
                                              [--durations 60 180] [-- EXTRA jsbnav run ARGS]

Slow: callgrind runs Python some 50 times slower (about 10 minutes for the defaults on a quiet core).
The figures of one tree against another: copy this script into the other tree's benchmarks/ and run
it there (it flies the jsbnav of the tree it sits in).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

_BARE = """
import sys, jsbsim
jsbsim.set_logger(jsbsim.DefaultLogger(jsbsim.LogLevel.FATAL))
fdm = jsbsim.FGFDMExec(None)
fdm.set_debug_level(0)
fdm.set_output_path(sys.argv[3])
fdm.load_script(sys.argv[1])
fdm.disable_output()
fdm.run_ic()
run = fdm.run
for _ in range(round(float(sys.argv[2]) / fdm.get_delta_t())):
    run()
"""


def callgrind(command: list[str], out_dir: Path) -> dict[str, int]:
    """Instructions executed by each process of ``command``: {"main": n, "helper": n, ...}."""
    for old in out_dir.glob("cg.*"):
        old.unlink()
    env = {**os.environ, "PYTHONHASHSEED": "0"}  # the same dictionaries' layouts, run to run
    subprocess.run(["valgrind", "--tool=callgrind", "--trace-children=yes", f"--callgrind-out-file={out_dir}/cg.%p",
                    "--log-file=/dev/null", *command], check=True, cwd=REPO, stdout=subprocess.DEVNULL, env=env)
    counts: dict[str, int] = {}
    for path in sorted(out_dir.glob("cg.*"), key=lambda p: int(p.suffix[1:])):
        text = path.read_text(errors="replace")
        cmd = re.search(r"^cmd: (.*)$", text, re.MULTILINE).group(1)
        total = sum(int(m) for m in re.findall(r"^(?:summary|totals): (\d+)", text, re.MULTILINE)[:1])
        role = "helper" if "jsbnav.records.rowformat" in cmd else "main" if "main" not in counts else f"other: {cmd[:60]}"
        counts[role] = counts.get(role, 0) + total
    return counts


def scenario_copy(source: Path, duration_s: float, into: Path) -> Path:
    """The scenario with ``flight.duration_s`` set and its script's path made absolute."""
    text = source.read_text()
    script = tomllib.loads(text)["flight"]["script"]
    absolute = (source.resolve().parent / script).resolve() if not Path(script).is_absolute() else Path(script)
    text = re.sub(r"^script\s*=.*$", f"script = {str(absolute)!r}", text, count=1, flags=re.MULTILINE)
    text = re.sub(r"^duration_s\s*=.*\n", "", text, flags=re.MULTILINE)
    text = re.sub(r"^\[flight\]\s*$", f"[flight]\nduration_s = {duration_s!r}", text, count=1, flags=re.MULTILINE)
    path = into / f"{source.stem}-{duration_s:g}s.toml"
    path.write_text(text)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "benchmarks" / "receiver_everything.toml")
    ap.add_argument("--durations", type=float, nargs=2, default=(60.0, 180.0), metavar=("SHORT_S", "LONG_S"))
    ap.add_argument("extra", nargs="*", help="more arguments for jsbnav run (after --)")
    a = ap.parse_args()
    scenario = tomllib.loads(a.scenario.read_text())
    rate_hz = scenario["flight"].get("receiver_rate_hz", 1.0)
    short_s, long_s = a.durations
    samples = round((long_s - short_s) * rate_hz)
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        script = scenario_copy(a.scenario, short_s, tmp_path)
        script_path = tomllib.loads(script.read_text())["flight"]["script"]
        runs, bares = [], []
        for duration in (short_s, long_s):
            copy = scenario_copy(a.scenario, duration, tmp_path)
            runs.append(callgrind([sys.executable, "-m", "jsbnav", "run", str(copy), "--out", str(tmp_path / "run"), "--no-plot",
                                   "--quiet", *a.extra], tmp_path))
            bares.append(callgrind([sys.executable, "-c", _BARE, script_path, str(duration), str(tmp_path)], tmp_path)["main"])
    bare = (bares[1] - bares[0]) / samples
    print(f"{a.scenario.name} {' '.join(a.extra)}: {samples} receiver samples between {short_s:g} s and {long_s:g} s")
    print(f"bare fdm.run() loop : {bare / 1e3:8.0f}k instructions a sample")
    for role in runs[1]:
        per = (runs[1][role] - runs[0].get(role, 0)) / samples
        print(f"{role:20s}: {per / 1e3:8.0f}k instructions a sample  ({per / bare:.3f}x the bare loop)")


if __name__ == "__main__":
    main()
