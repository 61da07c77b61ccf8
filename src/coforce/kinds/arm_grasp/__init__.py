"""The arm-grasp kind (SPEC B.5): two arms with wrist sensors holding a box at two points."""
