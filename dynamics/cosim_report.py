"""Files of a co-simulation: the CSV of every sample, a JSON summary and the two figures (the
analogs of the paper's Figs 6 and 7), and those of an open-loop run."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .textfile import write_files, write_text_atomic
from .trajectory import POSE_COLUMNS, csv_writer

__all__ = ["write_cosim", "write_open_loop", "COSIM_FILES", "OPEN_LOOP_FILES"]

COSIM_FILES = ("cosim.csv", "cosim.json", "fig_cosim_pose.png", "fig_cosim_forces.png")
OPEN_LOOP_FILES = ("open_loop.csv", "open_loop.json", "fig_open_loop.png")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _write_json(path: Path, data: dict) -> None:
    write_text_atomic(path, _json_text(data))


def _json_text(data: dict) -> str:
    return json.dumps(data, indent=2) + "\n"


def _png(fig):
    """A writer of ``fig`` as PNG to a binary stream (the figure is closed after)."""
    def write(fh) -> None:
        try:
            fig.savefig(fh, format="png", dpi=110)
        finally:
            _plt().close(fig)

    return write


def write_cosim(result, out_dir: str | os.PathLike, source: str = "",
                prefix: str = "cosim") -> list[Path]:
    """Write ``<prefix>.csv``, ``<prefix>.json`` and the figures ``fig_<prefix>_pose.png``
    (simulated pose against the trajectory, Fig 6) and ``fig_<prefix>_forces.png`` (the
    motion-driven legs' forces against the allocated ones, Fig 7) into ``out_dir``.

    ``source`` says where the forces came from (recorded in the JSON). A diverged run
    (``result.diverged``) is reported over the samples it reached, and its JSON states the
    divergence in ``diverged`` and ``failures``. Every file is written or none: the folder
    (created with its parents when missing) is removed again if it was created here and a
    write fails.
    """
    out = Path(out_dir)
    header = ["t", *POSE_COLUMNS, *(f"{c}_ref" for c in POSE_COLUMNS), "position_error",
              "attitude_error"]
    for lab in result.labels:
        header += [f"{lab}_sim", f"{lab}_alloc"]
    forces = np.empty((result.t.size, 2 * len(result.labels)))
    forces[:, 0::2] = result.forces_sim
    forces[:, 1::2] = result.forces_alloc
    data = np.column_stack([result.t, result.pose, result.pose_ref, result.position_error,
                            result.attitude_error, forces])
    paths = [out / f"{prefix}.csv", out / f"{prefix}.json", out / f"fig_{prefix}_pose.png",
             out / f"fig_{prefix}_forces.png"]
    summary = {"source": source, **result.summary(), "passed": result.passed,
               "failures": result.failures()}
    with write_files(out) as files:
        files.write(paths[0], csv_writer(header, data))
        files.write(paths[1], _json_text(summary))
        files.write(paths[2], _png(_pose_figure(result)), binary=True)
        files.write(paths[3], _png(_force_figure(result)), binary=True)
    return paths


def _six_panels(t, ref, sim, err, titles, err_label, labels, suptitle):
    """2 x 3 panels: ``ref`` (wide grey) and ``sim`` (dashed) of each column, and ``err`` on
    a red twin axis; ``labels`` names the two curves. Returns the figure."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for i, ax in enumerate(axes.ravel()):
        ax.plot(t, ref[:, i], lw=2.5, color="0.7", label=labels[0])
        ax.plot(t, sim[:, i], lw=1, ls="--", color="C0", label=labels[1])
        ax.set_title(titles[i], fontsize=10)
        ax.grid(alpha=0.3)
        tw = ax.twinx()
        tw.plot(t, err[:, i], lw=0.8, color="C3")
        tw.tick_params(axis="y", colors="C3", labelsize=7)
        tw.set_ylabel(err_label(i), color="C3", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(suptitle, fontsize=11)
    fig.tight_layout()
    return fig


def _diverged(result) -> str:
    """The title line of a diverged run ("" for a complete one)."""
    return f"\n{result.diverged[0].upper()}{result.diverged[1:]}" if result.diverged else ""


def _pose_figure(result):
    units = ("mm", "mm", "mm", "mrad", "mrad", "mrad")
    s = result.summary()
    what = (f": max position error {s['max_position_error_m'] * 1e6:.2f} µm, attitude "
            f"{s['max_attitude_error_rad'] * 1e6:.2f} µrad" if result.t.size else "")
    return _six_panels(result.t, 1e3 * result.pose_ref, 1e3 * result.pose,
                       1e6 * (result.pose - result.pose_ref),
                       [f"{c} [{u}]" for c, u in zip(POSE_COLUMNS, units, strict=True)],
                       lambda i: f"error [{'µm' if i < 3 else 'µrad'}]",
                       ("trajectory", "MuJoCo"),
                       f"Simulated pose against the trajectory{what}{_diverged(result)}")


def _force_figure(result):
    s = result.summary()
    what = (f" (max error {max(s['force_error_max_N']):.3g} N = "
            f"{100 * s['force_error_max_relative']:.3f} % of max |F|)" if result.t.size else "")
    return _six_panels(result.t, result.forces_alloc, result.forces_sim, result.force_error,
                       [f"{lab} [N]" for lab in result.labels], lambda i: "error [N]",
                       ("allocated", "MuJoCo (motion-driven)"),
                       f"Motion-driven legs: forces MuJoCo needs against the allocated "
                       f"ones{what}{_diverged(result)}")


def write_open_loop(result, out_dir: str | os.PathLike, source: str = "",
                    prefix: str = "open_loop") -> list[Path]:
    """Write ``<prefix>.csv`` (time, drift), ``<prefix>.json`` and ``fig_<prefix>.png``
    (every file or none, as :func:`write_cosim`)."""
    out = Path(out_dir)
    paths = [out / f"{prefix}.csv", out / f"{prefix}.json", out / f"fig_{prefix}.png"]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    ok = result.drift > 0
    ax.semilogy(result.t[ok], result.drift[ok], label="MuJoCo, every leg driven by force")
    if result.drift_time is not None and np.isfinite(result.predicted_rate):
        t_end = result.drift_time
        tt = np.linspace(0.5 * t_end, t_end, 50)
        ax.semilogy(tt, result.drift_limit * np.exp(result.predicted_rate * (tt - t_end)),
                    ls="--", color="C3",
                    label=f"linearised model: {result.predicted_rate:.2f} /s")
    ax.axhline(result.drift_limit, color="0.5", lw=0.8)
    ax.set_xlabel("t from the first sample [s]")
    ax.set_ylabel("position drift of P [m]")
    ax.set_title(f"Open loop: growth {result.growth_rate:.2f} /s{_diverged(result)}",
                 fontsize=11)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with write_files(out) as files:
            files.write(paths[0], csv_writer(["t", "drift"],
                                             np.column_stack([result.t, result.drift])))
            files.write(paths[1], _json_text({"source": source, **result.summary()}))
            files.write(paths[2], _png(fig), binary=True)
    finally:
        plt.close(fig)
    return paths
