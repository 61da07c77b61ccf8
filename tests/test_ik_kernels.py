"""Tests of coforce.trajectories.ik_kernels (Newton IK and the square arm's q̇_d, q̈_d), on
the Python path (Pinocchio's frame) and the compiled path (coforce.models.rbd's frame).

What is checked, against independent references:
- log3 is Pinocchio's log3 on random rotations (small angles, generic, near π), and exp3 of it
  gives the rotation back, also at and just below θ = π;
- Newton reaches random reachable poses of the PUMA 560 (the pose of a random q, from a start
  0.1 rad away): Pinocchio's forward kinematics of the result has the pose to 1e-12, and the
  compiled and Python paths agree to 1e-10 (also position only, on a 3-joint arm);
- the rows of the paper's task: Pinocchio's kinematics puts the tool on the task (pose to
  1e-12, J q̇_d = V_d, J q̈_d + J̇ q̇_d = A_d), q̇_d and q̈_d are the central differences of the
  q_d and q̇_d samples (to O(h²)), and both paths give the same rows;
- the refusals are the same one-line errors on both paths, naming the sample: a singular
  configuration, joint limits, non-convergence, a non-finite task.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ModelError
from coforce.models.robot import Robot
from coforce.trajectories import ik_kernels
from coforce.trajectories.ik import ik_backend, solve_ik
from coforce.trajectories.tasks import TaskSample, circle_on_tilting_plane, joint_trajectory

numba = pytest.importorskip("numba")

GUESS = np.array([0.357, 1.513, -3.544, -0.629, -0.433, 0.841])  # the paper's branch
PATHS = ["python", "compiled"]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _kernels(path):
    from coforce.kernels import compiled

    return ik_kernels if path == "python" else compiled("coforce.trajectories.ik_kernels")


def _rotations(rng, thetas):
    out = []
    for th in thetas:
        a = rng.normal(size=3)
        out.append(pin.exp3(th * a / np.linalg.norm(a)))
    return out


@pytest.mark.parametrize("path", PATHS)
def test_log3_is_pinocchios(path):
    kern = _kernels(path)
    rng = np.random.default_rng(3)
    thetas = np.concatenate(
        [
            [0.0, 1e-9, 1e-5, 9.99e-4, 1.001e-3],
            rng.uniform(0, np.pi, 40),
            np.pi - np.array([1.1e-3, 0.99e-3, 1e-4, 1e-6]),
        ]
    )
    for R in _rotations(rng, thetas):
        w = kern.log3(R)
        assert np.max(np.abs(w - pin.log3(R))) < 1e-10, (w, pin.log3(R))
    for R in _rotations(rng, [np.pi, np.pi - 1e-9, np.pi - 1e-7]):  # ±a both valid at θ = π
        w = kern.log3(R)
        assert np.linalg.norm(w) <= np.pi + 1e-12
        assert np.max(np.abs(pin.exp3(w) - R)) < 1e-9


def _three_joint_arm(puma: Robot) -> Robot:
    """The PUMA 560 with its wrist locked at zero: 3 joints for the tool position."""
    model = pin.buildReducedModel(puma.model, [4, 5, 6], pin.neutral(puma.model))
    return Robot(model, puma.ee_frame, name="puma560-arm")


def _reachable(robot, rng, count):
    """(q_true, start) pairs: random joint angles in ±2 rad away from singular configurations
    (σ_min/σ_max of J above 1e-2; chosen), starts 0.1 rad away."""
    data, n, m = robot.new_data(), robot.n, min(robot.n, 6)
    out = []
    while len(out) < count:
        q = rng.uniform(-2.0, 2.0, n)
        sv = np.linalg.svd(robot.ee_jacobian6(data, q)[:m], compute_uv=False)
        if sv[-1] > 1e-2 * sv[0]:
            out.append((q, q + rng.uniform(-0.1, 0.1, n)))
    return out


@pytest.mark.parametrize("m", [6, 3])
def test_newton_reaches_random_poses_on_both_paths_alike(puma, m):
    robot = puma if m == 6 else _three_joint_arm(puma)
    rng = np.random.default_rng(7)
    data = robot.new_data()
    (py, A_py, _), (cp, A_cp, why) = ik_backend(robot, "python"), ik_backend(robot, "compiled")
    assert cp is not ik_kernels and why is None
    worst = 0.0
    for q_true, start in _reachable(robot, rng, 30):
        M = robot.ee_pose(data, q_true)
        p, R = M.translation.copy(), M.rotation.copy()
        out = {}
        for kern, A in ((py, A_py), (cp, A_cp)):
            q, J, err, status = kern.newton(A, start, p, R, m, 1e-12, 50)
            assert status == ik_kernels.OK and err < 1e-12
            Mq = robot.ee_pose(data, q)  # Pinocchio's forward kinematics, not the kernel's
            assert np.max(np.abs(Mq.translation - p)) < 1e-12
            if m == 6:
                assert np.max(np.abs(pin.log3(R @ Mq.rotation.T))) < 1e-12
            assert np.max(np.abs(J - robot.ee_jacobian6(data, q)[:m])) < 1e-12
            out[kern] = q
        worst = max(worst, float(np.max(np.abs(out[py] - out[cp]))))
    assert worst < 1e-10, worst


def test_solve_ik_raises_when_out_of_reach(puma):
    with pytest.raises(ModelError, match=r"^inverse kinematics did not converge \(residual"):
        solve_ik(puma, None, GUESS, np.array([5.0, 0.0, 0.0]), np.eye(3))


@pytest.fixture(scope="module")
def paper_task(plane):
    return circle_on_tilting_plane(plane, radius_m=0.07, omega_rad_s=np.pi)


@pytest.fixture(scope="module")
def rows(puma, paper_task):
    """Rows of 0.6 s of the paper's task at 1 ms on both paths (chunks of 100: several blocks)."""
    K, h = 601, 1e-3
    out = {}
    for path in PATHS:
        traj = joint_trajectory(
            puma,
            paper_task,
            duration_s=(K - 1) * h,
            dt_s=h,
            q_guess=GUESS,
            f_d=[10.0],
            chunk=100,
            inner_loop=path,
        )
        out[path] = [
            np.array(x) for x in zip(*((s.q, s.dq, s.ddq) for s in map(traj.at, np.arange(K) * h)))
        ]
    return out, h


def test_both_paths_give_the_same_rows(rows):
    out, _ = rows
    for a, b in zip(out["python"], out["compiled"]):
        assert np.max(np.abs(a - b)) < 1e-10 * max(1.0, np.max(np.abs(a)))


@pytest.mark.parametrize("path", PATHS)
def test_rows_follow_the_task(puma, paper_task, rows, path):
    (Q, DQ, DDQ), h = rows[0][path], rows[1]
    model, data = puma.model, puma.new_data()
    for k in range(0, len(Q), 37):
        s = paper_task(k * h)
        pin.computeJointJacobiansTimeVariation(model, data, Q[k], DQ[k])
        M = pin.updateFramePlacement(model, data, puma.ee_id)
        J = pin.getFrameJacobian(model, data, puma.ee_id, LWA)
        Jd = pin.getFrameJacobianTimeVariation(model, data, puma.ee_id, LWA)
        assert np.max(np.abs(M.translation - s.p)) < 1e-12
        assert np.max(np.abs(pin.log3(s.R @ M.rotation.T))) < 1e-12
        assert np.max(np.abs(J @ DQ[k] - np.concatenate([s.v, s.w]))) < 1e-11
        A = np.concatenate([s.a, s.dw])
        assert np.max(np.abs(J @ DDQ[k] + Jd @ DQ[k] - A)) < 1e-10


@pytest.mark.parametrize("path", PATHS)
def test_rates_are_the_finite_differences_of_the_samples(rows, path):
    """Central differences: (q_{k+1} − q_{k−1})/2h = q̇_k + h²/6 q⃛ + …, a few 1e-5 of the
    scale here; a q̇_d off by a factor or a sign fails by orders of magnitude."""
    (Q, DQ, DDQ), h = rows[0][path], rows[1]
    for x, dx in ((Q, DQ), (DQ, DDQ)):
        fd = (x[2:] - x[:-2]) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(dx))))
        assert np.max(np.abs(fd - dx[1:-1])) < 1e-4 * scale


def _refusal(robot, task, path):
    """The one-line error of 0.5 s of ``task`` at 1 ms (each chunk solved as it is asked for)."""
    with pytest.raises(ModelError) as exc:
        traj = joint_trajectory(
            robot, task, duration_s=0.5, dt_s=1e-3, q_guess=GUESS, f_d=[1.0], inner_loop=path
        )
        for k in range(501):
            traj.at(k * 1e-3)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def _held(pose_of_t):
    """A task holding the pose pose_of_t(t) = (p, R) at rest."""

    def task(t):
        p, R = pose_of_t(t)
        z = np.zeros(3)
        return TaskSample(np.asarray(p, float), z, z, R=np.asarray(R, float), w=z, dw=z)

    return task


@pytest.mark.parametrize("path", PATHS)
def test_a_singular_configuration_names_the_time(puma, path):
    """The wrist turned through q5 = 0 (the PUMA's wrist singularity, joints 4 and 6 aligned):
    the error names the first sample at which Pinocchio's J has σ_min/σ_max below 1e-4."""
    data = puma.new_data()

    def q_of(t):  # q5 from −0.433 to +0.1 rad over 0.5 s (chosen), the rest at the guess
        q = GUESS.copy()
        q[4] = -0.433 + 0.533 * t / 0.5
        return q

    poses = {}

    def pose(t):
        if t not in poses:
            M = puma.ee_pose(data, q_of(t))
            poses[t] = (M.translation.copy(), M.rotation.copy())
        return poses[t]

    ratio = []
    for k in range(501):
        sv = np.linalg.svd(puma.ee_jacobian6(data, q_of(k * 1e-3)), compute_uv=False)
        ratio.append(sv[-1] / sv[0])
    k_sing = int(np.argmax(np.array(ratio) < 1e-4))
    assert 0 < k_sing < 500
    msg = _refusal(puma, _held(pose), path)
    assert msg.startswith(
        f"desired trajectory passes a singular configuration at t = {k_sing * 1e-3:.4g} s"
    ), msg


@pytest.mark.parametrize("path", PATHS)
def test_joint_limits_name_the_joint_and_time(puma, path):
    """Joint 1 driven from the guess to 0.05 rad beyond its upper limit over 0.5 s: the error
    names the joint and the first sample beyond the limit."""
    data = puma.new_data()
    hi = puma.model.upperPositionLimit[0]
    assert np.isfinite(hi)

    def q_of(t):
        q = GUESS.copy()
        q[0] = GUESS[0] + (hi + 0.05 - GUESS[0]) * t / 0.5
        return q

    def pose(t):
        M = puma.ee_pose(data, q_of(t))
        return M.translation.copy(), M.rotation.copy()

    k_out = next(k for k in range(501) if q_of(k * 1e-3)[0] > hi + 1e-9)
    msg = _refusal(puma, _held(pose), path)
    assert msg.startswith("the desired trajectory leaves joint 1's limits"), msg
    assert f"at t = {k_out * 1e-3:.4g} s" in msg, msg


@pytest.mark.parametrize("path", PATHS)
def test_out_of_reach_does_not_converge(puma, path):
    data = puma.new_data()
    M = puma.ee_pose(data, GUESS)
    task = _held(lambda t: (M.translation * (1.0 if t < 0.1 else 10.0), M.rotation))
    msg = _refusal(puma, task, path)
    assert msg.startswith("inverse kinematics did not converge (residual"), msg


@pytest.mark.parametrize("path", PATHS)
def test_a_non_finite_task_velocity_is_refused(puma, path):
    data = puma.new_data()
    M = puma.ee_pose(data, GUESS)
    z = np.zeros(3)

    def task(t):
        v = np.full(3, np.nan) if t >= 0.25 else z
        return TaskSample(M.translation.copy(), v, z, R=M.rotation.copy(), w=z, dw=z)

    msg = _refusal(puma, task, path)
    assert msg.startswith("the desired trajectory is not finite at t = 0.25 s"), msg
