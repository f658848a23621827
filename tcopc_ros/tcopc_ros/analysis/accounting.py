"""Recompute the hub's energy accounting from the recorded output and forces.

The hub (:class:`tcopc_ros.core.hub_core.HubCore`) accumulates, per step ``n``
with output ``y``, held received forces ``u_i``, damping ``α_i`` and period ``ΔT``::

    E_unc[n] = E[n−1] + ΔT·(ξ·yᵀy + (Σ_i u_i)ᵀy)
    E[n]     = E_unc[n] + ΔT·Σ_i α_i·yᵀy          (α_i·yᵀy := 0 while the hub is held)
    D_i[n]   = D_i[n−1] + ΔT·α_i·yᵀy
    W[n]     = W[n−1] + ΔT·f_opᵀy                  (operator work; exact solver: v = y)
    H[n]     = ½·m·yᵀy + ½·k·xᵀx                   (hub stored energy; exact solver)

with ``E[−1] = D_i[−1] = W[−1] = 0``. Under a device force limit (``device_force_max`` in
``run/info``, docs/method.md §7.5) the damping power is ``(u'_i − u_i)ᵀy`` (the commanded
force on the predicted output, held steps included; so it is with the robust solve's hold,
``model_error_bound`` > 0, under which the held hub moves) and ``E[n]`` gains the energy of the
force the device did not render, ``ΔT·(s − 1)·(Σ_i u'_i)ᵀy`` with
``s = min(1, F_dev/|Σ_i u'_i|)``. With a tcopc energy tank (``tank_capacity``, §7.4)
``E[n]`` is kept at most the capacity after each step. This module evaluates the same
expressions from the recorded ``output``, ``forces_received``, ``alpha``,
``operator_force`` and ``position`` in the same floating-point order
(sequential sums, one rounding per operation), so an honest recording is
reproduced to the last bit (under a device limit or the robust hold the damping power is
summed in another order: to round-off); :func:`np.add.accumulate` is strictly sequential.

Where the recording has a gap (missing steps), the sums restart from the
hub's reported value at the first step after the gap (that step is not
checked); :attr:`Recomputed.anchors` lists those steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .recording import Recording

__all__ = ["Recomputed", "recompute", "segments", "device_force_max", "tank_capacity",
           "render_scale"]


def tank_capacity(rec: Recording) -> float | None:
    """tcopc's energy tank capacity from ``run/info``, J (None: no tank; tdpa's tanks are its
    link observers, which ``hub/state`` does not carry)."""
    return rec.info_limit("tank_capacity") if rec.controller == "tcopc" else None


def _tank_accumulate(inter: np.ndarray, start: int, tank: float) -> np.ndarray:
    """``np.add.accumulate`` of the interleaved increments with every energy (odd offsets
    from ``start``) kept at most ``tank``, J."""
    out = np.empty_like(inter)
    acc = 0.0
    for k, value in enumerate(inter.tolist()):
        acc = value if k == 0 else acc + value
        if k >= start and (k - start) % 2 == 1 and acc > tank:
            acc = tank
        out[k] = acc
    return out


def device_force_max(rec: Recording) -> float | None:
    """The hub's ``device_force_max`` from ``run/info``, N (None: unlimited or not recorded)."""
    return rec.info_limit("device_force_max")


def render_scale(asked: np.ndarray, limit: float) -> np.ndarray:
    """Per step the factor the device scales the asked total force (N, shape (N, dof)) by
    to render at most ``limit`` N: ``min(1, limit/|asked|)``, shape (N,)."""
    size = np.sqrt(_dot(asked, asked))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(size > limit, limit / size, 1.0)


@dataclass
class Recomputed:
    """The accounting recomputed from recorded signals (one row per recorded step).

    Attributes
    ----------
    energy, energy_uncontrolled : ndarray, shape (N,)
        Closed-loop observed energy with and without the step's damping, J.
    dissipated : ndarray, shape (N, M)
        Cumulative dissipated energy per link, J.
    power : ndarray, shape (N,)
        Observed power ``(E[n] − E[n−1])/ΔT``, W.
    operator_work : ndarray or None, shape (N,)
        Cumulative operator work, J (None: not defined for the explicit solver).
    hub_energy : ndarray or None, shape (N,)
        Stored hub energy, J (None: explicit solver or hub model unknown).
    anchors : list of int
        Rows at which the sums restarted from the reported values (gaps).
    """

    energy: np.ndarray
    energy_uncontrolled: np.ndarray
    dissipated: np.ndarray
    power: np.ndarray
    operator_work: np.ndarray | None
    hub_energy: np.ndarray | None
    anchors: list[int]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``Σ_k a_k·b_k`` summed left to right (as Python's ``sum(map(mul, a, b))``)."""
    out = a[:, 0] * b[:, 0]
    for k in range(1, a.shape[1]):
        out = out + a[:, k] * b[:, k]
    return out


def segments(steps: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` row ranges of consecutive steps."""
    if steps.size == 0:
        return []
    breaks = np.nonzero(np.diff(steps) != 1)[0] + 1
    bounds = [0, *breaks.tolist(), int(steps.size)]
    return list(zip(bounds[:-1], bounds[1:]))


def _accumulate(increments: np.ndarray, segs: list[tuple[int, int]], first_values: np.ndarray,
                steps: np.ndarray) -> np.ndarray:
    """Cumulative sums per segment; a segment not starting at step 0 starts from the report."""
    out = np.empty_like(increments)
    for start, stop in segs:
        if start == 0 and steps[0] == 0:
            out[start:stop] = np.add.accumulate(increments[start:stop], axis=0)
        else:
            base = first_values[start]
            out[start] = base
            if stop > start + 1:
                tail = np.concatenate([np.asarray(base)[None, ...], increments[start + 1:stop]])
                out[start:stop] = np.add.accumulate(tail, axis=0)
    return out


def recompute(rec: Recording) -> Recomputed:
    """Recompute the accounting of a recording (see the module docstring)."""
    st = rec.state
    dt, xi, m, dof = rec.dt, rec.xi, rec.m, rec.dof
    n = rec.n
    y = st["output"]
    forces = st["forces_received"].reshape(n, m, dof)
    alpha = st["alpha"]
    braked = st["braked"][:, 0] != 0.0
    y2 = _dot(y, y)
    f_sum = forces[:, 0, :]
    for i in range(1, m):
        f_sum = f_sum + forces[:, i, :]
    inc_unc = dt * (xi * y2 + _dot(f_sum, y))
    render_max = device_force_max(rec)
    robust_hold = rec.info_limit("model_error_bound") is not None
    if render_max is None and not robust_hold:
        with np.errstate(invalid="ignore"):
            dp = alpha * y2[:, None]
        dp[braked] = 0.0
    else:
        # the commanded damping force need not be α·y: under a device limit it is α·y′ of the
        # prediction, and the robust hold (method §7.2) leaves the hub moving
        modified = st["forces_modified"].reshape(n, m, dof)
        dp = np.stack([_dot(modified[:, i, :] - forces[:, i, :], y) for i in range(m)], axis=1)
    total_dp = 0.0 + dp[:, 0]
    for i in range(1, m):
        total_dp = total_dp + dp[:, i]
    inc_d = dt * total_dp
    if render_max is not None:      # (modified: set above, the device limit's branch)
        asked = modified.sum(axis=1)
        inc_d = inc_d + dt * (render_scale(asked, render_max) - 1.0) * _dot(asked, y)

    tank = tank_capacity(rec)
    segs = segments(rec.steps)
    anchors = [s for s, _ in segs if not (s == 0 and rec.steps[0] == 0)]
    reported_e = st["energy"][:, 0]
    reported_unc = st["energy_uncontrolled"][:, 0]
    # E_unc[n] = E[n-1] + a[n]; E[n] = E_unc[n] + b[n]: one accumulate over a, b interleaved.
    energy = np.empty(n)
    energy_unc = np.empty(n)
    for start, stop in segs:
        if start in anchors:
            # Restart from the reported values; the first step of the segment is not checked.
            energy_unc[start], energy[start] = reported_unc[start], reported_e[start]
            lo, base = start + 1, [reported_e[start]]
        else:
            lo, base = start, []
        inter = np.empty(len(base) + 2 * (stop - lo))
        inter[:len(base)] = base
        inter[len(base)::2] = inc_unc[lo:stop]
        inter[len(base) + 1::2] = inc_d[lo:stop]
        if tank is None:
            acc = np.add.accumulate(inter)
        else:       # the tank: each step's energy capped, so the sums run one by one
            acc = _tank_accumulate(inter, len(base), tank)
        energy_unc[lo:stop] = acc[len(base)::2]
        energy[lo:stop] = acc[len(base) + 1::2]
    dissipated = _accumulate(dt * dp, segs, st["dissipated"], rec.steps)
    if rec.controller == "wave":
        # wave: b·yᵀy is the wave transform, not dissipation; the hub's dissipation is its
        # reconstruction's energy limiting, which the recording cannot recompute (the held
        # wave is not recorded): the reported values
        dissipated = np.array(st["dissipated"], dtype=float)
    power = np.diff(energy, prepend=0.0) / dt

    operator_work = hub_energy = None
    if rec.solver == "exact":
        work_inc = dt * (0 + _dot(st["operator_force"], y))
        operator_work = _accumulate(work_inc, segs, st["operator_work"][:, 0], rec.steps)
        if rec.hub_model is not None:
            mass, _damping, stiffness = rec.hub_model
            x = st["position"]
            hub_energy = 0.5 * mass * _dot(y, y) + 0.5 * stiffness * _dot(x, x)
    return Recomputed(energy, energy_unc, dissipated, power, operator_work, hub_energy, anchors)
