"""Animations of a run, from its ``trajectory.h5`` only (animated GIF, Pillow; no ffmpeg needed).

- rigid grasp: the load (disk and orientation mark), the robots at their grasp points and the
  contact forces as arrows, top view;
- single arm on the moving plane: the tool point and the tilting plane's trace in the x-z plane
  (the plane turns about y, Liu & Arimoto 1996, Sec. 7), with the desired circle's trace;
- dual-arm box: top view of the two grasp points, the box between them and the forces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["animate_run"]


def _frames(n: int, frames: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(frames, n)).astype(int))


def _force_arrows(ax, x0: np.ndarray, f0: np.ndarray, scale: float):
    """The forces on the load as arrows at the grasp points (first frame; x, y only)."""
    return ax.quiver(
        x0[:, 0],
        x0[:, 1],
        f0[:, 0],
        f0[:, 1],
        angles="xy",
        scale_units="xy",
        scale=1 / scale,
        color="C3",
    )


def animate_run(folder: Path, *, frames: int = 50, fps: int = 10, progress=None) -> Path | None:
    """Write ``folder/figures/animation.gif`` for a run folder; None when its kind has no view.
    ``progress(i, n)``: told each frame as it is drawn (i of n)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    from coforce.results.figures import save_figure
    from coforce.results.run_folder import read_trajectory

    folder = Path(folder)
    try:
        tr = read_trajectory(folder / "trajectory.h5")
    except (OSError, KeyError):
        return None
    if len(tr) < 2:
        return None
    idx = _frames(len(tr), frames)
    fig, ax = plt.subplots(figsize=(5, 5), constrained_layout=True)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    if "x_c" in tr and "x" in tr:  # planar rigid grasp
        xc, x, f = tr["x_c"], tr["x"].reshape(len(tr), -1, 2), tr["f"].reshape(len(tr), -1, 2)
        R = float(np.max(np.linalg.norm(x[0] - xc[0, 1:3], axis=1)))
        lo, hi = np.min(x.reshape(-1, 2), axis=0) - 2 * R, np.max(x.reshape(-1, 2), axis=0) + 2 * R
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        disk = plt.Circle((0, 0), R, fc="#cde", ec="k")
        ax.add_patch(disk)
        (mark,) = ax.plot([], [], "k-", lw=2)
        (robots,) = ax.plot([], [], "o", color="C1", ms=8)
        (path,) = ax.plot([], [], "C0-", lw=0.8)
        scale = 0.5 * R / max(1e-9, float(np.max(np.abs(f))))
        arrows = _force_arrows(ax, x[0], f[0], scale)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")

        def draw(k):
            th, px, py = xc[k]
            disk.center = (px, py)
            mark.set_data([px, px + R * np.cos(th)], [py, py + R * np.sin(th)])
            robots.set_data(x[k, :, 0], x[k, :, 1])
            path.set_data(xc[: k + 1, 1], xc[: k + 1, 2])
            arrows.set_offsets(x[k])
            arrows.set_UVC(f[k, :, 0], f[k, :, 1])
            ax.set_title(
                f"{folder.name}: t = {tr.t[k]:.2f} s (arrows: forces on the load)", fontsize=8
            )
    elif "box_p" in tr:  # the dual-arm box, top view
        x, f = tr["x"].reshape(len(tr), -1, 3), tr["f"].reshape(len(tr), -1, 3)
        pts = x.reshape(-1, 3)
        ax.set_xlim(pts[:, 0].min() - 0.1, pts[:, 0].max() + 0.1)
        ax.set_ylim(pts[:, 1].min() - 0.1, pts[:, 1].max() + 0.1)
        (box,) = ax.plot([], [], "-", color="#789", lw=8, solid_capstyle="butt")
        (grips,) = ax.plot([], [], "o", color="C1", ms=8)
        scale = 0.1 / max(1e-9, float(np.max(np.abs(f[..., :2]))))
        arrows = _force_arrows(ax, x[0], f[0], scale)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")

        def draw(k):
            box.set_data(x[k, :, 0], x[k, :, 1])
            grips.set_data(x[k, :, 0], x[k, :, 1])
            arrows.set_offsets(x[k, :, :2])
            arrows.set_UVC(f[k, :, 0], f[k, :, 1])
            ax.set_title(
                f"{folder.name}: t = {tr.t[k]:.2f} s, top view (arrows: forces on the box)",
                fontsize=8,
            )
    elif "p_WE" in tr and "phi" in tr:  # the arm on the tilting plane (x-z plane)
        p = tr["p_WE"]
        import tomllib

        sc = tomllib.loads((folder / "scenario.toml").read_text())
        s = sc.get("surface", {})
        if s.get("type", "tilting_plane") != "tilting_plane":
            plt.close(fig)
            return None
        from coforce.models.surfaces import TiltingPlane

        plane = TiltingPlane(
            center=tuple(s.get("center_m", (0.55, 0.0, 0.2))),
            alpha0_rad=s.get("alpha0_rad", np.pi / 4),
            amplitude_rad=s.get("amplitude_rad", np.pi / 12),
            omega_rad_s=s.get("omega_rad_s", np.pi),
        )
        c = np.asarray(plane.center)
        ax.set_xlim(c[0] - 0.2, c[0] + 0.2)
        ax.set_ylim(c[2] - 0.2, c[2] + 0.2)
        (line,) = ax.plot([], [], "k-", lw=2)
        (tool,) = ax.plot([], [], "o", color="C1", ms=8)
        (trace,) = ax.plot([], [], "C0-", lw=0.8)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")

        def draw(k):
            n, _, _ = plane.normal(float(tr.t[k]))
            tang = np.array([n[2], -n[0]])  # in the x-z plane, along the surface
            line.set_data(
                [c[0] - 0.2 * tang[0], c[0] + 0.2 * tang[0]],
                [c[2] - 0.2 * tang[1], c[2] + 0.2 * tang[1]],
            )
            tool.set_data([p[k, 0]], [p[k, 2]])
            trace.set_data(p[: k + 1, 0], p[: k + 1, 2])
            ax.set_title(
                f"{folder.name}: t = {tr.t[k]:.2f} s (the plane's trace and the tool, x-z)",
                fontsize=8,
            )
    else:
        plt.close(fig)
        return None
    out = folder / "figures" / "animation.gif"
    out.parent.mkdir(exist_ok=True)
    anim = FuncAnimation(fig, draw, frames=list(idx), interval=1000 / fps)

    def save(path: Path) -> None:
        from coforce.results.atomic import staged_file

        # staged as every file of a run folder: a stop while drawing leaves no part of a GIF
        with staged_file(path) as tmp:
            anim.save(tmp, writer=PillowWriter(fps=fps), progress_callback=progress)

    return save_figure(fig, out, save=save)
