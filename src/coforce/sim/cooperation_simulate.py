"""Cooperating arms in the one loop (coforce.sim.loop): each arm's controller sees only its
own Measurement.

Per sample (as the loop defines it): the force reading is the shared multiplier f under the
torques held so far (massless object: for two arms either wrist sensor determines f, so every
arm is given f itself; object with mass: each arm reads its own wrist wrench through the
massless relation, MassiveObjectPlant.readings), the controllers act, and the plant integrates
the whole chain with the new torques, starting from the dynamics of t_k that gave the logged
force (computed once). The logged ``f`` is the multiplier (massless) or the wrenches on arms
1 … L−1 (with mass). Arm i's Measurement holds q_i, q̇_i, f and its own clock — nothing of the
other arms.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coforce.control.cooperation import CooperationMemory
from coforce.errors import NumericalError
from coforce.signals import GroupStep, Measurement
from coforce.sim.guards import ReadingGuard
from coforce.sim.loop import HeldSteps, SimulationResult, run_loop
from coforce.sim.multiarm import MultiArmPlant

__all__ = ["simulate_cooperation", "CooperatingArms", "CoopLog", "COOP_UNITS"]

COOP_UNITS = {
    "q": "rad (arms stacked in order)",
    "dq": "rad/s",
    "q_d": "rad",
    "tau": "N*m",
    "f": "N, N*m (shared multiplier)",
    "f_d": "N, N*m",
    "phi": "m, rad",
    "V": "J (A36)",
    "s_norm": "rad/s (|s| over all arms)",
    "sum_dP": "Σ_i ΔP_i (A35)",
}


@dataclass(slots=True)
class ArmsState:
    q: list
    dq: list
    tau: list
    start: tuple | None = None


class CooperatingArms:
    """The loop's plant for L arms in one closed chain (MultiArmPlant, massless object) or
    holding an object with mass (MassiveObjectPlant; its object state lives in the plant).
    ``max_force_N`` stops a diverging run."""

    def __init__(self, plant, *, q0, dq0, tau_init=None, max_force_N: float = 1e5):
        self.plant = plant
        self.q0 = [np.array(x, float) for x in q0]
        self.dq0 = [np.array(x, float) for x in dq0]
        self.tau_init = [np.zeros_like(x) for x in self.q0] if tau_init is None else tau_init
        self.massive = hasattr(plant, "readings")
        self.max_force_N = float(max_force_N)
        self._steps = HeldSteps(plant.dt_s)

    def initial_state(self) -> ArmsState:
        return ArmsState(list(self.q0), list(self.dq0), list(self.tau_init))

    def _dynamics(self, q, dq, tau) -> tuple[tuple, np.ndarray]:
        """(the first RK stage, the wrist wrenches λ) under tau (the object with mass)."""
        st = self.plant.first_stage(q, dq, tau)
        return st, st[2]

    def observe(self, s: ArmsState, t: float) -> list[Measurement]:
        L = len(s.q)
        if self.massive:  # each arm reads its own wrist wrench (MassiveObjectPlant.readings)
            _, f_before = self._dynamics(s.q, s.dq, s.tau)
            reads, _ = self.plant.readings(s.q, f_before)
        else:  # the terms of (q, q̇) at t_k, shared by the reading, the truth and the step
            s.start = self.plant.prepare(np.concatenate(s.q), np.concatenate(s.dq))
            reads = [self.plant.force(s.start, np.concatenate(s.tau))] * L
        return [
            Measurement(t, s.q[i].copy(), s.dq[i].copy(), reads[i].copy(), robot=i)
            for i in range(L)
        ]

    def truth(self, s: ArmsState, t: float, commands) -> dict[str, Any]:
        taus = list(commands)
        if self.massive:
            s.start, f_after = self._dynamics(s.q, s.dq, taus)
            f_after = self.plant.readings(s.q, f_after)[1]
            phi = self.plant.chain.terms(s.q, s.dq).phi
        else:
            f_after = self.plant.force(s.start, np.concatenate(taus))
            phi = s.start.phi.copy()
        return {
            "q": np.concatenate(s.q),
            "dq": np.concatenate(s.dq),
            "tau": np.concatenate(taus),
            "f": f_after,
            "phi": phi,
        }

    def check(self, truth: Mapping[str, Any], t: float) -> None:
        f = float(np.max(np.abs(truth["f"])))
        if not f <= self.max_force_N:
            raise NumericalError(f"diverged: force {f:.3g} > {self.max_force_N:g} N", time_s=t)

    def fast_samples(self, group, log, guard: ReadingGuard, want_info: bool, T: float):
        """The compiled inner loop for this plant, or None (the loop runs every sample itself):
        a callable ``run(k, k_end, s, m, sig) -> (k', s', m')`` that runs the ordinary samples
        k … k' − 1 (coforce.sim.coop_block). Only for the compiled massless chain, every arm's
        law a compiled cooperation law (not a remote one) on plans of one grid, one integrator
        step per period, the diagnostics logged, and the :class:`CoopLog`."""
        from coforce.control.cooperation import CooperativeArmController

        laws = getattr(group, "controllers", None)
        plant = self.plant
        if not (
            want_info
            and not self.massive
            and getattr(plant, "compiled", False)
            and type(group).__name__ == "Bank"
            and isinstance(log, CoopLog)
            and laws is not None
            and len(laws) == len(self.q0)
            and all(type(c) is CooperativeArmController and c.compiled for c in laws)
            and len({(c.plan.dt_s, len(c.plan.q)) for c in laws}) == 1
            and [c.plan for c in laws] == log.plans
            and self._steps.of(T)[0] == 1
            and all(float(c.period_s) == T for c in laws)
        ):
            return None
        from coforce import kernels
        from coforce.sim.multiarm_kernels import pack_arms

        run_samples = kernels.compiled("coforce.sim.coop_block").run_samples
        L, M = len(laws), plant.chain.m
        nmax = max(c.robot.n for c in laws)
        explicit = laws[0].explicit
        if any(c.explicit != explicit for c in laws):
            return None
        law_arms = pack_arms([c._A for c in laws])
        # every law's arm model is the plant's arm: one pass of each arm's terms serves both
        shared = len(law_arms) == len(plant._arms) and all(
            np.array_equal(a, b) for a, b in zip(law_arms, plant._arms)
        )
        G_law = laws[0].chain.G
        gamma = np.array([c._g for c in laws])
        beta = np.array([c._beta for c in laws])
        lam = np.array([c._lam for c in laws])
        K_s = np.zeros((L, nmax, nmax))
        for i, c in enumerate(laws):
            K_s[i, : c.robot.n, : c.robot.n] = c._Ks
        K_f = np.array([c._Kf_law for c in laws])
        plans = [c.plan for c in laws]
        Q_d, DQ_d, DDQ_d = (np.hstack([getattr(p, a) for p in plans]) for a in ("q", "dq", "ddq"))
        p_d, pdot_d, P_d = (np.array([getattr(p, a) for p in plans]) for a in ("p", "pdot", "P"))
        f_d = np.array([p.f_d for p in plans])
        h = self._steps.of(T)[1]
        st = np.empty(plant._size)

        def run(k, k_end, s, m, sig):
            q, dq, tau = np.concatenate(s.q), np.concatenate(s.dq), np.concatenate(s.tau)
            P = np.array([mi.P for mi in m], float).reshape(L, M)
            dF = np.array([mi.dF for mi in m], float).reshape(L, M)
            f_last = np.empty(M)
            k2 = run_samples(
                plant._arms,
                plant._G,
                law_arms,
                G_law,
                shared,
                k,
                k_end,
                T,
                h,
                *plant._ab,
                q,
                dq,
                tau,
                P,
                dF,
                gamma,
                beta,
                lam,
                K_s,
                K_f,
                explicit,
                plans[0].dt_s,
                Q_d,
                DQ_d,
                DDQ_d,
                p_d,
                pdot_d,
                P_d,
                f_d,
                guard.range_N,
                self.max_force_N,
                st,
                f_last,
                sig["q"],
                sig["dq"],
                sig["q_d"],
                sig["tau"],
                sig["f"],
                sig["f_d"],
                sig["phi"],
                sig["V"],
                sig["s_norm"],
                sig["sum_dP"],
            )
            if k2 == k:
                return k, s, m
            for i in range(L):  # the last reading the guard saw
                guard.good(i, f_last.copy())
            split = plant._split
            mem = [CooperationMemory(P=P[i].copy(), dF=dF[i].copy()) for i in range(L)]
            return k2, ArmsState(split(q), split(dq), split(tau)), mem

        # compile (or load from numba's cache) now, before the run's clock starts: no samples
        Nt = sum(self.plant.sizes)
        vec = {n: np.empty((1, Nt)) for n in ("q", "dq", "q_d", "tau")}
        vec.update({n: np.empty((1, M)) for n in ("f", "f_d", "phi", "sum_dP")})
        vec.update({n: np.empty(1) for n in ("V", "s_norm")})
        s0 = ArmsState(list(self.q0), list(self.dq0), list(self.tau_init))
        run(0, 0, s0, [c.initial_memory() for c in laws], vec)
        return run

    def advance(self, s: ArmsState, commands, t: float, T: float) -> ArmsState:
        taus = list(commands)
        q, dq = self._steps.run(self.plant.step, s.q, s.dq, taus, T, start=s.start)
        return ArmsState(q, dq, taus)


class CoopLog:
    """What the cooperation experiment logs beside the plant's truth: each arm's planned q_d,
    the internal-force setpoint f_d, V (A36) summed over the arms, ‖(s_1 … s_L)‖ and Σ ΔP_i
    (A35). The guard's safe value of arm i is its setpoint f_d (where its reading has f_d's
    shape; else its last good reading)."""

    units = COOP_UNITS

    def __init__(self, plans):
        self.plans = list(plans)
        self.f_d = self.plans[0].f_d
        self._safe = [p.f_d for p in self.plans]

    def setpoints(self, t: float) -> list:
        return self._safe

    def row(self, t: float, ys, step: GroupStep, truth: Mapping[str, Any]) -> dict[str, Any]:
        V, s2, sdp = 0.0, 0.0, np.zeros(len(self.f_d))
        for info in step.info.robots:
            V, s2, sdp = V + float(info["V"]), s2 + float(info["s"] @ info["s"]), sdp + info["dP"]
        return {
            "q": truth["q"],
            "dq": truth["dq"],
            "q_d": np.concatenate([p.q[p.index(t)] for p in self.plans]),
            "tau": truth["tau"],
            "f": truth["f"],
            "f_d": self.f_d,
            "phi": truth["phi"],
            "V": V,
            "s_norm": np.sqrt(s2),
            "sum_dP": sdp,
        }

    def check(self, row, t: float) -> None:
        pass


def simulate_cooperation(
    plant: MultiArmPlant,
    controllers: list,
    *,
    q0: list[np.ndarray],
    dq0: list[np.ndarray],
    duration_s: float,
    memories: list | None = None,
    guard: ReadingGuard | None = None,
    max_force_N: float = 1e5,
) -> SimulationResult:
    """Run the arms' loop. ``controllers``: the arms' laws (or a group of them, e.g. remote
    proxies), each with its ``plan``. ``guard`` (default :class:`ReadingGuard`) replaces an arm's
    NaN/Inf or saturated reading by its force setpoint f_d (its integral of (A35) holds); a force
    beyond ``max_force_N`` (chosen: 1e5 N) or a NaN/Inf torque stops the run (status "aborted",
    data kept); Ctrl-C stops it with status "interrupted"."""
    laws = getattr(controllers, "controllers", controllers)
    arms = CooperatingArms(plant, q0=q0, dq0=dq0, max_force_N=max_force_N)
    log = CoopLog([c.plan for c in laws])
    return run_loop(
        arms,
        controllers,
        duration_s=duration_s,
        log=log,
        guard=guard or ReadingGuard(len(laws)),
        memory=list(memories) if memories is not None else None,
        attrs={"arms": len(laws)},
    )
