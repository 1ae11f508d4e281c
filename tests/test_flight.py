"""The JSBSim adapter against real JSBSim: sampling, units, lookup and clear failures."""

from __future__ import annotations

import math
import shutil

import jsbsim
import pytest

from jsbnav.errors import FlightError
from jsbnav.sim import aircraft as aircraft_mod
from jsbnav.sim.aircraft import find_aircraft
from jsbnav.sim.fdm import jsbsim_root
from jsbnav.sim.flight import Flight
from jsbnav.sim.script import resolve_script, script_aircraft
from jsbnav.units import FT_TO_M

from .helpers import CRUISE_SCRIPT


def fly(script, rate_hz=10.0, tmp_path=None, **kw):
    with Flight(script, rate_hz, output_dir=tmp_path / "jsbsim", **kw) as f:
        return f, list(f.samples())


def test_bundled_c1723_is_sampled_at_the_receiver_rate_to_its_end(tmp_path):
    f, samples = fly(resolve_script("scripts/c1723.xml"), 10.0, tmp_path)
    assert f.info.fdm_rate_hz == pytest.approx(120.0)
    assert f.info.steps_per_sample == 12
    # The script ends at 200 s: samples at 0, 0.1, ..., 200.0.
    assert len(samples) == f.expected_samples == 2001
    assert [s.time_s for s in samples[:3]] == [0.0, 0.1, 0.2]
    assert samples[-1].time_s == 200.0
    assert samples[-1].altitude_m > 300.0  # it took off and climbed


def test_truth_is_si_and_consistent_with_jsbsim(tmp_path):
    with Flight(CRUISE_SCRIPT, 10.0, output_dir=tmp_path, duration_s=30.0) as f:
        for s in f.samples():
            if s.time_s == 30.0:
                break
        fdm = f.fdm
        assert s.ground_speed_mps == fdm["velocities/vg-fps"] * FT_TO_M
        assert s.altitude_m == fdm["position/geod-alt-ft"] * FT_TO_M
        assert s.latitude_deg == fdm["position/lat-geod-deg"]
    # Ground speed is the horizontal NED speed, course its direction.
    assert s.ground_speed_mps == pytest.approx(math.hypot(s.v_north_mps, s.v_east_mps), rel=1e-9)
    course = math.degrees(math.atan2(s.v_east_mps, s.v_north_mps)) % 360.0
    assert s.course_deg == pytest.approx(course, abs=1e-6)
    assert 1150.0 < s.altitude_m < 1300.0  # reset01: 4000 ft
    assert 45.0 < s.ground_speed_mps < 65.0


def test_duration_stops_the_flight_early(tmp_path):
    f, samples = fly(CRUISE_SCRIPT, 5.0, tmp_path, duration_s=12.0)
    assert len(samples) == f.expected_samples == 61
    assert samples[-1].time_s == 12.0


@pytest.mark.parametrize("rate", [7.0, 11.0, 1000.0])
def test_a_period_that_is_not_whole_fdm_steps_is_an_error(tmp_path, rate):
    with pytest.raises(FlightError, match=r"whole number.*120 Hz"):
        Flight(CRUISE_SCRIPT, rate, output_dir=tmp_path)


def test_missing_script_names_where_it_looked(tmp_path):
    with pytest.raises(FlightError, match=r"'scripts/nope.xml' not found.*looked in"):
        resolve_script("scripts/nope.xml", tmp_path)


def test_missing_aircraft_names_the_aircraft_and_folders(tmp_path):
    script = tmp_path / "ghost.xml"
    script.write_text(CRUISE_SCRIPT.read_text().replace('aircraft="c172x"', 'aircraft="ghost"'))
    with pytest.raises(FlightError, match=r"aircraft 'ghost' not found.*aircraft_configs"):
        Flight(script, 10.0, output_dir=tmp_path)


def test_a_file_that_is_not_a_script_is_an_error(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<runscript><garbage")
    with pytest.raises(FlightError, match=r"bad.xml: not a readable JSBSim script"):
        Flight(bad, 10.0, output_dir=tmp_path)
    other = tmp_path / "other.xml"
    other.write_text("<fdm_config/>")
    with pytest.raises(FlightError, match=r"not a JSBSim script"):
        Flight(other, 10.0, output_dir=tmp_path)


def test_divergence_is_an_error_that_names_the_script_and_time(tmp_path):
    script = tmp_path / "diverge.xml"
    script.write_text(
        """<?xml version="1.0"?>
<runscript name="diverge">
  <use aircraft="c172x" initialize="reset01"/>
  <run start="0.0" end="20" dt="0.00833333333333333333">
    <event name="poison">
      <condition> simulation/sim-time-sec ge 5.0 </condition>
      <set name="atmosphere/wind-north-fps" value="1e308"/>
    </event>
  </run>
</runscript>
"""
    )
    got = []
    with pytest.raises(FlightError, match=r"diverge.xml: the JSBSim run diverged .* t = 5\.100 s"):
        with Flight(script, 10.0, output_dir=tmp_path) as f:
            for s in f.samples():
                got.append(s)
    assert len(got) == 51  # 0.0 .. 5.0 s were fine and were handed out


def test_project_aircraft_are_found_before_bundled_ones(tmp_path, monkeypatch):
    bundled = find_aircraft("c172x")
    assert bundled == jsbsim_root() / "aircraft"
    shutil.copytree(bundled / "c172x", tmp_path / "c172x")
    monkeypatch.setattr(aircraft_mod, "PROJECT_AIRCRAFT_DIR", tmp_path)
    assert find_aircraft("c172x") == tmp_path
    assert script_aircraft(CRUISE_SCRIPT) == "c172x"


def test_jsbsim_output_is_off_by_default_and_on_when_asked(tmp_path):
    fly(CRUISE_SCRIPT, 10.0, tmp_path, duration_s=2.0)
    assert not (tmp_path / "jsbsim").exists()
    out = tmp_path / "with"
    with Flight(CRUISE_SCRIPT, 10.0, output_dir=out, duration_s=2.0, jsbsim_output=True) as f:
        list(f.samples())
    assert (out / "JSBout172B.csv").stat().st_size > 0


def test_the_logger_is_given_back(tmp_path):
    before = jsbsim.get_logger()
    fly(CRUISE_SCRIPT, 10.0, tmp_path, duration_s=1.0)
    assert type(jsbsim.get_logger()) is type(before)


def test_the_public_names_of_jsbnav_sim_are_each_modules_own():
    """sim/__init__.py lists every module of the package and, for each, exactly its __all__; each
    name loads from the package as the object its module defines."""
    import importlib
    from pathlib import Path

    import jsbnav.sim as sim

    modules = sorted(p.stem for p in Path(sim.__file__).parent.glob("*.py") if p.stem != "__init__")
    assert sorted(sim.EXPORTS) == modules
    for module, names in sim.EXPORTS.items():
        defined = importlib.import_module(f"jsbnav.sim.{module}")
        assert tuple(defined.__all__) == names, module
        assert all(getattr(sim, name) is getattr(defined, name) for name in names)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        sim.no_such_name
