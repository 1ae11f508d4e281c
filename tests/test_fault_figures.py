"""benchmarks/fault_figures.py's spoofing figure: campaigns of one autopilot pool per rate, the share
noticed carries the monitors' Clopper-Pearson interval, and the threshold is the rate at or below
which no flight noticed. On aggregate.json files written here (no SITL flight)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

from jsbnav.monitors.integrity import clopper_pearson

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def figures():
    spec = importlib.util.spec_from_file_location("fault_figures", REPO / "benchmarks" / "fault_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _drag(windows, noticed_in_window, noticed=None, onset_to_alarm_s=None, error_at_end_m=30.0, shift_m=20.0):
    noticed = noticed_in_window if noticed is None else noticed
    return {"windows": windows, "noticed": noticed, "noticed_in_window": noticed_in_window,
            "noticed_by": ["velocity"] if noticed else [], "onset_to_alarm_s_mean": onset_to_alarm_s,
            "estimate_error_at_alarm_m_mean": 1.0 if noticed else None, "estimate_error_at_end_m_mean": error_at_end_m,
            "fix_offset_at_end_m_mean": error_at_end_m, "cross_track_shift_max_m_max": shift_m}


def _campaign(folder: Path, autopilot: str, points: list[tuple[float, float, list[int], dict]]) -> Path:
    folder.mkdir()
    (folder / "aggregate.json").write_text(json.dumps({"autopilot": autopilot, "points": [
        {"point": {"receiver.spoofing.0.speed_mps": rate, "receiver.spoofing.0.bearing_deg": bearing},
         "seeds": seeds, "drag": drag} for rate, bearing, seeds, drag in points]}))
    return folder


@pytest.fixture()
def two_campaigns(tmp_path):
    coarse = _campaign(tmp_path / "a", "ardupilot", [
        (0.5, 90, [1], _drag(1, 0, noticed=1, error_at_end_m=30.0, shift_m=33.0)),  # noticed only when the attack ended
        (3.0, 90, [1], _drag(1, 0, error_at_end_m=180.0, shift_m=150.0)),
        (5.0, 90, [1], _drag(1, 1, onset_to_alarm_s=0.3, error_at_end_m=300.0)),
        (5.0, 0, [1], _drag(1, 1, onset_to_alarm_s=0.5)),
    ])
    finer = _campaign(tmp_path / "b", "ardupilot", [
        (3.0, 90, [2, 3], _drag(2, 0, error_at_end_m=186.0, shift_m=160.0)),
        (4.0, 90, [2, 3], _drag(2, 1, noticed=2, onset_to_alarm_s=0.4)),  # one in the window, one after it
        (5.0, 90, [2, 3], _drag(2, 2, onset_to_alarm_s=0.6, error_at_end_m=303.0)),
    ])
    other = _campaign(tmp_path / "c", "px4", [(3.0, 90, [1], _drag(1, 1, onset_to_alarm_s=0.2))])
    return [coarse, finer, other]


def test_campaigns_of_one_autopilot_pool_per_rate_and_bearing(figures, two_campaigns):
    series = figures.spoofing_series(two_campaigns)
    assert sorted(series, key=str) == sorted([("ardupilot", 0.0), ("ardupilot", 90.0), ("px4", 90.0)], key=str)
    across = {r["rate_mps"]: r for r in series[("ardupilot", 90.0)]}
    assert list(across) == [0.5, 3.0, 4.0, 5.0]
    three = across[3.0]
    assert (three["windows"], three["noticed_in_window"], three["seeds"]) == (3, 0, [1, 2, 3])
    assert three["error_at_end_m"] == pytest.approx((180.0 + 2 * 186.0) / 3)  # weighted by the flights
    assert three["shift_m"] == 160.0  # the largest
    assert three["interval"] == clopper_pearson(0, 3)
    five = across[5.0]
    assert five["noticed"] == 1.0 and five["interval"] == clopper_pearson(3, 3)
    assert five["onset_to_alarm_s"] == pytest.approx((0.3 + 2 * 0.6) / 3)
    assert across[0.5]["noticed"] == 0.0 and across[0.5]["noticed_after_window"] == 1
    # 4 m/s: one alarm inside the window, one after it: the campaign's mean mixes them, so no time is given
    assert across[4.0]["noticed"] == 0.5 and across[4.0]["onset_to_alarm_s"] is None
    assert series[("px4", 90.0)][0]["noticed"] == 1.0  # another autopilot's campaign is its own series


def test_the_threshold_is_the_rate_at_or_below_which_no_flight_noticed(figures, two_campaigns):
    rows = figures.spoofing_series(two_campaigns)[("ardupilot", 90.0)]
    th = figures.threshold(rows)
    assert (th["quiet_mps"], th["first_noticed_mps"], th["first_noticed_share"]) == (3.0, 4.0, 0.5)
    assert th["flights_at_or_below"] == 4 and th["flights_at_quiet"] == 3
    assert th["interval_at_or_below"] == clopper_pearson(0, 4)
    assert th["error_at_end_at_quiet_m"] == pytest.approx(184.0) and th["shift_at_quiet_m"] == 160.0
    noticed_slowest = figures.threshold(figures.spoofing_series(two_campaigns)[("px4", 90.0)])
    assert noticed_slowest["quiet_mps"] is None and noticed_slowest["interval_at_or_below"] is None
    line = figures._threshold_line("ardupilot", 90.0, th)
    assert "never noticed at or below 3 m/s (0 of 4 flights" in line and "noticed from 4 m/s" in line


def test_the_figure_is_written_with_its_thresholds(figures, two_campaigns, tmp_path, capsys):
    out = tmp_path / "spoofing.png"
    assert figures.main(["spoofing", *map(str, two_campaigns), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "ArduPlane EKF3, pull-off toward 90 deg: never noticed at or below 3 m/s" in printed
    assert "3 m/s: noticed in 0 of 3 (seeds 1,2,3; 95 % CI [0, " + f"{clopper_pearson(0, 3)[1]:.2g}]" in printed
    assert not math.isnan(figures.spoofing_series(two_campaigns)[("ardupilot", 0.0)][0]["noticed"])


def test_the_test_ratio_crossing_is_interpolated_between_the_rates_flown(figures, two_campaigns):
    assert figures.ratio_crossing([3.0, 4.0, 5.0], [0.7, 0.9, 1.1]) == pytest.approx(4.5)
    assert figures.ratio_crossing([4.0, 5.0], [0.9, 1.0]) == pytest.approx(5.0)  # at 1 it rejects
    assert figures.ratio_crossing([1.0, 2.0], [0.2, 0.4]) is None  # never reached
    assert figures.ratio_crossing([1.0, 2.0], [1.2, 1.4]) is None  # reached at the slowest: no bound below
    assert figures.velocity_ratio_peaks(two_campaigns) == {}  # no kept run folder: nothing to read
