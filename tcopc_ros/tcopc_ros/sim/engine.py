"""Simulation engines: ``compiled`` (the default) and ``reference`` (object by object).

- ``compiled`` — :mod:`tcopc_ros.sim.kernel`: the whole run in one numba-compiled
  loop (nodes, delay lines, hub, observer, controller, metrics), the damping solves
  being core's own functions compiled. A 20 s run at 1 ms takes milliseconds.
- ``reference`` — :func:`~tcopc_ros.sim.simulator.simulate`: the core objects
  (:class:`~tcopc_ros.core.hub_core.HubCore`, :class:`~tcopc_ros.core.remote.RemoteNode`,
  :class:`~tcopc_ros.core.delay.DelayLine`) stepped sample by sample in Python, the
  readable and independent check of the compiled one.

The two agree to round-off (the parity tests check ``1e-9`` of each signal's
scale; on the paper's scenarios they agree to the bit).
"""

from __future__ import annotations

from collections.abc import Callable

from ..scenario import Scenario
from .blas import single_threaded_blas
from .simulator import SimResult, simulate

__all__ = ["ENGINES", "run", "single_threaded_blas"]

#: Engine names accepted by :func:`run` (and ``tcopc_sim --engine``).
ENGINES = ("compiled", "reference")

def run(scenario: Scenario, engine: str = "compiled",
        progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the named engine (``"compiled"`` or ``"reference"``)."""
    if engine == "compiled":
        from .kernel import simulate_compiled

        return simulate_compiled(scenario, progress)
    if engine == "reference":
        with single_threaded_blas():
            return simulate(scenario, progress)
    raise ValueError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
