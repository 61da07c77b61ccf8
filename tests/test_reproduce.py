"""Full reproductions of the paper's Section 7 (both controllers): every claim must hold.

These are the full 4 s runs of the shipped scenarios (a few seconds each), so they run in
the default suite: CI reproduces each controller completely.
"""

from __future__ import annotations

import json

import numpy as np

from coforce.cli import main
from coforce.reproduce import reproduce
from coforce.results.store import read_trajectory


def test_full_reproduction_all_claims_hold(tmp_path):
    """Every paper scenario, full length, every claim (about a minute on 2 cores)."""
    from coforce.reproduce import OPTIONAL_SCENARIOS, PAPER_SCENARIOS, missing_extras

    runs, claims = reproduce(out_dir=tmp_path)
    assert set(runs) == set(PAPER_SCENARIOS) | (set(OPTIONAL_SCENARIOS) - set(missing_extras(OPTIONAL_SCENARIOS)))
    failed = [f"{c.scenario}:{c.id} measured {c.measured} needed {c.op} {c.reference}" for c in claims if not c.passed]
    assert not failed, failed
    assert len(claims) >= 90
    assert (tmp_path / "rigid-grasp-speed-study" / "study.csv").exists()
    assert (tmp_path / "figures" / "liu-arimoto-figs2-3.png").exists()
    imp = runs["liu-arimoto-implicit"].metrics
    exp = runs["liu-arimoto-explicit"].metrics
    # SPEC A.6 prototype (same arm, 1 ms ZOH): explicit reaches 1 N in ≈ 0.011 s, implicit ≈ 0.06 s.
    assert exp["force_error_time_to_1N_s"] < 0.5 * imp["force_error_time_to_1N_s"]
    # both share the asymptotic rate set by K_s/H: the joint errors decay alike (to 5 %)
    assert abs(exp["joint_error_decay_rate_per_s"] / imp["joint_error_decay_rate_per_s"] - 1) < 0.05
    # sampling floor of SPEC A.6: |Δf| of a few 1e-2 N at the end, Δq of a few 1e-4 rad
    for m in (imp, exp):
        assert m["final_force_error_N"] < 0.1 and m["final_joint_error_rad"] < 1e-3
    # the stored trajectory is what the metrics were computed from (report never re-simulates)
    tr = read_trajectory(runs["liu-arimoto-explicit"].folder / "trajectory.h5")
    assert abs(np.max(np.abs(tr["q"][-1] - tr["q_d"][-1])) - exp["final_joint_error_rad"]) < 1e-15


def test_reproduce_cli_exit_code_and_table(tmp_path, capsys):
    rc = main(["reproduce", "liu-arimoto-explicit", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "claims hold" in out and "pass" in out and "FAIL" not in out
    # the implicit run was added because an explicit claim compares with it
    assert json.loads((tmp_path / "liu-arimoto-implicit" / "meta.json").read_text())["status"] == "complete"


def test_reproduce_fails_when_a_claim_fails(tmp_path, capsys):
    """A too-short run cannot show the settling claims: reproduce must say FAIL and exit 1."""
    rc = main(["reproduce", "liu-arimoto-implicit", "--out", str(tmp_path), "--duration", "0.05"])
    out = capsys.readouterr().out
    assert rc == 1 and "FAIL" in out


def test_report_html_is_self_contained_and_shows_every_claim(tmp_path):
    """`coforce report` reads the run folders (never re-simulates): every claim of the runs with
    its result, the figures embedded, no address to fetch anything from."""
    import re
    from html import escape

    from coforce.cli import main

    assert main(["reproduce", "liu-arimoto-explicit", "--out", str(tmp_path)]) == 0
    html = (tmp_path / "report.html").read_text()
    from coforce.scenarios.build import library_path
    from coforce.scenarios.schema import load_scenario

    for name in ("liu-arimoto-explicit", "liu-arimoto-implicit"):  # the implicit run came along (a claim compares with it)
        sc, _ = load_scenario(library_path(name))
        for c in sc.claims:
            assert escape(c.text) in html, c.text
        assert f'id="{name}"' in html
    n_claims = html.count('class="pass"') + html.count('class="fail"')
    assert n_claims == sum(len(load_scenario(library_path(n))[0].claims) for n in ("liu-arimoto-explicit", "liu-arimoto-implicit"))
    assert html.count("data:image/png;base64,") >= 3
    assert not re.search(r"(src|href)=\"(https?:)?//", html)  # nothing loaded from elsewhere
    assert 'class="chosen"' in html  # the chosen values are marked
    gif = tmp_path / "liu-arimoto-explicit" / "figures" / "animation.gif"
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a") and 'liu-arimoto-explicit/figures/animation.gif' in html
    rc = main(["report", str(tmp_path / "nope")])
    assert rc == 2
