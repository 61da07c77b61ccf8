"""Scenario kinds: each subpackage holds one kind's schema."""
