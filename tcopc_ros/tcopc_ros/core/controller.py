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

The baselines of docs/method.md §6:

- ``tdpa`` with ``hub_index = "share"``: the one-port TDPA whose link observers
  are credited the hub's ``ξ·yᵀy`` split by the TCoPC weights ``w``;
- ``tdpn``: the two-port TDPA per link ("time delay power network"): energy
  messages across each channel, an admittance-type controller at the hub and an
  impedance-type one at the node (:mod:`tcopc_ros.core.ports`);
- ``wave``: wave variables with a wave impedance ``b_i`` per link and
  energy-limited wave reconstruction at both receivers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .weights import BoundedSplit, distribution_weights, validate_q

__all__ = ["CONTROLLERS", "PORTED_KINDS", "HUB_INDEX_MODES", "SOLVERS", "BOUND_POLICIES",
           "ControllerConfig"]

#: Stabilizers selectable by name.
CONTROLLERS = ("tcopc", "tdpa", "tdpn", "wave", "none")
#: Kinds whose links carry an energy element next to the signal (one more value per
#: message; docs/contract.md): the hub and node ports of :mod:`tcopc_ros.core.ports`.
PORTED_KINDS = ("tdpn", "wave")
#: What the ``tdpa`` observers are credited of the hub's own dissipation ``ξ·yᵀy``:
#: ``none`` (today's TDPA) or ``share`` (split by the TCoPC weights ``w``).
HUB_INDEX_MODES = ("none", "share")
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
    hub_index : str
        ``tdpa`` only: ``"none"`` or ``"share"`` (:data:`HUB_INDEX_MODES`).
    wave_impedance : ndarray, shape (M,)
        ``wave`` only: wave impedance ``b_i`` per link, N·s/m (> 0).
    tdpn_reserve : float
        ``tdpn`` only: energy each end of a channel may spend before any has arrived, J
        (≥ 0, default 0.01 J; docs/method.md §6: with none, a channel from rest to a
        node with feedthrough never starts).
    energy_reserve : float
        ``tcopc`` with the exact solver: energy the observer keeps in reserve, J (0: none;
        docs/method.md §7.1): damping ahead of a deficit that aims the observed energy at
        ``energy_reserve``, so that a sudden deficit is first paid from what is there.
    reserve_power : float
        The largest rate at which the reserve is rebuilt, W (> 0).
    force_max : ndarray, shape (M,)
        Largest damping force ``|α_i·y|`` the controller may add on each link, N
        (``inf``: unlimited; docs/method.md §7). With the exact solver and the ``carry``
        policy, for ``tcopc``, ``tdpa`` and ``tdpn`` (``none`` adds no force; ``wave``'s
        ``b·y`` is its transform, not a controller's force).
    model_error_bound : float
        ``hub.model_error_bound`` ε in [0, 1): the hub's mass, damping and stiffness are
        known to ε (relative). tcopc's exact solve then keeps the energy ≥ 0 for every hub
        within it (:attr:`robust`; docs/method.md §7.2); ``xi`` already is the believed
        damping / (1 + ε).
    tank_capacity : float
        The energy tank's capacity ``E_max``, J (``inf``: no tank; docs/method.md §7.4):
        ``tcopc``'s observed energy, and each ``tdpa`` link's (capacity ``w_i·E_max``), is
        kept at most ``E_max`` after every step; the surplus above it is vented
        (:attr:`~tcopc_ros.core.hub_core.HubCore.tank_vented`). So from any step on the
        network generates at most ``E_max`` before the controller acts.
    """

    kind: str
    solver: str
    q: np.ndarray
    xi: float
    alpha_max: np.ndarray
    bound_policy: str = "carry"
    weights: np.ndarray = field(init=False, repr=False)
    bounded_split: BoundedSplit | None = field(init=False, repr=False, compare=False)
    hub_index: str = "none"
    wave_impedance: np.ndarray | None = None
    tdpn_reserve: float = 0.01
    force_max: np.ndarray | None = None
    energy_reserve: float = 0.0
    reserve_power: float = 1.0
    model_error_bound: float = 0.0
    tank_capacity: float = math.inf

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
        if self.hub_index not in HUB_INDEX_MODES:
            raise ConfigError("hub_index", "one of " + ", ".join(HUB_INDEX_MODES), self.hub_index)
        if self.hub_index != "none" and self.kind != "tdpa":
            raise ConfigError("hub_index", "'none' unless kind is tdpa", self.hub_index)
        if not (math.isfinite(self.tdpn_reserve) and self.tdpn_reserve >= 0.0):
            raise ConfigError("tdpn_reserve", "a finite energy >= 0 J", self.tdpn_reserve)
        m = self.q.shape[0]
        if self.wave_impedance is None:
            object.__setattr__(self, "wave_impedance", np.full(m, 10.0))
        b = self.wave_impedance
        if b.shape != (m,) or np.any(~(b > 0.0)) or np.any(~np.isfinite(b)):
            raise ConfigError("wave_impedance", f"{m} finite impedances > 0 N*s/m", b.tolist())
        if self.force_max is None:
            object.__setattr__(self, "force_max", np.full(m, math.inf))
        self._check_force_max()
        self._check_reserve()
        self._check_tank()
        bound = self.model_error_bound
        if not (math.isfinite(bound) and 0.0 <= bound < 1.0):
            raise ConfigError("model_error_bound", "a relative error >= 0 and < 1", bound)
        object.__setattr__(self, "weights", distribution_weights(self.q))
        split = BoundedSplit(self.q, self.weights, self.alpha_max) \
            if self.bound_policy == "redistribute" else None
        object.__setattr__(self, "bounded_split", split)

    def _check_force_max(self) -> None:
        """``force_max``: M limits > 0 N (``inf``), finite only where they are honoured."""
        f = self.force_max
        m = self.q.shape[0]
        if f.shape != (m,) or np.any(~(f > 0.0)):
            raise ConfigError("force_max", f"{m} force limits > 0 N (or inf)", f.tolist())
        if not np.any(np.isfinite(f)):
            return
        if self.kind == "wave":
            raise ConfigError("force_max", "no limit with kind wave (b*y is the wave transform, "
                              "not a controller's force)", f.tolist())
        if self.solver != "exact":
            raise ConfigError("force_max", "no limit unless solver is exact", f.tolist())
        if self.bound_policy != "carry":
            raise ConfigError("force_max", "no limit unless bound_policy is carry", f.tolist())

    def _check_reserve(self) -> None:
        """``energy_reserve`` ≥ 0 J (only for tcopc/exact), ``reserve_power`` > 0 W."""
        reserve, power = self.energy_reserve, self.reserve_power
        if not (math.isfinite(reserve) and reserve >= 0.0):
            raise ConfigError("energy_reserve", "a finite energy >= 0 J", reserve)
        if not (math.isfinite(power) and power > 0.0):
            raise ConfigError("reserve_power", "a finite power > 0 W", power)
        if reserve > 0.0 and (self.kind != "tcopc" or self.solver != "exact"):
            raise ConfigError("energy_reserve", "0 unless kind is tcopc with solver exact",
                              reserve)

    def _check_tank(self) -> None:
        """``tank_capacity`` > 0 J (``inf``), finite only for tcopc/tdpa, ≥ the reserve."""
        cap = self.tank_capacity
        if not cap > 0.0:
            raise ConfigError("tank_capacity", "an energy > 0 J (or inf)", cap)
        if not math.isfinite(cap):
            return
        if self.kind not in ("tcopc", "tdpa"):
            raise ConfigError("tank_capacity", "inf unless kind is tcopc or tdpa (the observers "
                              "the tank bounds)", cap)
        if self.energy_reserve > cap:
            raise ConfigError("energy_reserve", f"at most tank_capacity = {cap:g} J",
                              self.energy_reserve)

    @property
    def tanked(self) -> bool:
        """Whether the observers' energy is kept in a tank of finite capacity."""
        return math.isfinite(self.tank_capacity)

    @property
    def robust(self) -> bool:
        """Whether the exact solve is made robust to the hub model's error (tcopc with the
        exact solver and ``model_error_bound`` > 0: :mod:`tcopc_ros.core.robust`)."""
        return self.model_error_bound > 0.0 and self.kind == "tcopc" and self.solver == "exact"

    @property
    def force_limited(self) -> bool:
        """Whether some link's damping force is limited (``force_max`` finite)."""
        return bool(np.any(np.isfinite(self.force_max)))

    @classmethod
    def build(cls, kind: str, solver: str, q, n_nodes: int, xi: float,
              alpha_max=None, bound_policy: str = "carry", hub_index: str = "none",
              wave_impedance=None, tdpn_reserve=0.01, force_max=None, energy_reserve=0.0,
              reserve_power=1.0, model_error_bound=0.0,
              tank_capacity=math.inf) -> ControllerConfig:
        """Validate raw values (lists, numbers) and build the configuration."""
        q_matrix = validate_q(q, n_nodes)
        bounds = _per_link(alpha_max, n_nodes, "alpha_max", math.inf)
        impedance = _per_link(wave_impedance, n_nodes, "wave_impedance", 10.0)
        reserve = _number(tdpn_reserve, "tdpn_reserve", "a finite energy >= 0 J")
        limits = _per_link(force_max, n_nodes, "force_max", math.inf)
        energy = _number(energy_reserve, "energy_reserve", "a finite energy >= 0 J")
        power = _number(reserve_power, "reserve_power", "a finite power > 0 W")
        bound = _number(model_error_bound, "model_error_bound", "a relative error >= 0 and < 1")
        tank = _number(tank_capacity, "tank_capacity", "an energy > 0 J (or inf)")
        return cls(kind, solver, q_matrix, float(xi), bounds, bound_policy, str(hub_index),
                   impedance, reserve, limits, energy, power, bound, tank)

    @property
    def ported(self) -> bool:
        """Whether the links carry an energy element (``tdpn``, ``wave``)."""
        return self.kind in PORTED_KINDS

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


def _per_link(value, n_nodes: int, name: str, default: float) -> np.ndarray:
    """A number or one number per link as a float array (``default`` when None)."""
    if value is None:
        return np.full(n_nodes, default)
    try:
        return np.broadcast_to(np.asarray(value, dtype=float), (n_nodes,)).copy()
    except (TypeError, ValueError):
        raise ConfigError(name, f"a number or {n_nodes} numbers", value) from None


def _number(value, name: str, expected: str) -> float:
    """``value`` as a float, or a ConfigError naming ``name``."""
    if isinstance(value, bool):
        raise ConfigError(name, expected, value)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(name, expected, value) from None
