"""The one place every coforce figure is written, and the rules a figure is checked against.

``save_figure(fig, path)`` saves a matplotlib Figure (a PNG by default, or through ``save`` for
an atomic write or an animation), then calls each function in ``HOOKS`` with the Figure and the
path while the Figure is still open, then closes it. Every figure of the kinds, the studies, the
sweeps, the benchmark and the report's animations goes through it, so a check added to ``HOOKS``
(``tests/test_figures.py`` adds one) sees all of them.

``figure_problems(fig)`` lists what a reader could not read in a Figure:

- an axes with data and no x or no y label;
- an axis that counts things (experiments, robots, samples, N) with a tick that is not a whole
  number;
- a tick label in scientific notation (``4×10⁰``: log-scale minor labels), which is hard to read;
- an axes with more than one labelled line or collection and no legend (artists without a label
  are not counted);
- two labelled lines drawn alike (same colour, line style and marker), or in the same line
  style and marker on top of each other (every point within 1.5 pixels): the legend cannot tell
  them apart (a dashed target over a solid line can be told apart, and is allowed);
- a label, title or legend that reaches outside the figure (clipped).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["HOOKS", "save_figure", "figure_problems", "counts_things", "singular_value_lines"]

#: called as hook(fig, path) after a figure is saved and before it is closed
HOOKS: list[Callable[[Any, Path], None]] = []

_COUNT_N = re.compile(r"(?<![\w\[])N(?![\w\]])")  # N as a count, not the unit [N]


def save_figure(
    fig, path: Path, *, dpi: int = 100, save: Callable[[Path], None] | None = None
) -> Path:
    """Save ``fig`` to ``path`` (``fig.savefig(path, dpi=dpi)``, or ``save(path)``), run the
    ``HOOKS`` on it, close it; returns ``path``. The Figure is closed also when a step fails."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if save is None:
            fig.savefig(path, dpi=dpi)
        else:
            save(path)
        for hook in list(HOOKS):
            hook(fig, path)
    finally:
        plt.close(fig)
    return path


def counts_things(label: str) -> bool:
    """Whether an axis label names a count (experiments, robots, samples, N; not the unit [N])."""
    words = re.search(r"\b(number of|experiments?|robots?|samples?|count)\b", label, re.IGNORECASE)
    return bool(words or _COUNT_N.search(label))


def _in_view(locs, lo: float, hi: float) -> np.ndarray:
    lo, hi = min(lo, hi), max(lo, hi)
    locs = np.asarray(locs, float)
    span = hi - lo
    return locs[(locs >= lo - 1e-9 * span) & (locs <= hi + 1e-9 * span)]


def _shown_ticks(axis) -> list[tuple[float, str]]:
    """(location, label) of the ticks drawn with a label inside the view, major and minor."""
    lo, hi = axis.get_view_interval()
    out = []
    for minor in (False, True):
        locs = axis.get_minorticklocs() if minor else axis.get_majorticklocs()
        labels = axis.get_minorticklabels() if minor else axis.get_majorticklabels()
        for loc, lab in zip(locs, labels):
            if _in_view([loc], lo, hi).size and lab.get_visible() and lab.get_text().strip():
                out.append((float(loc), lab.get_text()))
    return out


def _labelled(ax) -> list:
    return [
        a
        for a in list(ax.lines) + list(ax.collections)
        if a.get_label() and not str(a.get_label()).startswith("_")
    ]


def _style(line) -> tuple:
    from matplotlib.colors import to_rgba

    return (to_rgba(line.get_color()), line.get_linestyle(), line.get_marker())


def _on_top(ax, a, b, px: float = 1.5) -> bool:
    xa, ya = (np.asarray(v, float) for v in a.get_data())
    xb, yb = (np.asarray(v, float) for v in b.get_data())
    if xa.shape != xb.shape or ya.shape != yb.shape or xa.size == 0:
        return False
    pa = ax.transData.transform(np.column_stack([xa, ya]))
    pb = ax.transData.transform(np.column_stack([xb, yb]))
    ok = np.all(np.isfinite(pa), axis=1) & np.all(np.isfinite(pb), axis=1)
    return bool(ok.any() and np.max(np.linalg.norm(pa[ok] - pb[ok], axis=1)) < px)


def figure_problems(fig) -> list[str]:
    """What a reader could not read in ``fig`` (the rules of the module docstring); [] if none."""
    from matplotlib.lines import Line2D

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    problems = []
    texts = [("suptitle", fig._suptitle)] if getattr(fig, "_suptitle", None) else []
    for i, ax in enumerate(fig.axes):
        if getattr(ax, "_colorbar", None) is not None:  # a colorbar: its label is checked below
            texts.append((f"axes {i} colorbar label", ax.yaxis.label))
            continue
        name = f"axes {i} ({ax.get_title() or ax.get_ylabel() or 'untitled'!r})"
        texts += [
            (f"{name} title", ax.title),
            (f"{name} x label", ax.xaxis.label),
            (f"{name} y label", ax.yaxis.label),
        ]
        if ax.get_legend() is not None:
            texts.append((f"{name} legend", ax.get_legend()))
        if not ax.has_data():
            continue
        for which, axis, label in (
            ("x", ax.xaxis, ax.get_xlabel()),
            ("y", ax.yaxis, ax.get_ylabel()),
        ):
            if not label.strip():
                problems.append(f"{name}: no {which} label")
                continue
            ticks = _shown_ticks(axis)
            if counts_things(label):
                bad = [t for t, _ in ticks if abs(t - round(t)) > 1e-9]
                if bad:
                    problems.append(
                        f"{name}: the {which} axis counts ({label!r}) but has ticks at {bad}"
                    )
            sci = [s for _, s in ticks if "times" in s or "×" in s]
            if sci:
                problems.append(f"{name}: {which} tick labels in scientific notation: {sci}")
        labelled = _labelled(ax)
        if len(labelled) > 1 and ax.get_legend() is None:
            problems.append(
                f"{name}: {len(labelled)} labelled lines "
                f"({', '.join(str(a.get_label()) for a in labelled)}) and no legend"
            )
        lines = [a for a in labelled if isinstance(a, Line2D)]
        for j, a in enumerate(lines):
            for b in lines[j + 1 :]:
                if _style(a) == _style(b):
                    problems.append(
                        f"{name}: {a.get_label()!r} and {b.get_label()!r} are drawn alike"
                    )
                elif _style(a)[1:] == _style(b)[1:] and _on_top(ax, a, b):
                    problems.append(
                        f"{name}: {a.get_label()!r} and {b.get_label()!r} are drawn on top of "
                        "each other"
                    )
    for what, t in texts:
        if not t.get_visible() or (hasattr(t, "get_text") and not t.get_text().strip()):
            continue
        e = t.get_window_extent(renderer)
        if e.x0 < box.x0 - 1 or e.y0 < box.y0 - 1 or e.x1 > box.x1 + 1 or e.y1 > box.y1 + 1:
            problems.append(f"{what} is clipped (outside the figure)")
    return problems


def singular_value_lines(ax, k, sv: np.ndarray, *, floor: float, style=None) -> None:
    """Draw singular values ``sv`` (K, m) against ``k`` on a log axis, one line per σ_j; the
    σ_j that stay below ``floor`` all along (zero up to rounding or noise) are drawn once, at
    the floor, under one label ("σ4–σ6 below 1e-06 N, at the floor"): drawn one by one they
    would lie on top of each other. Points below the floor of the others are drawn at it; a
    σ_j of exactly 0 (fewer experiments than j) is left out.
    ``style(j)`` gives σ_j's format string (default "o-")."""
    sv = np.where(np.asarray(sv, float) == 0.0, np.nan, sv)  # 0: fewer experiments than j
    k = np.asarray(k)
    low = [j for j in range(sv.shape[1]) if not np.any(sv[:, j] >= floor)]
    for j in range(sv.shape[1]):
        if j not in low:
            fmt = style(j) if style else "o-"
            ax.semilogy(k, np.maximum(sv[:, j], floor), fmt, ms=3, lw=1, label=f"σ{j + 1}")
    there = np.any(np.isfinite(sv[:, low]), axis=1) if low else None
    if low and there.any():
        names = f"σ{low[0] + 1}" if len(low) == 1 else f"σ{low[0] + 1}–σ{low[-1] + 1}"
        ax.semilogy(
            k[there],
            np.full(int(there.sum()), floor),
            "x:",
            color="0.5",
            ms=4,
            lw=1,
            label=f"{names} below {floor:.0e} N, at the floor",
        )
