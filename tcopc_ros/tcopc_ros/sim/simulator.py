"""Offline simulator: the whole network stepped in one process with the pure core.

Each step ``n`` (time ``t = n·ΔT``):

1. every remote node reads its forward delay line (the newest message released
   by ``t``), turns it into its follower's command (its port: the received
   velocity for tcopc, tdpa and none; the node ends of the ``tdpn`` and ``wave``
   channels, :mod:`~tcopc_ros.core.ports`), steps its model and sends its
   reply (its force, and for the ported kinds an energy element) into its
   backward line;
2. the hub reads every backward line and runs :meth:`HubCore.step`;
3. the hub's message of each link (:meth:`HubCore.outgoing`) is sent into its
   forward line.

The ROS 2 network runs the same three roles as separate processes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..core.delay import DelayLine
from ..core.device import advance_port, port_truth
from ..core.hub import ImplicitEulerHub
from ..core.hub_core import HubCore
from ..core.ports import PlainPort, node_port
from ..core.remote import RemoteNode
from ..core.sensing import VelocitySensing, noise_sequence
from ..scenario import Scenario
from .device_port import port_run
from .faults import delay_line, line_counts

__all__ = ["SimResult", "simulate", "build_network"]


@dataclass
class SimResult:
    """Trajectories of one offline run (first axis: step)."""

    scenario: Scenario
    time: np.ndarray
    operator_force: np.ndarray          # (N, dof) N
    output: np.ndarray                  # (N, dof) m/s, hub flow y
    hub_position: np.ndarray            # (N, dof) m
    forces_received: np.ndarray         # (N, M, dof) N
    forces_modified: np.ndarray         # (N, M, dof) N
    alpha: np.ndarray                   # (N, M) N*s/m
    energy: np.ndarray                  # (N,) J closed-loop observed energy
    energy_uncontrolled: np.ndarray     # (N,) J
    hub_energy: np.ndarray              # (N,) J
    operator_work: np.ndarray           # (N,) J
    dissipated: np.ndarray              # (N, M) J cumulative
    follower_velocity: np.ndarray       # (N, M, dof) m/s
    follower_position: np.ndarray       # (N, M, dof) m
    braked: np.ndarray                  # (N,) bool
    diverged: bool = False
    stale_dropped: list[int] = field(default_factory=list)
    #: (N, M, dof) N, each node's force as it sent it (before the backward delay); None:
    #: not available (the transparency metrics are then null)
    forces_sent: np.ndarray | None = None
    #: summary keys this result cannot supply, with the reason (e.g. a network
    #: recording has no follower positions); :func:`~.summary.summarize` writes them as null
    unavailable: dict[str, str] = field(default_factory=dict)
    #: (N, M, dof) m/s, the velocity each node's follower was commanded (after the node's
    #: port: the received y, or the tdpn/wave node end's output); None: not available
    node_command: np.ndarray | None = None
    #: injected-fault counts per line (order of ``stale_dropped``): ``{lost_injected,
    #: silenced}`` (see :mod:`.faults`); None: unknown
    fault_counts: dict[str, list[int]] | None = None
    #: (N,) J, the closed-loop energy counted with the simulated hub's own index and true
    #: velocity (``hub.model_error``, velocity sensing); None: equal to ``energy``
    true_energy: np.ndarray | None = None
    #: ``hub.force_max``: steps at which the device's force limit bound (None: no limit)
    saturated_steps: int | None = None
    #: ``controller.tank_capacity``: energy the tank vented, J (None: no tank)
    tank_vented: float | None = None

    @property
    def steps(self) -> int:
        return int(self.time.size)


def hub_sensing(scenario: Scenario) -> VelocitySensing | None:
    """The hub's velocity sensor of a scenario (None: exact)."""
    if not scenario.sensed:
        return None
    return VelocitySensing(noise_sequence(scenario.fault_seed, scenario.steps, scenario.dof,
                                          scenario.velocity_noise),
                           scenario.velocity_resolution)


def build_network(scenario: Scenario) -> tuple[HubCore, list[RemoteNode], list[DelayLine],
                                                list[DelayLine]]:
    """Instantiate the core objects of a scenario: hub, nodes, forward and backward lines."""
    dof = scenario.dof
    device = ImplicitEulerHub(scenario.hub, scenario.dt)
    sensing = hub_sensing(scenario)
    if scenario.device_port is not None:    # the device is outside: the hub believes a model
        interval = max(scenario.dt, scenario.device_port.dt)
        hub = HubCore(ImplicitEulerHub(scenario.hub_believed or scenario.hub, interval),
                      scenario.controller, dof, device_force_max=scenario.device_force_max,
                      device_port=True)
    elif scenario.hub_believed is None:
        hub = HubCore(device, scenario.controller, dof, sensing=sensing,
                      device_force_max=scenario.device_force_max)
    else:       # hub.model_error: the controller solves with the model it believes
        hub = HubCore(ImplicitEulerHub(scenario.hub_believed, scenario.dt), scenario.controller,
                      dof, device=device, device_xi=scenario.device_xi, sensing=sensing,
                      device_force_max=scenario.device_force_max)
    nodes = [RemoteNode(spec.model, scenario.dt, dof) for spec in scenario.nodes]
    # injected faults (nodes[i].faults): the relay's models, seeded as it does (.faults)
    width = hub.message_width
    forward = [delay_line(scenario, i, 0, spec.forward, np.zeros(width))
               for i, spec in enumerate(scenario.nodes)]
    backward = [delay_line(scenario, i, 1, spec.backward, np.zeros(width))
                for i, spec in enumerate(scenario.nodes)]
    return hub, nodes, forward, backward


def build_ports(scenario: Scenario, nodes: list[RemoteNode]) -> list[PlainPort]:
    """The node-side port of every link (:func:`~tcopc_ros.core.ports.node_port`)."""
    return [node_port(scenario.controller, i, scenario.dof, scenario.dt, node.feedthrough)
            for i, node in enumerate(nodes)]


def simulate(scenario: Scenario, progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run a scenario offline.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        Called as ``progress(step, total)`` about every 2 % of the run.

    Returns
    -------
    SimResult
        Trajectories up to the end of the run, or up to the step at which
        divergence was detected (``diverged`` is then True).
    """
    dt, dof = scenario.dt, scenario.dof
    total = scenario.steps
    m = len(scenario.nodes)
    hub, nodes, forward, backward = build_network(scenario)
    ports = build_ports(scenario, nodes)
    plain = not scenario.controller.ported
    f_op = scenario.operator_input.forces(total, dt)
    device = port_run(scenario) if scenario.device_port is not None else None

    rec = {
        "output": np.zeros((total, dof)), "hub_position": np.zeros((total, dof)),
        "forces_received": np.zeros((total, m, dof)), "forces_modified": np.zeros((total, m, dof)),
        "alpha": np.zeros((total, m)), "energy": np.zeros(total),
        "energy_uncontrolled": np.zeros(total), "hub_energy": np.zeros(total),
        "operator_work": np.zeros(total), "dissipated": np.zeros((total, m)),
        "follower_velocity": np.zeros((total, m, dof)),
        "follower_position": np.zeros((total, m, dof)), "braked": np.zeros(total, dtype=bool),
        "forces_sent": np.zeros((total, m, dof)), "node_command": np.zeros((total, m, dof)),
    }
    apart = scenario.true_energy_apart
    if apart:
        rec["true_energy"] = np.zeros(total)
    received = np.zeros((m, hub.message_width))
    op = np.zeros(dof)
    diverged = False
    stride = max(1, total // 50)
    n_done = 0
    for n in range(total):
        t = n * dt
        for i in range(m):
            if plain:
                command = forward[i].receive(t)
                force = nodes[i].step(command)
                backward[i].send(t, force)
            else:
                node = nodes[i]
                free, feedthrough = node.free_force(), node.feedthrough
                command = ports[i].command(forward[i].receive(t).tolist(), free, feedthrough)
                node.step(np.array(command))
                sent = [f + feedthrough * u for f, u in zip(free, command)]
                force = np.array(sent)
                backward[i].send(t, np.array(ports[i].reply(sent, command)))
            rec["forces_sent"][n, i] = force
            rec["node_command"][n, i] = command
            rec["follower_velocity"][n, i] = nodes[i].follower_velocity
            rec["follower_position"][n, i] = nodes[i].follower_position
        for i in range(m):
            received[i] = backward[i].receive(t)
        if device is not None:      # the device port: the device's state in, a force out
            dev_p, dev_s, dev_run = device
            advance_port(dev_p, dev_s, dev_run, n, hub.sample)
            hub.step_sample(received)
            dev_run.commands[n] = hub.state.command
            port_truth(hub.state, hub.work, dev_p, dev_s)
            step = hub.last_step()
        else:
            op[:] = f_op[n]
            step = hub.step(op, received)
        if plain:
            for i in range(m):
                forward[i].send(t, step.output)
        else:
            for i, message in enumerate(hub.outgoing()):
                forward[i].send(t, np.array(message))
        rec["output"][n] = step.output
        rec["hub_position"][n] = hub.position
        rec["forces_received"][n] = step.forces_received
        rec["forces_modified"][n] = step.forces_modified
        rec["alpha"][n] = step.alpha
        rec["energy"][n] = step.energy
        rec["energy_uncontrolled"][n] = step.energy_uncontrolled
        rec["hub_energy"][n] = step.hub_energy
        rec["operator_work"][n] = step.operator_work
        rec["dissipated"][n] = step.dissipated
        rec["braked"][n] = step.braked
        if apart:
            rec["true_energy"][n] = hub.true_energy
        n_done = n + 1
        speed = math.sqrt(float(step.output @ step.output))
        if not math.isfinite(speed) or speed > scenario.speed_limit or not math.isfinite(
                step.energy) or not math.isfinite(step.hub_energy):
            diverged = True
            break
        if progress is not None and n % stride == 0:
            progress(n, total)
    if progress is not None:
        progress(n_done, total)
    trimmed = {k: v[:n_done] for k, v in rec.items()}
    op_force = np.repeat(f_op[:n_done, None], dof, axis=1)
    return SimResult(scenario=scenario, time=np.arange(n_done) * dt, operator_force=op_force,
                     diverged=diverged, stale_dropped=[b.stale_dropped for b in forward + backward],
                     fault_counts=line_counts(forward + backward),
                     saturated_steps=hub.saturated_steps if scenario.saturating else None,
                     tank_vented=hub.tank_vented if scenario.controller.tanked else None,
                     **trimmed)
