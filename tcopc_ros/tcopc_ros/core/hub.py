"""The hub (local device) model and its passivity-consistent discretization.

The hub is a mass–spring–damper admittance ``Y(s) = s/(m s² + b s + k)``:
total force in (N), velocity out (m/s). It is discretized with implicit
(backward) Euler,

    m (v⁺ − v)/ΔT = F_total − b v⁺ − k x⁺,   x⁺ = x + ΔT v⁺,

and the exchanged flow is ``y = v⁺``. With ``H = ½ m vᵀv + ½ k xᵀx`` this gives
``H⁺ − H ≤ ΔT (F_totalᵀ y − b yᵀy)``: the *discrete* hub is output strictly
passive with index ``b``, so the observer's accounting is an upper bound of
the hub's real energy change (see docs/method.md). The output has
feedthrough: ``y = p + d·F_total`` with ``d = 1/(m/ΔT + b + kΔT)`` and the
prediction ``p = d (m v/ΔT − k x)`` known before the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from .model_cache import cached
from .tf_parse import parse_tf, tf_coefficients

if TYPE_CHECKING:  # python-control is imported where it is used (start-up time)
    import control as ct

__all__ = ["HubModel", "ImplicitEulerHub", "output_feedback_passivity_index"]

#: Smallest hub mass (kg), and largest mass, damping (N*s/m) or stiffness (N/m).
MIN_MASS = 1e-12
MAX_PARAMETER = 1e12


@dataclass(frozen=True)
class HubModel:
    """Continuous mass–spring–damper hub.

    Attributes
    ----------
    mass : float
        m in kg (> 0).
    damping : float
        b in N·s/m (>= 0).
    stiffness : float
        k in N/m (>= 0).
    """

    mass: float
    damping: float
    stiffness: float

    def __post_init__(self) -> None:
        for name, value, lower_ok in (("mass", self.mass, False), ("damping", self.damping, True),
                                      ("stiffness", self.stiffness, True)):
            # Bounded so that the discretization and the energies stay well inside float64.
            lower = 0.0 if lower_ok else MIN_MASS
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
                lower <= value <= MAX_PARAMETER
            if not ok:
                bound = f">= 0 and <= {MAX_PARAMETER:g}" if lower_ok else \
                    f"between {MIN_MASS:g} and {MAX_PARAMETER:g}"
                raise ConfigError(f"hub.{name}", f"a number {bound}", value)

    @classmethod
    def from_text(cls, text: str, field: str = "hub.model") -> HubModel:
        """Build the model from admittance text such as ``"s/(0.5*s^2+15*s+1)"``.

        Accepted shapes: ``s/(m s² + b s + k)`` and ``1/(m s + b)`` (``k = 0``),
        with any common scale factor.

        Raises
        ------
        ConfigError
            If the text does not describe a mass–spring–damper admittance.
        """
        m, b, k = cached("hub-model", [text], lambda: _parse_admittance(text, field))
        return cls(float(m), float(b), float(k))

    def admittance(self) -> ct.TransferFunction:
        """The continuous admittance ``s/(m s² + b s + k)`` as a python-control object."""
        import control as ct

        return ct.tf([1.0, 0.0], [self.mass, self.damping, self.stiffness])


def _parse_admittance(text: str, field: str) -> list[float]:
    """``[m, b, k]`` of an admittance text (python-control; see :meth:`HubModel.from_text`)."""
    import control as ct

    sys = parse_tf(text, field)
    sys = ct.minreal(sys, verbose=False) if np.size(sys.num[0][0]) > 1 else sys
    num, den = tf_coefficients(sys)
    expected = "a mass-spring-damper admittance s/(m*s^2+b*s+k) or 1/(m*s+b)"
    if num.size == 2 and abs(num[1]) <= 1e-12 * abs(num[0]) and den.size == 3:
        gain = num[0]
        m, b, k = den / gain
    elif num.size == 1 and den.size == 2:
        gain = num[0]
        m, b = den / gain
        k = 0.0
    else:
        raise ConfigError(field, expected, text)
    if not (m > 0 and b >= 0 and k >= 0):
        raise ConfigError(field, expected + " with m > 0, b >= 0, k >= 0", text)
    return [float(m), float(b), float(k)]


def output_feedback_passivity_index(model: HubModel) -> float:
    """Output-strict passivity index ξ of the hub admittance, computed by python-control.

    ``min_ω Re{1/Y(jω)}``; equal to the damping ``b`` for a mass–spring–damper.
    Falls back to the closed form ``b`` when python-control's LMI solver
    (cvxopt) is unavailable.

    Returns
    -------
    float
        ξ in N·s/m.
    """
    return float(cached("hub-xi", [model.mass, model.damping, model.stiffness],
                        lambda: _passivity_index(model)))


def _passivity_index(model: HubModel) -> float:
    import control as ct

    try:
        value = float(ct.get_output_fb_index(model.admittance()))
    except (ImportError, ModuleNotFoundError, ValueError, ZeroDivisionError):
        return model.damping
    # The LMI solution is accurate to solver tolerance; the discretization's
    # exact index is b, which is the safe value to use when the two agree.
    if abs(value - model.damping) <= 1e-6 * max(1.0, model.damping):
        return model.damping
    return min(value, model.damping)


class ImplicitEulerHub:
    """Implicit-Euler discretization of :class:`HubModel` with feedthrough output.

    Parameters
    ----------
    model : HubModel
        The continuous hub.
    dt : float
        Sampling period ΔT in s.
    """

    def __init__(self, model: HubModel, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise ConfigError("dt", "a sampling period > 0 s", dt)
        self.model = model
        self.dt = float(dt)
        #: Feedthrough d = ∂y/∂F_total in m/(N·s).
        self.feedthrough = 1.0 / (model.mass / dt + model.damping + model.stiffness * dt)

    def prediction(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Free response ``p = d (m v/ΔT − k x)`` of the next output, m/s."""
        m = self.model
        return self.feedthrough * (m.mass * velocity / self.dt - m.stiffness * position)

    def advance(self, position: np.ndarray, output: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New ``(position, velocity)`` once the step's output ``y = v⁺`` is known."""
        return position + self.dt * output, output

    def energy(self, position: np.ndarray, velocity: np.ndarray) -> float:
        """Stored energy ``½ m vᵀv + ½ k xᵀx`` in J."""
        m = self.model
        return (0.5 * m.mass * float(velocity @ velocity)
                + 0.5 * m.stiffness * float(position @ position))
