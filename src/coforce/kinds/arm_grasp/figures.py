"""Figures of the dual-arm box experiment (the rigid-grasp paper, Sec. IV): the paper's Fig. 15
and a run overview."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_identification(ident: dict, path: Path, *, title: str) -> None:
    """Singular values of [g_1 … g_k] against k (the paper's Fig. 15), position- and force-based."""
    plt = _plt()
    from coforce.identify.squeeze import singular_value_history

    sv = ident["singular_values"]
    svf, _, _ = singular_value_history(ident["F"])
    k = np.arange(1, sv.shape[0] + 1)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for j in range(sv.shape[1]):
        ax[0].semilogy(k, np.maximum(sv[:, j], 1e-6), "o-", ms=3, label=f"σ{j + 1}")
        ax[1].semilogy(k, np.maximum(svf[:, j], 1e-6), "o-", ms=3, label=f"σ{j + 1}")
    m = ident["metrics"]
    ax[0].set_title(
        f"{title}: singular values of [g_1 … g_k] (positions; Fig. 15)\n"
        f"dim = {m['squeeze_dim_estimated']}, line within {m['squeeze_line_angle_deg']:.2f}° of the true line",
        fontsize=9,
    )
    ax[1].set_title(
        "the same from the wrist sensors' forces\n"
        f"line within {m['force_squeeze_line_angle_deg']:.2f}°; tool axes {m['tool_axis_angle_deg']:.2f}° off",
        fontsize=9,
    )
    from matplotlib.ticker import MaxNLocator

    for a in ax:
        a.set_xlabel("number of experiments k")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))  # a count
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    ax[0].set_ylabel("singular value [N]")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_move(
    tr,
    squeeze_des_N: float,
    path: Path,
    *,
    title: str,
    estimate: str = "noise, filter lag, bias, tool-mass error",
) -> None:
    """Box position, squeeze force (true and each arm's estimate along the line) and weld gap."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    p = tr["box_p"] - tr["box_p"][0]
    for j, lab in enumerate("xyz"):
        ax[0].plot(tr.t, p[:, j] * 1e3, label=f"box {lab}")
    xd = tr["x_des"]
    for j, lab in ((0, "x"), (1, "y")):
        ax[0].plot(
            tr.t,
            (0.5 * (xd[:, j] + xd[:, 3 + j]) - 0.5 * (xd[0, j] + xd[0, 3 + j])) * 1e3,
            "k--",
            lw=0.8,
            label=f"mean of the arms' targets, {lab}",
        )
    ax[0].set_title(f"{title}: box displacement [mm]")
    ax[0].legend(fontsize=7)
    ax[1].plot(tr.t, tr["squeeze_N"], label="true squeeze σ")
    ax[1].axhline(squeeze_des_N, color="k", ls="--", lw=0.8, label="setpoint σ_d")
    ax[1].set_title("internal (squeeze) force along the contact line [N]")
    ax[1].legend(fontsize=7)
    ax[2].plot(
        tr.t, np.linalg.norm((tr["f_hat"] - tr["f"]).reshape(len(tr), -1, 3), axis=2), lw=0.7
    )
    ax[2].set_title(
        f"|f̂_i − f_i|: each arm's force-estimate error [N]\n({estimate})",
        fontsize=9,
    )
    for a in ax:
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
