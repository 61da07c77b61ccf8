"""The rigid-grasp experiment in the one loop (coforce.sim.loop): N robots (points) holding a
planar load, each robot's controller on its own clock and its own signals.

Timing per control sample k, as the loop defines it: the force sensors read f under the
forces held so far (before the update); the controllers compute F_k; the logged true ``f`` is
the contact force under F_k (after the update), which is also the first stage of the
integration of [t_k, t_{k+1}) with F_k held (computed once). Robot i's clock reads
t + offset_i (the rigid-grasp paper's Sec. III.C, case (c): robot 1's plan runs ahead).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coforce.errors import NumericalError
from coforce.signals import GroupStep, StackedMeasurements
from coforce.sim.grasp_plant import GraspPlant
from coforce.sim.guards import ReadingGuard
from coforce.sim.loop import HeldSteps, SimulationResult, run_loop, substeps
from coforce.sim.sensors import ForceSensor
from coforce.trajectories.load import LoadPlan

__all__ = ["simulate_grasp", "contact_angles_deg", "GraspLoad", "GraspLog", "GRASP_UNITS"]

GRASP_UNITS = {
    "x_c": "rad, m, m",
    "x_c_des": "rad, m, m",
    "x": "m",
    "x_des": "m",
    "F": "N",
    "f": "N",
    "f_meas": "N",
    "f_des": "N",
    "contact_angle_deg": "deg (0 = along the inward normal; f·n > 0 squeezes)",
    "v_c": "rad/s, m/s, m/s",
    "V": "J (B13, with the logged x_des)",
}


def contact_angles_deg(f: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Angle between each contact force f_i and its inward contact normal n_i [deg] (N,).
    0° is a pure squeeze along the normal; above 90° the robot pulls."""
    dot = (f * normals).sum(axis=-1)
    cross = f[..., 0] * normals[..., 1] - f[..., 1] * normals[..., 0]
    return np.degrees(np.arctan2(np.abs(cross), dot))


@dataclass(slots=True)
class LoadState:
    """The load's x_c, ẋ_c (3,), the forces held (N, 2), and what one sample computed."""

    xc: np.ndarray
    vc: np.ndarray
    F: np.ndarray
    x: np.ndarray | None = None
    f_meas: np.ndarray | None = None
    start: tuple | None = None


class GraspLoad:
    """The loop's plant for the rigid grasp: coforce's planar load with the robots as points
    (GraspPlant) behind a force-sensor model; robot i's clock reads t + ``clock_offsets_s[i]``.

    ``F_init`` is held before t = 0 (chosen by the experiment: the squeeze setpoint).
    ``max_force_N`` stops a diverging run. ``energy``: put the kinetic energy (the first terms
    of B13) into the truth, for the experiment's V.
    """

    def __init__(
        self,
        plant: GraspPlant,
        sensor: ForceSensor,
        *,
        xc0: np.ndarray,
        vc0: np.ndarray,
        F_init: np.ndarray,
        clock_offsets_s: np.ndarray | None = None,
        max_force_N: float = 1e5,
        energy: bool = False,
    ):
        self.plant, self.sensor, self.grasp = plant, sensor, plant.grasp
        n = self.grasp.n
        self.xc0, self.vc0 = np.array(xc0, float), np.array(vc0, float)
        self.F_init = np.asarray(F_init, float).reshape(n, 2).copy()
        self.offsets = (
            np.zeros(n) if clock_offsets_s is None else np.asarray(clock_offsets_s, float)
        )
        self.max_force_N, self.energy = float(max_force_N), bool(energy)
        self._steps = HeldSteps(plant.dt_s)

    def initial_state(self) -> LoadState:
        self.sensor.reset()
        return LoadState(self.xc0.copy(), self.vc0.copy(), self.F_init)

    def observe(self, s: LoadState, t: float) -> StackedMeasurements:
        _, f_before = self.plant.accel(s.xc, s.vc, s.F)  # under the forces held so far
        s.f_meas = self.sensor.measure(f_before)
        s.x, v = self.plant.states(s.xc, s.vc)  # (B2), (B3)
        return StackedMeasurements(t + self.offsets, s.x, v, s.f_meas)

    def truth(self, s: LoadState, t: float, commands) -> dict[str, Any]:
        F = np.asarray(commands, float)
        a1, f_after = self.plant.accel(s.xc, s.vc, F)  # after the update; the first RK stage
        s.start = (a1, f_after)
        out = {
            "x_c": s.xc,
            "v_c": s.vc,
            "x": s.x,
            "F": F,
            "f": f_after,
            "f_meas": s.f_meas,
            "contact_angle_deg": self.plant.contact_angles_deg(s.xc[0], f_after),
        }
        if self.energy:
            out["kinetic_energy"] = self.plant.energy(s.xc, s.vc)
        return out

    def check(self, truth: Mapping[str, Any], t: float) -> None:
        f = float(np.abs(truth["f"]).max())
        if not f <= self.max_force_N:
            raise NumericalError(
                f"diverged: contact force {f:.3g} N > {self.max_force_N:g} N", time_s=t
            )

    def fast_samples(self, group, log, guard: ReadingGuard, want_info: bool, T: float):
        """The compiled inner loop for this plant, or None (the loop runs every sample itself):
        a callable ``run(k, k_end, s, m, sig) -> (k', s', m')`` that runs the ordinary samples
        k … k' − 1 (coforce.sim.grasp_block). Only for a compiled plant and a compiled
        :class:`~coforce.control.rigid_grasp.RobotBank` of the kind's own per-robot laws,
        ideal sensors with no range, and the :class:`GraspLog`."""
        from coforce.control import rigid_grasp as rg

        codes_of = {
            rg.PDMotionController: 0,
            rg.DecentralizedSqueezeController: 1,
            rg.PlanFrameSqueezeController: 2,
            rg.AdmittanceFollower: 3,
        }
        plant = self.plant
        if not (
            plant.compiled
            and type(group) is rg.RobotBank
            and group.compiled
            and all(cls in codes_of for cls, _, _ in group.groups)
            and type(log) is GraspLog
            and self.sensor.ideal
            and np.isinf(guard.range_N)
            and (log.Kp is None or self.energy)
        ):
            return None
        from coforce import kernels

        run_samples = kernels.compiled("coforce.sim.grasp_block").run_samples
        n = self.grasp.n
        n_sub, h = self._steps.of(T)
        codes = np.array([codes_of[cls] for cls, _, _ in group.groups], np.int64)
        order = np.concatenate([idx for _, idx, _ in group.groups])
        if not np.array_equal(order, np.arange(n)):  # the groups must be ranges of robots
            return None
        starts = np.cumsum([0] + [len(idx) for _, idx, _ in group.groups]).astype(np.int64)
        Pm = np.zeros((n, 8))
        Pm[:, 5] = 1.0
        for (cls, idx, P), s0 in zip(group.groups, starts):
            rows = slice(s0, s0 + len(idx))
            Pm[rows, 0], Pm[rows, 1], Pm[rows, 2] = P["K_p"], P["K_d"], P["k_I"]
            Pm[rows, 3:5] = P["f_ff"] if "f_ff" in P else P["f_des"]
            if "M_a" in P:
                Pm[rows, 5], Pm[rows, 6], Pm[rows, 7] = P["M_a"], P["D_a"], P["K_a"]
        offs = self.offsets
        sync = bool(np.all(offs == offs[0]))
        Kp_log = np.zeros(n) if log.Kp is None else np.asarray(log.Kp, float)
        limits = (self.max_force_N, log.divergence_m, log.max_rotation_rad)
        load = plant.load

        def run(k, k_end, s, mem, sig):
            times = np.arange(k, k_end) * T
            if sync:
                p, v, _ = group.plan.at(times + offs[0])
                Pp, Pv = p.reshape(-1, 1, 3), v.reshape(-1, 1, 3)
            else:
                p, v, _ = group.plan.at((times[:, None] + offs[None, :]).ravel())
                Pp, Pv = p.reshape(-1, n, 3), v.reshape(-1, n, 3)
            M = np.zeros((n, 4))
            for (cls, idx, _), s0, m in zip(group.groups, starts, mem):
                if codes_of[cls] == 3:
                    M[s0 : s0 + len(idx), 0:2], M[s0 : s0 + len(idx), 2:4] = m
                elif codes_of[cls] != 0:
                    M[s0 : s0 + len(idx), 0:2] = m
            xc, vc, F = s.xc.copy(), s.vc.copy(), np.array(s.F, float).reshape(n, 2)
            k2 = run_samples(
                plant._r,
                plant.m,
                group._r,
                plant._c,
                h,
                n_sub,
                plant._method,
                k,
                k_end,
                T,
                xc,
                vc,
                F,
                codes,
                starts,
                Pm,
                M,
                np.ascontiguousarray(Pp),
                np.ascontiguousarray(Pv),
                log.plan_des[k:k_end],
                log.f_des,
                Kp_log,
                log.Kp is not None,
                load.inertia_kgm2,
                load.mass_kg,
                *limits,
                sig["x_c"],
                sig["x_c_des"],
                sig["x"],
                sig["x_des"],
                sig["F"],
                sig["f"],
                sig["f_meas"],
                sig["f_des"],
                sig["contact_angle_deg"],
                sig["v_c"],
                sig["V"],
            )
            if k2 == k:
                return k, s, mem
            last = sig["f_meas"][k2 - 1].reshape(n, 2)
            for i in range(n):  # the last readings the guard saw
                guard.good(i, last[i].copy())
            out = []
            for (cls, idx, _), s0, m in zip(group.groups, starts, mem):
                rows = slice(s0, s0 + len(idx))
                code = codes_of[cls]
                if code == 3:
                    out.append((M[rows, 0:2].copy(), M[rows, 2:4].copy()))
                else:
                    out.append(m if code == 0 else M[rows, 0:2].copy())
            return k2, LoadState(xc, vc, F), out

        return run

    def advance(self, s: LoadState, commands, t: float, T: float) -> LoadState:
        F = np.asarray(commands, float)
        xc, vc = self._steps.run(self.plant.step, s.xc, s.vc, F, T, start=s.start)
        return LoadState(xc, vc, F)


class GraspLog:
    """What the rigid-grasp experiment logs beside the plant's truth: the load plan
    ``x_c_des``, the robots' own targets ``x_des``, the setpoints ``f_des`` (N, 2) (also the
    guard's safe values), and with ``Kp`` (N,) the PD energy V of (B13) (meaningful for
    constant setpoints); stops when the load is farther than ``divergence_m`` from its plan, or
    turned more than ``max_rotation_rad`` from its planned orientation, |θ − θ_des| (the
    scenario's ``sim.max_rotation_rad``; inf: no bound)."""

    units = GRASP_UNITS

    def __init__(
        self,
        plan: LoadPlan,
        *,
        f_des: np.ndarray,
        period_s: float,
        duration_s: float,
        Kp: np.ndarray | None = None,
        divergence_m: float = 1.0,
        max_rotation_rad: float = math.inf,
    ):
        n = len(np.asarray(f_des).reshape(-1, 2))
        self.f_des = np.asarray(f_des, float).reshape(n, 2)
        self.T, self.Kp, self.divergence_m = float(period_s), Kp, float(divergence_m)
        self.max_rotation_rad = float(max_rotation_rad)
        self._Kp_col = None if Kp is None else np.asarray(Kp)[:, None]
        K = int(round(duration_s / period_s)) + 1
        self.plan_des = plan.at(np.arange(K) * period_s)[0]  # (K, 3), on the loop's grid

    def setpoints(self, t: float) -> np.ndarray:
        return self.f_des

    def row(self, t: float, ys, step: GroupStep, truth: Mapping[str, Any]) -> dict[str, Any]:
        x_des = step.info["x_des"]
        V = np.nan
        if self._Kp_col is not None:
            dx = truth["x"] - x_des
            V = truth["kinetic_energy"] + 0.5 * float((self._Kp_col * dx * dx).sum())  # (B13)
        return {
            "x_c": truth["x_c"],
            "x_c_des": self.plan_des[int(round(t / self.T))],
            "x": truth["x"].ravel(),
            "x_des": x_des.ravel(),
            "F": truth["F"].ravel(),
            "f": truth["f"].ravel(),
            "f_meas": truth["f_meas"].ravel(),
            "f_des": self.f_des.ravel(),
            "contact_angle_deg": truth["contact_angle_deg"],
            "v_c": truth["v_c"],
            "V": V,
        }

    def check(self, row: Mapping[str, Any], t: float) -> None:
        err = math.hypot(*(row["x_c"][1:3] - row["x_c_des"][1:3]).tolist())
        if not err <= self.divergence_m:
            raise NumericalError(
                f"diverged: load position error {err:.3g} m > {self.divergence_m} m", time_s=t
            )
        turn = abs(float(row["x_c"][0] - row["x_c_des"][0]))
        if not turn <= self.max_rotation_rad:
            raise NumericalError(
                f"load rotated by {turn:.3g} rad from its planned orientation > sim.max_rotation_rad = "
                f"{self.max_rotation_rad:.3g} rad (docs/theory.md B.7, findings 2, 4 and 5)",
                time_s=t,
            )


def simulate_grasp(
    plant: GraspPlant,
    controller,
    *,
    plan: LoadPlan,
    duration_s: float,
    f_des: np.ndarray,
    clock_offsets_s: np.ndarray | None = None,
    sensor: ForceSensor | None = None,
    xc0: np.ndarray | None = None,
    vc0: np.ndarray | None = None,
    Kp: np.ndarray | None = None,
    divergence_m: float = 1.0,
    max_force_N: float = 1e5,
    max_rotation_rad: float = math.inf,
    guard: ReadingGuard | None = None,
) -> SimulationResult:
    """Run the rigid-grasp loop; ``controller`` is a group (a RobotBank, the centralized law,
    remote proxies) or a list of per-robot laws.

    ``f_des`` (N, 2) is logged as the force setpoint (the controllers hold their own copies)
    and held before t = 0 (chosen: the robots hold the squeeze setpoint); ``Kp`` (N,), if
    given, logs the PD energy V of (B13). ``guard`` (a default :class:`ReadingGuard` if None)
    replaces a robot's NaN/Inf or saturated force reading by its setpoint f_des, so its squeeze
    integral (B20) holds; ``max_force_N`` (chosen: 1e5 N) and ``divergence_m`` stop a
    diverging run, ``max_rotation_rad`` a load turned that far from its plan (default: no bound).
    """
    n = plant.grasp.n
    T = controller.period_s
    _, h = substeps(T, plant.dt_s)
    sensor = sensor or ForceSensor(period_s=T)
    guard = guard or ReadingGuard(n, range_N=sensor.range_N, max_bad_s=sensor.max_bad_s)
    f_des = np.asarray(f_des, float).reshape(n, 2)
    load = GraspLoad(
        plant,
        sensor,
        xc0=plan.at(0.0)[0] if xc0 is None else xc0,
        vc0=np.zeros(3) if vc0 is None else vc0,
        F_init=f_des,
        clock_offsets_s=clock_offsets_s,
        max_force_N=max_force_N,
        energy=Kp is not None,
    )
    log = GraspLog(
        plan,
        f_des=f_des,
        period_s=T,
        duration_s=duration_s,
        Kp=Kp,
        divergence_m=divergence_m,
        max_rotation_rad=max_rotation_rad,
    )
    return run_loop(
        load,
        controller,
        duration_s=duration_s,
        log=log,
        guard=guard,
        attrs={"dt_s": h, "robots": n},
    )
