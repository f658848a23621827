#!/usr/bin/env python3
"""Kill followers again and again: do the other links keep their schedule, does the new one hear?

    scripts/bench_kills.py [--kills 20] [--transport udp|shm] [--burners 2] [--out DIR]

Runs the paper's network (M = 3 at 1 kHz, recorder included) with ``--burners`` CPU burners
(busy Python processes at normal priority) next to it, and ``--kills`` times SIGKILLs a
follower (node1, node2, node3 in turn), restarts it ``--down`` s later, waits ``--up`` s.
Afterwards, from the recorded bag (``relay/log``, ``hub/state``), per kill:

- ``others_late_max_ms``: the worst release lateness on the *other* links from the kill
  until the next kill (target: < 100 ms — a dead reader must not hold anyone else up);
- ``hub_period_max_ms`` over the same window;
- ``hears_s``: from the restarted process's "remote node" log line (its endpoints exist)
  to the first force of its link the relay received (it heard a command and answered;
  target: < 1 s), and ``spawn_to_hear_s`` from the restart itself.

A platform probe (scripts/platform_probe.py, one per CPU) runs next to it: ``probe_max_ms``
per kill is the machine's own worst stall in the window (the VM stood still; no software could have
kept its schedule through it). Prints one line per kill and a summary, writes
``DIR/kills.json``; then lists what the killed processes left in /dev/shm after the
runner-style clean-up (``ShmTracker``).
Restarted processes get nothing special: the same parameters and profile as the first.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tcopc_ros.ros import runner
from tcopc_ros.ros.params import HUB, RECORDER, RELAY, prepare_run, prepare_scenario
from tcopc_ros.ros.shmclean import ShmTracker

NS = "/tcopc"
PROBE = Path(__file__).resolve().parent / "platform_probe.py"
BURN = "while True:\n    pass\n"


def _start(node: str, paths: dict, env: dict, logs: Path, k: int) -> subprocess.Popen:
    exe = {HUB: "hub_node", RELAY: "delay_relay", RECORDER: "recorder"}.get(node, "remote_node")
    penv = dict(env)
    prio = runner.rt_priority_for(node, 10)
    if prio:
        penv["TCOPC_RT_PRIORITY"] = str(prio)
    log = logs / (f"{node}.log" if k == 0 else f"{node}.restart{k}.log")
    with open(log, "wb") as fh:
        return subprocess.Popen([sys.executable, "-m", runner.MODULES[exe], "--ros-args",
                                 "-r", f"__ns:={NS}", "-r", f"__node:={node}",
                                 "--params-file", str(paths[node])],
                                stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=penv, start_new_session=True)


def _wait_text(path: Path, text: str, timeout: float) -> float | None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return time.monotonic()
        time.sleep(0.01)
    return None


def _log_epoch(path: Path, text: str) -> float | None:
    """The rcutils timestamp (epoch s) of the first log line containing ``text``."""
    for line in path.read_text(errors="replace").splitlines():
        if text in line:
            m = re.search(r"\[(\d+\.\d+)\]", line)
            return float(m.group(1)) if m else None
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench_kills.py")
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--transport", choices=tuple(runner.TRANSPORT_PROFILES), default="udp")
    ap.add_argument("--burners", type=int, default=2)
    ap.add_argument("--down", type=float, default=1.0, help="s between a kill and the restart")
    ap.add_argument("--up", type=float, default=2.0, help="s from a restart to the next kill")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tcopc-kills-"))
    first_kill = 3.0
    # long enough for slow restarts under load; the hub is stopped after the last kill
    duration = first_kill + args.kills * (args.down + args.up + 30.0) + 10.0
    sc = prepare_scenario("paper-impulse", "tcopc", None, duration, None)
    names = sc.node_names
    paths = prepare_run(out, sc)
    env = runner.ros_env(transport=args.transport)
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    logs = out / "logs"
    procs: dict[str, list[subprocess.Popen]] = {}
    burners: list[subprocess.Popen] = []
    shm = ShmTracker()
    kills: list[dict] = []
    probers: list[subprocess.Popen] = []
    stalls: list[tuple[float, float]] = []      # the platform probe's, epoch s and ms
    mono_minus_epoch = 0.0
    print(f"bench_kills: {args.kills} follower kills, transport {args.transport}, "
          f"{args.burners} CPU burners, domain {env['ROS_DOMAIN_ID']}, load "
          f"{os.getloadavg()[0]:.2f}, out {out}", flush=True)
    try:
        for node in [RECORDER, RELAY, *names, HUB]:
            procs[node] = [_start(node, paths, env, logs, 0)]
        seen = _wait_text(logs / "hub.log", "running tcopc", 120.0)
        if seen is None:
            print("bench_kills: the network did not start", file=sys.stderr)
            return 1
        burners = [subprocess.Popen([sys.executable, "-c", BURN], start_new_session=True)
                   for _ in range(args.burners)]
        probers = [subprocess.Popen([sys.executable, str(PROBE), "--duration", "100000",
                                     "--priority", "13", "--cpu", str(cpu)],
                                    stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
                   for cpu in sorted(os.sched_getaffinity(0))]
        mono_minus_epoch = time.monotonic() - time.time()
        time.sleep(first_kill)
        for k in range(args.kills):
            victim = names[k % len(names)]
            proc = procs[victim][-1]
            shm.track(p.pid for ps in procs.values() for p in ps if p.poll() is None)
            t_kill = time.time()
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            time.sleep(args.down)
            t_spawn = time.time()
            n = len(procs[victim])
            procs[victim].append(_start(victim, paths, env, logs, n))
            # under load a restart takes seconds to import and build its endpoints
            _wait_text(logs / f"{victim}.restart{n}.log", f"remote node '{victim}'", 60.0)
            time.sleep(args.up)
            kills.append({"k": k, "victim": victim, "t_kill": t_kill, "t_spawn": t_spawn,
                          "log": str(logs / f"{victim}.restart{n}.log")})
            if procs[HUB][-1].poll() is not None:
                break
        runner.stop_process(procs[HUB][-1], 10.0)     # the run ends with the last kill
    finally:
        for b in burners:
            b.terminate()
            b.wait(timeout=10)
        for prober in probers:
            prober.terminate()
            text, _ = prober.communicate(timeout=10)
            try:
                probe = json.loads(text.strip().splitlines()[-1])
                stalls += [(t - mono_minus_epoch, ms) for t, ms in probe["stalls"]]
            except (ValueError, IndexError, KeyError):
                pass
        shm.track(p.pid for ps in procs.values() for p in ps if p.poll() is None)
        for node in [HUB, *names, RELAY, RECORDER]:
            for p in procs.get(node, []):
                runner.stop_process(p, 10.0)
        removed = shm.cleanup()
        left = shm.leftovers()
    return report(out, names, kills, removed, left, stalls, args)


def report(out: Path, names: list[str], kills: list[dict], removed: list[str],
           left: list[str], stalls: list, args) -> int:
    from tcopc_ros.wire.bag.recording import read_recording

    rec = read_recording(out / "bag")
    t0 = float(rec.info["t0_epoch"])
    fields = rec.info["relay_log_fields"]
    ix = {f: i for i, f in enumerate(fields)}
    r = rec.relay
    ok = r[:, ix["status"]] == 1.0
    late = r[:, ix["t_release"]] - r[:, ix["t_send"]] - r[:, ix["target_delay"]]
    wall = np.asarray(rec.state["wall_time"]).ravel()
    period = np.diff(wall)
    rows = []
    for j, kk in enumerate(kills):
        a = kk["t_kill"] - t0
        b = (kills[j + 1]["t_kill"] - t0) if j + 1 < len(kills) else a + args.down + args.up
        link = names.index(kk["victim"])
        win = ok & (r[:, ix["t_release"]] >= a) & (r[:, ix["t_release"]] < b)
        others = win & (r[:, ix["link"]] != link)
        mine = ok & (r[:, ix["link"]] == link) & (r[:, ix["direction"]] == 1) & \
            (r[:, ix["t_send"]] > kk["t_spawn"] - t0)
        first = float(r[mine, ix["t_send"]].min()) + t0 if mine.any() else None
        ready = _log_epoch(Path(kk["log"]), f"remote node '{kk['victim']}'")
        pw = (wall[1:] >= a) & (wall[1:] < b)
        probe = [ms for t, ms in stalls if a + t0 <= t < b + t0]
        rows.append({"k": kk["k"], "victim": kk["victim"],
                     "others_late_max_ms": round(1e3 * float(late[others].max()), 2)
                     if others.any() else None,
                     "hub_period_max_ms": round(1e3 * float(period[pw].max()), 2)
                     if pw.any() else None,
                     "probe_max_ms": max(probe, default=0.0),
                     "spawn_to_hear_s": None if first is None else round(first - kk["t_spawn"], 3),
                     "hears_s": None if first is None or ready is None
                     else round(first - ready, 3)})
        print(f"  kill {kk['k'] + 1:2d} {kk['victim']}: other links late max "
              f"{rows[-1]['others_late_max_ms']} ms, hub period max "
              f"{rows[-1]['hub_period_max_ms']} ms (platform probe {rows[-1]['probe_max_ms']} "
              f"ms), heard {rows[-1]['hears_s']} s after its "
              f"endpoints existed ({rows[-1]['spawn_to_hear_s']} s after the restart)",
              flush=True)
    late_all = [x["others_late_max_ms"] for x in rows if x["others_late_max_ms"] is not None]
    hears = [x["hears_s"] for x in rows]
    summary = {"transport": args.transport, "kills": len(rows), "burners": args.burners,
               "probe_max_ms": max((x["probe_max_ms"] for x in rows), default=None),
               "kills_with_others_late_over_100ms_and_probe_under_50ms": sum(
                   1 for x in rows if (x["others_late_max_ms"] or 0) > 100.0
                   and x["probe_max_ms"] < 50.0),
               "others_late_max_ms": max(late_all) if late_all else None,
               "kills_with_others_late_over_100ms": sum(1 for x in late_all if x > 100.0),
               "hears_max_s": max((h for h in hears if h is not None), default=None),
               "deaf_restarts": sum(1 for h in hears if h is None),
               "restarts_hearing_after_1s": sum(1 for h in hears if h is not None and h > 1.0),
               "shm_removed_by_cleanup": len(removed), "shm_left": left,
               "loadavg": [round(x, 2) for x in os.getloadavg()], "per_kill": rows}
    (out / "kills.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(f"bench_kills: {summary['kills']} kills ({args.transport}): other links late max "
          f"{summary['others_late_max_ms']} ms ({summary['kills_with_others_late_over_100ms']} "
          f"kills > 100 ms, {summary['kills_with_others_late_over_100ms_and_probe_under_50ms']}"
          f" of them while the platform probe saw < 50 ms; probe max "
          f"{summary['probe_max_ms']} ms); restarted nodes heard within {summary['hears_max_s']} s "
          f"({summary['deaf_restarts']} deaf, {summary['restarts_hearing_after_1s']} > 1 s); "
          f"/dev/shm: {len(removed)} files of killed processes removed, {len(left)} left; "
          f"load {summary['loadavg']}", flush=True)
    print(f"bench_kills: results in {out / 'kills.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
