"""Judging a published claim (a scenario's ``[[claims]]``) against a run's metrics: the one place
claims are judged (``coforce reproduce``, the report and the tests that re-read run folders)."""

from __future__ import annotations

import operator

__all__ = ["judge"]

_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq}


def judge(
    claim, metrics: dict, status: str, others: dict[str, dict]
) -> tuple[bool, float | None, float | None]:
    """One claim of a run: (held, measured, reference). ``claim`` is a
    coforce.scenarios.fields.Claim; ``metrics`` is the run's, ``others`` the metrics of the runs
    a comparison claim names. A claim holds only for a complete run whose metric and reference
    both exist."""
    measured = metrics.get(claim.metric)
    ref = others.get(claim.other, {}).get(claim.metric) if claim.other is not None else claim.value
    ok = (
        status == "complete"
        and measured is not None
        and ref is not None
        and _OPS[claim.op](measured, ref)
    )
    return bool(ok), measured, ref
