"""Exceptions raised by :mod:`ftrc_core`.

Every error carries a message that names the offending thing (file, key,
agent, value) so that command-line tools can print it as it is.
"""

from __future__ import annotations


class FtrcError(Exception):
    """Base class of every error raised by ftrc_core."""


class GraphError(FtrcError):
    """A graph is malformed (agent out of range, self loop, bad file)."""


class GFunctionError(FtrcError):
    """A g function is not strictly increasing on R or is malformed."""


class SignalError(FtrcError):
    """An adversary signal model is unknown or has bad parameters."""


class ScenarioError(FtrcError):
    """A scenario file is malformed or unsound.

    Parameters
    ----------
    message
        What is wrong, naming the key and the reason.
    key
        Dotted path of the offending key (for example ``graph.k``), if any.
    """

    def __init__(self, message: str, *, key: str | None = None) -> None:
        self.key = key
        super().__init__(f'{key}: {message}' if key else message)


class UnsoundScenarioError(ScenarioError):
    """The scenario is well formed but violates a hypothesis of Theorem 5.

    Raised for a graph that is not (2F+1)-robust or an adversary set that
    is not F-local; ``force`` turns it into a warning.
    """
