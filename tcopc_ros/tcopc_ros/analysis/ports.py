"""The decentralized baselines' own passivity statements, recomputed from a recording.

``tdpn`` and ``wave`` make each *channel* passive (docs/method.md); this module checks
that from the bag, with the hub's side from ``hub/state`` (its port fields,
:data:`~tcopc_ros.wire.topics.PORT_FIELDS`) and the node's side from each node's
``link/<n>/port_state`` (:func:`~tcopc_ros.wire.topics.port_state_fields`):

- ``channel_passive`` (every kind where the data is there; a claim for tdpn and wave):
  ``C_i[n] = ΔT·Σ_{k≤n} u'_i·y − ΔT·Σ_{node steps j} f_i·v_i ≥ 0``, the node sum over the
  node's steps whose command was released by the time hub step ``n`` ran. With cumulative
  energy elements and newest-wins delivery this is what the two observers guarantee:
  the node has taken at most what the hub's port had let in when it sent the command the
  node used, and the hub at most what the node's port had let in by the reply it holds.
- ``tdpn_hub_observer``: per link ``E_0 + E_in,node(received) − E_out,hub ≥ 0`` at every hub step
  (``E_out,hub`` recomputed from ``u'_i·y``), and the hub's reported energy element
  ``port_sent`` (its port's input energy) equal to the recomputed one.
- ``tdpn_node_observer``: per node ``E_0 + E_in,hub(received) − E_out,node ≥ 0`` after every
  command (``E_out,node`` recomputed from ``f·v``).
- ``wave_energy``: per direction, the wave energy a receiver output ≤ what the sender had
  sent: forward, the node's reconstructed wave ``u = (b·v + f)/√(2b)`` against the
  energy element of the command it used; backward, the hub's reconstructed wave
  ``v = −u_i/√(2b)`` (its force as used) against the element of the reply it held.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.summary import energy_tolerance
from .checks import Check
from .recording import Recording

__all__ = ["port_checks", "port_report", "channel_energy", "node_on_hub_steps"]

#: Round-off allowance of the energy comparisons, relative to the energies compared.
RELATIVE = 1e-9


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def _contiguous(rec: Recording) -> bool:
    return rec.n > 0 and int(rec.steps[0]) == 0 and bool(np.all(np.diff(rec.steps) == 1))


def _hub_power(rec: Recording) -> np.ndarray:
    """``u'_i·y`` per step and link, W (N, M): the power into each channel at the hub."""
    st = rec.state
    mod = st["forces_modified"].reshape(rec.n, rec.m, rec.dof)
    return _dot(mod, st["output"][:, None, :])


def _tol(*arrays) -> float:
    scale = 1.0
    for a in arrays:
        a = np.asarray(a, dtype=float)
        if a.size and np.any(np.isfinite(a)):
            scale = max(scale, float(np.nanmax(np.abs(a))))
    return energy_tolerance(scale)


def channel_energy(rec: Recording) -> dict[str, np.ndarray] | None:
    """``C_i[n]`` per link on the hub's steps, J (see the module docstring); None when the
    recording lacks a node's ``port_state`` or has gaps in ``hub/state``."""
    if not _contiguous(rec) or any(name not in rec.ports for name in rec.names):
        return None
    hub = _hub_power(rec)
    out = {}
    for i, name in enumerate(rec.names):
        t, command, force, _er, _es = rec.ports[name]
        # each node step counts at the first hub step that ran after its command's release
        # (the rows after the last recorded step are left out); summed per hub step, the
        # sum has the offline summary's order: cumsum(ΔT·(u'·y − Σ f·v))
        at = np.searchsorted(rec.wall, t, side="left")
        keep = at < rec.n
        node = np.bincount(at[keep], weights=_dot(force[keep], command[keep]),
                           minlength=rec.n) if t.size else np.zeros(rec.n)
        out[name] = np.cumsum(rec.dt * (hub[:, i] - node))
    return out


def node_on_hub_steps(rec: Recording) -> tuple[np.ndarray, np.ndarray] | None:
    """(force, command) of every node held onto the hub's steps by time, (N, M, dof);
    None unless every node's ``port_state`` is recorded (0 before a node's first row)."""
    if any(name not in rec.ports for name in rec.names):
        return None
    force = np.zeros((rec.n, rec.m, rec.dof))
    command = np.zeros((rec.n, rec.m, rec.dof))
    for i, name in enumerate(rec.names):
        t, v, f, _er, _es = rec.ports[name]
        idx = np.searchsorted(t, rec.wall, side="right") - 1
        have = idx >= 0
        force[have, i] = f[idx[have]]
        command[have, i] = v[idx[have]]
    return force, command


def _first(rec: Recording, bad: np.ndarray) -> tuple[int, int | None, float | None]:
    idx = np.nonzero(bad)[0]
    if idx.size == 0:
        return 0, None, None
    step = int(rec.steps[idx[0]])
    return int(idx.size), step, step * rec.dt


def _min_check(rec: Recording, name: str, desc: str, values: dict[str, np.ndarray],
               tol: float, unit: str = "J") -> Check:
    """Pass when every link's values are >= -tol (values on hub steps)."""
    mins = {k: float(np.min(v)) if v.size else 0.0 for k, v in values.items()}
    bad = np.zeros(rec.n, dtype=bool)
    for v in values.values():
        if v.size == rec.n:
            bad |= ~(v >= -tol)
    text = ", ".join(f"{k} {m:.4g}" for k, m in mins.items())
    count, step, when = _first(rec, bad)
    worst = max(0.0, -min(mins.values(), default=0.0))
    if count == 0:
        return Check(name, desc, "pass", f"min per link: {text} {unit} (tolerance -{tol:.3g})",
                     tol, worst)
    return Check(name, desc, "fail", f"< 0 at {count} steps, first at step {step} "
                 f"(t = {when:.3f} s); min per link: {text} {unit}", tol, worst, count, step,
                 when)


def _node_min_check(name: str, desc: str, values: dict[str, np.ndarray], tol: float) -> Check:
    """Pass when every node's per-command values are >= -tol (no hub step: node rows)."""
    mins = {k: float(np.min(v)) if v.size else 0.0 for k, v in values.items()}
    bad = {k: int(np.sum(~(v >= -tol))) for k, v in values.items()}
    text = ", ".join(f"{k} {m:.4g}" for k, m in mins.items())
    worst = max(0.0, -min(mins.values(), default=0.0))
    if not any(bad.values()):
        return Check(name, desc, "pass", f"min per node: {text} J (tolerance -{tol:.3g})",
                     tol, worst)
    where = ", ".join(f"{k}: {c} commands" for k, c in bad.items() if c)
    return Check(name, desc, "fail", f"< 0 at {where}; min per node: {text} J", tol, worst,
                 sum(bad.values()))


def _has_port_fields(rec: Recording) -> bool:
    return "port_received" in rec.state and "port_sent" in rec.state


def _channel_check(rec: Recording, channel: dict[str, np.ndarray] | None) -> Check:
    desc = ("each channel stores energy >= 0: ΔT·Σ u'_i·y at the hub − ΔT·Σ f_i·v_i at the node "
            "(two-port statement of tdpn and wave)")
    if channel is None:
        missing = [n for n in rec.names if n not in rec.ports]
        why = (f"port_state not recorded for {', '.join(missing)}" if missing
               else "hub/state has gaps")
        return Check("channel_passive", desc, "skipped", why)
    tol = _tol(*[np.add.accumulate(np.abs(rec.dt * _hub_power(rec)), axis=0)])
    # tdpn: passive with respect to the reserve E_0 each end may start with (>= -2 E_0)
    storage = 2.0 * rec.tdpn_reserve if rec.controller == "tdpn" else 0.0
    check = _min_check(rec, "channel_passive", desc, channel, tol + storage)
    if rec.controller not in ("tdpn", "wave"):
        # no channel guarantee for the broadcast kinds: reported, not claimed
        return Check(check.name, desc, "skipped",
                     f"no channel guarantee for {rec.controller} (reported only): "
                     + check.detail, check.tolerance, check.max_deviation, check.violations,
                     check.first_step, check.first_time)
    return check


def _tdpn_checks(rec: Recording) -> list[Check]:
    out = []
    desc_hub = ("tdpn hub observer per link: node-port input energy received − energy out "
                "of the channel at the hub >= 0 every step; the hub port's input energy it "
                "sent equals the recomputed one")
    if not _has_port_fields(rec) or not _contiguous(rec):
        out.append(Check("tdpn_hub_observer", desc_hub, "skipped",
                         "hub/state has no port fields" if not _has_port_fields(rec)
                         else "hub/state has gaps"))
    else:
        power = rec.dt * _hub_power(rec)
        e_out = np.add.accumulate(np.where(power < 0.0, -power, 0.0), axis=0)
        e_in = np.add.accumulate(np.where(power > 0.0, power, 0.0), axis=0)
        received = rec.state["port_received"]
        reserve = rec.tdpn_reserve
        observer = {name: (received[:, i] + reserve) - e_out[:, i]
                    for i, name in enumerate(rec.names)}
        tol = _tol(received, e_out, e_in)
        check = _min_check(rec, "tdpn_hub_observer", desc_hub, observer, tol)
        dev = np.abs(e_in - rec.state["port_sent"])
        worst = float(np.nanmax(np.where(np.isnan(dev), np.inf, dev), initial=0.0))
        if worst > tol and check.status == "pass":
            count, step, when = _first(rec, (dev > tol).any(axis=1))
            check = Check(check.name, desc_hub, "fail",
                          f"port_sent != recomputed hub-port input energy at {count} steps, "
                          f"first at step {step}; max difference {worst:.3g} J", tol, worst,
                          count, step, when)
        else:
            check.detail += f"; port_sent = recomputed input energy (max diff {worst:.3g} J)"
        out.append(check)
    desc_node = ("tdpn node observer per node: hub-port input energy received − energy out of "
                 "the channel at the node >= 0 after every command")
    if any(name not in rec.ports for name in rec.names):
        out.append(Check("tdpn_node_observer", desc_node, "skipped",
                         "port_state not recorded for every node"))
    else:
        values, scale = {}, []
        for name in rec.names:
            _t, v, f, received, _sent = rec.ports[name]
            p = rec.dt * _dot(f, v)
            e_out = np.add.accumulate(np.where(p > 0.0, p, 0.0)) if p.size else p
            values[name] = (received + rec.tdpn_reserve) - e_out
            scale += [received, e_out]
        out.append(_node_min_check("tdpn_node_observer", desc_node, values, _tol(*scale)))
    return out


def _wave_checks(rec: Recording) -> list[Check]:
    desc = ("wave energy per direction: what a receiver output <= what the sender had sent "
            "(forward: the node's reconstructed wave; backward: the hub's)")
    b = rec.wave_impedance if rec.wave_impedance is not None else np.full(rec.m, 10.0)
    notes, fails, worst, tol_all = [], [], 0.0, 0.0
    if _has_port_fields(rec) and _contiguous(rec):
        f = rec.state["forces_received"].reshape(rec.n, rec.m, rec.dof)
        used = np.add.accumulate(0.5 * rec.dt * _dot(f, f) / (2.0 * b[None, :]), axis=0)
        received = rec.state["port_received"]
        tol = _tol(received, used)
        tol_all = max(tol_all, tol)
        excess = used - received
        worst = max(worst, float(np.max(excess, initial=-math.inf)))
        bad = (excess > tol).any(axis=1)
        if bad.any():
            count, step, _when = _first(rec, bad)
            fails.append(f"backward: the hub output more than it received at {count} steps, "
                         f"first at step {step}")
        else:
            notes.append(f"backward (hub): output {float(used[-1].sum()):.4g} J of "
                         f"{float(received[-1].sum()):.4g} J received")
    else:
        notes.append("backward: hub/state has no port fields")
    if all(name in rec.ports for name in rec.names):
        out_total = rec_total = 0.0
        for i, name in enumerate(rec.names):
            _t, v, f, received, _sent = rec.ports[name]
            u = (b[i] * v + f) / math.sqrt(2.0 * b[i])
            used = np.add.accumulate(0.5 * rec.dt * _dot(u, u)) if u.size else np.zeros(0)
            tol = _tol(received, used)
            tol_all = max(tol_all, tol)
            excess = used - received
            worst = max(worst, float(np.max(excess, initial=-math.inf)))
            if np.any(excess > tol):
                fails.append(f"forward: node {name} output more than it received at "
                             f"{int(np.sum(excess > tol))} commands")
            out_total += float(used[-1]) if used.size else 0.0
            rec_total += float(received[-1]) if received.size else 0.0
        notes.append(f"forward (nodes): output {out_total:.4g} J of {rec_total:.4g} J received")
    else:
        notes.append("forward: port_state not recorded for every node")
    if len(notes) == 2 and not fails and all("not recorded" in x or "no port" in x
                                             for x in notes):
        return [Check("wave_energy", desc, "skipped", "; ".join(notes))]
    if fails:
        return [Check("wave_energy", desc, "fail", "; ".join(fails), tol_all, max(worst, 0.0),
                      len(fails))]
    return [Check("wave_energy", desc, "pass", "; ".join(notes) + f" (tolerance {tol_all:.3g} J)",
                  tol_all, max(worst, 0.0))]


def port_checks(rec: Recording) -> list[Check]:
    """The baselines' checks of a recording (``channel_passive`` for every kind)."""
    checks = [_channel_check(rec, channel_energy(rec))]
    if rec.controller == "tdpn":
        checks += _tdpn_checks(rec)
    elif rec.controller == "wave":
        checks += _wave_checks(rec)
    return checks


def port_report(rec: Recording) -> dict:
    """``report.json``'s ``ports``: the messages' layout and per-link channel figures."""
    channel = channel_energy(rec)
    out: dict = {"controller": rec.controller, "message_width": rec.width,
                 "messages": rec.info.get("messages"),
                 "port_state_links": sorted(rec.ports)}
    if channel is not None:
        out["channel_energy_min"] = {k: float(np.min(v)) if v.size else 0.0
                                     for k, v in channel.items()}
        out["channel_energy_final"] = {k: float(v[-1]) if v.size else 0.0
                                       for k, v in channel.items()}
    if rec.controller == "tdpn" and _has_port_fields(rec) and _contiguous(rec):
        power = rec.dt * _hub_power(rec)
        e_out = np.add.accumulate(np.where(power < 0.0, -power, 0.0), axis=0)
        obs = (rec.state["port_received"] + rec.tdpn_reserve) - e_out
        out["tdpn_hub_observer_min"] = {n: float(np.min(obs[:, i]))
                                        for i, n in enumerate(rec.names)}
    if rec.controller == "tdpn" and all(n in rec.ports for n in rec.names):
        mins = {}
        for name in rec.names:
            _t, v, f, received, _sent = rec.ports[name]
            p = rec.dt * _dot(f, v)
            e_out = np.add.accumulate(np.where(p > 0.0, p, 0.0)) if p.size else p
            mins[name] = float(np.min((received + rec.tdpn_reserve) - e_out)) if p.size else 0.0
        out["tdpn_node_observer_min"] = mins
    return out
