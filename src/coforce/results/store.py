"""The run folder ``<out>/<scenario>/``, written so that nothing is ever lost or corrupt.

Files: ``scenario.toml`` (as run, overrides applied), ``trajectory.h5`` (time series, a
``units`` attribute on each dataset), ``metrics.json``, ``meta.json`` (version, seed, wall
time, ``status``: running | complete | aborted | interrupted, diagnosis), ``figures/``.

Every file is written to a temporary name in the same folder and renamed into place
(atomic on POSIX). ``meta.json`` is written first with ``status = "running"`` and last with
the final status, so an interrupted run leaves a folder marked incomplete, never a
half-written file.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from coforce.results.trajectory import Trajectory

__all__ = ["RunFolder", "read_trajectory", "write_toml", "read_meta"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def _atomic_write(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; give the usual permissions
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return repr(v)
    if isinstance(v, float):
        return repr(v) if np.isfinite(v) else ("nan" if np.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def write_toml(data: dict) -> str:
    """A small TOML writer for scenario dicts (tables, arrays of tables, scalars, arrays)."""
    lines: list[str] = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


class RunFolder:
    """One run's folder. Create with :meth:`create` (marks it running)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.meta: dict = {}

    @classmethod
    def create(cls, out_dir: Path, name: str, *, scenario_raw: dict, seed: int) -> "RunFolder":
        from coforce import __version__

        path = Path(out_dir) / name
        path.mkdir(parents=True, exist_ok=True)
        (path / "figures").mkdir(exist_ok=True)
        for stale in ("metrics.json", "trajectory.h5", "study.json", "study.csv"):
            (path / stale).unlink(missing_ok=True)  # never mix an old run's files with a new one
        for old in (path / "figures").glob("*.png"):
            old.unlink()
        rf = cls(path)
        rf.meta = {
            "coforce_version": __version__,
            "scenario": name,
            "seed": seed,
            "status": "running",
            "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "machine": platform.machine(),
        }
        rf._write_meta()
        rf.write_text("scenario.toml", write_toml(scenario_raw))
        return rf

    def write_text(self, name: str, text: str) -> None:
        _atomic_write(self.path / name, lambda p: p.write_text(text))

    def write_json(self, name: str, obj) -> None:
        self.write_text(name, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")

    def _write_meta(self) -> None:
        self.write_json("meta.json", self.meta)

    def write_trajectory(self, tr: Trajectory) -> None:
        def write(p: Path):
            with h5py.File(p, "w") as h5:
                ds = h5.create_dataset("t", data=tr.t)
                ds.attrs["units"] = "s"
                for name, arr in tr.signals.items():
                    ds = h5.create_dataset(name, data=arr, compression="gzip", compression_opts=4, shuffle=True)
                    ds.attrs["units"] = tr.units.get(name, "")
                for k, v in tr.attrs.items():
                    h5.attrs[k] = v

        _atomic_write(self.path / "trajectory.h5", write)

    def finish(self, *, status: str, diagnosis: str | None, wall_time_s: float, extra: dict | None = None) -> None:
        self.meta.update({"status": status, "diagnosis": diagnosis, "wall_time_s": wall_time_s,
                          "finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")})
        if extra:
            self.meta.update(extra)
        self._write_meta()


def read_trajectory(path: Path) -> Trajectory:
    """Read ``trajectory.h5`` back (for plots and reports, never re-simulate)."""
    with h5py.File(path, "r") as h5:
        t = h5["t"][()]
        sig = {k: h5[k][()] for k in h5.keys() if k != "t"}
        units = {k: str(h5[k].attrs.get("units", "")) for k in h5.keys() if k != "t"}
        attrs = {k: (v.tolist() if getattr(v, "size", 1) != 1 else v.item() if hasattr(v, "item") else v) for k, v in h5.attrs.items()}
    return Trajectory(t, sig, units, attrs)


def read_meta(folder: Path) -> dict:
    return json.loads((Path(folder) / "meta.json").read_text())
