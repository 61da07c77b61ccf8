"""Tests of the task evaluated for a block of times (coforce.trajectories.tasks.task_block and
the paper's task's ``block``), which the square arm's kernel takes.

What is checked, against the task's own per-time calls:
- the paper's circle on the tilting plane: ``block(ts)`` is ``task(t)`` time by time (with and
  without orientation, a phase, a plane of one's own whose normal is its own);
- ``task_block`` of a task without ``block``: the same arrays as the calls; what the task
  raises at some time comes back with the samples before it, and the rows of a trajectory are
  given up to that sample before the error.
"""

from __future__ import annotations

import numpy as np
import pytest

from coforce.models.surfaces import TiltingPlane
from coforce.trajectories.tasks import (
    TaskSample,
    circle_on_tilting_plane,
    joint_trajectory,
    task_block,
)

FIELDS = ("p", "v", "a", "R", "w", "dw")


class _OwnNormal(TiltingPlane):
    """A plane whose normal is computed by its own method (the block then asks it per time)."""

    def normal(self, t):
        n, dn, ddn = super().normal(t)
        return n.copy(), dn.copy(), ddn.copy()


@pytest.mark.parametrize("orient", [True, False])
@pytest.mark.parametrize("own", [False, True])
def test_circle_block_is_the_task_time_by_time(plane, orient, own):
    if own:
        import dataclasses

        plane = _OwnNormal(**{f.name: getattr(plane, f.name) for f in dataclasses.fields(plane)})
    task = circle_on_tilting_plane(
        plane, radius_m=0.07, omega_rad_s=np.pi, phase_rad=0.4, orient=orient
    )
    ts = np.arange(0, 700) * 3e-3
    blk = task.block(ts)
    for name in FIELDS:
        got = getattr(blk, name)
        if not orient and name in ("R", "w", "dw"):
            assert got is None
            continue
        want = np.array([getattr(task(t), name) for t in ts])
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15, err_msg=name)


def _plain(t):
    """A task without a block method: a point moving along x (chosen)."""
    z = np.zeros(3)
    return TaskSample(
        np.array([0.5 + 0.1 * t, 0.1, 0.3]), np.array([0.1, 0, 0]), z, R=np.eye(3), w=z, dw=z
    )


def test_task_block_of_a_plain_task_is_its_calls():
    ts = np.arange(10) * 0.01
    P, V, A, R, W, dW, exc = task_block(_plain, ts, 6)
    assert exc is None
    for got, name in zip((P, V, A, R, W, dW), FIELDS):
        np.testing.assert_array_equal(got, np.array([getattr(_plain(t), name) for t in ts]))
    P3, _, _, R3, _, _, _ = task_block(_plain, ts, 3)  # position only: no orientation
    np.testing.assert_array_equal(P3, P)
    assert not np.any(R3)


class _Stop(Exception):
    pass


def test_what_a_task_raises_comes_after_the_rows_before_it(puma):
    """A task that raises at t ≥ 0.1 s: task_block returns the samples before it with the
    exception; the trajectory gives every row before that sample, then raises it."""
    data = puma.new_data()
    M = puma.ee_pose(data, np.array([0.357, 1.513, -3.544, -0.629, -0.433, 0.841]))
    z = np.zeros(3)

    def task(t):
        if t >= 0.1 - 1e-12:
            raise _Stop(f"no task at t = {t:.3g}")
        return TaskSample(M.translation.copy(), z, z, R=M.rotation.copy(), w=z, dw=z)

    P, *_, exc = task_block(task, np.arange(300) * 1e-3, 6)
    assert len(P) == 100 and isinstance(exc, _Stop)
    traj = joint_trajectory(
        puma, task, duration_s=0.3, dt_s=1e-3, q_guess=[0.357, 1.513, -3.544, -0.629, -0.433, 0.841],
        f_d=[1.0], chunk=1,
    )  # fmt: skip
    for k in range(100):
        traj.at(k * 1e-3)
    with pytest.raises(_Stop, match="no task at t = 0.1"):
        traj.at(0.1)
