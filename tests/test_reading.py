"""The samples table read in numpy blocks gives what the old reader (a Python object per field) gave,
to the bit, and ``jsbnav score`` / ``jsbnav monitor`` give the same figures and alarm tables as they
did with the old reader's columns."""

from __future__ import annotations

import json
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest

from jsbnav.cli import main
from jsbnav.monitors.detectors import MonitorSpec
from jsbnav.monitors.monitoring import RunFolder, load_run, monitor_run, write_alarms
from jsbnav.monitors.score import read_alarm_csv, score
from jsbnav.records import reading
from jsbnav.records.rowformat import INTEGER_SUFFIXES
from jsbnav.records.table import read_samples
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

from .helpers import CRUISE_SCRIPT, SCENARIOS

# Everything a table can hold: a reference speed and random failures (a monitor to score), a
# receiver with events (receiver_state, fix_type, satellites), position channels with a glitch.
EVERYTHING = f"""
[flight]
script = "{CRUISE_SCRIPT}"
duration_s = 400.0

[sns.ground_speed]
tau_s = 20.0
[sns.ground_speed.variance]
std_mps = [0.1, 0.4]
mean_dwell_s = [120.0, 20.0]
[sns.ground_speed.failure]
mean_time_between_failures_s = 60.0
mean_time_to_recover_s = 10.0
jump_std_mps = 2.0

[sns.reference_speed]
tau_s = 5.0
[sns.reference_speed.variance]
std_mps = [0.05]

[sns.north_position]
tau_s = 60.0
[sns.north_position.variance]
std_m = [1.5]
[[sns.north_position.scheduled_failure]]
start_s = 100.0
end_s = 120.0
jump_m = 30.0

[[receiver.event]]
kind = "outage"
start_s = 200.0
end_s = 230.0
time_to_fix_s = 5.0
"""


def old_read_samples(path: Path) -> dict[str, list[float]]:
    """The reader every reader of the table used before the numpy one, verbatim: the reference."""
    with Path(path).open(encoding="ascii") as fh:
        header = fh.readline().rstrip("\n").split(",")
        columns: dict[str, list[float]] = {name: [] for name in header}
        integer = [name.endswith(INTEGER_SUFFIXES) for name in header]
        for line in fh:
            for name, is_int, text in zip(header, integer, line.rstrip("\n").split(",")):
                columns[name].append(int(text) if is_int else float(text) if text else math.nan)
    return columns


def same_bits(a: list, b: list) -> bool:
    """The same values of the same Python types, floats to the bit (NaN included, -0.0 told from 0.0)."""
    return len(a) == len(b) and all(type(x) is type(y) and (struct.pack("<d", x) == struct.pack("<d", y) if isinstance(x, float) else x == y)
                                    for x, y in zip(a, b))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("reading")
    (d / "everything.toml").write_text(EVERYTHING)
    return {"everything": run_scenario(load_scenario(d / "everything.toml"), d / "everything", plot=False),
            "two_receivers": run_scenario(load_scenario(SCENARIOS / "two_receivers.toml"), d / "two", plot=False)}


@pytest.mark.parametrize("name", ["everything", "two_receivers"])
def test_a_real_table_reads_as_the_old_reader_read_it_to_the_bit(runs, name):
    path = runs[name].samples_path
    old = old_read_samples(path)
    assert len(old["time_s"]) == runs[name].summary["ground_truth"]["samples"] > 1000
    assert any(any(old[c]) for c in old if c.endswith("failure_indicator"))
    assert "receiver_state" in old if name == "everything" else "gps2_failure_indicator" in old
    lists = read_samples(path)
    assert list(lists) == list(old)
    for column in old:
        assert same_bits(lists[column], old[column]), column
    arrays = reading.read_columns(path)
    for column in old:
        assert arrays[column].dtype == (np.int64 if column.endswith(INTEGER_SUFFIXES) else np.float64), column
        assert same_bits(arrays[column].tolist(), old[column]), column
    # the columns asked for, in the order asked, whatever the blocks' size
    some = reading.read_columns(path, ["variance_state", "time_s", "no_such_column"])
    assert list(some) == ["variance_state", "time_s"]
    small = {}
    for first, block in reading.iter_blocks(path, ["time_s", "measured_ground_speed_mps"], block_bytes=999):
        assert first == sum(len(v) for v in small.get("time_s", []))
        for column, values in block.items():
            small.setdefault(column, []).append(values)
    for column, parts in small.items():
        assert same_bits(np.concatenate(parts).tolist(), old[column]), column


def test_doubles_written_with_repr_read_back_to_the_same_doubles(tmp_path):
    rng = random.Random(25)
    values = [v for v in (struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(30_000)) if math.isfinite(v)]
    values += [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1 / 3, 1e23, 9007199254740993.0]
    values += [rng.uniform(-100.0, 100.0) for _ in range(30_000)]
    rows = [f"{v!r},{k % 3},{-v!r}\n" for k, v in enumerate(values)]
    path = tmp_path / "samples.csv"
    path.write_text("time_s,variance_state,other_m\n" + "".join(rows))
    for block_bytes in (reading.BLOCK_BYTES, 4096):
        got = {}
        for _, block in reading.iter_blocks(path, block_bytes=block_bytes):
            for column, v in block.items():
                got.setdefault(column, []).append(v)
        assert same_bits(np.concatenate(got["time_s"]).tolist(), values)
        assert same_bits(np.concatenate(got["other_m"]).tolist(), [-v for v in values])
        assert np.concatenate(got["variance_state"]).tolist() == [k % 3 for k in range(len(values))]
    assert reading.count_rows(path) == len(values)
    assert reading.last_row_time_s(path) == values[-1]


def test_empty_and_unreadable_fields(tmp_path):
    path = tmp_path / "samples.csv"
    path.write_text("time_s,x_m,failure_indicator\n0.0,,1\n,2.5,0\n0.2,,0\n")
    c = reading.read_columns(path)
    assert np.isnan(c["x_m"][[0, 2]]).all() and c["x_m"][1] == 2.5 and np.isnan(c["time_s"][1])
    assert read_samples(path)["failure_indicator"] == [1, 0, 0]
    for text, message in (("0.0,1,\n", "data row 2: failure_indicator must be an integer, got ''"),
                          ("0.0,1,1.5\n", "data row 2: failure_indicator must be an integer, got '1.5'"),
                          ("0.0,abc,1\n", "data row 2: x_m must be a number, got 'abc'"),
                          ("0.0,1\n", "data row 2 has 2 fields, the header 3")):
        path.write_text("time_s,x_m,failure_indicator\n0.0,1.0,0\n" + text)
        with pytest.raises(ValueError, match="^" + message.replace("(", r"\(")):
            reading.read_columns(path)
    path.write_text("time_s,x_m,failure_indicator\n")
    assert reading.read_columns(path)["time_s"].shape == (0,) and reading.last_row_time_s(path) is None


def old_run_folder(run_dir: Path) -> RunFolder:
    """The run folder as the old load_run gave it: every column, as Python lists."""
    new = load_run(run_dir, ["time_s"])
    return RunFolder(new.path, new.summary, old_read_samples(run_dir / "samples.csv"), new.sample_period_s, new.start_unix_s)


@pytest.mark.parametrize("kind", ["chi2", "cusum", "imm"])
def test_monitor_and_score_give_the_figures_and_alarm_tables_they_gave_with_the_old_reader(runs, kind, tmp_path, capsys):
    run_dir = runs["everything"].run_dir
    old = old_run_folder(run_dir)
    spec = MonitorSpec(kind)
    alarms, stat, model = monitor_run(old, spec)
    assert alarms, "a monitor that raises no alarm proves little"
    write_alarms(tmp_path / "old.csv", kind, alarms)
    c = old.columns
    old_monitor = score(c["time_s"], c["failure_indicator"], c["variance_state"], alarms, old.sample_period_s,
                        in_alarm=stat > spec.statistic_threshold(model.sample_period_s))
    assert main(["monitor", str(run_dir), "--monitor", kind, "--alarms-out", str(tmp_path / "new.csv")]) == 0
    assert capsys.readouterr().out == json.dumps(old_monitor, indent=2) + "\n"
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    old_score = score(c["time_s"], c["failure_indicator"], c["variance_state"], read_alarm_csv(tmp_path / "old.csv"), old.sample_period_s,
                      1.0, 2.0)
    assert main(["score", str(run_dir), "--alarms", str(tmp_path / "new.csv"), "--grace", "1", "--settle", "2"]) == 0
    assert capsys.readouterr().out == json.dumps(old_score, indent=2) + "\n"


def test_a_run_folder_is_checked_across_the_blocks_it_is_read_in(runs, tmp_path, monkeypatch):
    """Times must increase from one block to the next too, and the row named is the table's."""
    from jsbnav.errors import JsbnavError

    source = runs["everything"].run_dir
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "summary.json").write_bytes((source / "summary.json").read_bytes())
    lines = (source / "samples.csv").read_text().splitlines(keepends=True)
    lines[3001] = lines[3000]  # data row 3001 repeats data row 3000
    (copy / "samples.csv").write_text("".join(lines))
    monkeypatch.setattr(reading, "BLOCK_BYTES", 4096)  # a few hundred blocks: row 3000 ends one of them or not, the row is named
    with pytest.raises(JsbnavError, match=r"time_s must increase, got (\S+) after \1 on data row 3001$"):
        load_run(copy, ["time_s"])
