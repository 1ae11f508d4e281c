"""A run folder that survives any end (issue 29): signals, kill -9 of the run, of its table's
helper and of both, a file past its size limit (EFBIG), a full file system (ENOSPC), a folder that
vanishes mid-run. Real processes, real files; what is asserted is what the code guarantees (the
table ends on whole rows, the summary or the manifest says how the run ended, the readers work on
what is there), never how fast the scheduler is."""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jsbnav.cli import EXIT_INTERRUPTED, EXIT_WRITE_FAILED
from jsbnav.records.reading import count_rows, cut_rows, read_columns, table_header

from .helpers import MINIMAL, REPO, SCENARIOS, processes_working_in

LONG = SCENARIOS / "long_stochastic_failures.toml"  # an hour at 10 Hz: long enough to be stopped mid-flight
ENV = dict(os.environ, PYTHONPATH=str(REPO))
SCRATCH = (".reserve", "summary.json.tmp", "manifest.json.tmp", "jsbsim/scratch")
GRACE_S = 60.0  # a bound for a process to end that only a broken run misses (the suite runs with both cores busy)


def _jsbnav(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jsbnav", *args], capture_output=True, text=True, env=ENV, timeout=600, **kw)


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_run_outlives_its_test():
    """A test that fails half-way leaves no flight running (its whole process group is killed)."""
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()


def _start(out: Path, *extra: str, preexec_fn=None) -> subprocess.Popen:
    _STARTED.append(proc := subprocess.Popen([sys.executable, "-m", "jsbnav", "run", str(LONG), "--out", str(out), "--quiet", "--no-plot", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True,
                            preexec_fn=preexec_fn))
    return proc


def _wait_for_rows(proc: subprocess.Popen, out: Path, size: int = 100_000) -> None:
    """Until the table holds ``size`` bytes: the flight is under way, its helper writing."""
    deadline = time.monotonic() + 300
    while not (out / "samples.csv").exists() or (out / "samples.csv").stat().st_size < size:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)


def _helper_pid(pid: int) -> int:
    """The table's helper: the run's child process running jsbnav.records.rowformat."""
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        if b"jsbnav.records.rowformat" in Path(f"/proc/{child}/cmdline").read_bytes():
            return int(child)
    raise AssertionError(f"process {pid} has no table helper")


def _ended(pid: int) -> bool:
    """The process has exited (a zombie that nobody reaped has exited too)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def _wait_ended(pid: int) -> None:
    deadline = time.monotonic() + GRACE_S
    while not _ended(pid):
        assert time.monotonic() < deadline, f"process {pid} still running {GRACE_S} s after the other end died"
        time.sleep(0.02)


def _assert_whole(out: Path) -> int:
    """The table ends on a whole row and every row has the header's fields; returns the rows."""
    data = (out / "samples.csv").read_bytes()
    assert data.endswith(b"\n")
    lines = data.decode("ascii").splitlines()
    assert {line.count(",") for line in lines} == {lines[0].count(",")}
    return len(lines) - 1


def _no_scratch(out: Path) -> None:
    assert [name for name in SCRATCH if (out / name).exists()] == []


def _assert_stopped_early(summary: dict, rows: int) -> None:
    """The run stopped when its table's helper did: it flew at least the rows written, and not its hour.
    (A helper that failed took its sections of the summary with it: the ground truth is null.)"""
    simulated_s = summary["timing"]["flight_wall_s"] * summary["timing"]["speedup_vs_real_time"]
    assert rows / 10.0 - 0.2 <= simulated_s < 3600.0


def _manifest(out: Path) -> dict:
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["columns"] == table_header(out / "samples.csv")
    assert manifest["seed"] == 2014 and manifest["scenario"]["name"] == "long_stochastic_failures"
    assert manifest["versions"]["jsbnav"] and manifest["started_utc"].endswith("Z")
    return manifest


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_signal_ends_the_run_as_interrupted_without_scratch(tmp_path, signum):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_rows(proc, out)
    _manifest(out)
    os.killpg(proc.pid, signum)  # a terminal's Ctrl-C signals the group; SIGTERM the group too (a service manager's stop)
    _, err = proc.communicate(timeout=GRACE_S)
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert len(err.strip().splitlines()) == 1
    rows = _assert_whole(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["ground_truth"]["samples"] == rows
    _no_scratch(out)
    score = _jsbnav("score", str(out))
    assert score.returncode == 0, score.stderr
    assert "the run interrupted" in score.stderr and f"read {rows} whole rows" in score.stderr


def test_kill_9_of_the_run_the_helper_ends_and_the_folder_reads_as_killed(tmp_path, write_scenario):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_rows(proc, out)
    helper = _helper_pid(proc.pid)
    proc.kill()
    proc.communicate(timeout=GRACE_S)
    _wait_ended(helper)  # its input ended with the run: it writes what it had and exits
    rows = _assert_whole(out)
    assert not (out / "summary.json").exists()
    _manifest(out)
    score = _jsbnav("score", str(out))
    assert score.returncode == 0, score.stderr
    assert "killed or cut" in score.stderr and f"read {rows} whole rows" in score.stderr
    assert json.loads(score.stdout)["failures"]["episodes"] >= 0
    # The next run into the folder says what it found, and leaves nothing of it
    again = _jsbnav("run", str(write_scenario(MINIMAL)), "--out", str(out), "--quiet", "--no-plot")
    assert again.returncode == 0, again.stderr
    assert f"did not end cleanly (killed or cut: {rows} rows, no summary)" in again.stderr
    assert "its scratch (.reserve, jsbsim/scratch) removed; replaced by this run" in again.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert count_rows(out / "samples.csv") == 201
    _no_scratch(out)


def test_kill_9_of_the_helper_stops_the_run_at_once_with_one_line(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_rows(proc, out)
    os.kill(_helper_pid(proc.pid), signal.SIGKILL)
    _, err = proc.communicate(timeout=GRACE_S)
    assert proc.returncode == 1
    assert err.strip().splitlines() == [f"jsbnav: {out / 'samples.csv'}: the table writer ended before the run did: killed by SIGKILL"]
    rows = _assert_whole(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "killed by SIGKILL" in summary["error"]
    _assert_stopped_early(summary, rows)
    _no_scratch(out)


def test_kill_9_of_both_a_cut_table_and_log_are_read_and_their_cut_counted(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_rows(proc, out)
    helper = _helper_pid(proc.pid)  # in a session of its own (a terminal's Ctrl-C must not reach it)
    os.kill(helper, signal.SIGKILL)  # a power cut, as near as a test can come
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=GRACE_S)
    _wait_ended(helper)
    # A power cut leaves what the disk had: here, what the processes wrote, then a row and a
    # telemetry record cut short as a cut can leave them
    table, tlog = out / "samples.csv", out / "telemetry.tlog"
    rows = count_rows(table)
    with table.open("ab") as fh:
        fh.write(b"3600.0,12.5,12.")
    with tlog.open("r+b") as fh:
        fh.truncate(fh.seek(0, os.SEEK_END) - 7)
    assert cut_rows(table) == 1 and count_rows(table) == rows
    assert read_columns(table, ["time_s"])["time_s"].size == rows
    score = _jsbnav("score", str(out))
    assert score.returncode == 0, score.stderr
    assert "killed or cut" in score.stderr and f"read {rows} whole rows, dropped 1 cut short at the end" in score.stderr
    assert "telemetry.tlog: dropped its last record" in score.stderr


def _fsize_limit(limit_bytes: int):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return limit


def test_a_file_past_its_size_limit_stops_the_run_at_that_write(tmp_path):
    """RLIMIT_FSIZE (the kernel's EFBIG, as a full disk's ENOSPC): the write that fails stops the run."""
    out = tmp_path / "run"
    proc = _start(out, preexec_fn=_fsize_limit(3_000_000))
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == EXIT_WRITE_FAILED, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"jsbnav: {out}/") and line.endswith(": cannot write: File too large (EFBIG)"), line
    rows = _assert_whole(out)  # the block that did not fit was taken back: whole rows only
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "disk full" and "EFBIG" in summary["error"]
    _assert_stopped_early(summary, rows)
    _no_scratch(out)
    score = _jsbnav("score", str(out))
    assert score.returncode == 0 and "the run disk full" in score.stderr, score.stderr


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 1 MB file system of its own (needs the right to mount: root in the test's container)."""
    mount = tmp_path / "small"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)


def test_a_full_file_system_stops_the_run_with_its_summary_written(small_tmpfs):
    out = small_tmpfs / "run"
    proc = _start(out)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == EXIT_WRITE_FAILED, err
    (line,) = err.strip().splitlines()
    assert "cannot write: No space left on device (ENOSPC)" in line, line
    rows = _assert_whole(out)
    summary = json.loads((out / "summary.json").read_text())  # written in the room the run kept for it
    assert summary["status"] == "disk full" and "ENOSPC" in summary["error"]
    _assert_stopped_early(summary, rows)
    _no_scratch(out)
    assert not list(out.glob("*.tmp"))


def test_a_run_folder_that_vanishes_mid_run_stops_it_with_one_line(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_rows(proc, out)
    shutil.rmtree(out)
    _, err = proc.communicate(timeout=GRACE_S)
    assert proc.returncode == EXIT_WRITE_FAILED, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"jsbnav: {out}/") and "cannot write" in line, line


def test_a_run_folder_made_read_only_mid_run_is_one_line_and_the_write_exit_code(tmp_path, write_scenario):
    """The open table keeps its rows (a folder's mode does not reach a file already open); the
    first file the run then makes there, its summary, fails: one line, the write's exit code."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "run", str(write_scenario(MINIMAL.replace("20.0", "600.0", 1))),
                             "--out", str(out), "--quiet", "--no-plot", "--realtime", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)
    _STARTED.append(proc)
    _wait_for_rows(proc, out, 2_000)  # 200 s of 600: at 60x at most, 6.7 s of wall time are left to lock the folder
    # root writes through a folder's mode: the immutable attribute stops root too (ext4, the suite's /tmp)
    lock = ["chattr", "+i", str(out)] if os.geteuid() == 0 else ["chmod", "555", str(out)]
    made = subprocess.run(lock, capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot make the folder read-only: {made.stderr.strip()}")
    try:
        _, err = proc.communicate(timeout=600)
    finally:
        subprocess.run(["chattr", "-i", str(out)] if os.geteuid() == 0 else ["chmod", "755", str(out)], check=True)
    assert proc.returncode == EXIT_WRITE_FAILED, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"jsbnav: {out / 'summary.json'}: cannot write: "), line
    assert _assert_whole(out) == 6001  # every row of the flight: the table was open before


def _kill_mid_flight_then_read(proc: subprocess.Popen, out: Path, ready: str, autopilot_in: Path) -> None:
    """kill -9 of ``jsbnav ardupilot`` / ``jsbnav px4`` once the autopilot flies: the autopilot and
    the table's helper end with it, the folder reads as killed or cut, and ``score`` works on it."""
    lines = []
    for line in proc.stderr:  # until the autopilot flies with the run
        lines.append(line)
        if ready in line:
            break
    assert ready in "".join(lines), lines + [proc.communicate()[1]]
    _wait_for_rows(proc, out, 5_000)
    helper = _helper_pid(proc.pid)
    autopilot = [pid for pid, cwd in processes_working_in(out).items() if cwd.is_relative_to(autopilot_in)]
    assert autopilot, f"no autopilot process working in {autopilot_in}"
    proc.kill()
    proc.communicate(timeout=GRACE_S)
    _wait_ended(helper)
    for pid in autopilot:
        _wait_ended(pid)  # jsbnav's reaper stops the autopilot it started, however jsbnav ends
    rows = _assert_whole(out)
    assert not (out / "summary.json").exists() and json.loads((out / "manifest.json").read_text())["columns"]
    score = _jsbnav("score", str(out))
    assert score.returncode == 0, score.stderr
    assert "killed or cut" in score.stderr and f"read {rows} whole rows" in score.stderr


def test_kill_9_of_jsbnav_ardupilot_leaves_a_folder_score_reads(tmp_path, arduplane_binary):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "ardupilot", "--arduplane", str(arduplane_binary),
                             "--out", str(out), "--no-plot", "--quiet"], stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True)
    _STARTED.append(proc)
    _kill_mid_flight_then_read(proc, out, "ArduPilot connected", out / "arduplane")


def test_kill_9_of_jsbnav_px4_leaves_a_folder_score_reads(tmp_path, px4_binary):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsbnav", "px4", "--px4", str(px4_binary), "--out", str(out), "--quiet",
                             "--no-plot"], stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True, cwd=REPO)
    _STARTED.append(proc)
    _kill_mid_flight_then_read(proc, out, "PX4 armed", out / "px4")


CAMPAIGN = f"""
[scenario]
name = "durable"
seed = 40

[flight]
script = "{SCENARIOS / 'scripts' / 'c172x_cruise_box.xml'}"
duration_s = 300.0  # long enough to catch a worker mid-flight (polled every 50 ms)

[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.1]
[sns.ground_speed.failure]
mean_time_between_failures_s = 120.0
mean_time_to_recover_s = 15.0
jump_std_mps = 1.0

[sns.reference_speed]
tau_s = 5.0
[sns.reference_speed.variance]
std_mps = [0.05]
"""


def _descendants(pid: int) -> list[int]:
    """The processes under ``pid`` (children, theirs, ...), from /proc: only what this test started."""
    found, todo = [], [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            found += kids
            todo += kids
    return found


def _campaign_rows(out: Path) -> list[dict]:
    import csv

    with (out / "campaign.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_campaign_worker_killed_mid_flight_loses_that_flight_and_a_resumed_campaign_flies_it(tmp_path, write_scenario):
    scenario, out = write_scenario(CAMPAIGN), tmp_path / "campaign"
    argv = [sys.executable, "-m", "jsbnav", "campaign", str(scenario), "--runs", "4", "--workers", "2", "--monitors", "chi2",
            "--out", str(out), "--quiet"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)
    _STARTED.append(proc)
    deadline = time.monotonic() + 300
    worker = None
    while worker is None:  # a worker of this campaign in mid-flight: the parent of its flight's table helper
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        for pid in _descendants(proc.pid):
            try:
                if b"jsbnav.records.rowformat" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    worker = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                    break
            except OSError:
                continue
        time.sleep(0.05)
    assert worker in _descendants(proc.pid) and list((out / "journal").glob("running-*"))
    os.kill(worker, signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    assert "a worker died mid-flight: seed(s) " in err and "lost; the other flights go on" in err
    rows = _campaign_rows(out)
    assert sorted(int(r["seed"]) for r in rows) == [40, 41, 42, 43]  # the table is whole: every flight, one row each
    lost = [r for r in rows if r["status"] != "completed"]
    assert len(lost) == 1 and "its campaign worker died mid-flight" in lost[0]["status"]
    assert not list((out / "journal").glob("running-*")) and not list(out.glob("*.tmp"))
    # The same campaign again: the three flights done are read back, the lost one flown
    again = subprocess.run(argv[:-1], capture_output=True, text=True, env=ENV, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "resumed in" in again.stderr and "3 of 4 task(s) done before, not flown again" in again.stderr
    rows = _campaign_rows(out)
    assert sorted(int(r["seed"]) for r in rows) == [40, 41, 42, 43] and {r["status"] for r in rows} == {"completed"}


def test_a_run_folder_from_a_newer_jsbnav_is_refused_by_name(tmp_path, write_scenario):
    out = tmp_path / "run"
    made = _jsbnav("run", str(write_scenario(MINIMAL)), "--out", str(out), "--quiet", "--no-plot")
    assert made.returncode == 0, made.stderr
    for name in ("manifest.json", "summary.json"):
        data = json.loads((out / name).read_text())
        (out / name).write_text(json.dumps({**data, "format": 99, "jsbnav": "9.0"}))
    for command in (("score", str(out)), ("monitor", str(out), "--monitor", "chi2")):
        refused = _jsbnav(*command)
        lines = refused.stderr.strip().splitlines()
        assert refused.returncode == 1 and len(lines) == 1 and "Traceback" not in refused.stderr, refused.stderr
        assert ".json: a run folder of format 99 (jsbnav 9.0)" in lines[0] and "upgrade jsbnav to read it" in lines[0], lines[0]
