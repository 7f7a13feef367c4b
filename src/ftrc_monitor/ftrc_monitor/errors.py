"""Exceptions of ftrc_monitor."""

from __future__ import annotations


class RecorderError(Exception):
    """The bag cannot be created or written (path exists, unwritable folder, full disk)."""
