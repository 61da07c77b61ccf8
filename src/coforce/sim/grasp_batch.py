"""Many planar rigid-grasp scenarios stepped together, vectorised over the batch (performance).

B scenarios that share the grasp geometry, the masses, the load plan and the control period, but
differ in gains, setpoints, clock offsets, sensor seeds or initial states. Per control sample:
one batched force solve (the closed-form 3×3 of coforce.sim.grasp_plant, eq. B16, evaluated for
all B loads at once), one batched evaluation of the row-wise decentralized law (B14 + B20, the
*same* function the per-robot controllers and RobotBank call, on B·N rows), and one batched RK4
step. The result equals running the scenarios one by one (tested to 1e-12).
"""

from __future__ import annotations

import time

import numpy as np

from coforce import interrupts
from coforce.control.rigid_grasp import (
    DecentralizedSqueezeController,
    RobotBank,
    _law_squeeze,
    desired_robot_states,
)
from coforce.errors import CoforceError, NumericalError
from coforce.models.grasp import _ROT90
from coforce.sim.grasp_plant import GraspPlant
from coforce.sim.progress import samples

__all__ = ["BatchGraspPlant", "simulate_grasp_batch"]


class BatchGraspPlant:
    """B copies of one :class:`GraspPlant`'s dynamics; states (B, 3), forces (B, N, 2)."""

    def __init__(self, plant: GraspPlant):
        self.p = plant
        self.r = plant.grasp.r

    def accel(self, xc: np.ndarray, vc: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ẍ_c (B, 3), f (B, N, 2)): GraspPlant.accel (B16) for every scenario of the batch."""
        p = self.p
        th, w, vx, vy = xc[:, 0], vc[:, 0], vc[:, 1], vc[:, 2]
        cs, sn = np.cos(th), np.sin(th)
        Rt = np.empty((xc.shape[0], 2, 2))
        Rt[:, 0, 0], Rt[:, 0, 1], Rt[:, 1, 0], Rt[:, 1, 1] = cs, sn, -sn, cs  # rows r ↦ R(θ) r
        rho = np.einsum("nk,bkj->bnj", self.r, Rt)  # ρ_i = R(θ) r_i
        mrho = p._mcol[None] * rho
        perp, mperp = rho @ _ROT90, mrho @ _ROT90
        cxy = np.einsum("k,bkj->bj", p._mr_sum, Rt)  # Σ m_i ρ_i
        b, c = -cxy[:, 1], cxy[:, 0]
        g = F + (w * w)[:, None, None] * mrho  # F − MȦẋ_c (B6)
        r0 = np.einsum("bnj,bnj->b", perp, g) - p._bc * w
        r1 = g[:, :, 0].sum(axis=1) - p._bt * vx
        r2 = g[:, :, 1].sum(axis=1) - p._bt * vy
        mt = p._mtot
        tdd = (r0 - (b * r1 + c * r2) / mt) / (p._a - (b * b + c * c) / mt)
        xdd, ydd = (r1 - b * tdd) / mt, (r2 - c * tdd) / mt
        f = (
            g
            - p._mcol[None] * np.stack([xdd, ydd], axis=1)[:, None, :]
            - tdd[:, None, None] * mperp
        )  # (B1, B5)
        return np.stack([tdd, xdd, ydd], axis=1), f

    def step(self, xc, vc, F, h):
        """RK4 (as GraspPlant.step); returns (x_c, ẋ_c, f at the start)."""
        a1, f1 = self.accel(xc, vc, F)
        h2 = 0.5 * h
        a2, _ = self.accel(xc + h2 * vc, vc + h2 * a1, F)
        a3, _ = self.accel(xc + h2 * (vc + h2 * a1), vc + h2 * a2, F)
        a4, _ = self.accel(xc + h * (vc + h2 * a2), vc + h * a3, F)
        xn = xc + h * vc + (h * h / 6.0) * (a1 + a2 + a3)
        vn = vc + (h / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        ok = np.isfinite(xn).all(axis=1) & np.isfinite(vn).all(axis=1)
        if not ok.all():
            raise NumericalError(
                f"the load state of scenario {int(np.argmin(ok))} of the batch became NaN/Inf"
            )
        return xn, vn, f1


def simulate_grasp_batch(
    plant: GraspPlant,
    banks: list[RobotBank],
    *,
    duration_s: float,
    clock_offsets_s: np.ndarray | None = None,
    xc0: np.ndarray | None = None,
    max_force_N: float = 1e5,
) -> dict:
    """Run B decentralized scenarios together (module docstring): ``banks[b]`` is scenario b's
    RobotBank (all DecentralizedSqueezeController, one plan shared by all). Ideal sensors.
    Returns {"t", "x_c" (K, B, 3), "f" (K, B, N, 2), "wall_time_s", "status", "diagnosis"}.
    As simulate_grasp: a NaN/Inf load state or a contact force beyond ``max_force_N`` ends the
    batch "aborted" (naming the scenario), Ctrl-C "interrupted"; the samples up to it are kept."""
    if plant.integrator != "rk4":
        raise CoforceError("the batch path integrates with RK4")
    B, n = len(banks), plant.grasp.n
    plan, T = banks[0].plan, banks[0].period_s
    for bk in banks:
        if (
            bk.plan is not plan
            or bk.period_s != T
            or any(type(c) is not DecentralizedSqueezeController for c in bk.controllers)
        ):
            raise CoforceError(
                "the batch path needs decentralized controllers sharing one plan and one period"
            )
    P = {
        k: np.concatenate([np.concatenate([c.params()[k] for c in bk.controllers]) for bk in banks])
        for k in ("K_p", "K_d", "k_I", "f_des")
    }
    n_sub = int(round(T / plant.dt_s))
    h = T / n_sub
    K = int(round(duration_s / T)) + 1
    offs = (
        np.zeros((B, n))
        if clock_offsets_s is None
        else np.broadcast_to(np.asarray(clock_offsets_s, float), (B, n))
    )
    r_rows = np.tile(plant.grasp.r, (B, 1))
    law_k = banks[0]._k  # the law's kernels as the banks run them (compiled or not)
    bp = BatchGraspPlant(plant)
    xc = np.tile(plan.at(0.0)[0], (B, 1)) if xc0 is None else np.array(xc0, float)
    vc = np.zeros((B, 3))
    z = np.zeros((B * n, 2))
    F_held = P["f_des"].reshape(B, n, 2).copy()  # as simulate_grasp: hold the setpoint before t = 0
    out_x, out_f = np.full((K, B, 3), np.nan), np.full((K, B, n, 2), np.nan)
    grasp = plant.grasp
    wall0 = time.perf_counter()
    status, diagnosis, done = "complete", None, 0
    try:
        for k in samples(K):
            t = k * T
            _, f_before = bp.accel(xc, vc, F_held)  # the sensors' reading, before the update
            th = xc[:, 0]
            cs, sn = np.cos(th), np.sin(th)
            rho = np.stack(
                [
                    cs[:, None] * grasp.r[None, :, 0] - sn[:, None] * grasp.r[None, :, 1],
                    sn[:, None] * grasp.r[None, :, 0] + cs[:, None] * grasp.r[None, :, 1],
                ],
                axis=2,
            )  # (B, N, 2)
            x = (xc[:, None, 1:3] + rho).reshape(B * n, 2)  # φ_i(x_c) (B2)
            v = (
                vc[:, None, 1:3]
                + vc[:, 0, None, None] * np.stack([-rho[..., 1], rho[..., 0]], axis=2)
            ).reshape(B * n, 2)  # A_i ẋ_c (B3)
            x_des, v_des = desired_robot_states(plan, r_rows, (t + offs).ravel())
            F, z = _law_squeeze(
                P, x, v, f_before.reshape(B * n, 2), x_des, v_des, None, z, T, law_k
            )  # (B14) + (B20), all rows at once
            F = F.reshape(B, n, 2)
            xn, vn, f_after = bp.step(xc, vc, F, h)
            out_x[k], out_f[k] = xc, f_after
            done = k + 1
            big = np.max(np.abs(f_after), axis=(1, 2))
            if not np.all(big <= max_force_N):
                b = int(np.argmax(~(big <= max_force_N)))
                raise NumericalError(
                    f"diverged: scenario {b} of the batch has a contact force {big[b]:.3g} N > {max_force_N:g} N",
                    time_s=t,
                )
            if k == K - 1:
                break
            xc, vc = xn, vn
            for _ in range(1, n_sub):
                xc, vc, _ = bp.step(xc, vc, F, h)
            F_held = F
    except CoforceError as exc:
        status, diagnosis = "aborted", str(exc)
    except KeyboardInterrupt:
        status, diagnosis = "interrupted", interrupts.describe()
    return {
        "t": np.arange(done) * T,
        "x_c": out_x[:done],
        "f": out_f[:done],
        "wall_time_s": time.perf_counter() - wall0,
        "status": status,
        "diagnosis": diagnosis,
    }
