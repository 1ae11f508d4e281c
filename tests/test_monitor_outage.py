"""The offline monitors on a run whose receiver lost its fix (scenarios/receiver_outage.toml with a
reference speed and a ground-speed jump that starts during the outage): rows without a fix are
no measurement, stepped through as samples lost on a link, never an alarm; a table whose missing
values are empty fields reads and monitors the same."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jsbnav.cli import main
from jsbnav.monitors.detectors import MonitorSpec, make_monitor
from jsbnav.monitors.monitoring import load_run, monitor_run
from jsbnav.runner import run_scenario
from jsbnav.scenario import load_scenario

from .helpers import SCENARIOS

OUTAGE_S, FIX_AGAIN_S = 120.0, 158.0  # the outage [120, 150) s and 8 s to fix
JUMP_START_S, JUMP_END_S = 130.0, 175.0  # +3 m/s: starts without a fix, seen only when it returns

EXTRA = f"""
[[sns.ground_speed.scheduled_failure]]
start_s = {JUMP_START_S}
end_s = {JUMP_END_S}
jump_mps = 3.0

[sns.reference_speed]
tau_s = 5.0
[sns.reference_speed.variance]
std_mps = [0.05]
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("outage_monitor")
    text = (SCENARIOS / "receiver_outage.toml").read_text().replace('script = "scripts/', f'script = "{SCENARIOS}/scripts/')
    text = text.replace("[receiver]", EXTRA + "\n[receiver]", 1)
    (d / "outage.toml").write_text(text)
    return run_scenario(load_scenario(d / "outage.toml"), d / "run", plot=False)


@pytest.mark.parametrize("kind", ["chi2", "cusum", "imm"])
def test_no_alarm_without_a_fix_and_the_jump_is_caught_when_it_returns(run, kind):
    folder = load_run(run.run_dir)
    c = folder.columns
    spec = MonitorSpec(kind, threshold={"chi2": None, "cusum": 6.0, "imm": 0.9}[kind])
    # the scenario's failures are scheduled: the model-matched detector is given a failure model
    design = {"mtbf_s": 600.0, "mttr_s": 30.0, "jump_std_mps": 2.0} if kind == "imm" else {}
    alarms, stat, model = monitor_run(folder, spec, **design)
    t, state = np.asarray(c["time_s"]), np.asarray(c["receiver_state"])
    lost = state == 2
    assert lost.sum() == round((FIX_AGAIN_S - OUTAGE_S) * 10)
    assert np.all(np.isnan(stat[lost])) and not np.any(np.isnan(stat[~lost]))
    assert not any(OUTAGE_S <= a < FIX_AGAIN_S for a in alarms)
    # the jump began at 130 s in the model's column, but the receiver said nothing until 158 s
    assert [a for a in alarms if FIX_AGAIN_S <= a < JUMP_END_S][0] < FIX_AGAIN_S + 5.0
    # exactly a monitor that stepped through the lost samples, as the live one does on a link
    online = make_monitor(spec, model)
    for k in range(len(t)):
        if lost[k]:
            online.skip()
        else:
            online.update(t[k], c["measured_ground_speed_mps"][k], c["measured_reference_speed_mps"][k])
    assert online.alarms == alarms


def test_a_table_with_empty_measured_values_reads_and_monitors_the_same(run, tmp_path, capsys):
    lines = (run.run_dir / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    gs, state = header.index("measured_ground_speed_mps"), header.index("receiver_state")
    edited = [lines[0]]
    for line in lines[1:]:
        fields = line.split(",")
        if fields[state] == "2":
            fields[gs] = ""  # a receiver that reported nothing: no value at all
        edited.append(",".join(fields))
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "samples.csv").write_text("\n".join(edited) + "\n")
    (copy / "summary.json").write_text((run.run_dir / "summary.json").read_text())
    folder = load_run(copy)
    assert sum(math.isnan(v) for v in folder.columns["measured_ground_speed_mps"]) == 380
    assert main(["monitor", str(copy), "--monitor", "cusum", "--threshold", "6"]) == 0
    from_copy = json.loads(capsys.readouterr().out)
    assert main(["monitor", str(run.run_dir), "--monitor", "cusum", "--threshold", "6"]) == 0
    assert json.loads(capsys.readouterr().out) == from_copy
    assert (copy / "alarms-cusum.csv").read_text() == (run.run_dir / "alarms-cusum.csv").read_text()
    # a value that is there but not finite is still refused, in one line
    first = edited[1].split(",")
    first[gs] = "inf"
    (copy / "samples.csv").write_text("\n".join([edited[0], ",".join(first), *edited[2:]]) + "\n")
    assert main(["monitor", str(copy), "--monitor", "cusum"]) == 1
    assert "measured_ground_speed_mps must be finite or empty, got inf on data row 1" in capsys.readouterr().err
