"""An independent plant: the same controllers against MuJoCo (optional, ``pip install '.[mujoco]'``).

MuJoCo's contacts and equality constraints are *soft* (a spring-damper set by ``solref``), where
coforce's plant is rigid (KKT). So the two agree up to the contact compliance: the cross-check
(coforce.kinds.crosscheck) runs both and reports the differences against stated bounds.

**The arm** (``arm_model``): the Pinocchio model is written out as MJCF body by body (joint
placements, axes, inertias about the centre of mass, and the reflected motor inertia as MuJoCo's
joint ``armature``, which has the same meaning). A small sphere at the tool point (radius ``r``)
touches a plate (a box: MuJoCo allows planes only on static bodies) on a driven hinge that follows the surface's motion law α(t) (A39); the
plane is placed r below the surface, so the sphere's centre is on coforce's surface when they
touch. Frictionless (condim 1). The force is read from a MuJoCo ``force`` sensor at a site on a
probe body of 1 ng between the wrist and the sphere (too light to change the dynamics: the
exported model's forward dynamics equal Pinocchio's to 1e-7, tested), projected on the normal.

**MuJoCo rejects physically impossible inertias** (principal moments that break the triangle
inequality A + B ≥ C). The textbook PUMA 560 has two (:func:`mujoco_compatible`):

- link 1 has no mass and only I_zz = 0.35 kg·m². It turns about its own z axis only, so I_xx and
  I_yy never enter the dynamics. We set them to I_zz/2 and give it a 1 µg mass on the axis. This
  changes nothing.
- link 3's moments (0.0125, 0.066, 0.086) kg·m² break the inequality by 0.0075 kg·m². We raise
  the two smaller ones by half that (plus 1e-6) each: the nearest valid body. This *does*
  change the dynamics, slightly. The cross-check therefore runs coforce's plant and the
  controller with the same corrected model, so that it compares simulators, not models.

**The planar load** (``grasp_model``): the load has three joints (x, y, rotation about z) with the
paper's damping B_c. Each point robot has two slide joints and mass m_i. Each robot's point is
welded to its grasp point by a ``connect`` equality. Motors apply F_i, and f_i is read from the
equality's constraint force. No gravity: the motion is horizontal.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from coforce.models.robot import Robot

__all__ = [
    "mujoco_compatible",
    "arm_model",
    "ArmMujoco",
    "grasp_model",
    "GraspMujoco",
    "MUJOCO_PIN",
    "z_to",
]

MUJOCO_PIN = "mujoco>=4.1,<5"  # the series franky-sim installs too ([franka])


#: MuJoCo's warnings since the last check (MuJoCo's own handler would write MUJOCO_LOG.TXT into the
#: working directory, and on an unstable state it resets the simulation and goes on)
_WARNINGS: list[str] = []


def _on_warning(msg: str) -> None:
    _WARNINGS.append(str(msg))
    del _WARNINGS[:-10]


def _need_mujoco():
    try:
        import mujoco
    except ImportError:
        from coforce.errors import CoforceError

        raise CoforceError(
            "the MuJoCo plant needs the mujoco package: pip install '.[mujoco]'"
        ) from None
    if mujoco.get_mju_user_warning() is None:  # a handler the user installed is left alone
        mujoco.set_mju_user_warning(_on_warning)
    return mujoco


def _raise_on_warning(t: float) -> None:
    """Stop the run on a MuJoCo warning (unstable state, full buffers): after one MuJoCo resets
    the simulation, so the samples that would follow are not the scenario any more."""
    if _WARNINGS:
        msg = _WARNINGS[-1]
        _WARNINGS.clear()
        raise RuntimeError(
            f"MuJoCo warned at t = {t:.4g} s: {msg} (MuJoCo resets an unstable simulation, so the run stops here)"
        )


def mujoco_compatible(robot: Robot) -> tuple[Robot, list[str]]:
    """A copy whose inertias MuJoCo accepts (module docstring), and a note per change."""
    model = pin.Model(robot.model)
    notes = []
    for j in range(1, model.njoints):
        I = model.inertias[j]
        mass, c, Ic = float(I.mass), np.array(I.lever), np.array(I.inertia)
        w, V = np.linalg.eigh(Ic)
        changed = False
        if mass <= 0:
            mass, changed = 1e-9, True
            notes.append(
                f"link {j}: no mass; given 1 µg on its joint axis (no effect on the dynamics)"
            )
        if w[0] + w[1] < w[2] * (1 + 1e-9):
            if w[1] <= 1e-12:  # a rotor about one axis only (link 1): its other moments never enter
                w = np.array([w[2] / 2, w[2] / 2, w[2]]) * (1 + 1e-6)
                notes.append(
                    f"link {j}: only one principal moment ({np.linalg.eigvalsh(Ic)[2]:.4g} kg m^2); "
                    "the other two set to half of it (no effect: the link turns about that axis only)"
                )
            else:
                gap = w[2] - w[0] - w[1]
                w = w + np.array([gap / 2 + 1e-6, gap / 2 + 1e-6, 0.0])
                notes.append(
                    f"link {j}: principal moments break the triangle inequality by {gap:.4g} kg m^2; "
                    f"the two smaller ones raised by {gap / 2:.4g} each (the nearest valid body)"
                )
            Ic, changed = (V * w) @ V.T, True
        if changed:
            model.inertias[j] = pin.Inertia(mass, c, Ic)
    return Robot(model, robot.ee_frame, name=robot.name), notes


def z_to(n: np.ndarray) -> np.ndarray:
    """The rotation that turns z onto the unit vector n (about z × n): a plate's box geom, whose
    z is its normal, laid on a surface of normal n."""
    zt = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(zt) < 1e-12:
        return np.eye(3) if n[2] > 0 else np.diag([1.0, -1.0, -1.0])
    return pin.exp3(zt / np.linalg.norm(zt) * math.acos(np.clip(n[2], -1, 1)))


def _vec(v) -> str:
    return " ".join(f"{x:.17g}" for x in np.asarray(v, float).ravel())


def _quat(R) -> str:
    q = pin.Quaternion(np.asarray(R, float))  # (x, y, z, w) inside; MuJoCo wants w x y z
    return _vec([q.w, q.x, q.y, q.z])


def _axis(joint) -> np.ndarray:
    name = joint.shortname()
    if name.endswith("RX"):
        return np.array([1.0, 0, 0])
    if name.endswith("RY"):
        return np.array([0, 1.0, 0])
    if name.endswith("RZ"):
        return np.array([0, 0, 1.0])
    if "RevoluteUnaligned" in name:
        return np.asarray(joint.axis, float)
    from coforce.errors import ModelError

    raise ModelError(f"the MuJoCo plant supports revolute joints only, got {name}")


def arm_model(
    robot: Robot,
    surface,
    *,
    timestep_s: float,
    sphere_radius_m: float = 0.01,
    solref=(0.002, 1.0),
    probe_mass_kg: float = 1e-9,
) -> str:
    """MJCF of the arm (module docstring) and the tilting plane; returns the XML text. The plane
    turns on a hinge that is *driven* (its angle and rate set to α(t), α̇(t) before every step):
    MuJoCo then knows the plane's velocity, which a teleported mocap body would not give it
    (the contact's damper would see the whole tool velocity as penetration rate)."""
    m = robot.model
    children: dict[int, list[int]] = {}
    for j in range(1, m.njoints):
        children.setdefault(m.parents[j], []).append(j)
    ee = m.frames[robot.ee_id]
    g = m.gravity.linear

    def body(j: int, indent: str) -> str:
        Mj = m.jointPlacements[j]
        I = m.inertias[j]
        Ic = np.array(I.inertia)
        full = [Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]]
        s = (
            f'{indent}<body name="link{j}" pos="{_vec(Mj.translation)}" quat="{_quat(Mj.rotation)}">\n'
            f'{indent}  <joint name="j{j}" type="hinge" axis="{_vec(_axis(m.joints[j]))}" armature="{float(m.armature[j - 1]):.17g}" damping="0"/>\n'
            f'{indent}  <inertial pos="{_vec(I.lever)}" mass="{max(float(I.mass), 1e-9):.17g}" fullinertia="{_vec(full)}"/>\n'
        )
        if (
            ee.parentJoint == j
        ):  # the probe with the force sensor's site, and the sphere at the tool point
            P = ee.placement
            s += (
                f'{indent}  <body name="probe" pos="{_vec(P.translation)}" quat="{_quat(P.rotation)}">\n'
                f'{indent}    <inertial pos="0 0 0" mass="{probe_mass_kg}" diaginertia="1e-15 1e-15 1e-15"/>\n'
                f'{indent}    <site name="ft" pos="0 0 0"/>\n'
                f'{indent}    <geom name="tip" type="sphere" size="{sphere_radius_m}" contype="1" conaffinity="2" condim="1" '
                f'solref="{_vec(solref)}" mass="0"/>\n'
                f"{indent}  </body>\n"
            )
        for c in children.get(j, []):
            s += body(c, indent + "  ")
        return s + f"{indent}</body>\n"

    bodies = "".join(body(j, "    ") for j in children.get(0, []))
    motors = "".join(f'    <motor joint="j{j}" gear="1"/>\n' for j in range(1, m.njoints))
    n0, b0 = np.asarray(surface.n0, float), np.asarray(surface.b0, float)
    axis = np.cross(n0, b0)  # n(α) = cos α n0 + sin α b0 is n0 turned by α about n0 × b0
    R_g = z_to(n0)
    return f"""<mujoco model="{robot.name}-coforce">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s:.17g}" gravity="{_vec(g)}" integrator="RK4"/>
  <worldbody>
{bodies}    <body name="surface" pos="{_vec(surface.center)}">
      <joint name="alpha" type="hinge" axis="{_vec(axis)}"/>
      <inertial pos="0 0 0" mass="1000" diaginertia="1000 1000 1000"/>
      <geom name="plane" type="box" size="2 2 0.05" pos="{_vec(-(sphere_radius_m + 0.05) * n0)}" quat="{_quat(R_g)}" contype="2" conaffinity="1"
            condim="1" solref="{_vec(solref)}" mass="0"/>
    </body>
  </worldbody>
  <actuator>
{motors}  </actuator>
  <sensor>
    <force name="ft" site="ft"/>
  </sensor>
</mujoco>
"""


class ArmMujoco:
    """The arm on the moving plane in MuJoCo. ``step_to(t, tau)`` integrates to t with τ held."""

    def __init__(
        self,
        robot: Robot,
        surface,
        *,
        timestep_s: float = 2.5e-4,
        sphere_radius_m: float = 0.01,
        solref=(0.002, 1.0),
    ):
        mujoco = _need_mujoco()
        _WARNINGS.clear()  # what an earlier model in this process warned is not this run's
        self.mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(
            arm_model(
                robot,
                surface,
                timestep_s=timestep_s,
                sphere_radius_m=sphere_radius_m,
                solref=solref,
            )
        )
        self.data = mujoco.MjData(self.model)
        self.surface, self.r, self.n = surface, float(sphere_radius_m), robot.n
        self._site = self.model.site("ft").id
        self._ja = self.model.joint("alpha").qposadr[0]
        self._va = self.model.joint("alpha").dofadr[0]
        self.t = 0.0

    def _drive_surface(self, t: float, *, frozen: bool = False) -> None:
        """Hinge angle α(t) and, for the coming step h, the rate (α(t+h) − α(t))/h: the step then
        lands exactly on α(t+h). (Setting α̇(t) instead jolts the plate by ½α̈h² at every reset —
        nanometres, but the contact's penetration is nanometres too: it opened on 5 % of samples.)"""
        h = self.model.opt.timestep
        a = self.surface.alpha(t)[0]
        self.data.qpos[self._ja] = a  # α(t): the hinge angle from n0
        self.data.qvel[self._va] = 0.0 if frozen else (self.surface.alpha(t + h)[0] - a) / h

    def reset(self, q0, dq0, t0: float = 0.0) -> None:
        self.mj.mj_resetData(self.model, self.data)
        self.data.qpos[: self.n], self.data.qvel[: self.n] = q0, dq0
        self.t = self.data.time = t0
        self._drive_surface(t0)
        self.mj.mj_forward(self.model, self.data)

    def preload(self, tau, *, settle_s: float = 0.3) -> None:
        """Press into the surface with τ held, the surface frozen at its pose at t (chosen): a
        compliant contact carries force only with some penetration, so the run starts from the
        settled one instead of from the rigid model's zero. Then the velocities are restored."""
        qvel = self.data.qvel[: self.n].copy()
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = tau
        for _ in range(int(round(settle_s / self.model.opt.timestep))):
            self._drive_surface(self.t, frozen=True)
            self.mj.mj_step(self.model, self.data)
        self.data.qvel[: self.n] = qvel
        self._drive_surface(self.t)
        self.data.time = self.t
        self.mj.mj_forward(self.model, self.data)

    def normal_force(self) -> float:
        """The contact force on the arm along the surface normal [N], from the force sensor at
        the probe (it reads, in the site frame, the force its parent — the wrist — exerts on it)."""
        self.mj.mj_forward(self.model, self.data)
        R = self.data.site_xmat[self._site].reshape(3, 3)
        F = R @ self.data.sensordata[:3]
        n, _, _ = self.surface.normal(self.t)
        return float(-(n @ F))  # the wrist holds the probe against the surface's push

    def contact_normal_force(self) -> float:
        """The same from MuJoCo's contact solver (checks the sensor's sign and frame in the tests)."""
        f = np.zeros(6)
        total = 0.0
        for i in range(self.data.ncon):
            self.mj.mj_contactForce(self.model, self.data, i, f)
            total += f[0]
        return float(total)

    def step_to(self, t_end: float, tau) -> None:
        self.data.ctrl[:] = tau
        h = self.model.opt.timestep
        while self.t < t_end - 0.5 * h:
            self._drive_surface(self.t)
            self.mj.mj_step(self.model, self.data)
            self.t += h
        _raise_on_warning(self.t)

    @property
    def q(self):
        return self.data.qpos[: self.n].copy()

    @property
    def dq(self):
        return self.data.qvel[: self.n].copy()


def grasp_model(
    grasp,
    *,
    robot_mass_kg: float,
    load_mass_kg: float,
    load_inertia_kgm2: float,
    damping: tuple[float, float],
    timestep_s: float,
    solref=(0.002, 1.0),
) -> str:
    """MJCF of the planar load and its point robots (module docstring)."""
    b, b_c = damping
    robots, eqs, motors = "", "", ""
    for i, r in enumerate(grasp.r):
        robots += (
            f'    <body name="robot{i}" pos="{r[0]:.17g} {r[1]:.17g} 0">\n'
            f'      <joint name="r{i}x" type="slide" axis="1 0 0"/>\n      <joint name="r{i}y" type="slide" axis="0 1 0"/>\n'
            f'      <inertial pos="0 0 0" mass="{robot_mass_kg}" diaginertia="1e-6 1e-6 1e-6"/>\n    </body>\n'
        )
        eqs += (
            f'    <connect body1="robot{i}" body2="load" anchor="0 0 0" solref="{_vec(solref)}"/>\n'
        )
        motors += f'    <motor joint="r{i}x" gear="1"/>\n    <motor joint="r{i}y" gear="1"/>\n'
    return f"""<mujoco model="rigid-grasp-coforce">
  <option timestep="{timestep_s:.17g}" gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="load">
      <joint name="lx" type="slide" axis="1 0 0" damping="{b}"/>
      <joint name="ly" type="slide" axis="0 1 0" damping="{b}"/>
      <joint name="lth" type="hinge" axis="0 0 1" damping="{b_c}"/>
      <inertial pos="0 0 0" mass="{load_mass_kg}" diaginertia="{load_inertia_kgm2} {load_inertia_kgm2} {load_inertia_kgm2}"/>
    </body>
{robots}  </worldbody>
  <equality>
{eqs}  </equality>
  <actuator>
{motors}  </actuator>
</mujoco>
"""


class GraspMujoco:
    """The planar load and its welded robots in MuJoCo; robot and load states in coforce's terms."""

    def __init__(
        self,
        grasp,
        *,
        robot_mass_kg,
        load_mass_kg,
        load_inertia_kgm2,
        damping,
        timestep_s: float = 2.5e-4,
        solref=(0.002, 1.0),
    ):
        mujoco = _need_mujoco()
        _WARNINGS.clear()  # what an earlier model in this process warned is not this run's
        self.mj, self.grasp = mujoco, grasp
        self.model = mujoco.MjModel.from_xml_string(
            grasp_model(
                grasp,
                robot_mass_kg=robot_mass_kg,
                load_mass_kg=load_mass_kg,
                load_inertia_kgm2=load_inertia_kgm2,
                damping=damping,
                timestep_s=timestep_s,
                solref=solref,
            )
        )
        self.data = mujoco.MjData(self.model)
        self.n = grasp.n
        self.t = 0.0

    def reset(self, xc0) -> None:
        self.mj.mj_resetData(self.model, self.data)
        xc0 = np.asarray(xc0, float)
        self.data.qpos[:3] = [xc0[1], xc0[2], xc0[0]]  # load: x, y, θ
        pos = self.grasp.positions(xc0)
        for i in range(self.n):
            self.data.qpos[3 + 2 * i : 5 + 2 * i] = (
                pos[i] - self.grasp.r[i]
            )  # slide from the body's rest position
        self.t = 0.0
        self.mj.mj_forward(self.model, self.data)

    def load(self) -> tuple[np.ndarray, np.ndarray]:
        q, v = self.data.qpos, self.data.qvel
        return np.array([q[2], q[0], q[1]]), np.array([v[2], v[0], v[1]])

    def robots(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.data.qpos[3:].reshape(-1, 2) + self.grasp.r
        return x, self.data.qvel[3:].reshape(-1, 2).copy()

    def contact_forces(self) -> np.ndarray:
        """f_i (N, 2): the force robot i exerts on the load, from the connect constraints' forces."""
        self.mj.mj_forward(self.model, self.data)
        f = np.zeros((self.n, 2))
        for row in range(self.data.nefc):
            if self.data.efc_type[row] == self.mj.mjtConstraint.mjCNSTR_EQUALITY:
                i = int(self.data.efc_id[row])
                # rows of a connect: its 3 world axes in order; the force acts on body1 (the robot): −f_i
                k = row - int(
                    np.nonzero(
                        (self.data.efc_type == self.mj.mjtConstraint.mjCNSTR_EQUALITY)
                        & (self.data.efc_id == i)
                    )[0][0]
                )
                if k < 2:
                    f[i, k] = -self.data.efc_force[row]
        return f

    def step_to(self, t_end: float, F) -> None:
        self.data.ctrl[:] = np.asarray(F, float).ravel()
        h = self.model.opt.timestep
        while self.t < t_end - 0.5 * h:
            self.mj.mj_step(self.model, self.data)
            self.t += h
        _raise_on_warning(self.t)


# ----------------------------------------------------------------------------- the loop's plants
class MujocoArmPlant:
    """:class:`ArmMujoco` as a plant of the one loop (coforce.sim.loop): the arm's measurement
    is MuJoCo's joint state and its force sensor on the contact normal (through coforce's
    sensor model); the logged truth is MuJoCo's (the force at t_k, under the torque held so
    far: MuJoCo's force sensor has no "after the update" value). Before t = 0 the arm settles
    under ``tau_init`` (:meth:`ArmMujoco.preload`)."""

    def __init__(self, arm: ArmMujoco, robot: Robot, sensor, *, q0, dq0, tau_init):
        self.arm, self.robot, self.sensor = arm, robot, sensor
        self.q0, self.dq0, self.tau_init = q0, dq0, tau_init
        self._data = robot.new_data()

    def initial_state(self):
        self.sensor.reset()
        self.arm.reset(self.q0, self.dq0)
        self.arm.preload(self.tau_init)
        return self.arm

    def observe(self, s, t: float):
        from coforce.signals import Measurement

        self._f = np.array([self.arm.normal_force()])
        self._fm = self.sensor.measure(self._f)
        return [Measurement(t, self.arm.q, self.arm.dq, self._fm)]

    def truth(self, s, t: float, commands):
        q, dq = self.arm.q, self.arm.dq
        p = self.robot.ee_position(self._data, q)
        return {
            "q": q,
            "dq": dq,
            "tau": commands[0],
            "f": self._f,
            "f_meas": self._fm,
            "p_WE": p,
            "phi": self.arm.surface.evaluate(p, np.zeros(3), t)[0],
        }

    def check(self, truth, t: float) -> None:
        if not np.all(np.isfinite(truth["q"])):
            from coforce.errors import NumericalError

            raise NumericalError("the MuJoCo run diverged (NaN/Inf joint state)", time_s=t)

    def advance(self, s, commands, t: float, T: float):
        self.arm.step_to(t + T, commands[0])
        return s


class MujocoGraspPlant:
    """:class:`GraspMujoco` as a plant of the one loop: the robots' positions, velocities and
    their weld forces (through coforce's sensor model, each robot's clock offset applied); the
    logged truth is MuJoCo's at t_k."""

    def __init__(self, mj: GraspMujoco, grasp, sensor, *, xc0, F_init, clock_offsets_s):
        self.mj, self.grasp, self.sensor = mj, grasp, sensor
        self.xc0, self.F_init = xc0, F_init
        self.offsets = np.asarray(clock_offsets_s, float)

    def initial_state(self):
        self.sensor.reset()
        self.mj.reset(self.xc0)
        self.mj.step_to(0.0, self.F_init)
        return self.mj

    def observe(self, s, t: float):
        from coforce.signals import StackedMeasurements

        self._f = self.mj.contact_forces()
        self._x, v = self.mj.robots()
        self._fm = self.sensor.measure(self._f)
        return StackedMeasurements(t + self.offsets, self._x, v, self._fm)

    def truth(self, s, t: float, commands):
        from coforce.sim.grasp_simulate import contact_angles_deg

        xc, vc = self.mj.load()
        F = np.asarray(commands, float)
        return {
            "x_c": xc,
            "v_c": vc,
            "x": self._x,
            "F": F,
            "f": self._f,
            "f_meas": self._fm,
            "contact_angle_deg": contact_angles_deg(self._f, self.grasp.inward_normals(xc[0])),
        }

    def check(self, truth, t: float) -> None:
        if not (np.all(np.isfinite(truth["x_c"])) and np.all(np.isfinite(truth["F"]))):
            from coforce.errors import NumericalError

            raise NumericalError(
                "the MuJoCo run diverged (NaN/Inf in the load state or the forces)", time_s=t
            )

    def advance(self, s, commands, t: float, T: float):
        self.mj.step_to(t + T, np.asarray(commands, float))
        return s
