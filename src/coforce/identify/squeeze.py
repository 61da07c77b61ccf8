"""Squeeze-subspace identification (Proposition 2; the rigid-grasp paper, Secs. III.A–III.B;
docs/theory.md B.6).

Under decentralized PD (B14) with a constant setpoint x_des, the robots settle at the unique
kinematically consistent x* solving Aᵀ K_p (x* − x_des) = 0 (B15, Proposition 1). For an
*infeasible* x_des (no load pose realises it) the steady-state error g = K_p (x* − x_des) is not
zero, and it lies in N(Aᵀ) (Proposition 2). So: draw random infeasible setpoints, run PD only,
record g_k, stack G = [g_1 … g_k]; the singular values of G count dim N(Aᵀ) and its left
singular vectors are a basis — with no knowledge of A.

Setpoints (Fig. 3: "noise level σ = 0.001"): x_des,k = φ(x_c,0) + δ_k, δ_k ~ N(0, σ² I) per
robot coordinate, σ = 0.001 m around the current grasp configuration — our reading of the
paper's σ as the size of the random infeasibility. Measurement noise on the recorded positions
is a separate option (default 0).

Rank decision (chosen): a singular value counts as non-zero when it exceeds both
``rel_tol`` (5 %) of the largest and the noise floor 3·max(K_p)·σ_m·(√k + √(2N)) (the largest
singular value of a 2N×k matrix of i.i.d. noise is ≈ σ(√k + √(2N))). Finite setpoints rotate
the load slightly (θ* ≠ θ_0), so N(Aᵀ(θ*)) wobbles and a fourth singular value of about
(σ/r_c) × the others appears; the 5 % threshold is set well above it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce import interrupts
from coforce.control.rigid_grasp import _pd
from coforce.errors import CoforceError
from coforce.models.grasp import Grasp
from coforce.sim.grasp_plant import GraspPlant
from coforce.sim.progress import tick

__all__ = [
    "SqueezeIdentification",
    "identify_squeeze",
    "estimate_dimension",
    "singular_value_history",
    "squeeze_setpoint",
    "steady_state",
]


@dataclass
class SqueezeIdentification:
    g: np.ndarray  # (K, 2N) recorded steady-state errors K_p (x* − x_des) [N]
    x_des: np.ndarray  # (K, 2N) the infeasible setpoints [m]
    x_star: np.ndarray  # (K, 2N) steady states reached [m]
    theta_star: np.ndarray  # (K,) load angle at each steady state [rad]
    singular_values: np.ndarray  # (K, 2N): row k−1 = singular values of [g_1 … g_k] (zero-padded)
    dims: np.ndarray  # (K,) estimated dim N(Aᵀ) after k experiments
    dim: int  # estimated dimension after all experiments
    basis: np.ndarray  # (2N, dim) orthonormal basis estimate
    settled: bool  # every experiment reached rest (max |ẋ_c| < 1e-6)
    status: str = "complete"  # or "interrupted" (Ctrl-C, SIGTERM) / "aborted" (numerical trouble): the experiments done are kept
    diagnosis: str | None = None  # why it stopped early

    @property
    def experiments_to_full_rank(self) -> int | None:
        """The first k with the final dimension (None if never)."""
        hit = np.nonzero(self.dims == self.dim)[0]
        return int(hit[0]) + 1 if hit.size else None


def estimate_dimension(
    s: np.ndarray, k: int, *, rel_tol: float = 0.05, noise_N: float = 0.0
) -> int:
    """How many singular values of a 2N×k error matrix are non-zero (module docstring)."""
    if s.size == 0 or s[0] <= 0:
        return 0
    floor = 3.0 * noise_N * (np.sqrt(k) + np.sqrt(s.size))
    return int(np.sum(s > max(rel_tol * s[0], floor, 1e-12 * s[0])))


def steady_state(
    plant: GraspPlant,
    Kp: np.ndarray,
    Kd: np.ndarray,
    x_des: np.ndarray,
    xc: np.ndarray,
    vc: np.ndarray,
    *,
    settle_s: float,
    period_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Run decentralized PD (B14, no force control) towards a constant x_des (N, 2)."""
    grasp = plant.grasp
    h = plant.dt_s
    n_sub = max(1, int(round(period_s / h)))
    zero = np.zeros_like(x_des)
    for _ in range(int(round(settle_s / period_s))):
        F = _pd(grasp.positions(xc), grasp.velocities(xc, vc), x_des, zero, Kp, Kd)  # (B14)
        for _ in range(n_sub):
            xc, vc, _ = plant.step(xc, vc, F, h)
    return xc, vc


def identify_squeeze(
    plant: GraspPlant,
    Kp,
    Kd,
    *,
    experiments: int = 45,
    setpoint_noise_m: float = 1e-3,
    measurement_noise_m: float = 0.0,
    settle_s: float = 1.0,
    period_s: float = 1e-3,
    seed: int = 0,
    xc0=(0.0, 0.0, 0.0),
    rel_tol: float = 0.05,
) -> SqueezeIdentification:
    """Run the identification experiments one after the other, each from the last rest state.
    Ctrl-C/SIGTERM or numerical trouble ends it early with the experiments done so far
    (``status``, ``diagnosis``), never losing them."""
    grasp: Grasp = plant.grasp
    n = grasp.n
    Kp = np.broadcast_to(np.asarray(Kp, float), (n,)).copy()
    Kd = np.broadcast_to(np.asarray(Kd, float), (n,)).copy()
    rng = np.random.default_rng(seed)
    xc, vc = np.asarray(xc0, float).copy(), np.zeros(3)
    nominal = grasp.positions(xc)
    G, XD, XS, TH = [], [], [], []
    settled = True
    status, diagnosis = "complete", None
    try:
        for k in range(experiments):
            tick(k, experiments)
            x_des = nominal + rng.normal(0.0, setpoint_noise_m, size=(n, 2))  # infeasible setpoint
            xc, vc = steady_state(
                plant, Kp, Kd, x_des, xc, vc, settle_s=settle_s, period_s=period_s
            )
            x_star = grasp.positions(xc) + (
                rng.normal(0.0, measurement_noise_m, size=(n, 2)) if measurement_noise_m else 0.0
            )
            g = (Kp[:, None] * (x_star - x_des)).ravel()  # g = K_p (x* − x_des)  (Prop. 2)
            settled &= bool(np.max(np.abs(vc)) < 1e-6)
            G.append(g)  # the four lists grow together, after the experiment is whole
            XD.append(x_des.ravel())
            XS.append(x_star.ravel())
            TH.append(xc[0])
    except CoforceError as exc:
        status, diagnosis = "aborted", f"experiment {len(G) + 1} of {experiments}: {exc}"
    except KeyboardInterrupt:
        status, diagnosis = (
            "interrupted",
            f"{interrupts.describe()} during experiment {len(G) + 1} of {experiments}",
        )
    G = np.array(G).reshape(len(G), 2 * n)
    svals, dims, basis = singular_value_history(
        G, noise_N=float(np.max(Kp)) * measurement_noise_m, rel_tol=rel_tol
    )
    return SqueezeIdentification(
        g=G,
        x_des=np.array(XD).reshape(G.shape),
        x_star=np.array(XS).reshape(G.shape),
        theta_star=np.array(TH),
        singular_values=svals,
        dims=dims,
        dim=basis.shape[1],
        basis=basis,
        settled=settled,
        status=status,
        diagnosis=diagnosis,
    )


def singular_value_history(
    G: np.ndarray, *, noise_N: float = 0.0, rel_tol: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For stacked steady-state errors G (K, n) (row k = g_k, Prop. 2): the singular values of
    [g_1 … g_k] for k = 1 … K (row k−1, zero-padded to n: the paper's Figs. 3 and 15), the
    estimated dimension after each k (:func:`estimate_dimension`) and the final orthonormal
    basis estimate (n, dim)."""
    G = np.asarray(G, float)
    K, n = G.shape
    svals = np.zeros((K, n))
    dims = np.zeros(K, dtype=int)
    if K == 0:  # no experiment finished (stopped during the first)
        return svals, dims, np.zeros((n, 0))
    for k in range(1, K + 1):
        s = np.linalg.svd(G[:k].T, compute_uv=False)
        svals[k - 1, : s.size] = s
        dims[k - 1] = estimate_dimension(s, k, rel_tol=rel_tol, noise_N=noise_N)
    U, _, _ = np.linalg.svd(G.T, full_matrices=False)
    return svals, dims, U[:, : int(dims[-1])]


def squeeze_setpoint(
    basis: np.ndarray,
    magnitude_N: float,
    positions: np.ndarray,
    *,
    direction: np.ndarray | None = None,
) -> np.ndarray:
    """Turn a squeeze basis (N·D, d) into a setpoint f_s,des ∈ span(basis), shape (N, D) (D = 2 for
    the planar robots, 3 for arms holding a load at points).

    ``direction`` (N·D,) is projected onto the span (default: every robot pushing towards the
    robots' centroid, a "squeeze" in the plain sense, from the robots' own positions (N, D)),
    then scaled so the mean per-robot force magnitude is ``magnitude_N``. The sign is chosen
    so that the setpoint squeezes (pushes towards the centroid) rather than pulls.
    """
    pos = np.asarray(positions, float)
    inward = pos.mean(axis=0) - pos
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    v = inward.ravel() if direction is None else np.asarray(direction, float).ravel()
    f = basis @ (basis.T @ v)
    if np.linalg.norm(f) < 1e-12:
        raise ValueError("the direction has no component in the squeeze subspace")
    f = f.reshape(pos.shape)
    if np.sum(f * inward) < 0:
        f = -f
    return f * (magnitude_N / np.mean(np.linalg.norm(f, axis=1)))
