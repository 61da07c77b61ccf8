"""One arm on a (moving) surface in the one loop (coforce.sim.loop): the plant, the log and
:func:`simulate`, the Python API of the single-arm experiment.

Timing of one control sample k (t_k = k·period), as the loop defines it:

1. The force sensor reads the contact force at t_k under the torque held *so far*
   (τ_{k−1}): a causal reading, taken **before** the torque update of the sample.
2. The controller computes τ_k from (t_k, q, q̇, f_meas) and its memory.
3. The logged true force ``f`` is the multiplier at t_k under τ_k, **after** the update:
   the force that acts at the start of [t_k, t_{k+1}). The logged ``f_meas`` is step 1's.
4. The plant integrates [t_k, t_{k+1}) with τ_k held, in ``period/dt`` steps.

The τ-independent KKT terms of t_k (``ConstrainedPlant.prepare``) are computed once per sample
and shared by the reading, the logged force and the first integrator stage.

Before t = 0 the held torque is ``tau_init``. The scenarios choose G(q₀) − J_φᵀ f_d(0), the
torque that would hold the arm at rest pressing with f_d; on the *moving* plane, with the
initial velocity and joint error, the force it produces at t = 0 differs (7.95 N instead of
10 N in the paper scenario), which is the first sensor reading.

Numerical trouble (NaN/Inf, singular constraint, divergence) stops the loop with a
diagnosis; the samples up to that point are kept (status "aborted"). Ctrl-C keeps them too
(status "interrupted").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coforce.control.liu_arimoto import ExplicitMemory
from coforce.errors import CoforceError, NumericalError
from coforce.signals import GroupStep, Measurement
from coforce.sim.guards import ReadingGuard
from coforce.sim.loop import HeldSteps, SimulationResult, run_loop, substeps
from coforce.sim.plant import ConstrainedPlant, StateTerms
from coforce.sim.sensors import ForceSensor
from coforce.trajectories.joint import DesiredTrajectory, Sampled

__all__ = ["simulate", "SimulationResult", "SurfaceArm", "ArmLog", "ARM_UNITS"]

ARM_UNITS = {
    "q": "rad",
    "dq": "rad/s",
    "tau": "N*m (N for prismatic joints)",
    "q_d": "rad",
    "dq_d": "rad/s",
    "f": "N",
    "f_d": "N",
    "f_meas": "N",
    "p_WE": "m",
    "phi": "m (normalised constraint)",
    "V": "J",
    "dF": "N*s",
}


@dataclass(slots=True)
class ArmState:
    """q, q̇ (N,), the torque held since the last sample, what observe computed at t_k, and
    ``ahead``: the first integrator step of [t_k, t_k + h] that truth took under τ_k,
    (τ_k, q, q̇) or (τ_k, the error it raised)."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    terms: StateTerms | None = None
    f_read: np.ndarray | None = None
    ahead: tuple | None = None


class SurfaceArm:
    """The loop's plant for one arm on a surface: coforce's constrained plant (KKT, rigid
    contact) behind a force sensor model.

    Args:
        plant: the constrained plant (its own model may differ from the controller's).
        sensor: force sensor model (reset at :meth:`initial_state`).
        q0, dq0, tau_init: the initial state and the torque held before t = 0.
        max_residual: stop when |φ| exceeds this (the constraint is lost).
        max_force_N: stop when the contact force |f| exceeds this (diverged).
    """

    def __init__(
        self,
        plant: ConstrainedPlant,
        sensor: ForceSensor,
        *,
        q0: np.ndarray,
        dq0: np.ndarray,
        tau_init: np.ndarray | None = None,
        max_residual: float = 1e-3,
        max_force_N: float = 1e4,
    ):
        self.plant, self.sensor = plant, sensor
        self.q0, self.dq0 = np.array(q0, float), np.array(dq0, float)
        self.tau_init = np.zeros(plant.robot.n) if tau_init is None else np.asarray(tau_init, float)
        self.max_residual, self.max_force_N = float(max_residual), float(max_force_N)
        self._steps = HeldSteps(plant.options.dt_s)  # the last period's (steps, step size)

    def initial_state(self) -> ArmState:
        self.sensor.reset()
        return ArmState(self.q0.copy(), self.dq0.copy(), self.tau_init)

    def observe(self, s: ArmState, t: float) -> list[Measurement]:
        # the τ-independent KKT terms at t_k (shared) and the force under the held torque
        s.terms, f = self.plant.prepare_force(t, s.q, s.dq, s.tau)
        s.f_read = self.sensor.measure(f)
        return [Measurement(t=t, q=s.q.copy(), dq=s.dq.copy(), f=s.f_read)]

    def truth(self, s: ArmState, t: float, commands: Sequence[np.ndarray]) -> dict[str, Any]:
        st, tau = s.terms, commands[0]
        if self._steps.T is None:  # the first sample: the integrator step is not known yet
            f = self.plant.force(st, tau)
        else:
            # the first integrator step now: its first stage, solve(st, τ_k), is the force after
            # the update, computed once for both; an error it raises waits for advance, so the
            # sample is logged and checked first, as when the step was taken there
            try:
                q1, dq1, f = self.plant.step(t, s.q, s.dq, tau, self._steps.h, start=st)
                s.ahead = (tau, q1, dq1)
            except CoforceError as exc:
                s.ahead = (tau, exc)
                f = self.plant.force(st, tau)
        return {
            "q": s.q,
            "dq": s.dq,
            "tau": tau,
            "f": f,  # after the torque update (module docstring)
            "f_meas": s.f_read,  # the raw reading, before the guard
            "p_WE": st.p_WE,
            "phi": st.phi,
        }

    def check(self, truth: Mapping[str, Any], t: float) -> None:
        phi, f = truth["phi"], truth["f"]
        if phi.shape == (1,):  # M = 1: max |x| is |x[0]| (no reduction)
            phi, f = abs(float(phi[0])), abs(float(f[0]))
        else:
            phi, f = float(np.abs(phi).max()), float(np.abs(f).max())
        if phi > self.max_residual:
            raise NumericalError(
                f"constraint lost: |phi| = {phi:.3g} > {self.max_residual}", time_s=t
            )
        if not f <= self.max_force_N:
            raise NumericalError(
                f"diverged: contact force |f| = {f:.3g} N > {self.max_force_N:g} N "
                f"(q = {np.array2string(truth['q'], precision=4)})",
                time_s=t,
            )

    def fast_samples(self, group, log, guard: ReadingGuard, want_info: bool, T: float):
        """The compiled inner loop for this plant, or None (the loop runs every sample itself):
        a callable ``run(k, k_end, s, m, sig) -> (k', s', m')`` that runs the ordinary samples
        k … k' − 1 (coforce.sim.arm_block). Only for a compiled plant and law of the kind's own
        (a Liu-Arimoto law, not a remote one), an ideal sensor, one integrator step per period,
        no projection, the diagnostics logged, and the :class:`ArmLog`."""
        from coforce.control.liu_arimoto import ExplicitForceController, _LiuArimoto

        law = getattr(group, "law", None)
        plant = self.plant
        if not (
            want_info
            and plant.compiled
            and isinstance(law, _LiuArimoto)
            and type(group).__name__ == "_OneLaw"
            and law.compiled
            and isinstance(log, ArmLog)
            and log.desired is not None
            and self.sensor.ideal
            and not plant.options.project
            and self._steps.of(T)[0] == 1
            and np.isinf(guard.range_N)
        ):
            return None
        from coforce import kernels

        run_samples = kernels.compiled("coforce.sim.arm_block").run_samples
        explicit = isinstance(law, ExplicitForceController)
        h = self._steps.of(T)[1]
        consts = (law._gamma, law._lam)
        gains = (law._Kf_law, law._Ks)
        limits = (np.inf, self.max_residual, self.max_force_N, log.divergence_rad)
        # the law's arm model is the plant's: one pass of the arm's terms serves both
        shared = all(np.array_equal(a, b) for a, b in zip(plant._A, law._A))

        def rows(desired, k, k_end):
            if hasattr(desired, "block"):
                return desired.block(k, k_end, T)
            return Sampled.block(desired, k, k_end, T)  # any object with at(t)

        def run(k, k_end, s, m, sig):
            Q, DQ, DDQ, F = rows(law.desired, k, k_end)
            if log.desired is law.desired:
                QL, DQL, FL = Q, DQ, F
            else:
                QL, DQL, _, FL = rows(log.desired, k, k_end)
            q, dq, tau = s.q.copy(), s.dq.copy(), np.array(s.tau, float)
            dF = m[0].dF.copy() if explicit else np.zeros(plant.surface.m)
            st = np.empty(plant._size)
            k2 = run_samples(
                plant._A,
                plant._S,
                law._A,
                law._S,
                shared,
                k,
                k_end,
                T,
                h,
                *plant._ab,
                plant._method,
                q,
                dq,
                tau,
                *consts,
                dF,
                *gains,
                explicit,
                Q,
                DQ,
                DDQ,
                F,
                QL,
                DQL,
                FL,
                *limits,
                st,
                sig["q"],
                sig["dq"],
                sig["tau"],
                sig["q_d"],
                sig["dq_d"],
                sig["f"],
                sig["f_d"],
                sig["f_meas"],
                sig["p_WE"],
                sig["phi"],
                sig["V"],
                sig["dF"],
            )
            if k2 == k:
                return k, s, m
            guard.good(0, sig["f_meas"][k2 - 1].copy())  # the last reading the guard saw
            mem = [ExplicitMemory(dF=dF)] if explicit else [None]
            return k2, ArmState(q, dq, tau), mem

        return run

    def advance(self, s: ArmState, commands: Sequence[np.ndarray], t: float, T: float) -> ArmState:
        ahead = s.ahead
        if T != self._steps.T:
            ahead = None  # (taken with another step size)
        n_sub, h = self._steps.of(T)
        tau, step = commands[0], self.plant.step
        if ahead is not None and ahead[0] is tau:  # truth took the first step
            if len(ahead) == 2:
                raise ahead[1]
            q, dq = ahead[1], ahead[2]
        else:
            q, dq, _ = step(t, s.q, s.dq, tau, h, start=s.terms)
        for i in range(1, n_sub):
            q, dq, _ = step(t + i * h, q, dq, tau, h)
        return ArmState(q, dq, tau)


class ArmLog:
    """What the single-arm experiment logs beside the plant's truth: the desired trajectory
    (``q_d``/``dq_d``/``f_d``), the law's V and ΔF; the guard's safe value is f_d; stops when
    max |q − q_d| exceeds ``divergence_rad``."""

    units = ARM_UNITS

    def __init__(
        self, desired: DesiredTrajectory | None, *, m: int, n: int, divergence_rad: float = 1.0
    ):
        self.desired, self.divergence_rad = desired, float(divergence_rad)
        self._nan_n, self._nan_m, self._zero_m = np.full(n, np.nan), np.full(m, np.nan), np.zeros(m)
        self._t, self._d = None, None

    def _at(self, t: float):
        if t != self._t:
            self._t, self._d = t, self.desired.at(t)
        return self._d

    def setpoints(self, t: float) -> list[np.ndarray]:
        return [self._at(t).f if self.desired is not None else self._zero_m]

    def row(self, t: float, ys, step: GroupStep, truth: Mapping[str, Any]) -> dict[str, Any]:
        info = step.info
        robots = getattr(info, "robots", None)  # a Bank's info: the law's own, not stacked
        if robots is not None and len(robots) == 1:
            own = robots[0]
            V, dF = own.get("V", np.nan), own.get("dF", self._nan_m)
        else:
            V = info["V"][0] if "V" in info else np.nan
            dF = info["dF"][0] if "dF" in info else self._nan_m
        if self.desired is not None:
            d = self._at(t)
            q_d, dq_d, f_d = d.q, d.dq, d.f
        else:
            q_d = dq_d = self._nan_n
            f_d = self._nan_m
        return {
            "q": truth["q"],
            "dq": truth["dq"],
            "tau": truth["tau"],
            "q_d": q_d,
            "dq_d": dq_d,
            "f": truth["f"],
            "f_d": f_d,
            "f_meas": truth["f_meas"],
            "p_WE": truth["p_WE"],
            "phi": truth["phi"],
            "V": V,
            "dF": dF,
        }

    def check(self, row: Mapping[str, Any], t: float) -> None:
        if self.desired is not None:
            e = float(np.abs(row["q"] - row["q_d"]).max())
            if e > self.divergence_rad:
                raise NumericalError(
                    f"diverged: max |q - q_d| = {e:.3g} rad > {self.divergence_rad} rad", time_s=t
                )


def simulate(
    plant: ConstrainedPlant,
    controller,
    *,
    q0: np.ndarray,
    dq0: np.ndarray,
    duration_s: float,
    desired: DesiredTrajectory | None = None,
    sensor: ForceSensor | None = None,
    tau_init: np.ndarray | None = None,
    divergence_rad: float = 1.0,
    max_residual: float = 1e-3,
    max_force_N: float = 1e4,
    guard: ReadingGuard | None = None,
) -> SimulationResult:
    """Run one arm's closed loop for ``duration_s`` and return the logged trajectory.

    Args:
        plant: the constrained plant (its own model may differ from the controller's).
        controller: a law of the controller contract (coforce.signals.Controller), or a
            group of one (e.g. a remote proxy); its ``V`` (and ``dF``) are logged.
        q0, dq0: initial state (should satisfy φ = 0 and J_φ q̇ = p).
        desired: the desired trajectory, logged as ``q_d``/``dq_d``/``f_d``.
        sensor: force sensor model (ideal if None).
        divergence_rad: stop when max |q − q_d| exceeds this (chosen: 1 rad).
        max_residual: stop when |φ| exceeds this (the constraint is lost).
        max_force_N: stop when the contact force |f| exceeds this (diverged; chosen: 1e4 N,
            far beyond any force an arm of this size can hold).
        guard: checks each force reading before the controller sees it (a default
            :class:`ReadingGuard` if None): a NaN/Inf or saturated reading is replaced by f_d.
    """
    T = controller.period_s
    if desired is not None and desired.duration_s < duration_s - 1e-9:
        raise CoforceError(
            f"the desired trajectory lasts {desired.duration_s} s, shorter than the run ({duration_s} s)"
        )
    _, h = substeps(T, plant.options.dt_s)
    sensor = sensor or ForceSensor(period_s=T)
    guard = guard or ReadingGuard(1, range_N=sensor.range_N, max_bad_s=sensor.max_bad_s)
    arm = SurfaceArm(
        plant,
        sensor,
        q0=q0,
        dq0=dq0,
        tau_init=tau_init,
        max_residual=max_residual,
        max_force_N=max_force_N,
    )
    log = ArmLog(desired, m=plant.surface.m, n=plant.robot.n, divergence_rad=divergence_rad)
    return run_loop(arm, controller, duration_s=duration_s, log=log, guard=guard, attrs={"dt_s": h})
