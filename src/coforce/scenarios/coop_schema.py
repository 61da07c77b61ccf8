"""Scenario files for cooperating arms (SPEC A.5): ``[scenario] kind = "cooperation"``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.scenarios.schema import Claim, Finite, MetaBase, NonNeg, Pos, _Strict, check_timing

__all__ = ["CoopScenario"]


class CoopMeta(MetaBase):
    kind: Literal["cooperation"]
    controller: Literal["implicit", "explicit"]


class ArmsSpec(_Strict):
    """All arms are the same built-in model; ``bases`` gives each base pose [x, y, z, yaw] (m, rad);
    ``q_ref_rad`` the configuration that defines the grasp (A29); ``rows`` the constrained
    components of each pair (0..5 = x, y, z, rx, ry, rz; planar arms: [0, 1, 5])."""

    builtin: Literal["puma560", "planar3r"]
    tool_offset_m: Annotated[list[Finite], Field(min_length=3, max_length=3)] | None = None
    bases: Annotated[list[Annotated[list[Finite], Field(min_length=4, max_length=4)]], Field(min_length=2)]
    q_ref_rad: list[list[Finite]]
    rows: Annotated[list[Annotated[int, Field(ge=0, le=5)]], Field(min_length=1, max_length=6)] = [0, 1, 2, 3, 4, 5]

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.q_ref_rad) != len(self.bases):
            raise ValueError(f"arms.q_ref_rad: needs one configuration per arm ({len(self.bases)}), got {len(self.q_ref_rad)}")
        if len(set(self.rows)) != len(self.rows):
            raise ValueError("arms.rows: must be distinct")
        return self


class PathSpec(_Strict):
    """The object's centre on a circle at constant orientation (chosen)."""

    type: Literal["circle"]
    radius_m: Pos
    period_s: Pos
    plane: Literal["xy", "xz"] = "xy"


class CoopGainsSpec(_Strict):
    gamma: Pos
    K_s: Annotated[list[Pos], Field(min_length=1)]
    beta: Pos | Annotated[list[Pos], Field(min_length=2)]
    lam: Pos | None = None
    K_f: Annotated[list[Pos], Field(min_length=1)] | Annotated[list[list[Pos]], Field(min_length=2)] | None = None
    experimental_unequal_gains: bool = False


class ObjectSpec(_Strict):
    """The held object: massless by default (as in the paper); with ``mass_kg`` > 0 a rigid body
    with principal inertia ``inertia_kgm2`` (its frame at the end-effectors' centroid, arm 0's
    orientation); the controllers still use the massless model (model error)."""

    mass_kg: NonNeg = 0.0
    inertia_kgm2: Annotated[list[Pos], Field(min_length=3, max_length=3)] = [0.01, 0.01, 0.01]


class CoopInitialSpec(_Strict):
    """Initial velocity error: a random joint-velocity vector of this size (seeded), projected onto
    the chain's tangent space so the constraint holds; the arms start on q_d(0)."""

    velocity_error_rad_s: NonNeg = 0.2


class CoopScenario(_Strict):
    scenario: CoopMeta
    arms: ArmsSpec
    path: PathSpec
    force: Annotated[dict[Literal["f_d"], list[Finite]], Field()]
    gains: CoopGainsSpec
    initial: CoopInitialSpec = CoopInitialSpec()
    object: ObjectSpec = ObjectSpec()
    control: dict[Literal["period_s"], Pos] = {"period_s": 1e-3}
    claims: list[Claim] = []

    @model_validator(mode="after")
    def _consistent(self):
        L = len(self.arms.bases)
        M = len(self.arms.rows) * (L - 1)
        if len(self.force["f_d"]) != M:
            raise ValueError(f"force.f_d: needs {M} values ({len(self.arms.rows)} constrained rows × {L - 1} pairs), got {len(self.force['f_d'])}")
        if self.scenario.controller == "explicit" and (self.gains.lam is None or self.gains.K_f is None):
            raise ValueError("gains.K_f: the explicit law needs lam and K_f")
        if self.scenario.controller == "explicit" and L > 2:
            raise ValueError("scenario.controller: the explicit law needs the whole shared multiplier from each arm's own sensor, "
                             "which only two arms have; use 'implicit' for three or more arms")
        if isinstance(self.gains.beta, list) and len(self.gains.beta) != L:
            raise ValueError(f"gains.beta: needs one value per arm ({L}) or a single value")
        if isinstance(self.gains.beta, list) and len(set(self.gains.beta)) > 1 and not self.gains.experimental_unequal_gains:
            raise ValueError("gains.beta: must be equal on every arm (Theorem 4: the cross term of A37 cancels only then); "
                             "set gains.experimental_unequal_gains = true to run anyway — the proof no longer holds")
        Kf = self.gains.K_f
        if Kf is not None and isinstance(Kf[0], list):
            if len(Kf) != L:
                raise ValueError(f"gains.K_f: needs one list per arm ({L}) or a single list")
            if len({tuple(k) for k in Kf}) > 1 and not self.gains.experimental_unequal_gains:
                raise ValueError("gains.K_f: must be equal on every arm (Theorem 4, explicit law); "
                                 "set gains.experimental_unequal_gains = true to run anyway — the proof no longer holds")
        check_timing(self.scenario.duration_s, self.control["period_s"], self.control["period_s"])
        return self

    @property
    def name(self) -> str:
        return self.scenario.name
