"""Liu & Arimoto (1996): implicit and explicit force control on a moving surface.

Notation (docs/theory.md Part A): Δq = q − q_d, Δf = f − f_d, ΔF = ∫₀ᵗ Δf dt. ``½Ḣ + C`` is
Pinocchio's Coriolis matrix (``RobotTerms.C``).

Implicit controller (Section 4, no force sensor)::

    q̇_r = Q(q̇_d − γΔq) + J⁺p                                              (A10)
    q̈_r = Q(q̈_d − γΔq̇) + Q̇(q̇_d − γΔq) + J⁺ṗ + J̇⁺p                        (A11)
    s   = q̇ − q̇_r = Q(Δq̇ + γΔq)                                          (A12)
    τ   = H q̈_r + (½Ḣ + C) q̇_r + G − K_s s − J_φᵀ f_d                       (A13)
    V   = ½ sᵀ H s,  V̇ = −sᵀ K_s s                                         (A15, A16)

Explicit controller (Section 5, force sensor, integral force feedback)::

    q̇_r = Q(q̇_d − γΔq) + J⁺(p + λΔF)                                     (A19)
    q̈_r = Q(q̈_d − γΔq̇) + Q̇(q̇_d − γΔq) + J̇⁺(p + λΔF) + J⁺(ṗ + λΔf)       (A20)
    s   = Q(Δq̇ + γΔq) − λ J⁺ ΔF,  J_φ s = −λΔF                           (A21, A26)
    τ   = H q̈_r + (½Ḣ + C) q̇_r + G − K_s s − J_φᵀ(f_d − K_f ΔF)            (A22)
    V   = ½ sᵀ H s + (λ/2) ΔFᵀΔF,  V̇ = −sᵀK_s s − λ ΔFᵀK_fΔF             (A24, A25)

Sign of λΔF in (A19): the OCR of the paper reads ``p − λΔF``; ``+λΔF`` is the sign under
which (A24)–(A26) hold (Section 5). tests/test_liu_arimoto.py keeps both facts tested.

Discrete time. The law is evaluated at the sample instants t_k = k·period and held
(zero-order hold). ΔF is integrated by the rectangle rule from the measured force:
ΔF(t_{k+1}) = ΔF(t_k) + period · Δf(t_k); the value at t_k is used in sample k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce import kernels
from coforce.control import liu_arimoto_kernels as _py_kernels
from coforce.errors import CoforceError, ConstraintError
from coforce.models.rbd import arm_backend
from coforce.models.robot import Robot
from coforce.models.surfaces import Surface
from coforce.signals import NO_INFO, Command, Measurement, Step
from coforce.trajectories.joint import DesiredTrajectory

__all__ = [
    "ImplicitGains",
    "ExplicitGains",
    "ImplicitForceController",
    "ExplicitForceController",
    "ExplicitMemory",
]


class InvalidGain(CoforceError, ValueError):
    """A gain is out of its admissible range (named in the message)."""


def _diag_pd(name: str, values, n: int | None = None) -> np.ndarray:
    a = np.asarray(values, float)
    if a.ndim == 0:
        a = a[None]
    if a.ndim == 2:
        if a.shape[0] != a.shape[1] or not np.allclose(a, a.T):
            raise InvalidGain(
                f"{name} must be a symmetric matrix or a list of diagonal entries, got shape {a.shape}"
            )
        if np.linalg.eigvalsh(a)[0] <= 0:
            raise InvalidGain(f"{name} must be positive definite")
        return a
    if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise InvalidGain(
            f"{name} must be positive numbers (diagonal of a positive definite matrix), got {a.tolist()}"
        )
    if n is not None and a.size not in (1, n):
        raise InvalidGain(f"{name} needs {n} diagonal entries, got {a.size}")
    return np.diag(a if a.size == n or n is None else np.full(n, a[0]))


@dataclass(frozen=True)
class ImplicitGains:
    """Gains of the implicit controller (A10–A13).

    gamma: γ > 0 [1/s], position error feedback in the reference (A10).
    K_s: diagonal entries (or full SPD matrix) of K_s ≻ 0 [N·m·s/rad] (A13).
    """

    gamma: float
    K_s: tuple[float, ...]

    def __post_init__(self):
        if not (np.isfinite(self.gamma) and self.gamma > 0):
            raise InvalidGain(f"gamma must be > 0, got {self.gamma}")
        _diag_pd("K_s", self.K_s)


@dataclass(frozen=True)
class ExplicitGains(ImplicitGains):
    """Gains of the explicit controller (A19–A22): those of :class:`ImplicitGains` plus

    lam: λ > 0 [1/(N·s)·m…], weight of the integrated force error in the reference (A19);
         the paper keeps it small (Remark 4).
    K_f: diagonal entries (M) of K_f ≻ 0, integral force feedback gain (A22).
    """

    lam: float = 0.01
    K_f: tuple[float, ...] = (100.0,)

    def __post_init__(self):
        super().__post_init__()
        if not (np.isfinite(self.lam) and self.lam > 0):
            raise InvalidGain(f"lam must be > 0, got {self.lam}")
        _diag_pd("K_f", self.K_f)


@dataclass(frozen=True, slots=True)
class ExplicitMemory:
    """ΔF = ∫ Δf dt (M,) at the current sample [N·s]."""

    dF: np.ndarray


@dataclass(slots=True)
class _Reference:
    """Everything one sample of the law computes (returned for logging and tests)."""

    tau: np.ndarray
    s: np.ndarray
    dq_r: np.ndarray
    ddq_r: np.ndarray
    J_phi: np.ndarray
    df: np.ndarray


class _LiuArimoto:
    """Shared machinery: the controller's own model, surface model, desired trajectory and Data."""

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        desired: DesiredTrajectory,
        gains: ImplicitGains,
        *,
        period_s: float,
        inner_loop: str = "auto",
    ):
        if not period_s > 0:
            raise InvalidGain(f"period_s must be > 0, got {period_s}")
        self.robot = robot
        self.surface = surface
        self.desired = desired
        self.gains = gains
        self.period_s = float(period_s)
        n = robot.n
        self._Ks = _diag_pd("K_s", gains.K_s, n)
        if self._Ks.shape != (n, n):
            raise InvalidGain(
                f"K_s needs {n} entries for robot {robot.name!r}, got shape {self._Ks.shape}"
            )
        self._data = robot.new_data()  # this controller's own scratch, shared with nobody
        self._gamma = float(gains.gamma)
        # the arithmetic: liu_arimoto_kernels.law, compiled or not (coforce.kernels)
        self.compiled, self._A, self._S, self.why_python = arm_backend(robot, surface, inner_loop)
        self._k = (
            kernels.compiled("coforce.control.liu_arimoto_kernels")
            if self.compiled
            else _py_kernels
        )
        m = self._m = int(surface.m)
        self._n = int(robot.n)
        self._lam, self._Kf_law, self._zero = 0.0, np.zeros((m, m)), np.zeros(m)
        if self.compiled:  # compile (or load from the cache) now, not in the first sample
            z, zm, n = np.zeros(self._n), np.zeros(m), self._n
            self._k.law(
                self._A,
                self._S,
                0.0,
                z,
                z,
                zm,
                z,
                z,
                z,
                zm,
                1.0,
                0.0,
                zm,
                self._Kf_law,
                self._Ks,
                np.empty(4 * n + m * n + m + 2),
            )

    def _law_out(self, t: float, y: Measurement, dF: np.ndarray) -> np.ndarray:
        """One evaluation of (A10)–(A13) (λ = 0, K_f = 0) or (A19)–(A22): the kernel
        :func:`coforce.control.liu_arimoto_kernels.law`, which documents the compact form
        evaluated and the layout of the array returned (τ, s, q̇_r, q̈_r, J_φ, Δf, V, a)."""
        d = self.desired.at(t)
        N, M = self._n, self._m
        out = np.empty(4 * N + M * N + M + 2)
        status = self._k.law(
            self._A,
            self._S,
            t,
            y.q,
            y.dq,
            y.f,
            d.q,
            d.dq,
            d.ddq,
            d.f,
            self._gamma,
            self._lam,
            dF,
            self._Kf_law,
            self._Ks,
            out,
        )
        if status:
            a = float(out[4 * N + M * N + M + 1])
            if M == 1:
                raise ConstraintError(
                    f"constraint Jacobian J_phi is singular (J_phi J_phiᵀ = {a:.3g})"
                )
            raise ConstraintError(
                f"constraint Jacobian J_phi has rank < {M} (smallest eigenvalue of J_phi J_phiᵀ = {a:.3g})"
            )
        return out

    def _law(self, t: float, y: Measurement, dF: np.ndarray) -> tuple:
        """:meth:`_law_out` as (τ, s, q̇_r, q̈_r, J_φ, Δf, V)."""
        out = self._law_out(t, y, dF)
        N, M = self._n, self._m
        o = 4 * N + M * N
        return (
            out[:N],
            out[N : 2 * N],
            out[2 * N : 3 * N],
            out[3 * N : 4 * N],
            out[4 * N : o].reshape(M, N),
            out[o : o + M],
            float(out[o + M]),
        )


class ImplicitForceController(_LiuArimoto):
    """Implicit force controller (A10–A13): force by feedforward of f_d only; no force sensor.

    The measured force in the :class:`Measurement` is ignored. Memory: none (``None``).
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        desired: DesiredTrajectory,
        gains: ImplicitGains,
        *,
        period_s: float,
        inner_loop: str = "auto",
    ):
        super().__init__(robot, surface, desired, gains, period_s=period_s, inner_loop=inner_loop)
        self._zero = np.zeros(surface.m)

    def initial_memory(self) -> None:
        return None

    def reference(self, t: float, y: Measurement, m: None = None) -> _Reference:
        """All intermediate quantities of one sample (for analysis and tests)."""
        return _Reference(*self._law(t, y, self._zero)[:6])

    def step(self, t: float, y: Measurement, m: None, /, *, want_info: bool = False) -> Step:
        """One sample (A10–A13); with ``want_info`` the diagnostics ``{"V": (A15), "s": (A12)}``."""
        out, N = self._law_out(t, y, self._zero), self._n
        if not want_info:
            return Step(Command(tau=out[:N], robot=y.robot), None, NO_INFO)
        V = float(out[4 * N + self._m * N + self._m])  # (A15) V = ½ sᵀHs
        return Step(Command(tau=out[:N], robot=y.robot), None, {"V": V, "s": out[N : 2 * N]})


class ExplicitForceController(_LiuArimoto):
    """Explicit force controller (A19–A22) with integral force feedback; needs the force sensor.

    Memory: :class:`ExplicitMemory` holding ΔF.
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        desired: DesiredTrajectory,
        gains: ExplicitGains,
        *,
        period_s: float,
        inner_loop: str = "auto",
    ):
        if not isinstance(gains, ExplicitGains):
            raise InvalidGain("the explicit controller needs ExplicitGains (gamma, K_s, lam, K_f)")
        super().__init__(robot, surface, desired, gains, period_s=period_s, inner_loop=inner_loop)
        self._Kf = _diag_pd("K_f", gains.K_f, surface.m)
        if self._Kf.shape != (surface.m, surface.m):
            raise InvalidGain(
                f"K_f needs {surface.m} entries (one per constraint), got shape {self._Kf.shape}"
            )
        self._lam, self._Kf_law = float(gains.lam), self._Kf

    def initial_memory(self) -> ExplicitMemory:
        return ExplicitMemory(dF=np.zeros(self.surface.m))

    def reference(self, t: float, y: Measurement, m: ExplicitMemory) -> _Reference:
        """All intermediate quantities of one sample (for analysis and tests)."""
        return _Reference(*self._law(t, y, m.dF)[:6])

    def step(
        self, t: float, y: Measurement, m: ExplicitMemory, /, *, want_info: bool = False
    ) -> Step:
        """One sample (A19–A22); with ``want_info`` the diagnostics ``{"V": (A24), "s": (A21),
        "dF": ΔF}``."""
        out, N, M = self._law_out(t, y, m.dF), self._n, self._m
        o = 4 * N + M * N
        # ΔF(t_{k+1}) = ΔF(t_k) + T·Δf(t_k)
        m_next = ExplicitMemory(dF=m.dF + self.period_s * out[o : o + M])
        tau = out[:N]
        if not want_info:
            return Step(Command(tau=tau, robot=y.robot), m_next, NO_INFO)
        info = {"V": float(out[o + M]), "s": out[N : 2 * N], "dF": m.dF}  # (A24), (A21)
        return Step(Command(tau=tau, robot=y.robot), m_next, info)
