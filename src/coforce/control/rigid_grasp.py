"""Motion and squeeze-force control of robots rigidly grasping a load (the paper's Secs. III.A–B).

Per robot i (own signals only: position x_i, velocity ẋ_i, force sensor f_i, own clock t_i,
own desired position from the shared load plan and its own grasp point):

    F_m,i = −K_p,i (x_i − x_des,i) − K_d,i (ẋ_i − ẋ_des,i)                   (B14)
    F_s,i = −k_I,i z_i + f_s,des,i,   ż_i = f_i − f_s,des,i                    (B20), C(s) = k_I/s
    F_i   = F_m,i + F_s,i                                                     (B11)

Plan-frame variant (our option, ``force.frame = "plan"``): robot i turns its setpoint by its
own planned load angle, f_s,des,i → R(θ_des(t_i)) f_s,des,i in (B20), so a goal with θ ≠ 0
keeps the setpoint in N(Aᵀ) there; it uses robot i's own plan and clock only.

(B14) is written −K_d ẋ for a constant setpoint; for a moving setpoint the damping acts on
the velocity error (chosen: it reduces to B14 at rest). Centralized squeeze control replaces
the robot's own force error by its share of the projected squeeze error (needs all forces):

    F_s = −k_I z + f_s,des,  ż = f_s − f_s,des,  f_s = P_N f,  P_N = I − A(AᵀA)⁻¹Aᵀ    (B18)
    k̇_I,i = −α (k_I,i − k_I,0) + β ‖f_s,i − f_s,des,i‖²          (gain adaptation, Sec. III.B)

Leader/follower baseline (the approach the paper argues against; our exact law): the leader
(robot 0) runs (B14) plus the feedforward f_s,des,0 and servoes the load; each follower runs
an *admittance*: a reference (x_r, ẋ_r) driven by its own measured force error, with a
spring K_a to its own planned position, tracked by the follower's PD:

    M_a ẍ_r + D_a (ẋ_r − ẋ_des,i) + K_a (x_r − x_des,i) = −(f_i − f_s,des,i),
    F_i = f_s,des,i − K_p,i (x_i − x_r) − K_d,i (ẋ_i − ẋ_r),

so a follower yields to the force it feels and regulates its own contact force; the leader
alone is stiff. Why the spring: point robots exert no torque, so with K_a = 0 only the leader
holds the load and, under a squeeze, the load turns about the leader's grasp point (the
followers' world-fixed inward forces give a negative rotational stiffness ≈ −Σ (p_i − p_L)·f_i,
about 6.4 N·m/rad here) — seen in simulation: the load spins to θ ≈ π. K_a must exceed
about that over Σ|p_i − p_L|² (≈ 107 N/m for the paper's grasp).

Implementation: every per-robot law is a row-wise function on stacked arrays (a leading
robot axis, no operation mixes rows). A per-robot controller calls it with one row; a
:class:`RobotBank` calls it with all rows at once (the same function, so it is the same law),
which is how N = 1000 robots stay fast. Integrators use the rectangle rule at the period.
The arithmetic of every law is :mod:`coforce.control.rigid_grasp_kernels`, run by the
interpreter or compiled (a bank's ``inner_loop``; :mod:`coforce.kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce import kernels
from coforce.control import rigid_grasp_kernels as _py_kernels
from coforce.control.rigid_grasp_kernels import grasp_backend
from coforce.models.grasp import Grasp
from coforce.signals import NO_INFO, Command, GroupStep, Measurement, StackedMeasurements, Step
from coforce.trajectories.load import LoadPlan

__all__ = [
    "GraspGains",
    "RobotPlan",
    "PDMotionController",
    "DecentralizedSqueezeController",
    "PlanFrameSqueezeController",
    "AdmittanceFollower",
    "CentralizedSqueezeController",
    "RobotBank",
    "desired_robot_states",
]


@dataclass(frozen=True)
class GraspGains:
    """One robot's gains: K_p [N/m], K_d [N·s/m], k_I [1/s] (C(s) = k_I/s)."""

    K_p: float
    K_d: float
    k_I: float = 0.0

    def __post_init__(self):
        if not (
            np.isfinite(self.K_p)
            and self.K_p > 0
            and np.isfinite(self.K_d)
            and self.K_d >= 0
            and self.k_I >= 0
        ):
            raise ValueError(f"need K_p > 0, K_d >= 0, k_I >= 0; got {self}")


def desired_robot_states(
    plan: LoadPlan, r: np.ndarray, clocks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """x_des,i = φ_i(x_c,des(t_i)) (B2) and ẋ_des,i = A_i ẋ_c,des (B3), each robot at its own
    clock t_i and with its own grasp point r_i: rows are independent. Shapes (n, 2)."""
    x_des, v_des, _ = _desired(plan, r, clocks)
    return x_des, v_des


def _desired(
    plan: LoadPlan, r: np.ndarray, clocks, k=_py_kernels
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`desired_robot_states` and θ_des(t_i), the planned load angle at each robot's own
    clock, shape (n,) (the kernel :func:`coforce.control.rigid_grasp_kernels.desired`)."""
    clocks = np.asarray(clocks, float)
    c0 = float(clocks.flat[0])
    if clocks.size == 1 or (clocks == c0).all():  # one robot, or synchronous clocks: one lookup
        p, v, _ = plan.at(c0)
        p, v = p.reshape(1, 3), v.reshape(1, 3)
    else:
        p, v, _ = plan.at(clocks.ravel())  # (n, 3): each robot at its own clock
        p, v = np.ascontiguousarray(p), np.ascontiguousarray(v)
    n = len(r)
    x_des, v_des, th = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    k.desired(r, p, v, x_des, v_des, th)
    return x_des, v_des, th


@dataclass(frozen=True)
class RobotPlan:
    """Robot i's desired trajectory: the shared load plan seen through its own grasp point."""

    plan: LoadPlan
    r: tuple[float, float]

    def __post_init__(self):
        object.__setattr__(self, "_r_row", np.array([self.r], float))  # r as the kernel's (1, 2)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        x, v, _ = self.states(t)
        return x, v

    def states(self, t: float, k=_py_kernels) -> tuple[np.ndarray, np.ndarray, float]:
        """(x_des,i (2,), ẋ_des,i (2,), θ_des) at robot i's own clock t (``k``: the kernels)."""
        x_des, v_des, th = self.rows(t, k)
        return x_des[0], v_des[0], float(th[0])

    def rows(self, t: float, k=_py_kernels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`states` as one-row arrays (1, 2), (1, 2), (1,), what the row-wise laws take:
        :func:`_desired` for one robot at one clock, the kernel called directly."""
        p, v, _ = self.plan.at(float(t))
        x_des, v_des, th = np.empty((1, 2)), np.empty((1, 2)), np.empty(1)
        k.desired(self._r_row, p.reshape(1, 3), v.reshape(1, 3), x_des, v_des, th)
        return x_des, v_des, th


# ----------------------------------------------------------------------------- row-wise laws
# Every law: (P, x, v, f, x_des, v_des, th_des, memory, T) -> (F, memory); th_des (n,) is the
# planned load angle at each robot's own clock (only the plan-frame squeeze uses it).
_twin: list = []  # the compiled twin, once loaded


def _kernels_of(compiled: bool):
    """The law kernels: the module itself or its compiled twin (loaded once)."""
    if not compiled:
        return _py_kernels
    if not _twin:
        _twin.append(kernels.compiled("coforce.control.rigid_grasp_kernels"))
    return _twin[0]


# The row-wise laws are the kernels of coforce.control.rigid_grasp_kernels; ``k`` is that module
# or its compiled twin (the same source).
def _pd(x, v, x_des, v_des, Kp, Kd, k=_py_kernels):
    F = np.empty(np.shape(x))
    k.pd(Kp, Kd, x, v, x_des, v_des, F)  # (B14)
    return F


def _law_pd(P, x, v, f, x_des, v_des, th_des, mem, T, k=_py_kernels):
    """(B14) plus an optional constant feedforward (f_ff = 0 for identification)."""
    F = np.empty(np.shape(x))
    k.pd_ff(P["K_p"], P["K_d"], P["f_ff"], x, v, x_des, v_des, F)
    return F, mem


def _law_squeeze(P, x, v, f, x_des, v_des, th_des, z, T, k=_py_kernels):
    """(B14) + (B20): F = F_m − k_I z + f_s,des, z ← z + T (f − f_s,des)."""
    F, z2 = np.empty(np.shape(x)), np.empty(np.shape(x))
    k.squeeze(P["K_p"], P["K_d"], P["k_I"], P["f_des"], x, v, f, x_des, v_des, z, T, F, z2)
    return F, z2


def _law_squeeze_plan(P, x, v, f, x_des, v_des, th_des, z, T, k=_py_kernels):
    """(B14) + (B20) with the setpoint turned by the robot's own planned load angle:
    f_set,i = R(θ_des(t_i)) f_s,des,i, F = F_m − k_I z + f_set, z ← z + T (f − f_set)."""
    F, z2 = np.empty(np.shape(x)), np.empty(np.shape(x))
    k.squeeze_plan(
        P["K_p"], P["K_d"], P["k_I"], P["f_des"], x, v, f, x_des, v_des, th_des, z, T, F, z2
    )
    return F, z2


def _law_admittance(P, x, v, f, x_des, v_des, th_des, mem, T, k=_py_kernels):
    """Follower admittance (module docstring); F = f_s,des + PD to the reference (x_r, ẋ_r)."""
    xr, vr = mem
    F, xr_n, vr_n = np.empty(np.shape(x)), np.empty(np.shape(x)), np.empty(np.shape(x))
    k.admittance(
        P["K_p"],
        P["K_d"],
        P["f_des"],
        P["M_a"],
        P["D_a"],
        P["K_a"],
        x,
        v,
        f,
        x_des,
        v_des,
        xr,
        vr,
        T,
        F,
        xr_n,
        vr_n,
    )
    return F, (xr_n, vr_n)


class _PerRobot:
    """Common part of the per-robot controllers: robot index, own plan, period, gains."""

    law = None  # row-wise function (P, x, v, f, x_des, v_des, th_des, memory, T) -> (F, memory)

    def __init__(self, robot: int, plan: RobotPlan, gains: GraspGains, *, period_s: float):
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.robot, self.plan, self.gains, self.period_s = int(robot), plan, gains, float(period_s)

    def params(self) -> dict[str, np.ndarray]:
        """This robot's parameters as one-row arrays (what a bank stacks)."""
        return {
            "K_p": np.array([self.gains.K_p]),
            "K_d": np.array([self.gains.K_d]),
            "k_I": np.array([self.gains.k_I]),
        }

    def initial_memory(self):
        return None

    def _row_memory(self, m):
        return m

    def step(self, t: float, y: Measurement, m, /, *, want_info: bool = False) -> Step:
        """One sample of this robot's law on its own measurement (q: its position x_i, dq: its
        velocity, f: its force sensor, t: its own clock); info: its desired state."""
        P = self.__dict__.get("_P")
        if P is None:  # the parameters are fixed after construction: build the one-row arrays once
            P = self._P = self.params()
        k = _kernels_of(self.__dict__.get("compiled", False))  # a bank's, when in one
        x_des, v_des, th_des = self.plan.rows(t, k)  # t is this robot's own clock
        F, m2 = type(self).law(
            P,
            y.q.reshape(1, 2),
            y.dq.reshape(1, 2),
            y.f.reshape(1, 2),
            x_des,
            v_des,
            th_des,
            self._row_memory(m),
            self.period_s,
            k,
        )
        info = {"x_des": x_des[0], "v_des": v_des[0]} if want_info else NO_INFO
        return Step(Command(tau=F[0], robot=self.robot), self._unrow(m2), info)

    def _unrow(self, m):
        return m


class PDMotionController(_PerRobot):
    """Decentralized PD motion control (B14); optional constant force feedforward ``f_ff``
    (e.g. the squeeze setpoint, open loop). Memory: none."""

    law = staticmethod(_law_pd)

    def __init__(self, robot, plan, gains, *, period_s, f_ff=(0.0, 0.0)):
        super().__init__(robot, plan, gains, period_s=period_s)
        self.f_ff = np.asarray(f_ff, float)

    def params(self):
        return {**super().params(), "f_ff": self.f_ff[None, :]}


class DecentralizedSqueezeController(_PerRobot):
    """PD motion (B14) + decentralized integral squeeze-force control (B20), C(s) = k_I/s.
    Memory: z_i = ∫(f_i − f_s,des,i) dt, shape (2,). Uses only this robot's force sensor."""

    law = staticmethod(_law_squeeze)

    def __init__(self, robot, plan, gains, *, period_s, f_des):
        super().__init__(robot, plan, gains, period_s=period_s)
        self.f_des = np.asarray(f_des, float)

    def params(self):
        return {**super().params(), "f_des": self.f_des[None, :]}

    def initial_memory(self):
        return np.zeros(2)

    def _row_memory(self, m):
        return m[None, :]

    def _unrow(self, m):
        return m[0]


class PlanFrameSqueezeController(DecentralizedSqueezeController):
    """(B14) + (B20) with robot i's squeeze setpoint turned by its own planned load angle,
    f_set,i(t_i) = R(θ_des(t_i)) f_s,des,i (``f_des`` given in the load frame, i.e. at θ = 0).

    At a planned orientation θ_des, R(θ_des) f_s,des ∈ N(Aᵀ(θ_des)) whenever f_s,des ∈ N(Aᵀ(0))
    (Σ R f_i = R Σ f_i and (R r_i)^⊥·(R f_i) = r_i^⊥·f_i in B4), so a turned goal keeps an
    equilibrium, which the world-fixed (B20) loses (docs/theory.md B.7, finding 5). Still
    decentralized: robot i uses its own plan and clock, never the load's measured angle.
    Memory: z_i, shape (2,)."""

    law = staticmethod(_law_squeeze_plan)


class AdmittanceFollower(_PerRobot):
    """Leader/follower baseline, follower side (module docstring). Memory: (x_r, ẋ_r) starting
    at the robot's own position; the plan enters only as the admittance spring's rest point."""

    law = staticmethod(_law_admittance)

    def __init__(
        self,
        robot,
        plan,
        gains,
        *,
        period_s,
        f_des,
        M_a_kg: float,
        D_a_N_s_m: float,
        K_a_N_m: float = 0.0,
        x0,
    ):
        super().__init__(robot, plan, gains, period_s=period_s)
        if not (M_a_kg > 0 and D_a_N_s_m >= 0 and K_a_N_m >= 0):
            raise ValueError("admittance needs M_a > 0, D_a >= 0, K_a >= 0")
        self.f_des, self.M_a, self.D_a, self.K_a = (
            np.asarray(f_des, float),
            float(M_a_kg),
            float(D_a_N_s_m),
            float(K_a_N_m),
        )
        self.x0 = np.asarray(x0, float)

    def params(self):
        return {
            **super().params(),
            "f_des": self.f_des[None, :],
            "M_a": np.array([self.M_a]),
            "D_a": np.array([self.D_a]),
            "K_a": np.array([self.K_a]),
        }

    def initial_memory(self):
        return (self.x0.copy(), np.zeros(2))

    def _row_memory(self, m):
        return (m[0].reshape(1, 2), m[1].reshape(1, 2))

    def _unrow(self, m):
        return (m[0][0], m[1][0])


class RobotBank:
    """All robots' per-robot controllers evaluated together, row-wise (see module docstring).

    ``step(clocks, x, v, f, memory)`` returns (F (N, 2), memory, info). Row i of every input
    is robot i's own signal; every law is row-wise, so row i of F depends on row i only
    (tests/test_rigid_grasp.py checks the bank against the per-robot controllers one by one).
    """

    def __init__(
        self,
        controllers: list[_PerRobot],
        plan: LoadPlan,
        r: np.ndarray,
        *,
        inner_loop: str = "auto",
    ):
        self.controllers = list(controllers)
        self.period_s = self.controllers[0].period_s
        if any(c.period_s != self.period_s for c in self.controllers):
            raise ValueError("all robots of a bank need the same period")
        self.plan, self.r = plan, np.asarray(r, float)
        for i, c in enumerate(self.controllers):  # the bank must evaluate each robot's own plan
            if c.robot != i or c.plan.plan is not plan or not np.allclose(c.plan.r, self.r[i]):
                raise ValueError(
                    f"controller {i} does not match the bank (robot index, load plan or grasp point)"
                )
        self.groups: list[tuple[type, np.ndarray, dict]] = []
        for cls in dict.fromkeys(type(c) for c in self.controllers):
            idx = np.array([i for i, c in enumerate(self.controllers) if type(c) is cls])
            ps = [self.controllers[i].params() for i in idx]
            self.groups.append((cls, idx, {k: np.concatenate([p[k] for p in ps]) for k in ps[0]}))
        self.compiled, self.why_python = grasp_backend(inner_loop)
        self._k = (
            kernels.compiled("coforce.control.rigid_grasp_kernels")
            if self.compiled
            else _py_kernels
        )
        self._r = np.ascontiguousarray(self.r)
        for c in self.controllers:  # a robot's own step (e.g. in its own process) runs them too
            c.compiled = self.compiled
        if self.compiled:  # compile (or load from numba's cache) now, at build time
            _desired(self.plan, self._r, np.zeros(len(self.r)), self._k)
            for cls, idx, P in self.groups:
                m = self.controllers[idx[0]].initial_memory()
                z = np.zeros((len(idx), 2))
                if isinstance(m, tuple):
                    mem = (z, z)
                else:
                    mem = None if m is None else z
                cls.law(P, z, z, z, z, z, np.zeros(len(idx)), mem, self.period_s, self._k)

    def initial_memory(self):
        mems = []
        for cls, idx, _ in self.groups:
            ms = [self.controllers[i].initial_memory() for i in idx]
            if ms[0] is None:
                mems.append(None)
            elif isinstance(ms[0], tuple):
                mems.append(tuple(np.stack([m[j] for m in ms]) for j in range(len(ms[0]))))
            else:
                mems.append(np.stack(ms))
        return mems

    def step_all(self, t: float, ys, memory, /, *, want_info: bool = False) -> GroupStep:
        """Every robot's law on its own row of the stacked measurements (clock, position,
        velocity, force); the commands are the rows of F (N, 2)."""
        ys = StackedMeasurements.stack(ys)
        clocks, x, v, f = ys.t, ys.q, ys.dq, ys.f
        k = self._k
        x_des, v_des, th_des = _desired(self.plan, self._r, clocks, k)
        if len(self.groups) == 1:  # every robot under one law: no row selection
            (cls, _, P), mem = self.groups[0], memory[0]
            F, mg = cls.law(P, x, v, f, x_des, v_des, th_des, mem, self.period_s, k)
            info = {"x_des": x_des, "v_des": v_des} if want_info else NO_INFO
            return GroupStep(F, [mg], info)
        F = np.empty_like(x)
        out = []
        for (cls, idx, P), mem in zip(self.groups, memory):
            Fg, mg = cls.law(
                P,
                x[idx],
                v[idx],
                f[idx],
                x_des[idx],
                v_des[idx],
                th_des[idx],
                mem,
                self.period_s,
                k,
            )
            F[idx] = Fg
            out.append(mg)
        return GroupStep(F, out, {"x_des": x_des, "v_des": v_des} if want_info else NO_INFO)


class CentralizedSqueezeController:
    """PD motion (B14) for every robot + centralized squeeze control (B18) with the optional
    per-robot gain adaptation. It sees every robot's signals (that is what makes it central):
    the load angle θ̂ is estimated from the robot positions (2-D Procrustes on the known grasp
    points) to form A and the projector P_N = I − A(AᵀA)⁻¹Aᵀ.

    Setpoint (our choice, documented): ``f_des`` is the squeeze at θ = 0 and the controller turns
    it with the load, f_s,des,i(θ̂) = R(θ̂) f_s,des,i, so it stays in N(Aᵀ(θ̂)). (B18) writes
    f_s,des constant; for a rotating load a world-fixed setpoint leaves N(Aᵀ) and the integral
    drives the load's orientation away (docs/theory.md B.7, finding 1, and the slow mode of
    finding 4). The decentralized law cannot do this: no robot knows θ (the plan-frame variant,
    PlanFrameSqueezeController, turns it with the *planned* θ_des instead).

    Memory: (z (N, 2), k_I (N,)).
    """

    def __init__(
        self,
        grasp: Grasp,
        plan: LoadPlan,
        gains: list[GraspGains],
        *,
        period_s: float,
        f_des: np.ndarray,
        adapt_alpha_per_s: float = 0.0,
        adapt_beta: float = 0.0,
        inner_loop: str = "auto",
    ):
        self.grasp, self.plan, self.period_s = grasp, plan, float(period_s)
        self.Kp = np.array([g.K_p for g in gains])
        self.Kd = np.array([g.K_d for g in gains])
        self.kI0 = np.array([g.k_I for g in gains])
        self.f_des = np.asarray(f_des, float).reshape(grasp.n, 2)
        self.alpha, self.beta = float(adapt_alpha_per_s), float(adapt_beta)
        self.compiled, self.why_python = grasp_backend(inner_loop)
        self._k = (
            kernels.compiled("coforce.control.rigid_grasp_kernels")
            if self.compiled
            else _py_kernels
        )
        self._r = np.ascontiguousarray(grasp.r, float)
        if self.compiled:  # compile (or load from numba's cache) now, at build time
            z = np.zeros((grasp.n, 2))
            self.step_all(
                0.0, StackedMeasurements(np.zeros(grasp.n), z, z, z), self.initial_memory()
            )

    def initial_memory(self):
        return (np.zeros((self.grasp.n, 2)), self.kI0.copy())

    def step_all(self, t: float, ys, memory, /, *, want_info: bool = False) -> GroupStep:
        """All robots at once: it needs every robot's force (that is what makes it central)."""
        ys = StackedMeasurements.stack(ys)
        clocks, x, v, f = ys.t, ys.q, ys.dq, ys.f
        z, kI = memory
        k = self._k
        x_des, v_des, _ = _desired(self.plan, self._r, clocks, k)
        fs = np.empty((self.grasp.n, 2))
        F, z_n, kI_n = k.centralized(
            self._r,
            self.Kp,
            self.Kd,
            self.kI0,
            self.f_des,
            self.alpha,
            self.beta,
            x,
            v,
            f,
            x_des,
            v_des,
            z,
            kI,
            self.period_s,
            fs,
        )  # (B14), (B18), (B11) and the adaptation
        info = {"x_des": x_des, "v_des": v_des, "f_s": fs} if want_info else NO_INFO
        return GroupStep(F, (z_n, kI_n), info)
