"""The closed loop: sampled controller (ZOH) + constrained plant + sensor.

Timing of one control sample k (t_k = k·period):

1. The force sensor reads the contact force at t_k under the torque held *so far*
   (τ_{k−1}): a causal reading, taken **before** the torque update of the sample.
2. The controller computes τ_k from (t_k, q, q̇, f_meas) and its memory.
3. The logged true force ``f`` is the multiplier at t_k under τ_k, **after** the update:
   the force that acts at the start of [t_k, t_{k+1}). The logged ``f_meas`` is step 1's.
4. The plant integrates [t_k, t_{k+1}) with τ_k held, in ``period/dt`` steps.

Before t = 0 the held torque is ``tau_init``. The scenarios choose G(q₀) − J_φᵀ f_d(0), the
torque that would hold the arm at rest pressing with f_d; on the *moving* plane, with the
initial velocity and joint error, the force it produces at t = 0 differs (7.95 N instead of
10 N in the paper scenario), which is the first sensor reading.

Numerical trouble (NaN/Inf, singular constraint, divergence) stops the loop with a
diagnosis; the samples up to that point are kept (status "aborted"). Ctrl-C keeps them too
(status "interrupted").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from coforce.errors import CoforceError, NumericalError
from coforce.results.trajectory import Trajectory
from coforce.signals import Measurement
from coforce.sim import progress as _progress
from coforce.sim.guards import ReadingGuard
from coforce.sim.plant import ConstrainedPlant
from coforce.sim.sensors import ForceSensor
from coforce.trajectories.joint import DesiredTrajectory

__all__ = ["simulate", "SimulationResult", "call_controller", "step_controllers"]


def call_controller(c, t: float, y: Measurement, m):
    """(Command, memory, info) from either controller interface (``step`` or ``__call__``)."""
    if hasattr(c, "step"):  # today's laws: the diagnostics every sample, as the old loop had them
        return c.step(t, y, m, want_info=True)
    cmd, m = c(t, y, m)
    return cmd, m, {}


def step_controllers(controllers, t: float, meas: list, mems: list):
    """What the multi-robot loops call once per sample: each controller's own step on its own
    Measurement, in turn; a distributed group (coforce.runtime.link.RemoteGroup) does the same
    in one exchange over the network. Returns (commands, memories, infos)."""
    if hasattr(controllers, "step_all"):
        return controllers.step_all(t, meas, mems)
    cmds, new, infos = [], [], []
    for c, y, m in zip(controllers, meas, mems):
        cmd, m2, info = call_controller(c, t, y, m)
        cmds.append(cmd)
        new.append(m2)
        infos.append(info)
    return cmds, new, infos


@dataclass
class SimulationResult:
    trajectory: Trajectory
    status: str  # "complete" | "aborted" | "interrupted"
    diagnosis: str | None
    wall_time_s: float
    #: what the guards saw (coforce.sim.guards.ReadingGuard.summary): bad readings per robot, events
    guards: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status == "complete"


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
    """Run the closed loop for ``duration_s`` and return the logged trajectory.

    Args:
        plant: the constrained plant (its own model may differ from the controller's).
        controller: any object of the controller contract; if it has ``step`` returning
            ``(command, memory, info)`` the info's ``V`` (and ``dF``) are logged.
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
    n_sub = int(round(T / plant.options.dt_s))
    if n_sub < 1 or abs(n_sub * plant.options.dt_s - T) > 1e-12 * max(1.0, T):
        raise CoforceError(
            f"integrator step {plant.options.dt_s} s must divide the control period {T} s"
        )
    h = T / n_sub
    K = int(round(duration_s / T)) + 1
    N, Mc = plant.robot.n, plant.surface.m
    sensor = sensor or ForceSensor(period_s=T)
    sensor.reset()
    guard = guard or ReadingGuard(1, range_N=sensor.range_N, max_bad_s=sensor.max_bad_s)
    desired_at = desired.at if desired is not None else None

    sig = {
        "q": np.full((K, N), np.nan),
        "dq": np.full((K, N), np.nan),
        "tau": np.full((K, N), np.nan),
        "q_d": np.full((K, N), np.nan),
        "dq_d": np.full((K, N), np.nan),
        "f": np.full((K, Mc), np.nan),
        "f_d": np.full((K, Mc), np.nan),
        "f_meas": np.full((K, Mc), np.nan),
        "p_WE": np.full((K, 3), np.nan),
        "phi": np.full((K, Mc), np.nan),
        "V": np.full(K, np.nan),
        "dF": np.full((K, Mc), np.nan),
    }
    units = {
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
    t_axis = np.arange(K) * T
    has_step = hasattr(controller, "step")
    mem = controller.initial_memory()
    q, dq = np.array(q0, float), np.array(dq0, float)
    if tau_init is None:
        tau_init = np.zeros(N)
    tau_held = np.asarray(tau_init, float)
    status, diagnosis, k_done = "complete", None, K
    t_wall = time.perf_counter()
    k, logged = 0, 0
    try:
        for k in _progress.samples(K):
            t = k * T
            st = plant.prepare(t, q, dq)  # τ-independent KKT terms at t_k, shared below
            f_before = plant.solve(st, tau_held)[1]
            f_read = sensor.measure(f_before)
            if desired_at is not None:
                d = desired_at(t)
            f_use = guard.check(
                t, f_read, d.f if desired_at is not None else np.zeros(Mc)
            )  # NaN/saturated → f_d
            y = Measurement(t=t, q=q.copy(), dq=dq.copy(), f=f_use)
            if has_step:
                cmd, mem, info = controller.step(t, y, mem, want_info=True)
            else:
                (cmd, mem), info = controller(t, y, mem), {}
            tau = np.asarray(cmd.tau, float)
            if not np.all(np.isfinite(tau)):
                raise NumericalError("the controller returned a NaN/Inf torque", time_s=t)
            # log the state at t_k
            sig["q"][k], sig["dq"][k], sig["tau"][k], sig["f_meas"][k] = (
                q,
                dq,
                tau,
                f_read,
            )  # the raw reading
            if desired_at is not None:
                sig["q_d"][k], sig["dq_d"][k], sig["f_d"][k] = d.q, d.dq, d.f
            if "V" in info:
                sig["V"][k] = info["V"]
            if "dF" in info:
                sig["dF"][k] = info["dF"]
            phi = st.phi
            sig["phi"][k], sig["p_WE"][k] = phi, st.p_WE
            if float(np.max(np.abs(phi))) > max_residual:
                raise NumericalError(
                    f"constraint lost: |phi| = {np.max(np.abs(phi)):.3g} > {max_residual}", time_s=t
                )
            if desired_at is not None and float(np.max(np.abs(q - sig["q_d"][k]))) > divergence_rad:
                raise NumericalError(
                    f"diverged: max |q - q_d| = {np.max(np.abs(q - sig['q_d'][k])):.3g} rad > {divergence_rad} rad",
                    time_s=t,
                )
            sig["f"][k] = f_after = plant.solve(st, tau)[
                1
            ]  # force after the torque update (module docstring)
            logged = k + 1  # sample k is complete: it is kept whatever happens next
            if not float(np.max(np.abs(f_after))) <= max_force_N:
                raise NumericalError(
                    f"diverged: contact force |f| = {np.max(np.abs(f_after)):.3g} N > {max_force_N:g} N "
                    f"(q = {np.array2string(q, precision=4)})",
                    time_s=t,
                )
            if k == K - 1:
                break
            q, dq, _ = plant.step(t, q, dq, tau, h, start=st)
            for i in range(1, n_sub):
                q, dq, _ = plant.step(t + i * h, q, dq, tau, h)
            tau_held = tau
    except CoforceError as exc:
        status, diagnosis, k_done = "aborted", str(exc), logged
    except KeyboardInterrupt:
        status, diagnosis, k_done = "interrupted", "interrupted by the user (Ctrl-C)", logged
    wall = time.perf_counter() - t_wall
    traj = Trajectory(t_axis, sig, units, {"period_s": T, "dt_s": h})
    if k_done < K:
        traj = traj.truncated(k_done)
    return SimulationResult(
        trajectory=traj,
        status=status,
        diagnosis=diagnosis,
        wall_time_s=wall,
        guards=guard.summary(),
    )
