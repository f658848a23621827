"""The invariants a recorded run must satisfy, each with where it fails first.

Every check gives a :class:`Check`: ``pass``, ``fail``, ``skipped`` (does not
apply to this run, or the data it needs is not recorded) or ``inconclusive``
(a mismatch the recording itself can explain, e.g. the recorder missed
messages). Only ``fail`` makes ``tcopc_analyze`` exit with 1.

Accounting (the hub's reports against the recomputation of
:mod:`.accounting`): ``energy_matches_report``, ``energy_uncontrolled_matches_report``,
``dissipated_matches_report``, ``operator_work_matches_report``,
``hub_energy_matches_report``, ``forces_modified_consistent``.
Control claims: ``energy_nonnegative``, ``alpha_nonnegative``,
``damping_force_within_limit``, ``dissipation_split``,
``not_diverged``. Data: ``hub_state_complete``,
``commands_match_output``, ``forces_used_were_received``.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.summary import energy_tolerance
from ..wire import topics as T
from .accounting import Recomputed, device_force_max, render_scale
from .checks import Check
from .matching import match_in_order
from .ports import port_checks
from .recording import Recording

__all__ = ["Check", "check_all", "SHARE_TOLERANCE", "accounting_tolerance"]

#: Absolute tolerance on dissipation shares (as the offline paper tests use).
SHARE_TOLERANCE = 1e-6
#: Relative tolerance on α_i = c·w_i and on u' = u + α·y (pure round-off).
RATIO_TOLERANCE = 1e-9


def accounting_tolerance(rec: Recording, rc: Recomputed) -> float:
    """Round-off tolerance of the energy comparisons, J.

    ``1e-9·max(1 J, injected energy, max |E|)`` (the offline summaries'
    :func:`~tcopc_ros.sim.summary.energy_tolerance` with the energy scale added).
    """
    work = rc.operator_work if rc.operator_work is not None else rec.state["operator_work"][:, 0]
    scale = [float(np.nanmax(np.abs(work), initial=0.0)),
             float(np.nanmax(np.abs(rc.energy), initial=0.0))]
    scale = [s for s in scale if math.isfinite(s)]
    return energy_tolerance(max(scale, default=1.0))


def _where(rec: Recording, bad: np.ndarray) -> tuple[int, int | None, float | None]:
    idx = np.nonzero(bad)[0]
    if idx.size == 0:
        return 0, None, None
    step = int(rec.steps[idx[0]])
    return int(idx.size), step, step * rec.dt


def _compare(rec: Recording, name: str, description: str, recomputed: np.ndarray,
             reported: np.ndarray, tol: float, unit: str = "J",
             skip_rows: list[int] | None = None) -> Check:
    diff = np.abs(recomputed - reported)
    if diff.ndim > 1:
        diff = diff.max(axis=1)
    diff = np.where(np.isnan(recomputed if recomputed.ndim == 1 else recomputed.max(axis=1))
                    & np.isnan(reported if reported.ndim == 1 else reported.max(axis=1)),
                    0.0, diff)
    diff = np.where(np.isnan(diff), np.inf, diff)
    if skip_rows:
        diff[skip_rows] = 0.0
    bad = diff > tol
    count, step, when = _where(rec, bad)
    worst = float(diff.max()) if diff.size else 0.0
    if count == 0:
        return Check(name, description, "pass",
                     f"max |recomputed - reported| = {worst:.3g} {unit} "
                     f"(tolerance {tol:.3g} {unit})",
                     tol, worst)
    row = int(np.nonzero(bad)[0][0])
    rc_v, rp_v = np.ravel(recomputed[row]), np.ravel(reported[row])
    detail = (f"recomputed != reported at {count} steps, first at step {step} (t = {when:.3f} s): "
              f"recomputed {_fmt(rc_v)} {unit}, reported {_fmt(rp_v)} {unit}; max difference "
              f"{worst:.3g} {unit} > tolerance {tol:.3g} {unit}")
    return Check(name, description, "fail", detail, tol, worst, count, step, when)


def _fmt(values: np.ndarray) -> str:
    if values.size == 1:
        return f"{float(values[0]):.6g}"
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


# --------------------------------------------------------------------------- checks
def check_complete(rec: Recording) -> Check:
    desc = "every hub step from 0 on is recorded once (hub/state)"
    steps = rec.steps
    expected_first = 0
    gaps = np.nonzero(np.diff(steps) != 1)[0]
    missing = int(steps[-1] - steps[0] + 1 - steps.size) + int(steps[0] - expected_first)
    problems = []
    if steps[0] != expected_first:
        problems.append(f"recording starts at step {int(steps[0])}")
    if gaps.size:
        problems.append(f"{gaps.size} gap(s), first after step {int(steps[gaps[0]])}")
    if rec.duplicates:
        problems.append(f"{rec.duplicates} repeated step(s) dropped")
    if rec.malformed_state:
        problems.append(f"{rec.malformed_state} malformed message(s) dropped")
    tail = ""
    if rec.n < rec.steps_planned:
        tail = f"; {rec.n} of {rec.steps_planned} planned steps (the run ended early)"
    if not problems:
        return Check("hub_state_complete", desc, "pass",
                     f"steps 0..{int(steps[-1])} recorded{tail}", violations=0)
    first = int(steps[0]) if steps[0] != 0 else int(steps[gaps[0]] + 1) if gaps.size else None
    return Check("hub_state_complete", desc, "fail",
                 f"{missing} step(s) missing: " + "; ".join(problems) + tail,
                 violations=max(missing, rec.duplicates + rec.malformed_state),
                 first_step=first, first_time=None if first is None else first * rec.dt)


def check_accounting(rec: Recording, rc: Recomputed, tol: float) -> list[Check]:
    st = rec.state
    anchors = rc.anchors
    out = [
        _compare(rec, "energy_matches_report",
                 "closed-loop energy recomputed from y, u_i and α equals the hub's report",
                 rc.energy, st["energy"][:, 0], tol, skip_rows=anchors),
        _compare(rec, "energy_uncontrolled_matches_report",
                 "energy without the step's damping, recomputed, equals the hub's report",
                 rc.energy_uncontrolled, st["energy_uncontrolled"][:, 0], tol, skip_rows=anchors),
        _compare(rec, "dissipated_matches_report",
                 "cumulative dissipation per link, recomputed, equals the hub's report",
                 rc.dissipated, st["dissipated"], tol, skip_rows=anchors)
        if rec.controller != "wave" else
        Check("dissipated_matches_report", "cumulative dissipation per link equals the hub's "
              "report", "skipped", "wave: the hub's dissipation is its reconstruction's energy "
              "limiting (the held wave is not recorded), not α·yᵀy"),
    ]
    if rc.operator_work is not None:
        out.append(_compare(rec, "operator_work_matches_report",
                            "operator work, recomputed from f_op and y, equals the hub's report",
                            rc.operator_work, st["operator_work"][:, 0], tol, skip_rows=anchors))
    else:
        out.append(Check("operator_work_matches_report", "operator work equals the hub's report",
                         "skipped", "the explicit solver's hub velocity is not recorded"))
    if rc.hub_energy is not None:
        out.append(_compare(rec, "hub_energy_matches_report",
                            "stored hub energy ½m yᵀy + ½k xᵀx equals the hub's report",
                            rc.hub_energy, st["hub_energy"][:, 0], tol))
    else:
        why = ("the explicit solver's hub velocity is not recorded" if rec.solver != "exact"
               else f"hub model unknown ({rec.scenario_note})")
        out.append(Check("hub_energy_matches_report", "stored hub energy equals the hub's report",
                         "skipped", why))
    out.append(_check_modified(rec))
    return out


def _check_modified(rec: Recording) -> Check:
    desc = "forces after the controller are u_i + α_i·y (steps where the hub was not held)"
    if device_force_max(rec) is not None:
        return Check("forces_modified_consistent", desc, "skipped",
                     "device force limit: the commanded damping force is α_i·y′ of the "
                     "unlimited prediction y′ (not recorded); device_force_within_limit checks "
                     "the force the hub felt")
    st = rec.state
    n, m, dof = rec.n, rec.m, rec.dof
    u = st["forces_received"].reshape(n, m, dof)
    mod = st["forces_modified"].reshape(n, m, dof)
    alpha = st["alpha"]
    held = st["braked"][:, 0] != 0.0
    with np.errstate(invalid="ignore"):     # α = ∞ on held steps (skipped below)
        expected = u + alpha[:, :, None] * st["output"][:, None, :]
        scale = np.maximum(1.0, np.maximum(np.abs(u), np.abs(expected)))
        dev = np.abs(mod - expected) / scale
    dev = np.where(np.isnan(dev), np.inf, dev).reshape(n, -1).max(axis=1)
    dev[held] = 0.0
    bad = dev > RATIO_TOLERANCE
    count, step, when = _where(rec, bad)
    worst = float(dev.max()) if dev.size else 0.0
    if count == 0:
        return Check("forces_modified_consistent", desc, "pass",
                     f"max relative deviation {worst:.3g}", RATIO_TOLERANCE, worst)
    return Check("forces_modified_consistent", desc, "fail",
                 f"u' != u + α·y at {count} steps, first at step {step} (t = {when:.3f} s), "
                 f"max relative deviation {worst:.3g}", RATIO_TOLERANCE, worst, count, step, when)


def _info_bounds(rec: Recording, key: str) -> np.ndarray:
    """A per-link bound of ``run/info`` (one value or M; 0 or missing: none) as M floats."""
    values = [b if b and b > 0 else np.inf for b in rec.info.get(key) or []] or [np.inf]
    return np.broadcast_to(np.asarray(values, dtype=float), (rec.m,))


def check_force_limit(rec: Recording) -> Check:
    """The damping force ``|u'_i − u_i|`` within the hub's ``damping_force_max`` (run/info)."""
    desc = "damping force |u'_i - u_i| <= damping_force_max_i on every link at every step"
    limits = _info_bounds(rec, "damping_force_max")
    if not np.any(np.isfinite(limits)):
        return Check("damping_force_within_limit", desc, "skipped",
                     "no damping force limit in run/info (damping_force_max unset)")
    st = rec.state
    n, m, dof = rec.n, rec.m, rec.dof
    force = np.linalg.norm(st["forces_modified"].reshape(n, m, dof)
                           - st["forces_received"].reshape(n, m, dof), axis=2)
    tol = 1e-9 * np.maximum(1.0, limits)
    bad = np.any(~(force <= limits[None, :] + tol[None, :]), axis=1)
    count, step, when = _where(rec, bad)
    ratio = np.where(np.isfinite(limits)[None, :], force / limits[None, :], 0.0)
    worst = float(ratio.max()) if ratio.size else 0.0
    at_limit = int(np.sum(np.any(ratio >= 1.0 - 1e-6, axis=1)))
    if count == 0:
        return Check("damping_force_within_limit", desc, "pass",
                     f"largest damping force {worst:.4g} of its limit; at the limit on "
                     f"{at_limit} steps", 1e-9, max(0.0, worst - 1.0))
    return Check("damping_force_within_limit", desc, "fail",
                 f"damping force above its limit at {count} steps, first at step {step} "
                 f"(t = {when:.3f} s); largest {worst:.4g} of the limit", 1e-9, worst - 1.0,
                 count, step, when)


def check_device_force(rec: Recording) -> Check:
    """The force the hub felt, recovered from its recorded motion, within ``device_force_max``.

    Implicit Euler: ``m (y[n] − y[n−1])/ΔT = f_op − F − b·y[n] − k·x[n]`` (``x[n]`` the
    position after the step), so ``F`` follows from the recorded output, position and operator
    force and the hub model of ``run/info``; not checked at step 0 and after a gap.
    """
    desc = ("force the hub felt (recovered from its motion) is the asked force Σu'_i scaled to "
            "device_force_max, and within it, at every step")
    limit = device_force_max(rec)
    if limit is None:
        return Check("device_force_within_limit", desc, "skipped",
                     "no device force limit in run/info (device_force_max unset)")
    if rec.hub_model is None or rec.solver != "exact":
        return Check("device_force_within_limit", desc, "skipped",
                     "the hub model or its velocity is not recorded")
    st = rec.state
    mass, damping, stiffness = rec.hub_model
    y, x, f_op = st["output"], st["position"], st["operator_force"]
    felt = (f_op[1:] - damping * y[1:] - stiffness * x[1:]
            - mass * (y[1:] - y[:-1]) / rec.dt)
    n, m, dof = rec.n, rec.m, rec.dof
    asked = st["forces_modified"].reshape(n, m, dof).sum(axis=1)[1:]
    rendered = asked * render_scale(asked, limit)[:, None]
    gap = np.concatenate([[0.0], np.sqrt(np.sum((felt - rendered) ** 2, axis=1))])
    size = np.concatenate([[0.0], np.sqrt(np.sum(felt * felt, axis=1))])
    unchecked = np.concatenate([[True], np.diff(rec.steps) != 1])
    size[unchecked] = 0.0
    gap[unchecked] = 0.0
    # the recovery's round-off: m/ΔT times the velocity's
    tol = 1e-6 * max(1.0, limit) + 1e-12 * mass / rec.dt * float(np.max(np.abs(y), initial=1.0))
    bad = ~(size <= limit + tol) | ~(gap <= tol)
    count, step, when = _where(rec, bad)
    worst = float(np.max(size) / limit) if size.size else 0.0
    at_limit = int(np.sum(size >= limit * (1.0 - 1e-6)))
    if count == 0:
        return Check("device_force_within_limit", desc, "pass",
                     f"largest felt force {worst:.4g} of the limit; at the limit on {at_limit} "
                     f"steps", tol, max(0.0, worst - 1.0))
    return Check("device_force_within_limit", desc, "fail",
                 f"felt force not the asked one scaled to the limit at {count} steps, first at "
                 f"step {step} (t = {when:.3f} s); largest {worst:.4g} of the limit, largest "
                 f"difference to the scaled asked force {float(gap.max()):.4g} N", tol,
                 max(worst - 1.0, float(gap.max())), count, step, when)


def check_energy_nonnegative(rec: Recording, rc: Recomputed, tol: float) -> Check:
    desc = "closed-loop energy (recomputed) >= 0 at every step"
    reported_min = float(np.nanmin(rec.state["energy"][:, 0]))
    e = rc.energy
    e_min = float(np.nanmin(e)) if np.any(np.isfinite(e)) else float("nan")
    if rec.controller == "none":
        return Check("energy_nonnegative", desc, "skipped",
                     f"no stabilizer (controller none): min energy {e_min:.4g} J "
                     f"(reported {reported_min:.4g} J)")
    if rec.controller in ("tdpn", "wave"):
        return Check("energy_nonnegative", desc, "skipped",
                     f"{rec.controller} makes each channel passive, not the centralized "
                     f"energy (see channel_passive): min energy {e_min:.4g} J "
                     f"(reported {reported_min:.4g} J)")
    bad = ~(e >= -tol)
    count, step, when = _where(rec, bad)
    if count == 0:
        return Check("energy_nonnegative", desc, "pass",
                     f"min energy {e_min:.4g} J (reported {reported_min:.4g} J; tolerance "
                     f"-{tol:.3g} J)", tol, max(0.0, -e_min))
    ctrl = (rec.scenario_source or {}).get("controller") or {}
    bounded = [key for key in ("alpha_max", "force_max") if ctrl.get(key) is not None]
    if device_force_max(rec) is not None:
        bounded.append("hub.force_max")
    note = f" (limit {' and '.join(bounded)} in effect: the deficit was carried " \
        "forward)" if bounded else ""
    return Check("energy_nonnegative", desc, "fail",
                 f"energy < 0 at {count} steps, first at step {step} (t = {when:.3f} s, "
                 f"E = {float(e[np.nonzero(bad)[0][0]]):.4g} J); min {e_min:.4g} J{note}",
                 tol, -e_min, count, step, when)


def check_alpha(rec: Recording) -> Check:
    desc = "damping α_i >= 0 on every link at every step (+inf only while the hub is held)"
    alpha = rec.state["alpha"]
    held = rec.state["braked"][:, 0] != 0.0
    finite_ok = np.isfinite(alpha) & (alpha >= 0.0)
    inf_ok = np.isposinf(alpha) & held[:, None]
    bad = ~(finite_ok | inf_ok).all(axis=1)
    count, step, when = _where(rec, bad)
    finite = np.where(np.isfinite(alpha), alpha, np.nan)
    a_min = float(np.nanmin(finite)) if np.any(np.isfinite(alpha)) else float("nan")
    if count == 0:
        return Check("alpha_nonnegative", desc, "pass",
                     f"min α {a_min:.4g} N·s/m; hub held (α = ∞) at {int(held.sum())} steps",
                     0.0, max(0.0, -a_min) if math.isfinite(a_min) else 0.0)
    row = int(np.nonzero(bad)[0][0])
    return Check("alpha_nonnegative", desc, "fail",
                 f"invalid α at {count} steps, first at step {step} (t = {when:.3f} s): "
                 f"α = {_fmt(alpha[row])}", 0.0, None, count, step, when)


def check_split(rec: Recording, rc: Recomputed, tol: float) -> Check:
    desc = ("dissipation split prescribed by Q: α_i = c·w_i each step and each node's share of "
            "the dissipated energy = w_i = (Q⁻¹1)_i/(1ᵀQ⁻¹1)")
    w = rec.weights
    if rec.controller != "tcopc" or rec.solver != "exact":
        return Check("dissipation_split", desc, "skipped",
                     f"the paper's split applies to tcopc with the exact solver "
                     f"(this run: {rec.controller}/{rec.solver})")
    alpha = rec.state["alpha"]
    finite = np.all(np.isfinite(alpha), axis=1)
    c = alpha.sum(axis=1)
    # bound_policy redistribute: a saturated link's excess goes to the others, so the split
    # is Q's only at steps where no link is at its bound (and the shares follow it only if
    # no step saturated); carry keeps α = c·w at every step
    bounds = _info_bounds(rec, "alpha_max")
    saturated = np.zeros(alpha.shape[0], dtype=bool)
    if rec.info.get("bound_policy") == "redistribute" and np.any(np.isfinite(bounds)):
        saturated = np.any(alpha >= bounds[None, :] * (1 - 1e-12), axis=1) & finite
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio_dev = np.abs(alpha - c[:, None] * w[None, :]).max(axis=1) / np.where(c > 0, c, 1.0)
    ratio_dev = np.where(finite & (c > 0) & ~saturated, ratio_dev, 0.0)
    total = rc.dissipated.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        shares = rc.dissipated / np.where(total > 0, total, 1.0)[:, None]
    share_dev = np.where(total > tol, np.abs(shares - w[None, :]).max(axis=1), 0.0)
    if saturated.any():
        # from the first saturated step on, the shares are the bounded problem's, not w
        share_dev[int(np.argmax(saturated)):] = 0.0
    share_dev = np.where(np.isnan(share_dev), np.inf, share_dev)
    bad = (ratio_dev > RATIO_TOLERANCE) | (share_dev > SHARE_TOLERANCE)
    final_total = float(total[-1]) if total.size else 0.0
    final = shares[-1] if final_total > 0 else np.zeros(rec.m)
    count, step, when = _where(rec, bad)
    shares_text = ", ".join(f"{s:.6g}" for s in final)
    w_text = ", ".join(f"{x:.6g}" for x in w)
    if final_total <= tol and count == 0:
        return Check("dissipation_split", desc, "pass",
                     f"nothing dissipated (total {final_total:.3g} J); α split as w at every step",
                     SHARE_TOLERANCE, float(ratio_dev.max(initial=0.0)))
    worst = float(max(share_dev.max(initial=0.0), ratio_dev.max(initial=0.0)))
    if count == 0:
        return Check("dissipation_split", desc, "pass",
                     f"final shares [{shares_text}] = w [{w_text}] (max deviation {worst:.3g}; "
                     f"{final_total:.4g} J dissipated)", SHARE_TOLERANCE, worst)
    return Check("dissipation_split", desc, "fail",
                 f"split differs from w [{w_text}] at {count} steps, first at step {step} "
                 f"(t = {when:.3f} s); final shares [{shares_text}], max deviation {worst:.3g}",
                 SHARE_TOLERANCE, worst, count, step, when)


def check_diverged(rec: Recording) -> Check:
    desc = "the hub did not diverge (guaranteed for tcopc with the exact solver)"
    flags = rec.state["diverged"][:, 0] != 0.0
    count, step, when = _where(rec, flags)
    if rec.controller != "tcopc" or rec.solver != "exact":
        text = (f"diverged at step {step} (t = {when:.3f} s)" if count else "did not diverge")
        return Check("not_diverged", desc, "skipped",
                     f"no guarantee for {rec.controller}/{rec.solver}: {text}")
    if count == 0:
        return Check("not_diverged", desc, "pass", "no divergence flagged")
    return Check("not_diverged", desc, "fail",
                 f"divergence flagged at step {step} (t = {when:.3f} s)", None, None, count,
                 step, when)


def check_commands(rec: Recording) -> Check:
    desc = "every recorded cmd_out message equals the hub/state output of its step"
    if getattr(rec, "controller", None) == "wave":
        return Check("commands_match_output", desc, "skipped",
                     "wave: the links carry waves, not y (see wave_energy)")
    if not rec.links:
        return Check("commands_match_output", desc, "skipped", "link topics not recorded")
    y = rec.state["output"]
    worst_count, first = 0, None
    missing_links = []
    # A recording that ends before the run's last step (a killed recorder, a cut file) can
    # end between a step's cmd_out (published first) and its hub/state: the cmd_out
    # messages after the last matched one then belong to steps that were not recorded.
    cut = bool(rec.raw.recovered) or rec.n < rec.steps_planned
    trailing_total = 0
    for name in rec.names:
        s = rec.stream(name, "cmd_out")
        if s is None:
            missing_links.append(name)
            continue
        matched = match_in_order(s.values, y)
        bad = matched < 0
        if cut and bad.any():
            ok = np.nonzero(~bad)[0]
            trailing = np.arange(bad.size) > (ok.max() if ok.size else -1)
            trailing_total += int((bad & trailing).sum())
            bad &= ~trailing
        unmatched = int(bad.sum())
        if unmatched:
            worst_count += unmatched
            k = int(np.nonzero(bad)[0][0])
            step = int(rec.steps[min(max(s.hub_step[k], 0), rec.n - 1)])
            first = step if first is None else min(first, step)
    if missing_links and len(missing_links) == rec.m:
        return Check("commands_match_output", desc, "skipped", "cmd_out topics not recorded")
    if worst_count == 0:
        return Check("commands_match_output", desc, "pass",
                     "every cmd_out message is the output y of a hub step, in order"
                     + (f" ({trailing_total} after the last recorded step: the recording "
                        "ends between a cmd_out and its hub/state)" if trailing_total else ""))
    return Check("commands_match_output", desc, "fail",
                 f"{worst_count} cmd_out message(s) are no hub output (first near step {first})",
                 0.0, None, worst_count, first, None if first is None else first * rec.dt)


def check_forces(rec: Recording) -> Check:
    desc = ("forces the hub used are samples that arrived on force_in, in order; between fresh "
            "samples the previous value is held")
    if getattr(rec, "controller", None) == "wave":
        return Check("forces_used_were_received", desc, "skipped",
                     "wave: the hub uses the energy-limited reconstruction of the received "
                     "wave, not the sample (see wave_energy)")
    if not rec.links:
        return Check("forces_used_were_received", desc, "skipped", "link topics not recorded")
    st = rec.state
    n, m, dof = rec.n, rec.m, rec.dof
    used = st["forces_received"].reshape(n, m, dof)
    fresh = st["fresh"] != 0.0
    bad_total, first, inconclusive = 0, None, False
    notes = []
    for i, name in enumerate(rec.names):
        s = rec.stream(name, "force_in")
        if s is None:
            notes.append(f"{name}: force_in not recorded")
            continue
        rows = np.nonzero(fresh[:, i])[0]
        matched = match_in_order(used[rows, i, :], s.values)
        unmatched_rows = rows[matched < 0]
        # Held steps: the value must not change without a fresh sample.
        prev = np.vstack([np.zeros((1, dof)), used[:-1, i, :]])
        changed = np.any(used[:, i, :] != prev, axis=1) & ~fresh[:, i]
        if rec.steps[0] != 0:
            changed[0] = False
        held_bad = np.nonzero(changed)[0]
        bad_rows = np.union1d(unmatched_rows, held_bad)
        if bad_rows.size:
            bad_total += int(bad_rows.size)
            step = int(rec.steps[bad_rows[0]])
            first = step if first is None else min(first, step)
            if unmatched_rows.size and not held_bad.size and (
                    _recorder_missed(rec, i) or _publisher_restarted(rec)
                    or _relay_log_ended_before(rec, unmatched_rows)):
                inconclusive = True
    if bad_total == 0:
        text = "every fresh sample the hub used was received on force_in, in order"
        return Check("forces_used_were_received", desc, "pass",
                     text + (f" ({'; '.join(notes)})" if notes else ""))
    status = "inconclusive" if inconclusive else "fail"
    extra = (" (the recorder missed force_in messages or the relay's log: not conclusive)"
             if inconclusive else "")
    return Check("forces_used_were_received", desc, status,
                 f"{bad_total} step(s) used a force that was not received or changed without a "
                 f"fresh sample, first at step {first}{extra}", 0.0, None, bad_total, first,
                 None if first is None else first * rec.dt)


def _publisher_restarted(rec: Recording) -> bool:
    """True when the relay restarted during the recording (two or more ``relay/info``).

    The restarted relay's ``force_in`` publishers are matched by the hub and by the
    recorder independently (DDS discovery), so the hub can use samples published before
    the recorder matched them: such samples are missing from the bag, not invented.
    """
    return len(getattr(rec, "relay_infos", None) or []) > 1


def _relay_log_ended_before(rec: Recording, rows: np.ndarray, margin: float = 0.25) -> bool:
    """True when the hub steps ``rows`` all come after the bag's last ``relay/log`` row.

    A recorder that has not (yet) matched a restarted relay's writers records neither its
    log nor its ``force_in`` samples, while the hub uses them: the bag cannot tell what the
    relay sent then. ``margin`` (s) covers the relay's log batches (``log_period``).
    """
    released = rec.relay[:, 5] if rec.relay.size else rec.relay
    released = released[np.isfinite(released)]     # lost/silenced rows: never released
    if released.size == 0 or rows.size == 0:
        return False
    wall = rec.state["wall_time"][:, 0]
    return bool(wall[rows].min() > float(released.max()) + margin)


def _recorder_missed(rec: Recording, link: int) -> bool:
    """True when fewer force_in messages were recorded than the relay forwarded."""
    r = rec.relay
    if r.size == 0:
        return False
    sel = (r[:, 0] == link) & (r[:, 1] == T.RELAY_BACKWARD) & \
        (r[:, 6] == T.RELAY_STATUS["forwarded"])
    s = rec.stream(rec.names[link], "force_in")
    return s is not None and s.count < int(sel.sum())


def check_all(rec: Recording, rc: Recomputed) -> list[Check]:
    """Every check, in report order."""
    tol = accounting_tolerance(rec, rc)
    return [
        check_complete(rec),
        *check_accounting(rec, rc, tol),
        check_energy_nonnegative(rec, rc, tol),
        check_alpha(rec),
        check_force_limit(rec),
        check_device_force(rec),
        check_split(rec, rc, tol),
        check_diverged(rec),
        check_commands(rec),
        check_forces(rec),
        *port_checks(rec),
    ]

