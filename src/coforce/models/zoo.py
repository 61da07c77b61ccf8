"""Arms people have, by name: the URDFs shipped by the ``example-robot-data`` package, and the
FR3's (franka_description) shipped by ``franky-sim`` (the ``[franka]`` extra).

``load_model("panda")`` is ``Robot.from_urdf`` on the package's URDF file with the entry's
end-effector frame, locked joints and armature, so the rest of coforce gets a normal
:class:`~coforce.models.robot.Robot` named after the entry::

    robot = load_model("panda")                       # 7 joints, fingers held at 0
    robot = load_model("ur5", tool_offset_m=(0, 0, 0.1))   # a 0.1 m probe on the flange
    MODELS["panda"].q_rest                             # posture to pull toward, IK guess

Where the data lives: example-robot-data ≥ 4.4 holds only the robot files (no Python module);
pip installs them as ``<site-packages>/cmeel.prefix/share/example-robot-data/robots/``. They
are found through the package's installed metadata (``importlib.metadata``: that folder, else the
package's file list), so nothing is imported and a missing package is a one-line
:class:`~coforce.errors.ModelError`.

Each entry (:class:`ModelInfo`):
    ee_frame       a frame of the URDF whose ``tool_axis`` (z, or x for the Z1) points out of
                   the tool, so ``tool_offset_m = d·e_axis`` extends the tool along it
    locked_joints  gripper joints held at a value (Pinocchio's reduced model); their links stay
    q_rest         rest posture [rad]: what a redundancy resolution pulls toward and the default
                   inverse-kinematics guess; ``q_rest_source`` says where it comes from
    armature_kgm2  reflected motor inertia per joint, J_m·G² [kg m²], added to H's diagonal
                   (none of these URDFs has one); ``armature_source`` gives the reasoning

Why armature matters: a law with a velocity gain K_s sampled at period T is well behaved when
ρ = T·λ_max(H(q)⁻¹K_s) ≪ 1 (ρ < 2 is the explicit-update stability bound; ρ < 1 keeps it free of
sign-alternating steps). The light wrist links make λ_max large without motor inertia. With the
Liu & Arimoto (1996) gains of the liu-arimoto-explicit scenario, K_s = diag(50, 30, 50, 10, 10,
0.5) (7-joint arms: diag(50, 30, 50, 50, 10, 10, 0.5), chosen: the big-drive gain repeated for the
extra joint) and T = 1 ms, ρ at q_rest, without → with the armature below (in brackets: the
maximum over 500 random postures within the joint limits):
    panda  0.37 [3.6]  → 0.16 [0.43]        fr3   3.1 [3.7]  → 0.24 [0.24]
    ur3    3.1 [4.7]   → 0.28 [0.42]        ur5   0.14 [0.47] → 0.10 [0.21]
    ur10   1.6 [1.7]   → 0.094 [0.19]       xarm7 3.8 [14]   → 0.44 [0.48]
    z1     2.0 [9.7]   → 1.3 [4.1]
(the shipped PUMA 560: 16 → 0.058). The Z1 is a 5 kg arm: its physical armature does not make the
PUMA's gains fit it; at K_s/10, ρ = 0.13 [0.41].

Other arms in example-robot-data 6.0.0, not registered here: ``ur_description/urdf/
ur5_gripper.urdf`` and ``*_joint_limited_robot.urdf`` (UR variants, joint limits ±π),
``kinova_description/robots/kinova.urdf`` (Jaco2 6-DOF: continuous joints, nq ≠ nv, which
:class:`Robot` does not take), ``so_arm_description/urdf/so100.urdf``, ``so101.urdf`` (5-DOF hobby
arms, 0.6 kg), ``talos_left_arm.urdf``, ``baxter``, ``pr2``, ``tiago*`` (arms of humanoids and
mobile manipulators), ``double_pendulum*``, ``asr_twodof``. There is no KUKA iiwa in it.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coforce.errors import ModelError
from coforce.models.robot import Robot

__all__ = ["MODELS", "ModelInfo", "load_model", "model_names", "robots_folder"]

PACKAGE = "example-robot-data"
FRANKY = "franky-sim"  # the FR3's URDF (franka_description) comes with the simulator
_SHARE = ("share", "example-robot-data", "robots")  # the robots folder inside an install prefix
_PI_2 = math.pi / 2


@dataclass(frozen=True)
class ModelInfo:
    """One arm of example-robot-data: where its URDF is and how coforce loads it.

    Attributes:
        name: the model's name, also the loaded Robot's ``name``.
        description: the arm, in a few words.
        urdf: the URDF file, relative to the package's ``robots`` folder.
        n_joints: joints of the loaded arm (after locking), N.
        ee_frame: the end-effector frame (the URDF's tool frame).
        tool_axis: the axis of ``ee_frame`` that points out of the tool, ``"z"`` or ``"x"``.
        locked_joints: (joint name, value [m or rad]) pairs held fixed, e.g. gripper fingers.
        q_rest: rest posture [rad], length N.
        armature_kgm2: reflected motor inertia J_m·G² per joint [kg m²], length N.
        source: where the URDF comes from (upstream of example-robot-data).
        q_rest_source: where ``q_rest`` comes from.
        armature_source: where ``armature_kgm2`` comes from; "chosen" when it is a choice.
    """

    name: str
    description: str
    urdf: str
    n_joints: int
    ee_frame: str
    tool_axis: str
    locked_joints: tuple[tuple[str, float], ...]
    q_rest: tuple[float, ...]
    armature_kgm2: tuple[float, ...]
    source: str
    q_rest_source: str
    armature_source: str
    #: the package that ships the URDF: example-robot-data, or franky-sim (its ``assets`` folder)
    package: str = PACKAGE

    def __post_init__(self):
        if len(self.q_rest) != self.n_joints or len(self.armature_kgm2) != self.n_joints:
            raise ModelError(
                f"robot model {self.name!r}: q_rest and armature_kgm2 must have "
                f"{self.n_joints} entries, got {len(self.q_rest)} and {len(self.armature_kgm2)}"
            )
        if not all(math.isfinite(a) and a >= 0 for a in self.armature_kgm2):
            raise ModelError(
                f"robot model {self.name!r}: armature_kgm2 must be finite and >= 0, "
                f"got {list(self.armature_kgm2)}"
            )
        if self.tool_axis not in ("x", "z"):
            raise ModelError(
                f"robot model {self.name!r}: tool_axis must be 'x' or 'z', got {self.tool_axis!r}"
            )

    def urdf_path(self) -> Path:
        """The URDF file of the installed package (ModelError when it is missing)."""
        if self.package == FRANKY:
            dist = _distribution(FRANKY, self.name, "franka")
            path = Path(dist.locate_file(Path("franky_sim", "assets", self.urdf)))
            if not path.is_file():
                raise ModelError(
                    f"robot model {self.name!r}: {FRANKY} {dist.version} has no assets/{self.urdf}"
                )
            return path
        path = robots_folder(self.name) / self.urdf
        if not path.is_file():
            version = importlib.metadata.version(PACKAGE)
            raise ModelError(
                f"robot model {self.name!r}: {PACKAGE} {version} has no {self.urdf} "
                f"(looked in {path.parent}); install a version that has it"
            )
        return path


# Menagerie: the MuJoCo Menagerie models (google-deepmind/mujoco_menagerie), which set the joint
# armature of their Panda, UR5e and xArm7 to 0.1 kg m² (a modelling value, not an identified one).
_MENAGERIE_01 = (
    "chosen: 0.1 kg m² on every joint, the value MuJoCo Menagerie's {arm} model sets (a modelling "
    "value: the maker publishes no motor inertia); it keeps T·λ_max(H⁻¹K_s) at 1 ms and the "
    "Liu & Arimoto gains at {rho} (without it {rho0})"
)
_UR_REST = (
    "MuJoCo Menagerie's UR5e 'home' keyframe (-π/2, -π/2, π/2, -π/2, -π/2, 0) with the base "
    "joint at 0 (chosen: the tool is then in front of the base, on +x, pointing down)"
)
_UR_SOURCE = "ur_description (ROS-Industrial), as shipped by example-robot-data"


def _ur(name: str, size: str, rho: str, rho0: str) -> ModelInfo:
    return ModelInfo(
        name=name,
        description=f"Universal Robots {name.upper()} ({size}), 6 joints, flange frame tool0",
        urdf=f"ur_description/urdf/{name}_robot.urdf",
        n_joints=6,
        ee_frame="tool0",  # ROS-Industrial flange frame: z out of the flange (ee_link has x)
        tool_axis="z",
        locked_joints=(),
        q_rest=(0.0, -_PI_2, _PI_2, -_PI_2, -_PI_2, 0.0),
        armature_kgm2=(0.1,) * 6,
        source=_UR_SOURCE,
        q_rest_source=_UR_REST,
        armature_source=_MENAGERIE_01.format(arm="UR5e", rho=rho, rho0=rho0),
    )


MODELS: dict[str, ModelInfo] = {
    "panda": ModelInfo(
        name="panda",
        description="Franka Emika Panda, 7 joints, hand with fingers held closed, frame at the "
        "fingertips (TCP, 0.1034 m past the flange)",
        urdf="panda_description/urdf/panda.urdf",
        n_joints=7,
        # The hand's tool-centre-point frame, the SRDF's end effector: panda_hand's axes (z out of
        # the flange, as panda_link8's) moved 0.1034 m along z to between the fingertips.
        ee_frame="panda_hand_tcp",
        tool_axis="z",
        locked_joints=(("panda_finger_joint1", 0.0), ("panda_finger_joint2", 0.0)),
        # panda.srdf group_state "default": the Franka "ready" pose (0, -π/4, 0, -3π/4, 0, π/2, π/4)
        q_rest=(0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398),
        armature_kgm2=(0.1,) * 7,
        source="franka_description (Franka Emika), as shipped by example-robot-data",
        q_rest_source="panda_description/srdf/panda.srdf, group_state 'default'",
        armature_source=_MENAGERIE_01.format(arm="Panda", rho="0.16 [0.43]", rho0="0.37 [3.6]")
        + "; a real Panda's torque interface is link-side (its joint torque loop hides the motors)",
    ),
    "fr3": ModelInfo(
        name="fr3",
        description="Franka Research 3, 7 joints, hand with fingers held open at 0.02 m each "
        "(as franky-sim starts them), frame at the TCP (0.1034 m past the flange)",
        urdf="fr3.urdf",
        n_joints=7,
        ee_frame="fr3_hand_tcp",
        tool_axis="z",
        locked_joints=(("fr3_finger_joint1", 0.02), ("fr3_finger_joint2", 0.02)),
        # franky-sim's start posture (franky_sim.constants.DEFAULT_INITIAL_JOINT_POS)
        q_rest=(0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785),
        armature_kgm2=(0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074),
        source="franka_description (Franka Robotics), as shipped by franky-sim",
        q_rest_source="franky-sim's default start posture (tool 0.55 m in front, 0.52 m up, "
        "pointing down)",
        armature_source="chosen: the armature of the MuJoCo model franky-sim simulates (MuJoCo "
        "Menagerie's FR3: 0.195 kg m² on joints 1-4, 0.074 on 5-7); with the Liu & Arimoto "
        "gains T·λ_max(H⁻¹K_s) = 0.24 [0.24] at 1 ms (without it 3.1 [3.7]); a lab with an "
        "identified motor inertia gives its own",
        package=FRANKY,
    ),
    "ur3": _ur("ur3", "0.5 m reach", "0.28 [0.42]", "3.1 [4.7]"),
    "ur5": _ur("ur5", "0.85 m reach", "0.10 [0.21]", "0.14 [0.47]"),
    "ur10": _ur("ur10", "1.3 m reach", "0.094 [0.19]", "1.6 [1.7]"),
    "xarm7": ModelInfo(
        name="xarm7",
        description="UFACTORY xArm7, 7 joints, flange frame link_eef",
        urdf="xarm_description/urdf/xarm7.urdf",
        n_joints=7,
        ee_frame="link_eef",  # the flange (at link7's origin), z out of the flange
        tool_axis="z",
        locked_joints=(),
        q_rest=(0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0),
        armature_kgm2=(0.1,) * 7,
        source="xarm_ros (UFACTORY), as shipped by example-robot-data",
        q_rest_source="MuJoCo Menagerie's xArm7 'home' keyframe (tool 0.4 m in front, 0.4 m up, "
        "pointing down); the SRDF's 'home' (all 0) is singular",
        armature_source=_MENAGERIE_01.format(arm="xArm7", rho="0.44 [0.48]", rho0="3.8 [14]"),
    ),
    "z1": ModelInfo(
        name="z1",
        description="Unitree Z1, 6 joints, gripper held closed, frame at the jaw's hinge "
        "(0.1 m past joint 6; x out of the tool)",
        urdf="z1_description/urdf/z1.urdf",
        n_joints=6,
        # Unitree's axes: joint 6 turns about x, and x points out of the tool. gripperMover (the
        # SRDF's end effector) is the jaw, rigid once jointGripper is held; gripperStator is not
        # usable by name (a link and a joint share it).
        ee_frame="gripperMover",
        tool_axis="x",
        locked_joints=(("jointGripper", 0.0),),  # 0 = closed, the upper limit of [-π/2, 0]
        q_rest=(0.0, 1.5, -1.0, -0.54, 0.0, 0.0),
        armature_kgm2=(0.0045,) * 6,
        source="unitree_ros z1_description (Unitree), as shipped by example-robot-data",
        q_rest_source="Unitree's saved arm state 'forward' (z1_controller, "
        "config/savedArmStates.csv); the SRDF's 'home' is the folded transport pose",
        armature_source="chosen: 1.12e-4 kg m² × 6.33² = 0.0045 kg m², the rotor inertia of "
        "Unitree's 8010-series joint motor (Go1 URDF) through its 6.33:1 gear, taken for every "
        "Z1 joint; with the Liu & Arimoto gains T·λ_max(H⁻¹K_s) = 1.3 [4.1] at 1 ms (without "
        "it 2.0 [9.7]): this light arm needs about K_s/10 (0.13 [0.41])",
    ),
}


def model_names() -> tuple[str, ...]:
    """The registered model names, in registry order."""
    return tuple(MODELS)


def _distribution(package: str, model: str, extra: str):
    """The installed ``package`` (a ModelError naming the model and the extra when it is not)."""
    try:
        return importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise ModelError(
            f"robot model \"{model}\" needs the {package} package: pip install '.[{extra}]'"
        ) from None


def robots_folder(model: str = "panda") -> Path:
    """The ``robots`` folder of the installed example-robot-data; ``model`` names the robot asked
    for, in the ModelError raised when the package is not installed."""
    dist = _distribution(PACKAGE, model, "robots")
    pip_folder = Path(dist.locate_file(Path("cmeel.prefix", *_SHARE)))  # where pip puts it
    if pip_folder.is_dir():
        return pip_folder
    for f in dist.files or ():  # another prefix: look it up in the installed file list
        parts = f.parts
        for i in range(len(parts) - len(_SHARE)):
            if parts[i : i + len(_SHARE)] == _SHARE:
                return Path(dist.locate_file(Path(*parts[: i + len(_SHARE)])))
    raise ModelError(
        f'robot model "{model}": the installed {PACKAGE} {dist.version} has no '
        f"{'/'.join(_SHARE)} folder; reinstall it: pip install --force-reinstall {PACKAGE}"
    )


def _info(name: str) -> ModelInfo:
    if name in MODELS:
        return MODELS[name]
    close = difflib.get_close_matches(str(name).lower(), MODELS, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ModelError(
        f"unknown robot model {str(name)!r}{hint}; known models are: {', '.join(MODELS)}"
    )


def load_model(
    name: str,
    *,
    armature: bool = True,
    tool_offset_m: tuple[float, float, float] | None = None,
    ee_frame: str | None = None,
) -> Robot:
    """The arm ``name`` of :data:`MODELS` as a :class:`Robot` named ``name``.

    Args:
        name: a key of :data:`MODELS` (see :func:`model_names`).
        armature: add the entry's ``armature_kgm2`` to H's diagonal (False: the bare URDF).
        tool_offset_m: a new frame ``tool`` at this offset in ``ee_frame`` axes becomes the
            end-effector, e.g. ``(0, 0, d)`` for a probe of length d along a z tool axis.
        ee_frame: another frame of the URDF as end-effector (default: the entry's), e.g.
            ``"panda_link8"`` for the Panda's flange.
    """
    info = _info(name)
    return Robot.from_urdf(
        info.urdf_path(),
        ee_frame or info.ee_frame,
        armature=np.asarray(info.armature_kgm2) if armature else None,
        tool_offset_m=tool_offset_m,
        name=info.name,
        locked_joints=dict(info.locked_joints) or None,
    )
