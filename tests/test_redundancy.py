"""Tests of coforce.trajectories.redundancy: the desired joint motion of an arm with more joints
than its task has coordinates (the Panda, 7 joints, on 6-D and 5-D tasks; the UR5, 6 joints, on a
3-D task), checked against what the resolution promises, computed here independently (tool pose
by forward kinematics, J and J̇ from Pinocchio, the task's own derivatives):

- the task is followed: pose ("full"), position and tool z axis ("normal"), position ("free")
  within 1e-8 at every sample, while "normal" leaves the rotation about the tool axis free;
- the rows are one motion: q̇_d = dq_d/dt and q̈_d = dq̇_d/dt by central differences, and q̈_d
  is continuous (its largest step between samples is dt·|q⃛|);
- task consistency: J q̇_d = ẏ_d and J q̈_d + J̇ q̇_d = ÿ_d;
- the rest posture steers the self-motion; the joint-limit band holds a joint a posture pushes
  out; a task that needs a joint beyond its limit, one out of reach at the start and one leaving
  the reach along the way are one-line ModelErrors naming the joint and/or the time.

Accuracy of the central differences (grid step h = 1 ms). For a smooth motion
(q(t+h) − q(t−h))/2h = q̇ + (h²/6) q⃛ + O(h⁴ q⁽⁵⁾), the same for q̇ with q⁗; the leading term
(≈ 2e-6 and 8e-6 here) is removed with q⃛, q⁗ estimated from the q̈_d rows, and what remains is
the O(h⁴) rest (q⁽⁵⁾ ≲ 3e2 rad/s⁵ here: ≈ 1e-11) and the rows' own inconsistency: they are RK4
steps of (q, q̇) with q̈ = accel(t, q, q̇), whose local error is ≈ h⁵ λ⁴ |q̈| / 120 per step in
q̇ (≈ h⁵ λ³ |q̈| / 120 in q), λ = 20 rad/s the fastest rate of the resolution (the drift
feedback K_p = 400, K_d = 40), |q̈| ≲ 3 rad/s²: ≈ 4e-12 and 2e-13 per step, ≈ 2e-9 and 1e-10 in
a quotient over 2h. Tolerances DDQ_TOL = 1e-7 and DQ_TOL = 1e-8 (observed ≈ 1.6e-8 and 5e-10);
a row shifted by one sample would be off by h·q̈ ≈ 3e-3.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ModelError
from coforce.models.surfaces import TiltingPlane
from coforce.reproduce import extra_installed
from coforce.trajectories.redundancy import Resolution, posture_ik, resolved_rows
from coforce.trajectories.tasks import TaskSample, circle_on_tilting_plane, joint_trajectory

pytestmark = pytest.mark.skipif(
    not extra_installed("robots"),
    reason="example-robot-data is not installed (pip install '.[robots]')",
)
# the module fixtures below are built once, in one xdist worker
shared = pytest.mark.xdist_group("test_redundancy")

DT = 1e-3
DURATION = 1.0
TASK_TOL = 1e-8  # the tool on the task [m, rad]
DQ_TOL, DDQ_TOL = 1e-8, 1e-7  # central differences after their h²/6 term (module docstring)
FOLLOW_TOL = Resolution().follow_tol


def _zoo():
    from coforce.models.zoo import MODELS, load_model

    return MODELS, load_model


@pytest.fixture(scope="module")
def panda():
    return _zoo()[1]("panda")


@pytest.fixture(scope="module")
def ur5():
    return _zoo()[1]("ur5")


@pytest.fixture(scope="module")
def panda_rest():
    return np.array(_zoo()[0]["panda"].q_rest)


@pytest.fixture(scope="module")
def plane():
    return TiltingPlane(center=(0.5, 0.0, 0.3), b0=(1.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def rest_turned(panda_rest):
    """The Panda's rest posture with the hand turned by 1 rad about its axis (joint 7): what
    "normal" may follow and "full" may not."""
    r = panda_rest.copy()
    r[6] += 1.0
    return r


def _rows(traj, count):
    return tuple(np.array(x) for x in zip(*((s.q, s.dq, s.ddq) for s in map(traj.at, _ts(count)))))


def _ts(count):
    return [k * DT for k in range(count)]


def _resolved(robot, task, mode, q_guess, q_rest):
    traj = joint_trajectory(
        robot,
        task,
        duration_s=DURATION,
        dt_s=DT,
        q_guess=q_guess,
        f_d=[10.0],
        orientation=mode,
        q_rest=q_rest,
        chunk=10**9,  # all solved at build
    )
    count = int(round(DURATION / DT)) + 1
    Q, D, A = _rows(traj, count)
    mode = mode or ("free" if task(0.0).R is None else "full")  # joint_trajectory's default
    return SimpleNamespace(robot=robot, task=task, mode=mode, Q=Q, D=D, A=A)


@pytest.fixture(scope="module")
def full(panda, plane, panda_rest, rest_turned):
    task = circle_on_tilting_plane(plane, radius_m=0.07, omega_rad_s=np.pi)
    return _resolved(panda, task, "full", panda_rest, rest_turned)


@pytest.fixture(scope="module")
def normal(panda, plane, panda_rest, rest_turned):
    task = circle_on_tilting_plane(plane, radius_m=0.07, omega_rad_s=np.pi)
    return _resolved(panda, task, "normal", panda_rest, rest_turned)


@pytest.fixture(scope="module")
def free(ur5, plane):
    task = circle_on_tilting_plane(plane, radius_m=0.07, omega_rad_s=np.pi, orient=False)
    rest = np.array(_zoo()[0]["ur5"].q_rest)
    return _resolved(ur5, task, None, rest, rest)  # default mode: "free" (the task has no R)


def _cross(a, b) -> np.ndarray:  # a × b (numpy's cross is slow on 3-vectors)
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _tool_errors(robot, task, Q):
    """Per sample: position error [m], tool z-axis error, rotation error log(R_d Rᵀ) [rad], and
    the angle about the tool z axis from R_d to R [rad] (meaningful when the z axes agree)."""
    data = robot.new_data()
    out = []
    for k, q in enumerate(Q):
        s = task(k * DT)
        M = robot.ee_pose(data, q)
        p, R = M.translation, M.rotation
        e_p = float(np.max(np.abs(s.p - p)))
        if s.R is None:
            out.append((e_p, np.nan, np.nan, np.nan))
            continue
        e_z = float(np.max(np.abs(s.R[:, 2] - R[:, 2])))
        e_R = float(np.max(np.abs(pin.log3(s.R @ R.T))))
        rel = s.R.T @ R
        out.append((e_p, e_z, e_R, float(np.arctan2(rel[1, 0], rel[0, 0]))))
    return np.array(out)


# ---------------------------------------------------------------- the task is followed


@shared
def test_full_follows_the_tool_pose(full):
    err = _tool_errors(full.robot, full.task, full.Q)
    assert err[:, 0].max() <= TASK_TOL and err[:, 2].max() <= TASK_TOL, err.max(axis=0)


@shared
def test_normal_follows_position_and_tool_axis_and_frees_the_rotation_about_it(
    normal, full, rest_turned
):
    err = _tool_errors(normal.robot, normal.task, normal.Q)
    assert err[:, 0].max() <= TASK_TOL and err[:, 1].max() <= TASK_TOL, err.max(axis=0)
    # the same rest posture (hand turned by 1 rad): "full" holds the hand, "normal" lets it turn
    # to the posture, about the tool axis only: the hand's joint sits at its rest value
    angle = err[:, 3]
    assert np.max(np.abs(angle)) > 1e-2 and np.ptp(angle) > 1e-2, (angle[0], angle[-1])
    assert np.max(np.abs(normal.Q[:, 6] - rest_turned[6])) < 0.1
    assert np.min(np.abs(full.Q[:, 6] - rest_turned[6])) > 0.5


@shared
def test_free_follows_the_position_on_a_six_joint_arm(free):
    assert free.robot.n == 6
    err = _tool_errors(free.robot, free.task, free.Q)
    assert err[:, 0].max() <= TASK_TOL, err[:, 0].max()


# ---------------------------------------------------------------- the rows are one motion


@shared
@pytest.mark.parametrize("which", ["full", "normal", "free"])
def test_rows_are_derivatives_of_each_other(which, request):
    r = request.getfixturevalue(which)
    h = DT
    Q, D, A = r.Q, r.D, r.A
    jerk = (A[2:] - A[:-2]) / (2 * h)  # q⃛ at samples 1 … K−2
    snap = (A[2:] - 2 * A[1:-1] + A[:-2]) / h**2  # q⁗
    dq_fd = (Q[2:] - Q[:-2]) / (2 * h)
    ddq_fd = (D[2:] - D[:-2]) / (2 * h)
    # the leading error of the central differences is what the q̈_d rows say it is ...
    res_dq = dq_fd - D[1:-1] - h * h / 6 * jerk
    res_ddq = ddq_fd - A[1:-1] - h * h / 6 * snap
    assert np.max(np.abs(res_dq)) <= DQ_TOL, np.max(np.abs(res_dq))
    assert np.max(np.abs(res_ddq)) <= DDQ_TOL, np.max(np.abs(res_ddq))
    # ... and a small one: the rows agree to (h²/6)·max|q⃛| (resp. q⁗) + the O(h⁴) rest
    assert np.max(np.abs(dq_fd - D[1:-1])) <= h * h / 6 * np.max(np.abs(jerk)) + DQ_TOL
    assert np.max(np.abs(ddq_fd - A[1:-1])) <= h * h / 6 * np.max(np.abs(snap)) + DDQ_TOL
    assert np.max(np.abs(D)) > 1e-2 and np.max(np.abs(A)) > 1e-1  # the arm moves


@shared
@pytest.mark.parametrize("which", ["full", "normal", "free"])
def test_ddq_is_continuous(which, request):
    """The largest step of q̈_d between consecutive samples is dt·|q⃛|, with |q⃛| estimated over
    10 samples: a jump J in q̈_d would show whole in one step and as J/10 in the estimate."""
    A = request.getfixturevalue(which).A
    m = 10
    jerk_max = np.max(np.abs(A[m:] - A[:-m])) / (m * DT)
    step_max = np.max(np.abs(np.diff(A, axis=0)))
    assert step_max <= 2.0 * DT * jerk_max, (step_max, DT * jerk_max)


@shared
@pytest.mark.parametrize("which", ["full", "normal", "free"])
def test_task_velocity_and_acceleration_are_consistent(which, request):
    """y = [p; R] (full), [p; z] (normal, ż = ω × z), p (free): J q̇_d = ẏ_d, J q̈_d + J̇ q̇_d =
    ÿ_d, from the tool's twist [v; ω] = J₆ q̇ and [a; ω̇] = J₆ q̈ + J̇₆ q̇ (world-aligned)."""
    r = request.getfixturevalue(which)
    robot, data = r.robot, r.robot.new_data()
    worst_v = worst_a = 0.0
    for k in range(len(r.Q)):
        s = r.task(k * DT)
        J6, dJ6 = robot.ee_jacobian6_rate(data, r.Q[k], r.D[k])
        R = data.oMf[robot.ee_id].rotation
        nu = J6 @ r.D[k]
        acc = J6 @ r.A[k] + dJ6 @ r.D[k]
        v, w, a, dw = nu[:3], nu[3:], acc[:3], acc[3:]
        if r.mode == "free":
            got_v, want_v, got_a, want_a = v, s.v, a, s.a
        elif r.mode == "full":
            got_v, want_v = nu, np.concatenate([s.v, s.w])
            got_a, want_a = acc, np.concatenate([s.a, s.dw])
        else:
            z, zd = R[:, 2], s.R[:, 2]
            got_v = np.concatenate([v, _cross(w, z)])
            want_v = np.concatenate([s.v, _cross(s.w, zd)])
            got_a = np.concatenate([a, _cross(dw, z) + _cross(w, _cross(w, z))])
            want_a = np.concatenate([s.a, _cross(s.dw, zd) + _cross(s.w, _cross(s.w, zd))])
        worst_v = max(worst_v, float(np.max(np.abs(got_v - want_v))))
        worst_a = max(worst_a, float(np.max(np.abs(got_a - want_a))))
    assert worst_v <= 1e-8 and worst_a <= 1e-6, (worst_v, worst_a)


# ---------------------------------------------------------------- posture and joint limits


@shared
def test_the_rest_posture_steers_the_self_motion(full):
    """From the same start, rest postures on either side of it along the self-motion (the null
    direction of J at the start): each run follows the task and ends nearer its own rest."""
    robot, task = full.robot, full.task
    q0 = full.Q[0]
    null = np.linalg.svd(robot.ee_jacobian6(robot.new_data(), q0))[2][-1]
    rests = {"a": q0 + 0.3 * null, "b": q0 - 0.3 * null}
    count = 801
    end = {}
    for name, rest in rests.items():
        Q = np.array(
            [
                q
                for q, _, _ in resolved_rows(
                    robot, task, "full", dt_s=DT, count=count, q0=q0, q_rest=rest
                )
            ]
        )
        err = _tool_errors(robot, task, Q)
        assert err[:, 0].max() <= TASK_TOL and err[:, 2].max() <= TASK_TOL
        end[name] = Q[-1]
    dist = {(run, rest): np.linalg.norm(end[run] - rests[rest]) for run in end for rest in rests}
    assert dist["a", "a"] < dist["a", "b"] and dist["b", "b"] < dist["b", "a"], dist
    assert np.linalg.norm(end["a"] - end["b"]) > 0.1  # the self-motions differ
    # and each moved toward its rest along the self-motion, from the common start
    assert (end["a"] - q0) @ null > 0.05 and (end["b"] - q0) @ null < -0.05


def _rows_until_error(robot, task, mode, q0, q_rest, count, res=Resolution()):
    rows = []
    with pytest.raises(ModelError) as info:
        for row in resolved_rows(
            robot, task, mode, dt_s=DT, count=count, q0=q0, q_rest=q_rest, res=res
        ):
            rows.append(row)
    return rows, str(info.value)


def _check_limit_message(robot, rows, msg):
    """The message names the joint that the last row's motion carries past its limit within the
    next step, and the time of that next sample (one line)."""
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q, dq, a = rows[-1]
    ahead = q + DT * dq + 0.5 * DT * DT * a
    beyond = np.flatnonzero((ahead < lo) | (ahead > hi))
    assert len(beyond) == 1, (ahead, lo, hi)
    j = int(beyond[0])
    t = len(rows) * DT
    assert "\n" not in msg
    m = re.search(r"leaves joint (\d+)'s limits .* at t = ([-+0-9.e]+) s", msg)
    assert m is not None, msg
    assert int(m.group(1)) == j + 1, msg
    assert float(m.group(2)) == pytest.approx(t, abs=1e-3 * t), msg
    assert f"{lo[j]:.4g}" in msg and f"{hi[j]:.4g}" in msg


@shared
def test_limit_band_holds_a_joint_the_posture_pushes_out(normal):
    """The rest posture asks joint 7 for 3 rad beyond its upper limit; with "normal" it is free
    (the hand's turn). With the band the joint stops inside its limit, the task still followed;
    without it (limit_k = 0) the joint leaves and the ModelError names joint 7 and the time."""
    robot, task = normal.robot, normal.task
    q0 = normal.Q[0]
    hi = robot.model.upperPositionLimit
    lo = robot.model.lowerPositionLimit
    rest = q0.copy()
    rest[6] = hi[6] + 3.0
    count = 601  # it reaches the band at ≈ 0.3 s, and the limit at ≈ 0.5 s without the band
    rows = list(resolved_rows(robot, task, "normal", dt_s=DT, count=count, q0=q0, q_rest=rest))
    Q = np.array([q for q, _, _ in rows])
    band = Resolution().limit_band * (hi - lo)
    assert Q[:, 6].max() > hi[6] - band[6]  # it went into the band ...
    assert np.all(Q <= hi + 1e-9) and np.all(Q >= lo - 1e-9)  # ... and no further than the limit
    err = _tool_errors(robot, task, Q)
    assert err[:, 0].max() <= TASK_TOL and err[:, 1].max() <= TASK_TOL
    rows, msg = _rows_until_error(
        robot, task, "normal", q0, rest, count, res=Resolution(limit_k=0.0)
    )
    _check_limit_message(robot, rows, msg)
    assert "joint 7's" in msg


def test_a_task_needing_a_joint_beyond_its_limit_names_the_joint_and_time(panda, panda_rest):
    """The hand held in place and turned about the vertical at 6 rad/s: within a turn some joint
    (the hand's, joint 7) runs out of range."""
    data = panda.new_data()
    M = panda.ee_pose(data, panda_rest)
    p0, R0 = M.translation.copy(), M.rotation.copy()
    w = 6.0

    def spin(t):
        c, s = np.cos(w * t), np.sin(w * t)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return TaskSample(p0, np.zeros(3), np.zeros(3), Rz @ R0, np.array([0, 0, w]), np.zeros(3))

    q0 = posture_ik(panda, spin(0.0), "full", q_guess=panda_rest, q_rest=panda_rest)
    rows, msg = _rows_until_error(panda, spin, "full", q0, panda_rest, 2001)
    assert 0.1 < len(rows) * DT < 2.0
    _check_limit_message(panda, rows, msg)
    # it was followed up to there
    err = _tool_errors(panda, spin, np.array([q for q, _, _ in rows]))
    assert err[:, 0].max() <= TASK_TOL and err[:, 2].max() <= TASK_TOL


def test_a_start_out_of_reach_is_a_one_line_error(panda, panda_rest):
    far = TiltingPlane(center=(1.5, 0.0, 0.3), b0=(1.0, 0.0, 0.0))
    task = circle_on_tilting_plane(far, radius_m=0.07, omega_rad_s=np.pi)
    with pytest.raises(ModelError) as info:
        joint_trajectory(panda, task, duration_s=0.5, dt_s=DT, q_guess=panda_rest, f_d=[10.0])
    msg = str(info.value)
    assert "\n" not in msg
    assert "inverse kinematics of panda did not reach the task's start" in msg
    assert str(np.round(task(0.0).p, 4).tolist()) in msg


def test_a_path_leaving_the_reach_names_the_time(panda, panda_rest):
    """The hand pulled straight out from the rest pose at 4 m/s²: the arm stretches, the
    damping near the singularity gives way to task error, and the ModelError names the first
    sample whose error exceeds follow_tol (all rows before it within it)."""
    data = panda.new_data()
    M = panda.ee_pose(data, panda_rest)
    p0 = M.translation.copy()
    acc = 4.0
    ex = np.array([1.0, 0.0, 0.0])

    def out(t):
        return TaskSample(p0 + 0.5 * acc * t * t * ex, acc * t * ex, acc * ex)

    rows, msg = _rows_until_error(panda, out, "free", panda_rest, panda_rest, 2001)
    t = len(rows) * DT
    assert "\n" not in msg
    m = re.search(r"cannot be followed at t = ([-+0-9.e]+) s: task error ([-+0-9.e]+)", msg)
    assert m is not None, msg
    assert float(m.group(1)) == pytest.approx(t, abs=1e-3 * t)
    assert float(m.group(2)) > FOLLOW_TOL
    err = _tool_errors(panda, out, np.array([q for q, _, _ in rows]))
    assert err[:, 0].max() <= FOLLOW_TOL
    assert np.linalg.norm(out(t).p - p0) > 0.3  # it went a long way out first
