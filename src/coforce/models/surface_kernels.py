"""The built-in surfaces' five terms (a kernel module, :mod:`coforce.kernels`).

One function computes them for every built-in surface, from a packed parameter array, in
both paths: the surfaces' ``evaluate`` (:mod:`coforce.models.surfaces`) calls it as Python,
the compiled plant and laws call its compiled twin. The layout of ``P``: ``P[0]`` = the
number of parts K (a :class:`~coforce.models.surfaces.StackedSurface` has several, each of
one constraint), then per part its kind, the number of its parameters and the parameters:

    TILTING_PLANE  α0, A, ω, ψ, n0 (3), b0 (3), c (3)                          (A38, A39)
    SPHERE         c0 (3), a (3), ω, R0, R_a
    PLANE          n0 (3), n0ᵀc0, n0ᵀa, ω
    CYLINDER       c0 (3), a (3), k (3), ω, R0, R_a

Returned: (φ (M,), ∂φ/∂x (M, 3), ∂φ/∂t (M,), d/dt ∂φ/∂x (M, 3), d/dt ∂φ/∂t (M,)), M = K.
"""

from __future__ import annotations

import math

import numpy as np

from coforce.kernels import kernel

__all__ = ["TILTING_PLANE", "SPHERE", "PLANE", "CYLINDER", "surface_terms", "pack"]

TILTING_PLANE, SPHERE, PLANE, CYLINDER = 0, 1, 2, 3


def pack(parts) -> np.ndarray:
    """The array ``P`` of parts given as (kind, parameters)."""
    out = [float(len(parts))]
    for kind, params in parts:
        out += [float(kind), float(len(params)), *map(float, params)]
    return np.array(out)


@kernel
def _tilting_plane(P, o, x, v, t, i, phi, g, pt, gr, ptr):
    a0, A, w, ps = P[o], P[o + 1], P[o + 2], P[o + 3]
    n0x, n0y, n0z, b0x, b0y, b0z = P[o + 4], P[o + 5], P[o + 6], P[o + 7], P[o + 8], P[o + 9]
    cx, cy, cz = P[o + 10], P[o + 11], P[o + 12]
    arg = w * t + ps
    sn, cs = math.sin(arg), math.cos(arg)
    al, ald, aldd = a0 + A * sn, A * w * cs, -A * w * w * sn  # (A39) and its derivatives
    ca, sa = math.cos(al), math.sin(al)
    nx, ny, nz = ca * n0x + sa * b0x, ca * n0y + sa * b0y, ca * n0z + sa * b0z
    ux, uy, uz = ca * b0x - sa * n0x, ca * b0y - sa * n0y, ca * b0z - sa * n0z  # dn/dα
    dnx, dny, dnz = ald * ux, ald * uy, ald * uz
    k = ald * ald
    ddnx, ddny, ddnz = aldd * ux - k * nx, aldd * uy - k * ny, aldd * uz - k * nz
    rx, ry, rz = x[0] - cx, x[1] - cy, x[2] - cz
    phi[i] = nx * rx + ny * ry + nz * rz  # (A38) φ = nᵀ(x − c)
    g[i, 0], g[i, 1], g[i, 2] = nx, ny, nz  # ∂φ/∂x = nᵀ
    pt[i] = dnx * rx + dny * ry + dnz * rz  # ∂φ/∂t = ṅᵀ(x − c)
    gr[i, 0], gr[i, 1], gr[i, 2] = dnx, dny, dnz  # d/dt ∂φ/∂x = ṅᵀ
    ptr[i] = ddnx * rx + ddny * ry + ddnz * rz + dnx * v[0] + dny * v[1] + dnz * v[2]  # n̈ᵀr + ṅᵀẋ


@kernel
def _sphere(P, o, x, v, t, i, phi, g, pt, gr, ptr):
    """φ = ‖x − c(t)‖ − R(t), c = c0 + a sin ωt, R = R0 + R_a sin ωt."""
    w, R0, Ra = P[o + 6], P[o + 7], P[o + 8]
    sn, cs = math.sin(w * t), math.cos(w * t)
    cx, cy, cz = P[o] + P[o + 3] * sn, P[o + 1] + P[o + 4] * sn, P[o + 2] + P[o + 5] * sn
    k1, k2 = w * cs, -w * w * sn
    dcx, dcy, dcz = P[o + 3] * k1, P[o + 4] * k1, P[o + 5] * k1
    ddcx, ddcy, ddcz = P[o + 3] * k2, P[o + 4] * k2, P[o + 5] * k2
    if Ra == 0.0:  # a sphere of constant radius: exactly (R0, 0, 0)
        r, dr, ddr = R0, 0.0, 0.0
    else:
        r, dr, ddr = R0 + Ra * sn, Ra * w * cs, -Ra * w * w * sn
    dx, dy, dz = x[0] - cx, x[1] - cy, x[2] - cz
    rho = math.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / rho, dy / rho, dz / rho
    vx, vy, vz = v[0] - dcx, v[1] - dcy, v[2] - dcz
    uv = ux * vx + uy * vy + uz * vz
    dux, duy, duz = (vx - ux * uv) / rho, (vy - uy * uv) / rho, (vz - uz * uv) / rho
    phi[i] = rho - r
    g[i, 0], g[i, 1], g[i, 2] = ux, uy, uz
    pt[i] = -(ux * dcx + uy * dcy + uz * dcz) - dr  # −uᵀċ − Ṙ
    gr[i, 0], gr[i, 1], gr[i, 2] = dux, duy, duz  # u̇ = (v − u uᵀv)/ρ, v = ẋ − ċ
    ptr[i] = -(dux * dcx + duy * dcy + duz * dcz) - (ux * ddcx + uy * ddcy + uz * ddcz) - ddr


@kernel
def _plane(P, o, x, v, t, i, phi, g, pt, gr, ptr):
    """φ = n0ᵀ(x − c(t)), c = c0 + a sin ωt."""
    nx, ny, nz, nc0, na, w = P[o], P[o + 1], P[o + 2], P[o + 3], P[o + 4], P[o + 5]
    sn, cs = math.sin(w * t), math.cos(w * t)
    phi[i] = nx * x[0] + ny * x[1] + nz * x[2] - nc0 - na * sn  # n0ᵀx − n0ᵀc(t)
    g[i, 0], g[i, 1], g[i, 2] = nx, ny, nz
    pt[i] = -na * w * cs  # −n0ᵀċ
    gr[i, 0], gr[i, 1], gr[i, 2] = 0.0, 0.0, 0.0  # n0 is constant
    ptr[i] = na * w * w * sn  # −n0ᵀc̈


@kernel
def _cylinder(P, o, x, v, t, i, phi, g, pt, gr, ptr):
    """φ = ‖(I − kkᵀ)(x − c(t))‖ − R(t), c = c0 + a sin ωt, R = R0 + R_a sin ωt."""
    c0x, c0y, c0z, ax, ay, az = P[o], P[o + 1], P[o + 2], P[o + 3], P[o + 4], P[o + 5]
    kx, ky, kz, w, R0, ra = P[o + 6], P[o + 7], P[o + 8], P[o + 9], P[o + 10], P[o + 11]
    sn, cs = math.sin(w * t), math.cos(w * t)
    dcx, dcy, dcz = ax * w * cs, ay * w * cs, az * w * cs  # ċ
    k2 = -w * w * sn
    ddcx, ddcy, ddcz = ax * k2, ay * k2, az * k2  # c̈
    rx, ry, rz = x[0] - c0x - ax * sn, x[1] - c0y - ay * sn, x[2] - c0z - az * sn  # r = x − c
    kr = kx * rx + ky * ry + kz * rz
    px, py, pz = rx - kr * kx, ry - kr * ky, rz - kr * kz  # r⊥
    rho = math.sqrt(px * px + py * py + pz * pz)
    ux, uy, uz = px / rho, py / rho, pz / rho
    vx, vy, vz = v[0] - dcx, v[1] - dcy, v[2] - dcz  # ṙ
    kv = kx * vx + ky * vy + kz * vz
    uv = ux * vx + uy * vy + uz * vz
    dux = (vx - kv * kx - ux * uv) / rho  # u̇
    duy = (vy - kv * ky - uy * uv) / rho
    duz = (vz - kv * kz - uz * uv) / rho
    phi[i] = rho - (R0 + ra * sn)  # ‖r⊥‖ − R
    g[i, 0], g[i, 1], g[i, 2] = ux, uy, uz
    pt[i] = -(ux * dcx + uy * dcy + uz * dcz) - ra * w * cs  # −uᵀċ − Ṙ
    gr[i, 0], gr[i, 1], gr[i, 2] = dux, duy, duz
    ptr[i] = (
        -(dux * dcx + duy * dcy + duz * dcz) - (ux * ddcx + uy * ddcy + uz * ddcz) - ra * k2
    )  # −u̇ᵀċ − uᵀc̈ − R̈


@kernel
def surface_terms(P, x, v, t):
    """(φ, ∂φ/∂x, ∂φ/∂t, d/dt ∂φ/∂x, d/dt ∂φ/∂t) at (x, ẋ = v, t) (module docstring)."""
    K = int(P[0])
    phi, g, pt = np.zeros(K), np.zeros((K, 3)), np.zeros(K)
    gr, ptr = np.zeros((K, 3)), np.zeros(K)
    o = 1
    for i in range(K):
        kind = int(P[o])
        if kind == TILTING_PLANE:
            _tilting_plane(P, o + 2, x, v, t, i, phi, g, pt, gr, ptr)
        elif kind == SPHERE:
            _sphere(P, o + 2, x, v, t, i, phi, g, pt, gr, ptr)
        elif kind == PLANE:
            _plane(P, o + 2, x, v, t, i, phi, g, pt, gr, ptr)
        else:
            _cylinder(P, o + 2, x, v, t, i, phi, g, pt, gr, ptr)
        o += 2 + int(P[o + 1])
    return phi, g, pt, gr, ptr
