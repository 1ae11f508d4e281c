"""Peak memory against flight length: the run with its default plot, ``jsbnav score``, ``jsbnav monitor``.

Each figure is the RSS high-water mark (``VmHWM`` of /proc/self/status, read as the command ends)
of the one process doing it, a fresh Python running ``jsbnav.cli.main`` with the arguments shown,
and its wall time:

- ``run``: ``jsbnav run`` of the default scenario (``cruise_mean_jump``: ground speed only, its
  plot on) on a copy of the bundled cruise box script whose end is set to the flight's length, a
  real flight (the table's helper process is another process, not counted: it holds a row at a time);
- ``score`` and ``monitor --monitor chi2`` of a run folder whose samples.csv has the flight's
  length: a real 5-minute flight of ``monitor_comparison`` (it has the reference speed a monitor
  needs) with its rows repeated, times renumbered, to that length; its summary.json and its
  telemetry.tlog (which ``score`` reads the alarms from) are the 5-minute flight's.

    python benchmarks/memory.py                        # run: 5 min, 1 h; score and monitor: 5 min, 1 h, 12 h
    python benchmarks/memory.py --hours 12 168 --run-hours 12    # a 12-hour flight, a week-long table
    python benchmarks/memory.py --jsbnav /path/to/other/checkout # the same figures of another jsbnav

The default takes about two minutes on two busy cores; a 12-hour flight about as long again, a
week-long table's readers a few minutes. ``--jsbnav`` measures the jsbnav of another source tree
(an older commit checked out with ``git worktree add``): the commands are the same, so the two
outputs side by side are a before and after.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
RATE_HZ = 10.0

# A child: jsbnav's CLI, then its own peak RSS on the last line of stderr.
CHILD = """
import sys
from jsbnav.cli import main
code = main(sys.argv[1:])
hwm = [line for line in open("/proc/self/status") if line.startswith("VmHWM:")][0].split()[1]
print(f"VmHWM_kB {hwm} exit {code}", file=sys.stderr)
"""


def measure(argv: list[str], jsbnav_tree: Path) -> tuple[float, float]:
    """(peak RSS in MB, wall s) of ``jsbnav ARGV`` in a fresh process importing ``jsbnav_tree``'s jsbnav."""
    env = dict(os.environ, PYTHONPATH=str(jsbnav_tree))
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", CHILD, *argv], env=env, cwd=jsbnav_tree, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    wall_s = time.perf_counter() - started
    last = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
    found = re.fullmatch(r"VmHWM_kB (\d+) exit (\d+)", last)
    if found is None or found.group(2) != "0":
        raise SystemExit(f"jsbnav {' '.join(argv)} failed:\n{done.stderr.strip()}")
    return int(found.group(1)) / 1024.0, wall_s


def long_flight(scratch: Path, hours: float) -> Path:
    """The default scenario on the cruise box script, both lengthened to ``hours``."""
    seconds = hours * 3600.0
    script = (SCENARIOS / "scripts" / "c172x_cruise_box.xml").read_text()
    script, n = re.subn(r'end="[0-9.]+"', f'end="{seconds + 1.0}"', script, count=1)
    assert n == 1, "the cruise box script's <run end=...> moved"
    (scratch / f"cruise_{hours:g}h.xml").write_text(script)
    scenario = (SCENARIOS / "cruise_mean_jump.toml").read_text()
    scenario = re.sub(r'(?m)^script = .*$', f'script = "{scratch / f"cruise_{hours:g}h.xml"}"', scenario, count=1)
    scenario, n = re.subn(r"(?m)^duration_s = .*$", f"duration_s = {seconds}", scenario, count=1)
    assert n == 1, "cruise_mean_jump.toml's duration_s moved"
    path = scratch / f"cruise_{hours:g}h.toml"
    path.write_text(scenario)
    return path


def base_run(scratch: Path, jsbnav_tree: Path) -> Path:
    """A real 5-minute flight of monitor_comparison (this checkout's scenario, the measured jsbnav)."""
    out = scratch / "base"
    scenario = (SCENARIOS / "monitor_comparison.toml").read_text()
    scenario = re.sub(r'(?m)^script = .*$', f'script = "{SCENARIOS / "scripts" / "c172x_cruise_box.xml"}"', scenario, count=1)
    scenario = re.sub(r"(?m)^duration_s = .*$", "duration_s = 300.0", scenario, count=1)
    (scratch / "base.toml").write_text(scenario)
    measure(["run", str(scratch / "base.toml"), "--out", str(out), "--no-plot", "--quiet"], jsbnav_tree)
    return out


def lengthened(base: Path, folder: Path, hours: float) -> int:
    """A run folder of ``hours`` made of the base flight's rows over and over, times renumbered; its rows."""
    folder.mkdir()
    for name in ("summary.json", "telemetry.tlog"):
        shutil.copy(base / name, folder / name)
    header, *lines = (base / "samples.csv").read_text().splitlines()
    rests = [line.split(",", 1)[1] for line in lines]
    rows = round(hours * 3600.0 * RATE_HZ) + 1
    with (folder / "samples.csv").open("w") as fh:
        fh.write(header + "\n")
        for start in range(0, rows, 10_000):
            fh.write("".join(f"{k / RATE_HZ!r},{rests[k % len(rests)]}\n" for k in range(start, min(start + 10_000, rows))))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[5 / 60, 1.0, 12.0], help="table lengths for score and monitor")
    ap.add_argument("--run-hours", type=float, nargs="*", default=[5 / 60, 1.0], help="flight lengths for the run itself (real flights)")
    ap.add_argument("--jsbnav", type=Path, default=REPO, help="the source tree whose jsbnav is measured (default: this checkout)")
    args = ap.parse_args()
    tree = args.jsbnav.resolve()
    load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").is_file() else ["?"] * 3
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.node()}, {os.cpu_count()} cores, "
          f"load average {' '.join(load)}; jsbnav from {tree}")
    print(f"{'command':<40} {'flight':>8} {'rows':>9} {'peak MB':>8} {'wall s':>7}")
    with tempfile.TemporaryDirectory(prefix="jsbnav-memory-") as tmp:
        scratch = Path(tmp)

        def line(what: str, hours: float, rows: int, argv: list[str]) -> None:
            peak_mb, wall_s = measure(argv, tree)
            print(f"{what:<40} {hours:>7.3g}h {rows:>9} {peak_mb:>8.0f} {wall_s:>7.1f}", flush=True)

        for hours in args.run_hours:
            rows = round(hours * 3600.0 * RATE_HZ) + 1
            line("jsbnav run (default plot)", hours, rows, ["run", str(long_flight(scratch, hours)), "--out", str(scratch / f"run{hours:g}"),
                                                            "--quiet"])
            shutil.rmtree(scratch / f"run{hours:g}")
        base = base_run(scratch, tree)
        for hours in args.hours:
            folder = scratch / f"table{hours:g}"
            rows = lengthened(base, folder, hours)
            line("jsbnav score RUN", hours, rows, ["score", str(folder)])
            line("jsbnav monitor RUN --monitor chi2", hours, rows, ["monitor", str(folder), "--monitor", "chi2"])
            shutil.rmtree(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
