"""The result of one invariant check of a recorded run (:mod:`.invariants`, :mod:`.ports`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Check"]


@dataclass
class Check:
    """Result of one invariant check.

    Attributes
    ----------
    name, description : str
    status : str
        ``pass``, ``fail``, ``skipped`` or ``inconclusive``.
    detail : str
        One line: what was found (and for a failure: where and by how much).
    tolerance : float or None
        Allowed deviation, in the unit of the checked quantity.
    max_deviation : float or None
        Largest deviation found.
    violations : int
        Steps (or messages) that violate the check.
    first_step : int or None
        Hub step of the first violation; ``first_time`` = ``first_step·ΔT`` (s).
    """

    name: str
    description: str
    status: str
    detail: str
    tolerance: float | None = None
    max_deviation: float | None = None
    violations: int = 0
    first_step: int | None = None
    first_time: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)
