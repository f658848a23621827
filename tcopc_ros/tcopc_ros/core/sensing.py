"""Velocity sensing of the hub (``hub.velocity_noise``, ``hub.velocity_resolution``).

A device measures its velocity with noise and to a resolution: the controller solves with,
and the nodes receive, the measured velocity ``ŷ = q·⌊(y + n)/q + ½⌋`` of the true ``y``
(``q`` the resolution, 0: none; ``n`` white Gaussian noise of the given standard deviation,
drawn once per run from the scenario's ``fault_seed``, so that every engine sees the same
sequence). Position is measured exactly. No rclpy, no time source: the step index is passed.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["VelocitySensing", "noise_sequence", "measure"]

#: The sub-stream of the scenario's seed the velocity noise is drawn from.
NOISE_STREAM = 0x5E45


def noise_sequence(seed: int, steps: int, dof: int, std: float) -> np.ndarray:
    """The velocity noise of every step, (steps, dof), m/s (zeros when ``std`` is 0)."""
    if std <= 0.0:
        return np.zeros((steps, dof))
    rng = np.random.default_rng([int(seed), NOISE_STREAM])
    return rng.normal(0.0, std, (steps, dof))


def measure(value: float, noise: float, resolution: float) -> float:
    """One measured component: ``value + noise`` rounded to ``resolution`` (0: not), m/s."""
    z = value + noise
    if resolution > 0.0:
        return resolution * math.floor(z / resolution + 0.5)
    return z


class VelocitySensing:
    """The hub's velocity sensor over a run.

    Parameters
    ----------
    noise : ndarray, shape (N, dof)
        Noise added to step ``n``'s measurement, m/s (:func:`noise_sequence`).
    resolution : float
        Quantization step, m/s (0: none).
    """

    def __init__(self, noise: np.ndarray, resolution: float) -> None:
        self.noise = np.asarray(noise, dtype=float)
        self.resolution = float(resolution)

    def measured(self, velocity: list[float], step: int) -> list[float]:
        """The measurement of step ``step`` of the true ``velocity``, m/s."""
        row = self.noise[step] if step < self.noise.shape[0] else np.zeros(len(velocity))
        return [measure(v, float(n), self.resolution) for v, n in zip(velocity, row)]
