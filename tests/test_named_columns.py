"""Named columns of stacked signals: trajectory.h5's dataset attribute ``names``
(``robot1/joint1`` … ``robot2/joint6``, ``robot1/x``, ``robot1/y`` …), written and read back."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from coforce.kinds.scene import load_scene
from coforce.results.run_folder import RunFolder, read_trajectory
from coforce.results.trajectory import Trajectory, robot_columns

#: per multi-robot kind: the signals with the robots stacked, and each robot's columns
STACKED = {
    "cooperation-puma-explicit": {k: "joints" for k in ("q", "dq", "q_d", "tau")},
    "rigid-grasp-trapezoid": {
        **{k: ("x", "y") for k in ("x", "x_des", "F", "f", "f_meas", "f_des")},
        "contact_angle_deg": ("contact_angle_deg",),
    },
    "dual-puma-box-move": {
        **{k: "joints" for k in ("q", "dq", "tau")},
        **{k: ("x", "y", "z") for k in ("x", "x_des", "f", "f_hat", "z")},
        **{k: ("fx", "fy", "fz", "tx", "ty", "tz") for k in ("wrench_true", "wrench_meas")},
    },
}


def test_names_round_trip(tmp_path):
    tr = Trajectory(
        np.arange(3.0), {"q": np.zeros((3, 4)), "V": np.ones(3)}, {"q": "rad", "V": "J"}
    ).name_stacked({"q": [("a", "b"), ("c", "d")], "missing": [("x",)]})
    assert tr.names == {"q": ["robot1/a", "robot1/b", "robot2/c", "robot2/d"]}
    assert tr.truncated(2).names == tr.names
    folder = RunFolder.create(tmp_path, "names", scenario_raw={}, seed=0)
    folder.write_trajectory(tr)
    back = read_trajectory(folder.path / "trajectory.h5")
    assert back.names == tr.names and "V" not in back.names
    with h5py.File(folder.path / "trajectory.h5") as h5:
        assert "names" not in h5["V"].attrs
    with pytest.raises(ValueError, match="'q': 4 columns, 6 names"):
        tr.name_stacked({"q": [("a", "b", "c")] * 2})


def test_robot_columns():
    assert robot_columns([("x", "y")] * 3) == [
        f"robot{i}/{c}" for i in (1, 2, 3) for c in ("x", "y")
    ]


@pytest.mark.parametrize("name", list(STACKED))
def test_short_runs_name_their_stacked_columns(short_runs, name):
    folder = short_runs[name]
    scene = load_scene(folder)
    tr = read_trajectory(folder / "trajectory.h5")
    n = len(scene.robots)
    assert n >= 2
    for sig, cols in STACKED[name].items():
        names = tr.names.get(sig)
        assert names is not None, f"{name}: {sig} has no names"
        assert len(names) == tr[sig].shape[-1]
        if cols == "joints":
            expected = robot_columns([r.joint_names for r in scene.robots])
        else:
            expected = robot_columns([cols] * n)
        assert names == expected, sig
    # the names say which columns are whose: robot i's joint columns are its joints' q
    key = "x" if name.startswith("rigid") else "q"
    for i, r in enumerate(scene.robots):
        idx = [j for j, c in enumerate(tr.names[key]) if c.startswith(f"{r.name}/")]
        assert np.array_equal(tr[key][:, idx], r.q)
    # the single robot's signals and the shared ones are not stacked: no names
    assert "V" not in tr.names


def test_one_arm_run_has_no_stacked_names(short_runs):
    tr = read_trajectory(short_runs["liu-arimoto-explicit"] / "trajectory.h5")
    assert tr.names == {}
