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

__all__ = ["hub_run_info", "relay_run_info", "HUB_INFO_OPTIONAL", "HUB_LIMIT_DEFAULTS"]

#: Hub parameters copied into ``run/info`` when they are set (the analysis reads the
#: hub model from them; older bags lack them).
HUB_INFO_OPTIONAL = ("hub_mass", "hub_damping", "hub_stiffness", "alpha_max")
#: Hub parameters always in ``run/info``, with the hub node's defaults: ``force_limit`` (N),
#: ``speed_limit`` (m/s), ``max_lag`` (s), the trusted relay's node name, ``strict_graph``,
#: the damping bounds' ``bound_policy``, ``command_fanout`` (the hub's commands on
#: ``hub/cmd_out`` once, fanned out by the relay, instead of one ``cmd_out`` per link).
HUB_LIMIT_DEFAULTS = {"force_limit": 1e9, "speed_limit": 1000.0, "max_lag": 0.02,
                      "relay_name": "delay_relay", "strict_graph": False,
                      "bound_policy": "carry", "command_fanout": False}


def hub_run_info(p: dict, *, steps: int, t0_monotonic: float, t0_epoch: float, host: str,
                 namespace: str, sources_checked: bool = False,
                 announced_epoch: float | None = None) -> dict:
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
    announced_epoch : float, optional
        When ``run/info`` was published, s since the epoch (default: ``t0_epoch``; the hub
        node announces its run ``start_delay`` before step 0).
    """
    names = list(p["node_names"])
    dof = int(p["dof"])
    rate = float(p["rate"])
    info = {
        "kind": "tcopc_ros.run", "scenario_name": p.get("scenario_name", ""),
        "scenario": json.loads(p.get("scenario_json") or "{}"), "node_names": names,
        "dof": dof, "rate": rate, "dt": 1.0 / rate, "steps": int(steps),
        "controller": p["controller"], "solver": p["solver"], "q": list(p["q"]),
        "xi": float(p["xi"]),
    }
    info.update({key: p[key] for key in HUB_INFO_OPTIONAL if key in p})
    info.update({key: type(default)(p.get(key, default))
                 for key, default in HUB_LIMIT_DEFAULTS.items()})
    info.update({
        "t0_monotonic": t0_monotonic, "t0_epoch": t0_epoch,
        "announced_epoch": t0_epoch if announced_epoch is None else announced_epoch, "host": host,
        "namespace": namespace, "state_fields": T.state_fields(len(names), dof),
        "state_batch": int(p.get("state_batch") or T.state_batch_rows(rate)),
        "relay_log_fields": list(T.relay_log_fields(dof)),
        "follower_names": list(p.get("follower_names") or names),
        "sample_sources_checked": bool(sources_checked),
    })
    return info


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
