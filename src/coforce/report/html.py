"""``coforce report OUT_DIR``: one self-contained ``report.html`` from the run folders in OUT_DIR.

It reads only what the runs wrote (``meta.json``, ``metrics.json``, ``figures/*.png``, the
claims of each scenario) and never re-simulates. The figures are embedded (base64), so the file
opens anywhere without a network. For each run: the scenario's description and citation, the
paper figure it reproduces (the shipped file's ``[scenario.paper]``), every published claim with
the measured value and pass/fail, the figures, the scenario's parameters as shipped (the lines
marked "chosen" are values the paper does not give, highlighted), and a link to the run folder.
Sweep folders (``sweep.json``) get their table's size and their figures; ``bench.json`` its
table, in the rows the caller's ``bench_rows`` makes (the report imports nothing above it).
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Callable
from datetime import UTC, datetime
from functools import partial
from pathlib import Path

from coforce.scenarios.fields import paper_order

__all__ = ["write_report", "implicit_vs_explicit", "speed_verdict"]

_CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{margin-bottom:.3em}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}td,th{border:1px solid #ddd;padding:.25em .5em;vertical-align:top}
th{background:#f4f4f4}.pass,.allheld{color:#0a0;font-weight:bold}.fail,.notheld{color:#c00;font-weight:bold}
img{max-width:100%;border:1px solid #eee;margin:.3em 0}pre{background:#f8f8f8;padding:.6em;overflow:auto;font-size:.8em}
.chosen{background:#fff3c4}.meta{color:#666;font-size:.85em}details{margin:.4em 0}
figure{margin:.6em 0}figcaption{color:#555;font-size:.85em}.paper{background:#eef4ff;padding:.3em .6em;border-left:3px solid #47c}
.verdict{background:#f3f8ee;padding:.3em .6em;border-left:3px solid #6a4}
"""

_SECTIONS = (
    ("Liu & Arimoto (1996): force control on a moving surface", ("liu-arimoto-",)),
    (
        "Liu & Arimoto's laws on the arms labs have (example-robot-data)",
        ("panda-", "ur5-"),
    ),
    (
        "On a robot's own protocol: Franka FR3 through libfranka (franky-sim): Liu & Arimoto's laws, and the rigid-grasp experiment on two arms",
        ("franka-",),
    ),
    ("Decentralized control of robots rigidly grasping a load: simulation", ("rigid-grasp-",)),
    (
        "Decentralized control of robots rigidly grasping a load: the dual-PUMA experiment, simulated",
        ("dual-puma-",),
    ),
    ("Liu & Arimoto, Section 6: cooperation of several arms", ("cooperation-",)),
    ("Cross-check against MuJoCo", ("mujoco-",)),
)


#: the page checks itself on load (for a headless browser, tests/test_report_browser.py): page errors
#: and console.error calls are counted in <html data-errors>, figures drawn with a non-zero size
#: in <html data-figures="drawn/total">
_SELF_CHECK = """
(function(){var d=document.documentElement;d.dataset.errors='0';
function bad(){d.dataset.errors=String(+d.dataset.errors+1);}
window.addEventListener('error',bad,true);var ce=console.error;console.error=function(){bad();ce.apply(console,arguments);};
window.addEventListener('load',function(){var im=document.images,ok=0;for(var i=0;i<im.length;i++){var r=im[i].getBoundingClientRect();
if(im[i].complete&&im[i].naturalWidth>0&&r.width>0&&r.height>0)ok++;}d.dataset.figures=ok+'/'+im.length;});})();
"""


def _img(path: Path, caption: str = "") -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    img = f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'
    return f"<figure>{img}<figcaption>{caption}</figcaption></figure>" if caption else img


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return "—" if x is None else str(x)
    return f"{x:.4g}" if isinstance(x, (int, float)) else html.escape(str(x))


def _metric_table(runs: dict, names: list[str], metrics: tuple[str, ...]) -> str:
    """Metrics of several runs side by side (a comparison): one row per metric."""
    names = [n for n in names if n in runs]
    head = (
        "<tr><th>metric</th>"
        + "".join(f'<th><a href="#{html.escape(n)}">{html.escape(n)}</a></th>' for n in names)
        + "</tr>"
    )
    rows = [
        f"<tr><td><code>{m}</code></td>"
        + "".join(f"<td>{_fmt(runs[n][2].get(m))}</td>" for n in names)
        + "</tr>"
        for m in metrics
        if any(m in runs[n][2] for n in names)
    ]
    return f"<table>{head}{''.join(rows)}</table>" if rows else ""


#: the comparisons the papers make (or that their conclusions invite): runs side by side
_COMPARISONS = (
    (
        "Implicit vs explicit force control (Liu & Arimoto, Figs. 2 and 3)",
        "The implicit law has no force sensor: its force error decays with the motion error. The explicit law's integral force "
        "feedback makes the force error decay at its own, faster rate.",
        ("liu-arimoto-implicit", "liu-arimoto-explicit"),
        (
            "final_joint_error_rad",
            "final_force_error_N",
            "joint_error_decay_rate_per_s",
            "force_error_decay_rate_per_s",
            "force_settling_time_s",
            "force_error_time_to_0p1N_s",
            "max_constraint_residual",
            "lyapunov_increase_fraction",
        ),
    ),
    (
        "Implicit vs explicit in cooperation (Liu & Arimoto, Sec. 6)",
        "The same two laws, each arm running its own, holding one object: planar arms and two PUMA 560.",
        (
            "cooperation-planar-implicit",
            "cooperation-planar-explicit",
            "cooperation-puma-implicit",
            "cooperation-puma-explicit",
        ),
        (
            "final_joint_error_rad",
            "final_force_error_N",
            "force_error_decay_rate_per_s",
            "s_decay_rate_per_s",
            "sum_dP_max",
            "max_constraint_residual",
        ),
    ),
    (
        "Decentralized vs leader/follower vs centralized (rigid-grasp paper, Sec. III and conclusion)",
        "The same trapezoidal move of the load: every robot in both motion and force control (B14 + B20), a leader with "
        "compliant followers, and the centralized squeeze law (B18).",
        ("rigid-grasp-trapezoid", "rigid-grasp-leader-follower", "rigid-grasp-centralized"),
        (
            "final_load_position_error_m",
            "rms_tracking_error_m",
            "max_force_deviation_N",
            "final_squeeze_error_N",
            "max_contact_angle_deg",
        ),
    ),
)


def _secs(x) -> str:
    return "does not settle within the run" if x is None else f"settles after {_fmt(x)} s"


def _tail_force_error(m: dict) -> float | None:
    """max |Δf| over the last 10 % of the run (the sampling floor), from metrics.json:
    ``initial_force_error_N / force_error_reduction`` (coforce.results.metrics)."""
    e0, red = m.get("initial_force_error_N"), m.get("force_error_reduction")
    return e0 / red if isinstance(e0, (int, float)) and isinstance(red, (int, float)) else None


def implicit_vs_explicit(runs: dict) -> str:
    """The implicit and explicit runs' settling times and force-error floors, from their
    metrics.json, and why one settles faster and the other ends lower; "" without both runs."""
    if not {"liu-arimoto-implicit", "liu-arimoto-explicit"} <= set(runs):
        return ""
    mi, me = runs["liu-arimoto-implicit"][2], runs["liu-arimoto-explicit"][2]
    ti, te = mi.get("force_settling_time_s"), me.get("force_settling_time_s")
    fi, fe = mi.get("final_force_error_N"), me.get("final_force_error_N")
    li, le = _tail_force_error(mi), _tail_force_error(me)
    if None in (fi, fe, li, le):
        return ""
    text = (
        f"In these runs the explicit law's force error {_secs(te)}, the implicit law's force "
        f"error {_secs(ti)} (|Δf| within 2 % of f_d from then on, force_settling_time_s); at the end "
        f"|Δf| is {_fmt(fi)} N for the implicit law and {_fmt(fe)} N for the explicit one "
        f"(final_force_error_N), at most {_fmt(li)} N and {_fmt(le)} N over the last 10 % of "
        "the run (the sampling floor)."
    )
    faster = te is not None and (ti is None or te < ti)
    lower = li < le
    why = []
    if faster:
        why.append(
            "the explicit law settles faster because its integral force feedback (λΔF in the "
            "reference velocity, K_f ΔF in the torque) drives the force error at a rate of its "
            "own, while the implicit law has no force sensor and its force error only follows "
            "the motion error s (A18)"
        )
    if lower:
        why.append(
            "the implicit law ends lower because it feeds no force measurement back: the "
            "explicit law integrates the sensor's reading, taken once per control period and "
            "before the torque update, and its integral feedback amplifies that sampling "
            "error into a higher floor"
        )
    if why:
        why_text = "; ".join(why)
        text += " " + why_text[0].upper() + why_text[1:] + "."
    if not (faster and lower):
        text += (
            " (The full 4 s runs show the explicit law settling faster and the implicit one "
            "ending lower; this run does not show "
            + ("either." if not (faster or lower) else ("the first." if lower else "the second."))
            + ")"
        )
    return f'<p class="verdict">{html.escape(text)}</p>'


def _span(a: float, b: float) -> str:
    return _fmt(a) if _fmt(a) == _fmt(b) else f"{_fmt(a)}–{_fmt(b)}"


def speed_verdict(summary: dict) -> str:
    """The speed study's verdict on the paper's "higher speed" conclusion, from study.json's
    summary (the achievable move times and the force-deviation ratios)."""
    ach = summary.get("achievable_move_time_s", {})
    dec = ach.get("decentralized")
    said = []
    for other, what in (
        ("leader-follower", "the shipped, compliant leader/follower"),
        ("leader-follower (best-tuned)", "the best-tuned leader/follower"),
    ):
        if other not in ach:
            continue
        lf = ach[other]
        ratio = summary.get(f"force_deviation_ratio_decentralized_over_{other}") or {}
        if dec is not None and (lf is None or dec < lf):
            verdict = "holds"
        elif dec == lf:
            verdict = (
                "is not shown (the same shortest move time)"
                if dec is not None
                else "is not shown (neither stays within the force band at these speeds)"
            )
        else:
            verdict = "does not hold"
        one = (
            f"against {what} it {verdict}: the shortest move time within the force band is "
            + (f"{_fmt(dec)} s" if dec is not None else "none")
            + " decentralized against "
            + (f"{_fmt(lf)} s" if lf is not None else "none")
        )
        lo, hi = ratio.get("min"), ratio.get("max")
        if isinstance(lo, (int, float)) and isinstance(hi, (int, float)):
            if hi < 1:
                band = f"{_span(100 * (1 - hi), 100 * (1 - lo))} % smaller"
            elif lo > 1:
                band = f"{_span(100 * (lo - 1), 100 * (hi - 1))} % larger"
            else:
                band = f"between {_fmt(lo)} and {_fmt(hi)} times the baseline's"
            one += f", and the decentralized law's max force deviation is {band} at every speed"
        said.append(one)
    if not said:
        return ""
    text = 'Verdict on the paper\'s "higher speed" conclusion: ' + "; ".join(said) + "."
    return f'<p class="verdict">{html.escape(text)}</p>'


def _comparisons(out_dir: Path, runs: dict) -> list[str]:
    parts = []
    for title, text, names, metrics in _COMPARISONS:
        table = _metric_table(runs, list(names), metrics)
        if table:
            parts.append(f"<h3>{html.escape(title)}</h3><p>{html.escape(text)}</p>{table}")
            if names[0] == "liu-arimoto-implicit":
                parts.append(implicit_vs_explicit(runs))
        if (
            names[0] == "liu-arimoto-implicit"
            and (out_dir / "figures" / "liu-arimoto-figs2-3.png").exists()
        ):
            parts.append(
                _img(
                    out_dir / "figures" / "liu-arimoto-figs2-3.png",
                    "coforce: implicit (left) and explicit (right) side by side, to compare "
                    "with Liu &amp; Arimoto's Figs. 2 and 3",
                )
            )
    study = out_dir / "rigid-grasp-speed-study" / "study.json"
    if study.exists():
        d = json.loads(study.read_text())
        times = sorted({r["move_time_s"] for r in d["rows"]}, reverse=True)
        head = (
            "<tr><th>scheme</th>"
            + "".join(f"<th>{t:g} s</th>" for t in times)
            + "<th>achievable move time</th></tr>"
        )
        rows = []
        for scheme in dict.fromkeys(r["scheme"] for r in d["rows"]):
            vals = {
                r["move_time_s"]: r["max_force_deviation_N"]
                for r in d["rows"]
                if r["scheme"] == scheme
            }
            ach = d["summary"]["achievable_move_time_s"].get(scheme)
            rows.append(
                f"<tr><td>{html.escape(scheme)}</td>"
                + "".join(f"<td>{_fmt(vals.get(t))}</td>" for t in times)
                + f"<td>{_fmt(ach)}{' s' if ach is not None else ''}</td></tr>"
            )
        parts.append(
            "<h3>Speed study: decentralized vs leader/follower (reported, not pass/fail)</h3>"
            "<p>The paper concludes that decentralized control allows tighter force regulation and higher speed. Measured: "
            f"max ‖f − f_des‖ [N] on the 0.32 m move, by move time; achievable = the shortest move time whose force deviation "
            f"stays below {_fmt(d['summary'].get('force_band_N'))} N with the load within 2 cm of its goal. "
            '<a href="rigid-grasp-speed-study/study.csv">study.csv</a></p>'
            f"<table>{head}{''.join(rows)}</table>" + speed_verdict(d["summary"])
        )
        for fig in sorted((study.parent / "figures").glob("*.png")):
            parts.append(
                _img(
                    fig, "coforce: force deviation and tracking error against move time, per scheme"
                )
            )
    return (["<h2>Comparisons</h2>"] + parts) if parts else []


def _summary_table(rows: list[tuple]) -> str:
    """The table at the top: every run with the paper figure it reproduces and its claims."""
    if not rows:
        return ""
    body = "".join(
        f'<tr><td><a href="#{html.escape(n)}">{html.escape(n)}</a></td><td>{html.escape(fig)}</td>'
        f'<td class="{"allheld" if ok == k and st == "complete" else "notheld"}">{ok}/{k}</td><td>{html.escape(st)}</td></tr>'
        for n, fig, ok, k, st in rows
    )
    return f"<table><tr><th>scenario</th><th>reproduces</th><th>claims held</th><th>status</th></tr>{body}</table>"


def _benchmarks(out_dir: Path, bench_rows: Callable[[dict], list[tuple]] | None) -> list[str]:
    """The ``coforce bench --json OUT/bench.json`` figures, if that file is there, in the rows
    ``bench_rows`` makes of them (None: left out)."""
    path = out_dir / "bench.json"
    if not path.exists() or bench_rows is None:
        return []
    try:
        res = json.loads(path.read_text())
        rows = bench_rows(res)
    except (OSError, ValueError, KeyError, TypeError) as e:
        return [f"<h2>Benchmarks</h2><p>bench.json could not be read: {html.escape(str(e))}</p>"]
    m = res.get("machine", {})
    head = (
        "<tr><th>figure</th><th>median</th><th>min</th><th>max</th><th>target</th><th>met</th></tr>"
    )
    body = "".join(
        "<tr>"
        + "".join(f"<td>{html.escape(str(c))}</td>" for c in r[:5])
        + (
            "<td></td>"
            if r[5] is None
            else f'<td class="{"pass" if r[5] else "fail"}">{"pass" if r[5] else "miss"}</td>'
        )
        + "</tr>"
        for r in rows
    )
    return [
        f'<h2>Benchmarks</h2><p class="meta">coforce bench{" --quick" if m.get("quick") else ""} on {html.escape(str(m.get("cpu", "?")))}, '
        f"{m.get('cores', '?')} cores, Python {html.escape(str(m.get('python', '?')))}, pinocchio {html.escape(str(m.get('pinocchio', '?')))}. "
        "Shared machines are noisy: compare ratios measured in one run.</p>"
        f"<table>{head}{body}</table>"
    ]


def _claims_rows(name: str, metrics: dict, status: str, others: dict) -> tuple[str, int, int]:
    from coforce.kinds import load_scenario
    from coforce.results.claims import judge
    from coforce.scenarios.library import library_names, library_path

    if name not in library_names():
        return "", 0, 0
    sc, _ = load_scenario(library_path(name))
    rows, n_ok = [], 0
    for c in sc.claims:
        ok, measured, ref = judge(c, metrics, status, others)
        n_ok += ok
        need = f"{c.op} {ref:.4g}" if isinstance(ref, (int, float)) else f"{c.op} ?"
        if c.other:
            need += f" ({html.escape(c.other)})"
        meas = f"{measured:.4g}" if isinstance(measured, (int, float)) else "—"
        rows.append(
            f"<tr><td>{html.escape(c.text)}</td><td>{html.escape(c.source)}</td><td><code>{html.escape(c.metric)}</code></td>"
            f'<td>{meas}</td><td>{need}</td><td class="{"pass" if ok else "fail"}">{"pass" if ok else "FAIL"}</td></tr>'
        )
    if not rows:
        return "", 0, 0
    head = "<tr><th>claim</th><th>source</th><th>metric</th><th>measured</th><th>needed</th><th>result</th></tr>"
    return f"<table>{head}{''.join(rows)}</table>", n_ok, len(rows)


def _params(name: str, folder: Path) -> str:
    from coforce.scenarios.library import library_names, library_path

    text = (
        library_path(name).read_text()
        if name in library_names()
        else (folder / "scenario.toml").read_text()
    )
    lines = []
    for ln in text.splitlines():
        if ln.startswith("[[claims]]"):
            break
        cls = ' class="chosen"' if "chosen" in ln else ""
        lines.append(f"<span{cls}>{html.escape(ln)}</span>")
    return (
        "<details><summary>parameters (highlighted: chosen, not given by the paper)</summary><pre>"
        + "\n".join(lines)
        + "</pre></details>"
    )


#: runs animated by default (one per paper; each GIF takes a few seconds to draw)
DEFAULT_ANIMATIONS = ("liu-arimoto-explicit", "rigid-grasp-circle", "dual-puma-box-move")


def write_report(
    out_dir: Path,
    *,
    animate: str = "default",
    bench_rows: Callable[[dict], list[tuple]] | None = None,
    unchecked: list[tuple[str, int, list[str]]] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Path:
    """Write ``out_dir/report.html`` from the run folders there; returns its path. ``animate``:
    "default" (draw the GIFs of DEFAULT_ANIMATIONS that are missing), "all" or "none"; every run
    with a ``figures/animation.gif`` gets a link to it. ``bench_rows``: makes the rows (figure,
    median, min, max, target, met) of ``out_dir/bench.json`` (``coforce bench --json``), i.e.
    coforce.bench.bench_rows, passed in by the caller (bench is above the report); None: no
    benchmarks section. ``unchecked``: (extra, claims, scenarios) of the scenarios skipped for
    an extra that is not installed (coforce.reproduce.unchecked_claims), said at the top.
    ``progress(run, i, n)``: told each frame of an animation as it is drawn."""
    out_dir = Path(out_dir)
    if animate != "none":
        from coforce.report.animate import animate_run

        for folder in sorted(p.parent for p in out_dir.glob("*/trajectory.h5")):
            if (animate == "all" or folder.name in DEFAULT_ANIMATIONS) and not (
                folder / "figures" / "animation.gif"
            ).exists():
                tell = None if progress is None else partial(progress, folder.name)
                animate_run(folder, progress=tell)
    from coforce.results.run_folder import read_meta

    runs = {}
    for meta in sorted(out_dir.glob("*/meta.json")):
        folder = meta.parent
        try:
            m = read_meta(folder)  # a "running" folder whose process is gone shows as "incomplete"
            metrics = (
                json.loads((folder / "metrics.json").read_text())
                if (folder / "metrics.json").exists()
                else {}
            )
            if not isinstance(m, dict):
                continue
            if not isinstance(metrics, dict):  # unreadable metrics: its claims show unchecked
                metrics = {}
        except (OSError, json.JSONDecodeError):
            continue
        runs[folder.name] = (folder, m, metrics)
    others = {n: r[2] for n, r in runs.items()}
    parts, total_ok, total = [], 0, 0
    placed = set()
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_names, library_path

    shipped = {n: load_scenario(library_path(n))[0] for n in runs if n in library_names()}
    summary = []  # (name, paper figure, claims held, claims, status) for the table at the top
    for title, prefixes in _SECTIONS:
        names = sorted(
            (n for n in runs if n.startswith(prefixes) and n != "rigid-grasp-speed-study"),
            key=lambda n: paper_order(n, shipped[n].scenario.paper if n in shipped else None),
        )  # the papers' order
        if not names:
            continue
        parts.append(f"<h2>{html.escape(title)}</h2>")
        for n in names:
            placed.add(n)
            folder, meta, metrics = runs[n]
            table, ok, k = _claims_rows(n, metrics, meta.get("status", "?"), others)
            total_ok, total = total_ok + ok, total + k
            desc = cite = ""
            paper = None  # the paper figure it reproduces: its [scenario.paper] table
            if n in shipped:
                meta_ = shipped[n].scenario
                desc, cite, paper = meta_.description, meta_.citation, meta_.paper
            status = meta.get("status", "?")
            parts.append(
                f'<h3 id="{html.escape(n)}">{html.escape(n)}</h3><p>{html.escape(desc)}<br><span class="meta">{html.escape(cite)}</span><br>'
                f'<span class="meta">status <b>{html.escape(status)}</b>'
                + (f" — {html.escape(str(meta.get('diagnosis')))}" if meta.get("diagnosis") else "")
                + f' · <a href="{html.escape(folder.name)}/">run folder</a>'
                + (
                    f' · <a href="{html.escape(folder.name)}/figures/animation.gif">animation</a>'
                    if (folder / "figures" / "animation.gif").exists()
                    else ""
                )
                + (
                    f' · <a href="{html.escape(folder.name)}/figures/view.html">3-D playback</a>'
                    if (folder / "figures" / "view.html").exists()
                    else f" · in 3-D: <code>coforce view {html.escape(str(folder))}</code>"
                )
                + f" · wall time {meta.get('wall_time_s', 0):.1f} s</span></p>"
            )
            summary.append((n, f"{paper.source}, {paper.figure}" if paper else "", ok, k, status))
            if meta.get("sensor_events"):
                parts.append(
                    f'<p class="meta">force-sensor guard: {sum(meta.get("bad_force_readings", []))} bad readings replaced '
                    f"(first at t = {meta['sensor_events'][0]['t_s']:.4g} s, robot {meta['sensor_events'][0]['robot']}: "
                    f"{html.escape(meta['sensor_events'][0]['kind'])}); every event is in meta.json</p>"
                )
            if "period_median_ms" in metrics:  # a run on a robot: its timing, and the flag
                flag = (
                    f" <b>Flagged: {metrics['late_share']:.1%} of the cycles were late, over the "
                    f"budget of {metrics['late_budget']:.1%}.</b>"
                    if metrics.get("timing_flagged")
                    else ""
                )
                parts.append(
                    f'<p class="meta">timing of the 1 kHz loop: period median '
                    f"{_fmt(metrics['period_median_ms'])} ms, 99th percentile "
                    f"{_fmt(metrics.get('period_p99_ms'))} ms; late cycles (over 1.5 ms) "
                    f"{metrics.get('late_share') or 0.0:.2%}, missed "
                    f"{_fmt(metrics.get('missed_cycles'))}; "
                    f"compute median {_fmt(metrics.get('compute_median_us'))} µs.{flag}</p>"
                )
            if paper:
                parts.append(
                    f'<p class="paper">Reproduces <b>{html.escape(paper.source)}, {html.escape(paper.figure)}</b>: {html.escape(paper.shows)}.</p>'
                )
            if table:
                parts.append(f"<p>{ok}/{k} claims hold.</p>{table}")
            for fig in sorted((folder / "figures").glob("*.png")):
                cap = f"coforce's run {html.escape(n)}: {html.escape(fig.stem)}" + (
                    f"; to compare with {html.escape(paper.source)}, {html.escape(paper.figure)}, "
                    f"which shows {html.escape(paper.shows)} (the paper's figure is not reproduced here)"
                    if paper
                    else ""
                )
                parts.append(_img(fig, cap))
            parts.append(_params(n, folder))
    parts += _comparisons(out_dir, runs)
    placed.add("rigid-grasp-speed-study")
    rest = [n for n in runs if n not in placed]
    if rest:
        parts.append("<h2>Other runs and studies</h2>")
        for n in rest:
            folder, meta, _ = runs[n]
            parts.append(
                f'<h3>{html.escape(n)}</h3><p class="meta">status {html.escape(meta.get("status", "?"))}'
                + (f" — {html.escape(str(meta.get('diagnosis')))}" if meta.get("diagnosis") else "")
                + " · "
                f'<a href="{html.escape(folder.name)}/">run folder</a></p>'
            )
            for fig in sorted((folder / "figures").glob("*.png")) + sorted(folder.glob("*.png")):
                parts.append(_img(fig))
    sweeps = sorted(out_dir.glob("*/sweep.json"))
    if sweeps:
        parts.append("<h2>Sweeps</h2>")
        for sj in sweeps:
            try:
                d = json.loads(sj.read_text())
                if not isinstance(d, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as exc:  # a broken sweep: said, the report goes on
                parts.append(
                    f'<h3>{html.escape(sj.parent.name)}</h3><p class="notheld">its sweep.json '
                    f"cannot be read ({html.escape(str(exc).splitlines()[0][:120])}); run the "
                    "sweep again to write it</p>"
                )
                continue
            parts.append(
                f"<h3>{html.escape(sj.parent.name)}</h3><p>{html.escape(str(d.get('text', '')))} "
                f'<span class="meta">{d.get("points")} points of {html.escape(str(d.get("scenario")))} · '
                f'<a href="{html.escape(sj.parent.name)}/sweep.csv">sweep.csv</a></span></p>'
            )
            for fig in sorted((sj.parent / "figures").glob("*.png")):
                parts.append(_img(fig))
    more = [
        f
        for f in sorted((out_dir / "figures").glob("*.png"))
        if f.name != "liu-arimoto-figs2-3.png"
    ]
    if more:
        parts.append("<h2>More comparison figures</h2>")
        parts += [_img(f, html.escape(f.stem)) for f in more]
    parts += _benchmarks(out_dir, bench_rows)
    from coforce import __version__

    head = (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>coforce reproduction report</title>'
        f"<style>{_CSS}</style><script>{_SELF_CHECK}</script></head><body><h1>coforce reproduction report</h1>"
        f'<p class="meta">coforce {__version__} · written {datetime.now(UTC).isoformat(timespec="seconds")} · '
        f"{len(runs)} runs in {html.escape(str(out_dir))}</p>"
        f"<p><b>{total_ok}/{total} published claims hold.</b></p>"
        + "".join(
            f'<p class="notheld">{count} claims not checked ({len(names)} scenarios skipped: '
            f"{html.escape(', '.join(names))}): <code>pip install '.[{html.escape(extra)}]'</code></p>"
            for extra, count, names in (unchecked or [])
            if not all(n in runs for n in names)
        )
        + _summary_table(summary)
    )
    path = out_dir / "report.html"
    from coforce.results.atomic import atomic_write

    atomic_write(
        path, lambda p: p.write_text(head + "".join(parts) + "</body></html>\n", encoding="utf-8")
    )
    return path
