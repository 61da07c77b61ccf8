"""The scenes of runs (coforce.results.scene, the kinds' ``scene``): each checked against an
independent computation of the same quantity — the plant's logged positions, the surface's
constraint, the object's balance of forces."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ScenarioError
from coforce.kinds.scene import load_scene
from coforce.models.scene import surface_patch, thin
from coforce.models.surfaces import TiltingPlane
from coforce.results.run_folder import read_trajectory
from coforce.results.scene import Poses, quat_from_matrix


def _unit_quats(scene):
    poses = [r.tool for r in scene.robots] + [b.pose for b in scene.bodies]
    poses += [s.frame for s in scene.surfaces]
    for p in poses:
        assert len(p) in (len(scene.t), 1) or any(len(p) == len(s.t) for s in scene.surfaces)
        np.testing.assert_allclose(np.linalg.norm(p.quat, axis=1), 1.0, atol=1e-12)


def test_quaternion_of_random_rotations():
    rng = np.random.default_rng(3)
    for _ in range(200):
        R = pin.Quaternion(rng.standard_normal(4)).normalized().matrix()
        w, x, y, z = quat_from_matrix(R)
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).matrix(), R, atol=1e-12)
        assert w >= 0


def test_surface_patch_lies_on_the_surface():
    plane = TiltingPlane()
    t = np.array([0.0, 0.37, 1.2])
    s = surface_patch(plane, t, np.array([0.5, 0.0, 0.2]), 0.2, grid=7)
    assert s.vertices.shape == (3, 49, 3) and s.faces.max() == 48
    for k, tk in enumerate(t):
        phi = np.array([plane.phi(v, tk)[0] for v in s.vertices[k]])
        assert np.max(np.abs(phi)) < 1e-8
        n = s.frame.quat[k]
        R = pin.Quaternion(*n).matrix()
        g = plane.grad_x(s.frame.p[k], tk)[0]
        np.testing.assert_allclose(R[:, 2], g / np.linalg.norm(g), atol=1e-9)
    # the plane tilts: the meshes at different times differ
    assert np.max(np.abs(s.vertices[0] - s.vertices[2])) > 1e-3


def test_thin_keeps_ends_and_rate():
    t = np.arange(0, 2.0005, 0.001)
    k = thin(t, 25.0)
    assert k[0] == 0 and k[-1] == len(t) - 1
    assert np.all(np.diff(t[k])[:-1] >= 0.04 - 1e-9)
    assert len(k) == 51


def test_liu_arimoto_scene(short_runs):
    folder = short_runs["liu-arimoto-explicit"]
    sc, tr = load_scene(folder), read_trajectory(folder / "trajectory.h5")
    (arm,) = sc.robots
    # the tool's poses from the logged q agree with the plant's own end-effector positions
    np.testing.assert_allclose(arm.tool.p, tr["p_WE"], atol=1e-9)
    np.testing.assert_array_equal(arm.q, tr["q"])
    assert arm.joint_names == tuple(f"joint{i}" for i in range(1, 7))
    forces = {f.kind: f for f in sc.forces}
    assert set(forces) == {"true", "measured", "desired"}
    np.testing.assert_allclose(np.linalg.norm(forces["true"].vector, axis=1), np.abs(tr["f"][:, 0]))
    (surf,) = sc.surfaces
    assert surf.t[0] == tr.t[0] and surf.t[-1] == tr.t[-1]
    # the tool is on the surface at the meshes' times: within the mesh's span, near its frame
    k = np.searchsorted(tr.t, surf.t)
    n = np.array([pin.Quaternion(*q).matrix()[:, 2] for q in surf.frame.quat])
    gap = np.einsum("ij,ij->i", arm.tool.p[k] - surf.frame.p, n)
    assert np.max(np.abs(gap)) < 1e-3
    assert sc.paths and sc.paths[0].points.shape == (len(tr.t), 3)
    _unit_quats(sc)


def test_cooperation_scene(short_runs):
    folder = short_runs["cooperation-puma-explicit"]
    sc, tr = load_scene(folder), read_trajectory(folder / "trajectory.h5")
    assert [r.name for r in sc.robots] == ["robot1", "robot2"]
    np.testing.assert_array_equal(np.hstack([r.q for r in sc.robots]), tr["q"])
    # a rigid grasp: the tools keep their distance (the constraint the plant holds)
    d = np.linalg.norm(sc.robots[0].tool.p - sc.robots[1].tool.p, axis=1)
    assert np.ptp(d) < 1e-4
    # a massless object: the forces on the two tools balance
    true = [f for f in sc.forces if f.kind == "true"]
    assert len(true) == 2
    np.testing.assert_allclose(true[0].vector + true[1].vector, 0.0, atol=1e-9)
    assert np.max(np.linalg.norm(true[0].vector, axis=1)) > 1.0
    _unit_quats(sc)


def test_rigid_grasp_scene(short_runs):
    folder = short_runs["rigid-grasp-trapezoid"]
    sc, tr = load_scene(folder), read_trajectory(folder / "trajectory.h5")
    assert sc.planar and len(sc.robots) == 3
    x = np.hstack([r.tool.p[:, :2] for r in sc.robots])
    np.testing.assert_array_equal(x, tr["x"])
    (load,) = sc.bodies
    np.testing.assert_array_equal(load.pose.p[:, :2], tr["x_c"][:, 1:3])
    theta = 2 * np.arctan2(load.pose.quat[:, 3], load.pose.quat[:, 0])
    np.testing.assert_allclose(theta, tr["x_c"][:, 0], atol=1e-12)
    _unit_quats(sc)


def test_arm_grasp_scene(short_runs):
    folder = short_runs["dual-puma-box-move"]
    sc, tr = load_scene(folder), read_trajectory(folder / "trajectory.h5")
    # the tools' poses from q (the controllers' models) are the plant's logged grasp points
    np.testing.assert_allclose(np.hstack([r.tool.p for r in sc.robots]), tr["x"], atol=1e-9)
    (box,) = sc.bodies
    np.testing.assert_array_equal(box.pose.p, tr["box_p"])
    # the box lies between the grasp points
    mid = 0.5 * (sc.robots[0].tool.p + sc.robots[1].tool.p)
    assert np.max(np.linalg.norm(mid - box.pose.p, axis=1)) < 0.05
    _unit_quats(sc)


def test_not_a_run_folder(tmp_path):
    with pytest.raises(ScenarioError, match="not a run folder: scenario.toml is missing"):
        load_scene(tmp_path)


def test_poses_refuse_mismatched_lengths():
    with pytest.raises(ValueError):
        Poses(np.zeros((3, 3)), np.zeros((2, 4)))
