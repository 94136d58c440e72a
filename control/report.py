"""Files of a closed-loop comparison: a Markdown table, its JSON, the attitude error of every
method under the lag with spread, and the spread sweep."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from dynamics.textfile import write_files

from .compare import Comparison

__all__ = ["COMPARE_FILES", "comparison_markdown", "comparison_json", "write_comparison"]

COMPARE_FILES = ("closed_loop_compare.md", "closed_loop_compare.json",
                 "fig_closed_loop_attitude.png", "fig_closed_loop_spread.png")

_LABEL = {"least_norm": "least norm", "minmax": "min-max", "penalty": "penalty step",
          "mutation": "mutation-bounded step", "plan": "whole-trajectory plan"}
_COND = {"ideal": "ideal actuators", "lag": "lag, no spread", "spread": "lag with spread",
         "failure": "lag with spread, leg failure"}


def _f(v, fmt=".3g") -> str:
    return "" if v is None else format(v, fmt)


def comparison_markdown(cmp: Comparison, prefix: str = "") -> str:
    """The comparison as Markdown: the table of methods x conditions, the failure, the
    sweep and the answer to "does the penalty lower the attitude error"."""
    c = cmp.settings
    f = cmp.failure
    lines = [
        f"{prefix}Closed loop on {cmp.layout}: {c['duration_s']:.1f} s of the trajectory at "
        f"{c['control_rate_hz']:g} Hz control, {c['bandwidth_hz']:g} Hz bandwidth "
        f"({'PID' if c['integral'] else 'PD'}), actuator lag {c['time_constant_s'] * 1e3:g} ms "
        f"with a +-{100 * c['spread']:g} % spread (seed {c['seed']}); penalty w = {c['w']:g} and "
        f"mutation bound K = {c['max_mutation_N']:g} N per trajectory sample, at the same rates "
        f"per tick. Errors after the first second; the failure: leg {f['label']} at "
        f"{f['time_s']:g} s, dropped after {f['detection_delay_s'] * 1e3:g} ms. "
        f"Wall time {cmp.wall_time:.0f} s.", "",
        "| method | condition | position max [µm] | RMS [µm] | attitude max [µrad] "
        "| RMS [µrad] | max Δu per tick [N] | null-space rate max [N/s] | allocator median / "
        "p99 / max [µs] | failure peak [µm, µrad] | back after [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in cmp.rows:
        s = r.summary
        if "position_error_max_um" not in s:
            lines.append(f"| {_LABEL[r.method]} | {_COND[r.condition]} | stopped: "
                         f"{s.get('stopped')} |||||||||")
            continue
        fail = s.get("failure", {})
        peak = (f"{fail['peak_position_error_um']:.3g}, {fail['peak_attitude_error_urad']:.3g}"
                if "peak_position_error_um" in fail else "")
        back = ("never" if fail and fail.get("return_time_s") is None and "return_factor"
                in fail else _f(fail.get("return_time_s"), ".3f"))
        note = ""
        if s.get("stopped"):
            note = f" (stopped: {s['stopped']})"
        relaxed = s.get("policy_stats", {}).get("relaxed")
        if relaxed:
            note += f" ({relaxed} ticks without the bound)"
        lines.append(
            f"| {_LABEL[r.method]} | {_COND[r.condition]}{note} | "
            f"{s['position_error_max_um']:.3g} | "
            f"{s['position_error_rms_um']:.3g} | {s['attitude_error_max_urad']:.3g} | "
            f"{s['attitude_error_rms_urad']:.3g} | {s['mutation_max_N']:.3g} | "
            f"{s['null_rate_max_N_per_s']:.3g} | {s['latency_median_us']:.0f} / "
            f"{s['latency_p99_us']:.0f} / {s['latency_max_us']:.0f} | {peak} | {back} |")
    lines += ["", "*Back after*: the time from the failure until both errors stay within "
              "twice the intact run's (lag with spread) maximum.", ""]
    if cmp.sweep:
        spreads = sorted({r.spread for r in cmp.sweep})
        methods = list(dict.fromkeys(r.method for r in cmp.sweep))
        lines += ["Attitude error max [µrad] against the spread of the lag:", "",
                  "| method | " + " | ".join(f"+-{100 * s:g} %" for s in spreads) + " |",
                  "|---|" + "---|" * len(spreads)]
        for m in methods:
            vals = {r.spread: r.summary.get("attitude_error_max_urad") for r in cmp.sweep
                    if r.method == m}
            lines.append(f"| {_LABEL[m]} | " + " | ".join(_f(vals.get(s)) for s in spreads)
                         + " |")
        lines += ["", _answer(cmp), ""]
    return "\n".join(lines)


def _answer(cmp: Comparison) -> str:
    """Does the paper's penalty lower the attitude error, by how much, and from what spread
    on (measured in the sweep)."""
    def att(method, spread):
        for r in cmp.sweep:
            if r.method == method and r.spread == spread:
                return r.summary.get("attitude_error_max_urad")
        return None

    spreads = sorted({r.spread for r in cmp.sweep})
    out = []
    for other in ("minmax", "least_norm"):
        ratios = [(s, att(other, s) / att("penalty", s)) for s in spreads
                  if att(other, s) and att("penalty", s)]
        if not ratios:
            continue
        s_max, r_max = ratios[-1]
        matters = next((s for s, r in ratios if r > 2.0 or r < 0.5), None)
        out.append(
            f"{_LABEL[other]} / penalty step, attitude error max: "
            + ", ".join(f"{r:.3g} at +-{100 * s:g} %" for s, r in ratios)
            + (f"; the difference passes a factor 2 from +-{100 * matters:g} % on"
               if matters is not None else "; within a factor 2 at every spread")
            + ".")
    return " ".join(out)


def comparison_json(cmp: Comparison) -> dict:
    """JSON-ready data of the comparison (no time series)."""
    return {"layout": cmp.layout, "settings": cmp.settings, "failure": cmp.failure,
            "wall_time_s": cmp.wall_time,
            "rows": [{"method": r.method, "condition": r.condition, "spread": r.spread,
                      **{k: v for k, v in r.summary.items() if k != "settings"}}
                     for r in cmp.rows],
            "sweep": [{"method": r.method, "spread": r.spread,
                       **{k: v for k, v in r.summary.items() if k != "settings"}}
                      for r in cmp.sweep]}


def attitude_figure(cmp: Comparison):
    """Attitude error against time, one curve per method (lag with spread)."""
    from dynamics.cosim_report import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i, (m, (t, a)) in enumerate(cmp.attitude.items()):
        ax.semilogy(t, np.maximum(a * 1e6, 1e-6), lw=0.8, color=f"C{i}", label=_LABEL[m])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("attitude error [µrad]")
    c = cmp.settings
    ax.set_title(f"{cmp.layout}, closed loop: actuator lag {c['time_constant_s'] * 1e3:g} ms "
                 f"+-{100 * c['spread']:g} %, {c['bandwidth_hz']:g} Hz bandwidth", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _spread_figure(cmp: Comparison):
    from dynamics.cosim_report import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, m in enumerate(dict.fromkeys(r.method for r in cmp.sweep)):
        pts = sorted((r.spread, r.summary.get("attitude_error_max_urad")) for r in cmp.sweep
                     if r.method == m and r.summary.get("attitude_error_max_urad"))
        if pts:
            x, y = zip(*pts, strict=True)
            ax.semilogy([100 * v for v in x], y, "o-", color=f"C{i}", label=_LABEL[m])
    ax.set_xlabel("spread of the actuator lag [+- %]")
    ax.set_ylabel("attitude error max [µrad]")
    ax.set_title(f"{cmp.layout}: attitude error against the lag's spread", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def write_comparison(cmp: Comparison, out_dir: str | os.PathLike,
                     names=COMPARE_FILES) -> list[Path]:
    """Write the table (``.md``), its data (``.json``) and the two figures; every file or
    none."""
    from dynamics.cosim_report import _png

    out = Path(out_dir)
    paths = [out / n for n in names]
    with write_files(out) as files:
        files.write(paths[0], "# Closed-loop co-simulation\n\n" + comparison_markdown(cmp)
                    + "\n")
        files.write(paths[1], json.dumps(comparison_json(cmp), indent=2) + "\n")
        files.write(paths[2], _png(attitude_figure(cmp)), binary=True)
        files.write(paths[3], _png(_spread_figure(cmp)), binary=True)
    return paths
