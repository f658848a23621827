"""Synthetic recordings with known answers, for the tests and the benchmark (no ROS needed).

Two levels:

- :func:`write_bag` writes given arrays as a real rosbag2 bag (rosbags
  ``Writer``, MCAP or sqlite3) with the topics, types and layouts of a network
  run: ``run/info``, ``hub/state``, ``relay/log`` and the link topics;
- :func:`synthesize` produces those arrays by simulating the network's
  message flow event by event with the real hub logic
  (:class:`~tcopc_ros.wire.hub_driver.HubDriver`, so ``hub/state`` is exactly
  what the hub node would publish, including its reporting-fault hook), the
  remote node models, and a relay that releases each sample at
  ``t_send + target + lateness`` and drops stale ones. Known deviations can be
  injected: relay lateness, lost samples, malformed forces, a lying hub, and
  the relay's own seeded fault models (:mod:`tcopc_ros.core.faults`: loss,
  jitter, spikes, silence; ``relay/log`` status 2/3 and ``relay/info`` as the
  relay writes them).

Times are s since the run start; recorder timestamps are
``t0_epoch + t + recorder_latency``.
"""

from __future__ import annotations

import heapq
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..wire import topics as T
from ..wire.bag.run_bag import write_bag
from ..wire.run_info import hub_run_info, relay_run_info

__all__ = ["write_bag", "synthesize", "SynthTruth", "T0_EPOCH", "run_info", "hub_diagnostic"]

#: Run start used by the synthetic bags, s since the epoch (an exact integer of ns).
T0_EPOCH = 1_700_000_000.0


def hub_diagnostic(status: str, step: int, energy: float, min_energy: float,
                   namespace: str = "/tcopc", controller: str = "tcopc") -> dict:
    """The hub's ``/diagnostics`` status (the keys the analysis and the monitor read)."""
    level = {"completed": 0, "running": 0, "stopped": 1, "diverged": 2}.get(status, 0)
    return {"name": f"tcopc: hub ({controller})", "hardware_id": f"{namespace}/hub",
            "level": level, "message": status,
            "values": {"status": status, "step": step, "energy": f"{energy:.6g}",
                       "min_energy": f"{min_energy:.6g}"}}


def _hub_diagnostics(energy: np.ndarray, dt: float, final: str | None,
                     controller: str) -> list[tuple[float, list[dict]]]:
    """The hub's ``/diagnostics`` of a run of ``energy.size`` steps: one status per second
    of run time, then the ``final`` status (None: the hub was killed, no final status)."""
    per_second = int(round(1.0 / dt))
    steps = energy.size
    out = [(k * dt, [hub_diagnostic("running", k, float(energy[k - 1]),
                                    float(energy[:k].min()), controller=controller)])
           for k in range(per_second, steps + 1, per_second)]
    if final is not None and steps:
        out.append((steps * dt + 0.01, [hub_diagnostic(final, steps, float(energy[-1]),
                                                       float(energy.min()),
                                                       controller=controller)]))
    return out


def run_info(names: list[str], dof: int, dt: float, steps: int, controller: str, solver: str,
             q: list[float], xi: float, scenario: dict | None = None,
             scenario_name: str = "synthetic", t0_epoch: float = T0_EPOCH) -> dict:
    """A ``run/info`` mapping for a hand-built bag: the hub's keys, without its model."""
    p = {"node_names": names, "dof": dof, "rate": 1.0 / dt, "controller": controller,
         "solver": solver, "q": q, "xi": xi, "scenario_name": scenario_name,
         "scenario_json": json.dumps(scenario or {})}
    return hub_run_info(p, steps=steps, t0_monotonic=0.0, t0_epoch=t0_epoch, host="synthetic",
                        namespace="/tcopc")


# ------------------------------------------------------------------------ synthesize
@dataclass
class SynthTruth:
    """What a synthetic bag is known to contain.

    Attributes
    ----------
    path : Path
    steps : int
    names : list of str
    states : ndarray, shape (N, state_size)
    relay_rows : ndarray, shape (R, 7 + dof)
    links : dict
        Relative topic → (t, values).
    sent, delivered, lost, stale : dict
        ``(link, direction)`` → message counts.
    rejected : dict
        link → malformed forces rejected by the hub.
    lateness : float
        Injected relay lateness, s (every delay error equals it).
    weights : ndarray
    scenario : Scenario
    fault_lost, fault_silenced : dict
        ``(link, direction)`` → samples dropped by the injected loss model / a silence window.
    relay_info : dict or None
        The ``relay/info`` written (with injected faults).
    """

    path: Path
    steps: int
    names: list[str]
    states: np.ndarray
    relay_rows: np.ndarray
    links: dict
    sent: dict = field(default_factory=dict)
    delivered: dict = field(default_factory=dict)
    lost: dict = field(default_factory=dict)
    stale: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    lateness: float = 0.0
    weights: np.ndarray | None = None
    scenario: object = None
    fault_lost: dict = field(default_factory=dict)
    fault_silenced: dict = field(default_factory=dict)
    relay_info: dict | None = None


_SCENARIOS: dict = {}


def _scenario(name: str, controller, solver, q, duration, dt):
    from ..scenario import load_scenario

    key = (str(name), controller, solver, None if q is None else tuple(q), duration, dt)
    if key not in _SCENARIOS:
        _SCENARIOS[key] = load_scenario(name).with_overrides(
            controller=controller, solver=solver, q=q, duration=duration, dt=dt)
    return _SCENARIOS[key]


def synthesize(path: str | Path, scenario: str | Path = "paper-sine", *,
               duration: float | None = 1.0, dt: float | None = None,
               controller: str | None = None, solver: str | None = None,
               q: list[float] | None = None, lateness: float = 0.0,
               drop_every: dict[tuple[str, str], int] | None = None,
               bad_forces: dict[str, list[int]] | None = None,
               fault_energy_offset: float = 0.0, fault_after: float = 0.0,
               links: bool = True, relay_log: bool = True, storage: str = "mcap",
               node_latency: float = 5e-5, recorder_latency: float = 1e-4,
               hub_offset: float = 2e-5, write: bool = True,
               faults: dict | None = None, fault_seed: int = 0,
               diagnostics: bool = False, stop_after: float | None = None,
               stopped_by: str = "SIGKILL") -> SynthTruth:
    """Simulate a network run message by message and write it as a bag.

    Parameters
    ----------
    path : path
        Bag folder to create.
    scenario : str or path
        Built-in scenario name or YAML file; ``duration``, ``dt``, ``controller``,
        ``solver`` and ``q`` override it.
    lateness : float
        Added to every relay release, s (the known delay error).
    drop_every : dict, optional
        ``(link, "forward"|"backward")`` → k: every k-th sample of that stream
        is lost before the relay (never logged, never delivered).
    bad_forces : dict, optional
        link → indices of that node's published forces replaced by NaN (the
        hub rejects them).
    fault_energy_offset, fault_after : float
        The hub's test-only reporting fault (J, s).
    links, relay_log : bool
        Record the link topics / relay/log.
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    node_latency, recorder_latency, hub_offset : float
        Node processing time, recorder reception latency, and the offset of
        each hub step after its deadline ``n·ΔT``, s.
    write : bool
        False: only compute (no bag).
    faults : dict, optional
        ``(link, "forward"|"backward")`` → fault mapping (``{"loss": 0.1, "silence":
        [[0.4, 0.6]]}``, see :func:`tcopc_ros.core.faults.stream_faults_from_config`)
        or :class:`~tcopc_ros.core.faults.FaultConfig`, applied by the relay model as
        the relay does (seeded with ``fault_seed``); ``relay/info`` is then recorded.
    fault_seed : int
        Seed of the injected faults (one stream per link and direction).
    diagnostics : bool
        Record the hub's ``/diagnostics`` status: once per second while it runs and
        its final status (``completed`` or ``diverged``) at the end.
    stop_after : float, optional
        The hub stops after this many seconds of the run (``run/info`` still plans the
        whole scenario): killed (``stopped_by="SIGKILL"``: no final status) or stopped by
        a signal (``"SIGINT"``: final status ``stopped``).
    """
    from ..core.faults import (
        LOST,
        SILENCED,
        FaultConfig,
        StreamFaults,
        stream_faults_from_config,
        stream_rng,
    )
    from ..core.remote import RemoteNode
    from ..wire.cdr import decode_f64, encode_f64
    from ..wire.hub_driver import HubDriver
    from ..wire.node_params import scenario_to_params
    from ..wire.samples import read_sample, remote_command

    sc = _scenario(scenario, controller, solver, q, duration, dt)
    names = sc.node_names
    m, dof, step_dt = len(names), sc.dof, sc.dt
    params = scenario_to_params(sc)["hub"]
    params["fault_energy_offset"] = float(fault_energy_offset)
    params["fault_after"] = float(fault_after)
    driver = HubDriver(params)
    nodes = [RemoteNode(spec.model, step_dt, dof) for spec in sc.nodes]
    command_limit = 1e6   # the remote node's default command limit, m/s
    profiles = [(spec.forward, spec.backward) for spec in sc.nodes]
    drop_every = drop_every or {}
    bad_forces = {k: set(v) for k, v in (bad_forces or {}).items()}
    force_limit = float(params.get("force_limit", 1e9))
    fault_streams: dict[tuple[int, int], StreamFaults] = {}
    fault_desc: dict[str, dict] = {}
    for (fname, direction), cfg in (faults or {}).items():
        i, d = names.index(fname), ("forward", "backward").index(direction)
        fc = cfg if isinstance(cfg, FaultConfig) else \
            stream_faults_from_config(cfg, f"faults[{fname}/{direction}]")
        if fc.active:
            fault_streams[(i, d)] = StreamFaults(fc, stream_rng(fault_seed, i, d))
            fault_desc[f"{fname}/{direction}"] = fc.to_dict()
    fault_counts = {(i, d): [0, 0] for i in range(m) for d in (0, 1)}

    steps = sc.steps
    if stop_after is not None:
        steps = min(steps, int(round(stop_after / step_dt)))
    heap: list = []
    counter = 0
    seq = {(i, d): 0 for i in range(m) for d in (0, 1)}
    sent_count = {(i, d): 0 for i in range(m) for d in (0, 1)}
    last_sent = {(i, d): -math.inf for i in range(m) for d in (0, 1)}
    rows: list[tuple] = []
    rec: dict[str, tuple[list, list]] = {}
    published = [0] * m
    inbox: list[list[bytes]] = [[] for _ in range(m)]   # CDR forces taken at the next step
    states = np.empty((steps, T.state_size(m, dof)))

    def record(topic: str, t: float, value) -> None:
        if links:
            entry = rec.setdefault(topic, ([], []))
            entry[0].append(t)
            entry[1].append(value)

    def send(i: int, d: int, t: float, value: bytes) -> None:
        """A sample (CDR bytes) leaves its publisher at ``t``; the relay gets it unless lost."""
        nonlocal counter
        k = sent_count[(i, d)]
        sent_count[(i, d)] += 1
        every = drop_every.get((names[i], "forward" if d == 0 else "backward"))
        if every and (k + 1) % every == 0:
            return
        target = float(profiles[i][d].delay(t))
        s = seq[(i, d)]
        seq[(i, d)] += 1
        values = tuple(decode_f64(value).tolist())   # the relay logs every sample's values
        fk = fault_streams.get((i, d))
        if fk is not None:
            verdict = fk.apply(t, target)
            target += verdict.extra
            if verdict.status in (LOST, SILENCED):
                fault_counts[(i, d)][0 if verdict.status == LOST else 1] += 1
                code = T.RELAY_STATUS_FAULT["lost" if verdict.status == LOST else "silenced"]
                rows.append((i, d, s, t, target, math.nan, code, *values))
                return
        heapq.heappush(heap, (t + target + lateness, counter, i, d, s, t, target, value, values))
        counter += 1

    def release_until(now: float) -> None:
        while heap and heap[0][0] <= now:
            t_rel, _c, i, d, s, t_send, target, value, values = heapq.heappop(heap)
            if t_send > last_sent[(i, d)]:
                last_sent[(i, d)] = t_send
                rows.append((i, d, s, t_send, target, t_rel, 1.0, *values))
                if d == 0:
                    record(T.cmd_in(names[i]), t_rel, decode_f64(value))
                    # the remote node's own path: validate, step the model, encode
                    force, _why = remote_command(nodes[i], value, dof, command_limit)
                    if force is None:
                        continue
                    j = published[i]
                    published[i] += 1
                    if j in bad_forces.get(names[i], ()):
                        force = encode_f64(np.full(dof, np.nan))
                    t_pub = t_rel + node_latency
                    record(T.force_out(names[i]), t_pub, decode_f64(force))
                    send(i, 1, t_pub, force)
                else:
                    record(T.force_in(names[i]), t_rel, decode_f64(value))
                    inbox[i].append(value)
            else:
                rows.append((i, d, s, t_send, target, t_rel, 0.0, *values))

    # The hub node's tick: take every force that arrived, validate each (read_sample), keep
    # the newest valid one per link (a NaN row: none, the core holds the last), step, publish.
    no_sample = [math.nan] * dof
    forces = [no_sample] * m
    fresh = [0.0] * m
    for n in range(steps):
        wall = n * step_dt + hub_offset
        release_until(wall)
        for i in range(m):
            got = None
            for raw in inbox[i]:
                vals, why = read_sample(raw, dof, force_limit)
                if why is None:
                    got = vals
                else:
                    driver.rejected[i] += 1
            inbox[i].clear()
            forces[i] = no_sample if got is None else got
            fresh[i] = 0.0 if got is None else 1.0
        states[n] = driver.step_rows(n, forces, fresh, wall)
        y = driver.last.output
        command = encode_f64(y)
        for i in range(m):
            record(T.cmd_out(names[i]), wall, y)
            send(i, 0, wall, command)
        if driver.diverged:          # the hub node stops at the step it detects divergence
            states = states[:n + 1]
            break
    release_until(math.inf if stop_after is None else steps * step_dt)
    steps = states.shape[0]

    relay_rows = np.asarray(rows, dtype=float).reshape(-1, len(T.relay_log_fields(dof)))
    link_data = {topic: (np.asarray(t), np.asarray(v).reshape(-1, dof))
                 for topic, (t, v) in rec.items()}
    truth = SynthTruth(Path(path), steps, list(names), states, relay_rows, link_data,
                       lateness=lateness, weights=sc.controller.weights.copy(), scenario=sc)
    for i, name in enumerate(names):
        for d, direction in ((0, "forward"), (1, "backward")):
            sel = (relay_rows[:, 0] == i) & (relay_rows[:, 1] == d)
            truth.sent[(name, direction)] = sent_count[(i, d)]
            truth.delivered[(name, direction)] = int((sel & (relay_rows[:, 6] == 1)).sum())
            truth.stale[(name, direction)] = int((sel & (relay_rows[:, 6] == 0)).sum())
            truth.lost[(name, direction)] = sent_count[(i, d)] - seq[(i, d)]
            truth.fault_lost[(name, direction)] = fault_counts[(i, d)][0]
            truth.fault_silenced[(name, direction)] = fault_counts[(i, d)][1]
        truth.rejected[name] = int(driver.rejected[i])
    relay_info = None
    if faults is not None:
        nodes_src = (sc.source or {}).get("nodes") if isinstance(sc.source, dict) else None
        delay_cfg = {n.get("name"): n.get("delay") for n in nodes_src or []
                     if isinstance(n, dict) and isinstance(n.get("delay"), dict)}
        relay_info = relay_run_info(names, dof, delay_cfg, fault_desc, fault_seed,
                                    T0_EPOCH - 0.5)
        truth.relay_info = relay_info
    diags = None
    if diagnostics:
        final = "diverged" if driver.diverged else "completed" if stop_after is None else \
            "stopped" if stopped_by != "SIGKILL" else None
        diags = _hub_diagnostics(states[:, T.state_slices(m, dof)["energy"]][:, 0], step_dt,
                                 final, sc.controller.kind)
    if write:
        info = hub_run_info(params, steps=sc.steps, t0_monotonic=0.0, t0_epoch=T0_EPOCH,
                            host="synthetic", namespace="/tcopc")
        write_bag(path, info, states, relay_rows=relay_rows if relay_log else None,
                  links=link_data if links else None, storage=storage,
                  recorder_latency=recorder_latency,
                  relay_info=[(0.0, relay_info)] if relay_info is not None else None,
                  diagnostics=diags)
    return truth
