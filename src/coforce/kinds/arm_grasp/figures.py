"""Figures of the dual-arm box experiment (the rigid-grasp paper, Sec. IV): the paper's Fig. 15
and a run overview."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coforce.results.figures import save_figure, singular_value_lines


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_identification(
    ident: dict, path: Path, *, title: str, forces: str = "the wrist sensors' forces"
) -> None:
    """Singular values of [g_1 … g_k] against k (the paper's Fig. 15), position- and force-based;
    ``forces`` says what the force-based panel's forces are (wrist sensors, an observer…)."""
    plt = _plt()
    from coforce.identify.squeeze import singular_value_history

    sv = ident["singular_values"]
    svf, _, _ = singular_value_history(ident["F"])
    k = np.arange(1, sv.shape[0] + 1)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for a, s in ((ax[0], sv), (ax[1], svf)):
        singular_value_lines(a, k, s, floor=1e-6)
    m = ident["metrics"]
    ax[0].set_title(
        f"{title}: singular values of [g_1 … g_k] (positions; Fig. 15)\n"
        f"dim = {m['squeeze_dim_estimated']}, line within {m['squeeze_line_angle_deg']:.2f}° of the true line",
        fontsize=9,
    )
    ax[1].set_title(
        f"the same from {forces}\n"
        f"line within {m['force_squeeze_line_angle_deg']:.2f}°; tool axes {m['tool_axis_angle_deg']:.2f}° off",
        fontsize=9,
    )
    from matplotlib.ticker import MaxNLocator

    for a in ax:
        a.set_xlabel("number of experiments k")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))  # a count
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    for a in ax:
        a.set_ylabel("singular value [N]")
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=100)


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
        ax[0].plot(tr.t, p[:, j] * 1e3, color=f"C{j}", label=f"box {lab}")
    xd = tr["x_des"]
    for j, lab in ((0, "x"), (1, "y")):  # each target in its coordinate's colour
        ax[0].plot(
            tr.t,
            (0.5 * (xd[:, j] + xd[:, 3 + j]) - 0.5 * (xd[0, j] + xd[0, 3 + j])) * 1e3,
            "--",
            color=f"C{j}",
            lw=0.8,
            label=f"mean of the arms' targets, {lab}",
        )
    ax[0].set_title(f"{title}: box displacement [mm]")
    ax[0].set_ylabel("displacement from the start [mm]")
    ax[0].legend(fontsize=7)
    ax[1].plot(tr.t, tr["squeeze_N"], label="true squeeze σ")
    ax[1].axhline(squeeze_des_N, color="k", ls="--", lw=0.8, label="setpoint σ_d")
    ax[1].set_title("internal (squeeze) force along the contact line [N]")
    ax[1].set_ylabel("squeeze σ [N]")
    ax[1].legend(fontsize=7)
    err = np.linalg.norm((tr["f_hat"] - tr["f"]).reshape(len(tr), -1, 3), axis=2)
    for i in range(err.shape[1]):
        ax[2].plot(tr.t, err[:, i], color=f"C{i}", lw=0.7, label=f"arm {i + 1}")
    ax[2].set_title(
        f"|f̂_i − f_i|: each arm's force-estimate error [N]\n({estimate})",
        fontsize=9,
    )
    ax[2].set_ylabel("|f̂_i − f_i| [N]")
    ax[2].legend(fontsize=7)
    for a in ax:
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=100)
