"""Error classes shared by every layer of tcopc_ros.

User errors (bad configuration, bad command-line arguments, bad files) are
raised as :class:`ConfigError`, which renders as one line naming the field,
what was expected and what was given. Command-line front ends catch it and
exit with a non-zero status without a traceback.
"""

from __future__ import annotations

from typing import Any

__all__ = ["TcopcError", "ConfigError", "UnknownKeyError", "UnknownKey"]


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
        shown = actual if isinstance(actual, str) and actual.startswith("<") \
            and not isinstance(actual, UnknownKey) else repr(actual)
        if len(shown) > 120:
            shown = shown[:117] + "..."
        problem = "unknown key; " if isinstance(actual, UnknownKey) else ""
        super().__init__(f"{field}: {problem}expected {expected}, got {shown}")


class UnknownKey(str):
    """A key a mapping does not allow, as given: a :class:`ConfigError` whose ``actual`` is
    one reads ``FIELD: unknown key; expected ..., got 'KEY'`` (also after an error is
    re-raised under another field name with the same ``actual``)."""


class UnknownKeyError(ConfigError):
    """A mapping has a key it does not allow.

    Renders as ``FIELD: unknown key; expected one of A, B, C, got 'KEY'``: the field (the
    key's full dotted name), the allowed keys and the key that was given, on one line.

    Parameters
    ----------
    field : str
        Dotted name of the unknown key, e.g. ``"hub.force_max"``.
    key : str
        The key as given (``"force_max"``).
    allowed : iterable of str
        The keys the mapping allows (shown sorted).
    """

    def __init__(self, field: str, key: str, allowed) -> None:
        self.allowed = sorted(map(str, allowed))
        super().__init__(field, "one of " + ", ".join(self.allowed), UnknownKey(key))
