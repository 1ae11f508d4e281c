"""The three monitors compared at an equal false-alarm rate on a fixed-seed Monte Carlo.

scenarios/monitor_comparison.toml, 400 flights of 600 s without JSBSim (66.7 flight hours, 128
failures; seeds 1000..1399), alarms at a recovery excused (settle 2 s). Each monitor at its most
sensitive swept threshold with at most 0.5 false alarms per flight hour. Measured (and written to
README.md, "Monitors"):

    monitor  false alarms/h  detected       mean delay (std)
    imm      0.43            63/128 0.492   0.046 s (0.37 s)
    chi2     0.37            56/128 0.438   0.98 s  (7.1 s)
    cusum    0.39            26/128 0.203   1.98 s  (9.9 s)

What that supports, and all this test asserts: the model-matched detector finds more failures
than the CUSUM (by five standard errors), no fewer than the chi-square test (it finds 7 more, which
is one standard error: not a significant lead), and finds them at the onset (mean delay within a
second, three standard errors included). The baselines' mean delays are dominated by a few late
detections inside long failures; their difference from the model-matched detector's is within
about one standard error, so nothing is asserted about which is faster. The failures no monitor
finds are the small jumps: the nominal filter's innovation has a std of 0.014 m/s, and N(0, 0.1^2)
jumps are below four of those (0.056 m/s) 42% of the time.
"""

from __future__ import annotations

import math

import pytest

from jsbnav.campaigns.campaign import CampaignConfig, run_campaign
from jsbnav.monitors.detectors import MonitorSpec

from .helpers import SCENARIOS

pytestmark = pytest.mark.slow  # every test reads the comparison campaign


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    config = CampaignConfig(SCENARIOS / "monitor_comparison.toml", runs=400, model_only=True, settle_s=2.0, far_per_hour=0.5,
                            monitors=(MonitorSpec("chi2"), MonitorSpec("cusum"), MonitorSpec("imm")))
    summary, _, _ = run_campaign(config, tmp_path_factory.mktemp("comparison"), workers=2, quiet=True)
    (point,) = summary["points"]
    return point


def test_the_monitors_at_an_equal_false_alarm_rate(comparison):
    m = comparison["monitors"]
    at = {k: m[k]["at_false_alarm_rate"] for k in ("imm", "chi2", "cusum")}
    n = m["imm"]["episodes"]
    assert n == m["chi2"]["episodes"] == m["cusum"]["episodes"] >= 100
    report = ", ".join(f"{k}: Pd {a['detection_probability']:.3f} at {a['false_alarms_per_flight_hour']:.2f} FA/h, "
                       f"delay {a['delay_mean_s']:.3f} s" for k, a in at.items())
    # Equal false-alarm rates: every operating point at most 0.5 per hour, and none far below it.
    assert all(0.25 <= a["false_alarms_per_flight_hour"] <= 0.5 for a in at.values()), report

    def se(p: float) -> float:
        return math.sqrt(p * (1 - p) / n)

    p = {k: a["detection_probability"] for k, a in at.items()}
    assert p["imm"] - p["cusum"] > 3 * math.hypot(se(p["imm"]), se(p["cusum"])), report
    assert p["imm"] >= p["chi2"] - 2 * math.hypot(se(p["imm"]), se(p["chi2"])), report
    imm = at["imm"]
    assert imm["delay_mean_s"] + 3 * imm["delay_std_s"] / math.sqrt(imm["detected"]) < 1.0, report


def test_the_default_thresholds_are_conservative(comparison):
    # Each monitor's default (chi2: 1e-6 per sample; cusum: h = 12; imm: P = 0.99) stays well under
    # the comparison's 0.5 false alarms per hour, and so detects fewer failures than there.
    for kind, m in comparison["monitors"].items():
        assert m["false_alarms_per_flight_hour"] <= 0.1, kind
        assert m["detected"] <= m["at_false_alarm_rate"]["detected"], kind
