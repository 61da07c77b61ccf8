"""Identification: the squeeze subspace from deliberately infeasible setpoints (SPEC B.2–B.3)."""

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
