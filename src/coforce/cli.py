"""Command-line interface: ``coforce list | run | reproduce | report | view | export | bench |
sweep | launch | node``.

Exit codes: 0 success; 1 a claim failed (reproduce); 2 bad input or a file that cannot be
written (one line per error naming the file and field, up to five errors of a file at once; no
traceback unless ``--debug``); 3 a run stopped on numerical trouble (its data up to that point
is kept, ``meta.json`` says ``"status": "aborted"`` and why); 130 Ctrl-C (SIGINT), 143 SIGTERM:
the run in progress keeps its data and says ``"interrupted"``, finished runs are untouched
(coforce.interrupts).
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.markup import escape

from coforce import interrupts
from coforce.errors import CoforceError

#: help as plain text: rich markup would eat a unit such as "[s]" (strike-through) and print
#: "<bool>" for flags; -h as well as --help
_HELP = {
    "rich_markup_mode": None,
    "context_settings": {"help_option_names": ["-h", "--help"]},
}


def _readable_argument_types() -> None:
    """A variadic argument's help shows its metavar, e.g. ``NAME...``, not ``NAME <list[str]>``
    (typer prints the annotation's type after the metavar of an argument, but not of an option)."""
    from typer.core import TyperArgument

    plain = TyperArgument.display_type_rich

    def display(self, ctx):
        return None if self.nargs == -1 else plain(self, ctx)

    if not getattr(plain, "_coforce", False):
        display._coforce = True
        TyperArgument.display_type_rich = display


_readable_argument_types()

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Model-based motion and force control of constrained robots (Liu & Arimoto 1996, ...).",
    **_HELP,
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        print(f"coforce {version('coforce')}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
) -> None:
    """Model-based motion and force control of constrained robots (Liu & Arimoto 1996, ...)."""


OutOpt = typer.Option(
    Path("coforce-out"), "--out", help="output folder; each run writes OUT/<scenario>/"
)


@app.command("list")
def list_cmd() -> None:
    """The shipped scenarios with one-line descriptions."""
    from rich.console import Console
    from rich.table import Table

    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_names, library_path

    table = Table(show_header=True, header_style="bold")
    table.add_column("scenario", no_wrap=True)  # a name is copied from here: never broken
    table.add_column("controller")
    table.add_column("description")
    for name in library_names():
        sc, _ = load_scenario(library_path(name))
        table.add_row(name, sc.scenario.controller, sc.scenario.description)
    Console().print(table)


def _host(host: str | None) -> list[str]:
    """``--host`` as the override it stands for (a TOML string)."""
    if host is None:
        return []
    import json

    return [f"franka.host={json.dumps(host)}"]


def _fmt(x) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


class _LoopProgress:
    """A progress bar for a long run: it appears once a run has taken ``after_s`` of wall time
    (short runs stay quiet) and follows whichever simulation loop is running (a run may have
    several: identification experiments, or two plants side by side)."""

    def __init__(self, console, label: str, after_s: float = 2.0):
        self.console, self.label, self.after_s = console, label, after_s
        self.prog = self.task = None

    def __call__(self, k: int, K: int) -> None:
        import time

        interrupts.check()  # after a stop, the next loop stops at once (coforce.interrupts)
        if self.prog is None:
            if time.perf_counter() - self.t0 < self.after_s:
                return
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.prog = Progress(
                TextColumn(f"[bold]{self.label}[/]"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=self.console,
                transient=True,
            )
            self.prog.start()
            self.task = self.prog.add_task("", total=K)
        self.prog.update(self.task, completed=k, total=K)

    def __enter__(self):
        import time

        from coforce.sim.progress import reporting

        self.t0 = time.perf_counter()
        self._ctx = reporting(self)
        self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        self._ctx.__exit__(*exc)
        if self.prog is not None:
            self.prog.stop()
        return False


@app.command("run")
def run_cmd(
    scenario: str = typer.Argument(
        ..., help="a scenario name (see `coforce list`) or a .toml file"
    ),
    out: Path = OutOpt,
    duration: float | None = typer.Option(
        None, "--duration", help="override scenario.duration_s [s]"
    ),
    set_: list[str] = typer.Option(
        [],
        "--set",
        metavar="KEY=VALUE",
        help="override a field: dotted.key=value (TOML syntax), repeatable",
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="run even gains the control period cannot hold (control.gain_check = false)",
    ),
    host: str | None = typer.Option(
        None,
        "--host",
        help="a Franka scenario on this robot instead of franky-sim, two arms: ADDR1,ADDR2 (franka.host; docs/franka.md)",
    ),
) -> None:
    """Run one scenario and write its run folder."""
    from rich.console import Console

    from coforce.kinds.pipeline import run_scenario

    if duration is not None and not duration > 0:
        raise CoforceError(f"--duration must be > 0, got {duration}")
    c = Console()
    with _LoopProgress(c, scenario):
        r = run_scenario(
            scenario,
            out_dir=out,
            duration_s=duration,
            overrides=set_ + _force(scenario, force) + _host(host),
            before=_warn,
        )
    c.print(f"[bold]{escape(r.name)}[/]: {r.status} → {escape(str(r.folder))}")
    import json

    for note in json.loads((r.folder / "meta.json").read_text()).get("notes") or []:
        c.print(f"  note: {note}", markup=False)
    from rich.table import Table

    table = Table(
        "metric", "value", title="metrics (every one in metrics.json)", title_justify="left"
    )
    for k in (
        "final_joint_error_rad",
        "final_force_error_N",
        "max_constraint_residual",
        "force_settling_time_s",
        "final_load_position_error_m",
        "final_squeeze_error_N",
        "max_force_deviation_N",
        "max_contact_angle_deg",
        "squeeze_dim_estimated",
        "squeeze_principal_angle_deg",
        "experiments_to_full_rank",
        "squeeze_line_angle_deg",
        "final_box_position_error_m",
        "squeeze_offset_N",
        "predicted_squeeze_offset_N",
        "max_squeeze_deviation_N",
        "drift_along_line_m_s",
        "force_error_rms_late_N",
        "estimate_error_rms_N",
        "path_error_rms_late_m",
        "period_median_ms",
        "late_share",
        "missed_share",
        "realtime_factor",
    ):
        if k in r.metrics:
            table.add_row(k, _fmt(r.metrics[k]))
    if table.row_count:
        c.print(table)
    if r.metrics.get("timing_flagged"):
        c.print(
            f"  timing: {r.metrics['late_share']:.1%} of the cycles were late (over 1.5 ms), "
            f"beyond the budget of {r.metrics['late_budget']:.1%} (franka.late_budget)",
            markup=False,
        )
    if r.status != "complete":
        print(
            f"coforce: run {r.status}: {r.diagnosis} (data up to that point kept in {r.folder})",
            file=sys.stderr,
        )
        _SAID.append(r.status)
        raise typer.Exit(interrupts.exit_code() if r.status == "interrupted" else 3)


def _warn(prepared) -> None:
    """The build's warnings (notes starting "WARNING:"), on stderr before the run starts."""
    for note in getattr(prepared.setup, "notes", None) or []:
        if str(note).startswith("WARNING:"):
            print(f"coforce: {note}", file=sys.stderr, flush=True)


def _force(scenario: str, force: bool) -> list[str]:
    """--force as an override, for the kinds that check their gains (``control.gain_check``)."""
    if not force:
        return []
    from coforce.kinds import schemas
    from coforce.scenarios.files import read_toml
    from coforce.scenarios.library import resolve_scenario

    raw = read_toml(resolve_scenario(scenario))
    schema = schemas().get(str(raw.get("scenario", {}).get("kind", "liu-arimoto")))
    control = getattr(schema, "model_fields", {}).get("control")
    has = control is not None and "gain_check" in getattr(control.annotation, "model_fields", {})
    return ["control.gain_check=false"] if has else []


@app.command("reproduce")
def reproduce_cmd(
    names: list[str] = typer.Argument(
        None, metavar="NAME", help="paper scenarios to run (default: all)"
    ),
    out: Path = OutOpt,
    duration: float | None = typer.Option(
        None,
        "--duration",
        help="override every scenario's duration [s] (claims are for the full run)",
    ),
    fresh: bool = typer.Option(
        False,
        "--fresh",
        help="run every scenario again, even those whose run folder is complete and current",
    ),
    animate: str = typer.Option(
        "default",
        "--animate",
        help="the report's animations: default (one per paper), all, or none",
    ),
    verbose: bool = typer.Option(
        False, "--verbose", "-v", help="print every claim's measured value (the full table)"
    ),
) -> None:
    """Run the paper scenarios, check every published claim, print one line per scenario and any
    failed claim (exit 0 only if all hold; --verbose: the full table). Resumes: a scenario whose
    run folder is complete, of the same scenario and coforce version, is read back instead of
    run again (each one skipped is printed with the reason; --fresh runs all)."""
    from rich.console import Console

    from coforce.reproduce import missing_extras, paper_scenarios, reproduce, unchecked_claims

    _check_animate(animate)
    if duration is not None and not duration > 0:
        raise CoforceError(f"--duration must be > 0, got {duration}")
    c = Console() if sys.stdout.isatty() else Console(width=220 if verbose else 150)
    wanted = names or paper_scenarios()
    expected = len(wanted) - len(missing_extras(wanted))  # the bar counts the runs only
    with _ReproduceProgress(c, expected) as bar:
        runs, claims = reproduce(
            names or None, out_dir=out, duration_s=duration, progress=bar.scenario, fresh=fresh
        )
        bar.done()
        from coforce.bench import bench_rows
        from coforce.report.html import write_report

        unchecked = unchecked_claims(names or paper_scenarios())
        _save_views(out, animate, progress=bar.label)
        report = write_report(
            out, animate=animate, bench_rows=bench_rows, unchecked=unchecked, progress=bar.frame
        )
    if verbose:
        _claims_table(c, claims)
    else:
        _claims_summary(c, claims, runs)
    for r in runs.values():
        if r.status != "complete":
            c.print(f"[red]{escape(f'{r.name}: {r.status}: {r.diagnosis}')}[/]")
    study = out / "rigid-grasp-speed-study" / "study.json"
    if study.exists():
        import json

        from rich.table import Table

        d = json.loads(study.read_text())
        st = Table(
            title="Measured comparison (reported, not pass/fail): max ‖f − f_des‖ [N] on the 0.32 m move, by move time [s]"
        )
        times = sorted({r["move_time_s"] for r in d["rows"]}, reverse=True)
        st.add_column("scheme")
        for t in times:
            st.add_column(f"{t:g} s")
        st.add_column("achievable move time")
        for scheme in dict.fromkeys(r["scheme"] for r in d["rows"]):
            vals = {
                r["move_time_s"]: r["max_force_deviation_N"]
                for r in d["rows"]
                if r["scheme"] == scheme
            }
            st.add_row(
                escape(scheme),
                *[_fmt(vals.get(t)) for t in times],
                _fmt(d["summary"]["achievable_move_time_s"].get(scheme)),
            )
        c.print(st)
    n_fail = sum(not cl.passed for cl in claims)
    c.print(
        f"{len(claims) - n_fail}/{len(claims)} claims hold; run folders in {out}/; report: {report}"
    )
    for extra, count, skipped in unchecked:
        c.print(
            f"{count} claims not checked ({len(skipped)} scenarios skipped: "
            f"{', '.join(skipped)}): pip install '.[{extra}]'",
            markup=False,
            style="yellow",
        )
    if n_fail or any(r.status != "complete" for r in runs.values()):
        raise typer.Exit(1)


def _needed(cl) -> str:
    if cl.reference_label == _fmt(cl.reference) or cl.reference is None:
        return f"{cl.op} {cl.reference_label}"
    return f"{cl.op} {_fmt(cl.reference)} ({cl.reference_label})"


def _claims_table(c, claims) -> None:
    """Every claim, one row each; names (scenario, metric) are never broken or cut."""
    from rich.table import Table

    table = Table(title="Published claims: measured values", show_lines=False)
    width = {
        "scenario": max([len("scenario")] + [len(cl.scenario) for cl in claims]),
        "metric": max([len("metric")] + [len(cl.metric) for cl in claims]),
    }
    table.add_column("scenario", no_wrap=True, min_width=width["scenario"])
    table.add_column("claim", overflow="fold", ratio=1)
    table.add_column("metric", no_wrap=True, min_width=width["metric"])
    for col in ("measured", "needed", "result"):
        table.add_column(col, no_wrap=True)
    for cl in claims:
        table.add_row(
            escape(cl.scenario),
            escape(cl.text),
            escape(cl.metric),
            _fmt(cl.measured),
            escape(_needed(cl)),
            "[green]pass[/]" if cl.passed else "[red]FAIL[/]",
        )
    c.print(table)


def _claims_summary(c, claims, runs) -> None:
    """One line per scenario (claims held / total; a run that did not complete fails its claims
    and says how it ended), then each failed claim with its numbers."""
    by: dict[str, list] = {}
    for cl in claims:
        by.setdefault(cl.scenario, []).append(cl)
    w = max((len(n) for n in by), default=0)
    for n, cls in by.items():
        held = sum(cl.passed for cl in cls)
        style = "green" if held == len(cls) else "red"
        r = runs.get(n)
        ended = f" (the run ended {r.status})" if r is not None and r.status != "complete" else ""
        c.print(
            f"  {n:<{w}}  {held}/{len(cls)} claims hold{ended}",
            style=style,
            markup=False,
            highlight=False,
        )
    failed = [cl for cl in claims if not cl.passed]
    if failed:
        c.print(f"{len(failed)} claims do not hold:", style="red", markup=False, highlight=False)
        for cl in failed:
            c.print(
                f"  {cl.scenario}: {cl.text} ({cl.metric} = {_fmt(cl.measured)}, needed {_needed(cl)})",
                style="red",
                markup=False,
                highlight=False,
            )
    c.print(
        "(coforce reproduce --verbose: every claim's measured value)", style="dim", markup=False
    )


class _ReproduceProgress:
    """reproduce's progress: a bar over the scenarios that run (a skipped one is said, not
    counted), a second one inside the running scenario (its simulation loops' samples, i.e.
    simulated time; the speed study's runs too), then the report's animations frame by frame."""

    def __init__(self, console, expected: int):
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self.expected, self.seen = expected, []
        self.prog = Progress(
            TextColumn("{task.fields[label]}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
        )
        self.task = self.prog.add_task("", total=expected, label="reproduce")
        self.inner = self.prog.add_task("", total=1, label="", visible=False)

    def __enter__(self):
        from coforce.sim.progress import reporting

        self.prog.start()
        self._ctx = reporting(self.samples)
        self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        self._ctx.__exit__(*exc)
        self.prog.stop()
        return False

    def scenario(self, n: str) -> None:
        if "(skipped:" in n:  # not a step of the bar: said, and counted at the end
            self.prog.console.print(f"  {n}", markup=False)
            return
        if self.seen:
            self.prog.advance(self.task)
        self.seen.append(n)
        if "(" in n:  # read back, or run again, and why
            self.prog.console.print(f"  {n}", markup=False)  # "pip install '.[mujoco]'"
        name = n.split(" (")[0]
        self.prog.update(
            self.task,
            label=f"reproduce {escape(name)}",
            total=max(self.expected, len(self.seen)),
        )
        self.prog.update(self.inner, visible=False, completed=0)

    def samples(self, k: int, K: int) -> None:
        interrupts.check()  # after a stop, the next loop stops at once (coforce.interrupts)
        self.prog.update(
            self.inner, completed=k, total=K, visible=True, label="  simulated samples"
        )

    def done(self) -> None:
        self.prog.update(
            self.task, completed=max(self.expected, len(self.seen)), label="reproduce done"
        )
        self.prog.update(self.inner, visible=False)

    def label(self, text: str) -> None:
        self.prog.update(self.inner, visible=True, completed=0, total=None, label=escape(text))

    def frame(self, run: str, i: int, n: int) -> None:
        self.prog.update(
            self.inner,
            completed=i + 1,
            total=n,
            visible=True,
            label=f"  animating {escape(run)}",
        )


def _save_views(out: Path, animate: str, progress=None) -> None:
    """The 3-D playback ``figures/view.html`` (coforce view --save) of the runs the report
    animates (one per paper by default, every run with ``all``), when the [view] extra is
    installed and the file is missing; the report links it. A run it cannot draw is said in
    one line and left without one."""
    if animate == "none":
        return
    from coforce.report.html import DEFAULT_ANIMATIONS

    try:
        from coforce.view import save_html
    except ImportError:
        return
    from coforce.kinds.scene import load_scene
    from coforce.results.atomic import staged_file

    for folder in sorted(p.parent for p in out.glob("*/trajectory.h5")):
        target = folder / "figures" / "view.html"
        if target.exists() or (animate != "all" and folder.name not in DEFAULT_ANIMATIONS):
            continue
        if progress is not None:
            progress(f"  3-D playback {folder.name}")
        try:
            with staged_file(target) as tmp:
                save_html(load_scene(folder), tmp)
        except (CoforceError, OSError) as exc:
            print(f"{folder.name}: no 3-D playback: {str(exc).splitlines()[0]}", file=sys.stderr)


def _check_animate(animate: str) -> None:
    if animate not in ("default", "all", "none"):
        raise CoforceError(f"--animate must be default, all or none, got {animate!r}")


@app.command("report")
def report_cmd(
    out: Path = typer.Argument(
        Path("coforce-out"), help="the output folder of `coforce run` / `reproduce` / `sweep`"
    ),
    animate: str = typer.Option(
        "default", "--animate", help="draw animations: default (one per paper), all, or none"
    ),
) -> None:
    """Write OUT/report.html (self-contained, figures embedded) from the run folders in OUT."""
    from coforce.bench import bench_rows
    from coforce.report.html import write_report

    _check_animate(animate)
    if not out.is_dir():
        raise CoforceError(
            f"{out}: no such folder (run `coforce reproduce` first, or name its --out folder)"
        )
    from coforce.reproduce import paper_scenarios, unchecked_claims

    unchecked = unchecked_claims(paper_scenarios())
    _save_views(out, animate)
    print(
        f"report: {write_report(out, animate=animate, bench_rows=bench_rows, unchecked=unchecked)}"
    )


@app.command("export")
def export_cmd(
    run_folder: Path = typer.Argument(
        ..., metavar="RUN_FOLDER", help="a run folder (what `coforce run` wrote)"
    ),
    fmt: str = typer.Option(
        ..., "--format", metavar="mcap|rosbag2", help="mcap: one .mcap file; rosbag2: a folder"
    ),
    out: Path | None = typer.Option(
        None,
        "--out",
        help="where to write (default RUN_FOLDER/run.mcap, or the folder RUN_FOLDER/rosbag2)",
    ),
    rate: float | None = typer.Option(
        None,
        "--rate",
        metavar="HZ",
        help="keep about HZ samples per second of joints, forces and tf (default: every sample)",
    ),
) -> None:
    """Write a run as ROS 2 messages (joint states, wrenches, tf, surface markers) for Foxglove
    or `ros2 bag`: one .mcap file, or a rosbag2 folder."""
    from coforce.export import FORMATS, default_out, export_scene, need_export, topics

    if fmt not in FORMATS:
        raise CoforceError(f"--format must be mcap or rosbag2, got {fmt!r}")
    if rate is not None and not rate > 0:
        raise CoforceError(f"--rate must be a positive number of Hz, got {rate}")
    if not run_folder.is_dir():
        raise CoforceError(f"{run_folder}: no such run folder")
    if not (run_folder / "trajectory.h5").is_file():
        raise CoforceError(
            f"{run_folder}: no trajectory.h5 (not a run folder, or the run wrote none)"
        )
    need_export()
    from coforce.kinds.scene import load_scene

    scene = load_scene(run_folder)
    path = export_scene(scene, out or default_out(run_folder, fmt), fmt, rate_hz=rate)
    print(f"export: {path} ({len(topics(scene))} topics, {len(scene.t)} samples)")


@app.command("view")
def view_cmd(
    run_folder: Path = typer.Argument(..., help="a run folder (coforce run writes one)"),
    port: int = typer.Option(
        8080, "--port", help="the port to serve on (the next free one if taken)"
    ),
    host: str = typer.Option(
        "127.0.0.1", "--host", help="the address to serve on (127.0.0.1: this computer only)"
    ),
    save: Path | None = typer.Option(
        None,
        "--save",
        help="write the playback as one self-contained HTML file instead of serving it",
    ),
) -> None:
    """See a run in 3-D in the browser: the arms, the surface, the load, the forces and the
    desired path, with a timeline, play/pause and speed. Serves until Ctrl-C."""
    from coforce.view import need_viser

    if not 0 <= port <= 65535:
        raise CoforceError(f"--port must be 0..65535, got {port}")
    need_viser()
    if not run_folder.is_dir():
        raise CoforceError(f"{run_folder}: no such folder (a run folder that coforce run wrote)")
    from coforce.kinds.scene import load_scene

    scene = load_scene(run_folder)
    if save is not None:
        from coforce.view import save_html

        print(f"coforce view: wrote {save_html(scene, save)} (open it in a browser)")
        return
    from coforce.view import serve

    def ready(viewer) -> None:
        print(f"coforce view: {viewer.url} (Ctrl-C to stop)", flush=True)

    try:
        serve(scene, host=host, port=port, on_ready=ready)
    except (KeyboardInterrupt, interrupts.Terminated):
        _SAID.append("view")
        print("coforce view: stopped", file=sys.stderr)
        raise typer.Exit(interrupts.exit_code()) from None


@app.command("bench")
def bench_cmd(
    quick: bool = typer.Option(False, "--quick", help="fewer repeats (under a minute)"),
    json_out: Path | None = typer.Option(
        None, "--json", help="also write the figures to this JSON file"
    ),
    figure: Path | None = typer.Option(
        None, "--figure", help="also draw the scaling figure (cost against N) to this PNG"
    ),
    runtime_seconds: float | None = typer.Option(
        None,
        "--runtime-seconds",
        help="seconds of each distributed real-time figure (default 2 with --quick, else 10)",
    ),
) -> None:
    """Every speed figure with its target, measured in one run (medians, min and max, the machine)."""
    import coforce.bench

    coforce.bench.RUNTIME_SECONDS = runtime_seconds
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from coforce.bench import BENCH_STAGES, plot_scaling, print_bench, run_bench

    stages = [s for s in BENCH_STAGES if not (quick and s == "profile")]
    with Progress(
        TextColumn("[bold]bench[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as prog:
        task = prog.add_task("", total=len(stages))
        res = run_bench(
            quick=quick,
            progress=lambda name: prog.update(task, completed=stages.index(name), description=name),
        )
    print_bench(res)
    if figure is not None:
        plot_scaling(res["scaling"], figure)
    if json_out is not None:
        import json

        json_out.write_text(json.dumps(res, indent=2) + "\n")


@app.command("sweep")
def sweep_cmd(
    target: str = typer.Argument(
        ..., help="a scenario (name or .toml) with --param, or a sweep file / shipped sweep name"
    ),
    param: list[str] = typer.Option(
        [],
        "--param",
        metavar="KEY=V1,V2,...",
        help="dotted.key=v1,v2,... (TOML values), repeatable: the grid",
    ),
    seeds: int | None = typer.Option(
        None, "--seeds", help="also run scenario.seed = 0 … N−1 at every point"
    ),
    set_: list[str] = typer.Option(
        [], "--set", metavar="KEY=VALUE", help="a fixed override of every point, repeatable"
    ),
    duration: float | None = typer.Option(
        None, "--duration", help="override every point's scenario.duration_s [s]"
    ),
    out: Path = OutOpt,
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        help="address of a running dask scheduler (default: a local cluster on 127.0.0.1)",
    ),
    workers: int = typer.Option(2, "--workers", help="local cluster: worker processes"),
    serial: bool = typer.Option(
        False, "--serial", help="run the points one after the other in this process"
    ),
) -> None:
    """Run a grid of runs (resumable), then write sweep.csv, sweep.h5 and figures."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from coforce.sweep import SweepSpec, library_sweeps, load_sweep_file, parse_param

    lib = library_sweeps()
    if target in lib or (
        target.endswith(".toml")
        and Path(target).is_file()
        and "[sweep]" in Path(target).read_text()
    ):
        spec = load_sweep_file(lib.get(target, Path(target)))
        spec.params += [parse_param(p) for p in param]
        spec.fixed += list(set_)
        if seeds is not None:
            spec.seeds = seeds
    else:
        spec = SweepSpec(target, [parse_param(p) for p in param], seeds=seeds, fixed=list(set_))
    if duration is not None:
        spec.fixed.append(f"scenario.duration_s={duration!r}")
    if workers < 1:
        raise CoforceError(f"--workers must be >= 1, got {workers}")
    from coforce.results.atomic import check_writable
    from coforce.sweep import run_sweep

    check_writable(out)

    c = Console()
    with Progress(
        TextColumn(f"[bold]{spec.name}[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=c,
        transient=False,
    ) as prog:
        task = prog.add_task("points", total=None)
        res = run_sweep(
            spec,
            out_dir=out,
            scheduler=scheduler,
            workers=workers,
            serial=serial,
            progress=lambda done, total: prog.update(task, completed=done, total=total),
        )
    bad = [r for r in res["rows"] if r["status"] != "complete"]
    c.print(
        f"{len(res['rows'])} points ({res['skipped']} already done, {res['ran']} run in {res['wall_s']:.1f} s); "
        f"{len(bad)} not complete; table: {res['folder'] / 'sweep.csv'}"
    )


node_app = typer.Typer(
    no_args_is_help=True,
    help="Start one node of a distributed run (the plant, or one robot's controller).",
    **_HELP,
)
app.add_typer(node_app, name="node")


def _need_zenoh() -> None:
    try:
        import zenoh  # noqa: F401
    except ImportError:
        raise CoforceError(
            "the distributed runtime needs eclipse-zenoh: pip install '.[runtime]'"
        ) from None


def _net(delay: list[str], loss: list[str], seed: int):
    """--delay I=D / --loss I=P (repeatable) → NetworkModel."""
    from coforce.runtime.link import NetworkModel

    def parse(items, what, conv):
        out = {}
        for it in items:
            i, sep, v = it.partition("=")
            try:
                out[int(i)] = conv(v)
            except ValueError:
                raise CoforceError(
                    f"--{what}: {it!r} is not ROBOT=VALUE (e.g. 1=2 or 1=0.05)"
                ) from None
            if not sep or int(i) < 0:
                raise CoforceError(f"--{what}: {it!r} is not ROBOT=VALUE (e.g. 1=2 or 1=0.05)")
        return out

    d, p = parse(delay, "delay", int), parse(loss, "loss", float)
    n = max([*d, *p], default=-1) + 1
    return NetworkModel(
        tuple(d.get(i, 0) for i in range(n)), tuple(p.get(i, 0.0) for i in range(n)), seed
    )


ModeOpt = typer.Option(
    "lockstep", "--mode", help="lockstep (simulated time, exact) or realtime (wall-clock pacing)"
)
DelayOpt = typer.Option(
    [],
    "--delay",
    metavar="ROBOT=SAMPLES",
    help="inject a measurement delay: ROBOT=SAMPLES, repeatable",
)
LossOpt = typer.Option(
    [], "--loss", metavar="ROBOT=P", help="inject measurement loss: ROBOT=PROBABILITY, repeatable"
)
NetSeedOpt = typer.Option(0, "--net-seed", help="seed of the injected loss")
LockTimeoutOpt = typer.Option(
    1.0, "--lockstep-timeout", help="lock-step watchdog: wall time to wait for a command [s]"
)


@app.command("launch")
def launch_cmd(
    scenario: str = typer.Argument(..., help="a scenario name or a .toml file"),
    out: Path = OutOpt,
    mode: str = ModeOpt,
    duration: float | None = typer.Option(
        None, "--duration", help="override scenario.duration_s [s]"
    ),
    set_: list[str] = typer.Option(
        [], "--set", metavar="KEY=VALUE", help="override a field: dotted.key=value, repeatable"
    ),
    timeout: float = typer.Option(
        600.0, "--timeout", help="stop everything after this wall time [s]"
    ),
    delay: list[str] = DelayOpt,
    loss: list[str] = LossOpt,
    net_seed: int = NetSeedOpt,
    lockstep_timeout: float = LockTimeoutOpt,
) -> None:
    """Run the plant and each robot's controller as separate processes over Zenoh (loopback)."""
    _need_zenoh()
    from rich.console import Console

    from coforce.runtime.nodes import launch

    if mode not in ("lockstep", "realtime"):
        raise CoforceError(f"--mode must be lockstep or realtime, got {mode!r}")
    _net(delay, loss, net_seed)  # bad values: one line before anything starts
    net_args = (
        [a for x in delay for a in ("--delay", x)]
        + [a for x in loss for a in ("--loss", x)]
        + ["--net-seed", str(net_seed)]
    )
    rc, folder, logs = launch(
        scenario,
        out_dir=out,
        mode=mode,
        overrides=set_,
        duration_s=duration,
        timeout_s=timeout,
        net_args=net_args,
        lockstep_timeout_s=lockstep_timeout,
    )
    c = Console()
    if folder is None:
        tail = (
            (logs / "plant.log").read_text().strip().splitlines()[-1:]
            if (logs / "plant.log").exists()
            else []
        )
        raise CoforceError(
            f"the plant node failed ({tail[0] if tail else 'no output'}); logs in {logs}"
        )
    import json

    meta = json.loads((folder / "meta.json").read_text())
    if meta["status"] == "running":
        tail = (logs / "plant.log").read_text().strip().splitlines()[-1:]
        raise CoforceError(
            f"the plant node stopped without finishing the run ({tail[0] if tail else 'no output'}); "
            f"its log and the controllers' are in {logs}"
        )
    c.print(
        f"[bold]{escape(meta['scenario'])}[/]: {meta['status']} ({mode}) → {escape(str(folder))}"
    )
    rt = folder / "runtime.json"
    if rt.exists():
        for i, r in enumerate(json.loads(rt.read_text())["robots"]):
            c.print(
                f"  robot {i}: {r['answered']}/{r['sent']} answered, round trip median {_fmt(r['rtt_median_us'])} µs, "
                f"p99 {_fmt(r['rtt_p99_us'])} µs, deadline misses {r['deadline_misses']}"
                + (f", FAULT: {r['fault']['reason']}" if r["fault"] else "")
            )
    if meta["status"] != "complete":
        print(
            f"coforce: run {meta['status']}: {meta.get('diagnosis')} (data kept in {folder})",
            file=sys.stderr,
        )
        raise typer.Exit(3)
    if rc not in (0, None):
        raise typer.Exit(rc)


#: the run's secret for nodes started by hand (coforce launch hands its nodes one itself)
SecretOpt = typer.Option(
    None,
    "--secret-file",
    metavar="FILE",
    help="a file whose first line is the run's secret, the same for every node: the plant then "
    "accepts only the controllers that hold it (default: $COFORCE_RUNTIME_SECRET, else none)",
)


@node_app.command("plant")
def node_plant_cmd(
    scenario: str = typer.Argument(..., help="a scenario name or a .toml file"),
    listen: str = typer.Option(
        "tcp/127.0.0.1:7447",
        "--listen",
        help="the endpoint controllers connect to (loopback unless you name another)",
    ),
    run_id: str | None = typer.Option(
        None,
        "--run-id",
        help="32 hex digits, the same on every node (default: from the scenario's hash)",
    ),
    out: Path = OutOpt,
    mode: str = ModeOpt,
    duration: float | None = typer.Option(
        None, "--duration", help="override scenario.duration_s [s]"
    ),
    set_: list[str] = typer.Option(
        [],
        "--set",
        metavar="KEY=VALUE",
        help="override a field, repeatable (the same on every node)",
    ),
    delay: list[str] = DelayOpt,
    loss: list[str] = LossOpt,
    net_seed: int = NetSeedOpt,
    lockstep_timeout: float = LockTimeoutOpt,
    watchdog_periods: int | None = typer.Option(
        None, "--watchdog-periods", help="real-time watchdog (default: 10 ms worth)"
    ),
    hello_timeout: float = typer.Option(
        30.0, "--hello-timeout", help="wait this long for every controller to connect [s]"
    ),
    secret_file: str | None = SecretOpt,
) -> None:
    """The plant: simulates, sends each robot its own measurement, applies the commands."""
    _need_zenoh()
    from coforce.runtime.nodes import run_plant_node
    from coforce.runtime.wire import read_secret

    run_id = _run_id(
        run_id,
        scenario,
        list(set_) + ([f"scenario.duration_s={float(duration)!r}"] if duration is not None else []),
    )
    if mode not in ("lockstep", "realtime"):
        raise CoforceError(f"--mode must be lockstep or realtime, got {mode!r}")
    r = run_plant_node(
        scenario,
        listen=listen,
        run_id=run_id,
        out_dir=out,
        mode=mode,
        overrides=set_,
        duration_s=duration,
        net=_net(delay, loss, net_seed),
        lockstep_timeout_s=lockstep_timeout,
        watchdog_periods=watchdog_periods,
        hello_timeout_s=hello_timeout,
        secret=read_secret(secret_file),
    )
    print(f"{r.name}: {r.status} -> {r.folder}")
    if r.status != "complete":
        print(f"coforce: run {r.status}: {r.diagnosis} (data kept in {r.folder})", file=sys.stderr)
        _SAID.append(r.status)
        raise typer.Exit(interrupts.exit_code() if r.status == "interrupted" else 3)


@node_app.command("controller")
def node_controller_cmd(
    scenario: str = typer.Argument(
        ..., help="the same scenario (and --set options) as the plant's"
    ),
    robot: int = typer.Option(
        ..., "--robot", help="which robot's controller this process runs (0-based)"
    ),
    connect: str = typer.Option("tcp/127.0.0.1:7447", "--connect", help="the plant's endpoint"),
    run_id: str | None = typer.Option(
        None,
        "--run-id",
        help="the plant's run id (default: from the scenario's hash, as on the plant)",
    ),
    set_: list[str] = typer.Option(
        [],
        "--set",
        metavar="KEY=VALUE",
        help="override a field, repeatable (the same on every node)",
    ),
    duration: float | None = typer.Option(
        None, "--duration", help="override scenario.duration_s [s] (as on the plant)"
    ),
    idle_timeout: float = typer.Option(
        30.0, "--idle-timeout", help="leave when the plant is silent this long [s]"
    ),
    secret_file: str | None = SecretOpt,
) -> None:
    """One robot's controller: answers its own measurements with its own commands."""
    _need_zenoh()
    from coforce.runtime.nodes import serve_controller
    from coforce.runtime.wire import read_secret

    ov = list(set_) + ([f"scenario.duration_s={float(duration)!r}"] if duration is not None else [])
    run_id = _run_id(run_id, scenario, ov)
    st = serve_controller(
        scenario,
        robot=robot,
        connect=connect,
        run_id=run_id,
        overrides=ov,
        idle_timeout_s=idle_timeout,
        secret=read_secret(secret_file),
    )
    print(f"robot {robot}: {st['measurements']} measurements, ended: {st.get('ended')}")


def _run_id(run_id: str | None, scenario: str, overrides: list[str]) -> str:
    """The given run id (checked), or one derived from the scenario as run: nodes started by
    hand with the same scenario and options then agree without being told."""
    if run_id is None:
        from coforce.kinds import load_scenario
        from coforce.results.run_folder import scenario_hash
        from coforce.scenarios.library import resolve_scenario

        return scenario_hash(load_scenario(resolve_scenario(scenario), overrides)[1])[:32]
    if len(run_id) != 32 or any(ch not in "0123456789abcdef" for ch in run_id.lower()):
        raise CoforceError(f"--run-id must be 32 hex digits, got {run_id!r}")
    return run_id.lower()


_SAID: list[str] = []  # a command that explained its own interruption (no second line from main)


def _stopped_line() -> str:
    return (
        f'{interrupts.describe()}: the run in progress, if any, keeps its data, marked "interrupted"; finished runs are untouched '
        f"(`coforce reproduce` and `coforce sweep` resume when run again)"
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: turns CoforceError and usage errors into one line and exit code 2. While it
    runs, Ctrl-C (SIGINT) and SIGTERM stop the command the same way (coforce.interrupts): the
    run in progress is kept and marked "interrupted", exit code 130 or 143; the previous signal
    handlers are restored on return."""
    usage_errors, aborts = _click_exceptions()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    import numpy as np

    from coforce.sim.progress import reporting

    with interrupts.handling():
        try:
            _SAID.clear()
            with (
                np.errstate(all="ignore"),
                reporting(interrupts.check),
            ):  # NaN/overflow is detected and diagnosed by the simulators
                rc = app(args=argv, prog_name="coforce", standalone_mode=False)
            code = rc if isinstance(rc, int) else 0
            if interrupts.requested() or (
                code == 130 and not _SAID
            ):  # typer turns KeyboardInterrupt into exit code 130
                code = interrupts.exit_code()
                if not _SAID:
                    print(f"coforce: {_stopped_line()}", file=sys.stderr)
        except CoforceError as exc:
            if debug:
                raise
            for line in _error_lines(exc):
                print(f"coforce: error: {line}", file=sys.stderr)
            code = 2
        except usage_errors as exc:
            if debug:
                raise
            msg = exc.format_message()
            if msg:  # empty for `coforce` without a command: the help was printed
                print(f"coforce: error: {msg}", file=sys.stderr)
            code = 2
        except (*aborts, KeyboardInterrupt):
            code = interrupts.exit_code()
            print(f"coforce: {_stopped_line()}", file=sys.stderr)
        except OSError as exc:  # e.g. --out names a file, or a folder that cannot be written
            if debug:
                raise
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"coforce: error: {where}{exc.strerror or exc}", file=sys.stderr)
            code = 2
    return code


def _error_lines(exc: CoforceError) -> list[str]:
    """The lines that explain ``exc``: a scenario's errors one per line (at most five, then how
    many more), a shipped scenario named by its name rather than its installed path."""
    from coforce.errors import ScenarioError

    if not isinstance(exc, ScenarioError):
        return [str(exc)]
    from coforce.scenarios.library import renamed_source

    source = renamed_source(exc.source)
    if source != exc.source:
        exc = exc.with_source(source)
    return exc.lines(limit=5)


def _click_exceptions() -> tuple[tuple[type, ...], tuple[type, ...]]:
    """Usage-error and abort exception types of the click that typer uses (recent typer
    vendors click as ``typer._click``; older typer uses the ``click`` package)."""
    usage, abort = [], []
    for modname in ("typer._click.exceptions", "click.exceptions"):
        try:
            mod = __import__(modname, fromlist=["UsageError"])
        except ImportError:
            continue
        usage.append(mod.UsageError)
        if hasattr(mod, "Abort"):
            abort.append(mod.Abort)
    return tuple(usage), tuple(abort)


def entry() -> None:
    """The ``coforce`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
