"""The golden metrics' scenarios, durations and the metrics compared (shared by
tools/record_golden.py, which wrote tests/golden_metrics.json before the one-engine redesign,
and tests/test_golden_metrics.py, which compares every run against it). Scenarios and metrics
added since were appended to the file with every earlier number checked equal first."""

from __future__ import annotations

#: every shipped scenario with a short duration [s] (chosen: the whole set runs in about a
#: minute; the squeeze identifications keep enough experiments to reach their rank)
DURATIONS = {
    "liu-arimoto-implicit": 0.5,
    "liu-arimoto-explicit": 0.5,
    "mujoco-liu-arimoto-explicit": 0.3,
    "rigid-grasp-squeeze-id": 8.0,
    "rigid-grasp-trapezoid": 1.0,
    "rigid-grasp-circle": 1.0,
    "rigid-grasp-async-0.4": 1.0,
    "rigid-grasp-async-1.0": 1.5,
    "rigid-grasp-circle-async": 1.5,
    "rigid-grasp-leader-follower": 1.0,
    "rigid-grasp-centralized": 1.0,
    "mujoco-rigid-grasp-trapezoid": 0.5,
    "cooperation-planar-implicit": 0.5,
    "cooperation-planar-explicit": 0.5,
    "cooperation-puma-implicit": 0.3,
    "cooperation-puma-explicit": 0.3,
    "cooperation-three-arms": 0.3,
    "dual-puma-squeeze-id": 3.0,
    "dual-puma-box-move": 1.5,
    "dual-puma-box-move-tared": 1.5,
    "dual-puma-async": 1.5,
    "panda-implicit-tilting-plane": 0.3,
    "panda-explicit-tilting-plane": 0.3,
    "ur5-explicit-sphere": 0.3,
    "cooperation-two-pandas": 0.3,
}

#: shipped scenarios left out: they run in real time against a robot's protocol (franky-sim),
#: so their numbers depend on the machine's timing; their claims are checked instead
REAL_TIME = ("franka-implicit-tilting-plate", "franka-explicit-tilting-plate", "franka-dual-box")

#: metrics that measure the machine, not the result
TIMING = ("wall_time_s", "realtime_factor", "build_time_s")


def comparable(metrics: dict) -> dict:
    """The metrics without the timings (recursively in nested dicts)."""
    out = {}
    for k, v in metrics.items():
        if k in TIMING or k.endswith("wall_time_s") or k.endswith("realtime_factor"):
            continue
        out[k] = comparable(v) if isinstance(v, dict) else v
    return out
