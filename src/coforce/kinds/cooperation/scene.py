"""The scene of a cooperation run (coforce.results.scene): the arms on their bases, the held
object between their tools, the constraint forces at each tool, and each tool's desired path.

The forces are the object's on each tool in world axes, from the multipliers f through the
chain's own ``wrenches`` (J_iᵀ w_i = J_φiᵀ f).
"""

from __future__ import annotations

import numpy as np

from coforce.models.scene import arm_robot, frame_poses
from coforce.results.scene import Poses, Scene, SceneBody, SceneForce, ScenePath
from coforce.results.trajectory import Trajectory

__all__ = ["coop_scene"]


def coop_scene(setup, tr: Trajectory) -> Scene:
    plant = setup.plant
    mounts = plant.chain.mounts
    L = len(mounts)
    sizes = [m.robot.n for m in mounts]
    cuts = np.cumsum([0] + sizes)

    def part(name, i):
        a = tr.signals.get(name)
        return None if a is None else a[:, cuts[i] : cuts[i + 1]]

    robots = [
        arm_robot(
            f"robot{i + 1}",
            m.robot,
            part("q", i),
            base=m.base,
            dq=part("dq", i),
            tau=part("tau", i),
        )
        for i, m in enumerate(mounts)
    ]
    tools = np.stack([r.tool.p for r in robots])  # (L, K, 3)
    centre = tools.mean(axis=0)
    q1 = robots[0].tool.quat
    R0 = _matrix(q1[0])
    ext = np.ptp(np.einsum("ij,lj->li", R0.T, tools[:, 0]), axis=0)
    size = tuple(float(max(e, 0.05)) for e in ext)
    bodies = [SceneBody("object", "box", size, Poses(centre, q1))]
    forces = []
    if not hasattr(plant, "obj"):  # the massless object of the paper (module docstring)
        chain, qs = plant.chain, [r.q for r in robots]
        for kind, sig in (("true", "f"), ("desired", "f_d")):
            if sig in tr and tr[sig].shape[1] == chain.m:
                w = np.array(
                    [chain.wrenches(q=[q[k] for q in qs], f=tr[sig][k]) for k in range(len(tr.t))]
                )  # (K, L, 6)
                for i in range(L):
                    name = f"{'contact' if kind == 'true' else 'desired'} force on arm {i + 1}"
                    forces.append(SceneForce(name, kind, tools[i], w[:, i, :3], robot=i))
    paths = [
        ScenePath(f"robot{i + 1} desired tool path", frame_poses(m.robot, part("q_d", i), m.base).p)
        for i, m in enumerate(mounts)
        if "q_d" in tr
    ]
    return Scene(
        name=str(tr.attrs.get("scenario", "run")),
        t=tr.t,
        robots=robots,
        bodies=bodies,
        forces=forces,
        paths=paths,
    )


def _matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
