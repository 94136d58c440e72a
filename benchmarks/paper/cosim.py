"""The paper's co-simulation (Section 5.1.2, Figs 5-7) in MuJoCo: the exact penalty allocation
(w = 500, step horizon) drives every module but the last, whose six legs follow the motion;
the simulated pose and the forces MuJoCo needs on those legs are compared with the trajectory
and the allocation (:func:`dynamics.cosim.cosimulate`)."""

from __future__ import annotations

from pathlib import Path

from allocator import AllocationProblem, allocate
from dynamics import inverse_dynamics, paper_model, paper_trajectory
from dynamics.cosim import cosimulate, open_loop
from dynamics.cosim_report import write_cosim, write_open_loop

from .config import BenchmarkConfig
from .stages import cosim_work

__all__ = ["run_cosim", "cosim_markdown", "cosim_files"]


def cosim_files(layout: str) -> tuple[str, ...]:
    """The files the co-simulation of ``layout`` writes."""
    p, q = f"cosim_{layout}", f"open_loop_{layout}"
    return (f"{p}.csv", f"{p}.json", f"fig_{p}_pose.png", f"fig_{p}_forces.png", f"{q}.csv",
            f"{q}.json", f"fig_{q}.png")


def run_cosim(cfg: BenchmarkConfig, rep, out: Path) -> dict:
    """Co-simulate every layout of ``cfg.cosim_layouts``; write its files into ``out``."""
    res = {}
    for layout in cfg.cosim_layouts:
        rep(f"{layout}: co-simulation in MuJoCo", cosim_work(cfg, layout))
        model = paper_model(layout)
        traj = paper_trajectory() if cfg.cosim_samples is None else paper_trajectory(
            n_samples=cfg.cosim_samples)
        dyn = inverse_dynamics(model, traj)
        forces = allocate(AllocationProblem(dyn.J, dyn.b), "penalty", w=cfg.perf_w,
                          horizon="step").forces
        r = cosimulate(model, traj, forces)
        source = f"penalty, exact, step horizon, w = {cfg.perf_w:g}"
        write_cosim(r, out, source, prefix=f"cosim_{layout}")
        ol = open_loop(model, traj, forces, drift_limit=1e-3)
        write_open_loop(ol, out, source, prefix=f"open_loop_{layout}")
        res[layout] = {"source": source, **r.summary(), "passed": r.passed,
                       "failures": r.failures(), "open_loop": ol.summary()}
    return res


def cosim_markdown(summary: dict) -> str:
    """``cosim.md``: one row per layout."""
    res = summary.get("cosim", {})
    out = ["# Co-simulation in MuJoCo (the paper's Figs 5-7)", "",
           "Every module but the last is driven by the allocated forces (exact penalty, step "
           "horizon, w = 500, a cubic spline between samples); the six legs of the last module "
           "follow the inverse-kinematics motion. Errors over every sample; force errors "
           "relative to the largest allocated force. Tolerances: pose 1e-5 m and 1e-5 rad, "
           "force 0.1 % (max) and 0.02 % (RMS).", "",
           "| layout | motion legs | samples | simulated [s] | wall [s] | position error [µm] "
           "| attitude error [µrad] | force error max [N] | max / max F [%] | RMS / max F [%] "
           "| confirmed |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for layout, s in res.items():
        legs = s["motion_legs"]
        out.append(
            f"| {layout} | {legs[0]}..{legs[-1]} | {s['samples']} | {s['duration_s']:.1f} | "
            f"{s['wall_time_s']:.1f} | {s['max_position_error_m'] * 1e6:.3f} | "
            f"{s['max_attitude_error_rad'] * 1e6:.3f} | {max(s['force_error_max_N']):.3f} | "
            f"{100 * s['force_error_max_relative']:.4f} | "
            f"{100 * s['force_error_rms_relative']:.4f} | {'yes' if s['passed'] else 'no'} |")
    out += ["", "Figures: `fig_cosim_<layout>_pose.png` (Fig 6: simulated pose against the "
            "trajectory) and `fig_cosim_<layout>_forces.png` (Fig 7: the motion-driven legs' "
            "forces against the allocated ones).", "",
            "## Open loop: every leg driven by the same forces", "",
            "Under fixed leg forces the machine is exponentially unstable; the drift of P "
            "grows at a rate that the linearisation of our own model predicts "
            "(`dynamics.cosim.predicted_growth_rate`).", "",
            "| layout | drift passes [m] | after [s] | growth rate, MuJoCo [1/s] "
            "| linearised model [1/s] |", "|---|---|---|---|---|"]
    for layout, s in res.items():
        o = s.get("open_loop")
        if o is None:
            continue
        after = "never" if o["drift_time_s"] is None else f"{o['drift_time_s']:.3f}"
        out.append(f"| {layout} | {o['drift_limit_m']:g} | {after} | "
                   f"{o['growth_rate_per_s']:.3f} | {o['predicted_rate_per_s']:.3f} |")
    out.append("")
    return "\n".join(out)
