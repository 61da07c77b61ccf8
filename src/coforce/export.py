"""A run's Scene as ROS 2 messages: one ``.mcap`` file, or a rosbag2 folder (``coforce export``).

The messages (ROS 2 Jazzy's definitions, serialized as CDR by ``rosbags``; stamps and log
times are the run's ``t``: t = 0 is stamp 0 s):

- ``/<robot>/joint_states`` ``sensor_msgs/msg/JointState``: the robot's named joints, position,
  velocity and effort when the run logs them;
- ``/<robot>/wrench/<kind>`` ``geometry_msgs/msg/WrenchStamped`` for each force on a robot
  (``kind`` measured, true or desired; a force on no robot: ``/<name>/wrench/<kind>``), in world
  axes (``frame_id`` ``world``, the torque zero: the force acts at the tool point);
- ``/tf`` ``tf2_msgs/msg/TFMessage``: world → ``<robot>/tool``, world → each body, and world →
  ``surface`` at the surface's own times; ``/tf_static``: world → ``<robot>/base`` (and a
  surface that does not move), once, at the first stamp;
- ``/surface`` ``visualization_msgs/msg/MarkerArray``: each surface as a TRIANGLE_LIST at its
  own times; ``/desired_path``: the paths as LINE_STRIPs, once; ``/bodies``: the bodies (box,
  sphere, cylinder) and the point robots, once, drawn in their own tf frames (frame_locked).

``--rate HZ`` keeps about HZ samples per second of the joint states, wrenches and tf (all by
default); the surface meshes are always written at their own times.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from coforce.errors import CoforceError
from coforce.results.atomic import fsync_dir
from coforce.results.scene import Scene

__all__ = ["FORMATS", "ROS_DISTRO", "default_out", "export_scene", "topics", "keep_indices"]

FORMATS = ("mcap", "rosbag2")
#: the ROS 2 distribution whose message definitions the files carry
ROS_DISTRO = "jazzy"
#: rosbag2's metadata version written (8: Jazzy's)
ROSBAG2_VERSION = 8
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_WORLD = "world"

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
TF = "tf2_msgs/msg/TFMessage"
MARKERS = "visualization_msgs/msg/MarkerArray"


def need_export() -> None:
    """Raise the one-line install hint when rosbags or mcap is missing."""
    try:
        import mcap.writer  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise CoforceError(
            "coforce export needs rosbags and mcap: pip install '.[export]'"
        ) from None


def default_out(run_folder: Path, fmt: str) -> Path:
    """``RUN_FOLDER/run.mcap`` for mcap, ``RUN_FOLDER/rosbag2/`` for rosbag2."""
    return Path(run_folder) / ("run.mcap" if fmt == "mcap" else "rosbag2")


def _name(s: str) -> str:
    """A ROS name token: letters, digits and underscores, not starting with a digit."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(s)) or "_"
    return f"_{s}" if s[0].isdigit() else s


def _force_topics(scene: Scene) -> list[str]:
    """The topic of each of ``scene.forces``: ``/<robot>/wrench/<kind>``, with the force's name
    appended where two forces would share one."""
    base = []
    for f in scene.forces:
        if f.robot is not None and 0 <= f.robot < len(scene.robots):
            owner = _name(scene.robots[f.robot].name)
        else:
            owner = _name(f.name)
        base.append(f"/{owner}/wrench/{_name(f.kind)}")
    out = []
    for topic, f in zip(base, scene.forces, strict=True):
        out.append(f"{topic}/{_name(f.name)}" if base.count(topic) > 1 else topic)
    if len(set(out)) != len(out):
        dup = sorted({t for t in out if out.count(t) > 1})
        raise CoforceError(f"scene {scene.name}: two forces would share the topic {dup[0]}")
    return out


def topics(scene: Scene) -> dict[str, str]:
    """Topic → message type of what ``export_scene`` writes for ``scene``."""
    out = {f"/{_name(r.name)}/joint_states": JOINT_STATE for r in scene.robots}
    out.update({t: WRENCH for t in _force_topics(scene)})
    if scene.robots or scene.bodies or any(len(s.t) > 1 for s in scene.surfaces):
        out["/tf"] = TF
    if scene.robots or any(len(s.t) == 1 for s in scene.surfaces):
        out["/tf_static"] = TF
    if scene.surfaces:
        out["/surface"] = MARKERS
    if scene.paths:
        out["/desired_path"] = MARKERS
    if scene.bodies or any(r.robot is None for r in scene.robots):
        out["/bodies"] = MARKERS
    return out


def keep_indices(t: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """The samples kept at ``rate_hz`` (all when None): the first sample of each 1/rate bin of
    ``t`` (so a sample is kept at most every 1/rate s, and at least one per bin that has one)."""
    t = np.asarray(t, float)
    if rate_hz is None or len(t) == 0:
        return np.arange(len(t))
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise CoforceError(f"--rate must be a positive number of Hz, got {rate_hz}")
    bins = np.floor((t - t[0]) * rate_hz + 1e-9).astype(np.int64)
    return np.flatnonzero(np.r_[True, np.diff(bins) != 0])


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


class _Builder:
    """Makes the rosbags message objects (the typestore's classes) of a scene."""

    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_JAZZY)
        T = self.ts.types
        self.Time = T["builtin_interfaces/msg/Time"]
        self.Duration = T["builtin_interfaces/msg/Duration"]
        self.Header = T["std_msgs/msg/Header"]
        self.JointState = T[JOINT_STATE]
        self.Vector3 = T["geometry_msgs/msg/Vector3"]
        self.Wrench = T["geometry_msgs/msg/Wrench"]
        self.WrenchStamped = T[WRENCH]
        self.Quaternion = T["geometry_msgs/msg/Quaternion"]
        self.Transform = T["geometry_msgs/msg/Transform"]
        self.TransformStamped = T["geometry_msgs/msg/TransformStamped"]
        self.TFMessage = T[TF]
        self.Point = T["geometry_msgs/msg/Point"]
        self.Pose = T["geometry_msgs/msg/Pose"]
        self.ColorRGBA = T["std_msgs/msg/ColorRGBA"]
        self.Marker = T["visualization_msgs/msg/Marker"]
        self.MarkerArray = T[MARKERS]
        self.CompressedImage = T["sensor_msgs/msg/CompressedImage"]
        self.MeshFile = T["visualization_msgs/msg/MeshFile"]
        self.empty = np.zeros(0)

    def header(self, ns: int, frame: str = _WORLD):
        sec, nsec = divmod(ns, 1_000_000_000)
        return self.Header(stamp=self.Time(sec=sec, nanosec=nsec), frame_id=frame)

    def transform(self, header, child: str, p, q_wxyz):
        return self.TransformStamped(
            header=header,
            child_frame_id=child,
            transform=self.Transform(
                translation=self.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=self.Quaternion(
                    x=float(q_wxyz[1]), y=float(q_wxyz[2]), z=float(q_wxyz[3]), w=float(q_wxyz[0])
                ),
            ),
        )

    def marker(self, header, ns: str, mid: int, mtype: int, *, points=(), color, scale=(1, 1, 1),
               pose=None, frame_locked=False):  # fmt: skip
        B = self
        return B.Marker(
            header=header,
            ns=ns,
            id=mid,
            type=mtype,
            action=B.Marker.ADD,
            pose=pose
            or B.Pose(
                position=B.Point(x=0.0, y=0.0, z=0.0),
                orientation=B.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            scale=B.Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
            color=B.ColorRGBA(r=color[0] / 255.0, g=color[1] / 255.0, b=color[2] / 255.0, a=1.0),
            lifetime=B.Duration(sec=0, nanosec=0),
            frame_locked=frame_locked,
            points=[B.Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points],
            colors=[],
            texture_resource="",
            texture=B.CompressedImage(
                header=B.Header(stamp=B.Time(sec=0, nanosec=0), frame_id=""),
                format="",
                data=np.zeros(0, np.uint8),
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=B.MeshFile(filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False,
        )


def _messages(scene: Scene, B: _Builder, rate_hz: float | None) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time [ns], message) in time order."""
    t = np.asarray(scene.t, float)
    K = len(t)
    for r in scene.robots:
        if len(r.q) != K or len(r.tool) != K:
            raise CoforceError(
                f"scene {scene.name}: {r.name} has {len(r.q)} joint rows and {len(r.tool)} tool "
                f"poses for {K} times"
            )
    ftopics = _force_topics(scene)
    keep = keep_indices(t, rate_hz)
    t0 = _ns(t[0]) if K else 0
    if K == 0 and scene.surfaces:
        t0 = min(_ns(s.t[0]) for s in scene.surfaces if len(s.t))
    h0 = B.header(t0)

    # once, at the first stamp: the bases, the fixed surfaces, the paths, the bodies' shapes
    static = [B.transform(h0, f"{_name(r.name)}/base", r.base[:3, 3], _quat(r.base)) for r in
              scene.robots]  # fmt: skip
    for s in scene.surfaces:
        if len(s.t) == 1:
            static.append(B.transform(h0, "surface", s.frame.p[0], s.frame.quat[0]))
    if static:
        yield "/tf_static", t0, B.TFMessage(transforms=static)
    if scene.paths:
        yield (
            "/desired_path",
            t0,
            B.MarkerArray(
                markers=[
                    B.marker(
                        h0,
                        _name(p.name),
                        i,
                        B.Marker.LINE_STRIP,
                        points=p.points,
                        color=p.color,
                        scale=(0.005, 0, 0),
                    )  # fmt: skip
                    for i, p in enumerate(scene.paths)
                ]
            ),
        )
    shapes = [
        _body_marker(B, _name(b.name), b.shape, b.size, b.color, i)
        for i, b in enumerate(scene.bodies)
    ]
    shapes += [
        _body_marker(B, f"{_name(r.name)}/tool", "sphere", (r.point_radius_m,), (220, 80, 60), i)
        for i, r in enumerate(scene.robots)
        if r.robot is None
    ]
    if shapes:
        yield "/bodies", t0, B.MarkerArray(markers=shapes)

    surf = [(_ns(ts), j, s) for s in scene.surfaces for j, ts in enumerate(np.asarray(s.t))]
    surf.sort(key=lambda e: e[0])
    si = 0
    names = [_name(r.name) for r in scene.robots]
    bodies = [_name(b.name) for b in scene.bodies]
    for k in keep:
        ns = _ns(t[k])
        while si < len(surf) and surf[si][0] <= ns:
            yield from _surface(B, *surf[si])
            si += 1
        h = B.header(ns)
        for r, name in zip(scene.robots, names, strict=True):
            yield (
                f"/{name}/joint_states",
                ns,
                B.JointState(
                    header=h,
                    name=list(r.joint_names),
                    position=np.asarray(r.q[k], float),
                    velocity=B.empty if r.dq is None else np.asarray(r.dq[k], float),
                    effort=B.empty if r.tau is None else np.asarray(r.tau[k], float),
                ),
            )
        for f, topic in zip(scene.forces, ftopics, strict=True):
            v = f.vector[k]
            yield (
                topic,
                ns,
                B.WrenchStamped(
                    header=h,
                    wrench=B.Wrench(
                        force=B.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                        torque=B.Vector3(x=0.0, y=0.0, z=0.0),
                    ),
                ),
            )
        tf = [
            B.transform(h, f"{name}/tool", r.tool.p[k], r.tool.quat[k])
            for r, name in zip(scene.robots, names, strict=True)
        ]
        tf += [
            B.transform(h, name, b.pose.p[k], b.pose.quat[k])
            for b, name in zip(scene.bodies, bodies, strict=True)
        ]
        if tf:
            yield "/tf", ns, B.TFMessage(transforms=tf)
    for e in surf[si:]:
        yield from _surface(B, *e)


def _surface(B: _Builder, ns: int, j: int, s) -> Iterator[tuple[str, int, Any]]:
    h = B.header(ns)
    if len(s.t) > 1:
        yield "/tf", ns, B.TFMessage(transforms=[B.transform(h, "surface", s.frame.p[j],
                                                             s.frame.quat[j])])  # fmt: skip
    tri = np.asarray(s.vertices[j], float)[np.asarray(s.faces, int).reshape(-1)]
    yield (
        "/surface",
        ns,
        B.MarkerArray(
            markers=[
                B.marker(h, _name(s.name), 0, B.Marker.TRIANGLE_LIST, points=tri, color=s.color)
            ]
        ),
    )


def _body_marker(B: _Builder, frame: str, shape: str, size, color, mid: int):
    kinds = {"box": B.Marker.CUBE, "sphere": B.Marker.SPHERE, "cylinder": B.Marker.CYLINDER}
    if shape not in kinds:
        raise CoforceError(f"body {frame}: shape {shape!r}; allowed: box, sphere, cylinder")
    size = tuple(float(x) for x in size)
    scale = {
        "box": lambda: size[:3],
        "sphere": lambda: (2 * size[0],) * 3,
        "cylinder": lambda: (2 * size[0], 2 * size[0], size[1]),
    }[shape]()
    return B.marker(B.header(0, frame), frame, mid, kinds[shape], color=color, scale=scale,
                    frame_locked=True)  # fmt: skip


def _quat(T: np.ndarray) -> np.ndarray:
    from coforce.results.scene import quat_from_matrix

    return quat_from_matrix(np.asarray(T, float)[:3, :3])


# ---------------------------------------------------------------------------- the two files


class _McapSink:
    """A single .mcap file (profile ros2, schemas ros2msg, messages cdr) through ``mcap``."""

    def __init__(self, path: Path, B: _Builder):
        from mcap.writer import CompressionType, Writer

        self.B = B
        self.f = open(path, "wb")  # noqa: SIM115 (closed in close)
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="ros2", library="coforce")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.seq: dict[str, int] = {}

    def add(self, topic: str, msgtype: str, latched: bool) -> None:
        if msgtype not in self.schemas:
            text, _ = self.B.ts.generate_msgdef(msgtype, ros_version=2)
            self.schemas[msgtype] = self.w.register_schema(msgtype, "ros2msg", text.encode())
        meta = {"offered_qos_profiles": _qos_yaml(latched)}
        self.channels[topic] = self.w.register_channel(topic, "cdr", self.schemas[msgtype], meta)
        self.seq[topic] = 0

    def write(self, topic: str, ns: int, data) -> None:
        self.w.add_message(self.channels[topic], ns, bytes(data), ns, self.seq[topic])
        self.seq[topic] += 1

    def close(self) -> None:
        try:
            self.w.finish()
            self.f.flush()
            os.fsync(self.f.fileno())
        finally:
            self.f.close()


class _Rosbag2Sink:
    """A rosbag2 folder (metadata.yaml and one sqlite3 .db3) through ``rosbags``."""

    def __init__(self, path: Path, B: _Builder):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.B = B
        self.w = Writer(path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.SQLITE3)
        self.w.set_custom_data("ros_distro", ROS_DISTRO)
        self.w.open()
        self.conns: dict[str, Any] = {}

    def add(self, topic: str, msgtype: str, latched: bool) -> None:
        self.conns[topic] = self.w.add_connection(
            topic, msgtype, typestore=self.B.ts, offered_qos_profiles=[_qos(latched)]
        )

    def write(self, topic: str, ns: int, data) -> None:
        self.w.write(self.conns[topic], ns, data)

    def close(self) -> None:
        self.w.close()


def _qos(latched: bool):
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=never,
        lifespan=never,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never,
        avoid_ros_namespace_conventions=False,
    )


def _qos_yaml(latched: bool) -> str:
    """The QoS of a channel as rosbag2's mcap storage writes it in the channel's metadata."""
    d = "transient_local" if latched else "volatile"
    never = "{sec: 2147483647, nsec: 4294967295}"
    return (
        f"- history: keep_last\n  depth: {1 if latched else 10}\n  reliability: reliable\n"
        f"  durability: {d}\n  deadline: {never}\n  lifespan: {never}\n"
        f"  liveliness: automatic\n  liveliness_lease_duration: {never}\n"
        "  avoid_ros_namespace_conventions: false"
    )


def _write(scene: Scene, sink, rate_hz: float | None) -> int:
    B = sink.B
    latched = {"/tf_static", "/desired_path", "/bodies"}
    for topic, msgtype in topics(scene).items():
        sink.add(topic, msgtype, topic in latched)
    types = topics(scene)
    ser = B.ts.serialize_cdr
    n = 0
    for topic, ns, msg in _messages(scene, B, rate_hz):
        sink.write(topic, ns, ser(msg, types[topic]))
        n += 1
    return n


def _is_our_bag(folder: Path) -> bool:
    """A folder a previous export wrote: metadata.yaml beside .db3/.mcap files only."""
    entries = list(folder.iterdir())
    return any(e.name == "metadata.yaml" for e in entries) and all(
        e.is_file() and (e.name == "metadata.yaml" or e.suffix in (".db3", ".mcap", ".zstd"))
        for e in entries
    )


def export_scene(scene: Scene, out: Path, fmt: str, *, rate_hz: float | None = None) -> Path:
    """Write ``scene`` as ROS 2 messages to ``out`` (``fmt`` ``mcap``: one file; ``rosbag2``: a
    folder with metadata.yaml and a sqlite3 .db3) and return ``out``.

    Written to a temporary name beside ``out`` and renamed into place, so ``out`` is whole or
    absent. An existing ``out`` is replaced only when it is what an export writes (an .mcap
    file; a rosbag2 folder) or an empty folder; anything else is refused.
    """
    if fmt not in FORMATS:
        raise CoforceError(f"--format must be mcap or rosbag2, got {fmt!r}")
    need_export()
    out = Path(out)
    parent = out.parent
    if not parent.is_dir():
        raise CoforceError(f"{out}: the folder {parent} does not exist")
    if fmt == "mcap":
        if out.is_dir():
            raise CoforceError(f"{out}: is a folder; --format mcap writes one .mcap file")
        if out.exists() and out.read_bytes()[:8] != _MCAP_MAGIC:
            raise CoforceError(f"{out}: exists and is not an .mcap file; not overwriting it")
    else:
        if out.exists() and not out.is_dir():
            raise CoforceError(f"{out}: is a file; --format rosbag2 writes a folder")
        if out.is_dir() and any(out.iterdir()) and not _is_our_bag(out):
            raise CoforceError(
                f"{out}: a folder with other files in it (not a rosbag2 folder); not writing "
                "into it (name another --out)"
            )

    B = _Builder()
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.export-", dir=parent))
    try:
        tmp = stage / out.name
        sink = _McapSink(tmp, B) if fmt == "mcap" else _Rosbag2Sink(tmp, B)
        try:
            _write(scene, sink, rate_hz)
        finally:
            sink.close()
        if fmt == "mcap":
            os.replace(tmp, out)
        else:
            old = None
            if out.exists():
                old = stage / ".old"
                os.replace(out, old)
            os.replace(tmp, out)
        fsync_dir(parent)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out
