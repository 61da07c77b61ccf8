"""Tests of coforce.models.surfaces (SPEC A.1–A.2, eqs. A1–A3, A38–A39).

The analytic derivatives of the built-in surfaces are checked against central finite
differences (FD) of lower-order methods; the FD-based defaults of :class:`Surface` are
checked against derivatives of a user surface derived by hand below.

FD accuracy. Central step h = 1e-6: truncation O(h²)·|f'''| ≈ 1e-12, round-off
≈ eps·|f|/h ≈ 2e-16·|f|/1e-6 ≈ 2e-10·|f|. With |f| ≲ 3 here an FD derivative is good to
~1e-9; the tolerance RTOL_FD = 1e-7 (relative to max(1, |value|)) leaves a margin of 100.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coforce.models.robot import Robot
from coforce.models.surfaces import (
    MovingSphere,
    StackedSurface,
    Surface,
    TiltingPlane,
    constraint_terms,
)

H_FD = 1e-6  # central-difference step (module docstring)
RTOL_FD = 1e-7  # trusted accuracy of a first derivative by FD with step H_FD, margin 100
# Where a finite-difference *reference* is itself taken of a phi-only surface's default
# (finite-difference) terms, round-off ≈ eps·|φ|/h² ≈ 2e-16/1e-12 = 2e-4: tolerance 5e-4.
# (The library's own nested defaults use an outer step of 1e-4 and are tested to 1e-5 below.)
TOL_NESTED_FD = 5e-4
# Hand-derived derivatives vs a single FD of φ (the default grad_x, partial_t): ~1e-9.
TOL_SINGLE_FD = 1e-8


# --------------------------------------------------------------------------- surfaces under test
class Wave(Surface):
    """User surface z = 0.2 + 0.01 sin(2πt) sin(10x), only ``phi`` implemented."""

    m = 1

    def phi(self, x, t):
        return np.array([x[2] - 0.2 - 0.01 * np.sin(2 * np.pi * t) * np.sin(10 * x[0])])


def wave_derivatives(x, xdot, t):
    """By hand, for φ = z − 0.2 − 0.01 s(t) sin(10x), s(t) = sin 2πt:
    ∂φ/∂x = (−0.1 s cos 10x, 0, 1);  ∂φ/∂t = −0.02π cos(2πt) sin 10x;
    d/dt ∂φ/∂x = (−0.2π cos(2πt) cos 10x + s sin(10x) ẋ₀, 0, 0);
    d/dt ∂φ/∂t = 0.04π² s sin 10x − 0.2π cos(2πt) cos(10x) ẋ₀."""
    s, c = math.sin(2 * math.pi * t), math.cos(2 * math.pi * t)
    sx, cx = math.sin(10 * x[0]), math.cos(10 * x[0])
    g = np.array([[-0.1 * s * cx, 0.0, 1.0]])
    pt = np.array([-0.02 * math.pi * c * sx])
    g_rate = np.array([[-0.2 * math.pi * c * cx + s * sx * xdot[0], 0.0, 0.0]])
    pt_rate = np.array([0.04 * math.pi**2 * s * sx - 0.2 * math.pi * c * cx * xdot[0]])
    return g, pt, g_rate, pt_rate


class WaveAnalytic(Wave):
    """The same wave with analytic first derivatives; rates left to the defaults."""

    def grad_x(self, x, t):
        return wave_derivatives(x, np.zeros(3), t)[0]

    def partial_t(self, x, t):
        return wave_derivatives(x, np.zeros(3), t)[1]


PAPER_PLANE = TiltingPlane()
OTHER_PLANE = TiltingPlane(
    center=(0.3, 0.2, 0.1),
    alpha0_rad=0.1,
    amplitude_rad=0.4,
    omega_rad_s=2.5,
    phase_rad=0.3,
    n0=tuple(np.array([1.0, 1.0, 1.0]) / math.sqrt(3)),
    b0=tuple(np.array([1.0, -1.0, 0.0]) / math.sqrt(2)),
)
SPHERE = MovingSphere(
    center=(0.5, 0, 0), radius_m=0.2, amplitude_m=(0.02, -0.01, 0.05), omega_rad_s=2.0
)
ANALYTIC = {"paper_plane": PAPER_PLANE, "other_plane": OTHER_PLANE, "sphere": SPHERE}
ALL = {**ANALYTIC, "wave": Wave(), "wave_analytic": WaveAnalytic()}


def samples(seed: int, n: int = 20):
    """Random (x, ẋ, t); x within 0.1–0.6 m of (0.5, 0, 0) so it is never at the sphere centre."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        u = rng.standard_normal(3)
        x = np.array([0.5, 0.0, 0.0]) + rng.uniform(0.1, 0.6) * u / np.linalg.norm(u)
        yield x, rng.standard_normal(3), float(rng.uniform(-2.0, 3.0))


def fd_grad_x(s: Surface, x, t):
    return np.column_stack(
        [(s.phi(x + H_FD * e, t) - s.phi(x - H_FD * e, t)) / (2 * H_FD) for e in np.eye(3)]
    )


def fd_partial_t(s: Surface, x, t):
    return (s.phi(x, t + H_FD) - s.phi(x, t - H_FD)) / (2 * H_FD)


def fd_along(f, x, xdot, t):
    """d/dt f(x + ẋ τ, t + τ) at τ = 0, central FD."""
    return (f(x + H_FD * xdot, t + H_FD) - f(x - H_FD * xdot, t - H_FD)) / (2 * H_FD)


def close(actual, expected, rtol):
    np.testing.assert_allclose(
        actual, expected, rtol=0, atol=rtol * max(1.0, float(np.abs(expected).max()))
    )


# --------------------------------------------------------------------------- 1. derivatives vs FD
@pytest.mark.parametrize("name", list(ANALYTIC))
def test_analytic_derivatives_match_finite_differences(name):
    s = ANALYTIC[name]
    for x, xd, t in samples(1):
        close(s.grad_x(x, t), fd_grad_x(s, x, t), RTOL_FD)
        close(s.partial_t(x, t), fd_partial_t(s, x, t), RTOL_FD)
        close(s.grad_x_rate(x, xd, t), fd_along(s.grad_x, x, xd, t), RTOL_FD)
        close(s.partial_t_rate(x, xd, t), fd_along(s.partial_t, x, xd, t), RTOL_FD)


def test_user_surface_default_derivatives_match_hand_derivatives():
    s = Wave()
    for x, xd, t in samples(2, 50):
        g, pt, g_rate, pt_rate = wave_derivatives(x, xd, t)
        close(s.grad_x(x, t), g, TOL_SINGLE_FD)
        close(s.partial_t(x, t), pt, TOL_SINGLE_FD)
        close(s.grad_x_rate(x, xd, t), g_rate, TOL_NESTED_FD)
        close(s.partial_t_rate(x, xd, t), pt_rate, TOL_NESTED_FD)


def test_user_surface_default_rates_to_1e_5():
    # A phi-only surface: the rates are a difference of a difference. With both steps 1e-6 the
    # round-off was eps/h² ≈ 1e-4 (seen: 7e-5); the library now takes an outer step of 1e-4
    # when the first derivative is itself the default (round-off ~2e-6, truncation ~1e-8).
    s = Wave()
    for x, xd, t in samples(2, 50):
        _, _, g_rate, pt_rate = wave_derivatives(x, xd, t)
        close(s.grad_x_rate(x, xd, t), g_rate, 1e-5)
        close(s.partial_t_rate(x, xd, t), pt_rate, 1e-5)


def test_default_rates_with_analytic_first_derivatives():
    # The docstring's claim: with analytic grad_x / partial_t the default rates are ~1e-7 accurate.
    s = WaveAnalytic()
    for x, xd, t in samples(3, 50):
        _, _, g_rate, pt_rate = wave_derivatives(x, xd, t)
        close(s.grad_x_rate(x, xd, t), g_rate, RTOL_FD)
        close(s.partial_t_rate(x, xd, t), pt_rate, RTOL_FD)


def test_hand_derivatives_of_wave_are_right():
    # Guard for the reference itself: the hand formulas agree with FD of φ and of themselves.
    s = Wave()
    for x, xd, t in samples(4, 10):
        g, pt, g_rate, pt_rate = wave_derivatives(x, xd, t)
        close(g, fd_grad_x(s, x, t), RTOL_FD)
        close(pt, fd_partial_t(s, x, t), RTOL_FD)
        close(g_rate, fd_along(lambda y, tau: wave_derivatives(y, xd, tau)[0], x, xd, t), RTOL_FD)
        close(pt_rate, fd_along(lambda y, tau: wave_derivatives(y, xd, tau)[1], x, xd, t), RTOL_FD)


# --------------------------------------------------------------------------- 2. evaluate
@pytest.mark.parametrize("name", list(ALL))
def test_evaluate_equals_individual_methods(name):
    s = ALL[name]
    for x, xd, t in samples(5, 10):
        got = s.evaluate(x, xd, t)
        want = (
            s.phi(x, t),
            s.grad_x(x, t),
            s.partial_t(x, t),
            s.grad_x_rate(x, xd, t),
            s.partial_t_rate(x, xd, t),
        )
        assert len(got) == 5
        for k, (a, b) in enumerate(zip(got, want)):
            assert a.shape == b.shape == ((s.m,) if k in (0, 2, 4) else (s.m, 3)), k
            close(a, b, 1e-14)


# --------------------------------------------------------------------------- 3. normalisation
@pytest.mark.parametrize("name", list(ANALYTIC))
def test_gradient_has_unit_norm(name):
    s = ANALYTIC[name]
    for x, xd, t in samples(6):
        np.testing.assert_allclose(np.linalg.norm(s.grad_x(x, t), axis=1), 1.0, rtol=0, atol=1e-14)
        np.testing.assert_allclose(
            np.linalg.norm(s.evaluate(x, xd, t)[1], axis=1), 1.0, rtol=0, atol=1e-14
        )


def test_sphere_value_is_signed_distance():
    # φ = ‖x − c(t)‖ − R with c(t) = c0 + a sin ωt (direct formula).
    c0, a, w, R = np.array([0.5, 0, 0]), np.array([0.02, -0.01, 0.05]), 2.0, 0.2
    for x, _, t in samples(7, 10):
        np.testing.assert_allclose(
            SPHERE.phi(x, t), [np.linalg.norm(x - c0 - a * math.sin(w * t)) - R], rtol=0, atol=1e-15
        )


# --------------------------------------------------------------------------- 4. joint-space terms
@pytest.fixture(scope="module")
def puma():
    return Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))


CT_TOL = {  # tolerance of the FD checks of J̇_φ and ṗ (see the constants above)
    "paper_plane": RTOL_FD,
    "other_plane": RTOL_FD,
    "sphere": RTOL_FD,
    "wave_analytic": RTOL_FD,
    "wave": TOL_NESTED_FD,  # rates are nested FD in the library and again FD in the test
}


@pytest.mark.parametrize("name", list(ALL))
def test_constraint_terms_against_finite_differences(name, puma):
    s = ALL[name]
    data = puma.new_data()
    rng = np.random.default_rng(8)

    def at(q, dq, t):
        k = puma.terms(data, q, dq, dynamics=False)
        return constraint_terms(s, k.p_WE, k.J_v, k.Jdot_v, dq, t)

    def phi_q(q, t):
        return s.phi(puma.ee_position(data, q), t)

    for _ in range(8):
        q0 = rng.uniform(-2.0, 2.0, 6)
        dq = rng.standard_normal(6)
        t0 = float(rng.uniform(0.0, 2.0))
        ct = at(q0, dq, t0)
        assert ct.phi.shape == ct.p.shape == ct.pdot.shape == (1,)
        assert ct.J_phi.shape == ct.Jdot_phi.shape == (1, 6)
        close(ct.phi, phi_q(q0, t0), 1e-14)
        # (A2) J_φ = ∂φ(x(q), t)/∂q
        fd_J = np.column_stack(
            [(phi_q(q0 + H_FD * e, t0) - phi_q(q0 - H_FD * e, t0)) / (2 * H_FD) for e in np.eye(6)]
        )
        close(ct.J_phi, fd_J, RTOL_FD)
        # (A3) p = −∂φ/∂t at fixed q
        close(ct.p, -(phi_q(q0, t0 + H_FD) - phi_q(q0, t0 - H_FD)) / (2 * H_FD), RTOL_FD)
        # along q(t) = q0 + q̇ (t − t0):
        plus, minus = at(q0 + H_FD * dq, dq, t0 + H_FD), at(q0 - H_FD * dq, dq, t0 - H_FD)
        close(ct.Jdot_phi, (plus.J_phi - minus.J_phi) / (2 * H_FD), CT_TOL[name])
        close(ct.pdot, (plus.p - minus.p) / (2 * H_FD), CT_TOL[name])
        # (A2) dφ/dt = J_φ q̇ − p
        dphi = (phi_q(q0 + H_FD * dq, t0 + H_FD) - phi_q(q0 - H_FD * dq, t0 - H_FD)) / (2 * H_FD)
        close(ct.J_phi @ dq - ct.p, dphi, RTOL_FD)


def test_constraint_terms_plane_closed_form(puma):
    # SPEC A.2 example: J_φ = nᵀJ_v, p = −ṅᵀ(x − c), J̇_φ = ṅᵀJ_v + nᵀJ̇_v, ṗ = −n̈ᵀ(x − c) − ṅᵀẋ,
    # with n, ṅ, n̈ written here from (A38)–(A39): n = (−sin α, 0, cos α).
    data = puma.new_data()
    rng = np.random.default_rng(9)
    c = np.array([0.55, 0.0, 0.2])
    for _ in range(5):
        q, dq, t = rng.uniform(-2, 2, 6), rng.standard_normal(6), float(rng.uniform(0, 2))
        al = math.pi / 4 + math.pi / 12 * math.sin(math.pi * t)
        ald = math.pi**2 / 12 * math.cos(math.pi * t)
        aldd = -(math.pi**3) / 12 * math.sin(math.pi * t)
        n = np.array([-math.sin(al), 0, math.cos(al)])
        u = np.array([-math.cos(al), 0, -math.sin(al)])  # dn/dα
        dn, ddn = ald * u, aldd * u - ald**2 * n
        k = puma.terms(data, q, dq, dynamics=False)
        ct = constraint_terms(PAPER_PLANE, k.p_WE, k.J_v, k.Jdot_v, dq, t)
        r, xd = k.p_WE - c, k.J_v @ dq
        close(ct.J_phi, [n @ k.J_v], 1e-14)
        close(ct.p, [-dn @ r], 1e-14)
        close(ct.Jdot_phi, [dn @ k.J_v + n @ k.Jdot_v], 1e-14)
        close(ct.pdot, [-ddn @ r - dn @ xd], 1e-14)


# --------------------------------------------------------------------------- 5. paper values
def test_paper_plane_normal_at_t0():
    # (A38) n = (−sin α, 0, cos α), (A39) α(0) = α0 = π/4.
    x = np.array([0.4, 0.1, 0.3])
    n = np.array([-math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)])
    np.testing.assert_allclose(PAPER_PLANE.grad_x(x, 0.0)[0], n, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        PAPER_PLANE.evaluate(x, np.zeros(3), 0.0)[1][0], n, rtol=0, atol=1e-15
    )
    assert PAPER_PLANE.alpha(0.0)[0] == pytest.approx(math.pi / 4, abs=1e-15)


def test_paper_plane_at_half_second():
    # (A39) α(0.5) = π/4 + (π/12) sin(π·0.5) = π/4 + π/12 = π/3, where α̇ = (π²/12) cos(π/2) = 0
    # and α̈ = −(π³/12) sin(π/2) = −π³/12.
    al, ald, aldd = PAPER_PLANE.alpha(0.5)
    assert al == pytest.approx(math.pi / 4 + math.pi / 12, abs=1e-15)
    assert ald == pytest.approx(0.0, abs=1e-14)
    assert aldd == pytest.approx(-(math.pi**3) / 12, abs=1e-13)
    x = np.array([0.4, 0.1, 0.3])
    n = np.array([-math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)])
    np.testing.assert_allclose(PAPER_PLANE.grad_x(x, 0.5)[0], n, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        PAPER_PLANE.partial_t(x, 0.5), 0.0, atol=1e-14
    )  # plane momentarily still


def test_paper_plane_contains_its_centre():
    c = np.array(PAPER_PLANE.center)
    assert PAPER_PLANE.center == (0.55, 0.0, 0.2)
    for t in np.linspace(0, 3, 7):
        assert abs(PAPER_PLANE.phi(c, t)[0]) < 1e-15
        assert abs(PAPER_PLANE.partial_t(c, t)[0]) < 1e-15  # the plane rotates about c


# --------------------------------------------------------------------------- 6. property test
coord = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=30, deadline=None)
@given(
    x=vec3,
    xd=vec3,
    t=st.floats(-10.0, 10.0, allow_nan=False),
    which=st.sampled_from(["paper_plane", "other_plane"]),
)
def test_plane_fd_identities_property(x, xd, t, which):
    s = ANALYTIC[which]
    close(s.grad_x(x, t), fd_grad_x(s, x, t), RTOL_FD)
    close(s.partial_t(x, t), fd_partial_t(s, x, t), RTOL_FD)
    close(s.grad_x_rate(x, xd, t), fd_along(s.grad_x, x, xd, t), RTOL_FD)
    close(s.partial_t_rate(x, xd, t), fd_along(s.partial_t, x, xd, t), RTOL_FD)
    close(np.linalg.norm(s.grad_x(x, t)), 1.0, 1e-14)


# --------------------------------------------------------------------------- 7. invalid input
@pytest.mark.parametrize(
    "n0, b0",
    [
        ((0, 0, 2), (-1, 0, 0)),
        ((0, 0, 1), (-2, 0, 0)),
        ((0, 0, 1), (0, 0, 1)),
        ((0, 0, 1), (-1, 0, 1e-3)),
        ((0, 0, 0), (1, 0, 0)),
    ],
)
def test_plane_rejects_non_orthonormal_axes(n0, b0):
    with pytest.raises(ValueError, match="orthonormal"):
        TiltingPlane(n0=n0, b0=b0)


@pytest.mark.parametrize("radius", [0.0, -0.1, float("nan")])
def test_sphere_rejects_bad_radius(radius):
    with pytest.raises(ValueError, match="radius"):
        MovingSphere(radius_m=radius)


# ------------------------------------------------------------------- a user's surface, checked
class _FloatPhi(Surface):
    """A plane z = 0.2 whose phi returns a float instead of a 1-vector."""

    def phi(self, x, t):
        return float(x[2] - 0.2)


class _WrongGrad(Surface):
    def phi(self, x, t):
        return np.array([x[2] - 0.2])

    def grad_x(self, x, t):
        return np.array([0.0, 0.0, 1.0])  # (3,), not (1, 3)


class _NaNPhi(Surface):
    def phi(self, x, t):
        return np.array([np.nan if t >= 0 else 0.0])


class _Raises(Surface):
    def phi(self, x, t):
        raise KeyError("no such surface")


@pytest.mark.parametrize(
    "surface, message",
    [
        (
            _FloatPhi(),
            r"_FloatPhi\.phi must return an array of shape \(1,\) \(m = 1 constraints\), got a scalar \(a float: return np\.array\(\[value\]\)\)",
        ),
        (
            _WrongGrad(),
            r"_WrongGrad\.grad_x must return an array of shape \(1, 3\) \(m = 1 constraints\), got shape \(3,\)",
        ),
        (_NaNPhi(), r"_NaNPhi\.phi is not finite at x = "),
        (_Raises(), r"_Raises\.phi raised KeyError at x = "),
    ],
)
def test_a_bad_user_surface_is_one_line_naming_its_class(surface, message):
    from coforce.errors import ModelError
    from coforce.models.surfaces import check_surface

    with pytest.raises(ModelError, match=message):
        check_surface(surface, np.array([0.5, 0.0, 0.2]), np.zeros(3), 0.0)


def test_the_built_in_surfaces_pass_the_check():
    from coforce.models.surfaces import check_surface

    for s in (TiltingPlane(), MovingSphere(), StackedSurface(TiltingPlane(), MovingSphere())):
        check_surface(s, np.array([0.5, 0.1, 0.3]), np.array([0.1, -0.2, 0.05]), 0.3)


def test_initial_state_refuses_a_bad_surface_at_build_time():
    """Through the Python API: the first use of the surface (initial_state) says what is wrong,
    instead of numpy's AxisError deep in the constraint terms."""
    from coforce.errors import ModelError
    from coforce.kinds.liu_arimoto.build import initial_state
    from coforce.models.robot import Robot
    from coforce.sim.plant import ConstrainedPlant
    from coforce.trajectories.joint import DesiredTrajectory

    robot = Robot.from_builtin("puma560", tool_offset_m=(0, 0, 0.1))
    plant = ConstrainedPlant(robot, _FloatPhi())
    q = np.tile([0.0, -0.5, 0.5, 0.0, 0.5, 0.0], (2, 1))
    desired = DesiredTrajectory(1.0, q, np.zeros_like(q), np.zeros_like(q), np.zeros((2, 1)))
    with pytest.raises(ModelError, match=r"_FloatPhi\.phi must return an array of shape \(1,\)"):
        initial_state(robot, plant, desired, np.zeros(6))
