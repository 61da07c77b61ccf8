"""Liu & Arimoto (1996): implicit and explicit force control on a moving surface.

Notation (SPEC Part A): Δq = q − q_d, Δf = f − f_d, ΔF = ∫₀ᵗ Δf dt. ``½Ḣ + C`` is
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
which (A24)–(A26) hold (SPEC A.4). tests/test_liu_arimoto.py keeps both facts tested.

Discrete time. The law is evaluated at the sample instants t_k = k·period and held
(zero-order hold). ΔF is integrated by the rectangle rule from the measured force:
ΔF(t_{k+1}) = ΔF(t_k) + period · Δf(t_k); the value at t_k is used in sample k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from coforce.control.projection import pinv_and_rate
from coforce.errors import CoforceError, ConstraintError
from coforce.models.robot import Robot
from coforce.models.surfaces import RANK_TOL, Surface, constraint_terms
from coforce.signals import Command, Measurement
from coforce.trajectories.joint import DesiredTrajectory

__all__ = ["ImplicitGains", "ExplicitGains", "ImplicitForceController", "ExplicitForceController", "ExplicitMemory"]

class InvalidGain(CoforceError, ValueError):
    """A gain is out of its admissible range (named in the message)."""


def _diag_pd(name: str, values, n: int | None = None) -> np.ndarray:
    a = np.asarray(values, float)
    if a.ndim == 0:
        a = a[None]
    if a.ndim == 2:
        if a.shape[0] != a.shape[1] or not np.allclose(a, a.T):
            raise InvalidGain(f"{name} must be a symmetric matrix or a list of diagonal entries, got shape {a.shape}")
        if np.linalg.eigvalsh(a)[0] <= 0:
            raise InvalidGain(f"{name} must be positive definite")
        return a
    if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise InvalidGain(f"{name} must be positive numbers (diagonal of a positive definite matrix), got {a.tolist()}")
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
    H: np.ndarray
    J_phi: np.ndarray
    df: np.ndarray


class _LiuArimoto:
    """Shared machinery: the controller's own model, surface model, desired trajectory and Data."""

    def __init__(self, robot: Robot, surface: Surface, desired: DesiredTrajectory, gains: ImplicitGains, *, period_s: float):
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
            raise InvalidGain(f"K_s needs {n} entries for robot {robot.name!r}, got shape {self._Ks.shape}")
        self._Ks_diag = np.diag(self._Ks).copy() if np.count_nonzero(self._Ks - np.diag(np.diag(self._Ks))) == 0 else None
        self._data = robot.new_data()  # this controller's own scratch, shared with nobody

    def _law(self, t: float, y: Measurement, lam: float, dF: np.ndarray, Kf: np.ndarray | None) -> _Reference:
        """One evaluation of (A10)–(A13) (lam = 0, Kf = None) or (A19)–(A22).

        With a = q̇_d − γΔq and b = q̈_d − γΔq̇, Q = I − J⁺J and Q̇ = −(J̇⁺J + J⁺J̇), the
        references are evaluated in the algebraically identical compact form

            q̇_r = a + J⁺(w − J a),                         w = p + λΔF        (A10)/(A19)
            q̈_r = b + J⁺(ṗ + λΔf − J b − J̇ a) + J̇⁺(w − J a)                 (A11)/(A20)

        (expand Q b + Q̇ a + J̇⁺w + J⁺(ṗ + λΔf) to see it), which needs no N×N matrix.
        """
        g = self.gains.gamma
        d = self.desired.at(t)
        rt = self.robot.terms(self._data, y.q, y.dq)
        st = constraint_terms(self.surface, rt.p_WE, rt.J_v, rt.Jdot_v, y.dq, t)
        J, Jd = st.J_phi, st.Jdot_phi  # (M, N)
        a = d.dq - g * (y.q - d.q)  # q̇_d − γΔq
        b = d.ddq - g * (y.dq - d.dq)  # q̈_d − γΔq̇
        df = y.f - d.f  # Δf (measured force)
        if J.shape[0] == 1 and self._Ks_diag is not None:
            # M = 1 (the paper's case): the same equations with rows as vectors and the M×M
            # quantities as floats, which halves the cost of this function.
            j, jd = J[0], Jd[0]
            jj = float(j @ j)
            if not jj > RANK_TOL:
                raise ConstraintError(f"constraint Jacobian J_phi is singular (J_phi J_phiᵀ = {jj:.3g})")
            jp = j / jj  # J⁺ (A7)
            jpd = (jd - jp * (2.0 * float(jd @ j))) / jj  # J̇⁺
            w_Ja = float(st.p[0]) + lam * float(dF[0]) - float(j @ a)  # p + λΔF − J a
            dq_r = a + jp * w_Ja  # (A10)/(A19)
            ddq_r = b + jp * (float(st.pdot[0]) + lam * float(df[0]) - float(j @ b) - float(jd @ a)) + jpd * w_Ja  # (A11)/(A20)
            s = y.dq - dq_r  # (A12)/(A21)
            f_ff = float(d.f[0]) if Kf is None else float(d.f[0]) - float(Kf[0, 0]) * float(dF[0])  # f_d (− K_f ΔF)
            tau = rt.H @ ddq_r + rt.C @ dq_r + rt.G - self._Ks_diag * s - j * f_ff  # (A13)/(A22)
        else:
            Jp, Jpd = pinv_and_rate(J, Jd)  # (N, M) J⁺ (A7) and J̇⁺
            w_Ja = st.p + lam * dF - J @ a  # p + λΔF − J a
            dq_r = a + Jp @ w_Ja  # (A10)/(A19): Q a + J⁺(p + λΔF)
            ddq_r = b + Jp @ (st.pdot + lam * df - J @ b - Jd @ a) + Jpd @ w_Ja  # (A11)/(A20)
            s = y.dq - dq_r  # (A12)/(A21)
            f_ff = d.f if Kf is None else d.f - Kf @ dF  # f_d  or  f_d − K_f ΔF
            tau = rt.H @ ddq_r + rt.C @ dq_r + rt.G - self._Ks @ s - J.T @ f_ff  # (A13)/(A22)
        return _Reference(tau=tau, s=s, dq_r=dq_r, ddq_r=ddq_r, H=rt.H, J_phi=J, df=df)


class ImplicitForceController(_LiuArimoto):
    """Implicit force controller (A10–A13): force by feedforward of f_d only; no force sensor.

    The measured force in the :class:`Measurement` is ignored. Memory: none (``None``).
    """

    def __init__(self, robot: Robot, surface: Surface, desired: DesiredTrajectory, gains: ImplicitGains, *, period_s: float):
        super().__init__(robot, surface, desired, gains, period_s=period_s)
        self._zero = np.zeros(surface.m)

    def initial_memory(self) -> None:
        return None

    def reference(self, t: float, y: Measurement, m: None = None) -> _Reference:
        return self._law(t, y, 0.0, self._zero, None)

    def step(self, t: float, y: Measurement, m: None) -> tuple[Command, None, dict]:
        """One sample; also returns diagnostics ``{"V": (A15), "s": (A12)}`` for logging."""
        r = self._law(t, y, 0.0, self._zero, None)
        V = 0.5 * float(r.s @ r.H @ r.s)  # (A15) V = ½ sᵀHs
        return Command(tau=r.tau, robot=y.robot), None, {"V": V, "s": r.s}

    def __call__(self, t: float, y: Measurement, m: None) -> tuple[Command, None]:
        return Command(tau=self._law(t, y, 0.0, self._zero, None).tau, robot=y.robot), None


class ExplicitForceController(_LiuArimoto):
    """Explicit force controller (A19–A22) with integral force feedback; needs the force sensor.

    Memory: :class:`ExplicitMemory` holding ΔF.
    """

    def __init__(self, robot: Robot, surface: Surface, desired: DesiredTrajectory, gains: ExplicitGains, *, period_s: float):
        if not isinstance(gains, ExplicitGains):
            raise InvalidGain("the explicit controller needs ExplicitGains (gamma, K_s, lam, K_f)")
        super().__init__(robot, surface, desired, gains, period_s=period_s)
        self._Kf = _diag_pd("K_f", gains.K_f, surface.m)
        if self._Kf.shape != (surface.m, surface.m):
            raise InvalidGain(f"K_f needs {surface.m} entries (one per constraint), got shape {self._Kf.shape}")

    def initial_memory(self) -> ExplicitMemory:
        return ExplicitMemory(dF=np.zeros(self.surface.m))

    def reference(self, t: float, y: Measurement, m: ExplicitMemory) -> _Reference:
        return self._law(t, y, self.gains.lam, m.dF, self._Kf)

    def step(self, t: float, y: Measurement, m: ExplicitMemory) -> tuple[Command, ExplicitMemory, dict]:
        """One sample; also returns diagnostics ``{"V": (A24), "s": (A21), "dF": ΔF}``."""
        r = self._law(t, y, self.gains.lam, m.dF, self._Kf)
        V = 0.5 * float(r.s @ r.H @ r.s) + 0.5 * self.gains.lam * float(m.dF @ m.dF)  # (A24)
        m_next = ExplicitMemory(dF=m.dF + self.period_s * r.df)  # ΔF(t_{k+1}) = ΔF(t_k) + T·Δf(t_k)
        return Command(tau=r.tau, robot=y.robot), m_next, {"V": V, "s": r.s, "dF": m.dF}

    def __call__(self, t: float, y: Measurement, m: ExplicitMemory) -> tuple[Command, ExplicitMemory]:
        r = self._law(t, y, self.gains.lam, m.dF, self._Kf)
        return Command(tau=r.tau, robot=y.robot), ExplicitMemory(dF=m.dF + self.period_s * r.df)  # ΔF += T·Δf
