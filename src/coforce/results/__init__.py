"""Results: trajectories, the run folder, metrics."""

from coforce.results.trajectory import Trajectory

__all__ = ["Trajectory"]
