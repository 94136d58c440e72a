"""The closed-loop comparison in the main job: every allocation method inside the machine's
controller, under ideal actuators, a lag, a lag with spread and a leg failure, and the spread
sweep (:func:`control.compare.run_comparison`) on the first seconds of Eq. (27)."""

from __future__ import annotations

from pathlib import Path

from control.compare import run_comparison
from control.report import comparison_json, comparison_markdown, write_comparison
from dynamics import paper_model, paper_trajectory

from .config import BenchmarkConfig
from .stages import closed_loop_work

__all__ = ["run_closed_loop", "closed_loop_markdown", "closed_loop_files"]


def closed_loop_files(layout: str) -> tuple[str, ...]:
    """The files the comparison of ``layout`` writes."""
    p = f"closed_loop_{layout}"
    return (f"{p}.md", f"{p}.json", f"fig_{p}_attitude.png", f"fig_{p}_spread.png")


def run_closed_loop(cfg: BenchmarkConfig, rep, out: Path) -> dict:
    """Compare the methods in the closed loop on every layout of ``cfg.closed_loop_layouts``
    (``cfg.closed_loop_duration`` seconds, bounds +-3000 N); write its files into ``out``."""
    res = {}
    for layout in cfg.closed_loop_layouts:
        rep(f"{layout}: closed loop, every method under four actuator conditions",
            closed_loop_work(cfg, layout))
        cmp = run_comparison(paper_model(layout), paper_trajectory(), layout,
                             duration=cfg.closed_loop_duration, w=cfg.perf_w,
                             lower=-3000.0, upper=3000.0,
                             sweep_spreads=cfg.closed_loop_spreads)
        write_comparison(cmp, out, closed_loop_files(layout))
        res[layout] = {"markdown": comparison_markdown(cmp), **comparison_json(cmp)}
    return res


def closed_loop_markdown(summary: dict) -> str:
    """``closed_loop.md``: the comparison of every layout."""
    out = ["# Closed loop: the allocator inside the machine's controller", "",
           "Every leg force-driven through a first-order actuator, a feedforward plus PID "
           "controller on the platform's pose at the control rate, the allocation method "
           "called at every tick (`mcpm cosim --closed-loop --compare`).", ""]
    for layout, s in summary.get("closed_loop", {}).items():
        out += [f"## {layout}", "", s["markdown"], "",
                f"Figures: `fig_closed_loop_{layout}_attitude.png` (attitude error of every "
                f"method, lag with spread) and `fig_closed_loop_{layout}_spread.png` (attitude "
                "error against the spread).", ""]
    return "\n".join(out)
