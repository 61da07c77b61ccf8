"""Decentralized cooperation of L arms holding one object (Liu & Arimoto, Section 6; docs/theory.md A.6).

For arm i the closed chain φ(q₁, …, q_L) = 0 (A29) is *rheonomic*: the other arms' motion plays
the role of time, J_φi q̇_i = p_i := −Σ_{j≠i} J_φj q̇_j (A30, A31). p_i is never measured (it
needs the other arms' velocities); arm i replaces it by its desired value corrected by its own
integral (A32, A33):

    P_i = ∫ J_φi q̇_i dt,   P_di = ∫ p_di dt,   p_di = J_φi(q_d) q̇_di,   ΔP_i = P_i − P_di
    q̇_ri = Q_i(q̇_di − γ_iΔq_i) + J_φi⁺(p_di − βΔP_i [+ λΔF])                  (implicit [explicit])
    q̈_ri = Q_i(q̈_di − γ_iΔq̇_i) + Q̇_i(q̇_di − γ_iΔq_i) + J̇_φi⁺(…) + J_φi⁺(ṗ_di − βΔp_i [+ λΔf])
    τ_i  = H_i q̈_ri + C_i q̇_ri + G_i − K_si s_i − J_φiᵀ(f_d [− K_f ΔF]),   s_i = q̇_i − q̇_ri

with Δp_i = J_φi q̇_i − p_di. Σ_i Δp_i = 0 and Σ_i ΔP_i = 0 (A35) make the cross term of
V̇ = −Σ s_iᵀK_si s_i + Σ(Δp_i + βΔP_i)ᵀΔf (A36, A37) vanish — which needs **β equal on every
arm** (and K_f too, in the explicit law): :func:`check_equal_gains` enforces it. It also needs
J_φi J_φi⁺ = I, i.e. J_φi of full row rank M (M ≤ N_i: two non-redundant arms, or M = N_i);
with more constraint rows than joints (three 6-DOF arms in a rigid grasp) J_φi⁺ is the
left inverse (JᵀJ)⁻¹Jᵀ and the cancellation no longer holds exactly — say so when you use it.

Each controller uses only its own q_i, q̇_i, its own force measurement (the shared multiplier f
as its own wrist sensor sees it), its own integrals and the shared, precomputed desired
trajectory. J_φi and J̇_φi come from arm i's own joint state (:meth:`ClosedChain.own_block`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce import kernels
from coforce.control import cooperation_kernels as _py_kernels
from coforce.control.liu_arimoto import InvalidGain, _diag_pd
from coforce.errors import ConstraintError, ModelError
from coforce.models.rbd import PinocchioFrameArm, arm_arrays, pack_arm, unsupported
from coforce.signals import NO_INFO, Command, Measurement, Step

__all__ = [
    "CooperationGains",
    "CooperationMemory",
    "CooperativeArmController",
    "ArmPlan",
    "check_equal_gains",
    "chain_backend",
]


@dataclass(frozen=True)
class CooperationGains:
    """Arm i's gains: γ_i [1/s], K_si (diagonal), β [1/s] (equal on all arms), and for the explicit
    law λ_i and K_f (equal on all arms)."""

    gamma: float
    K_s: tuple[float, ...]
    beta: float
    lam: float | None = None
    K_f: tuple[float, ...] | None = None

    def __post_init__(self):
        if not (
            np.isfinite(self.gamma) and self.gamma > 0 and np.isfinite(self.beta) and self.beta > 0
        ):
            raise InvalidGain(
                f"gamma and beta must be > 0, got gamma={self.gamma}, beta={self.beta}"
            )
        _diag_pd("K_s", self.K_s)
        if (self.lam is None) != (self.K_f is None):
            raise InvalidGain("the explicit law needs both lam and K_f (the implicit law neither)")
        if self.lam is not None:
            if not self.lam > 0:
                raise InvalidGain(f"lam must be > 0, got {self.lam}")
            _diag_pd("K_f", self.K_f)


def check_equal_gains(gains: list[CooperationGains], *, experimental: bool = False) -> None:
    """Theorem 4 needs the same β (and K_f) on every arm; raise unless ``experimental``."""
    if experimental:
        return
    betas = {g.beta for g in gains}
    if len(betas) > 1:
        raise InvalidGain(
            f"beta must be equal on every arm for the cancellation of (A37) (got {sorted(betas)}); "
            "set experimental = true to run anyway (the proof no longer holds)"
        )
    kfs = {None if g.K_f is None else tuple(g.K_f) for g in gains}
    if len(kfs) > 1:
        raise InvalidGain(
            "K_f must be equal on every arm (Theorem 4, explicit law); set experimental = true to run anyway"
        )


@dataclass(frozen=True)
class ArmPlan:
    """Arm i's share of the shared desired trajectory, on a uniform grid: q_di, q̇_di, q̈_di (K, N_i),
    p_di, ṗ_di, P_di (K, M), and the shared internal-force setpoint f_d (M,)."""

    dt_s: float
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    P: np.ndarray
    f_d: np.ndarray

    def index(self, t: float) -> int:
        k = int(round(t / self.dt_s))
        return min(max(k, 0), len(self.q) - 1)


@dataclass(frozen=True, slots=True)
class CooperationMemory:
    P: np.ndarray  # (M,) P_i = ∫ J_φi q̇_i dt (A32)
    dF: np.ndarray  # (M,) ΔF = ∫ Δf dt (explicit law; zeros otherwise)


def chain_backend(robots, inner_loop: str = "auto") -> tuple[bool, str | None]:
    """(compiled, why not) for a closed chain of these arms (coforce.kernels): "compiled" (an
    error, naming why, when an arm or the machine can not), "python", or "auto"."""
    from coforce.kernels import BACKENDS, why_unavailable

    if inner_loop not in BACKENDS:
        raise ModelError(f"inner_loop must be one of {', '.join(BACKENDS)}, got {inner_loop!r}")
    if inner_loop == "python":
        return False, "inner_loop = 'python'"
    why = why_unavailable()
    for r in robots:
        why = why or (None if unsupported(r) is None else f"robot {r.name!r}: {unsupported(r)}")
    if why is not None and inner_loop == "compiled":
        raise ModelError(f"inner_loop = 'compiled' is not possible: {why}")
    return why is None, why


class CooperativeArmController:
    """Arm i's implicit or explicit cooperation law (module docstring); the controller contract.

    The arithmetic is :func:`coforce.control.cooperation_kernels.law`, compiled or not
    (``inner_loop``: "auto", "compiled" or "python", :mod:`coforce.kernels`; ``compiled`` says
    which path runs, ``why_python`` why not the compiled one)."""

    def __init__(
        self,
        arm: int,
        chain,
        plan: ArmPlan,
        gains: CooperationGains,
        *,
        period_s: float,
        inner_loop: str = "auto",
    ):
        self.arm, self.chain, self.plan, self.gains, self.period_s = (
            int(arm),
            chain,
            plan,
            gains,
            float(period_s),
        )
        self.robot = chain.mounts[arm].robot
        self._Ks = _diag_pd("K_s", gains.K_s, self.robot.n)
        if self._Ks.shape != (self.robot.n, self.robot.n):
            raise InvalidGain(f"K_s needs {self.robot.n} entries for arm {arm}")
        self.explicit = gains.lam is not None
        self._Kf = _diag_pd("K_f", gains.K_f, chain.m) if self.explicit else None
        # constant over the run: built once here, not every sample
        self._Kf_law = self._Kf if self.explicit else np.zeros((chain.m, chain.m))
        self._g, self._beta = float(gains.gamma), float(gains.beta)
        self._lam = float(gains.lam or 0.0)
        self.compiled, self.why_python = chain_backend([self.robot], inner_loop)
        if self.compiled:
            self._A = pack_arm(arm_arrays(self.robot))
            self._k = kernels.compiled("coforce.control.cooperation_kernels")
        else:  # its own Data
            self._A, self._k = PinocchioFrameArm(self.robot), _py_kernels
        self._out = 2 * self.robot.n + 4 * chain.m + 1
        if self.compiled:  # compile (or load from numba's cache) at build time
            self._law(0.0, Measurement(0.0, plan.q[0], plan.dq[0], plan.f_d), self.initial_memory())

    def initial_memory(self) -> CooperationMemory:
        return CooperationMemory(P=np.zeros(self.chain.m), dF=np.zeros(self.chain.m))

    def _law(self, t: float, y: Measurement, m: CooperationMemory):
        pl = self.plan
        k = pl.index(t)
        out = np.empty(self._out)
        status = self._k.law(
            self._A,
            self.chain.G,
            self.arm,
            y.q,
            y.dq,
            y.f,
            pl.q[k],
            pl.dq[k],
            pl.ddq[k],
            pl.p[k],
            pl.pdot[k],
            pl.P[k],
            pl.f_d,
            m.P,
            m.dF,
            self._g,
            self._beta,
            self._lam,
            self._Ks,
            self._Kf_law,
            self.explicit,
            self.period_s,
            out,
        )
        if status:
            raise ConstraintError(
                f"t = {t:.6g} s: arm {self.arm}'s constraint Jacobian J_phi_i is rank-deficient"
            )
        n, M = self.robot.n, self.chain.m
        o = 2 * n
        m_next = CooperationMemory(
            P=out[o + 2 * M + 1 : o + 3 * M + 1], dF=out[o + 3 * M + 1 : o + 4 * M + 1]
        )
        return Command(tau=out[:n], robot=self.arm), m_next, out

    def step(
        self, t: float, y: Measurement, m: CooperationMemory, /, *, want_info: bool = False
    ) -> Step:
        """One sample; with ``want_info`` the diagnostics: V (arm i's share of A36), s_i, ΔP_i,
        Δp_i."""
        cmd, m_next, out = self._law(t, y, m)
        if not want_info:
            return Step(cmd, m_next, NO_INFO)
        n, M = self.robot.n, self.chain.m
        o = 2 * n
        return Step(
            cmd,
            m_next,
            {
                "V": float(out[o + 2 * M]),
                "s": out[n:o],
                "dP": out[o : o + M],
                "dp": out[o + M : o + 2 * M],
            },
        )
