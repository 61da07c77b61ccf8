"""Moving (rheonomic) surfaces φ(x, t) = 0 in task space, and their joint-space terms.

A surface gives, at an end-effector position x (world, m) and time t (s):

    φ(x, t)            (M,)    constraint value; normalise it so ∂φ/∂x has unit rows and the
                               multiplier f is the normal force in newtons (docs/theory.md A.1)
    ∂φ/∂x              (M, 3)
    ∂φ/∂t              (M,)
    d/dt ∂φ/∂x         (M, 3)  = ∂²φ/∂x² ẋ + ∂²φ/∂x∂t, along the motion ẋ
    d/dt ∂φ/∂t         (M,)    = ∂²φ/∂t∂x ẋ + ∂²φ/∂t²

:func:`constraint_terms` turns them into the joint-space quantities of (A2)–(A3):

    J_φ = ∂φ/∂x · J_v,  p = −∂φ/∂t,  J̇_φ = (d/dt ∂φ/∂x) J_v + ∂φ/∂x · J̇_v,  ṗ = −d/dt ∂φ/∂t.

Writing your own surface
------------------------
Subclass :class:`Surface`, set ``m`` and implement ``phi``; implement ``grad_x`` and
``partial_t`` too if you can (the defaults are central differences). The second-order
terms default to a directional central difference of ``grad_x``/``partial_t`` along
(ẋ, 1), accurate to about 1e-7 relative when the first derivatives are analytic and to
about 1e-5 when they are the defaults too (tested in tests/test_surfaces.py)::

    class Wave(Surface):
        m = 1
        def phi(self, x, t):        # z = 0.2 + 0.01 sin(2πt) sin(10x)
            return np.array([x[2] - 0.2 - 0.01 * np.sin(2*np.pi*t) * np.sin(10*x[0])])

Built-in surfaces: :class:`TiltingPlane` (the paper's), :class:`Plane` (translating, turning
about its normal), :class:`MovingSphere` and :class:`Cylinder` (moving centre, breathing
radius). Tasks drawn on them: :mod:`coforce.trajectories.surface_tasks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coforce.errors import CoforceError, ModelError
from coforce.models import surface_kernels as _sk

__all__ = [
    "Surface",
    "TiltingPlane",
    "MovingSphere",
    "Plane",
    "Cylinder",
    "StackedSurface",
    "SurfaceTerms",
    "constraint_terms",
    "check_surface",
    "RANK_TOL",
]

#: smallest admissible eigenvalue of J_φ J_φᵀ (or J_φ H⁻¹ J_φᵀ); below it the constraint
#: Jacobian is treated as rank-deficient (chosen: 1e-10, i.e. σ_min ≈ 1e-5).
RANK_TOL = 1e-10


class Surface:
    """Base class of a moving surface with ``m`` scalar constraints (see module docstring)."""

    m: int = 1
    #: relative step of the default finite differences (chosen: ~cube root of eps for
    #: central differences of analytic first derivatives)
    fd_step: float = 1e-6

    def phi(self, x: np.ndarray, t: float) -> np.ndarray:
        raise NotImplementedError

    def grad_x(self, x: np.ndarray, t: float) -> np.ndarray:
        """∂φ/∂x, (M, 3). Default: central differences of :meth:`phi`."""
        h = self.fd_step * max(1.0, float(np.max(np.abs(x))))
        cols = []
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            cols.append((self.phi(x + e, t) - self.phi(x - e, t)) / (2 * h))
        return np.stack(cols, axis=1)

    def partial_t(self, x: np.ndarray, t: float) -> np.ndarray:
        """∂φ/∂t, (M,). Default: central difference of :meth:`phi`."""
        h = self.fd_step * max(1.0, abs(t))
        return (self.phi(x, t + h) - self.phi(x, t - h)) / (2 * h)

    def _rate_step(self, method: str) -> float:
        # Outer step of the directional difference. If the first derivative is itself the
        # default central difference, a nested 1e-6 × 1e-6 difference loses ~eps/h² ≈ 1e-4
        # to round-off; 1e-4 outside balances round-off (~2e-6) and truncation (~1e-8).
        nested = getattr(type(self), method) is getattr(Surface, method)
        return 1e-4 if nested else self.fd_step

    def grad_x_rate(self, x: np.ndarray, xdot: np.ndarray, t: float) -> np.ndarray:
        """d/dt ∂φ/∂x along (ẋ, 1), (M, 3). Default: directional central difference."""
        h = self._rate_step("grad_x")
        return (self.grad_x(x + h * xdot, t + h) - self.grad_x(x - h * xdot, t - h)) / (2 * h)

    def partial_t_rate(self, x: np.ndarray, xdot: np.ndarray, t: float) -> np.ndarray:
        """d/dt ∂φ/∂t along (ẋ, 1), (M,). Default: directional central difference."""
        h = self._rate_step("partial_t")
        return (self.partial_t(x + h * xdot, t + h) - self.partial_t(x - h * xdot, t - h)) / (2 * h)

    def kernel_parts(self) -> list[tuple[int, tuple[float, ...]]] | None:
        """The surface as parts of :mod:`coforce.models.surface_kernels` (kind, parameters),
        or None: a surface of one's own runs the Python path (its ``evaluate``)."""
        return None

    def evaluate(self, x: np.ndarray, xdot: np.ndarray, t: float) -> tuple[np.ndarray, ...]:
        """All five terms at once: (φ, ∂φ/∂x, ∂φ/∂t, d/dt ∂φ/∂x, d/dt ∂φ/∂t).

        Override for speed when the terms share work (the built-in surfaces do)."""
        return (
            self.phi(x, t),
            self.grad_x(x, t),
            self.partial_t(x, t),
            self.grad_x_rate(x, xdot, t),
            self.partial_t_rate(x, xdot, t),
        )


@dataclass(frozen=True)
class TiltingPlane(Surface):
    """A plane through ``center`` whose unit normal tilts with a sinusoidal angle (A38–A39).

        n(α) = cos α · n0 + sin α · b0,   α(t) = α0 + A sin(ω t + ψ),   φ = n(α(t))ᵀ (x − c).

    The paper's plane (A38) is n0 = (0, 0, 1), b0 = (−1, 0, 0), so n = (−sin α, 0, cos α);
    α0 = π/4, A = π/12, ω = π rad/s (A39).
    """

    center: tuple[float, float, float] = (0.55, 0.0, 0.2)
    alpha0_rad: float = np.pi / 4
    amplitude_rad: float = np.pi / 12
    omega_rad_s: float = np.pi
    phase_rad: float = 0.0
    n0: tuple[float, float, float] = (0.0, 0.0, 1.0)
    b0: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    m: int = 1

    def __post_init__(self) -> None:
        n0, b0 = _unit_pair("TiltingPlane", "n0 and b0", self.n0, self.b0)
        object.__setattr__(self, "_n0", n0)
        object.__setattr__(self, "_b0", b0)
        object.__setattr__(self, "_c", np.asarray(self.center, float))
        object.__setattr__(self, "_P", _sk.pack(self.kernel_parts()))

    # α and its derivatives (A39)
    def alpha(self, t: float) -> tuple[float, float, float]:
        w, a = self.omega_rad_s, self.amplitude_rad
        arg = w * t + self.phase_rad
        sn, cs = math.sin(arg), math.cos(arg)
        return (self.alpha0_rad + a * sn, a * w * cs, -a * w * w * sn)  # (A39) and its derivatives

    def normal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n, ṅ, n̈ at time t."""
        al, ald, aldd = self.alpha(t)
        ca, sa = math.cos(al), math.sin(al)
        n = ca * self._n0 + sa * self._b0
        dn = ca * self._b0 - sa * self._n0  # dn/dα
        return n, ald * dn, aldd * dn - ald * ald * n

    def kernel_parts(self):
        return [
            (
                _sk.TILTING_PLANE,
                (
                    self.alpha0_rad,
                    self.amplitude_rad,
                    self.omega_rad_s,
                    self.phase_rad,
                    *self.n0,
                    *self.b0,
                    *self.center,
                ),
            )
        ]

    def evaluate(self, x, xdot, t):
        return _sk.surface_terms(self._P, x, xdot, t)  # (A38), (A39) and their derivatives

    def phi(self, x, t):
        n, _, _ = self.normal(t)
        return np.array([n @ (x - np.asarray(self.center))])  # (A38)

    def grad_x(self, x, t):
        return self.normal(t)[0][None, :]

    def partial_t(self, x, t):
        _, dn, _ = self.normal(t)
        return np.array([dn @ (x - np.asarray(self.center))])

    def grad_x_rate(self, x, xdot, t):
        return self.normal(t)[1][None, :]

    def partial_t_rate(self, x, xdot, t):
        _, dn, ddn = self.normal(t)
        return np.array([ddn @ (x - np.asarray(self.center)) + dn @ xdot])


def _unit_pair(owner: str, names: str, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Two 3-vectors checked orthonormal (to 1e-9); ValueError naming them otherwise."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if (
        a.shape != (3,)
        or b.shape != (3,)
        or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
        or abs(np.linalg.norm(a) - 1) > 1e-9
        or abs(np.linalg.norm(b) - 1) > 1e-9
        or abs(a @ b) > 1e-9
    ):
        raise ValueError(f"{owner}: {names} must be orthonormal 3-vectors")
    return a, b


def _vec3(owner: str, name: str, v) -> np.ndarray:
    """A finite 3-vector; ValueError naming the field otherwise."""
    a = np.asarray(v, float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}: {name} must be 3 finite numbers, got {v!r}")
    return a


def _finite(owner: str, name: str, v) -> None:
    if not math.isfinite(v):
        raise ValueError(f"{owner}: {name} must be finite, got {v!r}")


@dataclass(frozen=True)
class MovingSphere(Surface):
    """A sphere whose centre oscillates and whose radius may breathe, at one frequency ω:

        c(t) = c0 + a sin(ω t),   R(t) = R0 + R_a sin(ω t),   φ = ‖x − c(t)‖ − R(t)

    (unit gradient, so f is the normal force in N; f > 0 pushes the end-effector outwards).
    ``pole`` and ``b0`` (orthonormal) only orient the chart of tasks drawn on the sphere
    (:mod:`coforce.trajectories.surface_tasks`): coordinates centred on the pole, s1 along b0.
    """

    center: tuple[float, float, float] = (0.5, 0.0, 0.0)
    radius_m: float = 0.2
    amplitude_m: tuple[float, float, float] = (0.0, 0.0, 0.05)
    omega_rad_s: float = np.pi
    radius_amplitude_m: float = 0.0
    pole: tuple[float, float, float] = (0.0, 0.0, 1.0)  # chosen: tasks on top of the sphere
    b0: tuple[float, float, float] = (1.0, 0.0, 0.0)  # chosen
    m: int = 1

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError("MovingSphere: radius_m must be > 0")
        if not abs(self.radius_amplitude_m) < self.radius_m:
            raise ValueError("MovingSphere: |radius_amplitude_m| must be < radius_m (R(t) > 0)")
        _finite("MovingSphere", "omega_rad_s", self.omega_rad_s)
        pole, b0 = _unit_pair("MovingSphere", "pole and b0", self.pole, self.b0)
        object.__setattr__(self, "_c0", _vec3("MovingSphere", "center", self.center))
        object.__setattr__(self, "_a", _vec3("MovingSphere", "amplitude_m", self.amplitude_m))
        object.__setattr__(self, "_pole", pole)
        object.__setattr__(self, "_b0", b0)
        object.__setattr__(self, "_P", _sk.pack(self.kernel_parts()))

    def _c(self, t):
        a, w = self._a, self.omega_rad_s
        sn, cs = math.sin(w * t), math.cos(w * t)
        return self._c0 + a * sn, a * (w * cs), a * (-w * w * sn)

    def _r(self, t):
        """R, Ṙ, R̈ = R0 + R_a sin ωt, R_a ω cos ωt, −R_a ω² sin ωt; exactly (R0, 0.0, 0.0) when
        R_a = 0, so a sphere of constant radius keeps the same arithmetic bit for bit."""
        ra, w = self.radius_amplitude_m, self.omega_rad_s
        if ra == 0.0:
            return self.radius_m, 0.0, 0.0
        sn, cs = math.sin(w * t), math.cos(w * t)
        return self.radius_m + ra * sn, ra * w * cs, -ra * w * w * sn

    def phi(self, x, t):
        c, _, _ = self._c(t)
        return np.array([np.linalg.norm(x - c) - self._r(t)[0]])  # φ = ‖x − c‖ − R

    def grad_x(self, x, t):
        c, _, _ = self._c(t)
        d = x - c
        return (d / np.linalg.norm(d))[None, :]  # uᵀ, u = (x − c)/‖x − c‖

    def partial_t(self, x, t):
        c, dc, _ = self._c(t)
        d = x - c
        return np.array([-(d @ dc) / np.linalg.norm(d) - self._r(t)[1]])  # −uᵀċ − Ṙ

    def grad_x_rate(self, x, xdot, t):
        c, dc, _ = self._c(t)
        d = x - c
        rho = np.linalg.norm(d)
        u = d / rho
        v = xdot - dc
        return ((v - u * (u @ v)) / rho)[None, :]  # u̇ = (v − u uᵀv)/ρ, v = ẋ − ċ

    def partial_t_rate(self, x, xdot, t):
        c, dc, ddc = self._c(t)
        d = x - c
        rho = np.linalg.norm(d)
        u = d / rho
        v = xdot - dc
        du = (v - u * (u @ v)) / rho
        return np.array([-(du @ dc) - u @ ddc - self._r(t)[2]])  # −u̇ᵀċ − uᵀc̈ − R̈

    def kernel_parts(self):
        return [
            (
                _sk.SPHERE,
                (
                    *self._c0.tolist(),
                    *self._a.tolist(),
                    self.omega_rad_s,
                    self.radius_m,
                    self.radius_amplitude_m,
                ),
            )
        ]

    def evaluate(self, x, xdot, t):
        return _sk.surface_terms(self._P, x, xdot, t)


@dataclass(frozen=True)
class Plane(Surface):
    """A plane of fixed unit normal n0 through a point that may oscillate; it may also turn
    about n0 (a turntable):

        c(t) = c0 + a sin(ω t),   φ = n0ᵀ(x − c(t)),
        e1(t) = cos(σt) b0 + sin(σt) n0×b0,   e2(t) = n0 × e1(t)   (in-plane axes, σ = spin).

    Only the normal part of a changes φ; the in-plane part and the spin leave φ unchanged but
    carry the in-plane axes, and so any task drawn on the plane
    (:mod:`coforce.trajectories.surface_tasks`). Static when a = 0 and σ = 0.
    """

    center: tuple[float, float, float] = (0.55, 0.0, 0.2)  # chosen: TiltingPlane's centre
    n0: tuple[float, float, float] = (0.0, 0.0, 1.0)
    b0: tuple[float, float, float] = (1.0, 0.0, 0.0)
    amplitude_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_rad_s: float = 0.0
    spin_rad_s: float = 0.0
    m: int = 1

    def __post_init__(self) -> None:
        n0, b0 = _unit_pair("Plane", "n0 and b0", self.n0, self.b0)
        c0 = _vec3("Plane", "center", self.center)
        a = _vec3("Plane", "amplitude_m", self.amplitude_m)
        _finite("Plane", "omega_rad_s", self.omega_rad_s)
        _finite("Plane", "spin_rad_s", self.spin_rad_s)
        for k, v in (("_n0", n0), ("_b0", b0), ("_c0", c0), ("_a", a)):
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_nf", tuple(n0.tolist()))  # plain floats for evaluate
        object.__setattr__(self, "_n_c0", float(n0 @ c0))  # n0ᵀc0
        object.__setattr__(self, "_n_a", float(n0 @ a))  # n0ᵀa
        object.__setattr__(self, "_P", _sk.pack(self.kernel_parts()))

    def phi(self, x, t):
        c = self._c0 + self._a * math.sin(self.omega_rad_s * t)
        return np.array([self._n0 @ (x - c)])  # φ = n0ᵀ(x − c(t))

    def grad_x(self, x, t):
        return self._n0[None, :].copy()  # n0ᵀ

    def partial_t(self, x, t):
        w = self.omega_rad_s
        return np.array([-(self._n0 @ self._a) * w * math.cos(w * t)])  # −n0ᵀċ

    def grad_x_rate(self, x, xdot, t):
        return np.zeros((1, 3))  # n0 is constant

    def partial_t_rate(self, x, xdot, t):
        w = self.omega_rad_s
        return np.array([(self._n0 @ self._a) * w * w * math.sin(w * t)])  # −n0ᵀc̈

    def kernel_parts(self):
        return [(_sk.PLANE, (*self._nf, self._n_c0, self._n_a, self.omega_rad_s))]

    def evaluate(self, x, xdot, t):
        return _sk.surface_terms(self._P, x, xdot, t)


@dataclass(frozen=True)
class Cylinder(Surface):
    """A circular cylinder about the line through c(t) along the unit ``axis`` k; the line may
    oscillate and the radius breathe, at one frequency ω:

        c(t) = c0 + a sin(ω t),   R(t) = R0 + R_a sin(ω t),
        r = x − c(t),   r⊥ = r − (kᵀr) k,   φ = ‖r⊥‖ − R(t)

    (unit gradient u = r⊥/‖r⊥‖; f > 0 pushes the end-effector outwards). ``b0`` ⟂ k is where the
    chart's arc length starts (:mod:`coforce.trajectories.surface_tasks`).
    """

    center: tuple[float, float, float] = (0.5, 0.0, 0.0)  # chosen
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    radius_m: float = 0.1  # chosen
    b0: tuple[float, float, float] = (1.0, 0.0, 0.0)
    amplitude_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_rad_s: float = 0.0
    radius_amplitude_m: float = 0.0
    m: int = 1

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError("Cylinder: radius_m must be > 0")
        if not abs(self.radius_amplitude_m) < self.radius_m:
            raise ValueError("Cylinder: |radius_amplitude_m| must be < radius_m (R(t) > 0)")
        _finite("Cylinder", "omega_rad_s", self.omega_rad_s)
        k, b0 = _unit_pair("Cylinder", "axis and b0", self.axis, self.b0)
        c0 = _vec3("Cylinder", "center", self.center)
        a = _vec3("Cylinder", "amplitude_m", self.amplitude_m)
        for name, v in (("_k", k), ("_b0", b0), ("_c0", c0), ("_a", a)):
            object.__setattr__(self, name, v)
        object.__setattr__(self, "_f", (tuple(c0.tolist()), tuple(a.tolist()), tuple(k.tolist())))
        object.__setattr__(self, "_P", _sk.pack(self.kernel_parts()))

    def _c(self, t):
        """c, ċ, c̈ = c0 + a sin ωt, a ω cos ωt, −a ω² sin ωt."""
        a, w = self._a, self.omega_rad_s
        sn, cs = math.sin(w * t), math.cos(w * t)
        return self._c0 + a * sn, a * (w * cs), a * (-w * w * sn)

    def _r(self, t):
        """R, Ṙ, R̈ = R0 + R_a sin ωt, R_a ω cos ωt, −R_a ω² sin ωt."""
        ra, w = self.radius_amplitude_m, self.omega_rad_s
        sn, cs = math.sin(w * t), math.cos(w * t)
        return self.radius_m + ra * sn, ra * w * cs, -ra * w * w * sn

    def _radial(self, x, t):
        """u = r⊥/‖r⊥‖ and ρ = ‖r⊥‖, r⊥ = (I − kkᵀ)(x − c)."""
        c, _, _ = self._c(t)
        r = x - c
        rp = r - (self._k @ r) * self._k
        rho = np.linalg.norm(rp)
        return rp / rho, rho

    def _u_rate(self, x, xdot, t):
        """u̇ = ((I − kkᵀ)ṙ − u uᵀṙ)/ρ, ṙ = ẋ − ċ."""
        u, rho = self._radial(x, t)
        _, dc, _ = self._c(t)
        v = xdot - dc
        return (v - (self._k @ v) * self._k - u * (u @ v)) / rho

    def phi(self, x, t):
        return np.array([self._radial(x, t)[1] - self._r(t)[0]])  # φ = ‖r⊥‖ − R

    def grad_x(self, x, t):
        return self._radial(x, t)[0][None, :]  # uᵀ

    def partial_t(self, x, t):
        _, dc, _ = self._c(t)
        return np.array([-(self._radial(x, t)[0] @ dc) - self._r(t)[1]])  # −uᵀċ − Ṙ

    def grad_x_rate(self, x, xdot, t):
        return self._u_rate(x, xdot, t)[None, :]  # u̇ᵀ

    def partial_t_rate(self, x, xdot, t):
        _, dc, ddc = self._c(t)
        u = self._radial(x, t)[0]
        du = self._u_rate(x, xdot, t)
        return np.array([-(du @ dc) - u @ ddc - self._r(t)[2]])  # −u̇ᵀċ − uᵀc̈ − R̈

    def kernel_parts(self):
        (c0, a, k) = self._f
        return [
            (
                _sk.CYLINDER,
                (*c0, *a, *k, self.omega_rad_s, self.radius_m, self.radius_amplitude_m),
            )
        ]

    def evaluate(self, x, xdot, t):
        return _sk.surface_terms(self._P, x, xdot, t)


class StackedSurface(Surface):
    """Several surfaces at once (M = Σ m_k rows), e.g. two planes whose intersection is a
    line the end-effector must follow. The rows of J_φ must stay independent (rank M)."""

    def __init__(self, *surfaces: Surface):
        if len(surfaces) < 2:
            raise ValueError("StackedSurface needs at least two surfaces")
        self.surfaces = tuple(surfaces)
        self.m = sum(sf.m for sf in surfaces)

    def kernel_parts(self):
        parts = [sf.kernel_parts() for sf in self.surfaces]
        if any(p is None for p in parts):
            return None
        return [part for p in parts for part in p]

    def phi(self, x, t):
        return np.concatenate([sf.phi(x, t) for sf in self.surfaces])

    def grad_x(self, x, t):
        return np.vstack([sf.grad_x(x, t) for sf in self.surfaces])

    def partial_t(self, x, t):
        return np.concatenate([sf.partial_t(x, t) for sf in self.surfaces])

    def grad_x_rate(self, x, xdot, t):
        return np.vstack([sf.grad_x_rate(x, xdot, t) for sf in self.surfaces])

    def partial_t_rate(self, x, xdot, t):
        return np.concatenate([sf.partial_t_rate(x, xdot, t) for sf in self.surfaces])

    def evaluate(self, x, xdot, t):
        parts = [sf.evaluate(x, xdot, t) for sf in self.surfaces]
        return tuple(
            (np.vstack if k in (1, 3) else np.concatenate)([p[k] for p in parts]) for k in range(5)
        )


@dataclass(slots=True)
class SurfaceTerms:
    """Joint-space constraint terms at (q, q̇, t) (A1–A3)."""

    phi: np.ndarray  # (M,)  φ(x(q), t)                         (A1)
    J_phi: np.ndarray  # (M, N) ∂φ/∂q                           (A2)
    p: np.ndarray  # (M,)  −∂φ/∂t                                (A3)
    Jdot_phi: np.ndarray  # (M, N)
    pdot: np.ndarray  # (M,)


#: the five terms of Surface.evaluate and the shape each must have, m constraints
_TERMS = (
    ("phi", lambda m: (m,)),
    ("grad_x", lambda m: (m, 3)),
    ("partial_t", lambda m: (m,)),
    ("grad_x_rate", lambda m: (m, 3)),
    ("partial_t_rate", lambda m: (m,)),
)


def check_surface(surface: Surface, x: np.ndarray, xdot: np.ndarray, t: float) -> None:
    """Evaluate a surface once at (x, ẋ, t) and check what it returns: every term an array of
    the shape the plant and the laws need ((m,) or (m, 3)), finite. A surface of one's own that
    returns a float, the wrong shape or NaN is one line naming its class and what was expected
    (ModelError), at build time rather than deep in the loop."""
    name = type(surface).__name__
    m = getattr(surface, "m", None)
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
        raise ModelError(
            f"{name}.m must be a positive integer (its number of constraints), got {m!r}"
        )
    x, xdot = np.asarray(x, float), np.asarray(xdot, float)
    where = f"at x = {np.array2string(x, precision=4)} m, t = {float(t):g} s"

    def call(what, f, *args):
        try:
            return f(*args)
        except CoforceError:
            raise
        except Exception as exc:  # a user's code: one line, what it raised
            raise ModelError(f"{name}.{what} raised {type(exc).__name__} {where}: {exc}") from None

    def check(what, v, shape):
        a = np.asarray(v)
        if a.shape != shape:
            got = "a scalar" if a.ndim == 0 else f"shape {a.shape}"
            hint = " (a float: return np.array([value]))" if a.ndim == 0 and len(shape) == 1 else ""
            raise ModelError(
                f"{name}.{what} must return an array of shape {shape} (m = {m} constraints), got {got}{hint}"
            )
        if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
            raise ModelError(f"{name}.{what} is not finite {where}: {a.tolist()}")

    m = int(m)
    check("phi", call("phi", surface.phi, x, float(t)), (m,))  # first: the others derive from it
    terms = call("evaluate", surface.evaluate, x, xdot, float(t))
    if not isinstance(terms, tuple) or len(terms) != len(_TERMS):
        raise ModelError(
            f"{name}.evaluate must return the tuple of the five terms {tuple(n for n, _ in _TERMS)}"
        )
    for (what, shape_of), v in zip(_TERMS, terms):
        check(what, v, shape_of(m))


def constraint_terms(
    surface: Surface,
    p_WE: np.ndarray,
    J_v: np.ndarray,
    Jdot_v: np.ndarray,
    dq: np.ndarray,
    t: float,
) -> SurfaceTerms:
    """J_φ, p, J̇_φ, ṗ from the surface and the end-effector kinematics (A2, A3 and their rates;
    docs/theory.md A.1)."""
    phi, g, pt, g_rate, pt_rate = surface.evaluate(p_WE, J_v @ dq, t)  # g: (M, 3)
    return SurfaceTerms(
        phi=phi,  # (A1)
        J_phi=g @ J_v,  # (A2) J_φ = ∂φ/∂x J_v
        p=-pt,  # (A3) p = −∂φ/∂t
        Jdot_phi=g_rate @ J_v + g @ Jdot_v,  # J̇_φ = (d/dt ∂φ/∂x) J_v + ∂φ/∂x J̇_v
        pdot=-pt_rate,  # ṗ = −(∂²φ/∂t∂x ẋ + ∂²φ/∂t²)
    )
