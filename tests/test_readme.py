"""Every code block of the README runs, in order, in one fresh folder, as a new user would type it.

- ``bash`` blocks: each command (split at ``&&``, comments dropped) is run. ``coforce …`` runs
  in-process through the CLI's entry point and must exit 0. The first command, ``coforce
  reproduce``, is the ``new_user`` fixture (shared with the full-reproduction and browser tests,
  so the four-minute run happens once); this test checks that the fixture ran exactly that
  command. ``pip install SPEC`` must name this project (``.`` or ``.[extras]``) with extras that
  pyproject.toml defines and whose requirements are installed here (CI installed them from the
  same line). ``pytest`` is this run. Any other command fails the test: teach it here first.
- ``python`` blocks run as scripts (a subprocess) in the same folder, where the tutorial's
  ``my_arm.urdf`` is a copy of ``examples/assets/rrr_arm.urdf`` as the README suggests.
- ``matlab`` blocks cannot run here (no MATLAB); every dataset and attribute they read must
  exist in the file they name, with the shape the comments promise after the transpose.
- The scenario table lists every shipped scenario with the paper figure of its
  ``[scenario.paper]`` table, the extra it needs, and its number of claims.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = [
    (m.group(1), m.group(2))
    for m in re.finditer(r"^```(\w+)\n(.*?)^```", README, flags=re.S | re.M)
]


def _commands(block: str) -> list[str]:
    out = []
    for line in block.splitlines():
        line = (
            line.split("#", 1)[0].strip()
            if not line.lstrip().startswith("pip install '")
            else re.sub(r"\s+#.*$", "", line).strip()
        )
        out += [c.strip() for c in line.split("&&") if c.strip()]
    return out


def _check_pip(args: list[str]) -> None:
    assert args[:2] == ["pip", "install"] and len(args) == 3, args
    m = re.fullmatch(r"\.(?:\[([\w,-]+)\])?", args[2])
    assert m, f"README installs something other than this project: {args[2]}"
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get(
        "optional-dependencies", {}
    )
    for extra in (m.group(1) or "").split(","):
        if not extra:
            continue
        assert extra in extras, (
            f"README names the extra [{extra}], pyproject.toml does not define it"
        )
        for req in extras[extra]:
            name = re.split(r"[\s\[<>=!~;]", req, maxsplit=1)[0]
            metadata.distribution(name)  # raises if the extra's requirement is not installed


def test_readme_has_the_promised_blocks():
    langs = [b[0] for b in BLOCKS]
    assert langs[0] == "bash" and _commands(BLOCKS[0][1]) == [
        "pip install .",
        "coforce reproduce",
        "pip install '.[test]'",
        "pytest",
    ]
    assert langs.count("python") >= 3 and "matlab" in langs
    assert set(langs) <= {"bash", "python", "matlab", "toml"}, langs


def test_every_readme_code_block_runs(new_user, capsys):
    from coforce.cli import main

    cwd = new_user.cwd
    shutil.copy(ROOT / "examples" / "assets" / "rrr_arm.urdf", cwd / "my_arm.urdf")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    first = True
    for lang, body in BLOCKS:
        if lang == "bash":
            for cmd in _commands(body):
                args = shlex.split(cmd)
                if args[0] == "pip":
                    _check_pip(args)
                elif args[0] == "pytest":
                    assert "pytest" in sys.modules
                elif args[0] == "coforce" and first and args[1:] == new_user.args:
                    assert new_user.rc == 0
                    first = False
                elif args[0] == "coforce":
                    if args[1] == "view" and "--save" not in args:
                        # serving waits for Ctrl-C (tests/test_view.py serves and stops it): here
                        # the same folder is drawn into one file
                        args = [*args, "--save", str(cwd / "readme-view.html")]
                    old = os.getcwd()
                    os.chdir(cwd)
                    try:
                        rc = main(args[1:])
                    finally:
                        os.chdir(old)
                    assert rc == 0, (
                        f"README command failed ({rc}): {cmd}\n{capsys.readouterr().err[-2000:]}"
                    )
                else:
                    pytest.fail(f"README command this test does not know how to run: {cmd}")
        elif lang in ("python", "toml") and body.startswith("# file: "):
            # a file the reader writes (the tutorial's surface module and scenario)
            name = body.splitlines()[0].removeprefix("# file: ").strip()
            (cwd / name).write_text(body)
        elif lang == "python":
            r = subprocess.run(
                [sys.executable, "-c", body],
                cwd=cwd,
                env=env,
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert r.returncode == 0, (
                f"README python block failed:\n{body[:300]}\n{r.stderr[-3000:]}"
            )
        elif lang == "matlab":
            _check_matlab(body, cwd)
    assert not first, "the README's first coforce command is not the new_user fixture's"


def test_tutorial_prints_what_the_readme_says(new_user):
    """The output the README quotes after the tutorial is the tutorial's output."""
    tut = next(b for lang, b in BLOCKS if lang == "python" and "my_arm.urdf" in b)
    shutil.copy(ROOT / "examples" / "assets" / "rrr_arm.urdf", new_user.cwd / "my_arm.urdf")
    r = subprocess.run(
        [sys.executable, "-c", tut],
        cwd=new_user.cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    quoted = re.search(r"It prints `([^`]+)`", README).group(1)
    assert r.stdout.strip() == quoted
    assert len([ln for ln in tut.splitlines() if ln.strip()]) <= 25  # a short tutorial stays short


def _check_matlab(body: str, cwd: Path) -> None:
    import h5py

    file = re.search(r"file = '([^']+)';", body).group(1)
    with h5py.File(cwd / file, "r") as h5:
        for ds in re.findall(r"h5read\(file, '/(\w+)'\)", body):
            assert ds in h5, f"MATLAB block reads /{ds}, not in {file}"
        for ds, attr in re.findall(r"h5readatt\(file, '/(\w+)', '(\w+)'\)", body):
            assert attr in h5[ds].attrs, f"MATLAB block reads attribute {attr} of /{ds}"
        K = h5["t"].shape[0]
        for var, ds, rows, cols in re.findall(
            r"(\w+) = h5read\(file, '/(\w+)'\)'?;\s*% (\w+) x (\d+)", body
        ):
            assert rows == "K" and h5[ds].shape[0] == K and (h5[ds].shape + (1,))[1] == int(cols), (
                var,
                ds,
                h5[ds].shape,
            )


def test_scenario_table_matches_the_library():
    from coforce.kinds import load_scenario
    from coforce.reproduce import paper_scenarios
    from coforce.scenarios.library import library_names, library_path

    assert paper_scenarios() and set(paper_scenarios()) == set(library_names())
    rows = []
    for name in paper_scenarios():
        sc = load_scenario(library_path(name))[0]
        paper = sc.scenario.paper
        row = re.search(rf"^\| `{re.escape(name)}`.*$", README, flags=re.M)
        assert row, f"README's scenario table lacks {name}"
        rows.append(row.start())
        cells = [c.strip() for c in row.group(0).strip("|").split("|")]
        needs = f" (needs `[{paper.extra}]`)" if paper.extra else ""
        assert cells[0] == f"`{name}`{needs}", cells
        assert cells[1] == f"{paper.source}, {paper.figure}" and cells[2] == paper.shows, cells
        assert int(cells[3]) == len(sc.claims), (name, cells[3])
    assert rows == sorted(rows), "README's scenario table is not in the papers' order"
