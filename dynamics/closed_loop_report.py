"""Files of a closed-loop run: the CSV of every control tick, a JSON summary and two figures
(tracking errors; force mutation and null-space rate)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .cosim_report import _json_text, _plt, _png
from .textfile import write_files
from .trajectory import csv_writer

__all__ = ["write_closed_loop", "CLOSED_LOOP_FILES"]

CLOSED_LOOP_FILES = ("closed_loop.csv", "closed_loop.json", "fig_closed_loop_error.png",
                     "fig_closed_loop_forces.png")

_HEADER = ["t", "e_x_um", "e_y_um", "e_z_um", "e_phi_x_urad", "e_phi_y_urad", "e_phi_z_urad",
           "position_error_um", "attitude_error_urad", "mutation_N", "null_rate_N_per_s",
           "wrench_error_fx_N", "wrench_error_fy_N", "wrench_error_fz_N",
           "wrench_error_mx_Nm", "wrench_error_my_Nm", "wrench_error_mz_Nm", "latency_us"]


def write_closed_loop(result, out_dir: str | os.PathLike, source: str = "",
                      reference=None, prefix: str = "closed_loop") -> list[Path]:
    """Write ``<prefix>.csv`` (one row per control tick, the columns of ``_HEADER``: errors in
    µm and µrad), ``<prefix>.json`` (the summary; with a failure, also the intact
    ``reference`` run's), ``fig_<prefix>_error.png`` and ``fig_<prefix>_forces.png`` into
    ``out_dir``; every file or none (:func:`dynamics.textfile.write_files`)."""
    out = Path(out_dir)
    scale = np.array([1e6] * 6)
    data = np.column_stack([result.t, result.pose_error * scale, result.position_error * 1e6,
                            result.attitude_error * 1e6, result.mutation, result.null_rate,
                            result.wrench_error, result.latency * 1e6])
    summary = {"source": source, **result.summary(reference)}
    if reference is not None:
        summary["intact"] = reference.summary()
    paths = [out / f"{prefix}.csv", out / f"{prefix}.json", out / f"fig_{prefix}_error.png",
             out / f"fig_{prefix}_forces.png"]
    with write_files(out) as files:
        files.write(paths[0], csv_writer(_HEADER, data))
        files.write(paths[1], _json_text(summary))
        files.write(paths[2], _png(_error_figure(result, reference)), binary=True)
        files.write(paths[3], _png(_force_figure(result)), binary=True)
    return paths


def _title(result, what: str) -> str:
    stop = f"\n{result.stopped[0].upper()}{result.stopped[1:]}" if result.stopped else ""
    fail = ""
    if result.failure is not None:
        f = result.failure
        fail = (f"; leg {f.leg} fails at {f.time:g} s" + (
            f", dropped after {f.detection_delay * 1e3:g} ms" if f.reallocate else
            ", never dropped"))
    return f"Closed loop, {result.policy}: {what}{fail}{stop}"


def _error_figure(result, reference=None):
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, y, ylab in ((axes[0], result.position_error * 1e6, "position error [µm]"),
                        (axes[1], result.attitude_error * 1e6, "attitude error [µrad]")):
        ax.semilogy(result.t, np.maximum(y, 1e-6), lw=0.8, color="C0", label=result.policy)
        ax.set_ylabel(ylab)
        ax.grid(alpha=0.3)
    if reference is not None:
        axes[0].semilogy(reference.t, np.maximum(reference.position_error * 1e6, 1e-6), lw=0.8,
                         color="0.5",
                     label="intact")
        axes[1].semilogy(reference.t, np.maximum(reference.attitude_error * 1e6, 1e-6), lw=0.8,
                         color="0.5")
        axes[0].legend(fontsize=8)
    axes[1].set_xlabel("t [s]")
    s = result.summary(reference)
    what = (f"after the first second max {s['position_error_max_um']:.3g} µm, "
            f"{s['attitude_error_max_urad']:.3g} µrad" if result.t.size else "no tick")
    fig.suptitle(_title(result, what), fontsize=10)
    fig.tight_layout()
    return fig


def _force_figure(result):
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axes[0].semilogy(result.t[1:], np.maximum(result.mutation[1:], 1e-9), lw=0.8)
    axes[0].set_ylabel("max |Δu| per tick [N]")
    axes[1].semilogy(result.t[1:], np.maximum(result.null_rate[1:], 1e-9), lw=0.8, color="C1")
    axes[1].set_ylabel("null-space force rate [N/s]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(_title(result, "force mutation and null-space rate of the commands"),
                 fontsize=10)
    fig.tight_layout()
    return fig
