"""Tables and figures of the studies: CSV, Markdown, PNG (matplotlib, Agg).

Every file is rendered to a temporary file in the output folder first; only when all of them
are rendered are they renamed into place, so a failure leaves no partial output.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

__all__ = ["csv_text", "markdown_table", "fault_figure", "sizing_figures", "workspace_figure",
           "write_fault_report", "write_sizing_report", "write_workspace_report", "FAULT_FILES",
           "SIZING_FILES", "WORKSPACE_FILES"]

FAULT_FILES = ("faults.csv", "faults.md", "faults.png", "summary.json")
"""What :func:`write_fault_report` writes."""
SIZING_FILES = ("sizing.csv", "sizing.md", "sizing_feasibility.png", "sizing_peak.png",
                "summary.json")
"""What :func:`write_sizing_report` writes."""


# ----------------------------------------------------------------------------- tables
def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_text(columns, rows) -> str:
    """The rows as CSV (header first; floats by ``repr``, exact; ``None`` empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_csv_value(r.get(c)) for c in columns])
    return buf.getvalue()


def _md_value(v, column: str) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        if column.endswith("_N"):
            return f"{v:.2f}"
        return f"{v:g}"
    return str(v).replace("|", "\\|")


def markdown_table(columns, rows) -> list[str]:
    """A Markdown table of ``rows`` (forces to 0.01 N)."""
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        out.append("| " + " | ".join(_md_value(r.get(c), c) for c in columns) + " |")
    return out


# ----------------------------------------------------------------------------- files
def _atomic_set(out_dir: Path, contents: dict) -> list[Path]:
    """Write ``{name: str | callable(path)}`` into ``out_dir``: all to temporary files, then
    all renamed. A callable renders its file at the temporary path it is given."""
    out_dir.mkdir(parents=True, exist_ok=True)
    temps = {}
    try:
        for name, content in contents.items():
            suffix = Path(name).suffix
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=suffix, dir=out_dir)
            temps[name] = tmp
            if callable(content):
                os.close(fd)
                content(tmp)
            else:
                with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                    fh.write(content)
            mode = 0o666 & ~_umask()
            os.chmod(tmp, mode)
        paths = []
        for name, tmp in temps.items():
            os.replace(tmp, out_dir / name)
            paths.append(out_dir / name)
        temps.clear()
        return paths
    finally:
        for tmp in temps.values():
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _bound_text(value) -> str:
    if value is None:
        return "none"
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or np.all(arr == arr.flat[0]):
        return f"{float(arr.flat[0]):g} N"
    return f"per leg, {arr.min():g} .. {arr.max():g} N"


def _summary_json(result, extra: dict) -> str:
    e = result.engine
    data = {"cases": len(result.rows), "computed": e.computed, "cached": e.cached,
            "failed": e.failed, "complete": e.complete, "n_workers": e.n_workers,
            "scheduler": e.scheduler, "wall_time_s": e.wall_time,
            "case_seconds": {o.label: o.seconds for o in e.outcomes if o is not None},
            **extra}
    return json.dumps(data, indent=2, sort_keys=False, default=str) + "\n"


# ----------------------------------------------------------------------------- faults
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fault_figure(result, path) -> None:
    """H of each single-leg failure drawn at that leg's base joint on the layout, and H of
    each module failure drawn on its module; the worst of each is ringed, infeasible cases
    are crossed."""
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    model = result.study.model
    rows = {r["case"]: r for r in result.rows}
    intact = rows.get("none", {}).get("H_N")
    xy = model.base_joints[:, :2]
    origins = model.module_origins[:, :2]
    half = 0.5 * model.pitch * 0.92
    unit = min(1.9, 11.0 / max(model.cols, model.rows))
    fig, axes = plt.subplots(1, 2, figsize=(2 * unit * model.cols + 2.6,
                                            unit * model.rows + 1.5), squeeze=False,
                             layout="constrained")
    legs = [rows.get(f"leg {lab}") for lab in model.leg_labels]
    mods = [rows.get(f"module {lab}") for lab in model.module_labels]
    vals = [r["H_N"] for r in legs + mods if r and r.get("H_N") is not None]
    vmin = min(vals + ([intact] if intact else [])) if vals else 0.0
    vmax = max(vals) if vals else 1.0
    norm = plt.Normalize(vmin, vmax if vmax > vmin else vmin + 1.0)
    cmap = plt.get_cmap("viridis")
    for ax, title in zip(axes[0], ("single-leg failure: H [N] (leg at its base joint)",
                                   "module failure: H [N]"), strict=True):
        for (x, y), lab in zip(origins, model.module_labels, strict=True):
            ax.add_patch(Rectangle((x - half, y - half), 2 * half, 2 * half, fill=False,
                                   ec="0.6", lw=0.8))
            ax.text(x, y + half * 0.82, lab, ha="center", va="top", fontsize=8, color="0.4")
        ax.set_aspect("equal")
        ax.set_xlim(origins[:, 0].min() - 1.15 * half, origins[:, 0].max() + 1.15 * half)
        ax.set_ylim(origins[:, 1].min() - 1.15 * half, origins[:, 1].max() + 1.15 * half)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(title, fontsize=10)
    ax = axes[0][0]
    worst = result.worst_leg
    for k, r in enumerate(legs):
        if r is None or r.get("H_N") is None:
            ax.plot(*xy[k], "s", ms=9, mfc="white", mec="red")
            continue
        ax.scatter(*xy[k], s=140, c=[cmap(norm(r["H_N"]))], edgecolors="k", linewidths=0.5,
                   zorder=3)
        if not r["feasible"]:
            ax.plot(*xy[k], "x", ms=11, mew=2, color="red", zorder=4)
        if worst is not None and r["case"] == worst["case"]:
            ax.scatter(*xy[k], s=420, facecolors="none", edgecolors="red", linewidths=1.8,
                       zorder=4)
    ax = axes[0][1]
    for (x, y), r in zip(origins, mods, strict=True):
        if r is None or r.get("H_N") is None:
            continue
        ax.add_patch(Rectangle((x - half * 0.9, y - half * 0.9), 1.8 * half, 1.8 * half,
                               color=cmap(norm(r["H_N"])), zorder=2))
        txt = f"{r['H_N']:.0f} N" + ("" if r["feasible"] else "\ninfeasible")
        ax.text(x, y, txt, ha="center", va="center", fontsize=9, zorder=3,
                color="white" if norm(r["H_N"]) < 0.6 else "black")
        if result.worst_module is not None and r["case"] == result.worst_module["case"]:
            ax.add_patch(Rectangle((x - half * 0.9, y - half * 0.9), 1.8 * half, 1.8 * half,
                                   fill=False, ec="red", lw=2.2, zorder=4))
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=axes[0].tolist(), shrink=0.85, label="peak force H [N]")
    st = result.study
    fig.suptitle(f"{model.rows} x {model.cols} fault study: intact H = "
                 f"{intact:.1f} N; bounds {_bound_text(st.lower)} .. {_bound_text(st.upper)}; "
                 f"red ring: worst, red x: infeasible" if intact else "fault study",
                 fontsize=10)
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)


def _fault_markdown(result) -> str:
    st = result.study
    m = st.model
    rows = result.rows
    intact = next((r for r in rows if r["case"] == "none"), None)
    lines = [f"# Fault study, {m.rows} x {m.cols}", "",
             f"{m.n_legs} legs, {len(st.trajectory)} samples; bounds lower "
             f"{_bound_text(st.lower)}, upper {_bound_text(st.upper)}; methods "
             f"{', '.join(st.methods)}"
             + (f" (penalty w = {st.w:g}, horizon {st.horizon})" if "penalty" in st.methods
                else "")
             + (f" (constrained K = {st.max_mutation:g} N)" if "constrained" in st.methods
                else "") + ".", "",
             "A failed leg is passive (force 0). H, U and the most loaded leg are those of the "
             "exact per-sample min-max allocation of the remaining legs without the bounds: H "
             "is the peak force they need. `feasible`: forces within the bounds exist at "
             "every sample; otherwise the first infeasible sample (from 1) and the least "
             "uniform widening of the bounds that makes every sample feasible.", ""]
    if intact is not None and intact.get("H_N") is not None:
        lines.append(f"- intact machine: H = {intact['H_N']:.2f} N ({intact['most_loaded']})")
    for what, w in (("single-leg", result.worst_leg), ("module", result.worst_module)):
        if w is not None:
            feas = ("feasible" if w["feasible"] else
                    f"infeasible from sample {w['first_infeasible_sample']}, least violation "
                    f"{w['least_violation_N']:.2f} N")
            lines.append(f"- worst {what} failure: **{w['failed']}**, H = {w['H_N']:.2f} N "
                         f"on {w['most_loaded']} at sample {w['peak_sample']} ({feas})")
    n_inf = sum(1 for r in rows if r.get("feasible") is False)
    n_err = sum(1 for r in rows if r["status"] == "error")
    n_pend = sum(1 for r in rows if r["status"] == "pending")
    lines.append(f"- {len(rows)} cases: {n_inf} infeasible within the bounds, {n_err} failed"
                 + (f", {n_pend} not run" if n_pend else ""))
    lines += ["", *markdown_table(result.columns, rows), ""]
    return "\n".join(lines)


def write_fault_report(result, out_dir) -> list[Path]:
    """``faults.csv``, ``faults.md``, ``faults.png`` and ``summary.json`` into ``out_dir``."""
    extra = {"study": "faults", "worst_leg": result.worst_leg,
             "worst_module": result.worst_module}
    return _atomic_set(Path(out_dir), {
        "faults.csv": csv_text(result.columns, result.rows),
        "faults.md": _fault_markdown(result),
        "faults.png": lambda p: fault_figure(result, p),
        "summary.json": _summary_json(result, extra)})


# ----------------------------------------------------------------------------- sizing
def _grid(result):
    st = result.study
    lays = [f"{r}x{c}" for r, c in st.layouts]
    idx = {(r["layout"], r["payload_kg"], r["speed"], r["K_N"]): r for r in result.rows}
    return st, lays, idx


def sizing_figures(result, feasibility_path, peak_path) -> None:
    """Feasibility map (both forms within the rating, min-max only, neither) and peak-force
    map (constrained H, with the min-max H below it) over layout x payload, one panel per
    speed factor and K."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    st, lays, idx = _grid(result)
    nS, nK = len(st.speed), len(st.max_mutation)
    size = (max(3.2, 1.1 * len(st.payload_kg) + 1.6), max(2.6, 0.7 * len(lays) + 1.4))
    hs = [r["constrained_H_N"] for r in result.rows if r.get("constrained_H_N") is not None]
    hs += [r["minmax_H_N"] for r in result.rows if r.get("minmax_H_N") is not None]
    for kind, path in (("feasibility", feasibility_path), ("peak", peak_path)):
        fig, axes = plt.subplots(nS, nK, figsize=(size[0] * nK + 1.2, size[1] * nS + 0.8),
                                 squeeze=False)
        if kind == "feasibility":
            cmap = ListedColormap(["0.75", "#d62728", "#ffbf00", "#2ca02c"])
            norm = BoundaryNorm([-1.5, -0.5, 0.5, 1.5, 2.5], cmap.N)
        else:
            from matplotlib.colors import LogNorm

            cmap = plt.get_cmap("magma_r")
            lo = min(hs) if hs else 1.0
            norm = LogNorm(lo, max(max(hs) if hs else 1.0, 1.01 * lo))
        for i, s in enumerate(st.speed):
            for j, K in enumerate(st.max_mutation):
                ax = axes[i][j]
                img = np.full((len(lays), len(st.payload_kg)), np.nan)
                for a, lay in enumerate(lays):
                    for b, m in enumerate(st.payload_kg):
                        r = idx.get((lay, m, s, K))
                        text, val = _cell(r, kind)
                        img[a, b] = val
                        dark = kind == "peak" and np.isfinite(val) and norm(val) > 0.55
                        ax.text(b, a, text, ha="center", va="center", fontsize=7,
                                color="white" if dark else "black")
                ax.imshow(img, cmap=cmap, norm=norm, origin="lower", aspect="auto")
                ax.set_xticks(range(len(st.payload_kg)), [f"{m:g}" for m in st.payload_kg])
                ax.set_yticks(range(len(lays)), lays)
                ax.set_xlabel("payload [kg]")
                ax.set_ylabel("layout")
                ax.set_title(f"speed x{s:g}, K = {K:g} N", fontsize=9)
        if kind == "feasibility":
            from matplotlib.patches import Patch

            fig.legend(handles=[Patch(color="#2ca02c", label="min-max and constrained <= rating"),
                                Patch(color="#ffbf00", label="min-max only"),
                                Patch(color="#d62728", label="neither"),
                                Patch(color="0.75", label="failed / not run")],
                       loc="lower center", ncol=4, fontsize=8, frameon=False)
            fig.suptitle(f"Sizing: rating {st.rating:g} N", fontsize=10)
            fig.tight_layout(rect=(0, 0.06, 1, 0.95))
        else:
            sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
            fig.tight_layout(rect=(0, 0, 0.88, 0.94))
            cax = fig.add_axes((0.9, 0.15, 0.02, 0.7))
            fig.colorbar(sm, cax=cax, label="constrained H [N] (log)")
            fig.suptitle(f"Peak force: constrained H at K (min-max H below); rating "
                         f"{st.rating:g} N", fontsize=10)
        fig.savefig(path, format="png", dpi=110)
        plt.close(fig)


def _cell(r, kind: str):
    """``(text, value)`` of one grid cell."""
    if r is None or r["status"] != "ok":
        return ("failed" if r is not None and r["status"] == "error" else "--"), \
            (-1 if kind == "feasibility" else math.nan)
    hc, hm = r.get("constrained_H_N"), r["minmax_H_N"]
    if kind == "feasibility":
        val = 2 if r["constrained_ok"] else (1 if r["minmax_ok"] else 0)
        return (f"{hc:.0f}" if hc is not None else "K infeas."), val
    if hc is None:
        return f"K infeas.\n{hm:.0f}", hm
    return f"{hc:.0f}\n{hm:.0f}", hc


def _sizing_markdown(result) -> str:
    st = result.study
    rows = result.rows
    lines = ["# Sizing study", "",
             f"Layouts {', '.join(f'{r} x {c}' for r, c in st.layouts)}; payload "
             f"{', '.join(f'{m:g}' for m in st.payload_kg)} kg (inertia scaled with the mass); "
             f"speed factors {', '.join(f'{s:g}' for s in st.speed)}; K "
             f"{', '.join(f'{k:g}' for k in st.max_mutation)} N; actuator rating "
             f"{st.rating:g} N; {len(st.trajectory)} samples at speed 1.", "",
             "`minmax_H_N`: the per-sample min-max peak force; `constrained_H_N`: min H s.t. "
             "U_t <= K over the whole trajectory; both exact, without force bounds, and "
             "compared with the rating (`*_ok`).", ""]
    ok = [r for r in rows if r["constrained_ok"]]
    if ok:
        best = min(ok, key=lambda r: (math.prod(int(v) for v in r["layout"].split("x")),
                                      r["constrained_H_N"]))
        lines.append(f"- smallest layout that meets the rating with U_t <= K in some cell: "
                     f"{best['layout']} (payload {best['payload_kg']:g} kg, speed "
                     f"x{best['speed']:g}, K = {best['K_N']:g} N: H = "
                     f"{best['constrained_H_N']:.2f} N)")
    n_err = sum(1 for r in rows if r["status"] == "error")
    lines.append(f"- {len(rows)} cells: {len(ok)} meet the rating with U_t <= K, "
                 f"{sum(1 for r in rows if r['minmax_ok'])} with the min-max allocation, "
                 f"{n_err} failed")
    lines += ["", *markdown_table(result.columns, rows), ""]
    return "\n".join(lines)


def write_sizing_report(result, out_dir) -> list[Path]:
    """``sizing.csv``, ``sizing.md``, ``sizing_feasibility.png``, ``sizing_peak.png`` and
    ``summary.json`` into ``out_dir``."""
    paths = {}

    def figures(kind):
        def render(p):
            paths[kind] = p
            if len(paths) == 2:
                sizing_figures(result, paths["feasibility"], paths["peak"])
        return render

    return _atomic_set(Path(out_dir), {
        "sizing.csv": csv_text(result.columns, result.rows),
        "sizing.md": _sizing_markdown(result),
        "sizing_feasibility.png": figures("feasibility"),
        "sizing_peak.png": figures("peak"),
        "summary.json": _summary_json(result, {"study": "sizing",
                                               "rating_N": result.study.rating})})


# ----------------------------------------------------------------------------- workspace
WORKSPACE_FILES = ("workspace.csv", "workspace.png", "summary.json")
"""What :func:`write_workspace_report` writes."""


def _workspace_units(axis: str) -> tuple[float, str]:
    return (1e3, "mm") if axis in ("x", "y", "z") else (1e3, "mrad")


def workspace_figure(result, path) -> None:
    """The capacity margin over the slice (colour), the boundary of the wrench-feasible
    workspace (margin 0, black), unreachable poses in grey."""
    plt = _pyplot()
    st = result.study
    (fu, uu), (fv, uv) = (_workspace_units(a) for a in st.axes)
    fig, ax = plt.subplots(figsize=(6.4, 5))
    m = np.ma.masked_invalid(result.margin.T)
    ax.set_facecolor("0.8")
    im = ax.pcolormesh(result.u * fu, result.v * fv, m, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label="capacity margin [N]")
    if np.nanmin(result.margin) < 0 < np.nanmax(result.margin):
        ax.contour(result.u * fu, result.v * fv, m, levels=[0.0], colors="k", linewidths=1.2)
    ax.set_xlabel(f"{st.axes[0]} from the base pose [{uu}]")
    ax.set_ylabel(f"{st.axes[1]} from the base pose [{uv}]")
    acc = "static load" if not np.any(st.acceleration) else "acceleration " + ", ".join(
        f"{a:g}" for a in st.acceleration)
    ax.set_title(f"{st.model.rows} x {st.model.cols}: wrench-feasible slice ({acc}); black: "
                 "margin 0, grey: unreachable", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_workspace_report(result, out_dir) -> list[Path]:
    """``workspace.csv`` (one row per pose), ``workspace.png`` and ``summary.json``."""
    st = result.study
    rows = []
    for i, u in enumerate(result.u):
        for j, v in enumerate(result.v):
            m = result.margin[i, j]
            rows.append({st.axes[0]: float(u), st.axes[1]: float(v),
                         "reachable": bool(result.reachable[i, j]),
                         "margin_N": None if not np.isfinite(m) else float(m),
                         "feasible": bool(result.feasible[i, j])})
    cols = (st.axes[0], st.axes[1], "reachable", "margin_N", "feasible")
    ok = np.isfinite(result.margin)
    extra = {"study": "workspace", "axes": list(st.axes),
             "ranges": [list(map(float, r)) for r in st.ranges],
             "points": [int(p) for p in st.points],
             "pose": [float(x) for x in st.pose],
             "acceleration": [float(x) for x in st.acceleration],
             "reachable": int(result.reachable.sum()), "feasible": int(result.feasible.sum()),
             "min_margin_N": float(np.min(result.margin[ok])) if ok.any() else None,
             "max_margin_N": float(np.max(result.margin[ok])) if ok.any() else None}
    return _atomic_set(Path(out_dir), {
        "workspace.csv": csv_text(cols, rows),
        "workspace.png": lambda p: workspace_figure(result, p),
        "summary.json": _summary_json(SimpleNamespace(rows=rows, engine=result.engine),
                                      extra)})
