"""The controller contracts (coforce.signals) and :class:`Bank`, the group of independent
per-robot laws that every multi-robot loop drives."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from coforce.signals import NO_INFO, Controller, ControllerGroup, GroupStep, Measurement, Step

__all__ = ["Controller", "ControllerGroup", "Bank", "StackedInfo", "as_group"]


class StackedInfo(Mapping):
    """The diagnostics of N robots as one mapping: ``info[key]`` stacks robot i's ``key`` along
    the first axis, computed when read (a loop that logs nothing pays nothing)."""

    __slots__ = ("_infos", "_cache")

    def __init__(self, infos: Sequence[Mapping[str, Any]]):
        self._infos = infos
        self._cache: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = np.array([inf[key] for inf in self._infos])
        return v

    def __iter__(self) -> Iterator[str]:
        return iter(self._infos[0]) if self._infos else iter(())

    def __len__(self) -> int:
        return len(self._infos[0]) if self._infos else 0

    @property
    def robots(self) -> Sequence[Mapping[str, Any]]:
        """Each robot's own info."""
        return self._infos


class Bank:
    """Independent per-robot laws stepped in turn, each on its own :class:`Measurement` only
    (the decentralized structure: robot i's command depends on robot i's signals alone).
    Memory: the list of the laws' memories."""

    def __init__(self, controllers: Sequence[Controller]):
        self.controllers = list(controllers)
        if not self.controllers:
            raise ValueError("a bank needs at least one controller")
        self.period_s = float(self.controllers[0].period_s)
        if any(float(c.period_s) != self.period_s for c in self.controllers):
            raise ValueError("all controllers of a bank need the same period")

    def __len__(self) -> int:
        return len(self.controllers)

    def initial_memory(self) -> list:
        return [c.initial_memory() for c in self.controllers]

    def step_all(
        self, t: float, ys: Sequence[Measurement], m: list, /, *, want_info: bool = False
    ) -> GroupStep:
        cmds, mems, infos = [], [], []
        for c, y, mi in zip(self.controllers, ys, m):
            st: Step = c.step(y.t, y, mi, want_info=want_info)
            cmds.append(st.command.tau)
            mems.append(st.memory)
            infos.append(st.info)
        return GroupStep(cmds, mems, StackedInfo(infos) if want_info else NO_INFO)


def as_group(controllers) -> ControllerGroup:
    """A group from a group (returned as it is), one law, or a list of laws (a :class:`Bank`)."""
    if hasattr(controllers, "step_all"):
        return controllers
    if hasattr(controllers, "step"):
        return Bank([controllers])
    return Bank(list(controllers))
