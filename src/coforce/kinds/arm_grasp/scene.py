"""The scene of an arm-grasp run (coforce.results.scene): both arms on their bases, the box
between the grasp points, each arm's force on the box (true, and its own estimate), and the
desired grasp paths.

Chosen: the box is drawn as long as its nominal grasp points are apart and 8 cm across (its
shape beyond the grasp points is not part of the model, only its mass and inertia), in world
axes at the start (box_rotvec is log R R₀ᵀ with R₀ the start's world-aligned box).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from coforce.models.scene import arm_robot
from coforce.results.scene import Poses, Scene, SceneBody, SceneForce, ScenePath
from coforce.results.trajectory import Trajectory

__all__ = ["arm_grasp_scene"]


def arm_grasp_scene(setup, tr: Trajectory) -> Scene:
    setup = getattr(setup, "setup", None) or setup  # two Franka arms: coforce's set-up of them
    mounts = setup.mounts
    sizes = [m.robot.n for m in mounts]
    cuts = np.cumsum([0] + sizes)

    def part(name, i, width=None):
        a = tr.signals.get(name)
        if a is None:
            return None
        return a[:, cuts[i] : cuts[i + 1]] if width is None else a[:, width * i : width * (i + 1)]

    robots = [
        arm_robot(
            f"robot{i + 1}",
            setup.ctl_robots[i],
            part("q", i),
            base=m.base,
            dq=part("dq", i),
            tau=part("tau", i),
        )
        for i, m in enumerate(mounts)
        if "q" in tr
    ]
    bodies = []
    length = 2.0 * float(setup.sc.box.half_length_m)
    if "box_p" in tr:
        R = [pin.exp3(np.asarray(w, float)) for w in tr["box_rotvec"]]
        bodies.append(
            SceneBody("box", "box", (length, 0.08, 0.08), Poses.from_matrices(tr["box_p"], R))
        )
    forces = []
    grasp = [part("x", i, 3) for i in range(2)] if "x" in tr else [r.tool.p for r in robots]
    for name, kind, sig in (
        ("force on the box", "true", "f"),
        ("its own estimate", "measured", "f_hat"),
    ):
        if sig in tr and grasp and all(g is not None for g in grasp):
            for i in range(2):
                forces.append(
                    SceneForce(f"robot{i + 1} {name}", kind, grasp[i], part(sig, i, 3), i)
                )
    paths = [
        ScenePath(f"robot{i + 1} desired grasp path", part("x_des", i, 3))
        for i in range(2)
        if "x_des" in tr
    ]
    return Scene(
        name=str(tr.attrs.get("scenario", "run")),
        t=tr.t,
        robots=robots,
        bodies=bodies,
        forces=forces,
        paths=paths,
    )
