"""Tests of coforce.trajectories.joint.ChunkedTrajectory and the square-arm source of
coforce.trajectories.tasks.joint_trajectory.

What is checked, against independent references:
- a ChunkedTrajectory is the DesiredTrajectory of the same rows: ``at(t)`` gives the same
  numbers (exactly: the same arithmetic) on and off the grid, past the end and before 0, for
  chunk sizes 1 … > count, whatever the order of the lookups; the boundary cases also against
  the rows themselves (hold the last q_d with zero velocity and acceleration, the first sample
  before 0, the linear interpolation of q̇_d, q̈_d, f_d);
- eviction: at most ``keep`` chunks are held (least recently used goes first); a dropped chunk
  asked for again is solved again from the start (``solved`` grows by exactly the re-solved
  rows) and gives the same numbers;
- a periodic source is solved only up to the chunk holding row ``period`` and reused after it;
  a source that does not close (in q_d, q̇_d or q̈_d) is solved row by row;
- ``on_chunk(t_first, t_last)`` is called once per chunk and what it raises leaves ``at``;
- on the PUMA 560 and the paper's task the chunked rows are a per-sample Newton IK written
  here (to the IK tolerance), on both paths, and building a 600 s trajectory solves one chunk, as a 4 s one does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coforce.trajectories.joint import CHUNK_SAMPLES, ChunkedTrajectory, DesiredTrajectory
from coforce.trajectories.tasks import circle_on_tilting_plane, common_period, joint_trajectory

DT = 0.01
N = 3  # joints of the synthetic source


class Source:
    """A deterministic source of rows (q_d, q̇_d, q̈_d), counting its restarts and rows.

    ``period``: the rows are sinusoids of period ``period`` samples (mathematically periodic;
    row P equals row 0 to rounding). ``drift``: "q", "dq" or "ddq" gets a ramp, so row P differs
    from row 0 in that field only (by 1e-6 · P, far above the 1e-9 closure test)."""

    def __init__(self, count: int, *, period: int = 17, drift: str | None = None):
        self.count, self.period, self.drift = count, period, drift
        self.calls = 0  # fresh iterators handed out (1 + re-solves from the start)
        self.rows_given = 0

    def row(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ph = 2 * math.pi * k / self.period + np.arange(N)
        out = [np.sin(ph), np.cos(ph), -np.sin(ph)]
        if self.drift is not None:
            out[("q", "dq", "ddq").index(self.drift)] += 1e-6 * k
        return tuple(out)

    def __call__(self):
        self.calls += 1
        return self._rows()

    def _rows(self):
        for k in range(self.count):
            self.rows_given += 1
            yield self.row(k)


def _f_of_t(t: float) -> np.ndarray:
    return np.array([10.0 + math.sin(t), -t])


def _reference(src: Source, f) -> DesiredTrajectory:
    rows = [src.row(k) for k in range(src.count)]
    Q, D, A = (np.array(x) for x in zip(*rows))
    if callable(f):
        F = np.array([f(k * DT) for k in range(src.count)])
    else:
        F = np.tile(np.asarray(f, float), (src.count, 1))
    return DesiredTrajectory(DT, Q, D, A, F)


def _query_times(count: int) -> list[float]:
    """On the grid, off it (incl. midpoints and just before the next sample), past the end
    (just past it and far), before 0 (within half a step, at half a step, far)."""
    end = (count - 1) * DT
    ts = [k * DT for k in range(count)]
    ts += [(k + s) * DT for k in range(count - 1) for s in (0.37, 0.5, 0.999)]
    ts += [end + 1e-3 * DT, end + 0.3 * DT, end + 0.5 * DT, end + 2.7 * DT, end + 50.0]
    ts += [-0.3 * DT, -0.5 * DT, -1e-3 * DT, -2.7 * DT, -50.0]
    return ts


def _same(a, b) -> None:
    for name in ("q", "dq", "ddq", "f"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("count", [1, 2, 23])
@pytest.mark.parametrize("chunk", [1, 3, 7, 23, 30])
@pytest.mark.parametrize("f", [np.array([10.0]), _f_of_t], ids=["f const", "f(t)"])
def test_chunked_equals_desired_trajectory(count, chunk, f):
    src = Source(count, period=5, drift="q")  # not periodic (and no period given)
    ref = _reference(src, f)
    traj = ChunkedTrajectory(DT, count, src, f=f, chunk=chunk, keep=2)
    assert traj.duration_s == ref.duration_s == pytest.approx((count - 1) * DT)
    ts = _query_times(count)
    order = np.random.default_rng(count * 100 + chunk).permutation(len(ts))
    for t in [ts[i] for i in order] + ts:  # random order (evictions, re-solves), then forward
        _same(traj.at(t), ref.at(t))


@pytest.mark.parametrize("count", [1, 23])
def test_lookup_boundaries_against_rows(count):
    """The shared lookup itself (both forms use it): first sample before 0, held last sample
    with zero q̇_d, q̈_d past the end, grid rows, linear q̇_d, q̈_d, f_d and Hermite q_d between."""
    src = Source(count, period=5)
    traj = ChunkedTrajectory(DT, count, src, f=_f_of_t, chunk=4, keep=2)
    end = (count - 1) * DT
    first, last = src.row(0), src.row(count - 1)
    for t in (-0.3 * DT, -1e-3 * DT, -0.5 * DT, -3 * DT):
        s = traj.at(t)
        for got, want in zip((s.q, s.dq, s.ddq, s.f), (*first, _f_of_t(0.0))):
            np.testing.assert_array_equal(got, want)
    for t in (end + 1e-3 * DT, end + 0.4 * DT, end + 7.0):
        s = traj.at(t)
        np.testing.assert_array_equal(s.q, last[0])
        np.testing.assert_array_equal(s.dq, np.zeros(N))
        np.testing.assert_array_equal(s.ddq, np.zeros(N))
        np.testing.assert_array_equal(s.f, _f_of_t(end))
    for k in range(count - 1):
        s_ = 0.25
        got = traj.at((k + s_) * DT)
        a, b = src.row(k), src.row(k + 1)
        np.testing.assert_allclose(got.dq, (1 - s_) * a[1] + s_ * b[1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(got.ddq, (1 - s_) * a[2] + s_ * b[2], rtol=0, atol=1e-14)
        fa, fb = _f_of_t(k * DT), _f_of_t((k + 1) * DT)
        np.testing.assert_allclose(got.f, (1 - s_) * fa + s_ * fb, rtol=0, atol=1e-14)
        h00, h10, h01, h11 = 0.84375, 0.140625, 0.15625, -0.046875  # Hermite basis at s = 1/4
        q = h00 * a[0] + h10 * DT * a[1] + h01 * b[0] + h11 * DT * b[1]
        np.testing.assert_allclose(got.q, q, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(traj.at(k * DT).q, a[0])


def test_eviction_re_solves_from_the_start_with_the_same_numbers():
    chunk, keep, count = 5, 3, 100
    src = Source(count, period=13, drift="q")
    traj = ChunkedTrajectory(DT, count, src, f=np.zeros(1), chunk=chunk, keep=keep)
    for k in range(count):  # forward, as the controller and the log go
        s = traj.at(k * DT)
        np.testing.assert_array_equal(s.q, src.row(k)[0])
        assert len(traj._chunks) <= keep
    assert traj.solved == count and src.calls == 1
    # the last `keep` chunks are held: asking them solves nothing
    for k in range(count - keep * chunk, count):
        traj.at(k * DT)
    assert traj.solved == count and src.calls == 1
    # an early chunk was dropped: solved again from the start, the same numbers
    early = traj.at(2.4 * DT)
    assert src.calls == 2 and traj.solved == count + chunk
    again = ChunkedTrajectory(DT, count, Source(count, period=13, drift="q"), f=np.zeros(1))
    _same(early, again.at(2.4 * DT))
    # a later dropped chunk after it: the source continues (no restart), solving the rows between
    traj.at(52 * DT)
    assert src.calls == 2 and traj.solved == count + 55
    np.testing.assert_array_equal(traj.at(52 * DT).q, src.row(52)[0])
    assert len(traj._chunks) <= keep


def test_eviction_is_least_recently_used():
    chunk, keep, count = 4, 3, 40
    src = Source(count, period=11, drift="q")
    traj = ChunkedTrajectory(DT, count, src, f=np.zeros(1), chunk=chunk, keep=keep)
    for k in range(3 * chunk):  # chunks 0, 1, 2 held
        traj.at(k * DT)
    traj.at(0.0)  # chunk 0 used again: now the most recent
    traj.at(3 * chunk * DT)  # chunk 3 solved: chunk 1, the least recently used, goes
    assert traj.solved == 4 * chunk
    traj.at(1 * DT)  # chunk 0: still held
    traj.at(2 * chunk * DT)  # chunk 2: still held
    assert traj.solved == 4 * chunk and src.calls == 1
    traj.at(chunk * DT)  # chunk 1: dropped, solved again from the start
    assert src.calls == 2 and traj.solved == 4 * chunk + 2 * chunk


@pytest.mark.parametrize("f", [np.array([10.0]), _f_of_t], ids=["f const", "f(t)"])
@pytest.mark.parametrize("chunk", [1, 8, 40, 64])
def test_periodic_source_is_solved_once(chunk, f):
    P, count, keep = 40, 200, 2
    src = Source(count, period=P)
    traj = ChunkedTrajectory(DT, count, src, f=f, chunk=chunk, keep=keep, period=P)
    ref = _reference(src, f)
    rng = np.random.default_rng(chunk)
    ts = [k * DT for k in range(count)] + list(rng.uniform(-0.1, count * DT + 0.1, 150))
    for t in ts:
        got, want = traj.at(t), ref.at(t)
        for name in ("q", "dq", "ddq"):  # the source is periodic to rounding
            np.testing.assert_allclose(
                getattr(got, name), getattr(want, name), rtol=0, atol=1e-12, err_msg=name
            )
        np.testing.assert_array_equal(got.f, want.f)  # f_d(t) at the sample's own time
    # solved: the rows up to the end of the chunk holding row P, once; nothing after
    assert traj.solved == min(count, (P // chunk + 1) * chunk)
    assert P < traj.solved <= P + chunk and src.calls == 1
    assert len(traj._chunks) <= P // chunk + 1 + keep  # the first period pinned, + keep


@pytest.mark.parametrize("drift", ["q", "dq", "ddq"])
def test_source_that_does_not_close_is_solved_row_by_row(drift):
    P, count, chunk, keep = 40, 200, 8, 2
    src = Source(count, period=P, drift=drift)
    traj = ChunkedTrajectory(DT, count, src, f=np.zeros(1), chunk=chunk, keep=keep, period=P)
    for k in range(count):
        s = traj.at(k * DT)
        for got, want in zip((s.q, s.dq, s.ddq), src.row(k)):
            np.testing.assert_array_equal(got, want)
    assert traj.solved == count and src.calls == 1
    assert len(traj._chunks) <= keep  # the first period is no longer pinned


def _stacked_at(traj, k, k_end):
    ds = [traj.at(j * DT) for j in range(k, k_end)]
    return [np.array([getattr(d, a) for d in ds]) for a in ("q", "dq", "ddq", "f")]


@pytest.mark.parametrize("f", [np.array([10.0]), _f_of_t], ids=["f const", "f(t)"])
@pytest.mark.parametrize("period", [None, 40, "drift"])
@pytest.mark.parametrize("chunk", [1, 8, 64])
def test_block_is_the_stacked_lookups(chunk, period, f):
    """block(k, k_end, T) has exactly the numbers of at(j·T), j = k … k_end − 1, for blocks
    within a chunk, across chunks, across the period's end (reused rows, f_d of the sample's
    own time), a source that does not close, past the end and off the grid."""
    count = 200
    P = 40 if period is not None else None
    src = Source(count, period=40, drift="q" if period == "drift" else None)
    traj = ChunkedTrajectory(DT, count, src, f=f, chunk=chunk, keep=2, period=P)
    rng = np.random.default_rng(chunk)
    spans = [(0, 1), (0, count), (3, 7), (35, 45), (39, 42), (40, 41), (41, 120), (150, 200)]
    spans += [tuple(sorted(rng.integers(0, count + 1, 2))) for _ in range(20)]
    for k, k_end in spans + [(190, 205)]:
        if k == k_end:
            continue
        got = traj.block(k, k_end, DT)
        for name, a, b in zip(("q", "dq", "ddq", "f"), got, _stacked_at(traj, k, k_end)):
            np.testing.assert_array_equal(a, b, err_msg=f"{name} [{k}, {k_end})")
    T2 = 2 * DT  # off this grid: the lookups themselves
    got = traj.block(3, 20, T2)
    want = [traj.at(j * T2) for j in range(3, 20)]
    np.testing.assert_array_equal(got[0], np.array([w.q for w in want]))


def test_on_chunk_once_per_chunk_with_its_times():
    chunk, keep, count = 6, 2, 40
    src = Source(count, period=9, drift="q")
    traj = ChunkedTrajectory(DT, count, src, f=np.zeros(1), chunk=chunk, keep=keep)
    calls = []
    traj.on_chunk = lambda t0, t1: calls.append((t0, t1))
    for k in range(count):
        traj.at(k * DT)
    n_chunks = math.ceil(count / chunk)
    want = [(c * chunk * DT, min(count - 1, (c + 1) * chunk - 1) * DT) for c in range(n_chunks)]
    assert len(calls) == n_chunks
    np.testing.assert_allclose(np.array(calls), np.array(want), rtol=0, atol=1e-12)
    traj.at(0.0)  # re-solved from the start: not checked again
    traj.at((count - 1) * DT)
    assert traj.solved > count and len(calls) == n_chunks


class _Stop(Exception):
    pass


def test_what_on_chunk_raises_leaves_at():
    chunk, count = 5, 30
    src = Source(count, period=9, drift="q")
    traj = ChunkedTrajectory(DT, count, src, f=np.zeros(1), chunk=chunk, keep=2)
    seen = []

    def check(t0, t1):
        seen.append(t0)
        if t0 >= 2 * chunk * DT - 1e-12:
            raise _Stop(f"gains do not fit along [{t0}, {t1}]")

    traj.on_chunk = check
    traj.at(0.0)
    with pytest.raises(_Stop, match="gains do not fit"):
        traj.at(3.5 * chunk * DT)  # chunk 2, solved on the way to chunk 3, fails its check
    assert seen == pytest.approx([0.0, chunk * DT, 2 * chunk * DT])


# ---------------------------------------------------------------- the PUMA 560, the paper's task

GUESS = np.array([0.357, 1.513, -3.544, -0.629, -0.433, 0.841])


@pytest.fixture(scope="module")
def paper_task(plane):
    return circle_on_tilting_plane(plane, radius_m=0.07, omega_rad_s=np.pi)


def _direct_rows(robot, task, dt, count, q_guess):
    """Per-sample IK written out with Pinocchio: Newton (least-squares steps, pin.log3) from
    the previous sample, iterated to rounding (residual below 1e-14, or no further progress),
    q̇ = J⁻¹[v; ω], q̈ = J⁻¹([a; ω̇] − J̇q̇), J and J̇ of the tool in world-aligned axes."""
    import pinocchio as pin

    model, data = robot.model, robot.new_data()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    q = np.asarray(q_guess, float)
    for k in range(count):
        s = task(k * dt)
        best = np.inf
        for _ in range(60):
            J = pin.computeFrameJacobian(model, data, q, robot.ee_id, lwa)
            M = pin.updateFramePlacement(model, data, robot.ee_id)
            e = np.concatenate([s.p - M.translation, pin.log3(s.R @ M.rotation.T)])
            err = np.max(np.abs(e))
            if err < 1e-14 or (err < 1e-11 and err >= best):
                break
            best = min(best, err)
            dq = np.linalg.lstsq(J, e, rcond=None)[0]
            q = q + dq * min(1.0, 0.5 / np.max(np.abs(dq)))
        J = pin.computeFrameJacobian(model, data, q, robot.ee_id, lwa)
        dq = np.linalg.solve(J, np.concatenate([s.v, s.w]))
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        pin.updateFramePlacements(model, data)
        dJ = pin.getFrameJacobianTimeVariation(model, data, robot.ee_id, lwa)
        ddq = np.linalg.solve(J, np.concatenate([s.a, s.dw]) - dJ @ dq)
        yield q, dq, ddq


@pytest.mark.parametrize("inner_loop", ["python", "compiled"])
def test_square_arm_rows_are_the_per_sample_ik(puma, plane, paper_task, inner_loop):
    """The rows agree with the written-out IK to the IK tolerance: Newton stops at a residual
    below 1e-12, so q_d may differ by ‖J⁻¹‖·1e-12 (‖J⁻¹‖ of the PUMA here is below 10), q̇_d
    and q̈_d by as much times their scale."""
    if inner_loop == "compiled":
        pytest.importorskip("numba")
    dt, duration = 1e-3, 2.5  # one period (2 s) solved, then 0.5 s of it reused
    P_s = common_period(plane.omega_rad_s, np.pi)
    assert P_s == pytest.approx(2.0)
    traj = joint_trajectory(
        puma,
        paper_task,
        duration_s=duration,
        dt_s=dt,
        q_guess=GUESS,
        f_d=[10.0],
        period_s=P_s,
        inner_loop=inner_loop,
    )
    K = int(round(duration / dt)) + 1
    worst, scale = np.zeros(3), np.zeros(3)
    for k, (q, dq, ddq) in enumerate(_direct_rows(puma, paper_task, dt, K, GUESS)):
        s = traj.at(k * dt)
        err = [np.max(np.abs(a - b)) for a, b in ((s.q, q), (s.dq, dq), (s.ddq, ddq))]
        worst = np.maximum(worst, err)
        scale = np.maximum(scale, [np.max(np.abs(x)) for x in (q, dq, ddq)])
    assert np.all(worst <= 1e-11 * np.maximum(scale, 1.0)), (worst, scale)
    P = int(round(P_s / dt))
    assert traj.solved == (P // CHUNK_SAMPLES + 1) * CHUNK_SAMPLES < K  # the period reused


def test_build_cost_does_not_grow_with_the_duration(puma, plane, paper_task):
    P_s = common_period(plane.omega_rad_s, np.pi)
    built = {}
    for duration in (4.0, 600.0):
        traj = joint_trajectory(
            puma,
            paper_task,
            duration_s=duration,
            dt_s=1e-3,
            q_guess=GUESS,
            f_d=[10.0],
            period_s=P_s,
        )
        assert traj.duration_s == pytest.approx(duration)
        built[duration] = traj
    assert built[4.0].solved == built[600.0].solved == CHUNK_SAMPLES
    _same(built[4.0].at(0.1234), built[600.0].at(0.1234))
