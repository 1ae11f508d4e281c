"""The figures of docs/faults.md and docs/campaigns.md ("Faults on the real autopilots"), from campaigns flown with
``jsbnav campaign --autopilot`` (their ``aggregate.json`` and kept run folders, ``--keep-runs``).

    python benchmarks/fault_figures.py spoofing runs/spoof-ekf3-a runs/spoof-ekf3-b runs/spoof-ekf2-a runs/spoof-ekf2-b --out docs/spoofing-ekf3-ekf2.png
    python benchmarks/fault_figures.py jamming runs/jam-ekf3 runs/jam-ekf2 --out docs/jamming-ekf3-ekf2.png

**spoofing**: per autopilot and pull-off bearing (a grid key ending ``bearing_deg``, if any) against
the pull-off rate (the grid key ending ``speed_mps`` or ``jump_mps``): the share of fault windows
the autopilot noticed inside the window (any rule of jsbnav.monitors.autopilot) with its 95 %
Clopper-Pearson interval (jsbnav.monitors.integrity.clopper_pearson), the time from the onset to
that alarm, and how far it was dragged: its own position error at the window's end and how far the
true aircraft moved off its mission track in the window, from where it flew before the onset
(``cross_track_shift_max_m``, jsbnav.monitors.drag). Several campaigns of one autopilot pool per
rate (a finer grid where the threshold lies, more seeds: give each its own ``--seed``). It prints,
and writes under the figure, per autopilot and bearing the largest rate at or below which it never
noticed, with the flights behind it, and how far it was dragged there.

**jamming**: one flight per autopilot (its campaign's first kept run folder): J/S and jsbnav's
receiver's fix type over time, each autopilot's position error over time with its first alarm per
rule marked, and the fix type its own GPS driver reported (GPS_RAW_INT). It prints when each rule
first fired and the autopilot's position error then.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from jsbnav.monitors.autopilot import REJECT_RATIO, _held, read_autopilot_telemetry
from jsbnav.monitors.drag import estimate_error_m, read_drag_columns, score_drag
from jsbnav.monitors.integrity import clopper_pearson
from jsbnav.monitors.monitoring import load_run

COLORS = {"ardupilot": "tab:blue", "px4": "tab:red"}
NAMES = {"ardupilot": "ArduPlane EKF3", "px4": "PX4 EKF2"}
STYLES = {0.0: "-o", 90.0: "--s", None: "-o"}  # per pull-off bearing: along and across the bundled north leg


def _grid_keys(point: dict) -> tuple[str, str | None]:
    rate = [k for k in point if k.endswith(("speed_mps", "jump_mps"))]
    bearing = [k for k in point if k.endswith("bearing_deg")]
    if len(rate) != 1:
        raise SystemExit(f"a spoofing campaign's grid needs one key ending speed_mps or jump_mps, got {sorted(point)}")
    return rate[0], bearing[0] if bearing else None


def _campaign_points(campaign_dir: Path) -> tuple[str, list[tuple[float | None, float, list[int], dict]]]:
    """(autopilot, [(bearing, rate, seeds, the point's pooled drag), ...]) of one campaign's aggregate.json."""
    if not (campaign_dir / "aggregate.json").is_file():
        raise SystemExit(f"{campaign_dir}: no aggregate.json (not a finished jsbnav campaign)")
    agg = json.loads((campaign_dir / "aggregate.json").read_text())
    kind = agg.get("autopilot") or json.loads((campaign_dir / "summary.json").read_text())["autopilot"]
    points = []
    for p in agg["points"]:
        rate_key, bearing_key = _grid_keys(p["point"])
        bearing = float(p["point"][bearing_key]) if bearing_key else None
        points.append((bearing, float(p["point"][rate_key]), list(p.get("seeds", [])), p["drag"]))
    return kind, points


def _weighted(parts: list[tuple[float | None, int]]) -> float | None:
    """The mean of pooled means, each weighted by how many values it is the mean of (None: no value)."""
    parts = [(m, n) for m, n in parts if m is not None and n > 0]
    return math.fsum(m * n for m, n in parts) / sum(n for _, n in parts) if parts else None


def _pool(rate: float, drags: list[dict], seeds: list[int]) -> dict:
    """One rate of one autopilot and bearing, pooled over the campaigns that flew it: counts are
    summed (exact); means weighted by their counts. The mean onset-to-alarm of the alarms inside the
    window is exact only where a campaign's point has no alarm after its windows ended (each alarm
    it averages is then inside); otherwise it is None."""
    windows = sum(d["windows"] for d in drags)
    inside = sum(d["noticed_in_window"] for d in drags)
    exact = all(d["noticed_in_window"] in (0, d["noticed"]) for d in drags)
    in_window = [(d["onset_to_alarm_s_mean"], d["noticed_in_window"]) for d in drags]
    at_alarm = [(d["estimate_error_at_alarm_m_mean"], d["noticed_in_window"]) for d in drags]
    shifts = [d["cross_track_shift_max_m_max"] for d in drags if d["cross_track_shift_max_m_max"] is not None]
    return {
        "rate_mps": rate, "windows": windows, "noticed_in_window": inside,
        "noticed": inside / windows if windows else math.nan,
        "interval": clopper_pearson(inside, windows) if windows else None,
        "noticed_after_window": sum(d["noticed"] - d["noticed_in_window"] for d in drags),
        "onset_to_alarm_s": _weighted(in_window) if exact and inside else None,  # in the window only
        "error_at_alarm_m": _weighted(at_alarm) if exact and inside else None,
        "error_at_end_m": _weighted([(d["estimate_error_at_end_m_mean"], d["windows"]) for d in drags]),
        "fix_offset_m": _weighted([(d.get("fix_offset_at_end_m_mean"), d["windows"]) for d in drags]),
        "shift_m": max(shifts) if shifts else None,
        "noticed_by": sorted({r for d in drags for r in d["noticed_by"]}),
        "seeds": sorted(set(seeds)),
    }


def spoofing_series(dirs: list[Path]) -> dict[tuple[str, float | None], list[dict]]:
    """{(autopilot, bearing): [one row per rate, :func:`_pool` of every campaign that flew it], ...},
    the rows by rate. Several campaigns of one autopilot pool (a finer grid, more seeds)."""
    flown: dict[tuple[str, float | None], dict[float, tuple[list[dict], list[int]]]] = {}
    for d in dirs:
        kind, points = _campaign_points(d)
        for bearing, rate, seeds, drag in points:
            if not drag["windows"]:
                continue
            drags, all_seeds = flown.setdefault((kind, bearing), {}).setdefault(rate, ([], []))
            drags.append(drag)
            all_seeds.extend(seeds)
    return {key: [_pool(rate, *by_rate[rate]) for rate in sorted(by_rate)] for key, by_rate in flown.items()}


def never_noticed_below(rows: list[dict]) -> float | None:
    """The largest rate below every rate at which the autopilot noticed (None: it noticed the slowest)."""
    quiet = None
    for r in rows:
        if r["noticed"] > 0:
            break
        quiet = r["rate_mps"]
    return quiet


def threshold(rows: list[dict]) -> dict:
    """The rate below which the autopilot never noticed (:func:`never_noticed_below`), the first rate
    at which it did, the flights at or below the quiet rate (none noticed) with the Clopper-Pearson
    interval of the share noticed among them (pooled: as if the share did not grow with the rate),
    and how far it was dragged at the quiet rate."""
    quiet = never_noticed_below(rows)
    quiet_rows = [r for r in rows if quiet is not None and r["rate_mps"] <= quiet]
    first = next((r for r in rows if r["noticed"] > 0), None)
    at = quiet_rows[-1] if quiet_rows else None
    flights = sum(r["windows"] for r in quiet_rows)
    return {"quiet_mps": quiet, "first_noticed_mps": first["rate_mps"] if first else None,
            "first_noticed_share": first["noticed"] if first else None,
            "flights_at_or_below": flights, "interval_at_or_below": clopper_pearson(0, flights) if flights else None,
            "flights_at_quiet": at["windows"] if at else 0,
            "error_at_end_at_quiet_m": at["error_at_end_m"] if at else None,
            "shift_at_quiet_m": at["shift_m"] if at else None}


def velocity_ratio_peaks(dirs: list[Path]) -> dict[tuple[str, float], dict[float, list[float]]]:
    """{(autopilot, bearing): {rate: [per kept flight, the largest GNSS velocity test ratio the autopilot
    reported in the attack (the ``velocity`` rule's series), ...]}}. Both report the ratio's square
    root, |innovation| / (gate sigma): EKF3's EKF_STATUS_REPORT (AP_NavEKF3_Outputs.cpp
    ``getVariances``), EKF2's ESTIMATOR_STATUS (ekf_helper.cpp ``Ekf::get_innovation_test_status``,
    ``sqrtf`` of ``_aid_src_gnss_vel.test_ratio``): it grows in proportion to the pull-off rate.
    from the campaigns' kept run folders (``--keep-runs``; none kept: {}). Flights of one
    constant-velocity pull-off only (``receiver.spoofing`` of one window with ``speed_mps``)."""
    peaks: dict[tuple[str, float], dict[float, list[float]]] = {}
    for d in dirs:
        for run_dir in sorted(p.parent for p in (d / "runs").rglob("samples.csv")) if (d / "runs").is_dir() else ():
            run = load_run(run_dir, ("time_s",))
            attacks = run.summary["scenario"]["receiver"].get("spoofing") or []
            if len(attacks) != 1 or attacks[0]["attack"].get("speed_mps") is None:
                continue
            window, attack = attacks[0], attacks[0]["attack"]
            telemetry = read_autopilot_telemetry(run_dir / "telemetry.tlog", run.start_unix_s)
            t, ratio = telemetry.ratios["velocity"]
            inside = (t >= window["start_s"] + attack["capture_s"]) & (t < window["end_s"])
            if inside.any():
                by_rate = peaks.setdefault((telemetry.autopilot, float(attack["bearing_deg"])), {})
                by_rate.setdefault(float(attack["speed_mps"]), []).append(float(ratio[inside].max()))
    return peaks


def ratio_crossing(rates: list[float], ratios: list[float], reject: float = REJECT_RATIO) -> float | None:
    """The rate at which the largest test ratio first reaches ``reject``, linearly interpolated
    between the two rates flown either side of it (None: below it at every rate, or at the slowest)."""
    for n in range(1, len(rates)):
        if ratios[n - 1] < reject <= ratios[n]:
            return rates[n - 1] + (reject - ratios[n - 1]) * (rates[n] - rates[n - 1]) / (ratios[n] - ratios[n - 1])
    return None


def _series_label(kind: str, bearing: float | None) -> str:
    return NAMES.get(kind, kind) + (f", pull-off toward {bearing:g} deg" if bearing is not None else "")


def _threshold_line(kind: str, bearing: float | None, th: dict) -> str:
    if th["quiet_mps"] is None:
        quiet = "noticed even the slowest rate"
    else:
        lo, hi = th["interval_at_or_below"]
        quiet = (f"never noticed at or below {th['quiet_mps']:g} m/s (0 of {th['flights_at_or_below']} flights, "
                 f"95 % CI of the share [{lo:.2g}, {hi:.2g}]), dragged {_f(th['error_at_end_at_quiet_m'])} m, "
                 f"off its track {_f(th['shift_at_quiet_m'])} m at {th['quiet_mps']:g} m/s")
    if th.get("ratio_reaches_1_mps") is not None:
        quiet += f"; its velocity test ratio reaches 1 at {th['ratio_reaches_1_mps']:.2f} m/s (interpolated)"
    first = (f"; noticed from {th['first_noticed_mps']:g} m/s (share {th['first_noticed_share']:.2g})"
             if th["first_noticed_mps"] is not None else "; noticed no rate flown")
    return f"{_series_label(kind, bearing)}: {quiet}{first}"


def _caption_line(kind: str, bearing: float | None, th: dict) -> str:
    """:func:`_threshold_line` short enough for the figure's foot."""
    name = NAMES.get(kind, kind) + (f" toward {bearing:g} deg" if bearing is not None else "")
    if th["quiet_mps"] is None:
        return f"{name}: noticed even the slowest rate"
    lo, hi = th["interval_at_or_below"]
    text = (f"{name}: never noticed at or below {th['quiet_mps']:g} m/s (0 of {th['flights_at_or_below']} flights, "
            f"share noticed 95 % CI [{lo:.2g}, {hi:.2g}]); at {th['quiet_mps']:g} m/s its own error "
            f"{_f(th['error_at_end_at_quiet_m'])} m at the end, the aircraft {_f(th['shift_at_quiet_m'])} m off its track")
    if th.get("ratio_reaches_1_mps") is not None:
        text += f"; velocity test ratio 1 at {th['ratio_reaches_1_mps']:.2f} m/s"
    if th["first_noticed_mps"] is not None:
        text += f"; noticed from {th['first_noticed_mps']:g} m/s"
    return text


def spoofing_figure(dirs: list[Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, grid = plt.subplots(2, 2, figsize=(13, 10), sharex=True)
    noticed_ax, alarm_ax, ratio_ax, drag_ax = grid.ravel()
    styles = ["-o", "--s", ":^"]  # the last for a bearing not in STYLES
    series = spoofing_series(dirs)
    peaks = velocity_ratio_peaks(dirs)
    lines, flights = [], set()
    for (kind, bearing), rows in sorted(series.items(), key=lambda kv: (kv[0][0], kv[0][1] is None, kv[0][1])):
        x = np.array([r["rate_mps"] for r in rows])
        c, st = COLORS.get(kind, "k"), STYLES.get(bearing, styles[2])
        share = np.array([r["noticed"] for r in rows])
        lo = np.array([r["interval"][0] for r in rows])
        hi = np.array([r["interval"][1] for r in rows])
        offset = 1.0 + 0.02 * (len(lines) - 1.5)  # the series apart on the log axis, so that their intervals show
        noticed_ax.errorbar(x * offset, share, yerr=[share - lo, hi - share], fmt=st, color=c, capsize=2, lw=1,
                            elinewidth=0.6, alpha=0.8, label=_series_label(kind, bearing))
        alarm_ax.plot(x, [r["onset_to_alarm_s"] if r["onset_to_alarm_s"] is not None else math.nan for r in rows], st, color=c)
        drag_ax.plot(x, [r["error_at_end_m"] or math.nan for r in rows], st, color=c)
        drag_ax.plot(x, [r["shift_m"] or math.nan for r in rows], st, color=c, alpha=0.45)
        drag_ax.plot(x, [r["fix_offset_m"] or math.nan for r in rows], ":", color="k", lw=0.8)
        th = threshold(rows)
        by_rate = {rate: v for (k, b), got in peaks.items() if k == kind and (bearing is None or b == bearing)
                   for rate, v in got.items()}
        if by_rate:
            rates = sorted(by_rate)
            means = [float(np.mean(by_rate[rate])) for rate in rates]
            ratio_ax.plot(rates, means, st, color=c)
            th["ratio_reaches_1_mps"] = ratio_crossing(rates, means)
        if th["quiet_mps"] is not None:
            noticed_ax.axvline(th["quiet_mps"], color=c, alpha=0.2, lw=4)
        lines.append(_caption_line(kind, bearing, th))
        flights.update(r["windows"] for r in rows)
        print(_threshold_line(kind, bearing, th))
        print("    " + "; ".join(_rate_line(r) for r in rows))
        if by_rate:
            print("    largest velocity test ratio in the attack: " + "; ".join(
                f"{rate:g} m/s: {', '.join(f'{v:.3f}' for v in by_rate[rate])}" for rate in sorted(by_rate)))
    for ax in grid.ravel():
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    for ax in grid[1]:
        ax.set_xlabel("pull-off rate (m/s)")
    n = sorted(flights)
    per_point = f"{n[0]}" if len(n) == 1 else f"{n[0]} to {n[-1]}" if n else "0"
    noticed_ax.set_ylabel("share of attacks noticed in the attack\n(95 % Clopper-Pearson interval)")
    noticed_ax.set_ylim(-0.05, 1.05)
    noticed_ax.legend(fontsize=7, loc="center left")
    noticed_ax.set_title("shaded: the rate at or below which it never noticed", fontsize=9)
    alarm_ax.set_ylabel("onset to the first alarm in the attack (s)")
    alarm_top = max((r["onset_to_alarm_s"] for rows in series.values() for r in rows if r["onset_to_alarm_s"] is not None),
                    default=1.0)
    alarm_ax.set_ylim(0.0, 1.25 * alarm_top)
    ratio_ax.axhline(REJECT_RATIO, color="k", lw=0.8)
    ratio_ax.set_ylabel("largest GNSS velocity test ratio in the attack\n(its square root, as both report it)")
    ratio_ax.set_title("at 1 the estimator rejects the velocity: the velocity rule's alarm", fontsize=9)
    drag_ax.set_yscale("log")
    drag_ax.set_ylabel("dragged (m)")
    drag_ax.set_title("own position error at the end (dark), the aircraft moved\noff its track (light), the fix's offset (dotted)",
                      fontsize=9)
    fig.suptitle(f"A coherent GNSS pull-off on the real autopilots: when they notice, how far they are dragged "
                 f"({per_point} flight{'s' if per_point != '1' else ''} per point)")
    fig.text(0.01, 0.005, "\n".join(lines), fontsize=7, va="bottom", ha="left")
    fig.tight_layout(rect=(0, 0.015 + 0.013 * len(lines), 1, 1))
    fig.savefig(out, dpi=110)


def _rate_line(r: dict) -> str:
    lo, hi = r["interval"]
    after = f", {r['noticed_after_window']} only after it ended" if r["noticed_after_window"] else ""
    return (f"{r['rate_mps']:g} m/s: noticed in {r['noticed_in_window']} of {r['windows']} (seeds "
            f"{','.join(map(str, r['seeds']))}; 95 % CI [{lo:.2g}, {hi:.2g}]; {','.join(r['noticed_by']) or '-'}{after}) "
            f"after {_f(r['onset_to_alarm_s'])} s, error at alarm {_f(r['error_at_alarm_m'])} m, at end "
            f"{_f(r['error_at_end_m'])} m, moved off its track {_f(r['shift_m'])} m")


def _f(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def _first_run(campaign_dir: Path) -> Path:
    runs = sorted(p.parent for p in (campaign_dir / "runs").rglob("samples.csv"))
    if not runs:
        raise SystemExit(f"{campaign_dir}: no kept run folder (fly the campaign with --keep-runs)")
    return runs[0]


def jamming_figure(dirs: list[Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for n, d in enumerate(dirs):
        run_dir = _first_run(d)
        run = load_run(run_dir, ("time_s",))
        telemetry = read_autopilot_telemetry(run_dir / "telemetry.tlog", run.start_unix_s)
        kind = telemetry.autopilot
        cols = read_drag_columns(run_dir)
        t = np.asarray(cols["time_s"], dtype=float)
        if n == 0:
            axes[0].plot(t, np.where(np.isfinite(cols["jam_js_db"]), cols["jam_js_db"], math.nan), color="k", label="J/S (dB)")
            ax2 = axes[0].twinx()
            ax2.step(t, cols["fix_type"], where="post", color="tab:green", label="jsbnav's receiver fix type")
            ax2.set_ylabel("receiver fix type", color="tab:green")
            ax2.set_ylim(-0.2, 3.5)
        err = estimate_error_m(telemetry, cols)
        c = COLORS.get(kind, "k")
        axes[1].plot(t, err, color=c, label=NAMES.get(kind, kind))
        (row,) = score_drag(run_dir, run.summary, run.start_unix_s, run.sample_period_s, telemetry)[:1]
        marks = []
        for rule, when in row["first_alarm_by_rule_s"].items():
            if when is None or rule == "any":
                continue
            axes[1].axvline(when, color=c, alpha=0.35, ls=":")
            marks.append(f"{rule} at {when:.1f} s (J/S {_f(_value_at(t, cols['jam_js_db'], when))} dB, error "
                         f"{_f(row['estimate_error_at_alarm_by_rule_m'][rule])} m)")
        axes[2].step(telemetry.gps_fix_type[0], telemetry.gps_fix_type[1], where="post", color=c, label=NAMES.get(kind, kind))
        print(f"{kind}: jammer on at {row['onset_s']:g} s; receiver lost its 3D fix "
              f"{_f(row['receiver_fix_lost_s'])} s later; first alarms: {'; '.join(marks) or 'none'}; "
              f"error at the window's end {_f(row['estimate_error_at_end_m'])} m, largest {_f(row['estimate_error_max_m'])} m, "
              f"off track up to {_f(row['cross_track_max_m'])} m")
    axes[0].set_ylabel("J/S (dB)")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[1].set_ylabel("own position error (m)")
    axes[1].set_yscale("log")
    axes[1].legend(fontsize=8)
    axes[1].set_title("dotted: each rule's first alarm (jsbnav.monitors.autopilot)", fontsize=9)
    axes[2].set_ylabel("autopilot's GPS fix type\n(GPS_RAW_INT)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle("Jamming on the real autopilots: when they declare the GPS bad, their position error then")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def _value_at(t: np.ndarray, values, when: float) -> float | None:
    v = float(_held(t, np.asarray(values, dtype=float), np.array([when]), math.nan)[0])
    return v if math.isfinite(v) else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("kind", choices=("spoofing", "jamming"))
    parser.add_argument("campaigns", nargs="+", type=Path, help="campaign output folders (jsbnav campaign --out)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    (spoofing_figure if args.kind == "spoofing" else jamming_figure)(args.campaigns, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
