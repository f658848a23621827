"""The JSON descriptions a run publishes: ``run/info`` (the hub) and ``relay/info`` (the relay).

Both are ``std_msgs/msg/String`` messages holding a JSON object, published once
with transient-local ("latched") QoS, so a recording describes itself: the hub's
parameters, the layouts of ``hub/state`` and ``relay/log``, the run start; the
relay's delay profiles and injected faults. Built here from the nodes'
parameters, so a bag written offline (``tcopc_sim --bag``, the synthetic bags)
carries exactly the keys a network run records.
"""

from __future__ import annotations

import json

from . import topics as T

__all__ = ["hub_run_info", "relay_run_info", "HUB_INFO_OPTIONAL", "HUB_LIMIT_DEFAULTS",
           "message_description", "ENERGY_ELEMENT"]

#: Hub parameters copied into ``run/info`` when they are set (the analysis reads the
#: hub model from them; older bags lack them).
HUB_INFO_OPTIONAL = ("hub_mass", "hub_damping", "hub_stiffness", "alpha_max",
                     "damping_force_max", "energy_reserve", "reserve_power",
                     "model_error_bound", "device_force_max", "tank_capacity")
#: Hub parameters always in ``run/info``, with the hub node's defaults: ``force_limit`` (N),
#: ``speed_limit`` (m/s), ``max_lag`` (s), the trusted relay's node name, ``strict_graph``,
#: the damping bounds' ``bound_policy``, ``command_fanout`` (the hub's commands on
#: ``hub/cmd_out`` once, fanned out by the relay, instead of one ``cmd_out`` per link).
HUB_LIMIT_DEFAULTS = {"force_limit": 1e9, "speed_limit": 1000.0, "max_lag": 0.02,
                      "relay_name": "delay_relay", "strict_graph": False,
                      "bound_policy": "carry", "command_fanout": False}


#: What the energy element (the last value of a link message) is, per controller kind and
#: direction (docs/contract.md, "Joining a tdpn or wave run").
ENERGY_ELEMENT = {
    "tdpn": {"forward": "hub_port_energy_in: cumulative energy that has entered the channel "
                        "at the hub's port, J",
             "backward": "node_port_energy_in: cumulative energy that has entered the channel "
                         "at the node's port, J"},
    "wave": {"forward": "hub_wave_energy_sent: cumulative energy of the forward wave u the hub "
                        "sent, 0.5*dt*sum |u|^2, J",
             "backward": "node_wave_energy_sent: cumulative energy of the returned wave v the "
                         "node sent, 0.5*dt*sum |v|^2, J"},
}


def message_description(kind: str, dof: int, wave_impedance: list[float] | None = None,
                        tdpn_reserve: float = 0.01) -> dict:
    """``run/info``'s ``messages``: the layout of the link messages of a controller kind.

    ``width`` values per message; ``forward``/``backward`` name each value; for ``tdpn``
    and ``wave`` the last one is the energy element (``energy_element``, its index, and
    what it is), and ``wave`` lists the wave impedance of each link (N*s/m).
    """
    dims = range(dof)
    if kind not in ENERGY_ELEMENT:
        return {"width": dof, "forward": [f"velocity_{k}" for k in dims],
                "backward": [f"force_{k}" for k in dims], "energy_element": None}
    fwd, bwd = (("velocity", "force") if kind == "tdpn" else ("wave_u", "wave_v"))
    out = {"width": dof + 1,
           "forward": [f"{fwd}_{k}" for k in dims] + ["energy"],
           "backward": [f"{bwd}_{k}" for k in dims] + ["energy"],
           "energy_element": {"index": dof, **ENERGY_ELEMENT[kind]}}
    if kind == "wave":
        out["wave_impedance"] = [float(b) for b in (wave_impedance or [])]
    if kind == "tdpn":   # the energy each end of a channel may spend before any arrived, J
        out["tdpn_reserve"] = float(tdpn_reserve)
    return out


def hub_run_info(p: dict, *, steps: int, t0_monotonic: float, t0_epoch: float, host: str,
                 namespace: str, sources_checked: bool = False,
                 announced_epoch: float | None = None, port_fields: bool = True) -> dict:
    """The hub's ``run/info`` mapping.

    Parameters
    ----------
    p : dict
        Hub-node parameter values (:func:`tcopc_ros.wire.node_params.scenario_to_params`
        ``["hub"]``, with the node's defaults).
    steps : int
        Planned steps (0: until stopped).
    t0_monotonic, t0_epoch : float
        Run start: the hub's monotonic clock and the wall clock (s since the epoch).
    host, namespace : str
        Where the hub runs, and the namespace of the run's topics.
    sources_checked : bool
        Whether every sample's publisher was identified (``sample_sources_checked``).
    port_fields : bool
        For ``tdpn``/``wave``: ``hub/state`` has the port fields
        (:data:`~tcopc_ros.wire.topics.PORT_FIELDS`; the hub node's rows have them, an
        offline bag's do not).
    announced_epoch : float, optional
        When ``run/info`` was published, s since the epoch (default: ``t0_epoch``; the hub
        node announces its run ``start_delay`` before step 0).
    """
    names = list(p["node_names"])
    dof = int(p["dof"])
    rate = float(p["rate"])
    kind = str(p["controller"])
    messages = message_description(kind, dof, _wave_impedances(p, len(names)),
                                   float(p.get("tdpn_reserve", 0.01)))
    ports = messages["energy_element"] is not None
    info = {
        "kind": "tcopc_ros.run", "scenario_name": p.get("scenario_name", ""),
        "scenario": json.loads(p.get("scenario_json") or "{}"), "node_names": names,
        "dof": dof, "rate": rate, "dt": 1.0 / rate, "steps": int(steps),
        "controller": p["controller"], "solver": p["solver"], "q": list(p["q"]),
        "xi": float(p["xi"]), "hub_index": str(p.get("hub_index", "none")),
        "messages": messages,
    }
    info.update({key: p[key] for key in HUB_INFO_OPTIONAL if key in p})
    info.update({key: type(default)(p.get(key, default))
                 for key, default in HUB_LIMIT_DEFAULTS.items()})
    info.update({
        "t0_monotonic": t0_monotonic, "t0_epoch": t0_epoch,
        "announced_epoch": t0_epoch if announced_epoch is None else announced_epoch, "host": host,
        "namespace": namespace,
        "state_fields": T.state_fields(len(names), dof, ports and port_fields),
        "state_batch": int(p.get("state_batch") or T.state_batch_rows(rate)),
        "relay_log_fields": list(T.relay_log_fields(messages["width"])),
        "follower_names": list(p.get("follower_names") or names),
        "sample_sources_checked": bool(sources_checked),
    })
    return info


def _wave_impedances(p: dict, m: int) -> list[float]:
    """The wave impedance of every link from the hub's parameters (default 10 N*s/m)."""
    values = [float(b) for b in p.get("wave_impedance") or []] or [10.0]
    return values * m if len(values) == 1 else values


def relay_run_info(names: list[str], dof: int, delay: dict, faults: dict, fault_seed: int,
                   started_epoch: float, node: str = "delay_relay") -> dict:
    """The relay's ``relay/info`` mapping.

    Parameters
    ----------
    names : list of str
        Link names, in the run's order.
    dof : int
        Degrees of freedom (the ``relay/log`` rows carry the sample's ``dof`` values).
    delay : dict
        Link name → the delay configuration the relay runs (scenario form).
    faults : dict
        ``"<link>/<direction>"`` → injected fault mapping (active streams only).
    fault_seed : int
        Seed of the injected faults.
    started_epoch : float
        When the relay started, s since the epoch.
    node : str
        The relay node's name.
    """
    return {"kind": "tcopc_ros.relay", "node": node, "node_names": list(names),
            "delay": delay, "faults": faults, "fault_seed": fault_seed,
            "status_codes": T.RELAY_STATUS_ALL,
            "relay_log_fields": list(T.relay_log_fields(dof)), "started_epoch": started_epoch}
