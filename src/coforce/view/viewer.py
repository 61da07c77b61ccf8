"""Draw a :class:`~coforce.results.scene.Scene` with viser and play it back.

:class:`SceneView` puts every part of the scene on a viser server once (the arms from their URDF
visuals, robots without a model as spheres, the surface mesh, the bodies, the force arrows, the
desired paths) and then moves them to a frame: ``show(f)`` sets the poses, arrows and surface of
frame f. The frames are the run's samples thinned to at most ``max_fps`` per second of run time.
The GUI (a timeline slider, play/pause, a speed selector) drives ``show``; ``record`` writes the
same frames into a viser recording (``save_html``: one self-contained HTML file).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from coforce.errors import CoforceError
from coforce.models.scene import thin
from coforce.results.scene import Poses, Scene, quat_from_matrix

__all__ = ["SceneView", "frame_indices", "force_scale", "need_viser", "open_view", "save_html"]

MAX_FPS = 50.0
FORCE_COLORS = {"measured": (220, 40, 40), "true": (240, 150, 20), "desired": (40, 110, 230)}
SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x", "4x")


def need_viser():
    """The viser module, or CoforceError naming the extra to install."""
    try:
        import viser
    except ImportError:
        raise CoforceError("coforce view needs viser: pip install '.[view]'") from None
    return viser


def frame_indices(t: np.ndarray, max_fps: float = MAX_FPS) -> np.ndarray:
    """The frames of the playback: indices into ``t`` at least ``1/max_fps`` s apart, the first
    and the last sample included (coforce.models.scene.thin at the playback's rate)."""
    return thin(t, max_fps)


def force_scale(forces, target_m: float = 0.3) -> float:
    """Arrow length per newton [m/N]: a 1-2-5 round number that draws the largest force about
    ``target_m`` long (1 mm/N when there is no force)."""
    fmax = 0.0
    for f in forces:
        v = np.asarray(f.vector, float)
        if v.size:
            n = np.linalg.norm(v.reshape(-1, 3), axis=1)
            n = n[np.isfinite(n)]
            if n.size:
                fmax = max(fmax, float(n.max()))
    if fmax <= 0:
        return 1e-3
    raw = target_m / fmax
    e = math.floor(math.log10(raw))
    m = raw / 10**e
    step = 1 if m < 2 else 2 if m < 5 else 5
    return step * 10.0**e


def _fmt_scale(s: float) -> str:
    """'1 N = 5 mm' style text of a scale [m/N]."""
    for unit, k in (("m", 1.0), ("cm", 1e-2), ("mm", 1e-3)):
        if s >= k:
            return f"1 N = {s / k:g} {unit}"
    return f"100 N = {100 * s / 1e-3:g} mm"


def _se3_to_pq(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return M[:3, 3].copy(), quat_from_matrix(M[:3, :3])


@lru_cache(maxsize=64)
def _load_mesh(path: str, scale: tuple[float, float, float]):
    """A trimesh of the file, scaled (cached: the same link mesh for every robot)."""
    import trimesh

    m = trimesh.load(path, force=None)
    if isinstance(m, trimesh.Scene):
        m = m.to_geometry() if hasattr(m, "to_geometry") else m.dump(concatenate=True)
    m = m.copy()
    m.apply_scale(np.asarray(scale, float))
    return m


@dataclass
class _Track:
    """A node moved per frame: positions (F, 3), quaternions (F, 4) wxyz."""

    handle: object
    p: np.ndarray
    q: np.ndarray


@dataclass
class SceneView:
    """A scene drawn on a viser server (see the module docstring).

    Attributes:
        frames: the samples of ``scene.t`` played (indices).
        times: their times [s].
        nodes: the scene-node names added, in order.
        notes: what could not be drawn (e.g. a mesh trimesh cannot read), one line each.
        scale_m_per_n: the force arrows' length per newton.
    """

    server: object
    scene: Scene
    max_fps: float = MAX_FPS
    frames: np.ndarray = field(init=False)
    times: np.ndarray = field(init=False)
    nodes: list[str] = field(default_factory=list, init=False)
    notes: list[str] = field(default_factory=list, init=False)
    scale_m_per_n: float = field(init=False)
    current: int = field(default=-1, init=False)

    def __post_init__(self):
        sc = self.scene
        self.frames = frame_indices(sc.t, self.max_fps)
        self.times = np.asarray(sc.t, float)[self.frames]
        self.scale_m_per_n = force_scale(sc.forces)
        self._tracks: list[_Track] = []
        self._updates: list[Callable[[int], None]] = []
        self._points: list[np.ndarray] = []  # every drawn point, for the camera and the grid
        self._lock = threading.Lock()
        for r in sc.robots:
            self._add_robot(r)
        for b in sc.bodies:
            self._add_body(b)
        for s in sc.surfaces:
            self._add_surface(s)
        self._add_forces()
        for p in sc.paths:
            self._add_path(p)
        self._add_ground()
        self.show(0)

    # ----------------------------------------------------------------- drawing
    def _node(self, name: str) -> str:
        self.nodes.append(name)
        return name

    def groups(self) -> dict[str, list[str]]:
        """The top-level groups of nodes (``robot1``, ``surfaces``, ``forces``…) → their nodes."""
        out: dict[str, list[str]] = {}
        for n in self.nodes:
            out.setdefault(n.split("/")[1], []).append(n)
        return out

    def set_visible(self, group: str, visible: bool) -> None:
        """Show or hide a group of nodes (see :meth:`groups`)."""
        handles = self.server.scene._handle_from_node_name  # viser's name → handle table
        with self.server.atomic():
            for n in self.groups().get(group, []):
                h = handles.get(n)
                if h is not None:
                    h.visible = visible

    def _poses(self, poses: Poses) -> tuple[np.ndarray, np.ndarray]:
        """A Poses (K samples, or one for all) at the frames."""
        if len(poses) == 1:
            return np.repeat(poses.p, len(self.frames), 0), np.repeat(
                poses.quat, len(self.frames), 0
            )
        idx = np.minimum(self.frames, len(poses) - 1)
        return poses.p[idx], poses.quat[idx]

    def _add_robot(self, r) -> None:
        sv = self.server.scene
        root = f"/{r.name}"
        tool_p, tool_q = self._poses(r.tool)
        self._points.append(tool_p)
        if r.robot is None:
            h = sv.add_icosphere(
                self._node(f"{root}/point"), radius=r.point_radius_m, color=(70, 70, 80)
            )
            self._tracks.append(_Track(h, tool_p, tool_q))
        else:
            self._add_arm(r, root)
        h = sv.add_frame(
            self._node(f"{root}/tool"), axes_length=0.06, axes_radius=0.004, origin_radius=0.008
        )
        self._tracks.append(_Track(h, tool_p, tool_q))
        sv.add_label(self._node(f"{root}/label"), r.name, position=tuple(tool_p[0] + [0, 0, 0.08]))

    def _add_arm(self, r, root: str) -> None:
        import pinocchio as pin

        try:
            vmodel, geom = r.robot.visual_model()
        except CoforceError as exc:
            self.notes.append(f"{r.name}: drawn as its tool point only ({exc})")
            return
        vdata, gdata = vmodel.createData(), geom.createData()
        q = np.asarray(r.q, float)
        base = np.asarray(r.base, float)
        F, G = len(self.frames), geom.ngeoms
        P = np.zeros((G, F, 3))
        Q = np.zeros((G, F, 4))
        for f, k in enumerate(np.minimum(self.frames, len(q) - 1)):
            pin.forwardKinematics(vmodel, vdata, q[k])
            pin.updateGeometryPlacements(vmodel, vdata, geom, gdata)
            for g in range(G):
                P[g, f], Q[g, f] = _se3_to_pq(base @ gdata.oMg[g].homogeneous)
        for g, obj in enumerate(geom.geometryObjects):
            name = self._node(f"{root}/visual/{g:02d}_{obj.name}")
            h = self._add_geometry(name, obj, r.name)
            if h is not None:
                self._tracks.append(_Track(h, P[g], Q[g]))
                self._points.append(P[g])

    def _add_geometry(self, name: str, obj, robot: str):
        """A frame node at the geometry's placement with the primitive or mesh under it."""
        sv = self.server.scene
        g = obj.geometry
        kind = type(g).__name__
        rgba = np.asarray(obj.meshColor, float)
        color = tuple(int(255 * c) for c in rgba[:3]) if rgba.size >= 3 else (180, 180, 180)
        opacity = float(rgba[3]) if rgba.size == 4 and rgba[3] < 1 else None
        h = sv.add_frame(name, show_axes=False)
        if kind == "Box":
            sv.add_box(
                f"{name}/box", color=color, dimensions=2 * np.asarray(g.halfSide), opacity=opacity
            )
        elif kind == "Sphere":
            sv.add_icosphere(f"{name}/sphere", radius=g.radius, color=color, opacity=opacity)
        elif kind in ("Cylinder", "Capsule"):
            sv.add_cylinder(
                f"{name}/cylinder",
                radius=g.radius,
                height=2 * g.halfLength,
                color=color,
                opacity=opacity,
            )
            for s, z in (("a", g.halfLength), ("b", -g.halfLength)) if kind == "Capsule" else ():
                sv.add_icosphere(f"{name}/{s}", radius=g.radius, color=color, position=(0, 0, z))
        elif obj.meshPath:
            try:
                mesh = _load_mesh(str(obj.meshPath), tuple(float(s) for s in obj.meshScale))
            except Exception as exc:  # trimesh raises many kinds (missing pycollada: ImportError)
                self.notes.append(
                    f"{robot}: mesh {Path(obj.meshPath).name} not drawn ({str(exc).splitlines()[0]})"
                )
                h.remove()
                return None
            if getattr(mesh.visual, "kind", None) is None:
                sv.add_mesh_simple(f"{name}/mesh", mesh.vertices, mesh.faces, color=color)
            else:
                sv.add_mesh_trimesh(f"{name}/mesh", mesh)
        else:
            self.notes.append(f"{robot}: geometry {obj.name} ({kind}) not drawn")
            h.remove()
            return None
        return h

    def _add_body(self, b) -> None:
        sv = self.server.scene
        name = self._node(f"/bodies/{b.name}")
        size = tuple(float(s) for s in b.size)
        if b.shape == "box":
            h = sv.add_box(name, color=b.color, dimensions=size)
        elif b.shape == "sphere":
            h = sv.add_icosphere(name, radius=size[0], color=b.color)
        elif b.shape == "cylinder":
            h = sv.add_cylinder(name, radius=size[0], height=size[1], color=b.color)
        else:
            self.notes.append(f"body {b.name}: shape {b.shape!r} not drawn")
            self.nodes.pop()
            return
        p, q = self._poses(b.pose)
        self._tracks.append(_Track(h, p, q))
        self._points.append(p)

    def _add_surface(self, s) -> None:
        sv = self.server.scene
        verts = np.asarray(s.vertices, np.float32).reshape(len(s.t), -1, 3)
        faces = np.asarray(s.faces, np.uint32)
        h = sv.add_mesh_simple(
            self._node(f"/surfaces/{s.name}"),
            verts[0],
            faces,
            color=s.color,
            side="double",
            opacity=0.85,
        )
        self._points.append(verts.reshape(-1, 3))
        which = np.clip(
            np.searchsorted(np.asarray(s.t, float), self.times, "right") - 1, 0, len(verts) - 1
        )
        shown = {"i": 0}

        def update(f: int) -> None:
            i = int(which[f])
            if i != shown["i"]:
                h.vertices = verts[i]
                shown["i"] = i

        if len(verts) > 1:
            self._updates.append(update)

    def _add_forces(self) -> None:
        sv = self.server.scene
        by_kind: dict[str, list] = {}
        for f in self.scene.forces:
            by_kind.setdefault(f.kind, []).append(f)
        idx = None
        for kind, forces in by_kind.items():
            color = FORCE_COLORS.get(kind, (120, 120, 120))
            segs = []
            for f in forces:
                pt = np.asarray(f.point, float).reshape(-1, 3)
                vec = np.nan_to_num(np.asarray(f.vector, float).reshape(-1, 3))
                idx = np.minimum(self.frames, len(pt) - 1)
                a = pt[idx]
                b = a + self.scale_m_per_n * vec[np.minimum(self.frames, len(vec) - 1)]
                segs.append(np.stack([a, b], axis=1))  # (F, 2, 3)
            pts = np.stack(segs, axis=1).astype(np.float32)  # (F, N, 2, 3)
            pts[:, :, 1] += np.where(
                np.linalg.norm(pts[:, :, 1] - pts[:, :, 0], axis=-1, keepdims=True) < 1e-6, 1e-6, 0
            )
            h = sv.add_arrows(
                self._node(f"/forces/{kind}"),
                pts[0],
                color,
                shaft_radius=0.004,
                head_radius=0.01,
                head_length=0.025,
            )

            def update(f: int, h=h, pts=pts) -> None:
                h.points = pts[f]

            self._updates.append(update)

    def _add_path(self, p) -> None:
        pts = np.asarray(p.points, np.float32).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) < 2:
            return
        segs = np.stack([pts[:-1], pts[1:]], axis=1)
        self.server.scene.add_line_segments(
            self._node(f"/paths/{p.name}"), segs, p.color, thickness=2.5, thickness_units="screen"
        )
        self._points.append(pts)

    def _add_ground(self) -> None:
        pts = np.concatenate([p.reshape(-1, 3) for p in self._points] or [np.zeros((1, 3))])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo, hi = pts.min(0), pts.max(0)
        centre = (lo + hi) / 2
        span = float(max(np.max(hi - lo), 0.5))
        z = lo[2] - (0.02 if self.scene.planar else 0.05)
        self.server.scene.add_grid(
            self._node("/grid"),
            width=2 * span,
            height=2 * span,
            cell_size=0.1,
            position=(float(centre[0]), float(centre[1]), float(z)),
        )
        self.centre, self.span = centre, span

    def set_camera(self, camera) -> None:
        """Point a camera (``server.initial_camera`` or a client's) at the scene: from above for
        a planar scene, else from the front-right and above."""
        c, s = self.centre, self.span
        if self.scene.planar:
            camera.position = (float(c[0]), float(c[1]) - 0.05 * s, float(c[2] + 1.6 * s))
        else:
            camera.position = (float(c[0] + 1.0 * s), float(c[1] - 1.0 * s), float(c[2] + 0.7 * s))
        camera.look_at = (float(c[0]), float(c[1]), float(c[2]))
        camera.up = (0.0, 0.0, 1.0)

    # ----------------------------------------------------------------- playback
    def show(self, f: int) -> None:
        """Move everything to frame ``f`` (0 ≤ f < len(frames))."""
        f = int(np.clip(f, 0, len(self.frames) - 1))
        with self._lock, self.server.atomic():
            for tr in self._tracks:
                tr.handle.position = tr.p[f]
                tr.handle.wxyz = tr.q[f]
            for u in self._updates:
                u(f)
            self.current = f

    def frame_at(self, t: float) -> int:
        """The last frame at or before time t."""
        return int(
            np.clip(np.searchsorted(self.times, t + 1e-9, "right") - 1, 0, len(self.times) - 1)
        )

    def record(self):
        """The frames as a viser recording (``StateSerializer``), one frame per its time."""
        ser = self.server.get_scene_serializer()
        for f in range(len(self.frames)):
            self.show(f)
            dt = (
                self.times[f + 1] - self.times[f]
                if f + 1 < len(self.frames)
                else 1.0 / self.max_fps
            )
            ser.insert_sleep(float(dt))
        return ser


class Player:
    """The GUI of a live view: the time, play/pause, the speed; a thread moves the slider."""

    def __init__(self, view: SceneView, *, autoplay: bool = True):
        gui = view.server.gui
        self.view = view
        t0, t1 = float(view.times[0]), float(view.times[-1])
        step = float(np.median(np.diff(view.times))) if len(view.times) > 1 else 0.01
        info = [f"**{view.scene.name}**, {t1 - t0:g} s, {len(view.times)} frames"]
        if view.scene.forces:
            kinds = ", ".join(
                f"{k} ({'red' if k == 'measured' else 'orange' if k == 'true' else 'blue'})"
                for k in dict.fromkeys(f.kind for f in view.scene.forces)
            )
            info.append(f"forces: {kinds}; arrows {_fmt_scale(view.scale_m_per_n)}")
        info += [f"note: {n}" for n in view.notes]
        gui.add_markdown("  \n".join(info))
        self.slider = gui.add_slider(
            "t [s]", min=t0, max=max(t1, t0 + step), step=step, initial_value=t0
        )
        self.button = gui.add_button("Pause" if autoplay else "Play")
        self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
        self.playing = autoplay
        self._stop = threading.Event()
        with gui.add_folder("show"):
            for group in view.groups():
                if group == "grid":
                    continue
                box = gui.add_checkbox(group, initial_value=True)

                @box.on_update
                def _(_event, box=box, group=group) -> None:
                    view.set_visible(group, bool(box.value))

        @self.slider.on_update
        def _(_event) -> None:
            f = view.frame_at(float(self.slider.value))
            if f != view.current:
                view.show(f)

        @self.button.on_click
        def _(_event) -> None:
            self.playing = not self.playing
            self.button.label = "Pause" if self.playing else "Play"

        self._thread = threading.Thread(target=self._run, name="coforce-view-player", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0, t1 = float(self.view.times[0]), float(self.view.times[-1])
        last = time.monotonic()
        while not self._stop.wait(1.0 / MAX_FPS):
            now = time.monotonic()
            dt, last = now - last, now
            if not self.playing or t1 <= t0:
                continue
            t = float(self.slider.value) + dt * float(self.speed.value.rstrip("x"))
            if t > t1:
                t = t0  # loop
            with contextlib.suppress(Exception):  # the server may be stopping
                self.slider.value = t

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@dataclass
class Viewer:
    """A running view: ``url``, the ``server``, the drawn ``view``; ``close()`` stops it."""

    server: object
    view: SceneView
    player: Player
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def close(self) -> None:
        self.player.stop()
        _stop(self.server)


def _quiet():
    """viser prints a banner on start and a line on stop (rich, to stdout): coforce says its own."""
    return contextlib.redirect_stdout(io.StringIO())


def _stop(server) -> None:
    with _quiet():
        server.stop()


def _server(host: str, port: int):
    viser = need_viser()
    # a browser that opens a connection and drops it (a preconnect) is not an error to show
    logging.getLogger("websockets.server").setLevel(logging.CRITICAL)
    try:
        with _quiet():
            server = viser.ViserServer(host=host, port=port, verbose=False)
    except OSError as exc:
        raise CoforceError(
            f"--host {host} --port {port}: cannot serve there: {exc.strerror or exc}"
        ) from None
    server.gui.configure_theme(show_logo=False)
    with contextlib.suppress(AttributeError):  # viser >= 1.1: the panel docked right
        server.gui.main_panel.dock_right()
    return server


def open_view(
    scene: Scene, *, host: str = "127.0.0.1", port: int = 8080, autoplay: bool = True
) -> Viewer:
    """Serve ``scene`` on http://host:port (viser takes the next free port when it is taken;
    ``Viewer.port`` is the one bound; 0: any free port) and return at once."""
    server = _server(host, port)
    try:
        view = SceneView(server, scene)
        view.set_camera(server.initial_camera)
        player = Player(view, autoplay=autoplay)
    except BaseException:
        _stop(server)
        raise
    return Viewer(server, view, player, host, int(server.get_port()))


def save_html(scene: Scene, path: str | Path) -> Path:
    """Write the scene's playback as one self-contained HTML file (viser's client with the
    recording inside: it opens from the file, no server needed)."""
    path = Path(path)
    server = _server("127.0.0.1", 0)
    try:
        view = SceneView(server, scene)
        view.set_camera(server.initial_camera)
        html = view.record().as_html()
    finally:
        _stop(server)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    tmp.replace(path)
    return path
