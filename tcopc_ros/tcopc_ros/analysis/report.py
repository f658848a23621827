"""``report.json`` and ``report.md``: assemble and write the analysis of one or more runs.

Single bag: ``report.json``'s top level has every ``tcopc_sim`` ``summary.json``
key plus ``label``, ``bag``, ``run``, ``complete``, ``completion``, ``accounting``,
``network``, ``faults``, ``invariants``, ``figures``, ``exit_code`` (and
``compare_sim`` when asked).
Several bags: ``{"kind": "tcopc_ros.analysis.multi", "runs": [<single-run
report>, ...], ...}``, each run also written to ``runs/<label>/``. See docs/analyze.md.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..sim.summary import write_json
from .accounting import Recomputed
from .invariants import Check
from .recording import Recording

__all__ = ["run_report", "multi_report", "write_report", "markdown_single", "markdown_multi"]

KIND = "tcopc_ros.analysis"
#: Summary keys shown side by side in the multi-run table and report.md.
HEADLINE_KEYS = ("controller", "solver", "steps", "diverged", "passive", "min_energy",
                 "injected_energy", "hub_energy_max", "hub_speed_peak", "hub_speed_final",
                 "settling_time", "dissipated_total", "dissipation_share", "braked_steps")


def run_report(rec: Recording, rc: Recomputed, summary: dict, network: dict,
               checks: list[Check], figures: list[str], compare: dict | None,
               faults: dict | None = None, completion: dict | None = None) -> dict:
    """The report of one run (see the module docstring).

    ``faults`` is :func:`tcopc_ros.analysis.faults.fault_report` and ``completion``
    :func:`tcopc_ros.analysis.completion.completion` (computed here if None).
    """
    from .intrusions import intrusion_section

    if faults is None:
        from .faults import fault_report

        faults = fault_report(rec)
    if completion is None:
        from .completion import completion as completion_of

        completion = completion_of(rec)
    st = rec.state
    diff = np.abs(rc.energy - st["energy"][:, 0])
    diff[rc.anchors] = 0.0
    energy_check = next(c for c in checks if c.name == "energy_matches_report")
    failed = [c.name for c in checks if c.status == "fail"]
    report: dict[str, Any] = dict(summary)
    report.update({
        "kind": KIND,
        "label": rec.label,
        "bag": {
            "path": str(rec.raw.path), "storage": rec.raw.storage,
            "namespace": rec.raw.namespace, "messages": rec.raw.message_count,
            "topics": dict(sorted(rec.counts.items())), "recovered": rec.raw.recovered,
            "warnings": list(rec.raw.warnings),
        },
        "run": {
            "scenario_name": rec.info.get("scenario_name"), "scenario_from": rec.scenario_note,
            "controller": rec.controller, "solver": rec.solver, "q": rec.q.tolist(),
            "weights": rec.weights.tolist(), "xi": rec.xi, "dt": rec.dt,
            "rate": rec.info.get("rate"), "host": rec.info.get("host"),
            "t0_epoch": rec.info.get("t0_epoch"), "steps_recorded": rec.n,
            "steps_planned": rec.steps_planned,
            "hub_model": None if rec.hub_model is None else
            dict(zip(("mass", "damping", "stiffness"), rec.hub_model)),
            "relay_info": rec.relay_info,
        },
        "accounting": {
            "tolerance": energy_check.tolerance,
            "energy_max_abs_diff": float(np.nanmax(diff)) if diff.size else 0.0,
            "energy_first_mismatch_step": energy_check.first_step,
            "energy_first_mismatch_time": energy_check.first_time,
            "reported_min_energy": float(np.nanmin(st["energy"][:, 0])),
            "recomputed_min_energy": float(np.nanmin(rc.energy)),
            "reported_final_energy": float(st["energy"][-1, 0]),
            "recomputed_final_energy": float(rc.energy[-1]),
            "anchored_steps": [int(rec.steps[a]) for a in rc.anchors],
        },
        "complete": completion["complete"],
        "completion": completion,
        "network": network,
        "faults": faults,
        "intrusions": intrusion_section(rec),
        "ports": _ports(rec),
        "invariants": {"hold": not failed, "failed": failed,
                       "checks": [c.as_dict() for c in checks]},
        "figures": figures,
        "exit_code": 1 if failed else 0 if completion["complete"] else 3,
    })
    if compare is not None:
        report["compare_sim"] = compare
    return report


def _ports(rec: Recording) -> dict:
    from .ports import port_report

    return port_report(rec)


def multi_report(reports: list[dict], dirs: list[str], overlay: list[str]) -> dict:
    """The report of several runs."""
    failed = {r["label"]: r["invariants"]["failed"] for r in reports if r["invariants"]["failed"]}
    incomplete = [r["label"] for r in reports if not r["complete"]]
    table = {key: [r.get(key) for r in reports] for key in ("complete", *HEADLINE_KEYS)}
    return {
        "kind": KIND + ".multi",
        "labels": [r["label"] for r in reports],
        "run_dirs": dirs,
        "invariants_hold": not failed,
        "failed": failed,
        "complete": not incomplete,
        "incomplete": incomplete,
        "comparison": table,
        "faults": {r["label"]: r["faults"]["summary"] for r in reports if "faults" in r},
        "overlay_figures": overlay,
        "runs": reports,
        "exit_code": 1 if failed else 3 if incomplete else 0,
    }


def write_report(out: Path, report: dict, markdown: str) -> None:
    """Write ``report.json`` and ``report.md`` atomically."""
    for name, writer in (("report.json", lambda p: write_json(p, report)),
                         ("report.md", lambda p: p.write_text(markdown, encoding="utf-8"))):
        tmp = out / f".{name}.tmp"
        writer(tmp)
        os.replace(tmp, out / name)


# ------------------------------------------------------------------------------ markdown
def _v(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    if isinstance(value, list):
        return "[" + ", ".join(_v(v) for v in value) + "]"
    return str(value)


def _ms(value: Any) -> str:
    return "–" if value is None else f"{1e3 * value:.3f}"


def _checks_md(report: dict) -> list[str]:
    inv = report["invariants"]
    lines = ["## Invariants", "",
             ("**All invariants hold.**" if inv["hold"] else
              "**FAILED: " + ", ".join(f"`{n}`" for n in inv["failed"]) + "**"), "",
             "| check | status | first step | detail |", "|---|---|---|---|"]
    for c in inv["checks"]:
        where = "–" if c["first_step"] is None else \
            f"{c['first_step']} (t = {c['first_time']:.3f} s)" if c["first_time"] is not None \
            else str(c["first_step"])
        status = c["status"].upper() if c["status"] == "fail" else c["status"]
        detail = c["detail"].replace("|", "\\|")
        lines.append(f"| `{c['name']}` | {status} | {where} | {detail} |")
    return lines + [""]


def _network_md(net: dict) -> list[str]:
    lines = ["## Network", "", "### Rate and period jitter", "",
             "| node | source | messages | rate [Hz] | period p50 [ms] | p99 [ms] | max [ms] "
             "| jitter p99 [ms] |", "|---|---|---|---|---|---|---|---|"]
    rows = [(k, v) for k, v in net["nodes"].items() if k != "delay_relay"]
    rows += [(f"delay_relay {k}", v) for k, v in net["nodes"]["delay_relay"]["streams"].items()]
    for name, s in rows:
        rate = s.get("rate_hz")
        lines.append(f"| {name} | {s.get('source')} | {s.get('messages', '–')} | "
                     f"{'–' if rate is None else f'{rate:.1f}'} | {_ms(s.get('period_p50'))} | "
                     f"{_ms(s.get('period_p99'))} | {_ms(s.get('period_max'))} | "
                     f"{_ms(s.get('jitter_p99'))} |")
    lines += ["", "### Injected delay against target (error = actual − target)", "",
              "| link | direction | source | samples | target mean [ms] | error mean [ms] | "
              "p99 [ms] | max [ms] |", "|---|---|---|---|---|---|---|---|"]
    for link, dirs in net["delays"].items():
        for direction, entry in dirs.items():
            for source in ("relay_log", "topics"):
                e = entry.get(source)
                if e is None:
                    note = entry.get("topics_note", "not recorded") if source == "topics" \
                        else "no relay/log"
                    lines.append(f"| {link} | {direction} | {source} | – | – | – | – | {note} |")
                    continue
                lines.append(f"| {link} | {direction} | {source} | {e['samples']} | "
                             f"{_ms(e['target_mean'])} | {_ms(e['error_mean'])} | "
                             f"{_ms(e['error_p99'])} | {_ms(e['error_max'])} |")
    lines += ["", "### Messages", "",
              "Network loss excludes what the relay dropped on purpose: stale samples "
              "(newest-wins) and injected faults (loss model, silence windows).", "",
              "| link | direction | sent | delivered | stale (relay) | injected drops "
              "(lost + silenced) | network lost | network loss |",
              "|---|---|---|---|---|---|---|---|"]
    for link, dirs in net["loss"].items():
        for direction, e in dirs.items():
            frac = e["loss_fraction"]
            lines.append(f"| {link} | {direction} | {_v(e['sent'])} | {_v(e['received'])} | "
                         f"{e['stale']} | {e['lost_by_injected_fault']} ({e['fault_lost']} + "
                         f"{e['fault_silenced']}) | {_v(e['lost'])} | "
                         f"{'–' if frac is None else f'{100 * frac:.3f} %'} |")
    rej = net["rejected"]
    lines += ["", f"Rejected by the hub (bad samples): {rej['total']} "
              f"({', '.join(f'{k}: {v}' for k, v in rej['per_link'].items())}). "
              f"Samples used by the hub: "
              f"{', '.join(f'{k}: {v}' for k, v in net['samples_used_by_hub'].items())}.", ""]
    return lines


def _pct(value: Any) -> str:
    return "–" if value is None else f"{100 * value:.3g} %"


def _s(value: Any, digits: str = ".3f") -> str:
    return "–" if value is None else format(value, digits)


def _faults_md(f: dict) -> list[str]:
    inj = f["injected"]
    lines = ["## Faults", "", "**Detected:** " + ("none" if not f["detected"] else
                                                  "; ".join(f["detected"])) + ".", "",
             "### Injected (relay/info)", ""]
    if inj["source"] is None:
        lines += [inj["note"], ""]
    elif inj["none_injected"]:
        lines += [f"None injected ({len(inj['relays'])} relay instance(s), seed "
                  f"{_v(inj['fault_seed'])}).", ""]
    else:
        lines += ["| relay instance | started at [s] | seed | stream | faults |",
                  "|---|---|---|---|---|"]
        for k, r in enumerate(inj["relays"]):
            for stream, text in (r["descriptions"] or {"–": "none"}).items():
                lines.append(f"| {k} ({r['node']}) | {_s(r['started_at'])} | "
                             f"{_v(r['fault_seed'])} | {stream} | {text} |")
        lines.append("")
    lines += ["### Streams (relay/log status)", "",
              "| link | direction | rows | forwarded | stale | lost (injected) | silenced | "
              "loss measured / configured | bursts mean / max (expected) | extra delay "
              "samples, mean / max [ms] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for link, dirs in f["streams"].items():
        for direction, e in dirs.items():
            ls, xd = e["loss"], e["extra_delay"]
            extra = (f"{xd['delayed']}, {_ms(xd['mean'])} / {_ms(xd['max'])}"
                     if xd and xd["delayed"] else "0" if xd else "– (no profile)")
            bursts = (f"{_s(ls['burst_mean'], '.3g')} / {_v(ls['burst_max'])} "
                      f"({_s(ls['expected_burst_mean'], '.3g')})" if ls["bursts"] else "–")
            lines.append(f"| {link} | {direction} | {e['rows']} | {e['forwarded']} | "
                         f"{e['stale']} | {e['lost_injected']} | {e['silenced']} | "
                         f"{_pct(ls['measured_rate'])} / {_pct(ls['configured_rate'])} | "
                         f"{bursts} | {extra} |")
    out = f["outages"]
    lines += ["", f"### Outages at the hub (no fresh sample for > {1e3 * out['threshold']:g} ms)",
              "", "| link | fresh steps | longest [s] | from t [s] | wall span [s] | resumed | "
                  "force held | cause | outages |", "|---|---|---|---|---|---|---|---|---|"]
    for link, o in out["per_link"].items():
        g = o["longest"]
        if g is None:
            lines.append(f"| {link} | {o['fresh_steps']} | – | – | – | – | – | – | 0 |")
            continue
        lines.append(f"| {link} | {o['fresh_steps']} | {g['duration']:.3f} | "
                     f"{g['start_time']:.3f} | {g['start_wall']:.3f}–{g['end_wall']:.3f} | "
                     f"{_v(g['resumed'])} | {_v(g['force_held'])} | {g['cause_detail']} | "
                     f"{o['count']} |")
    if out["all_links"]:
        lines += ["", "No link fresh: " + ", ".join(
            f"{g['duration']:.3f} s from t = {g['start_time']:.3f} s" for g in out["all_links"])
            + "."]
    rel = f["relay"]
    lines += ["", "### Relay restarts", "",
              (f"{rel['restarts']} restart(s) ({', '.join(rel['detected_by'])})."
               if rel["restarts"] else "None.")]
    for r in rel["restart_list"]:
        h = r["hub_outage"]
        lines.append(f"- instance {r['instance']}: relay/log silent from "
                     f"{_s(r['last_event_before'])} s to {_s(r['first_event_after'])} s, "
                     f"first forward at {_s(r['first_forward_after'])} s"
                     + (f"; no fresh force on any link for {h['duration']:.3f} s from t = "
                        f"{h['start_time']:.3f} s" if h else ""))
    t = f["hub_timing"]
    lines += ["", "### Hub timing", "",
              f"Late (wall_time − n·ΔT): max {_ms(t['late_max'])} ms, p99 {_ms(t['late_p99'])} "
              f"ms; against the re-anchored schedule max {_ms(t['lag_max'])} ms. Overruns "
              f"(lag > ΔT) {t['overruns']}, slips (lag > max_lag {_ms(t['max_lag'])} ms, "
              f"{t['max_lag_source']}) {t['slips']} ({t['slipped']:.3f} s re-anchored); tick "
              f"gap max {_ms(t['period_max'])} ms, p99 {_ms(t['period_p99'])} ms, "
              f"{t['long_periods']} gaps > 2ΔT."
              + (f" The hub reported {t['hub_reported']['overruns']} overruns and "
                 f"{t['hub_reported']['slips']} slips." if t["hub_reported"] else ""), ""]
    b = f["bag"]
    lines += ["### Bag", ""]
    if b["recovered"]:
        lines.append(f"Recovered ({b['recovered_by']}): {b['messages']} messages, steps "
                     f"0..{b['last_step']} ({_s(b['last_step_time'])} s)"
                     + (f", {b['bytes_used']} of {b['file_size']} bytes" if b["bytes_used"]
                        else "")
                     + (f"; {b['steps_missing_at_end']} steps of the hub's "
                        f"{b['hub_steps']} missing at the end" if b["hub_steps"] else "")
                     + f". {b['reason']}")
    else:
        lines.append("Complete (closed normally).")
    return lines + [""]


def _compare_md(cmp: dict) -> list[str]:
    ref = cmp.get("reference") or {"kind": "simulation"}
    if ref["kind"] == "bag":
        title, other = f"Recorded vs the bag {ref['label']} (--compare-bag)", ref["label"]
    else:
        title, other = "Recorded vs offline simulation (--compare-sim)", "simulated"
    lines = [f"## {title}", "",
             f"| key | recorded | {other} | difference |", "|---|---|---|---|"]
    for key, e in cmp["summary"].items():
        d = e.get("diff", e.get("equal"))
        lines.append(f"| {key} | {_v(e.get('recorded'))} | {_v(e.get('sim'))} | {_v(d)} |")
    lines += ["", "| signal | max abs diff | RMS diff | sim peak | max diff / peak |",
              "|---|---|---|---|---|"]
    for key, e in cmp["signals"].items():
        if not isinstance(e, dict):
            continue
        lines.append(f"| {key} | {_v(e['max_abs_diff'])} | {_v(e['rms_diff'])} | "
                     f"{_v(e['sim_peak'])} | {_v(e['relative'])} |")
    lines += ["", "Overlay figures: " + ", ".join(f"[{Path(f).name}]({f})"
                                                   for f in cmp.get("figures", [])), ""]
    return lines


def _ports_md(ports: dict) -> list[str]:
    """The baselines' channel figures (any kind whose nodes published port_state)."""
    if "channel_energy_min" not in ports and "tdpn_hub_observer_min" not in ports:
        return []
    lines = ["## Channels (two-port statements)", "",
             f"Messages of {ports.get('message_width')} value(s) ({ports.get('controller')}).",
             "", "| link | channel energy min (J) | channel energy final (J) | "
             "tdpn hub observer min (J) | tdpn node observer min (J) |", "|---|---|---|---|---|"]
    names = sorted(set(ports.get("channel_energy_min", {})) | set(
        ports.get("tdpn_hub_observer_min", {})))
    for name in names:
        lines.append(f"| {name} | {_v(ports.get('channel_energy_min', {}).get(name))} | "
                     f"{_v(ports.get('channel_energy_final', {}).get(name))} | "
                     f"{_v(ports.get('tdpn_hub_observer_min', {}).get(name))} | "
                     f"{_v(ports.get('tdpn_node_observer_min', {}).get(name))} |")
    return lines + [""]


def markdown_single(report: dict) -> str:
    """report.md of one run."""
    acc = report["accounting"]
    bag = report["bag"]
    lines = [f"# Analysis of {report['label']}", "",
             f"Bag `{bag['path']}` ({bag['storage']}, {bag['messages']} messages, namespace "
             f"`{bag['namespace'] or '/'}`); scenario {report['scenario']} "
             f"({report['run']['scenario_from']}), {report['controller']}/{report['solver']}, "
             f"Q weights {_v(report['weights'])}, ξ = {report['xi']:g} N·s/m, "
             f"ΔT = {report['dt']:g} s; {report['steps']} of {report['steps_planned']} steps "
             "recorded.", ""]
    if not report["complete"]:
        lines += [f"> **Incomplete run:** {report['completion']['summary']}. The invariants "
                  "below hold or fail for the recorded steps only.", ""]
    if bag["recovered"]:
        lines += [f"> **Truncated bag:** {bag['warnings'][0] if bag['warnings'] else ''}", ""]
    for w in bag["warnings"][1 if bag["recovered"] else 0:]:
        lines += [f"> warning: {w}", ""]
    lines += _checks_md(report)
    lines += _ports_md(report.get("ports") or {})
    lines += ["## Energy accounting", "",
              f"Recomputed from the recorded y, u_i and α: max |recomputed − reported| = "
              f"{acc['energy_max_abs_diff']:.3g} J (tolerance {acc['tolerance']:.3g} J); "
              f"min energy recomputed {acc['recomputed_min_energy']:.6g} J, reported "
              f"{acc['reported_min_energy']:.6g} J"
              + (f"; first mismatch at step {acc['energy_first_mismatch_step']} "
                 f"(t = {acc['energy_first_mismatch_time']:.3f} s)"
                 if acc["energy_first_mismatch_step"] is not None else "") + ".", "",
              "## Summary (same keys as tcopc_sim's summary.json)", "",
              "| key | value |", "|---|---|"]
    for key in HEADLINE_KEYS + ("dissipated_energy", "uncompensated_deficit",
                                "peak_force_modification", "final_position",
                                "stale_samples_dropped"):
        lines.append(f"| {key} | {_v(report.get(key))} |")
    lines.append("")
    lines += _network_md(report["network"])
    if "faults" in report:
        lines += _faults_md(report["faults"])
    if "compare_sim" in report:
        lines += _compare_md(report["compare_sim"])
    if report["figures"]:
        lines += ["## Figures", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in report["figures"]]
        lines.append("")
    return "\n".join(lines)


def markdown_multi(report: dict) -> str:
    """report.md of several runs."""
    labels = report["labels"]
    lines = [f"# Analysis of {len(labels)} runs", "",
             ("**All invariants hold in every run.**" if report["invariants_hold"] else
              "**FAILED:** " + "; ".join(f"{k}: {', '.join(v)}"
                                         for k, v in report["failed"].items()))]
    if report["incomplete"]:
        lines += ["", "**INCOMPLETE:** " + "; ".join(
            f"{r['label']}: {r['completion']['summary']}" for r in report["runs"]
            if not r["complete"])]
    lines += ["", "| key | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for key, values in report["comparison"].items():
        lines.append(f"| {key} | " + " | ".join(_v(v) for v in values) + " |")
    if report.get("faults"):
        lines += ["", "Faults: " + "; ".join(f"{k}: {v}" for k, v in report["faults"].items())]
    lines += ["", "Per-run reports: " + ", ".join(
        f"[{lab}]({d}/report.md)" for lab, d in zip(labels, report["run_dirs"])), ""]
    if report["overlay_figures"]:
        lines += ["## Overlay figures", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in report["overlay_figures"]]
        lines.append("")
    return "\n".join(lines)
