"""Full reproductions of the paper's Section 7 (both controllers): every claim must hold.

These are the full 4 s runs of the shipped scenarios (a few seconds each), so they run in
the default suite: CI reproduces each controller completely.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from coforce.cli import main
from coforce.results.run_folder import read_trajectory


def _claims_from_folders(out) -> tuple[dict, list[tuple[str, str, bool, float | None]]]:
    """Every claim of every run folder in ``out``, judged from its metrics.json (what the report reads)."""
    from coforce.kinds import load_scenario
    from coforce.reproduce import judge
    from coforce.scenarios.library import library_path

    metrics = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/metrics.json")}
    status = {p.parent.name: json.loads(p.read_text())["status"] for p in out.glob("*/meta.json")}
    claims = []
    for name in metrics:
        if name == "rigid-grasp-speed-study":
            continue
        for c in load_scenario(library_path(name))[0].claims:
            ok, got, _ = judge(c, metrics[name], status[name], metrics)
            claims.append((name, c.id, ok, got))
    return metrics, claims


def test_full_reproduction_all_claims_hold(new_user):
    """Every paper scenario, full length, every claim: the README's ``coforce reproduce`` in a fresh
    folder (the ``new_user`` fixture, about four minutes on 2 cores), judged again here from the
    files it left."""
    from coforce.reproduce import missing_extras, paper_scenarios

    out = new_user.out
    assert new_user.rc == 0  # exit 0 only if every claim holds and every run completed
    metrics, claims = _claims_from_folders(out)
    assert set(metrics) - {"rigid-grasp-speed-study"} == set(paper_scenarios()) - set(
        missing_extras(paper_scenarios())
    )
    failed = [f"{n}:{cid} measured {got}" for n, cid, ok, got in claims if not ok]
    assert not failed, failed
    assert len(claims) >= 90
    assert (out / "rigid-grasp-speed-study" / "study.csv").exists()
    assert (out / "figures" / "liu-arimoto-figs2-3.png").exists()
    imp = metrics["liu-arimoto-implicit"]
    exp = metrics["liu-arimoto-explicit"]
    # SPEC A.6 prototype (same arm, 1 ms ZOH): explicit reaches 1 N in ≈ 0.011 s, implicit ≈ 0.06 s.
    assert exp["force_error_time_to_1N_s"] < 0.5 * imp["force_error_time_to_1N_s"]
    # both share the asymptotic rate set by K_s/H: the joint errors decay alike (to 5 %)
    assert abs(exp["joint_error_decay_rate_per_s"] / imp["joint_error_decay_rate_per_s"] - 1) < 0.05
    # sampling floor of SPEC A.6: |Δf| of a few 1e-2 N at the end, Δq of a few 1e-4 rad
    for m in (imp, exp):
        assert m["final_force_error_N"] < 0.1 and m["final_joint_error_rad"] < 1e-3
    # the stored trajectory is what the metrics were computed from (report never re-simulates)
    tr = read_trajectory(out / "liu-arimoto-explicit" / "trajectory.h5")
    assert abs(np.max(np.abs(tr["q"][-1] - tr["q_d"][-1])) - exp["final_joint_error_rad"]) < 1e-15


def test_new_users_report_shows_every_claim_with_its_figure(new_user):
    """``coforce-out/report.html`` after the README's first command: every claim of every paper
    scenario with a pass, each scenario's figures embedded under the paper figure they reproduce,
    the comparisons, the default animations, nothing fetched from elsewhere."""
    import re
    from html import escape

    from coforce.kinds import load_scenario
    from coforce.report.html import DEFAULT_ANIMATIONS
    from coforce.scenarios.library import library_path

    html = (new_user.out / "report.html").read_text()
    _, claims = _claims_from_folders(new_user.out)
    assert html.count('class="pass"') == len(claims) and 'class="fail"' not in html
    sections = re.split(r'<h3 id="', html)
    by_name = {s.split('"', 1)[0]: s for s in sections[1:]}
    for name in {c[0] for c in claims}:
        sec = by_name[name]
        sc = load_scenario(library_path(name))[0]
        for c in sc.claims:
            assert escape(c.text) in sec, (name, c.text)
        paper, fig = sc.scenario.paper.source, sc.scenario.paper.figure
        assert f"Reproduces <b>{escape(paper)}, {escape(fig)}</b>" in sec, name
        assert sec.count("data:image/png;base64,") >= 1, name  # its figure is there
        # the caption says what the paper's figure shows, not that it is beside ours
        assert f"to compare with {escape(paper)}, {escape(fig)}, which shows" in sec, name
        assert "beside the paper" not in sec, name
    assert "<h2>Comparisons</h2>" in html and "Speed study" in html
    for name in DEFAULT_ANIMATIONS:
        assert (new_user.out / name / "figures" / "animation.gif").exists()
        assert f'href="{name}/figures/animation.gif"' in html
    assert not re.search(r"(src|href)=\"(https?:)?//", html)


@pytest.fixture(scope="module")
def reproduced_explicit(tmp_path_factory):
    """``coforce reproduce liu-arimoto-explicit`` into a fresh folder, full length, run once for
    the two tests that read it: its exit code, what it printed and the folder."""
    import contextlib
    import io
    from types import SimpleNamespace

    out, printed = tmp_path_factory.mktemp("reproduce-explicit"), io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = main(["reproduce", "liu-arimoto-explicit", "--out", str(out)])
    return SimpleNamespace(rc=rc, stdout=printed.getvalue(), out=out)


def test_reproduce_verbose_table_keeps_names_whole(reproduced_explicit):
    """--verbose prints every claim, its metric's name on one line, never broken or cut (read
    back: the folder is complete and current)."""
    import contextlib
    import io

    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_path

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = main(
            ["reproduce", "liu-arimoto-explicit", "--out", str(reproduced_explicit.out), "-v"]
        )
    out = printed.getvalue()
    assert rc == 0, out
    claims = load_scenario(library_path("liu-arimoto-explicit"))[0].claims
    rows = [ln for ln in out.splitlines() if ln.startswith("│ liu-arimoto-explicit ")]
    assert len(rows) == len(claims)
    for c, row in zip(claims, rows):
        assert f"│ {c.metric} " in row and "pass" in row


def test_reproduce_cli_exit_code_and_table(reproduced_explicit):
    out, folder = reproduced_explicit.stdout, reproduced_explicit.out
    assert reproduced_explicit.rc == 0, out
    # one line per scenario, claims held / total, and no failed claim
    assert re.search(r"^  liu-arimoto-explicit +(\d+)/\1 claims hold$", out, re.M), out
    assert re.search(r"^  liu-arimoto-implicit +(\d+)/\1 claims hold$", out, re.M), out
    assert "do not hold" not in out and "FAIL" not in out
    # the implicit run was added because an explicit claim compares with it
    assert (
        json.loads((folder / "liu-arimoto-implicit" / "meta.json").read_text())["status"]
        == "complete"
    )


def test_reproduce_fails_when_a_claim_fails(tmp_path, capsys):
    """A too-short run cannot show the settling claims: reproduce must list them and exit 1."""
    rc = main(["reproduce", "liu-arimoto-implicit", "--out", str(tmp_path), "--duration", "0.05"])
    out = " ".join(capsys.readouterr().out.split())
    m = re.search(r"liu-arimoto-implicit (\d+)/(\d+) claims hold", out)
    assert rc == 1 and m and int(m.group(1)) < int(m.group(2)), out
    failed = int(m.group(2)) - int(m.group(1))
    assert f"{failed} claims do not hold:" in out and "needed" in out


def test_a_claim_holds_only_for_a_complete_run_with_both_numbers():
    from coforce.reproduce import judge
    from coforce.scenarios.fields import Claim

    bound = Claim(id="b", text="t", metric="final_force_error_N", op="<", value=0.1)
    assert judge(bound, {"final_force_error_N": 0.05}, "complete", {}) == (True, 0.05, 0.1)
    assert not judge(bound, {"final_force_error_N": 0.2}, "complete", {})[0]
    assert not judge(bound, {"final_force_error_N": 0.05}, "aborted", {})[
        0
    ]  # an aborted run shows nothing
    assert not judge(bound, {}, "complete", {})[0]
    vs = Claim(
        id="v", text="t", metric="final_force_error_N", op="<=", other="liu-arimoto-implicit"
    )
    assert judge(
        vs,
        {"final_force_error_N": 0.05},
        "complete",
        {"liu-arimoto-implicit": {"final_force_error_N": 0.5}},
    )[0]
    assert not judge(
        vs,
        {"final_force_error_N": 0.05},
        "complete",
        {"liu-arimoto-implicit": {"final_force_error_N": 0.01}},
    )[0]
    assert not judge(vs, {"final_force_error_N": 0.05}, "complete", {})[
        0
    ]  # the other run is missing


def test_report_html_is_self_contained_and_shows_every_claim(tmp_path, reproduced_explicit):
    """`coforce report` reads the run folders (never re-simulates): every claim of the runs with
    its result, the figures embedded, no address to fetch anything from."""
    import re
    from html import escape

    from coforce.cli import main

    assert reproduced_explicit.rc == 0
    html = (reproduced_explicit.out / "report.html").read_text()
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_path

    for name in (
        "liu-arimoto-explicit",
        "liu-arimoto-implicit",
    ):  # the implicit run came along (a claim compares with it)
        sc, _ = load_scenario(library_path(name))
        for c in sc.claims:
            assert escape(c.text) in html, c.text
        assert f'id="{name}"' in html
    n_claims = html.count('class="pass"') + html.count('class="fail"')
    assert n_claims == sum(
        len(load_scenario(library_path(n))[0].claims)
        for n in ("liu-arimoto-explicit", "liu-arimoto-implicit")
    )
    assert html.count("data:image/png;base64,") >= 3
    assert not re.search(r"(src|href)=\"(https?:)?//", html)  # nothing loaded from elsewhere
    assert 'class="chosen"' in html  # the chosen values are marked
    gif = reproduced_explicit.out / "liu-arimoto-explicit" / "figures" / "animation.gif"
    assert (
        gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
        and "liu-arimoto-explicit/figures/animation.gif" in html
    )
    rc = main(["report", str(tmp_path / "nope")])
    assert rc == 2
