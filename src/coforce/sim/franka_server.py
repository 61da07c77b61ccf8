"""The robot side of a Franka run: franky-sim (a simulator that speaks the libfranka network
protocol, MuJoCo inside) in a process of its own, its scene built from the scenario, recording
the server-side truth (``pip install '.[franka]'``).

``python -m coforce.sim.franka_server FILE`` (FILE: the JSON written by :func:`spec_json`
for the run) builds the scene, binds each robot's libfranka
server (TCP/UDP 1337, gripper 1338) on its own loopback address (the first free of 127.0.0.1,
127.0.0.2, …: two runs at once get their own),
writes ``ready.json`` (the addresses, its process id) and serves until SIGTERM; then it writes
``truth.npz`` and exits 0. Ctrl-C (SIGINT, which a terminal sends to the whole process group)
is ignored: the controllers stop the robots first, and the run ends the server.

**The scene.** Each FR3 of franky-sim (its MJCF: hand and fingers, joint damping, armature and
dry friction of MuJoCo Menagerie) gets a sphere of radius r at its tool point (the hand's TCP),
and the surface is a plate placed r below coforce's surface, so that the sphere's centre is on
the surface when they touch (as coforce's own MuJoCo plant does, coforce.sim.mujoco_plant). The
plate turns on a hinge whose angle and rate are *driven* to α(t) before every step: MuJoCo then
knows the plate's velocity, which a teleported mocap body would not give it (the contact's damper
would see the whole tool velocity as penetration rate). Only the spheres and the plate collide
with each other (contype/conaffinity 2); frictionless (condim 1).

**A held box** (instead of a plate): a free body held at each robot's grasp point by a MuJoCo
``connect`` constraint, switched on once the robots are at their start posture (franky-sim's
warm-up runs every active constraint from qpos0); its damping is coforce's (linear, angular).

**The surface's clock.** The plate is held at its pose of t = 0 until every robot is under
torque control; then t = 0 is set ``preload_s`` later, as a robot time (libfranka's
``RobotState.time``: the state message count in ms), and written to ``start.json`` for the
controllers: ``t0_ms`` on robot 1's clock and ``t0_ms_robots``, the same instant on each
robot's own clock (each counts from its own connection).

**The cell stops with its robots.** Once a robot leaves torque control or is stopped by the
watchdog, the plate stops where it is (a lab's emergency stop halts the whole cell).

**The watchdog** (the simulator's stand-in for a real robot's communication reflex): a robot
under torque control that receives no command for ``watchdog_ms`` is stopped by the server with
damping-only torques −D q̇ (the robot still adds its gravity) and then held where it is. A real
FR3 stops itself on missing commands (libfranka's communication_constraints_violation).

**The truth** (``truth.npz``), one row per simulator step: each robot's time [ms] (its state
message count: the state sent after the step carries it), the surface's
time and angle, per robot the contact force on its sphere along the surface normal [N] (MuJoCo's
contact solver, ``mj_contactForce``), the sphere's centre [m], q, q̇, the applied torque, whether
the watchdog had stopped it and whether it was under torque control; with a box, its pose and,
per grasp, the force on the box (MuJoCo's constraint force), the grasp point on the hand and the
grasp's gap. (A client whose connection
closes, e.g. a killed controller process, is dropped by franky-sim, which then holds the robot
where it is, as a real robot stops on a lost connection; the watchdog is for a client that is
connected but silent.)
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["main", "serve", "SPEC_KEYS", "spec_json", "SURFACES"]

#: the fields of the server's spec (coforce.sim.franka.ServerSpec writes them)
SPEC_KEYS = (
    "robots",  # [{"q0": 7 floats, "position": 3 floats, "yaw": rad (optional)}]
    "box",  # optional: {"mass_kg", "inertia_kgm2" (3), "centre_m" (3), "size_m" (3), "grasp_m", "damping" (2)}
    "surface",  # a coforce TiltingPlane (its fields in the JSON), or None
    "sphere_radius_m",
    "solref",
    "preload_s",
    "watchdog_ms",
    "stop_damping",  # D [N·m·s/rad], 7 floats
    "folder",  # where ready.json, start.json, truth.npz go
    "hosts",  # loopback addresses to try, in order (None: 127.0.0.1, 127.0.0.2, … up to 127.255.255.254)
    "realtime",  # pace at 1 kHz (True) or run as fast as possible
)


#: the surfaces franky-sim's scene can drive (a hinged plate), by type name
SURFACES = ("tilting_plane",)


def spec_json(spec: dict) -> str:
    """The spec as JSON (data only: the surface by its type and fields)."""
    import dataclasses

    from coforce.models.surfaces import TiltingPlane

    surface = spec.get("surface")
    if surface is not None:
        if not isinstance(surface, TiltingPlane):
            raise TypeError(f"franky-sim drives a tilting plate only, got {type(surface).__name__}")
        surface = {"type": "tilting_plane", **dataclasses.asdict(surface)}
    return json.dumps({**spec, "surface": surface})


def _spec_from_json(text: str) -> dict:
    from coforce.models.surfaces import TiltingPlane

    spec = json.loads(text)
    s = spec.get("surface")
    if s is not None:
        kind = s.pop("type")
        if kind not in SURFACES:
            raise ValueError(f"unknown surface type {kind!r} (known: {', '.join(SURFACES)})")
        spec["surface"] = TiltingPlane(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in s.items()}
        )
    return spec


def _write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


def _add_scene(sim, spec: dict) -> None:
    """The tool spheres and the driven plate (module docstring), as MJCF before the start."""
    r = float(spec["sphere_radius_m"])
    solref = " ".join(f"{x:.17g}" for x in spec["solref"])
    for i, _ in enumerate(spec["robots"]):
        hand = next(
            (b for b in sim.worldbody.iter("body") if b.get("name") == f"robot{i}_hand"), None
        )
        if hand is None:
            raise RuntimeError(f"franky-sim's scene has no body robot{i}_hand")
        # the TCP: 0.1034 m along the hand's z (franka_description's fr3_hand_tcp)
        ET.SubElement(
            hand,
            "geom",
            name=f"robot{i}_tip",
            type="sphere",
            size=f"{r:.17g}",
            pos="0 0 0.1034",
            contype="2",
            conaffinity="2",
            condim="1",
            solref=solref,
            mass="0",
            rgba="0.9 0.3 0.1 1",
        )
    bases = [b for b in sim.worldbody.findall("body") if b.get("name", "").endswith("_base")]
    for i, rb in enumerate(spec["robots"]):
        yaw = float(rb.get("yaw", 0.0))
        if yaw:
            bases[i].set("quat", _v([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))
    box = spec.get("box")
    if box is not None:  # a free box held by every robot at its grasp point (_attach_box)
        body = ET.SubElement(sim.worldbody, "body", name="box", pos=_v(box["centre_m"]))
        ET.SubElement(body, "freejoint", name="box_free")
        ET.SubElement(
            body,
            "inertial",
            pos="0 0 0",
            mass=f"{box['mass_kg']:.17g}",
            diaginertia=_v(box["inertia_kgm2"]),
        )
        ET.SubElement(
            body,
            "geom",
            type="box",
            size=_v(0.5 * np.asarray(box["size_m"])),
            contype="0",
            conaffinity="0",
            mass="0",
            rgba="0.8 0.6 0.3 1",
        )
        eq = sim.scene.find("equality")
        for i, _ in enumerate(spec["robots"]):
            # inactive until the start posture is set (_attach_box): franky-sim's warm-up runs
            # every active equality, and one computed at qpos0 (all zeros) pulls the arms
            ET.SubElement(
                eq,
                "connect",
                name=f"grasp{i}",
                body1=f"robot{i}_hand",
                body2="box",
                anchor=f"0 0 {float(box['grasp_m']):.17g}",
                active="false",
            )
    surface = spec["surface"]
    if surface is None:
        return
    n0, b0 = np.asarray(surface.n0, float), np.asarray(surface.b0, float)
    axis = np.cross(n0, b0)  # n(α) = cos α n0 + sin α b0: n0 turned by α about n0 × b0
    body = ET.SubElement(
        sim.worldbody, "body", name="plate", pos=" ".join(f"{x:.17g}" for x in surface.center)
    )
    ET.SubElement(body, "joint", name="plate_alpha", type="hinge", axis=_v(axis))
    ET.SubElement(body, "inertial", pos="0 0 0", mass="1000", diaginertia="1000 1000 1000")
    from coforce.sim.mujoco_plant import _quat, z_to

    quat = _quat(z_to(n0))  # the box's z on the plate's normal
    ET.SubElement(
        body,
        "geom",
        name="plate",
        type="box",
        size="0.3 0.3 0.01",
        pos=_v(-(r + 0.01) * n0),
        quat=quat,
        contype="2",
        conaffinity="2",
        condim="1",
        solref=solref,
        mass="0",
        rgba="0.6 0.7 0.8 1",
    )


def _attach_box(sim, spec: dict) -> None:
    """After the start: each robot's grasp point, where it is now, becomes the box's point of
    its grasp (the connect's second anchor), and the grasps are switched on."""
    import mujoco

    box = spec.get("box")
    if box is None:
        return
    m, d = sim.model, sim.data
    j = m.joint("box_free")
    # franky-sim's warm-up let the free box fall: back to its pose, at rest
    d.qpos[j.qposadr[0] : j.qposadr[0] + 7] = [*box["centre_m"], 1.0, 0.0, 0.0, 0.0]
    d.qvel[j.dofadr[0] : j.dofadr[0] + 6] = 0.0
    mujoco.mj_forward(m, d)
    b = m.body("box").id
    R_b, p_b = d.xmat[b].reshape(3, 3), d.xpos[b]
    for i, _ in enumerate(spec["robots"]):
        h = m.body(f"robot{i}_hand").id
        p = d.xpos[h] + d.xmat[h].reshape(3, 3) @ np.array([0.0, 0.0, float(box["grasp_m"])])
        e = m.equality(f"grasp{i}").id
        m.eq_data[e, 3:6] = R_b.T @ (p - p_b)
        d.eq_active[e] = 1
    mujoco.mj_forward(m, d)


def _grasps(model, data, grasp_ids: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each grasp's force on the box (3,), world axes, from MuJoCo's solver, the grasp point on
    the hand (world) and the gap between it and the box's point (the connect's violation). A
    connect's three rows of ``efc_force`` are the force on body1 (the hand) along the world
    axes, so the box gets their negative, and its ``efc_pos`` rows are the anchors' separation.
    Checked by hand: two FR3s holding the 1 kg box give a sum of (0, 0.14, 9.84) N against
    m g = 9.81 N."""
    import mujoco

    n = len(grasp_ids)
    force, point, gap = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan)
    nefc = data.nefc
    equality = data.efc_type[:nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    for k, e in enumerate(grasp_ids):
        h = model.eq_obj1id[e]
        point[k] = data.xpos[h] + data.xmat[h].reshape(3, 3) @ model.eq_data[e, 0:3]
        mine = np.flatnonzero(equality & (data.efc_id[:nefc] == e))
        if len(mine) == 3:
            force[k] = -data.efc_force[mine]
            gap[k] = float(np.linalg.norm(data.efc_pos[mine]))
    return force, point, gap


def _v(x) -> str:
    return " ".join(f"{float(a):.17g}" for a in np.ravel(x))


class _Truth:
    """The rows the server records (module docstring), as lists until written."""

    def __init__(self):
        self.cols: dict[str, list] = {
            k: []
            for k in (
                "time_ms",
                "surface_t",
                "alpha",
                "f_normal",
                "tip",
                "q",
                "dq",
                "tau",
                "stopped",
                "torque_mode",
                "box_p",
                "box_quat",
                "grasp_force",
                "grasp_p",
                "grasp_gap",
            )
        }

    def write(self, path: Path) -> None:
        arrays = {k: np.asarray(v) for k, v in self.cols.items()}
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)


def serve(spec: dict) -> int:
    """Build the scene, serve until SIGTERM, write the truth (module docstring)."""
    import mujoco
    from franky_sim import LocalHostnames, SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    folder = Path(spec["folder"])
    stop = {"now": False}

    def on_term(signum, frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    sim = MujocoSimulator()
    sim.init()
    for rb in spec["robots"]:
        sim.add_robot(initial_q=tuple(rb["q0"]), position=tuple(rb["position"]))
    _add_scene(sim, spec)
    if spec.get("hosts"):
        server = SimulationServer(sim, hostname_candidates=list(spec["hosts"]))
    else:  # the first free loopback addresses: two runs at once get their own
        server = SimulationServer(sim, hostname_candidates=LocalHostnames())
    server.init()
    _attach_box(sim, spec)
    model, data = sim.model, sim.data
    if spec.get("box") is not None:  # the box's own damping (linear, angular), as coforce's
        adr = model.joint("box_free").dofadr[0]
        lin, ang = spec["box"].get("damping", (0.0, 0.0))
        model.dof_damping[adr : adr + 3] = lin
        model.dof_damping[adr + 3 : adr + 6] = ang
    box_id = model.body("box").id if spec.get("box") is not None else None
    grasp_ids = (
        [model.equality(f"grasp{i}").id for i in range(len(spec["robots"]))]
        if box_id is not None
        else []
    )
    surface = spec["surface"]
    robots, servers = sim.robots, server.robot_servers
    n = len(robots)
    tips = [model.geom(f"robot{i}_tip").id for i in range(n)]
    if surface is not None:
        ja, va = model.joint("plate_alpha").qposadr[0], model.joint("plate_alpha").dofadr[0]
        plate = model.geom("plate").id
    h = float(model.opt.timestep)
    D = np.asarray(spec["stop_damping"], float)
    watchdog = max(1, int(round(float(spec["watchdog_ms"]))))
    preload_ms = int(round(1000 * float(spec["preload_s"])))
    truth = _Truth()
    last_cmd = [None] * n  # the tick of each robot's last command under torque control
    stopped = [False] * n
    t0_ms = None  # the robot time of the surface's t = 0
    tick = 0
    f6 = np.zeros(6)

    def message_id(rs) -> int:
        return int(rs._FrankaServer__message_id)

    def torque_mode(rs) -> bool:
        return rs._FrankaRobotServer__control_mode.value == "torque"

    frozen = {"t": None}  # the surface's time when the experiment stopped (module docstring)
    last = {"t": 0.0}  # the surface's time at the last step (a dropped client resets its clock)

    def surface_time(now_ms: int) -> float:
        if frozen["t"] is not None:
            return frozen["t"]
        last["t"] = 0.0 if t0_ms is None else max(0.0, (now_ms - t0_ms) * 1e-3)
        return last["t"]

    def drive_plate(sim_) -> None:  # before each step: α(t) and the rate that lands on α(t+h)
        if surface is None:
            return
        ts = surface_time(message_id(servers[0]))
        a = surface.alpha(ts)[0]
        data.qpos[ja] = a
        moving = t0_ms is not None and frozen["t"] is None and message_id(servers[0]) >= t0_ms
        data.qvel[va] = (surface.alpha(ts + h)[0] - a) / h if moving else 0.0

    def watchdog_stop(sim_) -> None:  # after the robots' own pre-step: override a silent robot
        for i, robot in enumerate(robots):
            if stopped[i]:
                dq = np.asarray(robot.inner_state.dq)
                robot.torque_control(-D * dq)

    sim.register_pre_step_callback(drive_plate)
    sim.register_pre_step_callback(watchdog_stop)
    _write_json(
        folder / "ready.json",
        {"pid": os.getpid(), "hosts": [rs.hostname for rs in servers], "timestep_s": h},
    )
    realtime = bool(spec.get("realtime", True))
    parent = spec.get("parent_pid")
    try:
        while not stop["now"]:
            start = time.perf_counter()
            for i, rs in enumerate(servers):
                rs.process_commands()
                if torque_mode(rs):
                    if rs._FrankaRobotServer__has_new_command:
                        last_cmd[i] = tick
                    elif last_cmd[i] is None:
                        last_cmd[i] = tick
                    if not stopped[i] and tick - last_cmd[i] > watchdog:
                        stopped[i] = True
            if (
                t0_ms is not None
                and frozen["t"] is None
                and (any(stopped) or not all(torque_mode(rs) for rs in servers))
            ):  # a robot left torque control or was stopped: the cell stops, the plate too
                frozen["t"] = last["t"]
            if t0_ms is None and all(torque_mode(rs) for rs in servers):
                # the same instant on each robot's own clock (each counts from its connection)
                t0_robots = [message_id(rs) + preload_ms for rs in servers]
                t0_ms = t0_robots[0]
                _write_json(folder / "start.json", {"t0_ms": t0_ms, "t0_ms_robots": t0_robots})
            now = message_id(servers[0])
            stamps = [message_id(rs) for rs in servers]  # each robot's own clock
            sim.step()
            cols = truth.cols
            cols["time_ms"].append(stamps)
            ts = surface_time(now)
            cols["surface_t"].append(ts)
            if surface is not None:
                cols["alpha"].append(float(data.qpos[ja]))
            else:
                cols["alpha"].append(np.nan)
            fn = np.zeros(n)
            for c in range(data.ncon):
                con = data.contact[c]
                g1, g2 = int(con.geom1), int(con.geom2)
                for i, tip in enumerate(tips):
                    if tip in (g1, g2) and (surface is None or plate in (g1, g2)):
                        mujoco.mj_contactForce(model, data, c, f6)
                        fn[i] += f6[0]  # the normal part, pressing (>= 0)
            cols["f_normal"].append(fn)
            cols["tip"].append(np.array([data.geom_xpos[t] for t in tips]))
            inner = [rb.inner_state for rb in robots]
            cols["q"].append(np.array([s.q for s in inner]))
            cols["dq"].append(np.array([s.dq for s in inner]))
            cols["tau"].append(np.array([s.tau_j for s in inner]))
            cols["stopped"].append(np.array(stopped))
            cols["torque_mode"].append(np.array([torque_mode(rs) for rs in servers]))
            if box_id is not None:  # the box's pose and each grasp's force on the box (world)
                cols["box_p"].append(data.xpos[box_id].copy())
                cols["box_quat"].append(data.xquat[box_id].copy())
                f_g, p_g, gap = _grasps(model, data, grasp_ids)
                cols["grasp_force"].append(f_g)
                cols["grasp_p"].append(p_g)
                cols["grasp_gap"].append(gap)
            for rs in servers:
                rs.send_state()
            tick += 1
            if tick % 500 == 0 and parent is not None and os.getppid() != parent:
                break  # the run that started this server is gone: stop serving
            if realtime:
                rest = 1e-3 - (time.perf_counter() - start)
                if rest > 0:
                    time.sleep(rest)
    finally:
        truth.write(folder / "truth.npz")
        try:
            server.cleanup()
        except Exception:  # noqa: BLE001 - the truth is written; a failing cleanup changes nothing
            pass
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m coforce.sim.franka_server FILE", file=sys.stderr)
        return 2
    spec = _spec_from_json(Path(argv[0]).read_text())
    return serve(spec)


if __name__ == "__main__":
    sys.exit(main())
