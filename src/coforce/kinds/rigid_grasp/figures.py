"""Figures of rigid-grasp runs (the paper's Figs. 3–12 in kind). Trajectory in, PNG out."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from coforce.results.figures import save_figure, singular_value_lines  # noqa: E402
from coforce.results.trajectory import Trajectory  # noqa: E402

__all__ = ["plot_grasp_run", "plot_singular_values", "plot_speed_study"]


def plot_grasp_run(tr: Trajectory, folder: Path, *, name: str, load_radius_m: float) -> list[Path]:
    """Load motion with robot positions; contact-force magnitude and angle; tracking error."""
    folder.mkdir(parents=True, exist_ok=True)
    n = tr["contact_angle_deg"].shape[1]
    xc, xd, x = tr["x_c"], tr["x_c_des"], tr["x"].reshape(len(tr), n, 2)
    fig, ax = plt.subplots(1, 4, figsize=(20, 4.6), constrained_layout=True)
    a = ax[0]
    a.plot(xd[:, 1], xd[:, 2], "k--", lw=1, label="load centre, desired")
    a.plot(xc[:, 1], xc[:, 2], "C0", lw=1.5, label="load centre")
    for i in range(n):  # C0 is the load centre's
        a.plot(x[:, i, 0], x[:, i, 1], color=f"C{i + 1}", lw=0.8, alpha=0.7, label=f"robot {i + 1}")
    for k in np.linspace(0, len(tr) - 1, 5).astype(int):
        a.add_patch(
            plt.Circle((xc[k, 1], xc[k, 2]), load_radius_m, fill=False, color="0.6", lw=0.8)
        )
        a.plot(*np.append(x[k], x[k, :1], axis=0).T, "o-", color="0.4", ms=3, lw=0.6)
        a.plot(
            [xc[k, 1], xc[k, 1] + load_radius_m * np.cos(xc[k, 0])],
            [xc[k, 2], xc[k, 2] + load_radius_m * np.sin(xc[k, 0])],
            color="C3",
            lw=1,
        )
    a.set_aspect("equal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_title(f"{name}: load and robots (bar: load orientation)")
    a.legend(fontsize=7)
    mag = np.linalg.norm(tr["f"].reshape(len(tr), n, 2), axis=2)
    for i in range(n):
        ax[1].plot(tr.t, mag[:, i], label=f"|f{i + 1}|")
    ax[1].plot(
        tr.t,
        np.linalg.norm(tr["f_des"].reshape(len(tr), n, 2), axis=2)[:, 0],
        "k--",
        lw=1,
        label="|f_des,1|",
    )
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("contact force magnitude [N]")
    ax[1].set_title("contact forces")
    ax[1].legend(fontsize=7)
    for i in range(n):
        ax[2].plot(tr.t, tr["contact_angle_deg"][:, i], label=f"robot {i + 1}")
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("angle to the inward normal [deg]")
    ax[2].set_title("deviation from the contact normals")
    ax[2].legend(fontsize=7)
    err = np.linalg.norm(xc[:, 1:3] - xd[:, 1:3], axis=1)
    ax[3].plot(tr.t, err * 1000, label="load position error [mm]")
    ax[3].plot(tr.t, np.degrees(xc[:, 0] - xd[:, 0]), label="load angle error [deg]")
    ax[3].set_xlabel("t [s]")
    ax[3].set_ylabel("error [mm] (position), [deg] (angle)")
    ax[3].set_title("load tracking error")
    ax[3].legend(fontsize=7)
    for a in ax[1:]:
        a.grid(alpha=0.3)
    path = folder / "overview.png"
    save_figure(fig, path, dpi=100)
    return [path]


def plot_singular_values(
    singular_values: np.ndarray, path: Path, *, title: str, true_dim: int
) -> Path:
    """Singular values of [g_1 … g_k] against k (the paper's Fig. 3 / Fig. 15)."""
    K, m = singular_values.shape
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    k = np.arange(1, K + 1)
    # below 1e-12 of the largest: zero up to rounding (the first experiments have fewer σ too)
    floor = 1e-12 * max(float(np.max(singular_values)), 1e-300)
    singular_value_lines(
        ax, k, singular_values, floor=floor, style=lambda j: "o-" if j < true_dim else "s--"
    )
    ax.set_xlabel("number of infeasible-setpoint experiments")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # a count
    ax.set_ylabel("singular values of [K_p Δx_1 … K_p Δx_k] [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return path


def _plain_log_ticks(axis, *, at=None) -> None:
    """Plain numbers on a log axis (0.5, 1, 2, 5 rather than 5×10⁻¹): ticks at ``at`` or at
    1, 2 and 5 per decade, no minor labels."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(FixedLocator(at) if at is not None else LogLocator(subs=(1, 2, 5)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def plot_speed_study(rows: list[dict], path: Path) -> Path:
    """Force regulation error and final error against move time, both control schemes."""
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    floor_mm = 0.01  # the log scale needs a floor: a load exactly on its goal is drawn here
    for scheme, mark in (
        ("decentralized", "o-"),
        ("leader-follower", "s--"),
        ("leader-follower (best-tuned)", "^:"),
    ):
        rr = sorted((r for r in rows if r["scheme"] == scheme), key=lambda r: r["move_time_s"])
        t = [r["move_time_s"] for r in rr]
        ax[0].loglog(t, [r["max_force_deviation_N"] or np.nan for r in rr], mark, label=scheme)
        ax[1].loglog(
            t,
            [
                max(1e3 * r["final_load_position_error_m"], floor_mm)
                if r["final_load_position_error_m"] is not None
                else np.nan
                for r in rr
            ],
            mark,
            label=scheme,
        )
    times = sorted({r["move_time_s"] for r in rows})
    ax[0].set_xlabel("move time of the 0.32 m trapezoid [s] (shorter = faster)")
    ax[0].set_ylabel("max ‖f − f_des‖ during the move [N]")
    ax[1].set_xlabel("move time [s] (shorter = faster)")
    ax[1].set_ylabel("final load position error [mm]")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
        _plain_log_ticks(a.xaxis, at=times)
        _plain_log_ticks(a.yaxis)
        a.invert_xaxis()
    ax[0].set_title("force regulation vs motion speed")
    ax[1].set_title(f"motion accuracy vs motion speed (floored at {floor_mm:g} mm)")
    return save_figure(fig, path, dpi=110)
