"""``coforce sweep``: a grid of runs of one scenario, on dask.distributed (``pip install '.[sweep]'``).

A sweep is a scenario plus parameters, each a dotted key with a list of values (``--param
gains.lam=0.005,0.01,0.02`` or a sweep file, below), optionally times seeds. Every grid point is
one ordinary run with those overrides, written to ``<out>/<sweep>/runs/<point id>/``. The point
id is a hash of the overrides, so the same point always lands in the same folder.

Resuming: when a point's run finishes, ``point.json`` is written next to it (atomically) with
the overrides, the hash of the scenario as run, the status and the metrics. A restarted sweep
skips every point whose ``point.json`` matches and reruns the others: an interrupted sweep
loses at most the runs that were in flight.

Results: ``sweep.csv`` and ``sweep.h5`` (one row per point: id, parameters, seed, status,
every scalar metric), and ``figures/<metric>.png``: the metric against the parameter (one
parameter), or a heat map (two; the mean over seeds; aborted points marked ×).

Scheduler: a LocalCluster on 127.0.0.1 (one single-threaded worker process per core, no
dashboard) unless ``--scheduler ADDRESS`` names a running one; ``--serial`` runs in this process.

Sweep file (TOML)::

    [sweep]
    name = "robust-sensor-delay"
    scenario = "liu-arimoto-explicit"
    seeds = 1                     # optional: scenario.seed = 0, 1, … for every point
    metrics = ["final_force_error_N"]
    set = ["scenario.duration_s=2.0"]   # fixed overrides of every point
    [[param]]
    key = "sensor.delay_s"
    values = [0.0, 0.002, 0.005]
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field

from coforce.errors import CoforceError, ScenarioError
from coforce.scenarios.fields import Strict

#: worker environment: one BLAS/OpenMP thread per single-threaded worker (no oversubscription), and
#: no statistical profiler (it samples every worker's stack every 10 ms: measured, it cost 10-20 %)
ONE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
}

__all__ = [
    "SweepSpec",
    "SweepFile",
    "parse_param",
    "load_sweep_file",
    "grid",
    "run_sweep",
    "run_point",
    "library_sweeps",
]


#: a sweep's name, its folder under --out: a scenario name's rule (no '/', no '..')
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
#: what a sweep folder holds (beside the debris of a killed write)
_SWEEP_ENTRIES = {"sweep.json", "sweep.csv", "sweep.h5", "runs", "figures"}


def _folder_name(text: str) -> str:
    """A folder name by the sweep name's rule from any text (a file's stem)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-._")[:100] or "sweep"


def _check_sweep_folder(root: Path) -> None:
    """Refuse (StoreError, one line) a sweep folder that is not coforce's: a symbolic link, a
    file, or a folder with other entries or a ``sweep.json`` coforce did not write; a killed
    sweep's folder (its ``runs/`` only) is resumed."""
    from coforce.results.atomic import StoreError

    for p in (root, root / "runs", root / "figures"):
        if p.is_symlink():
            raise StoreError(
                f"{p}: is a symbolic link; coforce never writes through one; "
                "give another --out or remove the link"
            )
    if not root.exists():
        return
    if not root.is_dir():
        raise StoreError(f"{root}: exists and is not a folder; give another --out or move it away")
    entries = {e.name for e in root.iterdir() if not e.name.startswith(".")}
    ours = False
    if (root / "sweep.json").is_file():
        try:
            d = json.loads((root / "sweep.json").read_text())
            ours = isinstance(d, dict) and {"scenario", "params", "points"} <= set(d)
        except (OSError, ValueError):
            ours = False
    if (
        entries - _SWEEP_ENTRIES
        or ("sweep.json" in entries and not ours)
        or (entries - {"runs"} and not ours)
    ):
        raise StoreError(
            f"{root}: exists with files that are not a coforce sweep's, so it is not written "
            "into; give another --out or another sweep name"
        )


class SweepTable(Strict):
    """The ``[sweep]`` table. ``load_sweep_file`` reads sweep files itself and accepts exactly these
    keys; these models document the format (docs/scenario-format.md)."""

    name: str | None = None
    """The sweep's name and folder ``<out>/<name>/`` (not set: the sweep file's name without .toml)."""
    scenario: str
    """The scenario every point runs: a shipped scenario's name, or a .toml path (relative to the sweep file)."""
    seeds: int | None = None
    """Also run scenario.seed = 0 … seeds − 1 at every point (not set: the scenario's own seed; ``--seeds`` replaces it) [1]."""
    metrics: list[str] = []
    """Metrics drawn in ``figures/`` (default: up to two of final_force_error_N, final_joint_error_rad, final_load_error, max_force_deviation_N that the runs have)."""
    set: list[str] = []
    """Fixed overrides of every point, ``"dotted.key=value"`` (value in TOML syntax), as ``--set``."""
    text: str = ""
    """What the sweep studies, in ``sweep.json`` and in the report."""


class ParamTable(Strict):
    """One ``[[param]]``: an axis of the grid."""

    key: str
    """A scenario field, dotted, e.g. ``"sensor.delay_s"``."""
    values: Annotated[list[Any], Field(min_length=1)]
    """Its values on the grid, each a TOML value of the field's type (a list for a list field) [the field's unit]."""


class SweepFile(Strict):
    """A sweep file: a scenario plus the grid; every combination of the [[param]] values (times the
    seeds) is one point, an ordinary run with those overrides."""

    sweep: SweepTable
    """The scenario, the name, the seeds, fixed overrides and the figures' metrics."""
    param: Annotated[list[ParamTable], Field(min_length=1)]
    """The grid's axes, one [[param]] per key (``--param`` on the command line adds more)."""


@dataclass
class SweepSpec:
    scenario: str
    params: list[tuple[str, list]]
    name: str = ""
    seeds: int | None = None
    metrics: list[str] = field(default_factory=list)
    fixed: list[str] = field(default_factory=list)
    text: str = ""  # what the sweep studies (figures, README)

    def __post_init__(self):
        if not self.params:
            raise ScenarioError(
                "a sweep needs at least one --param dotted.key=v1,v2,...", field="param"
            )
        if not self.name:
            self.name = _folder_name(
                "sweep-"
                + Path(self.scenario).stem
                + "-"
                + "-".join(k.split(".")[-1] for k, _ in self.params)
            )
        if not _NAME.fullmatch(self.name) or ".." in self.name:
            raise ScenarioError(
                f"sweep name {self.name[:60]!r} is not a folder name: letters, digits, "
                "'.', '_' and '-', starting with a letter or digit, at most 100 characters "
                "(the sweep's folder is <out>/<name>/)",
                field="sweep.name",
            )


def _split_top(s: str) -> list[str]:
    """Split at commas that are not inside brackets or quotes (a value may be a list)."""
    out, depth, cur, quote = [], 0, "", None
    for ch in s:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        cur += ch
    out.append(cur)
    return [x.strip() for x in out if x.strip()]


def parse_param(s: str) -> tuple[str, list]:
    """``dotted.key=v1,v2,...`` (each value in TOML syntax) → (key, values)."""
    key, sep, rest = s.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise ScenarioError(
            f"--param {s!r}: write dotted.key=v1,v2,... (values in TOML syntax)", field="param"
        )
    vals = []
    for v in _split_top(rest):
        try:
            vals.append(tomllib.loads(f"x = {v}")["x"])
        except tomllib.TOMLDecodeError:
            raise ScenarioError(
                f"--param {key}: {v!r} is not a TOML value (strings need quotes)", field="param"
            ) from None
    return key, vals


def load_sweep_file(path: Path) -> SweepSpec:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"cannot read the sweep file: {exc}", source=str(path)) from None
    sw = data.get("sweep")
    if not isinstance(sw, dict) or "scenario" not in sw:
        raise ScenarioError(
            "needs a [sweep] table with scenario = NAME_OR_FILE",
            source=str(path),
            field="sweep.scenario",
        )
    params = data.get("param", [])
    if not isinstance(params, list) or not all(
        isinstance(p, dict)
        and isinstance(p.get("key"), str)
        and isinstance(p.get("values"), list)
        and p["values"]
        for p in params
    ):
        raise ScenarioError(
            'each [[param]] needs key = "dotted.key" and a non-empty values = [...]',
            source=str(path),
            field="param",
        )
    unknown = set(sw) - set(SweepTable.model_fields)
    if unknown:
        raise ScenarioError(
            f"unknown key {sorted(unknown)[0]!r}",
            source=str(path),
            field=f"sweep.{sorted(unknown)[0]}",
        )
    scen = sw["scenario"]
    if (scen.endswith(".toml") or "/" in scen) and not Path(
        scen
    ).is_absolute():  # a file, relative to the sweep file
        scen = str(path.parent / scen)
    return SweepSpec(
        scen,
        [(p["key"], list(p["values"])) for p in params],
        name=sw["name"] if "name" in sw else _folder_name(path.stem),
        seeds=sw.get("seeds"),
        metrics=list(sw.get("metrics", [])),
        fixed=list(sw.get("set", [])),
        text=sw.get("text", ""),
    )


def library_sweeps() -> dict[str, Path]:
    from importlib import resources

    folder = resources.files("coforce") / "sweeps"
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if str(p).endswith(".toml")}


def _val(v) -> str:
    from coforce.results.toml_writer import toml_value

    return toml_value(v)


def grid(spec: SweepSpec) -> list[dict]:
    """Every point: {"id", "params" {key: value}, "seed", "overrides"}."""
    pts = []
    seeds = [None] if spec.seeds is None else list(range(int(spec.seeds)))
    for combo in itertools.product(*[vals for _, vals in spec.params]):
        for seed in seeds:
            ov = list(spec.fixed) + [f"{k}={_val(v)}" for (k, _), v in zip(spec.params, combo)]
            if seed is not None:
                ov.append(f"scenario.seed={seed}")
            pid = hashlib.sha256(json.dumps(ov).encode()).hexdigest()[:12]
            pts.append(
                {
                    "id": pid,
                    "params": {k: v for (k, _), v in zip(spec.params, combo)},
                    "seed": seed,
                    "overrides": ov,
                }
            )
    return pts


def _scalar_metrics(m: dict) -> dict:
    return {
        k: (float(v) if v is not None else None)
        for k, v in m.items()
        if isinstance(v, (int, float, type(None))) and not isinstance(v, bool)
    }


def run_point(scenario: str, overrides: list[str], folder: str) -> dict:
    """One grid point (runs in a dask worker): the run, then ``point.json``. Never raises for a
    run that fails: the row says so."""
    from coforce.kinds import load_scenario
    from coforce.kinds.pipeline import run_scenario
    from coforce.results.run_folder import RunFolder, scenario_hash
    from coforce.scenarios.library import resolve_scenario

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    h = scenario_hash(load_scenario(resolve_scenario(scenario), overrides)[1])
    try:
        r = run_scenario(scenario, out_dir=folder, overrides=overrides, figures=False)
        row = {
            "status": r.status,
            "diagnosis": r.diagnosis,
            "metrics": _scalar_metrics(r.metrics),
            "run": str(r.folder),
        }
    except CoforceError as exc:
        row = {"status": "error", "diagnosis": str(exc), "metrics": {}, "run": None}
    row.update({"overrides": overrides, "scenario_hash": h, "wall_s": time.perf_counter() - t0})
    RunFolder(folder).write_json("point.json", row)
    return row


def warm_worker(scenario: str) -> None:
    """Build ``scenario`` once, writing nothing: a fresh worker imports coforce and loads the
    scenario's compiled kernels from numba's cache (seconds), before its first point."""
    from coforce.kinds.pipeline import prepare

    try:
        prepare(scenario, [])
    except CoforceError:  # the points say what is wrong, each in its row
        pass


def _done(folder: Path, overrides: list[str], h: str) -> dict | None:
    p = folder / "point.json"
    if not p.exists():
        return None
    try:
        row = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return (
        row
        if row.get("overrides") == overrides
        and row.get("scenario_hash") == h
        and row.get("status") in ("complete", "aborted")
        else None
    )


def run_sweep(
    spec: SweepSpec,
    *,
    out_dir: Path,
    scheduler: str | None = None,
    workers: int = 2,
    serial: bool = False,
    progress=None,
    figures: bool = True,
) -> dict:
    """Run (or resume) the sweep; returns {"rows", "skipped", "ran", "wall_s", "folder"}."""
    from coforce.kinds import load_scenario
    from coforce.results.run_folder import scenario_hash
    from coforce.scenarios.library import resolve_scenario

    root = Path(out_dir) / spec.name
    _check_sweep_folder(root)
    pts = grid(spec)
    hashes = {}
    for p in pts:  # every point validates before anything runs (one line for a bad value)
        hashes[p["id"]] = scenario_hash(
            load_scenario(resolve_scenario(spec.scenario), p["overrides"])[1]
        )
    rows: dict[str, dict] = {}
    todo = []
    for p in pts:
        row = _done(root / "runs" / p["id"], p["overrides"], hashes[p["id"]])
        if row is not None:
            rows[p["id"]] = row
        else:
            todo.append(p)
    skipped = len(rows)
    if progress:
        progress(len(rows), len(pts))
    # the summary first (ran: None, not finished), so that a sweep stopped anywhere after this,
    # in a point, in its table or its figures, leaves a folder that is recognisably this
    # sweep's and is resumed
    _write_summary(root, spec, len(pts), skipped, None, None)
    t0 = time.perf_counter()
    if todo and serial:
        for p in todo:
            rows[p["id"]] = run_point(spec.scenario, p["overrides"], str(root / "runs" / p["id"]))
            if progress:
                progress(len(rows), len(pts))
    elif todo:
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise CoforceError(
                "sweeps on dask need the sweep extra: pip install '.[sweep]' (or run with --serial)"
            ) from None
        cluster = None
        if scheduler:
            client = Client(scheduler, timeout="20s")
        else:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                env=ONE_THREAD,
            )
            client = Client(cluster)
        try:
            client.run(warm_worker, spec.scenario)  # every worker ready before the first point
            futs = {
                client.submit(
                    run_point,
                    spec.scenario,
                    p["overrides"],
                    str(root / "runs" / p["id"]),
                    pure=False,
                ): p
                for p in todo
            }
            for fut in as_completed(futs):
                rows[futs[fut]["id"]] = fut.result()
                if progress:
                    progress(len(rows), len(pts))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - t0
    table = _table(spec, pts, rows)
    _write_table(root, table)
    _write_summary(root, spec, len(pts), skipped, len(todo), wall)
    if figures:
        _figures(spec, root, table)
    return {"rows": table, "skipped": skipped, "ran": len(todo), "wall_s": wall, "folder": root}


def _write_summary(
    root: Path, spec: SweepSpec, points: int, skipped: int, ran: int | None, wall: float | None
) -> None:
    """``sweep.json``, atomically (a killed sweep never leaves half a file); ``ran`` and
    ``wall_s`` are None until the sweep has run its points."""
    from coforce.results.atomic import atomic_write

    summary = json.dumps(
        {
            "scenario": spec.scenario,
            "params": spec.params,
            "seeds": spec.seeds,
            "text": spec.text,
            "points": points,
            "skipped": skipped,
            "ran": ran,
            "wall_s": wall,
        },
        indent=2,
        default=str,
    )
    root.mkdir(parents=True, exist_ok=True)
    atomic_write(root / "sweep.json", lambda p: p.write_text(summary))


def _table(spec: SweepSpec, pts: list[dict], rows: dict) -> list[dict]:
    out = []
    for p in pts:
        r = rows[p["id"]]
        row = {
            "id": p["id"],
            **{k: p["params"][k] for k, _ in spec.params},
            "seed": p["seed"],
            "status": r["status"],
        }
        row.update(r.get("metrics", {}))
        out.append(row)
    return out


def _write_table(root: Path, table: list[dict]) -> None:
    import h5py

    from coforce.results.atomic import atomic_write

    cols = list(dict.fromkeys(k for r in table for k in r))

    def wcsv(p: Path):
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for r in table:
                w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})

    def wh5(p: Path):
        with h5py.File(p, "w") as h5:
            for c in cols:
                vals = [r.get(c) for r in table]
                if all(
                    isinstance(v, (int, float, type(None))) and not isinstance(v, bool)
                    for v in vals
                ):
                    h5.create_dataset(
                        c, data=np.array([np.nan if v is None else float(v) for v in vals])
                    )
                else:
                    h5.create_dataset(
                        c,
                        data=np.array(
                            [json.dumps(v) if not isinstance(v, str) else v for v in vals],
                            dtype=h5py.string_dtype(),
                        ),
                    )

    root.mkdir(parents=True, exist_ok=True)
    atomic_write(root / "sweep.csv", wcsv)
    atomic_write(root / "sweep.h5", wh5)


def _label(x) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, list):
        return "[" + ", ".join(_label(v) for v in x) + "]"
    return str(x)


def _figures(spec: SweepSpec, root: Path, table: list[dict]) -> None:
    import matplotlib

    from coforce.results.atomic import atomic_write
    from coforce.results.figures import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (
        spec.metrics
        or [
            k
            for k in (
                "final_force_error_N",
                "final_joint_error_rad",
                "final_load_error",
                "max_force_deviation_N",
            )
            if any(k in r for r in table)
        ][:2]
    )
    keys = [k for k, _ in spec.params]
    (root / "figures").mkdir(parents=True, exist_ok=True)
    for m in metrics:
        fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
        if len(keys) == 1:
            xs = spec.params[0][1]
            ys = [
                np.nanmean(
                    [r.get(m) if r.get(m) is not None else np.nan for r in table if r[keys[0]] == x]
                )
                for x in xs
            ]
            bad = [
                x for x in xs if any(r["status"] != "complete" for r in table if r[keys[0]] == x)
            ]
            ax.plot(range(len(xs)), ys, "o-")
            for x in bad:
                ax.plot(
                    xs.index(x), ys[xs.index(x)] if np.isfinite(ys[xs.index(x)]) else 0, "rx", ms=12
                )
            ax.set_xticks(range(len(xs)), [_label(x) for x in xs])
            ax.set_xlabel(keys[0])
            ax.set_ylabel(m)
            if all(np.isfinite(y) and y > 0 for y in ys):
                ax.set_yscale("log")
        else:
            (k1, v1), (k2, v2) = spec.params[0], spec.params[1]
            Z = np.full((len(v2), len(v1)), np.nan)
            for i, a in enumerate(v1):
                for j, b in enumerate(v2):
                    vals = [
                        r.get(m)
                        for r in table
                        if r[k1] == a and r[k2] == b and r.get(m) is not None
                    ]
                    Z[j, i] = np.mean(vals) if vals else np.nan
                    if any(r["status"] != "complete" for r in table if r[k1] == a and r[k2] == b):
                        ax.text(i, j, "×", ha="center", va="center", color="red", fontsize=16)
            fin = Z[np.isfinite(Z)]
            signed = fin.size and fin.min() < 0 < fin.max()
            logs = fin.size and fin.min() > 0 and fin.max() > 100 * fin.min()
            shown = np.log10(Z) if logs else Z
            if (
                signed
            ):  # a sign change matters (e.g. a contact force below zero): diverging colours about 0
                lim = float(np.max(np.abs(fin)))
                im = ax.imshow(
                    shown, origin="lower", aspect="auto", cmap="RdBu", vmin=-lim, vmax=lim
                )
            else:
                im = ax.imshow(shown, origin="lower", aspect="auto", cmap="viridis")
            for i in range(len(v1)):
                for j in range(len(v2)):
                    if np.isfinite(Z[j, i]):
                        ax.text(
                            i,
                            j,
                            f"{Z[j, i]:.3g}",
                            ha="center",
                            va="center",
                            color="k" if signed else "w",
                            fontsize=7,
                        )
            ax.set_xticks(range(len(v1)), [_label(x) for x in v1])
            ax.set_yticks(range(len(v2)), [_label(x) for x in v2])
            ax.set_xlabel(k1)
            ax.set_ylabel(k2)
            fig.colorbar(im, ax=ax, label=("log10 " if logs else "") + m)
        ax.set_title(
            f"{spec.name}: {m}"
            + (" (× = aborted)" if any(r["status"] != "complete" for r in table) else ""),
            fontsize=9,
        )
        save_figure(
            fig,
            root / "figures" / f"{m}.png",
            save=lambda p, fig=fig: atomic_write(
                p, lambda q: fig.savefig(q, dpi=100, format="png")
            ),
        )
