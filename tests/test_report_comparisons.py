"""The report's comparisons say what the runs measured: the implicit and explicit laws' settling
times and force-error floors with why, and the speed study's verdict on "higher speed", each
number read from the runs' metrics.json and study.json (a short reproduction, conftest)."""

from __future__ import annotations

import html
import json
import re

import pytest

NUM = r"([0-9][0-9.e+-]*)"


def _verdicts(out) -> list[str]:
    text = (out / "report.html").read_text()
    return [html.unescape(p) for p in re.findall(r'<p class="verdict">(.*?)</p>', text, re.S)]


def _close(got: str, want: float) -> bool:
    return abs(float(got) - want) <= 5e-4 * abs(want) + 1e-12


def test_implicit_vs_explicit_states_settling_and_floor_from_the_runs(short_reproduction):
    out = short_reproduction.out
    m = {
        law: json.loads((out / f"liu-arimoto-{law}" / "metrics.json").read_text())
        for law in ("implicit", "explicit")
    }
    (p,) = [v for v in _verdicts(out) if "implicit law" in v]

    def settles(law):
        got = re.search(rf"{law} law's force error settles after {NUM} s", p)
        assert got, (law, p)
        return got.group(1)

    for law in ("explicit", "implicit"):
        assert _close(settles(law), m[law]["force_settling_time_s"]), (law, p)
    got = re.search(
        rf"\|Δf\| is {NUM} N for the implicit law and {NUM} N for the explicit one "
        rf"\(final_force_error_N\), at most {NUM} N and {NUM} N over the last 10 %",
        p,
    )
    assert got, p
    fi, fe, li, le = got.groups()
    assert _close(fi, m["implicit"]["final_force_error_N"])
    assert _close(fe, m["explicit"]["final_force_error_N"])
    for g, law in ((li, "implicit"), (le, "explicit")):  # the max over the run's last 10 %
        assert _close(g, m[law]["initial_force_error_N"] / m[law]["force_error_reduction"])
    faster = m["explicit"]["force_settling_time_s"] < m["implicit"]["force_settling_time_s"]
    lower = float(li) < float(le)
    assert ("explicit law settles faster because its integral force feedback" in p) == faster
    assert ("implicit law ends lower because it feeds no force measurement back" in p) == lower
    assert faster  # what the paper's Figs. 2-3 show, already in 0.3 s


def test_the_speed_study_states_its_verdict_from_its_rows(short_reproduction):
    d = json.loads((short_reproduction.out / "rigid-grasp-speed-study" / "study.json").read_text())
    (p,) = [v for v in _verdicts(short_reproduction.out) if "higher speed" in v]
    band = d["summary"]["force_band_N"]
    rows = d["rows"]

    def achievable(scheme):  # from the rows, as the study defines it
        ok = [
            r["move_time_s"]
            for r in rows
            if r["scheme"] == scheme
            and r["status"] == "complete"
            and (r["max_force_deviation_N"] or float("inf")) < band
            and (r["final_load_position_error_m"] or float("inf")) < 0.02
        ]
        return min(ok) if ok else None

    dec = {
        r["move_time_s"]: r["max_force_deviation_N"] for r in rows if r["scheme"] == "decentralized"
    }
    for other, what in (
        ("leader-follower", "the shipped, compliant leader/follower"),
        ("leader-follower (best-tuned)", "the best-tuned leader/follower"),
    ):
        part = p.split(f"against {what} it ", 1)[1].split(";")[0]
        a_dec, a_lf = achievable("decentralized"), achievable(other)
        if a_dec is not None and (a_lf is None or a_dec < a_lf):
            assert part.startswith("holds"), part
        elif a_dec == a_lf:  # the same, or neither within the band
            assert part.startswith("is not shown"), part
        else:
            assert part.startswith("does not hold"), part
        got = re.search(
            r"within the force band is ([^\s,;]+)(?: s)? decentralized against ([^\s,;]+)", part
        )
        for g, want in zip(got.groups(), (a_dec, a_lf)):
            assert g == "none" if want is None else _close(g, want), (g, want)
        ratio = [
            dec[r["move_time_s"]] / r["max_force_deviation_N"]
            for r in rows
            if r["scheme"] == other and r["max_force_deviation_N"]
        ]
        lo, hi = min(ratio), max(ratio)
        if hi < 1:
            want = (100 * (1 - hi), 100 * (1 - lo))
            got = re.search(rf"{NUM}(?:–{NUM})? % smaller", part)
        elif lo > 1:
            want = (100 * (lo - 1), 100 * (hi - 1))
            got = re.search(rf"{NUM}(?:–{NUM})? % larger", part)
        else:
            want = (lo, hi)
            got = re.search(rf"between {NUM} and {NUM} times", part)
        assert got, part
        for g, w in zip(got.groups(), want):
            assert _close(g if g is not None else got.group(1), w), (g, w, part)


@pytest.mark.parametrize("which", ["implicit_vs_explicit", "speed_verdict"])
def test_a_comparison_without_its_runs_says_nothing(which):
    from coforce.report import html as report

    assert getattr(report, which)({}) == ""
