"""Every figure coforce makes is readable: labelled axes, whole-number ticks on counts, plain
tick labels, a legend where lines are labelled, lines a reader can tell apart, nothing clipped.

The figures are made by the real figure code on short runs of each kind (and of the report's
comparison, the speed study, the sweep, the benchmark and the animations); each is checked by
coforce.results.figures.figure_problems from a hook on save_figure, before it is closed."""

from __future__ import annotations

import numpy as np
import pytest

from coforce.results.figures import HOOKS, counts_things, figure_problems, save_figure
from conftest import FigureLog


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _assert_readable(seen, expected: set[str]):
    names = {n for n, _ in seen}
    assert expected <= names, f"figures not made: {expected - names}"
    bad = [f"{n}: {p}" for n, probs in seen for p in probs]
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------- the check itself
def test_a_bad_figure_is_refused_and_a_good_one_passes(tmp_path):
    from matplotlib.ticker import MaxNLocator

    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(14, 3.5), constrained_layout=True)
    k = np.arange(1, 4)
    ax[0].plot(k, k**2)  # no labels at all
    ax[1].plot([1.0, 1.5, 2.0], [1, 2, 3], label="a")
    ax[1].plot([1.0, 1.5, 2.0], [3, 2, 1], label="b")  # two labelled lines, no legend
    ax[1].set_xlabel("number of experiments k")  # a count with ticks at 1.25, 1.5 …
    ax[1].set_ylabel("value [N]")
    ax[2].plot(k, k, "k--", label="target 1")
    ax[2].plot(k, 2 * k, "k--", label="target 2")  # drawn alike
    ax[2].semilogy(k, np.full(3, 1e-6), "o-", label="σ4")
    ax[2].semilogy(k, np.full(3, 1e-6), "o-", label="σ5")  # on top of σ4
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("[N]")
    ax[2].legend()
    ax[3].semilogy([1, 2], [0.6, 4.0], label="one")  # less than a decade: minor labels 4×10⁰
    ax[3].set_xlabel("t [s]")
    ax[3].set_ylabel("a label far too long for a figure this short to hold it, " * 3)
    probs = figure_problems(fig)
    plt.close(fig)
    text = "\n".join(probs)
    assert "axes 0" in text and "no x label" in text and "no y label" in text
    assert "counts ('number of experiments k') but has ticks at" in text
    assert "2 labelled lines (a, b) and no legend" in text
    assert "'target 1' and 'target 2' are drawn alike" in text
    assert "'σ4' and 'σ5' are drawn on top of each other" in text
    assert "y tick labels in scientific notation" in text
    assert "y label is clipped" in text

    fig, ax = plt.subplots(figsize=(5, 3.5), constrained_layout=True)
    ax.plot(k, k, "C0", label="robot 1")
    ax.plot(k, 2 * k, "C0--", label="target of robot 1")  # same colour, other style: fine
    ax.set_xlabel("number of robots N")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("force [N]")
    ax.legend()
    assert figure_problems(fig) == []
    plt.close(fig)


def test_counting_labels():
    assert counts_things("number of experiments k") and counts_things("robots N")
    assert counts_things("samples") and not counts_things("max ‖f − f_des‖ [N]")
    assert not counts_things("t [s]") and not counts_things("singular value [N]")


def test_save_figure_runs_the_hooks_on_the_open_figure_then_closes_it(tmp_path):
    plt = _plt()
    seen = []

    def hook(fig, path):
        seen.append((plt.fignum_exists(fig.number), path.name, path.exists()))
        raise AssertionError("refused")

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    HOOKS.append(hook)
    try:
        with pytest.raises(AssertionError, match="refused"):
            save_figure(fig, tmp_path / "sub" / "f.png")
    finally:
        HOOKS.remove(hook)
    assert seen == [(True, "f.png", True)]
    assert not plt.fignum_exists(fig.number)  # closed, also when the hook fails


# ----------------------------------------------------------------------------- every figure
def test_the_short_reproductions_figures_are_readable(short_reproduction):
    """The two Liu & Arimoto runs, the figure of Figs. 2–3, the speed study, the animation."""
    seen = [  # the comparison is drawn to a staged file, then moved into place
        ("liu-arimoto-figs2-3.png" if "liu-arimoto-figs2-3" in n else n, p)
        for n, p in short_reproduction.figures
    ]
    _assert_readable(
        seen, {"overview.png", "liu-arimoto-figs2-3.png", "speed_study.png", "animation.gif"}
    )
    assert sum(n == "overview.png" for n, _ in seen) == 2


@pytest.fixture(scope="module")
def kinds_figures(tmp_path_factory):
    """Short runs of every kind (a MuJoCo cross-check when MuJoCo is installed), their
    animations, a sweep's figures, the benchmark's scaling figure, and the Franka figures drawn
    from a simulated run's trajectory (franky-sim is not needed)."""
    import importlib.util

    from coforce.bench import plot_scaling
    from coforce.kinds.pipeline import run_scenario
    from coforce.report.animate import animate_run
    from coforce.sweep import SweepSpec, _figures

    out = tmp_path_factory.mktemp("figures")
    runs = {
        "rigid-grasp-trapezoid": ["scenario.duration_s=0.3"],
        "rigid-grasp-squeeze-id": ["identify.experiments=5", "scenario.duration_s=5.0"],
        "dual-puma-box-move": ["identification.experiment_s=0.5", "scenario.duration_s=1.0"],
        "cooperation-planar-explicit": ["scenario.duration_s=0.3"],
    }
    if importlib.util.find_spec("mujoco") is not None:
        runs["mujoco-rigid-grasp-trapezoid"] = ["scenario.duration_s=0.3"]
    with FigureLog() as log:
        res = {n: run_scenario(n, out_dir=out, overrides=ov) for n, ov in runs.items()}
        for n in ("rigid-grasp-trapezoid", "dual-puma-box-move"):
            assert animate_run(res[n].folder, frames=3) is not None
        table = [
            {"control.period_s": p, "gains.K": k, "status": st, "final_force_error_N": e}
            for p, k, st, e in (
                (0.001, 1.0, "complete", 0.02),
                (0.001, 2.0, "complete", 0.5),
                (0.002, 1.0, "complete", 3.0),
                (0.002, 2.0, "aborted", None),
            )
        ]
        _figures(
            SweepSpec("x", [("control.period_s", [0.001, 0.002])], name="one"),
            out / "sweep1",
            [r for r in table if r["gains.K"] == 1.0],
        )
        _figures(
            SweepSpec("x", [("control.period_s", [0.001, 0.002]), ("gains.K", [1.0, 2.0])]),
            out / "sweep2",
            table,
        )
        N = [1, 2, 4, 8, 16]
        plot_scaling(
            {
                "N": N,
                "decentralized_s_per_s": [0.03, 0.05, 0.09, 0.2, 0.38],
                "centralized_s_per_s": [0.01 * n**1.5 for n in N],
                "decentralized_slope_large_N": 1.0,
                "centralized_slope_large_N": 1.5,
            },
            out / "scaling.png",
        )
    return {"out": out, "runs": res, "seen": log.seen}


def test_every_kinds_figures_are_readable(kinds_figures):
    expected = {
        "overview.png",
        "singular_values.png",
        "fig15-singular-values.png",
        "animation.gif",
        "final_force_error_N.png",
        "scaling.png",
    }
    if "mujoco-rigid-grasp-trapezoid" in kinds_figures["runs"]:
        expected.add("crosscheck.png")
    _assert_readable(kinds_figures["seen"], expected)
    for name, r in kinds_figures["runs"].items():
        assert r.status == "complete", (name, r.status)


def _titles(draw) -> list[list[str]]:
    """The axes titles (and legend texts) of the figures ``draw()`` saves."""
    got = []

    def hook(fig, path):
        got.append(
            [a.get_title() for a in fig.axes]
            + [t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().texts]
        )

    HOOKS.append(hook)
    try:
        draw()
    finally:
        HOOKS.remove(hook)
    return got


def _ident(folder) -> dict:
    """The identification a run left in identification.json and metrics.json, as the kind
    holds it."""
    import json

    d = json.loads((folder / "identification.json").read_text())
    m = json.loads((folder / "metrics.json").read_text())
    return {
        "singular_values": np.array(d["singular_values"]),
        "F": np.array(d["f_N"]),
        "metrics": {
            "squeeze_dim_estimated": m["squeeze_dim_estimated"],
            "squeeze_line_angle_deg": m["squeeze_line_angle_deg"],
            "force_squeeze_line_angle_deg": m["identification_force_squeeze_line_angle_deg"],
            "tool_axis_angle_deg": m["identification_tool_axis_angle_deg"],
        },
    }


def test_the_identification_figure_names_its_force_source(kinds_figures, tmp_path):
    """franka-dual-box's forces are the momentum observer's estimates (no wrist sensor): the
    identification's right panel says so; the dual-PUMA run's says wrist sensors. Drawn by the
    kind's figures from the dual-PUMA run's data under each scenario."""
    from types import SimpleNamespace

    from coforce.kinds import load_scenario
    from coforce.kinds.arm_grasp.run import arm_grasp_figures
    from coforce.results.run_folder import read_trajectory
    from coforce.scenarios.library import library_path

    folder = kinds_figures["runs"]["dual-puma-box-move"].folder
    tr, ident = read_trajectory(folder / "trajectory.h5"), _ident(folder)
    used = {f"robot{i}": {"force_source": "observer"} for i in (1, 2)}  # as meta.json says
    titles = {}
    with FigureLog() as log:
        for name, meta in (
            ("franka-dual-box", {"franka": {"identification": used}}),
            ("dual-puma-box-move", {}),
        ):
            sc = load_scenario(library_path(name))[0]
            out = SimpleNamespace(trajectory=tr, data=(ident, None), meta=meta)
            titles[name] = _titles(
                lambda sc=sc, name=name: arm_grasp_figures(
                    SimpleNamespace(sc=sc), out, tmp_path / name
                )
            )
    ident_franka, move_franka = titles["franka-dual-box"]
    ident_puma, _ = titles["dual-puma-box-move"]
    assert "momentum observer" in ident_franka[1] and "wrist" not in ident_franka[1]
    assert "wrist sensors" in ident_puma[1] and "observer" not in ident_puma[1]
    assert "momentum observer" in move_franka[2]
    _assert_readable(log.seen, {"fig15-singular-values.png", "overview.png"})


def test_the_dual_puma_force_panel_tells_the_arms_apart(kinds_figures):
    """Each arm's force-estimate error has a legend entry; the targets of the box displacement
    are drawn in their coordinate's colour, not all black."""
    from matplotlib.colors import to_rgba

    from coforce.kinds.arm_grasp.figures import plot_move
    from coforce.results.run_folder import read_trajectory

    got = []
    HOOKS.append(lambda fig, path: got.append(fig))
    try:
        folder = kinds_figures["runs"]["dual-puma-box-move"].folder
        plot_move(read_trajectory(folder / "trajectory.h5"), 20.0, folder / "x.png", title="t")
    finally:
        HOOKS.pop()
    (fig,) = got
    disp, _, est = fig.axes
    assert [t.get_text() for t in est.get_legend().texts] == ["arm 1", "arm 2"]
    by_label = {ln.get_label(): ln for ln in disp.lines}
    for c in "xy":
        target = by_label[f"mean of the arms' targets, {c}"]
        assert to_rgba(target.get_color()) == to_rgba(by_label[f"box {c}"].get_color())
        assert to_rgba(target.get_color()) != to_rgba("k")


def test_the_franka_overview_is_readable(short_reproduction, tmp_path):
    """plot_franka on a simulated run's trajectory with a Franka run's timing signals added."""
    from coforce.kinds.liu_arimoto.figures import plot_franka
    from coforce.results.run_folder import read_trajectory
    from coforce.results.trajectory import Trajectory

    tr = read_trajectory(short_reproduction.out / "liu-arimoto-explicit" / "trajectory.h5")
    n = len(tr)
    rng = np.random.default_rng(0)
    sig = dict(tr.signals)
    sig["period_ms"] = 1.0 + 0.05 * rng.standard_normal(n)
    sig["compute_us"] = 200.0 + 10 * rng.standard_normal(n)
    with FigureLog() as log:
        plot_franka(Trajectory(tr.t, sig, dict(tr.units), dict(tr.attrs)), tmp_path, name="fr3")
    _assert_readable(log.seen, {"overview.png"})
