"""Error classes shared by every layer of tcopc_ros.

User errors (bad configuration, bad command-line arguments, bad files) are
raised as :class:`ConfigError`, which renders as one line naming the field,
what was expected and what was given. Command-line front ends catch it and
exit with a non-zero status without a traceback.
"""

from __future__ import annotations

from typing import Any

__all__ = ["TcopcError", "ConfigError"]


class TcopcError(Exception):
    """Base class of all errors raised deliberately by tcopc_ros."""


class ConfigError(TcopcError, ValueError):
    """A configuration value is invalid.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"nodes[1].impedance"``.
    expected : str
        What a valid value looks like.
    actual : Any
        The value that was given (rendered with ``repr`` and shortened).
    """

    def __init__(self, field: str, expected: str, actual: Any) -> None:
        self.field = field
        self.expected = expected
        self.actual = actual
        shown = actual if isinstance(actual, str) and actual.startswith("<") else repr(actual)
        if len(shown) > 120:
            shown = shown[:117] + "..."
        super().__init__(f"{field}: expected {expected}, got {shown}")
