"""The run folder ``<out>/<scenario>/``, written so that nothing is ever lost or corrupt.

Files: ``scenario.toml`` (as run, overrides applied), ``trajectory.h5`` (time series, a
``units`` attribute on each dataset), ``metrics.json``, ``meta.json``, ``figures/``.

``meta.json`` holds the coforce version, the seed, the hash of the scenario as run
(:func:`scenario_hash`, what ``coforce reproduce`` compares to skip a finished run), the
process id and host of the process writing the run, wall times, ``status`` and ``diagnosis``.
Status: ``running`` → ``complete`` | ``aborted`` (numerical trouble, an error, or a file that
could not be written) | ``interrupted`` (Ctrl-C or SIGTERM: the samples up to the stop are
kept). A folder whose file says ``running`` but whose process is gone (SIGKILL, a crash of the
machine) is presented by :func:`read_meta` as ``incomplete``.

Every file is written to a temporary name in the same folder, flushed to disk (fsync) and
renamed into place (atomic on POSIX); figures are drawn in a hidden staging folder and renamed
into ``figures/``. ``meta.json`` is written first with ``status = "running"`` (before any old
file is removed) and last with the final status, so a stopped run leaves a folder marked
incomplete, never a half-written file. A folder that has files but no coforce ``meta.json`` is
never written into.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import socket
import tempfile
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import h5py

from coforce import interrupts
from coforce.results.atomic import (
    StoreError,
    atomic_write,
    describe_os_error,
    fsync_dir,
    fsync_file,
)
from coforce.results.liveness import process_start_time, run_is_live
from coforce.results.toml_writer import write_toml
from coforce.results.trajectory import Trajectory

__all__ = [
    "RunFolder",
    "read_trajectory",
    "read_meta",
    "hdf5_image",
    "scenario_hash",
]


def scenario_hash(raw: dict) -> str:
    """SHA-256 of the scenario as run (the raw dict after overrides): equal hashes, equal runs."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()


#: files of an earlier run that a new run in the same folder removes (after meta.json says "running")
_STALE = (
    "metrics.json",
    "trajectory.h5",
    "study.json",
    "study.csv",
    "identification.json",
    "runtime.json",
    "run.mcap",  # coforce export's, of the old run
)


#: the lock file a run holds (``fcntl.flock``) from its folder's creation to its final meta.json
LOCK_FILE = ".coforce.lock"


def _is_debris(entry: Path) -> bool:
    """A temporary file or figures folder of a coforce write that was killed before its rename
    (``staged_file`` names them ``.NAME.XXXX.SUFFIX``; figures stage in ``.figures-*``), or the
    lock file of a run."""
    return entry.name == LOCK_FILE or (
        entry.name.startswith(".")
        and (entry.name.endswith(".tmp") or entry.name.startswith(".figures-"))
    )


def _lock(path: Path) -> int:
    """Take the run folder's lock (an exclusive ``flock`` on ``LOCK_FILE``, without waiting):
    its file descriptor. StoreError (one line) when another process holds it. The file is
    removed when the lock is let go (:meth:`RunFolder._release`), so a finished folder holds
    only the run's files; a lock taken on a file another process has just removed is taken
    again on the new one (the inode is compared after the flock)."""
    import fcntl

    for _ in range(20):
        try:
            fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise StoreError(
                f"{path / LOCK_FILE}: cannot take the run folder's lock: {describe_os_error(exc)}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise StoreError(
                f"{path}: another coforce process is writing this run now (it holds {LOCK_FILE}); "
                "wait for it, stop it, or give another --out"
            ) from None
        try:
            same = os.stat(path / LOCK_FILE).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # its holder removed it as we opened it: take the new one
    raise StoreError(f"{path}: cannot take the run folder's lock (it keeps changing)")


def _foreign_or_busy(path: Path) -> None:
    """Refuse a folder coforce did not make, or one another live coforce process is writing."""
    if path.is_symlink() or (path / "figures").is_symlink():
        link = path if path.is_symlink() else path / "figures"
        raise StoreError(
            f"{link}: is a symbolic link; coforce never writes or cleans through one "
            "(it would reach another folder); give another --out or remove the link"
        )
    if not path.exists():
        return
    if not path.is_dir():
        raise StoreError(f"{path}: exists and is not a folder; give another --out or move it away")
    try:
        entries = list(path.iterdir())
    except OSError as exc:
        raise StoreError(f"{path}: cannot read the run folder: {describe_os_error(exc)}") from None
    if all(_is_debris(e) for e in entries):
        return  # empty, or only what a coforce process killed before meta.json landed left behind
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, ValueError):
        meta = None
    if not (isinstance(meta, dict) and "coforce_version" in meta and "status" in meta):
        raise StoreError(
            f"{path}: exists with {len(entries)} entries but no coforce meta.json: not a coforce run folder, "
            f"so it is not overwritten; give another --out or move it away"
        )
    if meta.get("status") == "running" and meta.get("pid") != os.getpid() and run_is_live(meta):
        raise StoreError(
            f"{path}: coforce process {meta['pid']} on this host is writing this run now; "
            f"wait for it, stop it, or give another --out"
        )


class RunFolder:
    """One run's folder. Create with :meth:`create` (marks it running); wrap everything up to
    :meth:`finish` in ``with folder.guard():`` so that whatever stops the run, meta.json says so."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.meta: dict = {}
        self.written: list[str] = []  # files written by this run, in order
        self.errors: list[
            tuple[str, OSError]
        ] = []  # (file, error) of writes that failed inside guard()
        self._deferring = False
        self._lock_fd: int | None = None

    def _release(self) -> None:
        """Let the run folder's lock go (after the final meta.json): its file is removed while
        still held, then the descriptor closed (which releases the flock)."""
        if self._lock_fd is not None:
            try:
                (self.path / LOCK_FILE).unlink(missing_ok=True)
            except OSError:
                pass  # left behind: the next run takes it (debris)
            os.close(self._lock_fd)
            self._lock_fd = None

    @classmethod
    def create(cls, out_dir: Path, name: str, *, scenario_raw: dict, seed: int) -> RunFolder:
        """Start the run folder ``out_dir/name``: meta.json first (status "running", this
        process's id and host, the scenario's hash), then the old run's files are removed and
        scenario.toml written. Refuses (StoreError, one line) a folder that is not coforce's, one
        another process is writing, or one that cannot be written; starts nothing once a stop
        (Ctrl-C, SIGTERM) was asked for."""
        from coforce.version import __version__

        interrupts.check()  # a stop was asked for: no new run
        path = Path(out_dir) / name
        _foreign_or_busy(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(
                f"{exc.filename or path}: cannot make the run folder: {describe_os_error(exc)}"
            ) from None
        rf = cls(path)
        rf._lock_fd = _lock(path)  # held until the final meta.json: a second run is refused
        try:
            _foreign_or_busy(path)  # again, under the lock: another run may have started since
        except StoreError:
            rf._release()
            raise
        pid = os.getpid()
        rf.meta = {
            "coforce_version": __version__,
            "scenario": name,
            "seed": seed,
            "status": "running",
            "scenario_hash": scenario_hash(scenario_raw),
            "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "pid": pid,
            "host": socket.gethostname(),
            "pid_start": process_start_time(pid),
            "python": platform.python_version(),
            "machine": platform.machine(),
        }
        try:
            rf._write_meta()  # first: from here on the folder says it is not finished
            for stale in _STALE:
                (path / stale).unlink(
                    missing_ok=True
                )  # never mix an old run's files with a new one
            for old in path.glob(".*.tmp"):  # temporary files of a process that was killed
                old.unlink(missing_ok=True)
            for old in path.glob(".figures-*"):
                shutil.rmtree(old, ignore_errors=True)
            if (path / "rosbag2" / "metadata.yaml").is_file():  # coforce export's, of the old run
                shutil.rmtree(path / "rosbag2")
            if (path / "logs").is_dir() and not (path / "logs").is_symlink():
                shutil.rmtree(path / "logs")  # coforce launch's node logs of the old run
            (path / "figures").mkdir(exist_ok=True)
            for pattern in ("*.png", "*.gif", "*.html"):
                for old in (path / "figures").glob(pattern):
                    old.unlink()
            rf.write_text("scenario.toml", write_toml(scenario_raw))
        except (OSError, StoreError) as exc:
            msg = (
                str(exc)
                if isinstance(exc, StoreError)
                else f"{exc.filename or path}: cannot write the run folder: {describe_os_error(exc)}"
            )
            rf._end_early("aborted", f"could not start: {msg}")
            rf._release()
            raise StoreError(msg) from None
        except KeyboardInterrupt:
            rf._end_early(
                "interrupted", f"{interrupts.describe()} while the run folder was being made"
            )
            rf._release()
            raise
        return rf

    # -- writing -------------------------------------------------------------------------
    def _write(self, name: str, write) -> bool:
        """Write one file atomically. An OSError (disk full, permission) raises StoreError
        naming the file, or inside guard() is recorded for finish() so the other files are
        still written. Returns whether it was written."""
        try:
            atomic_write(self.path / name, write)
        except OSError as exc:
            if not self._deferring:
                raise StoreError(
                    f"{self.path / name}: cannot write: {describe_os_error(exc)}"
                ) from None
            self.errors.append((name, exc))
            return False
        if name not in self.written:
            self.written.append(name)
        return True

    def write_text(self, name: str, text: str) -> bool:
        return self._write(name, lambda p: p.write_text(text, encoding="utf-8"))

    def write_bytes(self, name: str, data: bytes) -> bool:
        return self._write(name, lambda p: p.write_bytes(data))

    def write_json(self, name: str, obj) -> bool:
        return self.write_text(
            name, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"
        )

    def _write_meta(self) -> None:
        text = json.dumps(self.meta, indent=2, allow_nan=False) + "\n"
        atomic_write(self.path / "meta.json", lambda p: p.write_text(text, encoding="utf-8"))

    def write_trajectory(self, tr: Trajectory) -> bool:
        """``trajectory.h5``: the HDF5 file is made in memory (h5py's core driver, no backing
        file) and written as bytes, so a full disk is an OSError of an ordinary write (named,
        exit 2), never an error inside the HDF5 library while it closes a half-written file
        (h5py raised RuntimeError there, and the process then crashed)."""
        return self._write("trajectory.h5", lambda p: p.write_bytes(hdf5_image(tr)))

    @contextmanager
    def figures(self):
        """``with folder.figures() as d:`` draw the run's figures into ``d`` (a hidden staging
        folder in the run folder); on leaving, each is fsynced and renamed into ``figures/``, so
        a stopped run never leaves half a PNG there."""
        try:
            stage = Path(tempfile.mkdtemp(prefix=".figures-", dir=self.path))
        except OSError as exc:
            if not self._deferring:
                raise StoreError(
                    f"{self.path / 'figures'}: cannot write: {describe_os_error(exc)}"
                ) from None
            self.errors.append(("figures/", exc))
            with tempfile.TemporaryDirectory(prefix="coforce-figures-") as tmp:
                yield Path(tmp)  # drawn, then dropped
            return
        try:
            yield stage
            dest = self.path / "figures"
            dest.mkdir(exist_ok=True)
            for f in sorted(stage.iterdir()):
                fsync_file(f)
                os.replace(f, dest / f.name)
                self.written.append(f"figures/{f.name}")
            fsync_dir(dest)
        except OSError as exc:
            if not self._deferring:
                raise StoreError(
                    f"{exc.filename or self.path / 'figures'}: cannot write: {describe_os_error(exc)}"
                ) from None
            self.errors.append(("figures/", exc))
        finally:
            shutil.rmtree(stage, ignore_errors=True)

    # -- ending --------------------------------------------------------------------------
    @contextmanager
    def guard(self):
        """Around the run, between :meth:`create` and :meth:`finish`. Write errors (OSError) are
        collected and reported by finish() after every other file was written. If the block is
        left early, meta.json is finished truthfully before the exception goes on: Ctrl-C or
        SIGTERM → "interrupted", any other exception → "aborted", with what was kept."""
        self._deferring = True
        try:
            yield self
        except KeyboardInterrupt:
            self._end_early("interrupted", interrupts.describe())
            raise
        except StoreError:
            raise  # finish() already wrote what it could
        except BaseException as exc:
            self._end_early("aborted", f"stopped by an error: {type(exc).__name__}: {exc}")
            raise
        finally:
            self._deferring = False
            self._release()

    def _kept(self) -> str:
        files = ["meta.json", *self.written]
        return "kept: " + ", ".join(files)

    def _end_early(self, status: str, why: str) -> None:
        if self.meta.get("status") != "running":
            return
        self.meta.update(
            {
                "status": status,
                "diagnosis": f"{why} before the run's files were all written ({self._kept()})",
                "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            }
        )
        try:
            self._write_meta()
        except (OSError, ValueError):
            pass  # left "running": read_meta reports it incomplete once this process is gone

    def finish(
        self, *, status: str, diagnosis: str | None, wall_time_s: float, extra: dict | None = None
    ) -> None:
        """Write the final meta.json. If some file could not be written (inside guard()), the
        status is "aborted" with the file and the reason, and StoreError is raised after
        meta.json was written (one line: the file, why, what was kept)."""
        if status == "interrupted" and interrupts.requested():
            diagnosis = interrupts.describe()
        if self.errors:
            failed = ", ".join(dict.fromkeys(n for n, _ in self.errors))
            diagnosis = (
                f"could not write {failed}: {describe_os_error(self.errors[0][1])}; the run itself ended {status}"
                + (f" ({diagnosis})" if diagnosis else "")
                + f"; {self._kept()}"
            )
            status = "aborted"
        self.meta.update(
            {
                "status": status,
                "diagnosis": diagnosis,
                "wall_time_s": wall_time_s,
                "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            }
        )
        if extra:
            self.meta.update(extra)
        try:
            self._write_meta()
        except OSError as exc:
            self._release()
            first = self.errors[0] if self.errors else ("meta.json", exc)
            raise StoreError(
                f"{self.path / first[0]}: cannot write: {describe_os_error(first[1])}; meta.json could not be updated either, "
                f"so the folder will show as incomplete; {self._kept()}"
            ) from None
        self._release()
        if self.errors:
            name, exc = self.errors[0]
            raise StoreError(
                f'{self.path / name}: cannot write: {describe_os_error(exc)}; meta.json says "aborted"; {self._kept()}'
            )


def hdf5_image(tr: Trajectory) -> bytes:
    """The bytes of ``trajectory.h5`` for ``tr`` (gzip-compressed datasets with ``units``)."""
    import uuid

    with h5py.File(f"coforce-{uuid.uuid4().hex}.h5", "w", driver="core", backing_store=False) as h5:
        ds = h5.create_dataset("t", data=tr.t)
        ds.attrs["units"] = "s"
        for name, arr in tr.signals.items():
            ds = h5.create_dataset(
                name, data=arr, compression="gzip", compression_opts=4, shuffle=True
            )
            ds.attrs["units"] = tr.units.get(name, "")
            if name in tr.names:  # the columns' names (robots stacked)
                ds.attrs["names"] = [str(c) for c in tr.names[name]]
        for k, v in tr.attrs.items():
            h5.attrs[k] = v
        h5.flush()
        return h5.id.get_file_image()


def read_trajectory(path: Path) -> Trajectory:
    """Read ``trajectory.h5`` back (for plots and reports, never re-simulate)."""
    with h5py.File(path, "r") as h5:
        t = h5["t"][()]
        sig = {k: h5[k][()] for k in h5.keys() if k != "t"}
        units = {k: str(h5[k].attrs.get("units", "")) for k in h5.keys() if k != "t"}
        names = {
            k: [c.decode() if isinstance(c, bytes) else str(c) for c in h5[k].attrs["names"]]
            for k in h5.keys()
            if k != "t" and "names" in h5[k].attrs
        }
        attrs = {
            k: (v.tolist() if getattr(v, "size", 1) != 1 else v.item() if hasattr(v, "item") else v)
            for k, v in h5.attrs.items()
        }
    return Trajectory(t, sig, units, attrs, names)


def read_meta(folder: Path) -> dict:
    """meta.json of a run folder, with its status as it is now: a folder whose file says
    ``running`` but whose process is gone is ``incomplete`` (the file's word is kept as
    ``status_in_file``), with a diagnosis saying so."""
    meta = json.loads((Path(folder) / "meta.json").read_text())
    if not isinstance(meta, dict) or meta.get("status") != "running":
        return meta
    live = run_is_live(meta)
    if live:
        return meta
    pid, host = meta.get("pid"), meta.get("host")
    if (
        live is None and isinstance(pid, int) and host is not None
    ):  # another host: it cannot be checked from here
        return {
            **meta,
            "diagnosis": f"running on {host} (pid {pid}), as far as can be told from this host",
        }
    why = (
        f"the process that ran it (pid {pid} on {host}) is gone"
        if isinstance(pid, int)
        else "no process id recorded (an older coforce), presumed stopped"
    )
    return {
        **meta,
        "status": "incomplete",
        "status_in_file": "running",
        "diagnosis": f"{why}: it stopped before finishing (killed, or the machine went down); the files present are whole, "
        f"the run is not",
    }
