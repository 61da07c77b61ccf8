"""The cooperation kind (SPEC A.5): several arms holding one object."""
