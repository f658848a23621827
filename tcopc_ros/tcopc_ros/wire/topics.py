"""Topic names, message layouts and QoS settings of the node network (no rclpy import).

Every topic name here is *relative*: it resolves under the namespace the nodes
are started in (``--ros-args -r __ns:=/tcopc``, the runners' default), so one
remapping moves the whole network. ``/diagnostics`` is absolute on purpose:
it is where ROS 2 tools look for diagnostics.

Data flow for link ``<name>`` (see docs/ros.md)::

    hub_node --link/<name>/cmd_out--> delay_relay --link/<name>/cmd_in--> remote_node
    hub_node <--link/<name>/force_in-- delay_relay <--link/<name>/force_out-- remote_node

With command fan-out (:func:`command_fanout_possible`: the hub sends the same ``y`` on every
link) the hub publishes ``y`` once on ``hub/cmd_out`` instead of ``link/<name>/cmd_out``, and
the relay fans it out to every ``link/<name>/cmd_in``; the node-facing topics are the same.

Velocity and force messages are ``std_msgs/msg/Float64MultiArray`` with one
element per DOF and an empty layout. The analysis streams (``hub/state``,
``relay/log``) are ``Float64MultiArray`` too, with the fixed layouts below;
``run/info`` (``std_msgs/msg/String``, JSON, transient local) describes the run
so a recording is self-describing.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "DEFAULT_NAMESPACE", "DIAGNOSTICS", "RUN_INFO", "READY", "HUB_STATE", "RELAY_LOG",
    "OPERATOR_FORCE", "HUB_CMD", "FANOUT_CONTROLLERS", "command_fanout_possible",
    "cmd_out", "cmd_in", "force_out", "force_in", "link_topics", "network_topics",
    "state_fields", "state_size", "state_slices", "decode_state", "RELAY_LOG_FIELDS",
    "RELAY_FORWARD", "RELAY_BACKWARD", "RELAY_STATUS", "QosSpec", "QOS",
    "FLOAT64_MULTI_ARRAY", "STRING", "DIAGNOSTIC_ARRAY", "STATUS_CODES",
    "RELAY_INFO", "RELAY_STATUS_FAULT", "RELAY_STATUS_ALL", "relay_log_fields",
    "STATE_BATCH_PERIOD", "state_batch_rows", "FINAL_HUB_STATUSES", "follower_state",
    "follower_state_fields", "FOLLOWER_STATE_PERIOD", "port_state", "port_state_fields",
    "PORT_FIELDS",
]

DEFAULT_NAMESPACE = "/tcopc"

#: ROS type names (as rosbags and ``ros2 topic`` spell them).
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

DIAGNOSTICS = "/diagnostics"
RUN_INFO = "run/info"
READY = "run/ready"
HUB_STATE = "hub/state"
RELAY_LOG = "relay/log"
OPERATOR_FORCE = "hub/operator_force"
#: Relay → recorder: JSON (``std_msgs/msg/String``, transient local, "latched" QoS) with
#: the relay's delay profiles, injected faults and seed, published once at start-up (again
#: by a restarted relay), so a recording says which faults were injected.
RELAY_INFO = "relay/info"


#: Hub → relay with command fan-out: the one ``y`` of a step for every link (the relay
#: schedules it on every link with the link's forward delay and publishes it on
#: ``link/<name>/cmd_in``).
HUB_CMD = "hub/cmd_out"
#: Controller kinds whose hub sends the *same* message to every link (``y``, one value per
#: DOF): only these may use command fan-out. A kind whose messages differ per link (e.g. one
#: carrying a per-link energy or wave variable) is not listed and keeps one ``cmd_out`` per
#: link.
FANOUT_CONTROLLERS = ("tcopc", "tdpa", "none")


def command_fanout_possible(controller: str) -> bool:
    """Whether the hub's command is the same for every link under ``controller``, so it can be
    published once on :data:`HUB_CMD` and fanned out by the relay."""
    return controller in FANOUT_CONTROLLERS


def cmd_out(name: str) -> str:
    """Hub → relay: velocity command for node ``name`` as sent by the hub."""
    return f"link/{name}/cmd_out"


def cmd_in(name: str) -> str:
    """Relay → node: the same command after the forward delay."""
    return f"link/{name}/cmd_in"


def force_out(name: str) -> str:
    """Node → relay: the node's force as sent."""
    return f"link/{name}/force_out"


def force_in(name: str) -> str:
    """Relay → hub: the same force after the backward delay."""
    return f"link/{name}/force_in"


def follower_state(name: str) -> str:
    """Node → recorder: the follower's velocity and position after every command (batched)."""
    return f"link/{name}/follower_state"


def port_state(name: str) -> str:
    """Node → recorder: what the node's port did with every command (batched, see
    :func:`port_state_fields`): the data of the channel-energy statement at the node."""
    return f"link/{name}/port_state"


def link_topics(name: str) -> list[str]:
    return [cmd_out(name), cmd_in(name), force_out(name), force_in(name)]


#: A remote node publishes its ``follower_state`` rows this often, s.
FOLLOWER_STATE_PERIOD = 0.05


def follower_state_fields(dof: int) -> tuple[str, ...]:
    """Columns of a ``link/<n>/follower_state`` row: when the command was sent (its source
    timestamp, s since the epoch), then the follower's velocity (m/s) and position (m) per
    DOF after the node handled it. Optional: a follower we did not write need not publish
    it (the analysis then reports no synchronization error for that link)."""
    return ("t_command", *(f"velocity_{k}" for k in range(dof)),
            *(f"position_{k}" for k in range(dof)))


def port_state_fields(dof: int) -> tuple[str, ...]:
    """Columns of a ``link/<n>/port_state`` row, one row per command the node handled.

    ``t_command`` (the command's source timestamp, s since the epoch), ``command_k`` (the
    velocity the follower was commanded after the node's port, m/s: the received ``y``, or
    ``λ·y`` for ``tdpn``, or the wave equations' velocity for ``wave``), ``force_k`` (the
    node's force at that command, N), ``energy_received`` (the energy element of the
    command message, J; NaN for the kinds without one) and ``energy_sent`` (the energy
    element of the reply, J; NaN without one). Optional for followers we did not write: the
    analysis then reports no channel energy for the link. Published every
    :data:`FOLLOWER_STATE_PERIOD`.
    """
    return ("t_command", *(f"command_{k}" for k in range(dof)),
            *(f"force_{k}" for k in range(dof)), "energy_received", "energy_sent")


def network_topics(names: list[str], links: bool = True,
                   fanout: bool = False) -> list[tuple[str, str]]:
    """(topic, type) of everything a run publishes, in recording order (``fanout``: the hub's
    commands on :data:`HUB_CMD` instead of every link's ``cmd_out``)."""
    topics = [(RUN_INFO, STRING), (HUB_STATE, FLOAT64_MULTI_ARRAY),
              (RELAY_LOG, FLOAT64_MULTI_ARRAY), (DIAGNOSTICS, DIAGNOSTIC_ARRAY)]
    topics += [(follower_state(name), FLOAT64_MULTI_ARRAY) for name in names]
    topics += [(port_state(name), FLOAT64_MULTI_ARRAY) for name in names]
    if links:
        if fanout:
            topics.append((HUB_CMD, FLOAT64_MULTI_ARRAY))
        for name in names:
            topics += [(t, FLOAT64_MULTI_ARRAY) for t in link_topics(name)
                       if not (fanout and t == cmd_out(name))]
    return topics


# ----------------------------------------------------------------- hub/state
#: ``hub/state`` fields of the kinds with an energy element (``tdpn``, ``wave``), appended
#: after the common ones: per link the signal values of the message the hub held this step
#: (``port_held``, M·dof: tdpn, the force; wave, the returned wave before the hub's
#: reconstruction), its energy element (``port_received``: tdpn, the node port's input
#: energy; wave, the wave energy the node sent; J) and the energy element of the message the
#: hub sent (``port_sent``: tdpn, the hub port's input energy; wave, the wave energy the hub
#: sent; J). ``port_held`` and ``port_received`` are the whole held message: the hub's step
#: can be replayed from them.
PORT_FIELDS = ("port_held", "port_received", "port_sent")


def state_fields(m: int, dof: int, ports: bool = False) -> list[tuple[str, int]]:
    """Fields of one ``hub/state`` message, in order, with their sizes.

    Arrays indexed by node are node-major: ``forces_received[i*dof + k]``. ``ports``: the
    run's controller has an energy element (``tdpn``, ``wave``): :data:`PORT_FIELDS` follow.
    """
    port = [("port_held", m * dof), ("port_received", m), ("port_sent", m)] if ports else []
    return [*_common_state_fields(m, dof), *port]


def _common_state_fields(m: int, dof: int) -> list[tuple[str, int]]:
    return [
        ("step", 1),                 # n, the hub's discrete time index
        ("time", 1),                 # n*dt, s (the hub's own time base)
        ("wall_time", 1),            # monotonic s since run start when the step ran
        ("operator_force", dof),     # N
        ("output", dof),             # y sent to every node, m/s
        ("position", dof),           # hub position after the step, m
        ("forces_received", m * dof),  # N, as used (held when no new sample)
        ("forces_modified", m * dof),  # N, u_i + alpha_i*y
        ("alpha", m),                # N*s/m (inf while braked)
        ("energy", 1),               # closed-loop observed energy, J (>= 0 under TCoPC)
        ("energy_uncontrolled", 1),  # J
        ("hub_energy", 1),           # J
        ("operator_work", 1),        # J
        ("dissipated", m),           # cumulative J per link
        ("braked", 1),               # 1.0 if the controller held the hub
        ("fresh", m),                # 1.0 if a new valid sample of link i arrived for this step
        ("rejected", m),             # cumulative rejected (bad) messages per link
        ("foreign", m),              # cumulative samples dropped: from an unexpected publisher
        ("intruders", m),            # unexpected publishers seen so far on the link's topics
        ("diverged", 1),             # 1.0 on the step divergence was detected
    ]


#: A ``hub/state`` message carries the steps of about this many seconds as rows
#: (``layout.dim`` = rows × fields, like ``relay/log``): one message per 10 ms instead of
#: one per step saves a publish and a delivery per step. One-row messages without a layout
#: (older recordings) are valid too.
STATE_BATCH_PERIOD = 0.01


def state_batch_rows(rate: float, period: float = STATE_BATCH_PERIOD) -> int:
    """Steps per ``hub/state`` message at ``rate`` Hz (at least 1)."""
    return max(1, int(round(rate * period)))


def state_size(m: int, dof: int, ports: bool = False) -> int:
    return sum(size for _, size in state_fields(m, dof, ports))


def state_slices(m: int, dof: int, ports: bool = False) -> dict[str, slice]:
    out, offset = {}, 0
    for name, size in state_fields(m, dof, ports):
        out[name] = slice(offset, offset + size)
        offset += size
    return out


def decode_state(data, m: int, dof: int, fields: list | None = None) -> dict:
    """Split one flat ``hub/state`` row (or an (N, size) stack of rows) into named fields.

    ``fields``: the run's own layout (``run/info``'s ``state_fields``, pairs of name and
    size), for recordings made with another version of the layout; default: this one.
    """
    import numpy as np

    arr = np.asarray(data, dtype=float)
    if fields is None:
        slices = state_slices(m, dof)
    else:
        slices, offset = {}, 0
        for name, size in fields:
            slices[str(name)] = slice(offset, offset + int(size))
            offset += int(size)
    return {name: arr[..., sl] for name, sl in slices.items()}


# ----------------------------------------------------------------- relay/log
#: The first columns of a ``relay/log`` row (then the sample's values, see
#: :func:`relay_log_fields`); a message holds rows × columns values, row-major
#: (``layout.dim[0]`` = rows, ``dim[1]`` = fields).
RELAY_LOG_FIELDS = (
    "link",            # index of the link in the run's node list
    "direction",       # 0 forward (hub→node, velocity), 1 backward (node→hub, force)
    "seq",             # arrival counter of this link+direction at the relay (0, 1, ...)
    "t_send",          # s since run start: the sample's source (publication) timestamp
    "target_delay",    # profile.delay(t_send) + injected fault delay (jitter, spike), s
    "t_release",       # actual release (publish) time, s since run start (NaN: never released)
    "status",          # RELAY_STATUS: 1 forwarded, 0 dropped as stale; RELAY_STATUS_FAULT:
                       # 2 lost (injected loss), 3 lost (injected silence window)
)


def relay_log_fields(dof: int) -> tuple[str, ...]:
    """All columns of a ``relay/log`` row: :data:`RELAY_LOG_FIELDS`, then the sample's values.

    ``value_0 … value_{dof-1}`` are the velocity (forward, m/s) or force (backward, N) the
    relay received, so a recording without the link topics still holds every sample
    (NaN where the relay could not decode one). Recordings made before the values were
    added have the first seven columns only; ``run/info`` lists the columns of its run.
    """
    return RELAY_LOG_FIELDS + tuple(f"value_{k}" for k in range(dof))


RELAY_FORWARD = 0
RELAY_BACKWARD = 1
RELAY_STATUS = {"stale": 0.0, "forwarded": 1.0}
#: Status of samples dropped by an injected fault (core/faults.py), logged when the relay
#: receives them with ``t_release`` NaN: "lost" by the loss model (Bernoulli or
#: Gilbert-Elliott), "silenced" by a silence window (the link was down).
RELAY_STATUS_FAULT = {"lost": 2.0, "silenced": 3.0}
RELAY_STATUS_ALL = {**RELAY_STATUS, **RELAY_STATUS_FAULT}

#: The hub's final statuses (its diagnostics' ``status`` value, its summary's ``status``):
#: the run is over.
FINAL_HUB_STATUSES = ("completed", "diverged", "stopped", "intrusion")

#: Diagnostic levels (diagnostic_msgs/DiagnosticStatus): OK, WARN, ERROR, STALE.
STATUS_CODES = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}


# ----------------------------------------------------------------------- QoS
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile described without rclpy (converted by tcopc_ros.ros.qos)."""

    reliability: str   # "reliable" | "best_effort"
    durability: str    # "volatile" | "transient_local"
    depth: int         # KEEP_LAST depth
    why: str


QOS = {
    # Control streams (cmd/force), as our nodes publish them: reliable, so that any subscriber
    # matches (a subscriber with ROS 2's default QoS is reliable and would not match a
    # best-effort writer); the history only serves reliable readers.
    "stream": QosSpec("reliable", "volatile", 100,
                      "control streams (cmd/force) as published: any subscriber matches, "
                      "a reliable one (ROS 2's default) gets reliable delivery"),
    # ... and as our nodes read them: best effort. A reliable writer treats a best-effort
    # reader without acknowledgements or heartbeats (no repair traffic, no event-thread work
    # per sample: about a third of the per-sample CPU here); a repaired sample would come
    # late anyway. On one host nothing is lost unless a reader's queue overflows; the relay
    # logs every sample it receives, so loss is measured and reported, never hidden.
    "stream_reader": QosSpec("best_effort", "volatile", 5000,
                             "control streams as our nodes read them: no acknowledgements; "
                             "5000 samples (5 s at 1 kHz) queue for a descheduled reader"),
    # Analysis data: the recorder must get every step. Transient local: a recorder whose
    # discovery of a (re)started writer comes late still gets what it missed (a restarted
    # relay's first seconds of relay/log, measured lost otherwise); volatile readers match too.
    "analysis": QosSpec("reliable", "transient_local", 5000,
                        "hub/state, relay/log, follower_state (batched: ~100, ~20 and ~20 "
                        "messages per second): every step must reach the recorder (5000 "
                        "messages of history, delivered to a late-matched recorder too)"),
    # Run description: latched so a recorder or late tool gets it.
    "latched": QosSpec("reliable", "transient_local", 1,
                       "run/info: published once, delivered to late joiners"),
    # Readiness handshake: each relay/remote node says once that all its publishers are
    # matched with their expected subscribers; latched so the hub gets it whenever it joins.
    "ready": QosSpec("reliable", "transient_local", 1,
                     "run/ready: one latched message per relay/remote process"),
    "ready_reader": QosSpec("reliable", "transient_local", 100,
                            "run/ready as the hub reads it (one sample per writer)"),
    "diagnostics": QosSpec("reliable", "volatile", 10,
                           "/diagnostics: the ROS 2 default profile, as diagnostic tools expect"),
}
