"""Shipped text names only documents that ship with the package.

The package's sources and data (src/coforce: *.py, *.toml, *.md), the docs (docs/*.md), the
README and the examples are shipped; the project's internal specification and design notes are
not. So none of these files may cite them: no "SPEC" as a word (e.g. "SPEC A.5", "SPEC.md"),
no "DESIGN.md", no "DESIGN's". Cite the paper's own section and/or docs/theory.md instead, e.g.
"(Liu & Arimoto 1996, Sec. 6; docs/theory.md A.6)". Words that merely contain the letters
(INSPECT, SPECIFIC) and the papers' equation numbers ((A12), (B20)) are fine.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: a citation of an internal document (the design notes, the paper summary, the issue tracker)
CITATION = re.compile(
    r"\bSPEC\b|DESIGN\.md|DESIGN's|(?i:\bthe issue\b|\bissue's\b|\bissue requirement\b|\bissue \d+\b)"
)


def shipped_files() -> list[Path]:
    """Every file whose text ships: the package's sources and data, the docs, the README and the
    examples (text files only)."""
    package = ROOT / "src" / "coforce"
    files = [p for ext in ("py", "toml", "md") for p in package.rglob(f"*.{ext}")]
    files += (ROOT / "docs").glob("*.md")
    files.append(ROOT / "README.md")
    files += (p for p in (ROOT / "examples").rglob("*") if p.is_file())
    return sorted(set(files))


def citations(path: Path) -> list[str]:
    """``file:line: text`` of every line of ``path`` that cites an internal document."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:  # a binary asset: no text ships
        return []
    rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)
    return [
        f"{rel}:{n}: {line.strip()}"
        for n, line in enumerate(text.splitlines(), 1)
        if CITATION.search(line)
    ]


def test_shipped_text_cites_no_internal_document():
    found = [hit for p in shipped_files() for hit in citations(p)]
    assert not found, (
        "shipped text cites documents that do not ship (SPEC/DESIGN); cite the paper's section "
        "and/or docs/theory.md instead:\n" + "\n".join(found)
    )


def test_the_scan_covers_the_shipped_files():
    names = {p.relative_to(ROOT).as_posix() for p in shipped_files()}
    for must in (
        "README.md",
        "docs/theory.md",
        "src/coforce/cli.py",
        "src/coforce/kinds/rigid_grasp/schema.py",
        "src/coforce/scenarios/library/liu-arimoto-explicit.toml",
        "examples/explicit_on_sphere.py",
    ):
        assert must in names


def test_the_check_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        '"""Fine: INSPECT, SPECIFIC, (A12), (B20), a spec.\n'
        "Bad: SPEC A.5, see SPEC.md.\n"
        "Bad: the contract of DESIGN.md; DESIGN's proposal.\n"
        'Bad: as the issue asks; The issue\'s metric; issue 15."""\n',
        encoding="utf-8",
    )
    hits = citations(bad)
    assert [h.split(": ", 1)[0].rsplit(":", 1)[1] for h in hits] == ["2", "3", "4"]
    assert hits[0].startswith(f"{bad}:2: ")
