"""Figures from trajectories (Trajectory in, PNG out). Never simulates."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from coforce.results.figures import save_figure  # noqa: E402
from coforce.results.trajectory import Trajectory  # noqa: E402

__all__ = ["plot_run", "plot_comparison", "plot_franka"]


def _joint_errors(ax, tr: Trajectory, title: str):
    e = tr["q"] - tr["q_d"]
    for i in range(e.shape[1]):
        ax.plot(tr.t, e[:, i], lw=1.0, label=f"Δq{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint error Δq [rad]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(ncol=3, fontsize=7, loc="upper right")


def _force(ax, tr: Trajectory, title: str):
    ax.plot(tr.t, tr["f"][:, 0], lw=1.2, label="f (true, after update)")
    if np.any(tr["f_meas"] != tr["f"]):
        ax.plot(tr.t, tr["f_meas"][:, 0], lw=0.8, alpha=0.6, label="f measured (before update)")
    ax.plot(tr.t, tr["f_d"][:, 0], "k--", lw=1.0, label="f_d")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("normal force [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _log_errors(ax, tr: Trajectory, title: str):
    eq = np.max(np.abs(tr["q"] - tr["q_d"]), axis=1)
    ef = np.max(np.abs(tr["f"] - tr["f_d"]), axis=1)
    ax.semilogy(tr.t, eq, label="max |Δq| [rad]")
    ax.semilogy(tr.t, ef, label="|Δf| [N]")
    if np.all(np.isfinite(tr["V"])):
        ax.semilogy(tr.t, np.maximum(tr["V"], 1e-300), label="V [J]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("errors [rad], [N] and V [J] (log)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)


def plot_run(tr: Trajectory, folder: Path, *, name: str) -> list[Path]:
    """Figures of one run into ``folder`` (joint errors, force, log-scale errors and V)."""
    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    _joint_errors(axes[0], tr, f"{name}: joint errors")
    _force(axes[1], tr, f"{name}: contact force")
    _log_errors(axes[2], tr, f"{name}: errors and V (log)")
    path = folder / "overview.png"
    save_figure(fig, path, dpi=110)
    return [path]


def plot_comparison(
    runs: dict[str, Trajectory], path: Path, *, window_s: float = 2.0, title: str = ""
) -> Path:
    """Side-by-side figure like the paper's Figs. 2–3: joint errors, contact force against f_d,
    force error, and log-scale force error (rows), one column per run, first ``window_s``."""
    cols = len(runs)
    fig, axes = plt.subplots(
        4, cols, figsize=(6 * cols, 13), constrained_layout=True, squeeze=False, sharey="row"
    )
    for j, (name, tr) in enumerate(runs.items()):
        k = tr.t <= window_s + 1e-12
        sub = tr.truncated(int(np.sum(k)))
        _joint_errors(axes[0, j], sub, f"{name}: joint errors")
        _force(axes[1, j], sub, f"{name}: contact force")
        df = sub["f"][:, 0] - sub["f_d"][:, 0]
        axes[2, j].plot(sub.t, df, lw=1.2)
        axes[2, j].set_ylabel("force error Δf [N]")
        axes[2, j].set_xlabel("t [s]")
        axes[2, j].set_title(f"{name}: force error")
        axes[2, j].grid(alpha=0.3)
        axes[3, j].semilogy(sub.t, np.abs(df), lw=1.0)
        axes[3, j].set_ylabel("|Δf| [N] (log)")
        axes[3, j].set_xlabel("t [s]")
        axes[3, j].grid(alpha=0.3, which="both")
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=100)
    return path


def plot_franka(tr: Trajectory, folder: Path, *, name: str) -> list[Path]:
    """A run on a Franka: joint errors; the simulator's contact force, the estimate the law read
    and f_d; the tool's distance from the modelled surface; each cycle's period and compute time."""
    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), constrained_layout=True)
    _joint_errors(axes[0, 0], tr, f"{name}: joint errors")
    ax = axes[0, 1]
    ax.plot(tr.t, tr["f"][:, 0], lw=1.2, label="f (simulator, server side)")
    ax.plot(tr.t, tr["f_meas"][:, 0], lw=0.8, alpha=0.7, label="f estimated (what the law read)")
    ax.plot(tr.t, tr["f_d"][:, 0], "k--", lw=1.0, label="f_d")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("normal force [N]")
    ax.set_title(f"{name}: contact force")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    ax.plot(tr.t, 1e3 * tr["phi"][:, 0], lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tool to modelled surface, phi [mm]")
    ax.set_title(f"{name}: constraint residual (coforce's model, robot time)")
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    ax.plot(tr.t, tr["period_ms"], lw=0.6, label="period, readOnce to readOnce [ms]")
    ax.plot(tr.t, 1e-3 * tr["compute_us"], lw=0.6, label="compute: estimate and law [ms]")
    ax.axhline(1.5, color="r", ls=":", lw=1.0, label="late (1.5 ms)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[ms]")
    ax.set_title(f"{name}: timing of each cycle")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    path = folder / "overview.png"
    save_figure(fig, path, dpi=110)
    return [path]
