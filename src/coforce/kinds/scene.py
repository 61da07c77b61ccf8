"""A run folder in 3-D: rebuild its scenario and ask its kind for the scene
(coforce.results.scene), for ``coforce view`` and ``coforce export``."""

from __future__ import annotations

from pathlib import Path

from coforce.errors import ScenarioError
from coforce.kinds.crosscheck import CrossCheck
from coforce.kinds.pipeline import prepare
from coforce.results.run_folder import read_trajectory
from coforce.results.scene import Scene

__all__ = ["load_scene"]


def load_scene(folder: str | Path) -> Scene:
    """The scene of the run in ``folder`` (a run folder with ``scenario.toml`` and
    ``trajectory.h5``). ScenarioError (one line) for a folder that is not a run folder or whose
    kind has no scene."""
    folder = Path(folder)
    sc_file, tr_file = folder / "scenario.toml", folder / "trajectory.h5"
    for f in (sc_file, tr_file):
        if not f.is_file():
            raise ScenarioError(
                f"not a run folder: {f.name} is missing (coforce run writes it)",
                source=str(folder),
            )
    p = prepare(str(sc_file))
    if p.kind.scene is None:
        raise ScenarioError(
            f"kind {p.kind.name!r} has no 3-D scene", source=str(sc_file), field="scenario.kind"
        )
    tr = read_trajectory(tr_file)
    if len(tr) == 0:
        raise ScenarioError("the run kept no samples", source=str(tr_file))
    setup = p.setup.setup if isinstance(p.setup, CrossCheck) else p.setup
    return p.kind.scene(setup, tr)
