"""Several arms whose end-effectors rigidly hold one massless object (Liu & Arimoto 1996,
Sec. 6, eq. A29).

The closed chain φ(q₁, …, q_L) = 0 (A29) fixes the pose of every arm's end-effector relative to
arm 0's, as it was at the reference configuration. For arm j ≥ 1, with d_j and R_0j the
relative position and orientation in arm 0's end-effector frame and r_j = R_0 d_j:

    φ_j = [ p_j − p_0 − R_0 d_j ;  log(R_j (R_0 R_0j)ᵀ) ]        (position; orientation, world axes)
    φ̇_j = [ v_j − v_0 + r_j × ω_0 ;  ω_j − ω_0 ]                  (exact for the position rows)

so the Jacobian blocks are J_φj,j = [J_j,v; J_j,ω] and J_φj,0 = [−J_0,v + [r_j]× J_0,ω; −J_0,ω],
and the acceleration drift (the terms of φ̈ without q̈) is

    [ J̇_j,v q̇_j − J̇_0,v q̇_0 + r_j × (J̇_0,ω q̇_0) − ω_0 × (ω_0 × r_j) ;  J̇_j,ω q̇_j − J̇_0,ω q̇_0 ].

``rows`` selects which of the six components per pair are constrained: all six for a 3-D rigid
grasp, (0, 1, 5) — x, y and rotation about z — for planar arms (the other rows vanish
identically there and would make J_φ rank-deficient). Each block J_φi depends on arm i's own
q_i only (and on arm 0's for the pair rows it shares), as the decentralized laws need.

Dynamics: one KKT system for all arms, H_i q̈_i − J_φiᵀ f = τ_i − C_i q̇_i − G_i, Σ_i J_φi q̈_i =
−drift − 2αφ̇ − β²φ (Baumgarte), solved through the M×M Schur complement Σ_i J_φi H_i⁻¹ J_φiᵀ.
The object is massless: the arms' end-effector wrenches balance (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coforce import kernels
from coforce.control.cooperation import chain_backend
from coforce.errors import ConstraintError, NumericalError
from coforce.models.rbd import PinocchioFrameArm, arm_arrays, pack_arm
from coforce.models.robot import Robot
from coforce.models.vec3 import cross3, skew
from coforce.sim import multiarm_kernels as _py

__all__ = ["Mount", "ClosedChain", "MultiArmPlant", "ChainTerms", "ChainState"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Mount:
    """An arm and the pose of its base in the world (world ← base)."""

    robot: Robot
    base: pin.SE3 = pin.SE3.Identity()


@dataclass
class _EE:
    p: np.ndarray  # (3,) world position
    R: np.ndarray  # (3, 3) world orientation
    J: np.ndarray  # (6, N) [v; ω] world axes
    Jd: np.ndarray  # (6, N) J̇, world axes
    Jdot_dq: np.ndarray  # (6,) J̇ q̇ (classical acceleration at zero q̈)
    w: np.ndarray  # (3,) angular velocity


@dataclass
class ChainTerms:
    phi: np.ndarray  # (M,)
    blocks: list[np.ndarray]  # J_φi, (M, N_i) per arm
    drift: np.ndarray  # (M,) the q̈-free part of φ̈


class ClosedChain:
    """The rigid-grasp constraint (A29) among the arms' end-effectors (module docstring)."""

    def __init__(self, mounts: list[Mount], q_ref: list[np.ndarray], *, rows=(0, 1, 2, 3, 4, 5)):
        if len(mounts) < 2:
            raise ConstraintError("a closed chain needs at least two arms")
        self.mounts = list(mounts)
        self.rows = np.asarray(rows, int)
        if (
            self.rows.size == 0
            or np.any((self.rows < 0) | (self.rows > 5))
            or len(set(self.rows.tolist())) != self.rows.size
        ):
            raise ConstraintError("rows must be distinct indices in 0..5 (x, y, z, rx, ry, rz)")
        self._data = [m.robot.new_data() for m in mounts]
        ee = [self.ee(i, q, np.zeros_like(q)) for i, q in enumerate(q_ref)]
        R0 = ee[0].R
        self.d = [R0.T @ (e.p - ee[0].p) for e in ee]  # d_j in arm 0's end-effector frame
        self.R0j = [R0.T @ e.R for e in ee]
        self.m = self.rows.size * (len(mounts) - 1)
        #: the chain's geometry as the kernels take it (coforce.sim.multiarm_kernels)
        self.G = (
            np.array([m.base.rotation for m in mounts], float),
            np.array([m.base.translation for m in mounts], float),
            np.cumsum([0] + [m.robot.n for m in mounts]).astype(np.int64),
            self.rows.astype(np.int64),
            np.array(self.d, float),
            np.array(self.R0j, float),
        )
        self._arms = [PinocchioFrameArm(m.robot) for m in mounts]  # the Python path's terms

    def ee(self, i: int, q: np.ndarray, dq: np.ndarray) -> _EE:
        """Arm i's end-effector pose, Jacobian and J̇q̇ in the world (base pose applied)."""
        mount, data = self.mounts[i], self._data[i]
        model, fid = mount.robot.model, mount.robot.ee_id
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        M = pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        Jd = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
        Rb, tb = mount.base.rotation, mount.base.translation
        Jw = np.vstack([Rb @ J[:3], Rb @ J[3:]])
        Jdw = np.vstack([Rb @ Jd[:3], Rb @ Jd[3:]])
        return _EE(
            p=Rb @ M.translation + tb,
            R=Rb @ M.rotation,
            J=Jw,
            Jd=Jdw,
            Jdot_dq=Jdw @ dq,
            w=Jw[3:] @ dq,
        )

    def terms(self, q: list[np.ndarray], dq: list[np.ndarray]) -> ChainTerms:
        """φ (A29), the blocks J_φi and the drift at (q, q̇): the kernel
        :func:`coforce.sim.multiarm_kernels.chain_terms` (module docstring), run as Python."""
        phi, B, drift = _py.chain_terms(self._arms, self.G, np.concatenate(q), np.concatenate(dq))
        noff = self.G[2]
        blocks = [B[:, noff[i] : noff[i + 1]].copy() for i in range(len(self.mounts))]
        return ChainTerms(phi=phi, blocks=blocks, drift=drift)

    def own_block(self, i: int, q_i: np.ndarray, dq_i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J_φi, J̇_φi), each (M, N_i), from arm i's *own* joint state only (module docstring):
        what a decentralized controller of arm i can compute. For arm 0,
        d/dt([r_j]× J_0,ω) = [ω_0 × r_j]× J_0,ω + [r_j]× J̇_0,ω (the kernel
        :func:`coforce.sim.multiarm_kernels.own_block`)."""
        bR, bt, _, rows, d, _ = self.G
        p, R, J, Jd = _py.to_world(bR[i], bt[i], *self._arms[i].frame(q_i, dq_i))
        return _py.own_block(i, len(self.mounts), rows, d, R, J, Jd, dq_i)

    def wrenches(
        self, blocks_f_unused=None, *, q: list[np.ndarray], f: np.ndarray
    ) -> list[np.ndarray]:
        """World wrench [force; moment about the end-effector] that the object exerts on each arm's
        end-effector for the multiplier f: the w_i with J_iᵀ w_i = J_φiᵀ f."""
        ee = [self.ee(i, qi, np.zeros_like(qi)) for i, qi in enumerate(q)]
        k = self.rows.size
        out = [np.zeros(6) for _ in ee]
        for j in range(1, len(ee)):
            fj = np.zeros(6)
            fj[self.rows] = f[(j - 1) * k : j * k]
            rj = ee[0].R @ self.d[j]
            out[j] += fj
            # J_φj,0ᵀ f_j = J_0ᵀ [−F ; −N − r_j × F]: minus the force, moved to arm 0's frame
            out[0] += np.concatenate([-fj[:3], -fj[3:] - cross3(rj, fj[:3])])
        return out


class ChainState:
    """Everything of the one KKT solve of all arms that depends on (q, q̇) but not on τ: the
    kernels' flat buffer ``raw`` (:func:`coforce.sim.multiarm_kernels.terms_view`)."""

    __slots__ = ("raw",)

    def __init__(self, raw: np.ndarray):
        self.raw = raw

    @property
    def phi(self) -> np.ndarray:
        """(M,) φ (A29) at this state."""
        return _py.terms_view(self.raw)[1]


class MultiArmPlant:
    """L arms in one closed chain (module docstring). State: lists q_i, q̇_i.

    The arithmetic is :mod:`coforce.sim.multiarm_kernels`, compiled or not (``inner_loop``:
    "auto", "compiled" or "python", :mod:`coforce.kernels`; ``compiled`` says which path runs,
    ``why_python`` why not the compiled one)."""

    def __init__(
        self,
        chain: ClosedChain,
        *,
        dt_s: float = 1e-3,
        baumgarte_alpha_per_s: float = 20.0,
        baumgarte_beta_per_s: float = 20.0,
        inner_loop: str = "auto",
    ):
        self.chain = chain
        self.dt_s = dt_s
        self.alpha, self.beta = baumgarte_alpha_per_s, baumgarte_beta_per_s
        self._ab = (float(baumgarte_alpha_per_s), float(baumgarte_beta_per_s))
        self.sizes = [m.robot.n for m in chain.mounts]
        robots = [m.robot for m in chain.mounts]
        self.compiled, self.why_python = chain_backend(robots, inner_loop)
        if self.compiled:
            self._arms = _py.pack_arms([pack_arm(arm_arrays(r)) for r in robots])
            self._k = kernels.compiled("coforce.sim.multiarm_kernels")
        else:  # the plant's own Data
            self._arms, self._k = [PinocchioFrameArm(r) for r in robots], _py
        self._G = chain.G
        L, self._nt = len(robots), int(sum(self.sizes))
        self._size = _py.terms_size(L, chain.m, self._nt, max(self.sizes))
        if self.compiled:
            self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel now, at build time."""
        z, st = np.zeros(self._nt), np.empty(self._size)
        self._k.prepare(self._arms, self._G, z, z, *self._ab, st)
        self._k.force(st, z, np.empty(self.chain.m))
        self._k.solve(st, z)
        self._k.step(
            self._arms, self._G, st, z, z, z, 1e-3, *self._ab, np.empty(2 * self._nt + self.chain.m)
        )

    def _raise(self, status: int) -> None:
        if status == _py.SINGULAR:
            raise ConstraintError(
                "the closed chain's constraint Jacobian is rank-deficient (singular arms or redundant rows)"
            )
        if status == _py.DIVERGED:
            raise NumericalError("the arms' state became NaN/Inf")
        raise NumericalError(
            "NaN/Inf in the closed chain's dynamics (the state or the torque blew up)"
        )

    def prepare(self, q: np.ndarray, dq: np.ndarray) -> ChainState:
        """The τ-independent part of the KKT solve at the stacked (q, q̇) (module docstring)."""
        st = np.empty(self._size)
        status = self._k.prepare(self._arms, self._G, q, dq, *self._ab, st)
        if status:
            self._raise(status)
        return ChainState(st)

    def force(self, st: ChainState, tau: np.ndarray) -> np.ndarray:
        """The multiplier f under the stacked torques τ from prepared terms."""
        f = np.empty(self.chain.m)
        self._k.force(st.raw, tau, f)
        return f

    def _split(self, x: np.ndarray) -> list[np.ndarray]:
        noff = self._G[2]
        return [x[noff[i] : noff[i + 1]] for i in range(len(self.sizes))]

    def dynamics(
        self, q: list[np.ndarray], dq: list[np.ndarray], tau: list[np.ndarray]
    ) -> tuple[list[np.ndarray], np.ndarray]:
        """(q̈_i per arm, f (M,)) from the one KKT system (Schur complement): the kernels
        :func:`coforce.sim.multiarm_kernels.prepare` and :func:`~coforce.sim.multiarm_kernels.solve`."""
        st = self.prepare(np.concatenate(q), np.concatenate(dq))
        ddq, f = self._k.solve(st.raw, np.concatenate(tau))
        return self._split(ddq), f

    def step(self, q, dq, tau, h, *, start: ChainState | None = None):
        """RK4 step of all arms with τ held; returns (q, q̇, f at the start) (the kernel
        :func:`coforce.sim.multiarm_kernels.step`). ``start``: :meth:`prepare` of (q, dq) if
        already computed."""
        qc, vc = np.concatenate(q), np.concatenate(dq)
        st = start if start is not None else self.prepare(qc, vc)
        out = np.empty(2 * self._nt + self.chain.m)
        status = self._k.step(
            self._arms, self._G, st.raw, qc, vc, np.concatenate(tau), h, *self._ab, out
        )
        if status:
            self._raise(status)
        n = self._nt
        return self._split(out[:n]), self._split(out[n : 2 * n]), out[2 * n :]


@dataclass(frozen=True)
class ObjectParams:
    """A rigid object with mass (the option beyond the paper's massless object): mass [kg] and
    principal inertia about its centre of mass in its own frame [kg m²] (diagonal, chosen)."""

    mass_kg: float
    inertia_kgm2: tuple[float, float, float]
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    damping: tuple[float, float] = (
        0.0,
        0.0,
    )  # viscous, −b v [N·s/m] and −b_c ω [N·m·s] (as B_c of B1), chosen

    def __post_init__(self):
        if not (self.mass_kg > 0 and all(i > 0 for i in self.inertia_kgm2)):
            raise ValueError("object mass and inertia must be > 0")
        if not all(b >= 0 for b in self.damping):
            raise ValueError("object damping must be >= 0")


class MassiveObjectPlant:
    """L arms rigidly holding an object **with mass** (module docstring of this file for the arm
    part). The object is a free body (pose p_o, R_o; twist v_o, ω_o, world axes) with its frame
    at the centroid of the end-effectors at the reference configuration and arm 0's orientation.
    Each arm i's end-effector is welded to it: p_i = p_o + R_o c_i, R_i = R_o R_oi, i.e. in
    velocities J_i q̇_i = T_i ν_o, T_i = [I  −[r_i]×; 0  I], r_i = R_o c_i (the selected rows).

    One KKT system: H_i q̈_i = τ_i − h_i + J_iᵀ Sᵀ λ_i and M_o ν̇_o = g_o − gyro − Σ T_iᵀ Sᵀ λ_i, so
    **λ_i is the wrench the object exerts on arm i's end-effector** (world axes, about the
    end-effector point): exactly what arm i's wrist sensor reads (up to the tool between them).

    The object state lives in the plant (``reset`` puts it back at the reference pose, at rest
    or with a given twist). Integration: RK4 for the arms and the object's translation and
    twist; the attitude advances by R ← exp(h ω̄) R with ω̄ the RK4-weighted angular velocity.
    """

    def __init__(
        self,
        mounts: list[Mount],
        q_ref: list[np.ndarray],
        obj: ObjectParams,
        *,
        rows=(0, 1, 2, 3, 4, 5),
        dt_s: float = 1e-3,
        baumgarte_alpha_per_s: float = 20.0,
        baumgarte_beta_per_s: float = 20.0,
    ):
        self.chain = ClosedChain(
            mounts, q_ref, rows=rows
        )  # for the kinematics and the massless readings
        self.mounts, self.obj, self.rows, self.dt_s = list(mounts), obj, np.asarray(rows, int), dt_s
        self.alpha, self.beta = baumgarte_alpha_per_s, baumgarte_beta_per_s
        self._data = [m.robot.new_data() for m in mounts]
        self.sizes = [m.robot.n for m in mounts]
        ee = [self.chain.ee(i, q, np.zeros_like(q)) for i, q in enumerate(q_ref)]
        self.p_ref = np.mean([e.p for e in ee], axis=0)
        self.R_ref = ee[0].R
        self.c = [self.R_ref.T @ (e.p - self.p_ref) for e in ee]
        self.R_oi = [self.R_ref.T @ e.R for e in ee]
        self.reset()

    def reset(self, v: np.ndarray | None = None, w: np.ndarray | None = None) -> None:
        self.p, self.R = self.p_ref.copy(), self.R_ref.copy()
        self.v = np.zeros(3) if v is None else np.asarray(v, float)
        self.w = np.zeros(3) if w is None else np.asarray(w, float)

    def _solve(self, q, dq, tau, p, R, v, w):
        k, L = self.rows.size, len(self.mounts)
        m = k * L
        Ib = np.asarray(self.obj.inertia_kgm2, float)
        I_w = (R * Ib) @ R.T  # R diag(I) Rᵀ
        Mo_inv = np.zeros((6, 6))
        Mo_inv[:3, :3] = np.eye(3) / self.obj.mass_kg
        Mo_inv[3:, 3:] = (R / Ib) @ R.T  # I_w⁻¹ = R diag(1/I) Rᵀ
        b, b_c = self.obj.damping
        g_o = np.concatenate(
            [self.obj.mass_kg * np.asarray(self.obj.gravity) - b * v, -cross3(w, I_w @ w) - b_c * w]
        )
        a_o_free = Mo_inv @ g_o
        D = np.zeros((m, m))
        rhs = np.zeros(m)
        Ja_free = np.zeros(m)
        a_free, HiA = [], []
        Tstack = np.zeros((m, 6))
        nu = np.concatenate([v, w])
        T = np.eye(6)
        for i, mount in enumerate(self.mounts):
            sl = slice(i * k, (i + 1) * k)
            ee = self.chain.ee(i, q[i], dq[i])
            r = R @ self.c[i]
            T[:3, 3:] = -skew(r)  # T_i = [I −[r_i]×; 0 I]
            Ti = T[self.rows]
            A = ee.J[self.rows]
            model, data = mount.robot.model, self._data[i]
            Minv = pin.computeMinverse(model, data, q[i])
            af = pin.aba(model, data, q[i], dq[i], tau[i])
            HA = Minv @ A.T
            a_free.append(af)
            HiA.append(HA)
            Tstack[sl] = Ti
            D[sl, sl] += A @ HA
            # constraint J_i q̇_i − T_i ν_o = 0; position error e_i for Baumgarte
            e = np.concatenate([ee.p - p - r, pin.log3(ee.R @ (R @ self.R_oi[i]).T)])[self.rows]
            de = A @ dq[i] - Ti @ nu
            drift = np.concatenate([ee.Jdot_dq[:3] - cross3(w, cross3(w, r)), ee.Jdot_dq[3:]])[
                self.rows
            ]
            rhs[sl] = -drift - 2 * self.alpha * de - self.beta**2 * e
            Ja_free[sl] = A @ af
        D += Tstack @ Mo_inv @ Tstack.T
        lam = np.linalg.solve(D, rhs - Ja_free + Tstack @ a_o_free)
        ddq = [af + HA @ lam[i * k : (i + 1) * k] for i, (af, HA) in enumerate(zip(a_free, HiA))]
        nu_dot = a_o_free - Mo_inv @ (Tstack.T @ lam)
        return ddq, nu_dot, lam

    def dynamics(self, q, dq, tau):
        """(q̈_i, λ) at the plant's current object state; λ (k·L,) stacks the arms' wrist wrenches."""
        ddq, _, lam = self._solve(q, dq, tau, self.p, self.R, self.v, self.w)
        return ddq, lam

    def wrist_wrenches(self, lam: np.ndarray) -> list[np.ndarray]:
        k = self.rows.size
        return [lam[i * k : (i + 1) * k] for i in range(len(self.mounts))]

    def readings(self, q: list[np.ndarray], lam: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """What each arm's controller reads as "the shared multiplier f" from its *own* wrist
        wrench, through the massless relation (its own block of J_φᵀ f = J_iᵀ w_i): arm j ≥ 1
        reads f_j = w_j; arm 0 (two arms) reads F = −w_0,F, N = −w_0,N + r_1 × w_0,F. With a
        massless object all readings agree; with mass they differ by the object's weight and
        inertia. Returns (per-arm readings (M,), the logged f: the arms j ≥ 1 stacked)."""
        k, L = self.rows.size, len(self.mounts)
        W = self.wrist_wrenches(lam)
        f_log = np.concatenate(W[1:])
        out = []
        for i in range(L):
            if i == 0 and L == 2:
                w0 = np.zeros(6)
                w0[self.rows] = W[0]
                r1 = self.chain.ee(0, q[0], np.zeros_like(q[0])).R @ self.chain.d[1]
                Fv = -w0[:3]
                full = np.concatenate([Fv, -w0[3:] - cross3(r1, Fv)])
                out.append(full[self.rows])
            elif i == 0:
                out.append(
                    np.zeros(k * (L - 1))
                )  # three or more arms: arm 0 cannot separate the pairs
            else:
                fi = np.zeros(k * (L - 1))
                fi[(i - 1) * k : i * k] = W[i]
                out.append(fi if L > 2 else W[i])
        return out, f_log

    def first_stage(self, q, dq, tau):
        """(q̈_i, ν̇_o, λ) at the plant's current object state: what :meth:`step` starts from."""
        return self._solve(q, dq, tau, self.p, self.R, self.v, self.w)

    def step(self, q, dq, tau, h, *, start=None):
        """RK4 step of the arms and the object with τ held; returns (q, q̇, λ at the start of
        the step). ``start``: :meth:`first_stage` of (q, dq, tau) if already computed."""
        add = lambda xs, ys, c: [x + c * y for x, y in zip(xs, ys)]  # noqa: E731
        p0, R0, v0, w0 = self.p, self.R, self.v, self.w

        def f(qq, vv, p, R, v, w):
            ddq, nud, _ = self._solve(qq, vv, tau, p, R, v, w)
            return ddq, nud

        a1, n1, lam1 = (
            self._solve(q, dq, tau, p0, R0, v0, w0) if start is None else start
        )  # λ at the start of the step (returned)
        h2 = h / 2
        v2, V2, W2 = add(dq, a1, h2), v0 + h2 * n1[:3], w0 + h2 * n1[3:]
        a2, n2 = f(add(q, dq, h2), v2, p0 + h2 * v0, pin.exp3(h2 * w0) @ R0, V2, W2)
        v3, V3, W3 = add(dq, a2, h2), v0 + h2 * n2[:3], w0 + h2 * n2[3:]
        a3, n3 = f(add(q, v2, h2), v3, p0 + h2 * V2, pin.exp3(h2 * W2) @ R0, V3, W3)
        v4, V4, W4 = add(dq, a3, h), v0 + h * n3[:3], w0 + h * n3[3:]
        a4, n4 = f(add(q, v3, h), v4, p0 + h * V3, pin.exp3(h * W3) @ R0, V4, W4)
        qn = [
            qi + (h / 6) * (d1 + 2 * d2 + 2 * d3 + d4)
            for qi, d1, d2, d3, d4 in zip(q, dq, v2, v3, v4)
        ]
        vn = [
            vi + (h / 6) * (b1 + 2 * b2 + 2 * b3 + b4)
            for vi, b1, b2, b3, b4 in zip(dq, a1, a2, a3, a4)
        ]
        self.p = p0 + (h / 6) * (v0 + 2 * V2 + 2 * V3 + V4)
        self.R = pin.exp3((h / 6) * (w0 + 2 * W2 + 2 * W3 + W4)) @ R0
        nd = (n1 + 2 * n2 + 2 * n3 + n4) / 6
        self.v, self.w = v0 + h * nd[:3], w0 + h * nd[3:]
        if not all(np.all(np.isfinite(x)) for x in qn + vn) or not np.all(np.isfinite(self.R)):
            raise NumericalError("the arms' or the object's state became NaN/Inf")
        return qn, vn, lam1

    def grasp_points(self) -> np.ndarray:
        """(L, 3) world positions of the grasp points on the object, p_o + R_o c_i, now."""
        return np.array([self.p + self.R @ c for c in self.c])

    def grasp_residual(self, q: list[np.ndarray]) -> float:
        """max_i |p_i(q_i) − (p_o + R_o c_i)| [m]: how far the welds are from closed."""
        pts = self.grasp_points()
        gaps = []
        for i, (m, d, qi) in enumerate(
            zip(self.mounts, self._data, q)
        ):  # positions only: no Jacobians on this per-sample path
            p = m.base.act(m.robot.ee_position(d, qi))
            gaps.append(np.linalg.norm(p - pts[i]))
        return float(max(gaps))

    def energy(self, q, dq) -> float:
        e = 0.0
        for m, qi, vi, d in zip(self.mounts, q, dq, self._data):
            e += 0.5 * vi @ pin.crba(m.robot.model, d, qi) @ vi + pin.computePotentialEnergy(
                m.robot.model, d, qi
            )
        I_w = self.R @ np.diag(self.obj.inertia_kgm2) @ self.R.T
        return (
            e
            + 0.5 * self.obj.mass_kg * self.v @ self.v
            + 0.5 * self.w @ I_w @ self.w
            - self.obj.mass_kg * np.asarray(self.obj.gravity) @ self.p
        )
