"""Helpers shared by the command-line scripts in ``scripts/`` (not part of the core)."""
