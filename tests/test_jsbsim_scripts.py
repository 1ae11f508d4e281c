"""JSBSim's own flight scripts, as a user would fly them with jsbnav (issue 14, item 2)."""

from __future__ import annotations

import json
import math

import pytest

from jsbnav.cli import main
from jsbnav.errors import FlightError
from jsbnav.records.table import read_samples
from jsbnav.sim.fdm import jsbsim_root
from jsbnav.sim.flight import Flight

SCRIPTS = sorted(p for p in (jsbsim_root() / "scripts").glob("*.xml") if "<runscript" in p.read_text(errors="replace"))


def _scenario(tmp_path, script, extra: str = "") -> str:
    path = tmp_path / f"{script.stem}.toml"
    path.write_text(f'[flight]\nscript = "{script}"\n{extra}\n[sns.ground_speed]\ntau_s = 20.0\n\n'
                    '[sns.ground_speed.variance]\nstd_mps = [0.1]\n', encoding="utf-8")
    return str(path)


def test_every_bundled_jsbsim_flight_script_validates(tmp_path, capsys):
    assert len(SCRIPTS) >= 50  # jsbsim 1.3.3 ships 58
    assert main(["validate", *(_scenario(tmp_path, s) for s in SCRIPTS)]) == 0, capsys.readouterr().err
    assert capsys.readouterr().out.count("ok: ") == len(SCRIPTS)


def test_a_dt_written_0_008333_is_flown_as_12_steps_on_jsbsims_clock(tmp_path, capsys):
    script = jsbsim_root() / "scripts" / "c1721.xml"
    assert 'dt="0.008333"' in script.read_text()
    path = _scenario(tmp_path, script, "duration_s = 3.0\nreceiver_rate_hz = 10.0\n")
    assert main(["run", path, "--out", str(tmp_path / "run"), "--no-plot", "--quiet"]) == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    period = 12 * 0.008333  # what JSBSim flies between two samples
    flight = summary["flight"]
    assert flight["fdm_steps_per_sample"] == 12 and flight["receiver_rate_hz_requested"] == 10.0
    assert flight["receiver_period_s"] == pytest.approx(period, rel=1e-14)
    gs = summary["scenario"]["sns"]["ground_speed"]
    assert gs["sample_period_s"] == pytest.approx(period, rel=1e-14)
    assert gs["f"] == pytest.approx(math.exp(-period / 20.0), rel=1e-14)  # f = exp(-dt / tau) with the dt flown (4)
    times = read_samples(tmp_path / "run" / "samples.csv")["time_s"]
    assert len(times) == 31  # floor(3.0 / 0.099996) + 1
    assert all(abs(t - k * period) < 1e-12 for k, t in enumerate(times))
    with Flight(script, 10.0, output_dir=tmp_path / "f", duration_s=1.0) as f:  # each sample at JSBSim's own time
        assert f.info.requested_rate_hz == 10.0
        assert all(abs(truth.time_s - f.time_s) < 1e-9 for truth in f.samples())


def test_a_period_far_from_whole_steps_is_refused_naming_the_nearest_rates(tmp_path, capsys):
    script = jsbsim_root() / "scripts" / "ah1s_flight_test.xml"  # dt 0.0075: 0.1 s is 13.33 steps
    assert main(["validate", _scenario(tmp_path, script, "receiver_rate_hz = 10.0\n")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "13.3333 FDM steps" in err and "10.2564 Hz (13 steps) or 9.52381 Hz (14 steps)" in err
    with pytest.raises(FlightError, match="whole number"):
        Flight(script, 10.0, output_dir=tmp_path / "f")


def test_a_message_at_the_requested_rate_fits_a_receiver_flown_a_hair_slower(tmp_path):
    from jsbnav.scenario import load_scenario

    script = jsbsim_root() / "scripts" / "Short_S23_1.xml"  # dt 0.0010416667 > 1/960: 10 Hz is flown at 9.9999997 Hz
    s = load_scenario(_scenario(tmp_path, script, "receiver_rate_hz = 10.0\n"))
    assert s.flight.receiver_rate_hz < 10.0 and s.flight.requested_rate_hz == 10.0
    rates = s.with_mavlink(rates=[("GPS_RAW_INT", 10.0)]).mavlink.rates(s.flight.receiver_rate_hz)
    assert rates["GPS_RAW_INT"] == s.flight.receiver_rate_hz
