"""coforce export: a Scene as ROS 2 messages, read back by a reader independent of the writer.

Both files are serialized by rosbags (its typestore's Jazzy definitions). They are read back
with mcap-ros2-support's CDR decoder, which shares no code with rosbags: the .mcap file through
mcap's reader; the rosbag2 folder's sqlite3 .db3 through Python's sqlite3 (the message
definitions from the file's own table). rosbags' AnyReader opens both as well (what a rosbags
user would do).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("mcap")
pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap.records import Schema  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from coforce.cli import main  # noqa: E402
from coforce.errors import CoforceError  # noqa: E402
from coforce.export import export_scene, keep_indices, topics  # noqa: E402
from coforce.results.scene import (  # noqa: E402
    Poses,
    Scene,
    SceneBody,
    SceneForce,
    ScenePath,
    SceneRobot,
    SceneSurface,
)

TOL = 1e-9


def _rot_z(a):
    """A rotation about z by a, then about x by a/2 and y by a/3 (all quaternion parts move)."""
    c, s = np.cos(a), np.sin(a)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(a / 2), np.sin(a / 2)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    c, s = np.cos(a / 3), np.sin(a / 3)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return ry @ rx @ rz


def make_scene(K=120, dt=1e-3, *, moving_surface=True, seed=0) -> Scene:
    """Two 6-joint robots (robot2 without torques), three forces (one on no robot), a box, a
    surface meshed at 4 times (or one), a path; every value random so that a mix-up shows."""
    rng = np.random.default_rng(seed)
    t = np.arange(K) * dt
    robots = []
    for i in range(2):
        base = np.eye(4)
        base[:3, :3] = _rot_z(0.3 * (i + 1))
        base[:3, 3] = rng.normal(size=3)
        robots.append(
            SceneRobot(
                name=f"robot{i + 1}",
                joint_names=tuple(f"joint{j + 1}" for j in range(6)),
                q=rng.normal(size=(K, 6)),
                dq=rng.normal(size=(K, 6)),
                tau=rng.normal(size=(K, 6)) if i == 0 else None,
                base=base,
                tool=Poses.from_matrices(
                    rng.normal(size=(K, 3)), np.stack([_rot_z(a) for a in (i + 1) * 5 * t])
                ),
            )
        )
    forces = [
        SceneForce("contact", "measured", rng.normal(size=(K, 3)), rng.normal(size=(K, 3)), 0),
        SceneForce("squeeze", "desired", rng.normal(size=(K, 3)), rng.normal(size=(K, 3)), 1),
        SceneForce("load", "true", rng.normal(size=(K, 3)), rng.normal(size=(K, 3)), None),
    ]
    S = 4 if moving_surface else 1
    st = t[:: K // S][:S] + (0.5 * dt if moving_surface else 0.0)  # between two samples
    surface = SceneSurface(
        "plane",
        st,
        rng.normal(size=(S, 5, 3)),
        np.array([[0, 1, 2], [0, 2, 3], [1, 3, 4]]),
        Poses.from_matrices(rng.normal(size=(S, 3)), np.stack([_rot_z(a) for a in st])),
    )
    box = SceneBody(
        "box",
        "box",
        (0.1, 0.2, 0.3),
        Poses.from_matrices(rng.normal(size=(K, 3)), np.stack([_rot_z(-a) for a in 3 * t])),
    )
    path = ScenePath("desired", rng.normal(size=(15, 3)))
    return Scene("test", t, robots, [box], [surface], forces, [path])


# ------------------------------------------------------------------- the independent readers


def read_mcap(path: Path) -> list[tuple[str, str, int, object]]:
    """(topic, type, log time [ns], decoded message) of every message, by mcap-ros2-support."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        return [
            (ch.topic, sc.name, m.log_time, msg)
            for sc, ch, m, msg in reader.iter_decoded_messages(log_time_order=True)
        ]


def read_rosbag2(folder: Path) -> list[tuple[str, str, int, object]]:
    """The same of a rosbag2 folder's .db3, by sqlite3 and mcap-ros2-support's decoder."""
    from ruamel.yaml import YAML

    meta = YAML(typ="safe").load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert meta["storage_identifier"] == "sqlite3"
    (db,) = meta["relative_file_paths"]
    con = sqlite3.connect(folder / db)
    try:
        defs = dict(
            con.execute("select topic_type, encoded_message_definition from message_definitions")
        )
        decoders = {}
        factory = DecoderFactory()
        for i, (typ, text) in enumerate(defs.items()):  # the factory caches by schema id
            decoders[typ] = factory.decoder_for(
                "cdr", Schema(id=i + 1, name=typ, encoding="ros2msg", data=text.encode())
            )
        rows = con.execute(
            "select t.name, t.type, m.timestamp, m.data from messages m join topics t "
            "on m.topic_id = t.id order by m.timestamp, m.id"
        ).fetchall()
    finally:
        con.close()
    out = [(topic, typ, ts, decoders[typ](data)) for topic, typ, ts, data in rows]
    counts = {
        e["topic_metadata"]["name"]: e["message_count"] for e in meta["topics_with_message_count"]
    }
    assert counts == {tp: sum(1 for m in out if m[0] == tp) for tp in counts}
    assert meta["message_count"] == len(out)
    return out


READERS = {"mcap": ("run.mcap", read_mcap), "rosbag2": ("rosbag2", read_rosbag2)}


def stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def by_topic(msgs):
    out: dict[str, list] = {}
    for topic, typ, ns, msg in msgs:
        out.setdefault(topic, []).append((typ, ns, msg))
    return out


def check_scene(scene: Scene, msgs, keep=None):
    """Every message against the scene: topics and types, counts, stamps, values (to 1e-9)."""
    t = scene.t
    keep = np.arange(len(t)) if keep is None else keep
    tk = t[keep]
    got = by_topic(msgs)
    assert {tp: {e[0] for e in es} for tp, es in got.items()} == {
        tp: {typ} for tp, typ in topics(scene).items()
    }
    for tp, entries in got.items():  # the log time is the header's stamp, the run's t
        for _, ns, msg in entries:
            header = getattr(msg, "header", None) or (
                msg.transforms[0].header if hasattr(msg, "transforms") else msg.markers[0].header
            )
            if tp != "/bodies":
                assert ns == header.stamp.sec * 1_000_000_000 + header.stamp.nanosec, tp

    for r in scene.robots:
        js = got[f"/{r.name}/joint_states"]
        assert len(js) == len(keep)
        assert np.allclose([stamp(m.header) for _, _, m in js], tk, atol=TOL, rtol=0)
        assert all(list(m.name) == list(r.joint_names) for _, _, m in js)
        assert np.allclose([m.position for _, _, m in js], r.q[keep], atol=TOL, rtol=0)
        for field, a in (("velocity", r.dq), ("effort", r.tau)):
            vals = [getattr(m, field) for _, _, m in js]
            if a is None:
                assert all(len(v) == 0 for v in vals)
            else:
                assert np.allclose(vals, a[keep], atol=TOL, rtol=0)

    for f in scene.forces:
        owner = scene.robots[f.robot].name if f.robot is not None else f.name
        ws = got[f"/{owner}/wrench/{f.kind}"]
        assert len(ws) == len(keep)
        assert all(m.header.frame_id == "world" for _, _, m in ws)
        assert np.allclose([stamp(m.header) for _, _, m in ws], tk, atol=TOL, rtol=0)
        F = [[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for _, _, m in ws]
        assert np.allclose(F, f.vector[keep], atol=TOL, rtol=0)

    # /tf: one message per kept sample with every tool and body, plus the moving surfaces' frames
    frames: dict[str, list] = {}
    for _, _, msg in got.get("/tf", []):
        for tr in msg.transforms:
            assert tr.header.frame_id == "world"
            frames.setdefault(tr.child_frame_id, []).append(tr)
    expected = [(f"{r.name}/tool", r.tool) for r in scene.robots]
    expected += [(b.name, b.pose) for b in scene.bodies]
    for frame, poses in expected:
        trs = frames[frame]
        assert len(trs) == len(keep)
        assert np.allclose([stamp(tr.header) for tr in trs], tk, atol=TOL, rtol=0)
        p = [[tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z]
             for tr in trs]  # fmt: skip
        rot = tr_quats(trs)
        assert np.allclose(p, poses.p[keep], atol=TOL, rtol=0)
        assert np.allclose(rot, poses.quat[keep], atol=TOL, rtol=0)

    static = {tr.child_frame_id: tr for _, _, m in got.get("/tf_static", []) for tr in m.transforms}
    for r in scene.robots:
        tr = static[f"{r.name}/base"]
        assert np.allclose(
            [tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z],
            r.base[:3, 3], atol=TOL, rtol=0,
        )  # fmt: skip
    for s in scene.surfaces:
        if len(s.t) > 1:
            surf_tf = frames["surface"]
            assert np.allclose([stamp(tr.header) for tr in surf_tf], s.t, atol=TOL, rtol=0)
        else:
            surf_tf = [static["surface"]]
        assert len(surf_tf) == len(s.t)
        p = [[tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z]
             for tr in surf_tf]  # fmt: skip
        assert np.allclose(p, s.frame.p, atol=TOL, rtol=0)
        assert np.allclose(tr_quats(surf_tf), s.frame.quat, atol=TOL, rtol=0)
        marks = [m.markers[0] for _, _, m in got["/surface"]]
        assert len(marks) == len(s.t)
        assert np.allclose([stamp(mk.header) for mk in marks], s.t, atol=TOL, rtol=0)
        for j, mk in enumerate(marks):
            assert mk.type == 11  # TRIANGLE_LIST
            pts = [[p.x, p.y, p.z] for p in mk.points]
            assert np.allclose(pts, s.vertices[j][s.faces.reshape(-1)], atol=TOL, rtol=0)
    if scene.paths:
        ((_, _, pm),) = got["/desired_path"]
        for mk, path in zip(pm.markers, scene.paths, strict=True):
            assert mk.type == 4  # LINE_STRIP
            assert np.allclose([[p.x, p.y, p.z] for p in mk.points], path.points, atol=TOL)
    if scene.bodies:
        ((_, _, bm),) = got["/bodies"]
        for b in scene.bodies:  # drawn in the body's own tf frame
            mk = next(mk for mk in bm.markers if mk.header.frame_id == b.name)
            assert mk.type == {"box": 1, "sphere": 2, "cylinder": 3}[b.shape] and mk.frame_locked
            r = b.size[0]
            size = {"box": b.size, "sphere": (2 * r,) * 3, "cylinder": (2 * r, 2 * r, b.size[-1])}
            assert np.allclose([mk.scale.x, mk.scale.y, mk.scale.z], size[b.shape])


def tr_quats(trs):
    """(w, x, y, z) of transforms, as the scene holds them."""
    return [[tr.transform.rotation.w, tr.transform.rotation.x, tr.transform.rotation.y,
             tr.transform.rotation.z] for tr in trs]  # fmt: skip


# ------------------------------------------------------------------------------------ tests


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
@pytest.mark.parametrize("moving", [True, False])
def test_every_message_read_back_independently(tmp_path, fmt, moving):
    scene = make_scene(moving_surface=moving)
    name, read = READERS[fmt]
    out = export_scene(scene, tmp_path / name, fmt)
    assert out == tmp_path / name and out.exists()
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary left beside it
    msgs = read(out)
    check_scene(scene, msgs)
    stamps = [ns for _, _, ns, _ in msgs]
    assert stamps == sorted(stamps) and stamps[0] == 0  # t = 0 is stamp 0 s


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_rosbags_reader_opens_both(tmp_path, fmt):
    from rosbags.highlevel import AnyReader

    scene = make_scene(K=40)
    out = export_scene(scene, tmp_path / READERS[fmt][0], fmt)
    with AnyReader([out]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.start_time == 0
        q = [
            reader.deserialize(raw, c.msgtype).position
            for c, _, raw in reader.messages()
            if c.topic == "/robot1/joint_states"
        ]
    assert counts["/robot1/joint_states"] == 40 and counts["/tf"] == 40 + 4
    assert set(counts) == set(topics(scene))
    assert np.allclose(q, scene.robots[0].q, atol=TOL, rtol=0)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_rate_keeps_one_sample_per_bin(tmp_path, fmt):
    scene = make_scene(K=200)  # 1 kHz, 0.2 s
    keep = keep_indices(scene.t, 100.0)
    assert len(keep) == 20 and np.allclose(np.diff(scene.t[keep]), 0.01)
    msgs = READERS[fmt][1](export_scene(scene, tmp_path / READERS[fmt][0], fmt, rate_hz=100.0))
    check_scene(scene, msgs, keep=keep)  # the surface still at its own 4 times


def test_keep_indices_uneven_times():
    t = np.array([0.0, 0.004, 0.011, 0.012, 0.019, 0.031, 0.5])
    assert keep_indices(t, 100.0).tolist() == [0, 2, 5, 6]
    assert keep_indices(t, None).tolist() == list(range(7))
    with pytest.raises(CoforceError, match="--rate"):
        keep_indices(t, 0.0)


def test_overwrites_only_its_own_files(tmp_path):
    scene = make_scene(K=20)
    # a second export replaces the first
    bag = export_scene(scene, tmp_path / "bag", "rosbag2")
    export_scene(make_scene(K=30, seed=1), bag, "rosbag2")
    assert len(by_topic(read_rosbag2(bag))["/robot1/joint_states"]) == 30
    f = export_scene(scene, tmp_path / "a.mcap", "mcap")
    export_scene(make_scene(K=30, seed=1), f, "mcap")
    assert len(by_topic(read_mcap(f))["/robot1/joint_states"]) == 30
    # an empty folder is used; a folder of other files, or another file, is refused untouched
    (tmp_path / "empty").mkdir()
    export_scene(scene, tmp_path / "empty", "rosbag2")
    assert (tmp_path / "empty" / "metadata.yaml").is_file()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(CoforceError, match="other files"):
        export_scene(scene, tmp_path / "mine", "rosbag2")
    (tmp_path / "notes.mcap").write_text("not mcap")
    with pytest.raises(CoforceError, match="not an .mcap file"):
        export_scene(scene, tmp_path / "notes.mcap", "mcap")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    assert (tmp_path / "notes.mcap").read_text() == "not mcap"
    with pytest.raises(CoforceError, match="--format"):
        export_scene(scene, tmp_path / "x", "bag")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    assert main(["export", str(tmp_path / "nope"), "--format", "mcap"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope: no such run folder" in err[0]
    assert main(["export", str(tmp_path), "--format", "bag"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--format must be mcap or rosbag2" in err[0]
    assert main(["export", str(tmp_path), "--format", "mcap"]) == 2
    assert "no trajectory.h5" in capsys.readouterr().err


def test_cli_says_which_extra_is_missing(tmp_path, capsys, monkeypatch):
    import sys

    (tmp_path / "trajectory.h5").write_bytes(b"")
    monkeypatch.setitem(sys.modules, "rosbags.rosbag2", None)
    assert main(["export", str(tmp_path), "--format", "rosbag2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["coforce: error: coforce export needs rosbags and mcap: pip install '.[export]'"]


# ------------------------------------------------------------ one real run of each kind


def _cols(a, i, w):
    return None if a is None else a[:, w * i : w * (i + 1)]


#: per kind: the columns of robot i's joints in trajectory.h5 (name, width), its forces
#: (topic kind → h5 signal, width; "norm": the h5 signal is the force's magnitude) and the
#: tf frames whose translations h5 holds (frame → signal, width)
REAL = {
    "liu-arimoto-explicit": dict(
        joints=("q", "dq", "tau", 6),
        forces={"true": ("f", "norm"), "measured": ("f_meas", "norm"), "desired": ("f_d", "norm")},
        frames={"robot1/tool": ("p_WE", 3)},
    ),
    "cooperation-puma-explicit": dict(joints=("q", "dq", "tau", 6), forces={}, frames={}),
    "rigid-grasp-trapezoid": dict(
        joints=("x", None, None, 2),
        forces={"true": ("f", 2), "measured": ("f_meas", 2), "desired": ("f_des", 2)},
        frames={"robot{i}/tool": ("x", 2)},
    ),
    "dual-puma-box-move": dict(
        joints=("q", "dq", "tau", 6),
        forces={"true": ("f", 3), "measured": ("f_hat", 3)},
        frames={"box": ("box_p", 3)},
    ),
}


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
@pytest.mark.parametrize("name", list(REAL))
def test_real_run_against_its_trajectory(short_runs, tmp_path, fmt, name, capsys):
    import h5py

    from coforce.kinds.scene import load_scene

    folder = short_runs[name]
    out = tmp_path / READERS[fmt][0]
    assert main(["export", str(folder), "--format", fmt, "--out", str(out)]) == 0
    assert f"export: {out}" in capsys.readouterr().out
    msgs = READERS[fmt][1](out)
    scene = load_scene(folder)
    check_scene(scene, msgs)  # every message against the scene

    got = by_topic(msgs)  # and against trajectory.h5 itself
    spec = REAL[name]
    with h5py.File(folder / "trajectory.h5", "r") as h5:
        t = h5["t"][()]
        sig = {k: h5[k][()] for k in h5.keys()}
    K = len(t)
    n_robots = len(scene.robots)
    assert n_robots == (3 if name.startswith("rigid") else 1 if name.startswith("liu") else 2)
    qn, dqn, taun, w = spec["joints"]
    for i in range(n_robots):
        js = [m for _, _, m in got[f"/robot{i + 1}/joint_states"]]
        assert len(js) == K
        assert np.allclose([stamp(m.header) for m in js], t, atol=TOL, rtol=0)
        assert np.allclose([m.position for m in js], _cols(sig[qn], i, w), atol=TOL, rtol=0)
        for field, sname in (("velocity", dqn), ("effort", taun)):
            vals = [getattr(m, field) for m in js]
            if sname is None:
                assert all(len(v) == 0 for v in vals)
            else:
                assert np.allclose(vals, _cols(sig[sname], i, w), atol=TOL, rtol=0)
        for kind, (sname, width) in spec["forces"].items():
            ws = [m for _, _, m in got[f"/robot{i + 1}/wrench/{kind}"]]
            assert len(ws) == K
            assert np.allclose([stamp(m.header) for m in ws], t, atol=TOL, rtol=0)
            F = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in ws])
            if width == "norm":
                assert np.allclose(np.linalg.norm(F, axis=1), np.abs(sig[sname][:, 0]), atol=1e-9)
            else:
                assert np.allclose(F[:, :width], _cols(sig[sname], i, width), atol=TOL, rtol=0)
                assert np.all(F[:, width:] == 0.0)
    frames: dict[str, list] = {}
    for _, _, m in got["/tf"]:
        for tr in m.transforms:
            frames.setdefault(tr.child_frame_id, []).append(tr)
    for frame, (sname, width) in spec["frames"].items():
        for i in range(n_robots if "{i}" in frame else 1):
            trs = frames[frame.format(i=i + 1)]
            assert len(trs) == K
            p = np.array([[tr.transform.translation.x, tr.transform.translation.y,
                           tr.transform.translation.z] for tr in trs])  # fmt: skip
            assert np.allclose(p[:, :width], _cols(sig[sname], i, width), atol=TOL, rtol=0)


def test_a_new_run_removes_the_old_runs_exports(tmp_path, capsys):
    """A run again in the same folder does not keep the exports of the run it replaces."""
    args = ["run", "liu-arimoto-explicit", "--duration", "0.05", "--out", str(tmp_path)]
    assert main(args) == 0
    folder = tmp_path / "liu-arimoto-explicit"
    for fmt in ("mcap", "rosbag2"):
        assert main(["export", str(folder), "--format", fmt]) == 0
    assert (folder / "run.mcap").is_file() and (folder / "rosbag2" / "metadata.yaml").is_file()
    assert main(args) == 0
    assert not (folder / "run.mcap").exists() and not (folder / "rosbag2").exists()
    capsys.readouterr()
