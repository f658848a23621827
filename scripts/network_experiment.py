#!/usr/bin/env python3
"""The paper's experiment on the distributed ROS 2 network, recorded and analysed, in one folder.

Runs, one after the other, with scripts/run_network.py's runner:

    impulse-tcopc        paper-impulse, TCoPC            (stability test, stabilized)
    impulse-none         paper-impulse, no stabilizer    (diverges: detected and reported)
    sine-q-1-1-1         paper-sine, Q = diag(1, 1, 1)   (distribution test)
    sine-q-1-1e-4-1      paper-sine, Q = diag(1, 1e-4, 1)
    sine-q-1-1e4-1       paper-sine, Q = diag(1, 1e4, 1)

Each case is a complete run folder (bag/, logs/, params/, run.json) analysed by
``tcopc_analyze`` into ``<case>/analysis/``; ``analysis-impulse/`` overlays the two impulse
runs and ``analysis-q-cases/`` the three Q cases. ``report.md`` (printed on the last line)
tabulates every case and links the per-case reports; ``experiment.json`` holds the same.

    scripts/network_experiment.py [--out DIR] [--duration S] [--rate HZ] [--quiet]

Exit status: 0 when every run completed (or, without a stabilizer, diverged as expected) and
every invariant holds; 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tcopc_ros.analysis import analyze
from tcopc_ros.ros.runner import build_parser, run

CASES = [
    ("impulse-tcopc", "paper-impulse", "tcopc", None),
    ("impulse-none", "paper-impulse", "none", None),
    ("sine-q-1-1-1", "paper-sine", "tcopc", "1,1,1"),
    ("sine-q-1-1e-4-1", "paper-sine", "tcopc", "1,1e-4,1"),
    ("sine-q-1-1e4-1", "paper-sine", "tcopc", "1,1e4,1"),
]
OVERLAYS = {
    "analysis-impulse": ["impulse-tcopc", "impulse-none"],
    "analysis-q-cases": ["sine-q-1-1-1", "sine-q-1-1e-4-1", "sine-q-1-1e4-1"],
}


def run_case(out: Path, case: str, scenario: str, controller: str, q: str | None,
             args) -> dict:
    """Run one case on the network and analyse its recording; the case's table entry."""
    cli = ["--scenario", scenario, "--controller", controller, "--out", str(out / case),
           "--rt-priority", str(args.rt_priority)] + (["--quiet"] if args.quiet else [])
    if q:
        cli += ["--q", q]
    if args.duration:
        cli += ["--duration", str(args.duration)]
    if args.rate:
        cli += ["--rate", str(args.rate)]
    code = run(build_parser().parse_args(cli), argv0=f"network_experiment[{case}]")
    entry: dict = {"case": case, "scenario": scenario, "controller": controller, "q": q,
                   "runner_exit_code": code}
    try:
        entry["run"] = json.loads((out / case / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        entry["error"] = f"no run.json: {exc}"
        return entry
    entry["analysis_exit_code"] = analyze([out / case], out / case / "analysis", quiet=True)
    try:
        entry["report"] = json.loads((out / case / "analysis" / "report.json")
                                     .read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        entry["error"] = f"no analysis report: {exc}"
    return entry


def case_ok(entry: dict) -> bool:
    """The run ended as the paper predicts and the recording satisfies every invariant."""
    status = entry.get("run", {}).get("status")
    expected = "diverged" if entry["controller"] == "none" else "completed"
    return (entry.get("runner_exit_code") == 0 and status == expected
            and entry.get("analysis_exit_code") == 0)


def _fmt(value, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def markdown(out: Path, entries: list[dict], overlays: dict[str, int]) -> str:
    lines = ["# The paper's experiment on the ROS 2 node network", "",
             f"Recorded {time.strftime('%Y-%m-%d %H:%M:%S')} in `{out}`. Every number below is "
             "recomputed from the recording by `tcopc_analyze` (not taken from the nodes' "
             "own reports).", "",
             "| case | run | invariants | min energy [J] | final \\|y\\| [m/s] | dissipation "
             "share per node | hub rate [Hz] | loss | delay error p99 [ms] | report |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        rep = e.get("report", {})
        run_info = e.get("run", {})
        share = rep.get("dissipation_share")
        share_s = ", ".join(f"{s:.4f}" for s in share) if share else "–"
        net = rep.get("network", {})
        hub_rate = net.get("nodes", {}).get("hub", {}).get("rate_hz")
        p99 = [d["relay_log"]["error_p99"] for link in net.get("delays", {}).values()
               for d in link.values() if d.get("relay_log", {}).get("error_p99") is not None]
        loss = net.get("loss_fraction")
        inv = rep.get("invariants", {})
        inv_s = "hold" if inv.get("hold") else ("FAIL: " + ", ".join(inv.get("failed", []))
                                                if inv else "–")
        lines.append(
            f"| {e['case']} | {run_info.get('status', e.get('error', '?'))} | {inv_s} | "
            f"{_fmt(rep.get('min_energy'), '.3g')} | {_fmt(rep.get('hub_speed_final'), '.3g')} | "
            f"{share_s} | {_fmt(hub_rate, '.1f')} | "
            f"{'–' if loss is None else format(100 * loss, '.2f') + ' %'} | "
            f"{_fmt(max(p99) * 1e3 if p99 else None, '.2f')} | "
            f"[report]({e['case']}/analysis/report.md) |")
    lines += ["", "Overlays: " + ", ".join(
        f"[{name}]({name}/report.md) (exit {code})" for name, code in overlays.items()), "",
        "The run without a stabilizer is expected to diverge (the hub stops at the first step "
        "whose speed exceeds the divergence limit; its energy checks are reported as skipped). "
        "Delay errors are release lateness of the relay on this machine; see docs/ros.md.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="network_experiment.py", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="output folder (default out/network-<time>)")
    ap.add_argument("--duration", type=float, default=None,
                    help="run length of every case, s (default: the scenario's, 20 s)")
    ap.add_argument("--rate", type=float, default=None, help="hub rate, Hz")
    ap.add_argument("--rt-priority", type=int, default=10)
    ap.add_argument("--quiet", action="store_true", help="no progress lines from the runs")
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    out = Path(args.out) if args.out else root / "out" / f"network-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, (case, scenario, controller, q) in enumerate(CASES, start=1):
        print(f"== [{k}/{len(CASES)}] {case}: {scenario}, controller {controller}"
              + (f", Q = diag({q})" if q else ""), flush=True)
        entries.append(run_case(out, case, scenario, controller, q, args))
    overlays = {}
    for name, cases in OVERLAYS.items():
        runs = [out / c for c in cases if (out / c / "bag").is_dir()]
        if len(runs) == len(cases):
            overlays[name] = analyze(runs, out / name, quiet=True)
    (out / "experiment.json").write_text(json.dumps(
        {"cases": {e["case"]: {k: v for k, v in e.items() if k != "report"} | {
            "ok": case_ok(e), "report": f"{e['case']}/analysis/report.json"} for e in entries},
         "overlays": overlays}, indent=2, default=str), encoding="utf-8")
    (out / "report.md").write_text(markdown(out, entries, overlays), encoding="utf-8")
    print("\ncase               run         invariants  min energy [J]  dissipation share")
    for e in entries:
        rep = e.get("report", {})
        share = rep.get("dissipation_share")
        print(f"{e['case']:18s} {e.get('run', {}).get('status', '?'):11s} "
              f"{'hold' if rep.get('invariants', {}).get('hold') else 'FAIL':11s} "
              f"{_fmt(rep.get('min_energy'), '.3g'):>14}  "
              + (", ".join(f"{s:.4f}" for s in share) if share else "–"))
    ok = all(case_ok(e) for e in entries) and all(c == 0 for c in overlays.values())
    print(f"network experiment {'OK' if ok else 'had FAILURES'}; report: {out / 'report.md'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
