"""The run's picture: true and measured ground speed with the failures shaded, the variance state below."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

__all__ = ["plot_run", "failure_intervals"]


def failure_intervals(time_s: Sequence[float], failure: Sequence[int], sample_period_s: float) -> list[tuple[float, float]]:
    """[start, end) of each stretch with lambda = 1; a stretch covers its samples' periods."""
    intervals = []
    start = None
    for t, lam in zip(time_s, failure):
        if lam and start is None:
            start = t
        elif not lam and start is not None:
            intervals.append((start, t))
            start = None
    if start is not None:
        intervals.append((start, time_s[-1] + sample_period_s))
    return intervals


def plot_run(path: Path, title: str, time_s, true_mps, measured_mps, failure, state, variance_states, sample_period_s: float,
             receiver_state=None) -> None:
    """Draw the run; on data matplotlib cannot draw it raises (ValueError, OverflowError...) quietly.
    ``receiver_state`` (a receiver with events): its outages and degraded spells are shaded too."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow chatter on extreme data; the caller reports failures
        _plot(path, title, time_s, true_mps, measured_mps, failure, state, variance_states, sample_period_s, receiver_state)


def _plot(path: Path, title: str, time_s, true_mps, measured_mps, failure, state, variance_states, sample_period_s: float,
          receiver_state=None) -> None:
    import matplotlib

    matplotlib.use("Agg")  # files only; never a window
    import matplotlib.pyplot as plt

    fig, (ax_w, ax_s) = plt.subplots(
        2, 1, sharex=True, figsize=(11, 6.5), gridspec_kw={"height_ratios": [3, 1]}, constrained_layout=True
    )
    try:
        for i, (a, b) in enumerate(failure_intervals(time_s, failure, sample_period_s)):
            for ax in (ax_w, ax_s):
                ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0, label="failure (λ = 1)" if (i == 0 and ax is ax_w) else None)
        if receiver_state is not None:
            for value, color, label in ((2, "tab:gray", "no fix (outage)"), (1, "tab:orange", "degraded fix")):
                spans = failure_intervals(time_s, [int(s == value) for s in receiver_state], sample_period_s)
                for i, (a, b) in enumerate(spans):
                    ax_w.axvspan(a, b, color=color, alpha=0.25, lw=0, hatch="//", label=label if i == 0 else None)
        ax_w.plot(time_s, measured_mps, color="tab:blue", lw=0.7, label="measured W_m (SNS)")
        ax_w.plot(time_s, true_mps, color="black", lw=1.2, label="true W (JSBSim)")
        ax_w.set_ylabel("ground speed (m/s)")
        ax_w.set_title(title)
        ax_w.grid(alpha=0.3)
        ax_w.legend(loc="best", fontsize=8)
        ax_s.step(time_s, state, where="post", color="tab:purple", lw=1.0)
        ax_s.set_yticks(range(len(variance_states)))
        ax_s.set_yticklabels([f"{i}: σ={math.sqrt(v):.3g}" for i, v in enumerate(variance_states)], fontsize=8)
        ax_s.set_ylim(-0.5, len(variance_states) - 0.5)
        ax_s.set_ylabel("variance state")
        ax_s.set_xlabel("time (s)")
        ax_s.grid(alpha=0.3)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
