"""The one error type for bad input: a file, a field and a problem, printed as one line."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """Bad configuration or scenario input.

    ``str(err)`` is the one-line message the command-line tools print after ``error: ``,
    for example ``ward.yaml: agents[3].length: must be > 0``.

    Parameters
    ----------
    source : str
        The file (or ``parameter`` for node parameters) the value came from.
    field : str
        Dotted path of the offending field, e.g. ``agents[3].length``.
    problem : str
        What is wrong, e.g. ``must be > 0``.
    """

    def __init__(self, source: str, field: str, problem: str):
        self.source = str(source)
        self.field = str(field)
        self.problem = str(problem)
        parts = [p for p in (self.source, self.field, self.problem) if p]
        super().__init__(": ".join(parts))
