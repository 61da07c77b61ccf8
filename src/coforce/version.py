"""The version of coforce (its own module, so the lowest layers can read it)."""

__version__ = "0.1.0"
