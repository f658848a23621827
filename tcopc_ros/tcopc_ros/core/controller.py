"""Controller configuration: which stabilizer, which solver, the weights and bounds."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .weights import distribution_weights, validate_q

__all__ = ["CONTROLLERS", "SOLVERS", "ControllerConfig"]

#: Stabilizers selectable by name.
CONTROLLERS = ("tcopc", "tdpa", "none")
#: Damping solvers: ``exact`` (joint solve with the hub's feedthrough) or
#: ``explicit`` (the paper's rule applied to a measured hub output).
SOLVERS = ("exact", "explicit")


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the passivity observer/controller.

    Attributes
    ----------
    kind : str
        ``"tcopc"`` (centralized observer, damping shared by Q), ``"tdpa"``
        (one observer/controller per link, no hub index) or ``"none"``.
    solver : str
        ``"exact"`` or ``"explicit"``.
    q : ndarray, shape (M, M)
        Validated weighting matrix.
    xi : float
        Hub passivity index used by the centralized observer, N·s/m.
    alpha_max : ndarray, shape (M,)
        Per-link damping bounds, N·s/m (``inf`` = unbounded).
    """

    kind: str
    solver: str
    q: np.ndarray
    xi: float
    alpha_max: np.ndarray
    weights: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in CONTROLLERS:
            raise ConfigError("controller", "one of " + ", ".join(CONTROLLERS), self.kind)
        if self.solver not in SOLVERS:
            raise ConfigError("solver", "one of " + ", ".join(SOLVERS), self.solver)
        if not (math.isfinite(self.xi) and self.xi >= 0.0):
            raise ConfigError("hub.xi", "a finite index >= 0 N*s/m", self.xi)
        if self.alpha_max.shape != (self.q.shape[0],) or np.any(~(self.alpha_max > 0.0)):
            raise ConfigError("alpha_max", f"{self.q.shape[0]} bounds > 0 (or inf)",
                              self.alpha_max.tolist())
        object.__setattr__(self, "weights", distribution_weights(self.q))

    @classmethod
    def build(cls, kind: str, solver: str, q, n_nodes: int, xi: float,
              alpha_max=None) -> ControllerConfig:
        """Validate raw values (lists, numbers) and build the configuration."""
        q_matrix = validate_q(q, n_nodes)
        if alpha_max is None:
            bounds = np.full(n_nodes, math.inf)
        else:
            try:
                bounds = np.broadcast_to(np.asarray(alpha_max, dtype=float), (n_nodes,)).copy()
            except (TypeError, ValueError):
                raise ConfigError("alpha_max", f"a number or {n_nodes} numbers",
                                  alpha_max) from None
        return cls(kind, solver, q_matrix, float(xi), bounds)

    @property
    def n_nodes(self) -> int:
        """Number of remote nodes M."""
        return int(self.q.shape[0])

    @property
    def total_damping_max(self) -> float:
        """Largest total damping that respects every link bound, N·s/m."""
        return float(np.min(self.alpha_max / self.weights))
