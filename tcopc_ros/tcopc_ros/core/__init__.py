"""The pure TCoPC core: no rclpy, time passed in explicitly.

- :mod:`.damping` — closed-form damping solves (scalars);
- :mod:`.weights` — Q validation and distribution weights;
- :mod:`.controller` — controller configuration;
- :mod:`.hub` / :mod:`.hub_core` — hub model, discretization and one hub step;
- :mod:`.remote` — remote node (follower + environment impedance);
- :mod:`.delay` — delay profiles and delay lines;
- :mod:`.inputs` — operator inputs.
"""

from .controller import CONTROLLERS, SOLVERS, ControllerConfig
from .delay import ConstantDelay, DelayLine, SinusoidDelay, TraceDelay
from .hub import HubModel, ImplicitEulerHub, output_feedback_passivity_index
from .hub_core import HubCore, HubStep
from .remote import RemoteNode, RemoteNodeModel

__all__ = ["CONTROLLERS", "SOLVERS", "ControllerConfig", "ConstantDelay", "DelayLine",
           "SinusoidDelay", "TraceDelay", "HubModel", "ImplicitEulerHub",
           "output_feedback_passivity_index", "HubCore", "HubStep", "RemoteNode", "RemoteNodeModel"]
