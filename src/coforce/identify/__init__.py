"""Identification: the squeeze subspace from deliberately infeasible setpoints (Proposition 2 of
the rigid-grasp paper, Secs. III.A–III.B; docs/theory.md B.6)."""

from coforce.identify.squeeze import (
    SqueezeIdentification,
    estimate_dimension,
    identify_squeeze,
    squeeze_setpoint,
    steady_state,
)

__all__ = [
    "SqueezeIdentification",
    "identify_squeeze",
    "estimate_dimension",
    "squeeze_setpoint",
    "steady_state",
]
