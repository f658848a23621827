"""Controller configuration: which stabilizer, which solver, the weights and bounds.

Damping bounds ``alpha_max`` are applied by one of two policies
(:data:`BOUND_POLICIES`, docs/method.md §5):

- ``carry`` (default): the total damping is capped so that the Q-split ``c·w``
  respects every bound, ``c ≤ min_i α_max,i/w_i``; beyond it the deficit is
  carried forward.
- ``redistribute``: the total damping the observer needs is distributed by the
  bounded problem ``min αᵀQα`` s.t. ``Σα = c``, ``0 ≤ α ≤ α_max``
  (:class:`~tcopc_ros.core.weights.BoundedSplit`): what a saturated link cannot
  take goes to the others; the cap is ``Σα_max`` and the deficit is carried only
  when every link is at its bound.

Both apply to ``tcopc``; ``tdpa`` (each link corrects its own deficit, clipped
at its own bound) and ``none`` ignore the policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .weights import BoundedSplit, distribution_weights, validate_q

__all__ = ["CONTROLLERS", "SOLVERS", "BOUND_POLICIES", "ControllerConfig"]

#: Stabilizers selectable by name.
CONTROLLERS = ("tcopc", "tdpa", "none")
#: Damping solvers: ``exact`` (joint solve with the hub's feedthrough) or
#: ``explicit`` (the paper's rule applied to a measured hub output).
SOLVERS = ("exact", "explicit")
#: How damping bounds are applied (see the module docstring).
BOUND_POLICIES = ("carry", "redistribute")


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
    bound_policy : str
        ``"carry"`` or ``"redistribute"`` (see the module docstring).
    weights : ndarray, shape (M,)
        Unbounded distribution weights ``Q⁻¹1/(1ᵀQ⁻¹1)`` (derived).
    bounded_split : BoundedSplit or None
        The ``redistribute`` policy's split (derived; None for ``carry``).
    """

    kind: str
    solver: str
    q: np.ndarray
    xi: float
    alpha_max: np.ndarray
    bound_policy: str = "carry"
    weights: np.ndarray = field(init=False, repr=False)
    bounded_split: BoundedSplit | None = field(init=False, repr=False, compare=False)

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
        if self.bound_policy not in BOUND_POLICIES:
            raise ConfigError("bound_policy", "one of " + ", ".join(BOUND_POLICIES),
                              self.bound_policy)
        object.__setattr__(self, "weights", distribution_weights(self.q))
        split = BoundedSplit(self.q, self.weights, self.alpha_max) \
            if self.bound_policy == "redistribute" else None
        object.__setattr__(self, "bounded_split", split)

    @classmethod
    def build(cls, kind: str, solver: str, q, n_nodes: int, xi: float,
              alpha_max=None, bound_policy: str = "carry") -> ControllerConfig:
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
        return cls(kind, solver, q_matrix, float(xi), bounds, bound_policy)

    @property
    def n_nodes(self) -> int:
        """Number of remote nodes M."""
        return int(self.q.shape[0])

    @property
    def total_damping_max(self) -> float:
        """Largest total damping the policy allows, N·s/m.

        ``carry``: ``min_i α_max,i/w_i`` (the split ``c·w`` fits every bound);
        ``redistribute``: ``Σα_max`` (every link at its bound).
        """
        if self.bounded_split is not None:
            return self.bounded_split.total_max
        return float(np.min(self.alpha_max / self.weights))
