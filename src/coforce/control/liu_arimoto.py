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
import pinocchio as pin

from coforce.control.projection import pinv_and_rate
from coforce.errors import CoforceError, ConstraintError
from coforce.models.robot import Robot
from coforce.models.surfaces import RANK_TOL, Surface
from coforce.signals import NO_INFO, Command, Measurement, Step
from coforce.trajectories.joint import DesiredTrajectory

__all__ = [
    "ImplicitGains",
    "ExplicitGains",
    "ImplicitForceController",
    "ExplicitForceController",
    "ExplicitMemory",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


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
        self._model, self._fid, self._gamma = (
            robot.model,
            robot.ee_id,
            float(gains.gamma),
        )  # hot-path locals

    def _law(
        self, t: float, y: Measurement, lam: float, dF: np.ndarray, Kf: np.ndarray | None
    ) -> tuple:
        """One evaluation of (A10)–(A13) (lam = 0, Kf = None) or (A19)–(A22).

        With a = q̇_d − γΔq and b = q̈_d − γΔq̇, Q = I − J⁺J and Q̇ = −(J̇⁺J + J⁺J̇), the
        references are evaluated in the algebraically identical compact form

            q̇_r = a + J⁺(w − J a),                         w = p + λΔF        (A10)/(A19)
            q̈_r = b + J⁺(ṗ + λΔf − J b − J̇ a) + J̇⁺(w − J a)                 (A11)/(A20)

        (expand Q b + Q̇ a + J̇⁺w + J⁺(ṗ + λΔf) to see it), which needs no N×N matrix
        (``A.dot(x)`` is used for ``A @ x`` in this hot path: half the dispatch cost). The
        torque (A13)/(A22) is evaluated as

            τ = rnea(q, q̇, q̈_r) − (C + K_s) s − J_φᵀ f_ff,     f_ff = f_d (− K_f ΔF),

        because RNEA gives H q̈_r + C q̇ + G and C q̇ = C q̇_r + C s: the same law, without
        forming H or G. ``tests/test_liu_arimoto.py`` checks it against the textbook form.
        The kinematics are written flat (as in the plant) for speed.
        """
        model, data, fid = self._model, self._data, self._fid
        q, dq = y.q, y.dq
        g = self._gamma
        d = self.desired.at(t)
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # FK, J, J̇
        p_WE = pin.updateFramePlacement(model, data, fid).translation
        J_v = pin.getFrameJacobian(model, data, fid, _LWA)[:3]  # (3, N)
        Jdot_v = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)[:3]
        _, gx, pt, gx_rate, pt_rate = self.surface.evaluate(p_WE, J_v.dot(dq), t)
        J = gx.dot(J_v)  # (A2) J_φ = ∂φ/∂x J_v                                   (M, N)
        Jd = gx_rate.dot(J_v) + gx.dot(Jdot_v)  # J̇_φ = (d/dt ∂φ/∂x) J_v + ∂φ/∂x J̇_v   (M, N)
        C = pin.computeCoriolisMatrix(model, data, q, dq)  # (A4) ½Ḣ + C
        a = d.dq - g * (q - d.q)  # q̇_d − γΔq
        b = d.ddq - g * (dq - d.dq)  # q̈_d − γΔq̇
        df = y.f - d.f  # Δf (measured force)
        if J.shape[0] == 1:
            # M = 1 (the paper's case): J⁺ = jᵀ/|j|² (A7) and J̇⁺ = (j̇ − 2(j̇·j) J⁺)/|j|², so
            # every J⁺x and J̇⁺x collapses to scalar multiples of the rows j and j̇:
            #   q̇_r = a + k j,                            k = (p + λΔF − j·a)/|j|²   (A10)/(A19)
            #   q̈_r = b + ((c − 2k (j̇·j))/|j|²) j + k j̇,  c = ṗ + λΔf − j·b − j̇·a    (A11)/(A20)
            j, jd = J[0], Jd[0]
            jj = float(j.dot(j))
            if not jj > RANK_TOL:
                raise ConstraintError(
                    f"constraint Jacobian J_phi is singular (J_phi J_phiᵀ = {jj:.3g})"
                )
            k = (lam * float(dF[0]) - float(pt[0]) - float(j.dot(a))) / jj  # p = −∂φ/∂t (A3)
            c = (
                lam * float(df[0]) - float(pt_rate[0]) - float(j.dot(b)) - float(jd.dot(a))
            )  # ṗ = −d/dt ∂φ/∂t
            dq_r = a + k * j  # (A10)/(A19)
            ddq_r = b + ((c - 2.0 * k * float(jd.dot(j))) / jj) * j + k * jd  # (A11)/(A20)
            s = dq - dq_r  # (A12)/(A21)
            f_ff = (
                float(d.f[0]) if Kf is None else float(d.f[0]) - float(Kf[0, 0]) * float(dF[0])
            )  # f_d (− K_f ΔF)
            tau = (
                pin.rnea(model, data, q, dq, ddq_r) - (C + self._Ks).dot(s) - f_ff * j
            )  # (A13)/(A22)
        else:
            Jp, Jpd = pinv_and_rate(J, Jd)  # (N, M) J⁺ (A7) and J̇⁺
            w_Ja = lam * dF - pt - J @ a  # p + λΔF − J a
            dq_r = a + Jp @ w_Ja  # (A10)/(A19): Q a + J⁺(p + λΔF)
            ddq_r = b + Jp @ (lam * df - pt_rate - J @ b - Jd @ a) + Jpd @ w_Ja  # (A11)/(A20)
            s = dq - dq_r  # (A12)/(A21)
            f_ff = d.f if Kf is None else d.f - Kf @ dF  # f_d  or  f_d − K_f ΔF
            tau = (
                pin.rnea(model, data, q, dq, ddq_r) - (C + self._Ks) @ s - J.T @ f_ff
            )  # (A13)/(A22)
        return (
            tau,
            s,
            dq_r,
            ddq_r,
            J,
            df,
        )  # the fields of _Reference (a tuple: this runs every period)

    def _V(self, q: np.ndarray, s: np.ndarray) -> float:
        """½ sᵀ H(q) s (the first term of A15/A24), with this controller's model."""
        H = pin.crba(self.robot.model, self._data, q)
        return 0.5 * float(s @ H @ s)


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
    ):
        super().__init__(robot, surface, desired, gains, period_s=period_s)
        self._zero = np.zeros(surface.m)

    def initial_memory(self) -> None:
        return None

    def reference(self, t: float, y: Measurement, m: None = None) -> _Reference:
        """All intermediate quantities of one sample (for analysis and tests)."""
        return _Reference(*self._law(t, y, 0.0, self._zero, None))

    def step(self, t: float, y: Measurement, m: None, /, *, want_info: bool = False) -> Step:
        """One sample (A10–A13); with ``want_info`` the diagnostics ``{"V": (A15), "s": (A12)}``."""
        tau, s, *_ = self._law(t, y, 0.0, self._zero, None)
        if not want_info:
            return Step(Command(tau=tau, robot=y.robot), None, NO_INFO)
        V = self._V(y.q, s)  # (A15) V = ½ sᵀHs
        return Step(Command(tau=tau, robot=y.robot), None, {"V": V, "s": s})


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
    ):
        if not isinstance(gains, ExplicitGains):
            raise InvalidGain("the explicit controller needs ExplicitGains (gamma, K_s, lam, K_f)")
        super().__init__(robot, surface, desired, gains, period_s=period_s)
        self._Kf = _diag_pd("K_f", gains.K_f, surface.m)
        if self._Kf.shape != (surface.m, surface.m):
            raise InvalidGain(
                f"K_f needs {surface.m} entries (one per constraint), got shape {self._Kf.shape}"
            )

    def initial_memory(self) -> ExplicitMemory:
        return ExplicitMemory(dF=np.zeros(self.surface.m))

    def reference(self, t: float, y: Measurement, m: ExplicitMemory) -> _Reference:
        """All intermediate quantities of one sample (for analysis and tests)."""
        return _Reference(*self._law(t, y, self.gains.lam, m.dF, self._Kf))

    def step(
        self, t: float, y: Measurement, m: ExplicitMemory, /, *, want_info: bool = False
    ) -> Step:
        """One sample (A19–A22); with ``want_info`` the diagnostics ``{"V": (A24), "s": (A21),
        "dF": ΔF}``."""
        tau, s, _, _, _, df = self._law(t, y, self.gains.lam, m.dF, self._Kf)
        m_next = ExplicitMemory(dF=m.dF + self.period_s * df)  # ΔF(t_{k+1}) = ΔF(t_k) + T·Δf(t_k)
        if not want_info:
            return Step(Command(tau=tau, robot=y.robot), m_next, NO_INFO)
        V = self._V(y.q, s) + 0.5 * self.gains.lam * float(m.dF @ m.dF)  # (A24)
        return Step(Command(tau=tau, robot=y.robot), m_next, {"V": V, "s": s, "dF": m.dF})
