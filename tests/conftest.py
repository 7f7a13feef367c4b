"""Shared fixtures: paths and the scripts' interpreter."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / 'scripts'
SCENARIOS = REPO / 'scenarios'
if str(SCRIPTS) not in sys.path:
    sys.path.append(str(SCRIPTS))  # the scripts' helper package ftrc_cli


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def python() -> str:
    """The interpreter running the tests (the venv's), for child processes."""
    return sys.executable
