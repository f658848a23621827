#!/usr/bin/env python3
"""Benchmark the ROS 2 node network: hub rate, jitter, relay accuracy, loss, and how far M scales.

    scripts/bench_network.py [--duration 10] [--ms 3,4,6,8,10,12] [--rt-priority 10] [--out DIR]
                             [--repeat N] [--no-sweep] [--no-probe] [--no-fanout]

1. M = 3 (the paper's nodes) at 1 kHz, everything running (recorder included): prints hub
   ticks/s, hub period p99 and max, relay release lateness p99 and max, message loss %, CPU
   per process, GC pauses per process, and what a bare real-time sleeper
   (scripts/platform_probe.py, run next to the network) saw in the same window — the
   machine's own stalls, a floor under the maxima — with the VM's steal time and the load
   average. ``--repeat N`` runs it N times and prints the median and range. ``--no-fanout``:
   the hub publishes y on every link's cmd_out instead of once (the relay's fan-out).
2. For 1000 Hz and 500 Hz: runs M = 3, 4, 6, ... (nodes cycle through the paper's three
   impedances and delays) and reports the largest M that *holds* the rate, i.e.
   ticks >= 99 % of the rate, period p99 <= 1.5 periods, relay lateness p99 <= 1 ms and 0 % loss
   — with the platform probe running, these bounds apply outside the probe's stalls (> 2 ms,
   any CPU: the host stopping the VM), and the ticks lost must not exceed the stalled time
   by more than 1 % of the run; the strict whole-run verdict is printed next to it.
Figures are measured on whatever else the machine is doing; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from tcopc_ros.ros.runner import build_parser, run
from tcopc_ros.scenario import load_scenario


def scenario_file(m: int, folder: Path) -> Path:
    src = load_scenario("paper-impulse").source
    base = src["nodes"]
    nodes = []
    for i in range(m):
        n = dict(base[i % 3])
        n["name"] = f"node{i + 1}"
        nodes.append(n)
    src = dict(src, nodes=nodes, name=f"bench-m{m}")
    src["controller"] = dict(src["controller"], q=[1.0] * m)
    path = folder / f"bench-m{m}.yaml"
    path.write_text(yaml.safe_dump(src, sort_keys=False), encoding="utf-8")
    return path


PROBE = Path(__file__).resolve().parent / "platform_probe.py"


def start_probe(rt: int) -> list[subprocess.Popen]:
    """scripts/platform_probe.py next to a run, one per CPU (each pinned to its CPU), above
    every node's priority: the host can stop one vCPU and not the other."""
    return [subprocess.Popen([sys.executable, str(PROBE), "--duration", "100000", "--priority",
                              str(rt + 3 if rt > 0 else 0), "--cpu", str(cpu)],
                             stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
            for cpu in sorted(os.sched_getaffinity(0))]


def stop_probe(procs: list[subprocess.Popen] | None) -> dict | None:
    """Stop the probes (SIGTERM, by PID) and merge their figures (stalls of every CPU)."""
    if not procs:
        return None
    merged: dict = {"stalls": [], "per_cpu": []}
    for proc in procs:
        proc.terminate()
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            continue
        try:
            res = json.loads(out.strip().splitlines()[-1])
        except (ValueError, IndexError):
            continue
        merged["stalls"] += res.get("stalls", [])
        merged["per_cpu"].append({k: res.get(k) for k in ("cpu", "max_ms", "over_2ms")})
    merged["stalls"].sort()
    return merged


def probe_window(platform: dict | None, window: dict) -> dict | None:
    """The probe's stalls inside the run window: count > 2 ms, the longest (ms) and when
    (s into the run)."""
    t0, length = window.get("t_start_monotonic"), window.get("window_s")
    if not platform or t0 is None or length is None:
        return None
    inside = [(t - t0, ms) for t, ms in platform.get("stalls", []) if t0 <= t <= t0 + length]
    worst = max(inside, key=lambda s: s[1], default=(None, 0.0))
    return {"max_ms": worst[1], "at_s": None if worst[0] is None else round(worst[0], 3),
            "over_2ms": sum(1 for _t, ms in inside if ms > 2.0)}


def run_folder(folder: Path, m: int, rate: float) -> Path:
    """A fresh run folder for (M, rate) in ``folder``: ``m3-500hz``, then ``m3-500hz-2``...

    A sweep runs M = 3 again at each rate, and a bench may be rerun into the same folder;
    the runner refuses a folder that holds a previous run's bag.
    """
    base = f"m{m}-{int(rate)}hz"
    out, k = folder / base, 1
    while out.exists():
        k += 1
        out = folder / f"{base}-{k}"
    return out


def one(m: int, rate: float, duration: float, folder: Path, rt: int,
        probe: bool = True, transport: str = "udp", fanout: bool = True) -> dict:
    out = run_folder(folder, m, rate)
    cli = ["--scenario", str(scenario_file(m, folder)), "--rate", str(rate), "--duration",
           str(duration), "--out", str(out), "--rt-priority", str(rt), "--quiet",
           "--transport", transport, *([] if fanout else ["--no-fanout"])]
    prober = start_probe(rt) if probe else None
    try:
        code = run(build_parser().parse_args(cli), argv0=f"bench[M={m},{rate:g}Hz]")
    finally:
        platform = stop_probe(prober)
    try:
        info = json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return {"m": m, "rate": rate, "ok": False, "exit_code": code, "out": str(out)}
    net = info["network"]
    cpu, ready_cpu, summaries = {}, {}, {}
    for f in sorted((out / "logs").glob("*.summary.json")):
        name, d = f.name.split(".")[0], json.loads(f.read_text())
        summaries[name] = d
        cpu[name] = round(d.get("cpu_user_s", 0) + d.get("cpu_system_s", 0), 2)
        if d.get("cpu_at_ready_s") is not None:
            ready_cpu[name] = round(d["cpu_at_ready_s"], 3)
    hub = summaries.get("hub", {})
    window = info.get("cpu_window") or {}
    res = {"m": m, "rate": rate, "out": str(out), "exit_code": code, "status": info["status"],
           "fanout": fanout,
           "platform_probe": platform, "loadavg": window.get("loadavg"),
           "steal_s": (window.get("machine_s") or {}).get("steal"),
           "connect_s": info.get("connect_s"), "cpu_at_ready_s": ready_cpu,
           "cpu_us_per_link_step": window.get("cpu_us_per_link_step"),
           "cpu_window_s": window.get("cpu_s"),
           "ticks_per_s": net["hub_ticks_per_s"], "period_p99_ms": _ms(net["hub_period_p99"]),
           "period_max_ms": _ms(net.get("hub_period_max")),
           "relay_lateness_p99_ms": _ms(net["relay_lateness_p99"]),
           "relay_lateness_max_ms": _ms(net["relay_lateness_max"]),
           "loss_percent": net["loss_percent"], "hub_overruns": net["hub_overruns"],
           # datagrams the kernel dropped from a full UDP receive queue, per process
           "udp_drops": {n: r["drops"] for n, r in (info.get("udp_sockets") or {}).items()
                         if r.get("drops")},
           "hub_slips": hub.get("slips"), "hub_work_p99_ms": _ms(hub.get("work_p99")),
           "cpu_s": cpu,
           # per process: collections per generation and the longest pause, ms
           "gc": {name: {"collections": g["collections"], "max_ms": _ms(max(g["max_s"]))}
                  for name, d in summaries.items() if (g := d.get("gc"))}}
    res["platform_window"] = probe_window(platform, window)
    res["strict_ok"] = bool(info["status"] == "completed" and res["ticks_per_s"] >= 0.99 * rate
                            and res["period_p99_ms"] <= 1.5 * 1000.0 / rate
                            and res["relay_lateness_p99_ms"] <= 1.0
                            and res["loss_percent"] == 0.0)
    o = res["outside_stalls"] = outside_stalls(out, platform, rate) if platform else {}
    if o and o.get("lateness_p99_ms") is not None and o.get("period_p99_ms") is not None:
        # holds between the platform's stops: the same bounds on what they did not touch
        res["ok"] = bool(info["status"] == "completed" and res["loss_percent"] == 0.0
                         and o["ticks_lost_beyond_stalls_s"] <= 0.01 * duration
                         and o["period_p99_ms"] <= 1.5 * 1000.0 / rate
                         and o["lateness_p99_ms"] <= 1.0)
    else:
        res["ok"] = res["strict_ok"]
    return res


def outside_stalls(out: Path, platform: dict | None, rate: float, guard: float = 0.01) -> dict:
    """Hub period and relay lateness with the platform probe's stalls (> 2 ms, any CPU) cut
    out: a release due, or a hub period that overlaps, a stall window (from 2 ms before it to
    ``guard`` s after it, to catch up) is left out; ``stalled_s`` is the union of those
    windows in the run. On this VM the host stops a vCPU for ~100 ms several times a
    minute, and p99 over a whole run then measures the host, not the network (one such stop
    makes ~1 % of a 10 s run's releases late): the figures here say whether the *network*
    keeps up between the host's stops."""
    from tcopc_ros.wire.bag.recording import read_recording

    try:
        rec = read_recording(out / "bag")
    except Exception:  # noqa: BLE001 - no bag, no figures
        return {}
    return figures_outside(rec.relay, rec.state["wall_time"][:, 0],
                           float(rec.info.get("t0_monotonic") or 0.0),
                           (platform or {}).get("stalls", []), rate, guard)


def figures_outside(relay: np.ndarray, wall: np.ndarray, t0: float, stalls, rate: float,
                    guard: float = 0.01) -> dict:
    """:func:`outside_stalls` on arrays: ``relay/log`` rows, the hub's ``wall_time`` per step
    (s since the run start at monotonic ``t0``), the probe's ``(deadline, ms late)``."""
    wins = sorted((d - t0 - 0.002, d - t0 + ms / 1000.0 + guard)
                  for d, ms in stalls if ms > 2.0)
    merged: list[list[float]] = []
    for a, b in wins:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    starts = np.array([a for a, _ in merged]) if merged else np.zeros(0)
    ends = np.array([b for _, b in merged]) if merged else np.zeros(0)

    def hit(a, b):
        """Whether [a, b] overlaps a window (arrays)."""
        if not merged:
            return np.zeros(np.shape(a), bool)
        k = np.searchsorted(starts, b, side="right") - 1
        return (k >= 0) & (ends[np.clip(k, 0, None)] >= a)

    fwd = relay[relay[:, 6] == 1.0]
    due = fwd[:, 3] + fwd[:, 4]
    late = fwd[:, 5] - due
    keep = ~hit(due, due)
    per = np.diff(wall)
    keep_p = ~hit(wall[:-1], wall[1:])
    elapsed = float(wall[-1] - wall[0]) if wall.size > 1 else 0.0
    in_run = sum(max(0.0, min(b, elapsed) - max(a, 0.0)) for a, b in merged)
    lost_s = elapsed - (wall.size - 1) / rate
    return {"stalled_s": round(in_run, 3), "stall_windows": len(merged),
            "lateness_p99_ms": _ms(np.percentile(late[keep], 99)) if keep.any() else None,
            "lateness_max_ms": _ms(late[keep].max()) if keep.any() else None,
            "period_p99_ms": _ms(np.percentile(per[keep_p], 99)) if keep_p.any() else None,
            "period_max_ms": _ms(per[keep_p].max()) if keep_p.any() else None,
            # ticks the hub lost beyond the host's stops (s of schedule)
            "ticks_lost_beyond_stalls_s": round(lost_s - in_run, 3)}


def _ms(x):
    return None if x is None else round(1000.0 * float(x), 3)


def show(r: dict) -> None:
    print(f"  M={r['m']:<3d} {r['rate']:6.0f} Hz: ticks/s {r.get('ticks_per_s', 0):8.1f}  "
          f"period p99 {r.get('period_p99_ms')} ms  relay lateness p99 "
          f"{r.get('relay_lateness_p99_ms')} ms (max {r.get('relay_lateness_max_ms')})  "
          f"loss {r.get('loss_percent')} %  cpu/link-step "
          f"{r.get('cpu_us_per_link_step') or 0:.0f} us  probe max "
          f"{(r.get('platform_window') or {}).get('max_ms')} ms  load "
          f"{(r.get('loadavg') or ['-'])[0]}  -> {'holds' if r['ok'] else 'does not hold'}"
          + ("" if not (o := r.get("outside_stalls")) else
             f" (outside {o['stall_windows']} probe stalls, {o['stalled_s']} s: period p99 "
             f"{o['period_p99_ms']} ms, lateness p99 {o['lateness_p99_ms']} ms (max "
             f"{o['lateness_max_ms']}), ticks lost beyond them "
             f"{o['ticks_lost_beyond_stalls_s']} s; strict: "
             f"{'holds' if r['strict_ok'] else 'no'})"), flush=True)


def spread(runs: list[dict], key: str) -> str:
    """'median (min–max)' of one figure over repeated runs."""
    vals = sorted(r[key] for r in runs if r.get(key) is not None)
    if not vals:
        return "-"
    return f"{statistics.median(vals):g} ({vals[0]:g}-{vals[-1]:g})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench_network.py")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--sweep-duration", type=float, default=6.0)
    ap.add_argument("--ms", default="4,6,8,10,12", help="M values to try beyond 3")
    ap.add_argument("--rates", default="1000,500")
    ap.add_argument("--rt-priority", type=int, default=10)
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run M = 3 at 1 kHz this many times in a row and print the median "
                    "and range of its maxima")
    ap.add_argument("--transport", choices=("udp", "shm"), default="udp",
                    help="the runners' --transport (one host)")
    ap.add_argument("--no-fanout", action="store_true",
                    help="the runners' --no-fanout: one cmd_out per link")
    ap.add_argument("--no-probe", action="store_true",
                    help="do not run scripts/platform_probe.py next to each run")
    args = ap.parse_args(argv)
    folder = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tcopc-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"bench: M = 3 at 1000 Hz for {args.duration:g} s (recorder included, rt priority "
          f"{args.rt_priority}, transport {args.transport}, "
          f"{'one cmd_out per link' if args.no_fanout else 'command fan-out'})", flush=True)
    repeats = []
    for _ in range(max(1, args.repeat)):
        repeats.append(one(3, 1000.0, args.duration, folder, args.rt_priority,
                           not args.no_probe, args.transport, not args.no_fanout))
        show(repeats[-1])
    base = repeats[0]
    print(f"  hub ticks/s          {base.get('ticks_per_s', 0):.1f}")
    print(f"  hub period p99       {base.get('period_p99_ms')} ms (max "
          f"{base.get('period_max_ms')} ms)")
    print(f"  relay lateness p99   {base.get('relay_lateness_p99_ms')} ms (max "
          f"{base.get('relay_lateness_max_ms')} ms)")
    print(f"  GC pauses            {base.get('gc')}")
    pp = base.get("platform_window") or {}
    print(f"  platform probe       max {pp.get('max_ms')} ms (at {pp.get('at_s')} s), "
          f"{pp.get('over_2ms')} stalls > 2 ms (a real-time sleeper above the nodes, run "
          f"window); VM steal {base.get('steal_s')} s; load average {base.get('loadavg')}")
    print(f"  message loss         {base.get('loss_percent')} % (UDP receive-queue drops: "
          f"{base.get('udp_drops') or 'none'})")
    print(f"  hub work p99         {base.get('hub_work_p99_ms')} ms, overruns "
          f"{base.get('hub_overruns')}, slips {base.get('hub_slips')}")
    print(f"  CPU s per process    {base.get('cpu_s')} (whole processes)")
    print(f"  run-window CPU s     {base.get('cpu_window_s')}")
    cpu = base.get("cpu_us_per_link_step")
    print(f"  CPU per link-step    {'-' if cpu is None else f'{cpu:.1f}'} us (all processes, "
          "run window only)")
    print(f"  connected in         {base.get('connect_s') or 0:.2f} s")
    print(f"  CPU s at ready       {base.get('cpu_at_ready_s')}")
    if len(repeats) > 1:
        for r in repeats:
            r["probe_max_ms"] = (r.get("platform_window") or {}).get("max_ms")
        print(f"  {len(repeats)} runs, median (range): hub period max "
              f"{spread(repeats, 'period_max_ms')} ms, relay lateness max "
              f"{spread(repeats, 'relay_lateness_max_ms')} ms, period p99 "
              f"{spread(repeats, 'period_p99_ms')} ms, lateness p99 "
              f"{spread(repeats, 'relay_lateness_p99_ms')} ms, probe max "
              f"{spread(repeats, 'probe_max_ms')} ms, CPU/link-step "
              f"{spread(repeats, 'cpu_us_per_link_step')} us")
    results = {"base": base, "repeats": repeats, "sweep": {}}
    if not args.no_sweep:
        for rate in [float(r) for r in args.rates.split(",")]:
            largest = None
            rows = []
            for m in [3] + [int(x) for x in args.ms.split(",")]:
                r = base if (m == 3 and rate == 1000.0) else one(
                    m, rate, args.sweep_duration, folder, args.rt_priority, not args.no_probe,
                    args.transport, not args.no_fanout)
                show(r)
                rows.append(r)
                if not r["ok"]:
                    break
                largest = m
            results["sweep"][str(int(rate))] = {"largest_m": largest, "runs": rows}
            print(f"  largest M holding {rate:g} Hz: {largest}", flush=True)
    (folder / "bench.json").write_text(json.dumps(results, indent=2), encoding="utf-8")
    print(f"bench results in {folder / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
