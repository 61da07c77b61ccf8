"""The plant side of the one stepping loop on a Franka (FR3/Panda) through libfranka
(``pip install '.[franka]'``: pylibfranka, and franky-sim for the simulated robot).

:class:`FrankaPlant` is a :class:`~coforce.sim.loop.Plant` whose ``advance`` is the robot's
1 kHz cycle: ``writeOnce(τ − g(q))`` (the robot adds its own gravity compensation, as a real
Franka does) and ``readOnce()`` (which blocks until the robot's next state). ``observe`` turns
the state into the law's :class:`~coforce.signals.Measurement`: the joint signals, the robot's
clock (``RobotState.time``; a missed cycle shows as a step of more than 1 ms) and the contact
force: the robot's own estimate ``O_F_ext_hat_K`` when it fills it (a real FR3), otherwise a
momentum observer (:mod:`coforce.sim.observer`) on coforce's model (franky-sim leaves it zero).
The controller is the unchanged coforce law.

**Safety** (every cycle, :meth:`FrankaPlant.check`, limits in :class:`FrankaLimits`): the
torque sent (after removing gravity) within the robot's limits, every joint velocity within a
share of its limit, the estimated contact force below a bound, the tool within a distance of the
modelled surface (the constraint is not lost), and no run of missed cycles longer than a budget.
A fault raises :class:`~coforce.errors.NumericalError`, which stops the loop with its diagnosis
(status "aborted"); Ctrl-C/SIGTERM stop it as "interrupted". Either way :meth:`safe_stop` then
sends damping-only torques −D q̇ for ``stop_s`` and ends the torque loop (``motion_finished``):
the robot then holds where it is.

**Timing**, per cycle: the wall-clock period from ``readOnce`` to ``readOnce``, the controller's
compute time (``readOnce`` returned → ``writeOnce`` called), and the robot time (cycles missed).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from coforce.errors import CoforceError, NumericalError
from coforce.models.robot import Robot
from coforce.models.surfaces import Surface
from coforce.signals import GroupStep, Measurement
from coforce.sim.observer import MomentumObserver, constraint_force
from coforce.sim.simulate import ARM_UNITS, ArmLog

__all__ = [
    "FrankaLimits",
    "FrankaOptions",
    "FrankaPlant",
    "FrankaGraspPlant",
    "FrankaLog",
    "RowBatches",
    "TIMING_SIGNALS",
    "FRANKA_UNITS",
    "need_pylibfranka",
    "LATE_PERIOD_MS",
]

#: a cycle whose wall-clock period exceeds this is late (the robot's cycle is 1 ms)
LATE_PERIOD_MS = 1.5

#: the robot's collision reflex thresholds set before torque control (lower = upper): those of
#: libfranka's examples (examples_common.cpp, setDefaultBehavior), chosen: a 10 N contact task
#: stays below them, a collision of the arm's links does not
COLLISION_TORQUE_NM = (20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0)
COLLISION_FORCE_N = (20.0, 20.0, 20.0, 25.0, 25.0, 25.0)

FRANKA_UNITS = {
    **ARM_UNITS,
    "f": "N (server-side truth: the simulator's contact force on the tool sphere, on the normal)",
    "f_meas": "N (the estimate the law used: the robot's O_F_ext_hat_K or the momentum observer)",
    "tau_sent": "N*m (written to the robot: the law's torque minus gravity)",
    "t_robot": "s (RobotState.time minus the run's t = 0)",
    "period_ms": "ms (wall clock, readOnce to readOnce)",
    "compute_us": "us (readOnce returned to the command known: the estimate and the law)",
    "missed": "cycles missed before this sample (robot time step / 1 ms - 1)",
}


def need_pylibfranka():
    try:
        import pylibfranka
    except ImportError:
        raise CoforceError(
            "a Franka run needs pylibfranka (and franky-sim for the simulated robot): "
            "pip install '.[franka]'"
        ) from None
    return pylibfranka


@dataclass(frozen=True)
class FrankaLimits:
    """What :meth:`FrankaPlant.check` stops on (all chosen; the defaults are the FR3's).

    torque_Nm: |τ − g| per joint (the FR3's rated torques, 87 and 12 N·m).
    velocity_fraction: |q̇_i| ≤ this × the URDF's velocity limit.
    force_N: the estimated contact force's magnitude.
    surface_distance_m: |φ| of coforce's model of the surface at the robot's time.
    missed_in_row: the robot time may step by at most this many missed cycles at once.
    """

    torque_Nm: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
    velocity_fraction: float = 0.8
    force_N: float = 60.0
    surface_distance_m: float = 0.01
    missed_in_row: int = 10


@dataclass(frozen=True)
class FrankaOptions:
    """How the plant drives the robot (chosen values, documented in docs/franka.md).

    host: the robot's address (a simulated robot: the loopback address franky-sim bound).
    observer_gain_per_s: K_O of the momentum observer.
    friction_viscous, friction_coulomb: the joint friction model the observer takes out
        (coforce.sim.observer), per joint [N·m·s/rad, N·m]; None: none.
    force_source: "auto" (the robot's estimate if it is not all zero at the start, else the
        observer), "robot" or "observer".
    preload_s: the hold before t = 0 (pressing with f_d(0), the surface still): the observer
        settles and the contact forms.
    preload_kp: joint stiffness of that hold [N·m/rad], per joint.
    stop_s, stop_damping: the safe stop's damping-only torques −D q̇ [N·m·s/rad] and how long.
    start_file: where the simulator writes the robot time of t = 0 (``start.json``); None: t = 0
        is the first state after ``preload_s`` under torque control (a real robot).
    robot_index: which of the simulator's robots this is (its own t = 0 in ``start.json``).
    enforce_realtime: libfranka's ``RealtimeConfig.kEnforce`` (refuse to run without a real-time
        kernel, as on a lab's FR3 workstation) instead of ``kIgnore``.
    """

    host: str = "127.0.0.1"
    observer_gain_per_s: float = 200.0
    friction_viscous: tuple[float, ...] | None = None
    friction_coulomb: tuple[float, ...] | None = None
    force_source: str = "auto"
    preload_s: float = 0.5
    preload_kp: tuple[float, ...] = (300.0, 300.0, 300.0, 300.0, 50.0, 50.0, 50.0)
    stop_s: float = 0.3
    stop_damping: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0)
    start_file: str | None = None
    limits: FrankaLimits = field(default_factory=FrankaLimits)
    enforce_realtime: bool = False
    robot_index: int = 0


def _t0(start: dict, robot: int) -> int:
    """The robot time of t = 0 on this robot's own clock (start.json; each robot's clock counts
    from its own connection)."""
    per_robot = start.get("t0_ms_robots")
    return int(per_robot[robot] if per_robot is not None else start["t0_ms"])


@dataclass(slots=True)
class FrankaState:
    """The last robot state and what the plant keeps between the loop's calls."""

    rs: Any  # pylibfranka.RobotState
    q: np.ndarray
    dq: np.ndarray
    time_ms: int
    read_at: float  # perf_counter when readOnce returned
    period_ms: float = float("nan")
    missed: int = 0
    compute_us: float = float("nan")
    f_est: np.ndarray | None = None
    phi: np.ndarray | None = None
    p_WE: np.ndarray | None = None
    J_phi: np.ndarray | None = None
    g: np.ndarray | None = None


class FrankaPlant:
    """One Franka under torque control (module docstring).

    Args:
        robot: coforce's model of the arm (the law's own; fingers locked).
        surface: coforce's model of the surface (J_φ for the force estimate, φ for the check).
        options: :class:`FrankaOptions`.
        q_hold, f_hold: the posture and contact force of the preload hold.
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        options: FrankaOptions,
        *,
        q_hold: np.ndarray,
        f_hold: np.ndarray,
    ):
        self.robot, self.surface, self.options = robot, surface, options
        self.q_hold, self.f_hold = np.asarray(q_hold, float), np.asarray(f_hold, float)
        self._data = robot.new_data()
        self.observer = MomentumObserver(
            robot,
            options.observer_gain_per_s,
            viscous=options.friction_viscous,
            coulomb=options.friction_coulomb,
        )
        self.vmax = options.limits.velocity_fraction * np.asarray(robot.model.velocityLimit)
        self.tmax = np.asarray(options.limits.torque_Nm, float)
        self.D = np.asarray(options.stop_damping, float)
        self._fr = None
        self._ctrl = None
        self._model = None  # the robot's own model (libfranka), for its gravity
        self._state: FrankaState | None = None
        self.t0_ms: int | None = None
        self.source = options.force_source
        self.summary: dict[str, Any] = {}

    # -------------------------------------------------------------------- the robot's cycle
    def _read(self) -> FrankaState:
        rs, _ = self._ctrl.readOnce()
        now = time.perf_counter()
        q, dq = np.array(rs.q), np.array(rs.dq)
        ms = int(round(rs.time.to_sec() * 1000))
        s = FrankaState(rs, q, dq, ms, now)
        prev = self._state
        if prev is not None:
            s.period_ms = (now - prev.read_at) * 1e3
            s.missed = max(0, ms - prev.time_ms - 1)
        self._state = s
        return s

    def _gravity(self, s: FrankaState) -> np.ndarray:
        """What the robot adds: its own model's gravity when it has one, else coforce's (the
        loop's cycles get it from :meth:`_terms`; this serves the safe stop)."""
        if self._model is not None:
            return np.array(self._model.gravity(s.rs))
        return pin.computeGeneralizedGravity(self.robot.model, self._data, s.q).copy()

    def _write(self, tau_total: np.ndarray, s: FrankaState, *, finished: bool = False) -> None:
        fr = self._fr
        cmd = fr.Torques((tau_total - s.g).tolist())
        if finished:
            cmd.motion_finished = True
        self._ctrl.writeOnce(cmd)

    def _terms(self, s: FrankaState, t: float) -> None:
        """g, J_φ, φ, the tool point and the force estimate at this state: one Pinocchio pass
        (kinematics, H, C, G) serves the surface, the gravity and the observer."""
        rt = self.robot.terms(self._data, s.q, s.dq)
        s.g = np.array(self._model.gravity(s.rs)) if self._model is not None else rt.G.copy()
        phi, grad, _, _, _ = self.surface.evaluate(rt.p_WE, rt.J_v @ s.dq, t)  # grad: ∂φ/∂x
        s.J_phi, s.phi, s.p_WE = grad @ rt.J_v, phi, rt.p_WE  # (A2) J_φ = ∂φ/∂x J_v
        if self.source == "robot":
            # the external force on the robot (base frame) on the normal: F = ∇φ f, so
            # f = ∇φ·F / |∇φ|², as J_φᵀ f = J_vᵀ ∇φ f (A4)
            F = np.asarray(s.rs.O_F_ext_hat_K[:3], float)
            s.f_est = grad @ F / np.sum(grad * grad, axis=1)
        else:
            s.f_est = constraint_force(s.J_phi, self.observer.residual(s.q, s.dq, rt))

    def _integrate(self, tau: np.ndarray, dt: float) -> None:
        """The observer's integral over the interval τ was held (only when it is the source)."""
        if self.source == "observer":
            self.observer.integrate(tau, dt)

    # ------------------------------------------------------------------ start and stop
    def start(self, *, connect: Callable[[str], Any] | None = None) -> None:
        """Connect, start torque control and hold pressing (``preload_s``) until t = 0."""
        fr = self._fr = need_pylibfranka()
        o = self.options
        rt = fr.RealtimeConfig.kEnforce if o.enforce_realtime else fr.RealtimeConfig.kIgnore
        robot = connect(o.host) if connect else fr.Robot(o.host, rt)
        self._robot = robot  # kept: the control handle needs its robot alive
        robot.set_collision_behavior(
            list(COLLISION_TORQUE_NM),
            list(COLLISION_TORQUE_NM),
            list(COLLISION_FORCE_N),
            list(COLLISION_FORCE_N),
        )
        try:
            model = robot.load_model()
            s0 = robot.read_once()
            if np.any(np.array(model.gravity(s0)) != 0.0):
                self._model = model  # a real robot's model library
        except Exception:  # noqa: BLE001 - no model library: coforce's gravity
            self._model = None
        self.summary["gravity_model"] = "libfranka" if self._model is not None else "coforce"
        self.summary["host"] = o.host
        self._ctrl = robot.start_torque_control()
        s = self._read()
        if self.source == "auto":
            F = np.array(s.rs.O_F_ext_hat_K)
            self.source = "robot" if np.any(F != 0.0) else "observer"
        self.summary["force_source"] = self.source
        start_file = Path(o.start_file) if o.start_file else None
        t0 = None if start_file else s.time_ms + int(round(o.preload_s * 1000))
        kp = np.asarray(o.preload_kp, float)
        self.observer.reset(s.q, s.dq)
        while True:
            if t0 is None and start_file.is_file():
                t0 = _t0(json.loads(start_file.read_text()), o.robot_index)
            self._terms(s, 0.0)
            if t0 is not None and s.time_ms >= t0:
                break
            tau = s.g - s.J_phi.T @ self.f_hold + kp * (self.q_hold - s.q) - self.D * s.dq
            self._write(tau, s)
            self._integrate(tau, 1e-3)
            s = self._read()
            if t0 is None and s.time_ms > 60_000:
                raise NumericalError("the simulator never said when t = 0 is (start.json)")
        self.t0_ms = t0
        self.summary["t0_ms"] = t0

    def safe_stop(self) -> None:
        """Damping-only torques −D q̇ for ``stop_s`` (the robot adds gravity), then
        ``motion_finished``. Safe to call more than once, and after a failed start."""
        if self._ctrl is None:
            return
        try:
            n = max(1, int(round(self.options.stop_s * 1000)))
            s = self._state if self._state is not None else self._read()
            for _ in range(n):
                s.g = self._gravity(s)
                self._write(s.g - self.D * s.dq, s)
                s = self._read()
            s.g = self._gravity(s)
            self._write(s.g, s, finished=True)
            self.summary["safe_stop"] = "damping, then motion finished"
        finally:
            self._ctrl = None

    # ----------------------------------------------------------------- the Plant protocol
    def initial_state(self) -> FrankaState:
        if self._state is None:
            raise CoforceError("FrankaPlant.start() must run before the loop")
        return self._state

    def _t(self, s: FrankaState) -> float:
        return (s.time_ms - self.t0_ms) * 1e-3

    def observe(self, s: FrankaState, t: float) -> list[Measurement]:
        tr = self._t(s)
        self._terms(s, tr)
        return [Measurement(t=tr, q=s.q, dq=s.dq, f=s.f_est)]

    def truth(self, s: FrankaState, t: float, commands: Sequence[np.ndarray]) -> dict[str, Any]:
        tau = commands[0]
        s.compute_us = (time.perf_counter() - s.read_at) * 1e6  # the estimate and the law
        return {
            "q": s.q,
            "dq": s.dq,
            "tau": tau,
            "tau_sent": tau - s.g,
            "f": np.full(len(s.f_est), np.nan),  # the server's, merged after the run
            "f_meas": s.f_est,
            "p_WE": s.p_WE,
            "phi": s.phi,
            "t_robot": self._t(s),
            "period_ms": s.period_ms,
            "missed": float(s.missed),
            "compute_us": s.compute_us,
        }

    def check(self, truth: Mapping[str, Any], t: float) -> None:
        L = self.options.limits
        tr = truth["t_robot"]
        if truth["missed"] > L.missed_in_row:
            raise NumericalError(
                f"missed cycles: the robot's clock stepped {int(truth['missed']) + 1} ms at once "
                f"(at most {L.missed_in_row + 1} allowed)",
                time_s=tr,
            )
        sent = truth["tau_sent"]
        over = np.abs(sent) > self.tmax
        if over.any():
            i = int(np.argmax(np.abs(sent) / self.tmax))
            raise NumericalError(
                f"torque limit: joint {i + 1} would get {sent[i]:.4g} N*m beyond gravity "
                f"(limit {self.tmax[i]:g} N*m)",
                time_s=tr,
            )
        v = np.abs(truth["dq"]) > self.vmax
        if v.any():
            i = int(np.argmax(np.abs(truth["dq"]) / self.vmax))
            raise NumericalError(
                f"joint velocity limit: joint {i + 1} at {truth['dq'][i]:.4g} rad/s "
                f"(limit {self.vmax[i]:.4g} rad/s, {L.velocity_fraction:g} of the URDF's)",
                time_s=tr,
            )
        f = float(np.max(np.abs(truth["f_meas"])))
        if not f <= L.force_N:
            raise NumericalError(
                f"contact force limit: the estimate is {f:.4g} N (limit {L.force_N:g} N)",
                time_s=tr,
            )
        d = float(np.max(np.abs(truth["phi"])))
        if not d <= L.surface_distance_m:
            raise NumericalError(
                f"constraint lost: the tool is {d:.3g} m from the modelled surface "
                f"(limit {L.surface_distance_m:g} m)",
                time_s=tr,
            )

    def advance(
        self, s: FrankaState, commands: Sequence[np.ndarray], t: float, T: float
    ) -> FrankaState:
        tau = commands[0]
        self._write(tau, s)
        s_new = self._read()
        # the robot held τ until this state, missed cycles included
        self._integrate(tau, 1e-3 * (1 + s_new.missed))
        return s_new


#: what the plant adds to every logged row: the torque sent and the robot's timing
TIMING_SIGNALS = ("tau_sent", "t_robot", "period_ms", "missed", "compute_us")


class RowBatches:
    """A controller process's logged rows, sent every ``batch`` rows to ``send`` as one array per
    signal (another process keeps them: a killed controller loses at most one batch)."""

    def __init__(self, send, batch: int = 50):
        self.send, self.batch, self._rows = send, int(batch), []

    def add(self, row: dict) -> None:
        self._rows.append(row)
        if len(self._rows) >= self.batch:
            self.flush()

    def flush(self) -> None:
        """Send the rows kept since the last flush, stacked: one array per signal (pickling 20
        arrays costs a tenth of pickling 50 dicts of small arrays, and the loop waits for it)."""
        if self._rows:
            rows, self._rows = self._rows, []
            self.send({k: np.array([r[k] for r in rows], float) for k in rows[0]})


class FrankaLog(ArmLog):
    """The single-arm log (:class:`~coforce.sim.simulate.ArmLog`) plus the robot's timing and
    the torque sent; every ``batch`` rows go to ``send`` as one array per signal (another
    process keeps them: a killed controller loses at most one batch)."""

    units = FRANKA_UNITS

    def __init__(self, desired, *, m: int, n: int, divergence_rad: float, send, batch: int = 50):
        super().__init__(desired, m=m, n=n, divergence_rad=divergence_rad)
        self._batches = RowBatches(send, batch)

    def row(self, t: float, ys, step: GroupStep, truth: Mapping[str, Any]) -> dict[str, Any]:
        out = super().row(t, ys, step, truth)
        for k in TIMING_SIGNALS:
            out[k] = truth[k]
        self._batches.add(out)
        return out

    def flush(self) -> None:
        self._batches.flush()


class FrankaGraspPlant(FrankaPlant):
    """A Franka holding a load at its tool point (the rigid-grasp experiment): the contact force
    is the force the arm exerts on the load, base axes, f̂ = −(J_v J_vᵀ)⁻¹ J_v r from the momentum
    observer (J_v: the tool point's translational Jacobian; a point grasp passes no torque), or
    the negated force of the robot's own O_F_ext_hat_K. There is no surface: φ is 0 and the
    preload holds the start posture pushing with ``f_hold`` (give −f_des: the base class presses
    with −J_φᵀ f_hold)."""

    def __init__(self, robot: Robot, options: FrankaOptions, *, q_hold, f_hold):
        super().__init__(robot, None, options, q_hold=q_hold, f_hold=f_hold)

    def _terms(self, s: FrankaState, t: float) -> None:
        rt = self.robot.terms(self._data, s.q, s.dq)
        s.g = np.array(self._model.gravity(s.rs)) if self._model is not None else rt.G.copy()
        Jv = rt.J_v
        s.J_phi, s.phi, s.p_WE = Jv, np.zeros(1), rt.p_WE
        if self.source == "robot":
            s.f_est = -np.asarray(s.rs.O_F_ext_hat_K[:3], float)
        else:  # the force on the load: −(J_v J_vᵀ)⁻¹ J_v r (class docstring)
            s.f_est = -np.linalg.solve(Jv @ Jv.T, Jv @ self.observer.residual(s.q, s.dq, rt))
