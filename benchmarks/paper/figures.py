"""Figures of the paper benchmark: ``H_t`` and ``U_t`` along the trajectory (paper Figs.
8-11), bars of ``H`` and ``U`` over ``w`` (Figs. 12-13), and ``H`` against ``U`` with the exact
front."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import METHOD_LABELS

__all__ = ["write_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _w_colors(ws):
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    return {w: cmap(i / max(len(ws) - 1, 1)) for i, w in enumerate(ws)}


def _fig_series(res: dict, key: str, ws, path: Path, w_cmp: float) -> None:
    plt = _plt()
    t = np.asarray(res["t"])
    cur = res["curves"]
    unit = "H_t = max_k |F_tk| [N]" if key == "H_t" else "U_t = max_k |F_tk - F_(t-1)k| [N]"
    sl = slice(0, None) if key == "H_t" else slice(1, None)
    colors = _w_colors(ws)
    fig, axes = plt.subplots(3, 1, figsize=(10, 11))
    zoom = (t >= 20) & (t <= 30) if t[-1] > 30 else np.ones_like(t, bool)
    for ax, mask, title in ((axes[0], np.ones_like(t, bool), "(A) overall view, exact step"),
                            (axes[1], zoom, "(B) partial enlarged view, exact step")):
        m = mask.copy()
        m[: sl.start or 0] = False
        ax.plot(t[m], np.asarray(cur["least_norm"][key])[m], "k-", lw=1.4,
                label=METHOD_LABELS["least_norm"])
        ax.plot(t[m], np.asarray(cur["minmax"][key])[m], "r-", lw=1.2,
                label=METHOD_LABELS["minmax"])
        for w in ws:
            if w == 0:
                continue
            ax.plot(t[m], np.asarray(cur[f"exact_step/{w:g}"][key])[m], color=colors[w], lw=0.9,
                    label=f"penalty step, w = {w:g}")
        ax.set_title(title)
    ax = axes[2]
    m = np.ones_like(t, bool)
    m[: sl.start or 0] = False
    ax.plot(t[m], np.asarray(cur["least_norm"][key])[m], "k-", lw=1.2,
            label=METHOD_LABELS["least_norm"])
    ax.plot(t[m], np.asarray(cur["minmax"][key])[m], "r-", lw=1.0, label=METHOD_LABELS["minmax"])
    for meth, style in (("pso_step", "C1-"), ("exact_step", "C0-"), ("exact_traj", "C2--")):
        ax.plot(t[m], np.asarray(cur[f"{meth}/{w_cmp:g}"][key])[m], style, lw=1.0,
                label=f"{METHOD_LABELS[meth]}, w = {w_cmp:g}")
    ax.set_title(f"(C) methods compared at w = {w_cmp:g}")
    for ax in axes:
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(unit)
        if key == "U_t":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    what = "Largest leg force" if key == "H_t" else "Force mutation"
    fig.suptitle(f"{what} per sample, layout {res['layout']} (paper Eq. 27 trajectory)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_bars(res: dict, ws, path: Path) -> None:
    plt = _plt()
    by = {(r["method"], r["w"]): r for r in res["rows"]}
    meths = ("pso_step", "exact_step", "exact_traj")
    fig, axes = plt.subplots(2, 1, figsize=(10, 8))
    x = np.arange(len(ws))
    width = 0.27
    for ax, q, lab in ((axes[0], "H", "(A) maximum driving force H = max_t H_t [N]"),
                       (axes[1], "U", "(B) maximum force mutation U = max_t U_t [N]")):
        for i, meth in enumerate(meths):
            vals = [by[(meth, w)][q] for w in ws]
            ax.bar(x + (i - 1) * width, vals, width, label=METHOD_LABELS[meth])
        ax.axhline(by[("least_norm", 0.0)][q], color="k", ls="-", lw=1.2,
                   label=f"{METHOD_LABELS['least_norm']} = {by[('least_norm', 0.0)][q]:.4g} N")
        ax.axhline(by[("minmax", 0.0)][q], color="r", ls="--", lw=1.2,
                   label=f"{METHOD_LABELS['minmax']} = {by[('minmax', 0.0)][q]:.4g} N")
        ax.set_xticks(x, [f"w = {w:g}" for w in ws])
        ax.set_ylabel(f"{q} [N]")
        ax.set_title(lab)
        if q == "U":
            ax.set_yscale("log")
        else:
            lo = min(min(by[(m, w)][q] for m in meths for w in ws), by[("minmax", 0.0)][q])
            ax.set_ylim(0.9 * lo, None)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    fig.suptitle(f"Whole-trajectory results, layout {res['layout']} (cf. paper Figs. 12-13)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_pareto(res: dict, ws, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 6.5))
    fr = res["front"]
    if fr:
        ax.plot([r["U"] for r in fr], [r["H"] for r in fr], "k.-", lw=1.5,
                label="exact front H*(K): min H s.t. U_t <= K")
    markers = {"pso_step": "^", "exact_step": "o", "exact_traj": "s"}
    colors = _w_colors(ws)
    for r in res["rows"]:
        if r["method"] in markers:
            ax.scatter(r["U"], r["H"], marker=markers[r["method"]], color=colors[r["w"]],
                       edgecolor="k", s=45, zorder=3)
    for meth, mk in (("least_norm", "*"), ("minmax", "D")):
        r = next(r for r in res["rows"] if r["method"] == meth)
        ax.scatter(r["U"], r["H"], marker=mk, color="red", s=120, zorder=4,
                   label=METHOD_LABELS[meth])
    for meth, mk in markers.items():
        ax.scatter([], [], marker=mk, color="w", edgecolor="k", label=METHOD_LABELS[meth])
    for w in ws:
        ax.scatter([], [], marker="o", color=colors[w], label=f"w = {w:g}")
    ax.set_xscale("log")
    ax.set_xlabel("U = max_t max_k |F_tk - F_(t-1)k|  [N]")
    ax.set_ylabel("H = max_t max_k |F_tk|  [N]")
    ax.set_title(f"Peak force against peak mutation, layout {res['layout']}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(layouts: dict, w_values, out: Path) -> list[Path]:
    """Write the four figures of every layout into ``out``.

    Parameters
    ----------
    layouts : dict
        Per-layout results of :func:`benchmarks.paper.runs.run_layout` (with their curves).
    w_values : sequence of float
        The weights run; the methods are compared at ``w = 500`` (or the largest ``w``).
    out : Path

    Returns
    -------
    list of Path
        ``fig_Ht_<layout>.png``, ``fig_Ut_...``, ``fig_bars_...``, ``fig_pareto_...``.
    """
    ws = list(w_values)
    w_cmp = 500.0 if 500.0 in ws else max(ws)
    paths = []
    for layout, res in layouts.items():
        ht, ut = out / f"fig_Ht_{layout}.png", out / f"fig_Ut_{layout}.png"
        bars, pareto = out / f"fig_bars_{layout}.png", out / f"fig_pareto_{layout}.png"
        _fig_series(res, "H_t", ws, ht, w_cmp)
        _fig_series(res, "U_t", ws, ut, w_cmp)
        _fig_bars(res, ws, bars)
        _fig_pareto(res, ws, pareto)
        paths += [ht, ut, bars, pareto]
    return paths
