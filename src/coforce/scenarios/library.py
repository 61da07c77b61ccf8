"""The shipped scenario files (``coforce list``) and how a name or a path names one."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from coforce.errors import ScenarioError

__all__ = ["library_path", "library_names", "resolve_scenario"]


def library_path(name: str) -> Path:
    return Path(str(resources.files("coforce.scenarios") / "library" / f"{name}.toml"))


def library_names() -> list[str]:
    folder = resources.files("coforce.scenarios") / "library"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve_scenario(name_or_file: str) -> Path:
    """A library name (``liu-arimoto-explicit``) or a path to a TOML file."""
    p = Path(name_or_file)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError("file not found", source=str(p))
        return p
    if name_or_file in library_names():
        return library_path(name_or_file)
    raise ScenarioError(
        f"no scenario named {name_or_file!r}; scenarios are: {', '.join(library_names())} (or give a .toml path)"
    )
