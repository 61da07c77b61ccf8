"""Desired joint trajectories q_d(t), q̇_d(t), q̈_d(t) and desired force f_d(t), sampled on a grid.

Two forms with one lookup (:meth:`Sampled.at`): :class:`DesiredTrajectory` holds every sample
in arrays; :class:`ChunkedTrajectory` solves its samples ahead of the controller in chunks, so a
long run costs no set-up (the first chunk is solved at build time, the rest as the run reaches
them) and memory does not grow with the run's duration.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["DesiredTrajectory", "DesiredSample", "ChunkedTrajectory", "Sampled", "CHUNK_SAMPLES"]

#: samples solved at once by a chunked trajectory (chosen: the simulation loop's progress step,
#: coforce.sim.progress.EVERY, so the compiled loop's blocks of rows are slices of one chunk;
#: 256 samples of a redundant arm cost about 0.3 s, so Ctrl-C is answered within a second)
CHUNK_SAMPLES = 256


@dataclass(frozen=True, slots=True)
class DesiredSample:
    q: np.ndarray  # (N,) q_d [rad]
    dq: np.ndarray  # (N,) q̇_d [rad/s]
    ddq: np.ndarray  # (N,) q̈_d [rad/s²]
    f: np.ndarray  # (M,) f_d [N]


class Sampled:
    """The lookup shared by both forms (Assumption 1: bounded q_d, q̇_d, q̈_d, f_d).

    ``at(t)`` returns the grid sample when t is on the grid (the controller samples at
    k·period, and the grid is built at that period) and otherwise interpolates: cubic
    Hermite for q_d from (q_d, q̇_d), and linear for q̇_d, q̈_d and f_d. Past the end the
    last sample is held with zero velocity and acceleration.
    """

    dt_s: float

    def _count(self) -> int:  # number of grid samples
        raise NotImplementedError

    def _row(self, k: int) -> DesiredSample:
        raise NotImplementedError

    @property
    def duration_s(self) -> float:
        return (self._count() - 1) * self.dt_s

    def block(self, k: int, k_end: int, T: float) -> tuple[np.ndarray, ...]:
        """(Q_d, Q̇_d, Q̈_d, F_d): ``at(j·T)`` for j = k … k_end − 1 stacked into arrays (the
        compiled inner loop's rows)."""
        ds = [self.at(j * T) for j in range(k, k_end)]
        return tuple(np.array([getattr(d, a) for d in ds]) for a in ("q", "dq", "ddq", "f"))

    def at(self, t: float) -> DesiredSample:
        u = t / self.dt_s
        k = int(round(u))
        last = self._count() - 1
        if 0 <= k <= last and abs(u - k) < 1e-9:
            return self._row(k)
        if k > last or (k == last and u > last + 1e-9):
            end = self._row(last)
            z = np.zeros_like(end.q)
            return DesiredSample(end.q, z, z, end.f)
        if u < 0:  # before the start (also within half a step of it): the first sample
            return self._row(0)
        i = min(int(np.floor(u)), last - 1)
        a, b = self._row(i), self._row(i + 1)
        s = u - i
        h = self.dt_s
        h00, h10, h01, h11 = (
            2 * s**3 - 3 * s**2 + 1,
            s**3 - 2 * s**2 + s,
            -2 * s**3 + 3 * s**2,
            s**3 - s**2,
        )
        q = h00 * a.q + h10 * h * a.dq + h01 * b.q + h11 * h * b.dq
        lin = lambda x, y: (1 - s) * x + s * y  # noqa: E731
        return DesiredSample(q, lin(a.dq, b.dq), lin(a.ddq, b.ddq), lin(a.f, b.f))


@dataclass(frozen=True)
class DesiredTrajectory(Sampled):
    """Every sample in arrays (see :class:`Sampled` for the lookup)."""

    dt_s: float
    q: np.ndarray  # (K, N)
    dq: np.ndarray  # (K, N)
    ddq: np.ndarray  # (K, N)
    f: np.ndarray  # (K, M)

    def __post_init__(self):
        # one DesiredSample per grid point (row views), so the on-grid lookup the controller
        # does every period allocates nothing
        object.__setattr__(
            self,
            "_samples",
            [DesiredSample(*row) for row in zip(self.q, self.dq, self.ddq, self.f)],
        )

    def _count(self) -> int:
        return len(self.q)

    def _row(self, k: int) -> DesiredSample:
        return self._samples[k]

    def block(self, k: int, k_end: int, T: float) -> tuple[np.ndarray, ...]:
        """:meth:`Sampled.block`; on this grid and within it, slices of the arrays (the same
        numbers as ``at``: its on-grid samples are these rows)."""
        if T == self.dt_s and 0 <= k <= k_end <= len(self.q):
            return tuple(a[k:k_end] for a in (self.q, self.dq, self.ddq, self.f))
        return Sampled.block(self, k, k_end, T)


Rows = Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]


class ChunkedTrajectory(Sampled):
    """Samples solved ahead of use, ``chunk`` at a time, from a deterministic ``source``: a
    callable returning a fresh iterator of the rows (q_d, q̇_d, q̈_d) from sample 0 on.

    At most ``keep`` chunks are held (the controller and the log move forward); a chunk asked for
    again after it was dropped is solved again from the start (the same numbers). ``f``: f_d as
    a constant (M,) or a function of t. ``period``: the joint motion repeats every this many
    samples (a periodic task on an arm whose joint solution is a function of the task's pose);
    it is used only once row ``period`` is seen to equal row 0 to 1e-9, else every sample is
    solved."""

    def __init__(
        self,
        dt_s: float,
        count: int,
        source: Callable[[], Rows],
        *,
        f: np.ndarray | Callable[[float], np.ndarray],
        chunk: int = CHUNK_SAMPLES,
        keep: int = 4,
        period: int | None = None,
    ):
        if count < 1 or chunk < 1:
            raise ValueError("ChunkedTrajectory needs count >= 1 and chunk >= 1")
        self.dt_s, self._K, self._source, self._chunk, self._keep = (
            float(dt_s),
            int(count),
            source,
            int(chunk),
            int(keep),
        )
        self._f_const = None if callable(f) else np.asarray(f, float)
        self._f_of = f if callable(f) else None
        self._period = period if period is not None and 0 < period < count - 1 else None
        self._periodic: bool | None = None  # decided once row `period` is solved
        # chunk c: its rows, and the same numbers stacked (Q_d, Q̇_d, Q̈_d, F_d) for block()
        self._chunks: OrderedDict[int, tuple[list[DesiredSample], tuple]] = OrderedDict()
        self._gen: Rows | None = None
        self._next = 0  # the next sample the iterator gives
        self.solved = 0  # samples solved so far (re-solves included): the set-up's cost measure
        #: called as on_chunk(t_first, t_last) after each chunk is first solved (e.g. a check of
        #: the gains along it); what it raises stops the lookup
        self.on_chunk: Callable[[float, float], None] | None = None
        self._checked = -1  # the last chunk on_chunk was called for

    def _count(self) -> int:
        return self._K

    @property
    def count(self) -> int:
        """Grid samples."""
        return self._K

    @property
    def period(self) -> int | None:
        """The period in samples the motion may repeat with (None: every sample is solved)."""
        return self._period

    def keep_at_least(self, samples: int) -> None:
        """Hold the chunks of this many samples once solved (a real-time run solves its whole
        motion before its clock starts, and must not solve any of it again inside the run)."""
        self._keep = max(self._keep, -(-int(samples) // self._chunk))

    def _f(self, k: int) -> np.ndarray:
        if self._f_const is not None:
            return self._f_const
        return np.asarray(self._f_of(k * self.dt_s), float)

    def _solve_chunk(self, c: int) -> tuple[list[DesiredSample], tuple]:
        start = c * self._chunk
        if self._gen is None or start < self._next:  # first use, or a dropped chunk asked again
            self._gen, self._next = self._source(), 0
        while True:
            stop = min(self._K, (self._next // self._chunk + 1) * self._chunk)
            start_k = self._next
            got = [next(self._gen) for _ in range(self._next, stop)]
            F = np.array([self._f(k) for k in range(start_k, stop)], float)
            # stacked once: the rows are views of these (not to be changed by the callers)
            arrays = tuple(np.array([r[i] for r in got], float) for i in range(3)) + (F,)
            rows = [DesiredSample(*row) for row in zip(*arrays)]
            cc = self._next // self._chunk
            self._next, self.solved = stop, self.solved + len(rows)
            self._store(cc, (rows, arrays))
            if self.on_chunk is not None and cc > self._checked:
                try:
                    self.on_chunk(start_k * self.dt_s, (stop - 1) * self.dt_s)
                except BaseException:
                    # not kept: asked again, it is solved and checked again (and fails again)
                    del self._chunks[cc]
                    self._gen = None
                    raise
                self._checked = cc
            if cc == c:
                return rows, arrays

    def _store(self, c: int, chunk: tuple[list[DesiredSample], tuple]) -> None:
        self._chunks[c] = chunk
        self._chunks.move_to_end(c)
        # a periodic motion's first period is kept whole (unless it turned out not to repeat)
        pinned = (
            -1 if self._period is None or self._periodic is False else self._period // self._chunk
        )
        while sum(1 for c in self._chunks if c > pinned) > self._keep:
            del self._chunks[next(c for c in self._chunks if c > pinned)]

    def _chunk_of(self, c: int) -> tuple[list[DesiredSample], tuple]:
        chunk = self._chunks.get(c)
        if chunk is None:
            return self._solve_chunk(c)
        self._chunks.move_to_end(c)
        return chunk

    def _solved_row(self, k: int) -> DesiredSample:
        c, i = divmod(k, self._chunk)
        return self._chunk_of(c)[0][i]

    def _decide_periodic(self) -> bool:
        """Whether row ``period`` equals row 0 to 1e-9 (decided once)."""
        if self._periodic is None:
            P = self._period
            end, first = self._solved_row(P), self._solved_row(0)
            self._periodic = all(
                np.allclose(a, b, rtol=0.0, atol=1e-9)
                for a, b in ((end.q, first.q), (end.dq, first.dq), (end.ddq, first.ddq))
            )
        return self._periodic

    def block(self, k: int, k_end: int, T: float) -> tuple[np.ndarray, ...]:
        """:meth:`Sampled.block`; on this grid and within it, slices of the chunks' arrays (the
        same numbers as ``at``: its on-grid samples are views of them), joined when the rows
        span chunks or a period's end. Not to be changed by the callers."""
        if T != self.dt_s or not 0 <= k < k_end <= self._K:
            return Sampled.block(self, k, k_end, T)
        P = self._period
        wrap = P is not None and k_end - 1 > P and self._decide_periodic()
        parts, j = [], k
        while j < k_end:  # runs of consecutive solved rows, each within one chunk
            src = j % P if wrap and j > P else j  # the solved row that sample j repeats
            n = k_end - j
            if wrap:
                n = min(n, (P + 1 - j) if j <= P else (P - src))
            c, i = divmod(src, self._chunk)
            Q, DQ, DDQ, F = self._chunk_of(c)[1]
            n = min(n, len(Q) - i)
            if self._f_const is None and src != j:  # f_d of the sample's own time
                F = np.array([self._f(x) for x in range(j, j + n)], float)
            else:
                F = F[i : i + n]
            parts.append((Q[i : i + n], DQ[i : i + n], DDQ[i : i + n], F))
            j += n
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate([p[a] for p in parts]) for a in range(4))

    def _row(self, k: int) -> DesiredSample:
        P = self._period
        if P is not None and k > P:
            if self._decide_periodic():
                base = self._solved_row(k % P)
                if self._f_const is not None:
                    return base
                return DesiredSample(base.q, base.dq, base.ddq, self._f(k))
        return self._solved_row(k)
