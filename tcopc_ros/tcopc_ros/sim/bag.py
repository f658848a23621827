"""``tcopc_sim --bag``: an offline run written as the rosbag2 bag a network run of it leaves.

The bag has the topics, types, layouts and QoS of a recording (written by the bag
layer's :func:`~tcopc_ros.wire.bag.run_bag.write_bag`, through the recorder's
writer), so ``tcopc_analyze``, Foxglove, PlotJuggler, rosbags and the ``mcap``
reader open it like any other:

- ``run/info`` — :func:`~tcopc_ros.wire.run_info.hub_run_info` of the hub node's
  parameters for the scenario (what the hub node would announce);
- ``hub/state`` — the hub node's own per-step record: a
  :class:`~tcopc_ros.wire.hub_driver.HubDriver` built from those parameters is fed
  the forces the simulated hub received (a NaN row where no new sample arrived, as
  the node does) and packs every step, published ``state_batch`` steps per message as
  the node publishes them; the kernel is the simulator's, so the trajectories are
  the run's to the bit (``wall_time`` = n·ΔT: an ideal clock);
- the four link topics (the full recording, as ``--record-links`` gives) and
  ``relay/log`` (each row with the sample's values) — the delay lines as a relay
  would log them: every sample sent at n·ΔT is released at ``t_send + delay(t_send)`` (a
  command not before the node's next step), stale samples (released after a newer
  one) are dropped and logged with status 0, and samples still in flight when the
  run ends are released after it, as the network's relay does while the run winds
  down. Messages are stamped at their publication times (no recorder latency);
- ``relay/info`` — the delay profiles and injected faults the relay would run.

Injected faults (``nodes[i].faults``) are the run's own (:mod:`.faults`, the relay's
models and seeds): a lost or silenced sample is logged with status 2 or 3 and
``t_release`` NaN, a jittered or spiked one with its ``target_delay`` (profile delay +
extra) and later release, exactly as the relay logs them.
"""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.delay import DelayProfile
from ..core.faults import FORWARDED, LOST, SILENCED, StreamFaults
from ..wire import topics as T
from ..wire.bag.run_bag import write_bag
from ..wire.hub_driver import HubDriver
from ..wire.node_params import HUB, RELAY, scenario_to_params
from ..wire.run_info import hub_run_info, relay_run_info
from .faults import stream_faults
from .kernel.schedule import schedule_from_release
from .simulator import SimResult

__all__ = ["LinkSamples", "link_samples", "write_offline_bag"]


class LinkSamples(NamedTuple):
    """One direction of one link, a sample sent at every step (times in s since the start)."""

    t_send: np.ndarray      # (N,)
    target: np.ndarray      # (N,) the profile's delay of each sample
    t_release: np.ndarray   # (N,) when the delay line releases it
    stale: np.ndarray       # (N,) bool: released after a newer sample (dropped)
    #: (N,) relay/log status of each sample (forwarded, stale, lost, silenced)
    status: np.ndarray | None = None


def link_samples(profile: DelayProfile, steps: int, dt: float,
                 receiver_first: bool, faults: StreamFaults | None = None) -> LinkSamples:
    """Release time and fate of every sample of a delay line, as the relay would log them.

    The same rule as :class:`~tcopc_ros.core.delay.DelayLine` and
    :func:`~tcopc_ros.sim.kernel.schedule.release_schedule`: sample ``j`` (sent at ``j·ΔT``) is
    released at ``j·ΔT + delay``; with ``receiver_first`` (the hub's commands: the
    node polls before the hub sends) not before half a step later, i.e. the next poll;
    a sample released after a newer one was released is stale. ``faults`` (a fresh
    stream, :func:`.faults.stream_faults`): its verdicts, as the offline engines apply them.
    """
    send = np.arange(steps) * dt
    target = profile.delays(send)
    verdict = None
    if faults is not None:
        verdict, extra = faults.apply_array(send, target)
        target = target + extra
    release = send + target
    if verdict is not None:
        release[verdict != FORWARDED] = np.inf
    if receiver_first:
        release = np.maximum(release, send + 0.5 * dt)
    # stale: some later sample is released strictly earlier
    later_first = np.minimum.accumulate(release[::-1])[::-1]
    later_first = np.append(later_first[1:], np.inf)
    stale = (later_first < release) & np.isfinite(release)
    status = np.where(stale, T.RELAY_STATUS["stale"], T.RELAY_STATUS["forwarded"])
    if verdict is not None:
        status = np.where(verdict == LOST, T.RELAY_STATUS_FAULT["lost"], status)
        status = np.where(verdict == SILENCED, T.RELAY_STATUS_FAULT["silenced"], status)
    return LinkSamples(send, target, np.where(np.isfinite(release), release, np.nan), stale,
                       status)


def _fresh(held: np.ndarray) -> np.ndarray:
    """Steps at which the receiver took a new sample (its held index changed)."""
    prev = np.concatenate([[-1], held[:-1]])
    return (held >= 0) & (held != prev)


def _forces_sent(result: SimResult) -> np.ndarray:
    """(N, M, dof) each node's force as it sent it at each step (both engines record it)."""
    if result.forces_sent is None:
        raise ValueError("an offline bag needs the forces the nodes sent (SimResult.forces_sent)")
    return np.asarray(result.forces_sent, dtype=float)


def _hub_states(result: SimResult, params: dict, fresh: np.ndarray) -> np.ndarray:
    """``hub/state`` rows of every step, packed by the hub node's driver."""
    driver = HubDriver(params)
    dof = result.scenario.dof
    no_sample = [math.nan] * dof
    received = result.forces_received.tolist()
    operator = result.operator_force.tolist()
    dt = driver.dt
    rows = []
    for n, (got, taken) in enumerate(zip(received, fresh.tolist())):
        forces = [row if new else no_sample for row, new in zip(got, taken)]
        rows.append(driver.step_rows(n, forces, [float(x) for x in taken], n * dt,
                                     operator[n]))
    return np.asarray(rows, dtype=float).reshape(result.steps, driver.size)


def write_offline_bag(result: SimResult, path: str | Path, *, storage: str = "mcap",
                      t0_epoch: float | None = None) -> Path:
    """Write an offline run as a network run's bag (see the module docstring).

    Parameters
    ----------
    result : SimResult
        The run (either engine).
    path : str or Path
        Bag folder to create (it must not exist).
    storage : str
        ``"mcap"`` (default) or ``"sqlite3"``.
    t0_epoch : float, optional
        Run start on the wall clock, s since the epoch (default: now, whole seconds).
    """
    sc = result.scenario
    if sc.controller.ported:
        from ..errors import ConfigError

        raise ConfigError("--bag", "a controller without an energy element (tcopc, tdpa, none): "
                          "offline bags of tdpn and wave runs are not written yet",
                          sc.controller.kind)
    n, m, dt = result.steps, len(sc.nodes), sc.dt
    params = scenario_to_params(sc)
    t0 = float(int(time.time())) if t0_epoch is None else float(t0_epoch)
    forward = [link_samples(spec.forward, n, dt, True, stream_faults(sc, i, 0))
               for i, spec in enumerate(sc.nodes)]
    backward = [link_samples(spec.backward, n, dt, False, stream_faults(sc, i, 1))
                for i, spec in enumerate(sc.nodes)]
    held = [schedule_from_release(np.where(np.isnan(b.t_release), np.inf, b.t_release), dt,
                                  False)[0] for b in backward]
    fresh = np.stack([_fresh(h) for h in held], axis=1) if n else np.zeros((0, m), bool)
    states = _hub_states(result, params[HUB], fresh)
    sent = _forces_sent(result)
    links: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    relay_rows = []
    for i, name in enumerate(sc.node_names):
        for d, (samples, values, out_topic, in_topic) in enumerate((
                (forward[i], result.output, T.cmd_out(name), T.cmd_in(name)),
                (backward[i], sent[:, i, :], T.force_out(name), T.force_in(name)))):
            delivered = samples.status == T.RELAY_STATUS["forwarded"]
            links[out_topic] = (samples.t_send, values)
            links[in_topic] = (samples.t_release[delivered], values[delivered])
            relay_rows.append(np.column_stack([
                np.full(n, i), np.full(n, d), np.arange(n), samples.t_send, samples.target,
                samples.t_release, samples.status, values]))
    step_time = np.arange(n) * dt
    for i, name in enumerate(sc.node_names):
        # the node steps once a step with the newest command; its row is sent at that step
        links[T.follower_state(name)] = (step_time, np.column_stack([
            step_time + t0, result.follower_velocity[:, i, :], result.follower_position[:, i, :]]))
        if result.node_command is not None:
            # the node's port after each command (its commanded velocity and force)
            links[T.port_state(name)] = (step_time, np.column_stack([
                step_time + t0, result.node_command[:, i, :], sent[:, i, :],
                np.full(n, np.nan), np.full(n, np.nan)]))
    info = hub_run_info(params[HUB], steps=sc.steps, t0_monotonic=0.0, t0_epoch=t0,
                        host=f"{socket.gethostname()} (offline)", namespace=T.DEFAULT_NAMESPACE)
    injected = {f"{spec.name}/{direction}": cfg.to_dict() for spec in sc.nodes
                for direction, cfg in spec.faults.items() if cfg.active}
    relay_info = relay_run_info(sc.node_names, sc.dof, params[RELAY]["delay"], injected,
                                sc.fault_seed, t0, node="offline_delay_lines")
    return write_bag(path, info, states, relay_rows=np.vstack(relay_rows) if relay_rows else None,
                     links=links, storage=storage, namespace=T.DEFAULT_NAMESPACE,
                     recorder_latency=0.0, relay_info=[(0.0, relay_info)])
