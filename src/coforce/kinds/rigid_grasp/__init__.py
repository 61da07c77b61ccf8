"""The rigid-grasp kind (SPEC Part B): point robots rigidly grasping a planar load."""
