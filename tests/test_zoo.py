"""Tests of coforce.models.zoo: the arms of example-robot-data, loaded by name.

Checks against independent computations: the full (unlocked) Panda from the same URDF, the
package's SRDF reference posture, the joint axes of the loaded model, and the sampled-loop number
ρ = T·λ_max(H⁻¹K_s) that the module's docstring reports. Tests that need the package's files are
skipped when example-robot-data is not installed; the error messages are tested without it.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ModelError
from coforce.models import zoo
from coforce.models.robot import Robot


def _installed() -> bool:
    try:
        importlib.metadata.distribution(zoo.PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


# example-robot-data ships data only (no Python module to importorskip): look for its files.
needs_data = pytest.mark.skipif(
    not _installed(), reason="example-robot-data is not installed (pip install '.[robots]')"
)

NAMES = zoo.model_names()
T_S = 1e-3  # the 1 ms control period of the shipped Liu & Arimoto scenarios
# K_s of liu-arimoto-explicit.toml; for 7 joints the big-drive gain repeated (as in zoo's docstring)
K_S6 = np.array([50.0, 30.0, 50.0, 10.0, 10.0, 0.5])
K_S7 = np.array([50.0, 30.0, 50.0, 50.0, 10.0, 10.0, 0.5])
# ρ at q_rest as the docstring reports it (2 significant digits): (without, with armature)
RHO_REST = {
    "panda": (0.37, 0.16),
    "fr3": (3.1, 0.24),
    "ur3": (3.1, 0.28),
    "ur5": (0.14, 0.10),
    "ur10": (1.6, 0.094),
    "xarm7": (3.8, 0.44),
    "z1": (2.0, 1.3),
}


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    return {name: zoo.load_model(name) for name in NAMES}


def _rho(robot: Robot, K_s: np.ndarray, q: np.ndarray) -> float:
    """T·λ_max(H⁻¹K_s) = T·λ_max(K_s^½ H⁻¹ K_s^½) (a symmetric matrix, same eigenvalues)."""
    H = pin.crba(robot.model, robot.new_data(), q)
    H = np.triu(H) + np.triu(H, 1).T
    S = np.sqrt(K_s)
    return T_S * float(np.linalg.eigvalsh(S[:, None] * np.linalg.inv(H) * S[None, :]).max())


def _random_q(robot: Robot, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    m = robot.model
    lo = np.maximum(m.lowerPositionLimit, -np.pi)
    hi = np.minimum(m.upperPositionLimit, np.pi)
    return [rng.uniform(lo, hi) for _ in range(n)]


# --------------------------------------------------------------------------- the registry
def test_registry_has_the_arms_asked_for():
    assert {"panda", "ur5", "z1"} <= set(NAMES)
    assert NAMES == tuple(zoo.MODELS)
    for name, info in zoo.MODELS.items():
        assert info.name == name
        assert isinstance(info.q_rest, tuple) and isinstance(info.armature_kgm2, tuple)
        assert "chosen" in info.armature_source  # none of these values is identified


def test_model_info_is_validated():
    info = zoo.MODELS["ur5"]
    fields = {f: getattr(info, f) for f in info.__dataclass_fields__}
    with pytest.raises(ModelError, match="6 entries"):
        zoo.ModelInfo(**{**fields, "q_rest": (0.0,) * 5})
    with pytest.raises(ModelError, match=">= 0"):
        zoo.ModelInfo(**{**fields, "armature_kgm2": (-1.0,) * 6})
    with pytest.raises(ModelError, match="tool_axis"):
        zoo.ModelInfo(**{**fields, "tool_axis": "y"})


# --------------------------------------------------------------------------- errors (no package)
def test_unknown_name_lists_the_known_ones_with_a_guess():
    with pytest.raises(ModelError) as e:
        zoo.load_model("pandaa")
    msg = str(e.value)
    assert msg == (
        "unknown robot model 'pandaa' (did you mean 'panda'?); known models are: "
        + ", ".join(NAMES)
    )
    with pytest.raises(ModelError) as e:
        zoo.load_model("kuka\niiwa")
    assert "did you mean" not in str(e.value) and "\n" not in str(e.value)
    assert str(e.value).endswith("known models are: " + ", ".join(NAMES))


def test_missing_package_is_one_line(monkeypatch):
    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", not_installed)
    with pytest.raises(ModelError) as e:
        zoo.load_model("panda")
    assert str(e.value) == (
        "robot model \"panda\" needs the example-robot-data package: pip install '.[robots]'"
    )
    with pytest.raises(ModelError, match='robot model "z1" needs'):
        zoo.load_model("z1")


def test_robots_folder_found_from_the_file_list_outside_cmeel(monkeypatch, tmp_path):
    """A prefix other than pip's cmeel.prefix (e.g. a conda or system install with metadata)."""
    (tmp_path / "usr/share/example-robot-data/robots").mkdir(parents=True)

    class FakeDist:
        version = "9.9"
        files = [
            importlib.metadata.PackagePath("usr/include/example-robot-data/path.hpp"),
            importlib.metadata.PackagePath("usr/share/example-robot-data/robots/a/urdf/a.urdf"),
        ]

        def locate_file(self, path):
            return tmp_path / path

    monkeypatch.setattr(importlib.metadata, "distribution", lambda name: FakeDist())
    assert zoo.robots_folder() == tmp_path / "usr/share/example-robot-data/robots"
    FakeDist.files = FakeDist.files[:1]
    with pytest.raises(ModelError, match="has no share/example-robot-data/robots folder"):
        zoo.robots_folder("panda")


# --------------------------------------------------------------------------- loading
@needs_data
@pytest.mark.parametrize("name", NAMES)
def test_every_model_loads_as_documented(robots, name):
    info, robot = zoo.MODELS[name], robots[name]
    assert robot.name == name
    assert robot.n == info.n_joints
    assert robot.ee_frame == info.ee_frame and robot.model.existFrame(info.ee_frame)
    for joint, _ in info.locked_joints:
        assert not robot.model.existJointName(joint)  # locked: gone from the moving joints
    np.testing.assert_array_equal(robot.model.armature, info.armature_kgm2)


@needs_data
@pytest.mark.parametrize("name", NAMES)
def test_q_rest_is_within_the_joint_limits(robots, name):
    m, q = robots[name].model, np.array(zoo.MODELS[name].q_rest)
    assert q.shape == (m.nq,) and np.all(np.isfinite(q))
    assert np.all(m.lowerPositionLimit <= q) and np.all(q <= m.upperPositionLimit)


@needs_data
@pytest.mark.parametrize("name", NAMES)
def test_tool_axis_is_the_flange_axis_and_points_out(robots, name):
    """At q_rest: the last joint turns about the tool axis e (±), and the tool frame lies along +e
    from that joint's origin (the URDFs' flange conventions)."""
    robot, info = robots[name], zoo.MODELS[name]
    q = np.array(info.q_rest)
    data = robot.new_data()
    pose = robot.ee_pose(data, q)
    e = pose.rotation[:, "xyz".index(info.tool_axis)]
    axis = robot.ee_jacobian6(data, q)[3:, -1]  # ω per unit q̇_N: the last joint's axis in world
    assert abs(abs(axis @ e) - 1.0) < 1e-9
    offset = pose.translation - data.oMi[robot.model.njoints - 1].translation
    np.testing.assert_allclose(offset, (offset @ e) * e, atol=1e-9)
    assert offset @ e >= 0.0


@needs_data
def test_panda_rest_is_the_srdf_default():
    info = zoo.MODELS["panda"]
    folder = zoo.robots_folder()
    full = pin.buildModelFromUrdf(str(folder / info.urdf))
    pin.loadReferenceConfigurations(full, str(folder / "panda_description/srdf/panda.srdf"))
    q = full.referenceConfigurations["default"]
    np.testing.assert_array_equal(q[:7], info.q_rest)


@needs_data
def test_locked_panda_is_the_full_panda_with_fingers_at_zero():
    """The reduced model equals the 9-joint model at q = (q_arm, 0, 0), q̇ = (q̇_arm, 0, 0):
    H, C and G restricted to the arm's joints, the tool pose and the tool Jacobian's arm columns."""
    info = zoo.MODELS["panda"]
    locked = zoo.load_model("panda", armature=False)
    full = Robot.from_urdf(zoo.robots_folder() / info.urdf, info.ee_frame)
    assert full.n == 9 and locked.n == 7
    dl, df = locked.new_data(), full.new_data()
    rng = np.random.default_rng(7)
    for q in _random_q(locked, rng, 20):
        dq = rng.normal(size=7)
        qf, dqf = np.r_[q, 0.0, 0.0], np.r_[dq, 0.0, 0.0]
        tl, tf = locked.terms(dl, q, dq), full.terms(df, qf, dqf)
        np.testing.assert_allclose(tl.H, tf.H[:7, :7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tl.C, tf.C[:7, :7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tl.G, tf.G[:7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            locked.ee_pose(dl, q).homogeneous, full.ee_pose(df, qf).homogeneous, atol=1e-12
        )
        np.testing.assert_allclose(
            locked.ee_jacobian6(dl, q), full.ee_jacobian6(df, qf)[:, :7], rtol=0, atol=1e-12
        )


@needs_data
@pytest.mark.parametrize("name", NAMES)
def test_armature_is_on_the_diagonal_of_H_only_when_asked(robots, name):
    on, off = robots[name], zoo.load_model(name, armature=False)
    assert np.all(off.model.armature == 0.0)
    q = np.array(zoo.MODELS[name].q_rest)
    H_on = pin.crba(on.model, on.new_data(), q)
    H_off = pin.crba(off.model, off.new_data(), q)
    np.testing.assert_allclose(
        H_on - H_off, np.diag(zoo.MODELS[name].armature_kgm2), rtol=0, atol=1e-12
    )


@needs_data
def test_tool_offset_and_frame_override():
    base = zoo.load_model("ur5")
    probe = zoo.load_model("ur5", tool_offset_m=(0.0, 0.0, 0.1))
    q = np.array(zoo.MODELS["ur5"].q_rest)
    M = base.ee_pose(base.new_data(), q)
    assert probe.ee_frame == "tool" and probe.name == "ur5"
    np.testing.assert_allclose(
        probe.ee_position(probe.new_data(), q), M.translation + 0.1 * M.rotation[:, 2], atol=1e-12
    )
    flange = zoo.load_model("panda", ee_frame="panda_link8")
    assert flange.ee_frame == "panda_link8" and flange.n == 7


# --------------------------------------------------------------------------- the 1 ms number
@needs_data
@pytest.mark.parametrize("name", NAMES)
def test_sampled_loop_number_is_as_documented(robots, name):
    """ρ = T·λ_max(H⁻¹K_s) at q_rest matches the docstring (2 digits), and with the armature it
    stays below 0.5 over random postures (the Z1 at K_s/10, as documented)."""
    on, off = robots[name], zoo.load_model(name, armature=False)
    K_s = K_S6 if on.n == 6 else K_S7
    q = np.array(zoo.MODELS[name].q_rest)
    without, with_ = RHO_REST[name]
    assert _rho(off, K_s, q) == pytest.approx(without, rel=0.05)
    assert _rho(on, K_s, q) == pytest.approx(with_, rel=0.05)
    K_ok = K_s / 10 if name == "z1" else K_s
    worst = max(_rho(on, K_ok, x) for x in _random_q(on, np.random.default_rng(0), 100))
    assert worst < 0.5


@needs_data
def test_urdf_missing_from_the_installed_version(monkeypatch):
    info = zoo.MODELS["panda"]
    moved = zoo.ModelInfo(
        **{**{f: getattr(info, f) for f in info.__dataclass_fields__}, "urdf": "gone/panda.urdf"}
    )
    monkeypatch.setitem(zoo.MODELS, "panda", moved)
    with pytest.raises(ModelError, match=r"has no gone/panda\.urdf") as e:
        zoo.load_model("panda")
    assert "\n" not in str(e.value)
    assert isinstance(moved.urdf, str) and not Path(moved.urdf).is_absolute()
