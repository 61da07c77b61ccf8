"""Scenario files for cooperating arms (Liu & Arimoto 1996, Sec. 6; docs/theory.md A.6):
``[scenario] kind = "cooperation"``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.models.zoo import MODELS
from coforce.scenarios.fields import (
    Claim,
    Finite,
    Gain,
    MetaBase,
    NonNeg,
    PeriodTable,
    Pos,
    Strict,
    ToolOffset,
    check_bases,
    check_period_table,
    check_timing,
)

__all__ = ["CoopScenario"]

MODEL_NAMES = tuple(MODELS)


class CoopMeta(MetaBase):
    kind: Literal["cooperation"]
    """Selects this schema: several arms holding one object (Liu & Arimoto 1996, Sec. 6)."""
    controller: Literal["implicit", "explicit"]
    """The cooperation law (A32, A33): "implicit" (no force sensor) or "explicit" (integral force feedback; needs gains.lam and gains.K_f, two arms only)."""


class ArmsSpec(Strict):
    """All arms are the same model, exactly one of ``builtin`` (shipped with coforce) or ``model``
    (an arm of the example-robot-data package, the ``[robots]`` extra); ``bases`` gives each base
    pose [x, y, z, yaw] (m, rad); ``q_ref_rad`` the configuration that defines the grasp (A29);
    ``rows`` the constrained components of each pair (0..5 = x, y, z, rx, ry, rz; planar arms:
    [0, 1, 5]). An arm with more joints than constrained rows (a 7-joint Panda holding a rigid
    grasp) is redundant: its desired motion is resolved at the acceleration level, the self-motion
    pulled toward its q_ref_rad (coforce.trajectories.redundancy)."""

    builtin: Literal["puma560", "planar3r"] | None = None
    """A shipped arm model, the same for every arm (its motor inertia and end-effector frame included); leave it out when giving model."""
    model: Literal[MODEL_NAMES] | None = None  # type: ignore[valid-type]
    """An arm people have, the same for every arm, from the example-robot-data package (pip install '.[robots]'): its URDF, tool frame and a chosen motor inertia (coforce.models.zoo); grippers locked. Leave it out when giving builtin."""
    armature: bool = True
    """Add the arm's reflected motor inertia J_m·G² to H (the built-in arm's published one, a model arm's chosen one; needed at a 1 ms period); false drops it."""
    tool_offset_m: ToolOffset | None = None
    """A tool point at this offset in each end-effector frame's axes becomes the end-effector; not set: the frame itself."""
    bases: Annotated[
        list[Annotated[list[Finite], Field(min_length=4, max_length=4)]], Field(min_length=2)
    ]
    """Each arm's base pose in the world, [x, y, z, yaw], one per arm (at least 2) [m, rad]."""
    q_ref_rad: list[list[Finite]]
    """One joint configuration per arm (each with the arm's joint count): it defines the grasp (A29) and the start of the desired motion."""
    rows: Annotated[list[Annotated[int, Field(ge=0, le=5)]], Field(min_length=1, max_length=6)] = [
        0,
        1,
        2,
        3,
        4,
        5,
    ]
    """Constrained components of each pair (arm j relative to arm 0), distinct: 0..5 = x, y, z, rx, ry, rz; planar arms: [0, 1, 5] [1]."""

    @model_validator(mode="after")
    def _lengths(self):
        if (self.builtin is None) == (self.model is None):
            raise ValueError(
                "arms.builtin: give exactly one of builtin (a shipped arm: "
                '"puma560", "planar3r") or model (an example-robot-data arm: '
                f"{', '.join(map(repr, MODEL_NAMES))})"
            )
        check_bases(self.bases, "arms.bases")
        if len(self.q_ref_rad) != len(self.bases):
            raise ValueError(
                f"arms.q_ref_rad: needs one configuration per arm ({len(self.bases)}), got {len(self.q_ref_rad)}"
            )
        if len(set(self.rows)) != len(self.rows):
            raise ValueError("arms.rows: must be distinct")
        return self


class PathSpec(Strict):
    """The object's centre on a circle at constant orientation (chosen)."""

    type: Literal["circle"]
    """Selects this path: a circle through the object's start position."""
    radius_m: Pos
    """Circle radius."""
    period_s: Pos
    """Time per revolution."""
    plane: Literal["xy", "xz"] = "xy"
    """Plane of the circle, world axes: "xy" (horizontal) or "xz" (vertical)."""


class CoopGainsSpec(Strict):
    """Every arm's gains (coforce.control.cooperation); Theorem 4 needs beta and K_f equal on every arm."""

    gamma: Gain
    """γ, the same on every arm, at most 1e9 [1/s]."""
    K_s: Annotated[list[Gain], Field(min_length=1)]
    """Diagonal of K_s, one per joint, the same on every arm, each at most 1e9 [N·m·s/rad]."""
    beta: Pos | Annotated[list[Pos], Field(min_length=2)]
    """β of the integral correction of p_i (A32): one value, or one per arm (equal unless experimental_unequal_gains) [1/s]."""
    lam: Pos | None = None
    """Explicit law only, required there (an implicit file must not give it): λ, weight of the integrated force error [m/(N·s²), rad/(N·m·s²)]."""
    K_f: (
        Annotated[list[Pos], Field(min_length=1)]
        | Annotated[list[list[Pos]], Field(min_length=2)]
        | None
    ) = None
    """Explicit law only, required there (an implicit file must not give it): diagonal of K_f, one per constrained row and pair, or one such list per arm (equal unless experimental_unequal_gains) [1/s]."""
    experimental_unequal_gains: bool = False
    """Accept unequal beta or K_f on the arms (Theorem 4's proof then no longer holds)."""


class ObjectSpec(Strict):
    """The held object: massless by default (as in the paper); with ``mass_kg`` > 0 a rigid body
    with principal inertia ``inertia_kgm2`` (its frame at the end-effectors' centroid, arm 0's
    orientation); the controllers still use the massless model (model error)."""

    mass_kg: NonNeg = 0.0
    """Object mass in the plant; 0: massless, as in the paper."""
    inertia_kgm2: Annotated[list[Pos], Field(min_length=3, max_length=3)] = [0.01, 0.01, 0.01]
    """Principal moments of inertia of the object (used when mass_kg > 0)."""


class CoopInitialSpec(Strict):
    """Initial velocity error: a random joint-velocity vector of this size (seeded), projected onto
    the chain's tangent space so the constraint holds; the arms start on q_d(0)."""

    velocity_error_rad_s: NonNeg = 0.2
    """Standard deviation per joint of the random initial joint-velocity error (seeded by scenario.seed), before its projection."""


class CoopSimSpec(Strict):
    """How the simulation is evaluated."""

    inner_loop: Literal["auto", "compiled", "python"] = "auto"
    """How the closed-chain plant and the arms' laws are evaluated (coforce.kernels; one source, two paths): "compiled" (numba; the rigid-body terms from coforce's compiled algorithms), "python" (the same code run by the interpreter, the rigid-body terms from Pinocchio), "auto" (compiled when the arms have revolute or prismatic joints only, else python). An object with mass runs its plant as Python. Both paths give the same run to 1e-9."""


class CoopScenario(Strict):
    """Several arms holding one object, each with its own decentralized controller
    (Liu & Arimoto 1996, Sec. 6; docs/theory.md A.6)."""

    scenario: CoopMeta
    """Name, duration, seed, kind and the law."""
    arms: ArmsSpec
    """The arms: model, bases, the grasp."""
    path: PathSpec
    """The object's desired motion."""
    force: Annotated[dict[Literal["f_d"], list[Finite]], Field()]
    """f_d: the internal-force setpoint (the shared multiplier), one value per constrained row and pair, len(arms.rows) × (arms − 1) values [N, N·m]."""
    gains: CoopGainsSpec
    """The controllers' gains."""
    initial: CoopInitialSpec = CoopInitialSpec()
    """The initial velocity error."""
    object: ObjectSpec = ObjectSpec()
    """The held object's mass (massless by default)."""
    sim: CoopSimSpec = CoopSimSpec()
    """How the simulation is evaluated (the compiled inner loop or the Python path)."""
    control: PeriodTable = {"period_s": 1e-3}
    """period_s: the controllers' sample period, also the plant's step; a [control] table must give it [s]."""
    claims: list[Claim] = []
    """Published claims, checked by ``coforce reproduce``."""

    @model_validator(mode="after")
    def _consistent(self):
        if "f_d" not in self.force:
            raise ValueError(
                "force.f_d: required field is missing (the [force] table gives the internal-force setpoint f_d)"
            )
        check_period_table(self.control)
        L = len(self.arms.bases)
        M = len(self.arms.rows) * (L - 1)
        if len(self.force["f_d"]) != M:
            raise ValueError(
                f"force.f_d: needs {M} values ({len(self.arms.rows)} constrained rows × {L - 1} pairs), got {len(self.force['f_d'])}"
            )
        if self.scenario.controller == "explicit" and (
            self.gains.lam is None or self.gains.K_f is None
        ):
            raise ValueError("gains.K_f: the explicit law needs lam and K_f")
        if self.scenario.controller == "implicit" and (
            self.gains.lam is not None or self.gains.K_f is not None
        ):
            raise ValueError(
                "gains.lam: lam and K_f belong to the explicit law; remove them for controller = 'implicit' (as in single-arm files)"
            )
        if self.scenario.controller == "explicit" and L > 2:
            raise ValueError(
                "scenario.controller: the explicit law needs the whole shared multiplier from each arm's own sensor, "
                "which only two arms have; use 'implicit' for three or more arms"
            )
        if isinstance(self.gains.beta, list) and len(self.gains.beta) != L:
            raise ValueError(f"gains.beta: needs one value per arm ({L}) or a single value")
        if (
            isinstance(self.gains.beta, list)
            and len(set(self.gains.beta)) > 1
            and not self.gains.experimental_unequal_gains
        ):
            raise ValueError(
                "gains.beta: must be equal on every arm (Theorem 4: the cross term of A37 cancels only then); "
                "set gains.experimental_unequal_gains = true to run anyway — the proof no longer holds"
            )
        Kf = self.gains.K_f
        if Kf is not None and isinstance(Kf[0], list):
            if len(Kf) != L:
                raise ValueError(f"gains.K_f: needs one list per arm ({L}) or a single list")
            if len({tuple(k) for k in Kf}) > 1 and not self.gains.experimental_unequal_gains:
                raise ValueError(
                    "gains.K_f: must be equal on every arm (Theorem 4, explicit law); "
                    "set gains.experimental_unequal_gains = true to run anyway — the proof no longer holds"
                )
        check_timing(self.scenario.duration_s, self.control["period_s"], self.control["period_s"])
        return self

    @property
    def name(self) -> str:
        return self.scenario.name
