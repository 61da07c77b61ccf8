"""A thin wrapper over Pinocchio: any URDF arm with a named end-effector frame.

The :class:`Robot` is immutable model data; every user (plant, each controller) makes
its own scratch with :meth:`Robot.new_data` and passes it in. Nothing is shared.

Quantities (Liu & Arimoto 1996, Sec. 2, eq. A4):
    H(q)       joint-space inertia incl. motor inertia (``model.armature``)   (N, N)
    C(q, q̇)    Pinocchio's Coriolis matrix with Ḣ − 2C skew; it *is* the paper's ½Ḣ + C  (N, N)
    G(q)       generalized gravity                                            (N,)
    p_WE       end-effector position in world                                 (3,)
    J_v, J̇_v   positional Jacobian of the end-effector and its time derivative (3, N)
"""

from __future__ import annotations

import math
import os
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from coforce.errors import ModelError

__all__ = ["Robot", "RobotTerms", "BUILTIN_ROBOTS", "reach_m"]

BUILTIN_ROBOTS = ("puma560", "planar3r")
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(slots=True)
class RobotTerms:
    """Kinematic and dynamic terms at one (q, q̇); arrays are fresh copies owned by the caller."""

    p_WE: np.ndarray  # (3,)
    J_v: np.ndarray  # (3, N)
    Jdot_v: np.ndarray  # (3, N)
    H: np.ndarray | None = None  # (N, N)
    C: np.ndarray | None = None  # (N, N), = ½Ḣ + C of (A4)
    G: np.ndarray | None = None  # (N,)


def _check_urdf_xml(path: Path) -> None:
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path}: not a URDF (XML) file: {exc}") from None
    if root.tag != "robot":
        raise ModelError(
            f"{path}: not a URDF file: the root element is <{root.tag}>, expected <robot>"
        )
    for link in root.iter("link"):  # urdfdom drops an inertia it cannot read (17 kg became 0)
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name", "?")
        mass = inertial.find("mass")
        m = _number(path, name, "inertial/mass value", None if mass is None else mass.get("value"))
        if m < 0:
            raise ModelError(f"{path}: link {name!r}: inertial/mass value must be >= 0, got {m:g}")
        inertia = inertial.find("inertia")
        if inertia is not None:
            I = {
                k: _number(path, name, f"inertial/inertia {k}", inertia.get(k, "0"))
                for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            }
            M = np.array(
                [
                    [I["ixx"], I["ixy"], I["ixz"]],
                    [I["ixy"], I["iyy"], I["iyz"]],
                    [I["ixz"], I["iyz"], I["izz"]],
                ]
            )
            lam = np.linalg.eigvalsh(M)
            if lam[0] < -1e-9 * max(1.0, abs(lam[-1])):
                raise ModelError(
                    f"{path}: link {name!r}: inertial/inertia is not positive semi-definite "
                    f"(eigenvalues {', '.join(f'{v:.3g}' for v in lam)} kg m²); a rigid body's "
                    "inertia has eigenvalues >= 0"
                )
        for tag in ("origin",):
            o = inertial.find(tag)
            if o is not None:
                for attr in ("xyz", "rpy"):
                    for v in (o.get(attr) or "0 0 0").split():
                        _number(path, name, f"inertial/origin {attr}", v)
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is None:
            continue
        name = joint.get("name", "?")
        lo = _number(path, name, "limit lower", limit.get("lower", "0"), what="joint")
        hi = _number(path, name, "limit upper", limit.get("upper", "0"), what="joint")
        if lo > hi:
            raise ModelError(
                f"{path}: joint {name!r}: limit lower ({lo:g}) is above upper ({hi:g}); "
                "give lower <= upper"
            )


@contextmanager
def _quiet_stderr():
    """File descriptor 2 (where urdfdom, a C++ library, prints) into a temporary file for the
    block; yields a list that holds, after the block, the first line printed (if any)."""
    import tempfile

    said: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            saved = os.dup(2)
        except OSError:  # no stderr to redirect
            yield said
            return
        os.dup2(tmp.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            said += [ln.strip()[:200] for ln in text.splitlines() if ln.strip()][:1]


def _number(path: Path, owner: str, field: str, text, *, what: str = "link") -> float:
    """A URDF attribute as a finite number, or ModelError naming the link (joint) and field."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v):
        raise ModelError(
            f"{path}: {what} {owner!r}: {field} must be a finite number, got {text!r:.40}"
        )
    return v


class Robot:
    """Robot model: a Pinocchio ``Model`` plus the end-effector frame.

    Build with :meth:`from_urdf` or :meth:`from_builtin`. Treat as immutable after
    construction (do not edit ``model``): controllers and plants may share a Robot,
    never a ``Data``.
    """

    def __init__(self, model: pin.Model, ee_frame: str, *, name: str = "robot"):
        if not model.existFrame(ee_frame):
            names = [f.name for f in model.frames if f.name != "universe"]
            raise ModelError(
                f"end-effector frame {ee_frame!r} not in model {name!r}; frames are: {', '.join(names)}"
            )
        if model.nq != model.nv:
            raise ModelError(
                f"model {name!r} has nq={model.nq} != nv={model.nv}; only revolute/prismatic arms are supported"
            )
        self.model = model
        self.name = name
        self.ee_frame = ee_frame
        self.ee_id = model.getFrameId(ee_frame)
        self.n = model.nv
        #: where the model came from (set by :meth:`from_urdf`; None for a model built in code):
        #: what :meth:`visual_model` reloads the geometry from
        self.urdf_path: Path | None = None
        self.locked_joints: dict[str, float] = {}
        self.package_dirs: tuple[Path, ...] = ()

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        ee_frame: str,
        *,
        armature: np.ndarray | list[float] | None = None,
        tool_offset_m: tuple[float, float, float] | None = None,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        name: str | None = None,
        locked_joints: dict[str, float] | None = None,
        package_dirs: list[str | Path] | tuple[str | Path, ...] = (),
    ) -> Robot:
        """Load a fixed-base arm from a URDF file.

        Args:
            path: URDF file.
            ee_frame: name of a frame (link or joint) in the URDF.
            armature: reflected motor inertia per joint [kg m²], added to H's diagonal.
            tool_offset_m: if given, a new frame ``tool`` at this offset (in ``ee_frame``
                axes) becomes the end-effector.
            gravity: gravity vector in world [m/s²].
            locked_joints: joint name → the value it is held at (rad or m), e.g. a gripper's
                fingers: the arm is Pinocchio's reduced model without them (their links stay,
                rigidly attached); ``armature`` then has one entry per remaining joint.
            package_dirs: folders that hold the packages a ``package://NAME/...`` mesh of the
                URDF names (for :meth:`visual_model`); the URDF's own ancestors are tried too.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        _check_urdf_xml(path)  # before urdfdom, which prints its own errors to stderr
        try:
            with _quiet_stderr() as said:  # urdfdom prints its own errors: one line is ours
                model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError with long text
            why = str(exc).splitlines()[0] if str(exc).strip() else (said or ["no reason"])[0]
            raise ModelError(f"{path}: cannot parse URDF: {why}") from None
        if locked_joints:
            model = _lock_joints(model, locked_joints, path)
        model.gravity = pin.Motion(np.array(gravity, float), np.zeros(3))
        if armature is not None:
            arm = np.asarray(armature, float)
            if arm.shape != (model.nv,) or np.any(arm < 0) or not np.all(np.isfinite(arm)):
                raise ModelError(
                    f"armature must be {model.nv} non-negative numbers, got {arm.tolist()}"
                )
            model.armature = arm
        robot_name = name or model.name or path.stem
        if not model.existFrame(ee_frame):
            names = [f.name for f in model.frames if f.name != "universe"]
            raise ModelError(
                f"{path}: end-effector frame {ee_frame!r} not found; frames are: {', '.join(names)}"
            )
        if tool_offset_m is not None:
            parent = model.frames[model.getFrameId(ee_frame)]
            placement = parent.placement * pin.SE3(np.eye(3), np.asarray(tool_offset_m, float))
            model.addFrame(
                pin.Frame(
                    "tool",
                    parent.parentJoint,
                    model.getFrameId(ee_frame),
                    placement,
                    pin.FrameType.OP_FRAME,
                )
            )
            ee_frame = "tool"
        robot = cls(model, ee_frame, name=robot_name)
        robot.urdf_path = path.resolve()
        robot.locked_joints = {k: float(v) for k, v in (locked_joints or {}).items()}
        robot.package_dirs = tuple(Path(d) for d in package_dirs)
        return robot

    @classmethod
    def from_builtin(
        cls,
        name: str = "puma560",
        *,
        armature: bool = True,
        tool_offset_m: tuple[float, float, float] | None = None,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
    ) -> Robot:
        """Load a shipped model (``puma560``, ``planar3r``); ``armature=False`` drops the motor inertia."""
        if name not in BUILTIN_ROBOTS:
            raise ModelError(
                f"unknown built-in robot {name!r}; built-in robots are: {', '.join(BUILTIN_ROBOTS)}"
            )
        folder = resources.files("coforce.models") / "assets" / name
        meta = tomllib.loads((folder / f"{name}.toml").read_text())
        arm = None
        if armature:
            arm = np.asarray(meta["motor_inertia_kgm2"]) * np.asarray(meta["gear_ratio"]) ** 2
        with resources.as_file(folder / meta["urdf"]) as urdf:
            return cls.from_urdf(
                urdf,
                meta["ee_frame"],
                armature=arm,
                tool_offset_m=tool_offset_m,
                gravity=gravity,
                name=name,
            )

    def with_payload(
        self, mass_kg: float, com_m=(0.0, 0.0, 0.0), *, frame: str | None = None
    ) -> Robot:
        """A new Robot whose model carries a point mass ``mass_kg`` rigidly attached at ``com_m``
        in the axes of ``frame`` (default: the end-effector's parent frame, e.g. the wrist flange
        for a robot built with ``tool_offset_m``). Used for the tool between a wrist force/torque
        sensor and the grasp: the plant's copy carries the true tool, each controller's copy its
        own estimate. A frame ``payload_com`` marks the point. ``self`` is left unchanged."""
        if not (np.isfinite(mass_kg) and mass_kg >= 0):
            raise ModelError(f"payload mass must be a finite number >= 0 kg, got {mass_kg}")
        model = pin.Model(self.model)  # a copy; the original stays immutable
        ref = model.frames[self.ee_id].parentFrame if frame is None else model.getFrameId(frame)
        if frame is not None and not model.existFrame(frame):
            raise ModelError(f"payload frame {frame!r} not in model {self.name!r}")
        parent = model.frames[ref]
        placement = parent.placement * pin.SE3(
            np.eye(3), np.asarray(com_m, float)
        )  # in the joint's frame
        if mass_kg > 0:
            model.appendBodyToJoint(
                parent.parentJoint,
                pin.Inertia(float(mass_kg), np.zeros(3), np.zeros((3, 3))),
                placement,
            )
        model.addFrame(
            pin.Frame("payload_com", parent.parentJoint, ref, placement, pin.FrameType.OP_FRAME)
        )
        out = Robot(model, self.ee_frame, name=self.name)
        out.urdf_path, out.locked_joints = self.urdf_path, dict(self.locked_joints)
        out.package_dirs = self.package_dirs
        return out

    def visual_model(self) -> tuple[pin.Model, pin.GeometryModel]:
        """The arm's look: a kinematic ``pin.Model`` with the same moving joints as ``model`` (in
        the same order, so ``q`` drives it as is; locked joints held at their values) and the
        URDF's ``<visual>`` geometry (``pin.GeometryModel``; meshes keep their file paths, with
        ``package://`` resolved through ``package_dirs`` and the URDF's own folders). Pose the
        geometry with ``pin.forwardKinematics`` + ``pin.updateGeometryPlacements``. The tool
        and payload frames of ``model`` do not change it. A robot not loaded from a URDF file
        raises ModelError."""
        if self.urdf_path is None:
            raise ModelError(f"robot {self.name!r} was not loaded from a URDF file: no visuals")
        path = self.urdf_path
        dirs = [str(d) for d in self.package_dirs] + [str(p) for p in path.parents]
        try:
            full = pin.buildModelFromUrdf(str(path))
            geom = pin.buildGeomFromUrdf(
                full, str(path), pin.GeometryType.VISUAL, package_dirs=dirs
            )
        except Exception as exc:
            raise ModelError(
                f"{path}: cannot load the visual geometry: {str(exc).splitlines()[0]}"
            ) from None
        if not self.locked_joints:
            return full, geom
        q_ref = pin.neutral(full)
        ids = []
        for name, value in self.locked_joints.items():
            j = full.getJointId(name)
            q_ref[full.joints[j].idx_q] = value
            ids.append(j)
        model, (geom,) = pin.buildReducedModel(full, [geom], sorted(ids), q_ref)
        return model, geom

    # ----------------------------------------------------------------- evaluation
    def new_data(self) -> pin.Data:
        """A fresh scratch ``Data``; never share one between plant and controllers."""
        return self.model.createData()

    def ee_position(self, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """p_WE(q), shape (3,)."""
        pin.forwardKinematics(self.model, data, q)
        return pin.updateFramePlacement(self.model, data, self.ee_id).translation.copy()

    def ee_pose(self, data: pin.Data, q: np.ndarray) -> pin.SE3:
        """Pose of the end-effector in world (a copy)."""
        pin.forwardKinematics(self.model, data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, data, self.ee_id))

    def ee_jacobian6(self, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """Spatial Jacobian [v; ω] of the end-effector, world-aligned axes, shape (6, N)."""
        return pin.computeFrameJacobian(self.model, data, q, self.ee_id, _LWA)

    def ee_jacobian6_rate(
        self, data: pin.Data, q: np.ndarray, dq: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J, J̇) of the end-effector, world-aligned axes, each (6, N); [ẍ; ω̇] = J q̈ + J̇ q̇."""
        pin.computeJointJacobiansTimeVariation(self.model, data, q, dq)
        pin.updateFramePlacement(self.model, data, self.ee_id)
        J6 = pin.getFrameJacobian(self.model, data, self.ee_id, _LWA).copy()
        return J6, pin.getFrameJacobianTimeVariation(self.model, data, self.ee_id, _LWA).copy()

    def terms(
        self, data: pin.Data, q: np.ndarray, dq: np.ndarray, *, dynamics: bool = True
    ) -> RobotTerms:
        """All terms the controllers and the plant need at (q, q̇).

        ``J̇_v`` is the linear part of Pinocchio's frame Jacobian time variation in the
        LOCAL_WORLD_ALIGNED convention, so that ``ẍ_E = J_v q̈ + J̇_v q̇`` (tested by finite
        differences in tests/test_robot.py). The arrays are owned by the caller (Pinocchio's
        bindings return copies, not views of ``data``).
        """
        model = self.model
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # forward kinematics, J and J̇
        p_WE = pin.updateFramePlacement(model, data, self.ee_id).translation.copy()
        J6 = pin.getFrameJacobian(model, data, self.ee_id, _LWA)
        dJ6 = pin.getFrameJacobianTimeVariation(model, data, self.ee_id, _LWA)
        out = RobotTerms(p_WE=p_WE, J_v=J6[:3], Jdot_v=dJ6[:3])
        if dynamics:
            out.H = pin.crba(model, data, q)  # (A4) H(q), armature included
            out.C = pin.computeCoriolisMatrix(model, data, q, dq)  # (A4) ½Ḣ + C
            out.G = pin.computeGeneralizedGravity(model, data, q)  # (A4) G(q)
        return out


def reach_m(robot: Robot) -> float:
    """An upper bound on the distance from the arm's base to its end-effector (the sum of its link
    lengths, tool included); inf for an arm with a joint that is not revolute."""
    m = robot.model
    names = [m.joints[j].shortname() for j in range(1, m.njoints)]
    if not all(n.startswith(("JointModelR", "JointModelRevolute")) for n in names):
        return math.inf
    links = sum(
        float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(1, m.njoints)
    )
    return links + float(np.linalg.norm(m.frames[robot.ee_id].placement.translation))


def _lock_joints(model: pin.Model, locked: dict[str, float], path: Path) -> pin.Model:
    """The model without the ``locked`` joints, each held at its value (Pinocchio's
    ``buildReducedModel``); one-degree-of-freedom joints only, within their limits."""
    movable = [model.names[j] for j in range(1, model.njoints)]
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        if not model.existJointName(name):
            raise ModelError(
                f"{path}: locked joint {name!r} not found; joints are: {', '.join(movable)}"
            )
        j = model.getJointId(name)
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ModelError(
                f"{path}: locked joint {name!r} has {model.joints[j].nq} coordinates; only "
                "one-degree-of-freedom joints (revolute, prismatic) can be locked"
            )
        i = model.joints[j].idx_q
        lo, hi = model.lowerPositionLimit[i], model.upperPositionLimit[i]
        v = float(value)
        if not math.isfinite(v) or (lo < hi and not lo - 1e-12 <= v <= hi + 1e-12):
            raise ModelError(
                f"{path}: locked joint {name!r} must be held within its limits "
                f"[{lo:.6g}, {hi:.6g}], got {value!r}"
            )
        q_ref[i] = v
        ids.append(j)
    if len(ids) == model.njoints - 1:
        raise ModelError(f"{path}: every joint is locked; at least one must move")
    return pin.buildReducedModel(model, sorted(ids), q_ref)
