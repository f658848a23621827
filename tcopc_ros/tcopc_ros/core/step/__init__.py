"""One hub step, written once: typed records, the controllers' solves and the step's stages.

- :mod:`.records` — :class:`HubParams`, :class:`HubState`, :class:`StepWork` (named tuples:
  fields by name) and :func:`hub_params`, the one place that builds the parameters;
- :mod:`.solve` — each controller kind's damping, output and hold;
- :mod:`.stages` — :func:`hub_step`, the step's stages in order;
- :mod:`.compiled` — the same functions compiled by numba, cached on disk (the only module
  of the core that imports numba; import it only where the compiled step is wanted).
"""

from .records import HubParams, HubState, StepWork, hub_params, new_state, new_work
from .stages import hub_step, stored_energy, true_energy

__all__ = ["HubParams", "HubState", "StepWork", "hub_params", "new_state", "new_work",
           "hub_step", "stored_energy", "true_energy"]
