"""Kind "cooperation": L arms holding one object, each under Liu & Arimoto's cooperative law
on its own signals (Theorem 4)."""

from __future__ import annotations

from coforce.kinds.base import ExperimentKind, register
from coforce.kinds.cooperation.schema import CoopScenario


def _build(sc, *, path, source):
    return sc  # built when run (the run measures its build time)


def _controllers(sc, *, source: str) -> list:
    from coforce.kinds.cooperation.run import build_cooperation

    return build_cooperation(sc, source=source)[1]


def _run(sc, raw, *, out_dir, figures, path, source, build_s, remote=None):
    from coforce.kinds.cooperation.run import run_cooperation

    return run_cooperation(
        sc, raw, out_dir=out_dir, figures=figures, source=str(path), remote=remote
    )


KIND = register(
    ExperimentKind(
        name="cooperation",
        schema=CoopScenario,
        build=_build,
        run=_run,
        controllers=_controllers,
        description="arms holding one object, Liu & Arimoto's cooperative law per arm",
    )
)
