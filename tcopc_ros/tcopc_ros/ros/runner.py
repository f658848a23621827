"""The Python runner of a network run (``scripts/run_network.py``), in place of ROS 2 launch.

Layout of ``--out DIR`` (the same for ``scripts/run_network.sh``)::

    DIR/scenario.yaml          the scenario with the command-line overrides applied
    DIR/traces/                copies of its trace files (scenario.yaml names them relatively)
    DIR/params/<node>.yaml     --params-file of each process (tcopc_ros.ros.params)
    DIR/logs/<node>.log        stdout+stderr of each process
    DIR/logs/<node>.summary.json   what each process reports at exit
    DIR/bag/                   the rosbag2 recording (MCAP)
    DIR/run.json               status, exit codes, network figures

Exit status: 0 when every process exited 0 (a diverged run is a *reported*
result, ``status: diverged``); 1 if any process failed or the network did not
connect; 2 for a configuration error; 130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import ConfigError, TcopcError
from ..wire import topics as T
from .cpuwatch import CpuWindow
from .params import HUB, RECORDER, RELAY, parse_param_overrides, prepare_run, prepare_scenario
from .shmclean import ShmTracker
from .udpstats import UdpWatch

__all__ = ["main", "build_parser", "run", "stop_process", "network_figures", "fresh_domain_id",
           "domain_id_range"]

EXECUTABLES = {HUB: "hub_node", RELAY: "delay_relay", RECORDER: "recorder"}
HUB_FINISHED = "the hub finished"   # wait_connected: a hub that ended with status 0
MODULES = {"hub_node": "tcopc_ros.ros.hub_node", "remote_node": "tcopc_ros.ros.remote_node",
           "delay_relay": "tcopc_ros.ros.delay_relay", "recorder": "tcopc_ros.ros.recorder"}


def build_parser(prog: str = "run_network") -> argparse.ArgumentParser:
    """The runner's options; errors are one line (``run_network: error: --rate: expected ...``).

    ``--duration`` and ``--rate`` stay text here: :func:`prepare_scenario` converts and
    validates them with the scenario, so both runners report them the same way.
    """
    from ..console import OneLineParser, int_range, positive_float

    ap = OneLineParser(prog=prog, description="Run the TCoPC ROS 2 node network.")
    ap.add_argument("--scenario", default="paper-impulse", help="built-in name or YAML file")
    ap.add_argument("--controller", choices=("tcopc", "tdpa", "tdpn", "wave", "none"))
    ap.add_argument("--q", help="diagonal of Q, e.g. 1,1e-4,1")
    ap.add_argument("--duration", help="run length, s")
    ap.add_argument("--rate", help="hub rate, Hz (dt = 1/rate)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--namespace", default=T.DEFAULT_NAMESPACE, type=_namespace,
                    help="ROS namespace of every process (default /tcopc)")
    ap.add_argument("--record-links", action="store_true",
                    help="also record the four link topics of every link (relay/log holds "
                    "every sample's values without them)")
    ap.add_argument("--connect-timeout", type=positive_float("--connect-timeout"), default=60.0)
    ap.add_argument("--stop-timeout", type=positive_float("--stop-timeout"), default=5.0)
    ap.add_argument("--rt-priority", type=int_range("--rt-priority", 0, 99),
                    default=DEFAULT_RT_PRIORITY,
                    help="SCHED_FIFO priority for hub, relay and remote nodes (default 10; "
                    "0: normal scheduling; falls back to normal when not permitted)")
    ap.add_argument("--no-fanout", action="store_true",
                    help="the hub publishes y on every link's cmd_out instead of once on "
                    "hub/cmd_out for the relay to fan out (fan-out is used for the "
                    "controllers whose command is the same on every link: "
                    + ", ".join(T.FANOUT_CONTROLLERS) + ")")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override one parameter of one process, e.g. hub.force_limit=1e3 "
                    "(repeatable; the value is read as YAML)")
    ap.add_argument("--hosts", choices=("single", "netns"), default="single",
                    help="single: every process on this host over loopback (default); netns: "
                    "each process on its own emulated host (a network namespace; root only)")
    ap.add_argument("--only", type=_roles, metavar="ROLE[,ROLE...]",
                    help="start only these processes here (hub, delay_relay, recorder, node "
                    "names); the others run elsewhere on the same domain (docs/deploy.md)")
    ap.add_argument("--external", type=_roles, metavar="NAME[,NAME...]",
                    help="do not start these remote nodes: wait for them (nodes we did not "
                    "write, see docs/contract.md) and run with them")
    ap.add_argument("--discovery", choices=("localhost", "subnet"), default="localhost",
                    help="localhost: every process on this machine (default); subnet: a "
                    "deployment over several machines with --only (UDP, needs ROS_DOMAIN_ID "
                    "set the same on every machine; docs/deploy.md)")
    ap.add_argument("--strict-graph", action="store_true",
                    help="on an intrusion (an unexpected publisher on a link topic) hold the "
                    "hub and stop the run (exit 3)")
    ap.add_argument("--transport", choices=tuple(TRANSPORT_PROFILES), default=DEFAULT_TRANSPORT,
                    help="one host: udp (default; UDP on 127.0.0.1 only) or shm (Fast DDS "
                    "shared memory, the transport before issue 18; see docs/ros.md)")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    return ap


def _roles(text: str) -> list[str]:
    """argparse type of ``--only`` and ``--external``: comma-separated process names."""
    names = [t for t in text.split(",") if t]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated process names, got {text!r}")
    return names


def _namespace(text: str) -> str:
    """argparse type of ``--namespace``: an absolute ROS namespace such as ``/tcopc``."""
    import re

    if not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", text):
        raise argparse.ArgumentTypeError(
            f"--namespace: expected an absolute ROS namespace such as /tcopc, got {text!r}")
    return text


def rt_priority_for(node: str, base: int) -> int:
    """SCHED_FIFO priority of a process for ``--rt-priority base`` (0: normal scheduling).

    The hub ticks at base+2 and the relay releases at base+1, so neither waits for a
    remote node's step; remote nodes run at base; the recorder (bulk I/O, no deadline of
    its own) at base-1: below every node, above whatever else loads the machine, so it
    keeps up with the run. Same rule in scripts/run_network.sh.
    """
    if base <= 0:
        return 0
    return max(1, min(99, base + {HUB: 2, RELAY: 1, RECORDER: -1}.get(node, 0)))


def domain_id_range() -> tuple[int, int]:
    """The domain ids a run may pick: ``TCOPC_DOMAIN_IDS=LO-HI`` (within 1..101), else 1..101.

    Separate ranges keep concurrent test suites or benchmarks on one machine apart.
    """
    text = os.environ.get("TCOPC_DOMAIN_IDS", "")
    lo_text, _, hi_text = text.partition("-")
    try:
        lo, hi = int(lo_text), int(hi_text)
    except ValueError:
        return 1, 101
    return (lo, hi) if 1 <= lo <= hi <= 101 else (1, 101)


def fresh_domain_id() -> int:
    """A random domain id in :func:`domain_id_range` (1..101 by default)."""
    lo, hi = domain_id_range()
    return random.SystemRandom().randint(lo, hi)


#: The Fast DDS profile of each one-host transport (``--transport``): UDP on 127.0.0.1, the
#: default, or shared memory (with UDP on 127.0.0.1 next to it). See docs/ros.md, "Timing and
#: performance".
TRANSPORT_PROFILES = {"udp": "fastdds_localhost_udp.xml", "shm": "fastdds_tcopc.xml"}
DEFAULT_TRANSPORT = "udp"


#: ``--rt-priority`` default: hub 12, relay 11, remote nodes 10, recorder 9, and the Fast DDS
#: reception threads of every process 8 (:func:`rx_priority_for`, the profiles' value).
DEFAULT_RT_PRIORITY = 10
#: The SCHED_FIFO priority the package's profiles give Fast DDS reception threads.
PROFILE_RX_PRIORITY = 8
#: A thread-settings block of the profiles (reception, timed events, builtin sender threads).
_RT_BLOCK = re.compile(r"[ \t]*<(\w+)>\s*<scheduling_policy>1</scheduling_policy>\s*"
                       r"<priority>(\d+)</priority>\s*</\1>\n?")


def rx_priority_for(base: int) -> int:
    """SCHED_FIFO priority of the Fast DDS reception, timed-event and builtin-sender threads
    for ``--rt-priority base`` (0: normal scheduling): base-2, below every loop (the
    recorder's base-1) and above every normal-priority process, so a CPU burner cannot starve
    the receive path (a starved receive thread overflows its UDP socket) or discovery (a
    restarted process is heard late), and a flood of datagrams cannot starve a loop."""
    return 0 if base <= 0 else max(1, min(99, base - 2))


def fastdds_profile(name: str = TRANSPORT_PROFILES[DEFAULT_TRANSPORT],
                    rt_priority: int = DEFAULT_RT_PRIORITY) -> Path | None:
    """A Fast DDS profile of the package (``config/<name>``), source tree or installed.

    The default is the profile of the default one-host transport (UDP on 127.0.0.1). The
    package's files give the reception threads :data:`PROFILE_RX_PRIORITY`; for another
    ``rt_priority`` a copy with :func:`rx_priority_for` (normal scheduling for 0) is written
    to a folder of the user's in the temporary directory and returned."""
    here = Path(__file__).resolve()
    for cand in (here.parents[2] / "config" / name,
                 here.parents[5] / "share" / "tcopc_ros" / "config" / name
                 if len(here.parents) > 5 else None):
        if cand is not None and cand.is_file():
            rx = rx_priority_for(rt_priority) if realtime_permitted() else 0
            return cand if rx == PROFILE_RX_PRIORITY else _profile_copy(cand, rx)
    return None


def realtime_permitted() -> bool:
    """Whether this process may use SCHED_FIFO (tried on the calling thread and undone): where
    it may not, the profiles ask for normal reception threads (Fast DDS would log an error
    for each thread it cannot raise)."""
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, old[0], old[1])
        return True
    except (OSError, AttributeError):
        return False


def _package_profile(path: str) -> str | None:
    """The package profile's name (``fastdds_localhost_udp.xml``) when ``path`` is one of the
    package's profiles or a copy :func:`fastdds_profile` wrote; else None."""
    if not path:
        return None
    p = Path(path)
    own = fastdds_profile(p.name, PROFILE_RX_PRIORITY + 2) if p.suffix == ".xml" else None
    if own is not None and own.resolve() == p.resolve():
        return p.name
    m = re.fullmatch(r"(fastdds_\w+)-rx\d+\.xml", p.name)
    if m and p.parent.name == f"tcopc_fastdds-{os.getuid()}":
        return f"{m.group(1)}.xml"
    return None


def _profile_copy(base: Path, rx: int) -> Path:
    text = base.read_text(encoding="utf-8")

    def block(m: re.Match) -> str:
        return "" if rx == 0 else m.group(0).replace(f"<priority>{m.group(2)}</priority>",
                                                     f"<priority>{rx}</priority>")

    text = _RT_BLOCK.sub(block, text)
    folder = Path(tempfile.gettempdir()) / f"tcopc_fastdds-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    dest = folder / f"{base.stem}-rx{rx}.xml"
    if not dest.is_file() or dest.read_text(encoding="utf-8") != text:
        tmp = folder / f".{dest.name}.{os.getpid()}"
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, dest)       # concurrent runners never read a half-written file
    return dest


def ros_env(domain_id: int | None = None, transport: str = DEFAULT_TRANSPORT,
            rt_priority: int = DEFAULT_RT_PRIORITY) -> dict:
    """The environment of a run's processes on this host (``transport``: ``udp`` or ``shm``,
    the Fast DDS profile of :data:`TRANSPORT_PROFILES` unless the user set one; its
    reception threads at :func:`rx_priority_for` ``rt_priority``)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    lo, hi = domain_id_range()
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif not env.get("ROS_DOMAIN_ID") or not (
            env["ROS_DOMAIN_ID"].isdigit() and lo <= int(env["ROS_DOMAIN_ID"]) <= hi):
        # none given, or one outside TCOPC_DOMAIN_IDS (e.g. set before the range was)
        env["ROS_DOMAIN_ID"] = str(fresh_domain_id())
    for key in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        # one of the package's own profiles (e.g. set by a test harness) follows rt_priority:
        # its Fast DDS threads must not run at real-time priority above normal-priority loops
        name = _package_profile(env.get(key, ""))
        if name is not None:
            env[key] = str(fastdds_profile(name, rt_priority) or env[key])
    if "FASTDDS_DEFAULT_PROFILES_FILE" not in env and "FASTRTPS_DEFAULT_PROFILES_FILE" not in env \
            and env.get("TCOPC_FASTDDS_PROFILE", "1") != "0":
        profile = fastdds_profile(TRANSPORT_PROFILES[transport], rt_priority)
        if profile is not None:
            # Fast DDS 2.x (Jazzy) reads FASTRTPS_…, Fast DDS 3.x FASTDDS_…
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
            env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS")
    # tiny matrices only: no (spinning) BLAS worker threads next to the real-time loops
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    # nodes stop when the runner is gone, even if it was killed with SIGKILL
    env["TCOPC_EXIT_WITH_PARENT"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> tuple[int, str]:
    """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout`` s; (returncode, how)."""
    if proc.poll() is not None:
        return proc.returncode, "exited"
    for sig, how in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM"),
                     (signal.SIGKILL, "SIGKILL")):
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=timeout)
            return proc.returncode, how
        except subprocess.TimeoutExpired:
            continue
    proc.wait()
    return proc.returncode, "SIGKILL"


def last_error_line(log: Path) -> str:
    """The last ``error:`` line a process wrote to its log (its one-line reason), or ''."""
    try:
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    for line in reversed(lines):
        if " error: " in line or line.startswith("error: "):
            return line.strip()[:300]
    return ""


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def network_figures(out: Path, names: list[str]) -> dict:
    """Loss and timing figures from the processes' summaries.

    Per link and direction: ``sent`` (by the hub or node), ``received`` (by the node or
    hub), ``stale`` (dropped by the relay's newest-wins policy), ``injected`` (dropped by
    an injected fault: loss model or silence window, see docs/faults.md) and ``lost``:
    what vanished otherwise — the network's loss, which must be 0 on loopback. A
    direction whose sender or receiver left no summary here (an external node, a process
    on another machine) has ``None`` counts and is not in the totals (``unobserved``).
    """
    logs = out / "logs"
    hub = _read_json(logs / f"{HUB}.summary.json")
    relay = _read_json(logs / f"{RELAY}.summary.json")
    fig: dict = {"hub_ticks_per_s": hub.get("ticks_per_s"),
                 "hub_period_p99": hub.get("period_p99"),
                 "hub_period_max": hub.get("period_max"),
                 "hub_overruns": hub.get("overruns"),
                 "relay_lateness_p99": relay.get("lateness_p99"),
                 "relay_lateness_max": relay.get("lateness_max"),
                 "links": {}, "unobserved": []}
    streams = 2 * len(names)

    def relay_count(key: str, k: int) -> int:
        values = relay.get(key) or [0] * streams
        return int(values[k]) if k < len(values) else 0

    sent_total = lost_total = injected_total = 0
    recv_hub = hub.get("received_per_link") or [0] * len(names)
    after_hub = hub.get("received_after_end") or [0] * len(names)
    for i, name in enumerate(names):
        rem = _read_json(logs / f"{name}.summary.json")
        counts = {
            "forward": (hub.get("sent_per_link") if hub else None,
                        rem.get("received") if rem else None),
            "backward": (rem.get("published") if rem else None,
                         int(recv_hub[i]) + int(after_hub[i]) if hub else None),
        }
        entry = {}
        for d, (direction, (sent, received)) in enumerate(counts.items()):
            k = 2 * i + d
            stale = relay_count("stale_dropped", k)
            injected = relay_count("fault_dropped", k)
            if sent is None or received is None:
                lost = None
                fig["unobserved"].append(f"{name}/{direction}")
            else:
                sent, received = int(sent), int(received)
                lost = max(0, sent - received - stale - injected)
                sent_total += sent
                lost_total += lost
                injected_total += injected
            entry.update({f"{direction}_sent": sent, f"{direction}_received": received,
                          f"{direction}_stale": stale, f"{direction}_injected": injected,
                          f"{direction}_lost": lost})
        fig["links"][name] = entry
    fig["messages_sent"] = sent_total
    fig["messages_lost"] = lost_total
    fig["messages_dropped_by_injected_faults"] = injected_total
    fig["loss_percent"] = 100.0 * lost_total / sent_total if sent_total else None
    return fig


def loss_text(figures: dict) -> str:
    """The loss of :func:`network_figures` for the result line: ``loss 0.0 %``, or which
    directions it could not be counted on here (their sender's or receiver's summary is on
    another machine, ``--only``/``--external``)."""
    lp, unobserved = figures.get("loss_percent"), figures.get("unobserved") or []
    if lp is None:
        return ("loss not measured here (no counts for " + ", ".join(unobserved) + ")"
                if unobserved else "loss not measured (nothing sent)")
    text = f"loss {round(lp, 3)} %"
    return text + (f" (not counted here: {', '.join(unobserved)})" if unobserved else "")


def intrusion_report(out: Path) -> dict:
    """Intrusions and foreign samples the hub, the relay and the nodes reported."""
    logs = out / "logs"
    report: dict = {"by_process": {}, "foreign_samples": {}, "total": 0}
    for f in sorted(logs.glob("*.summary.json")):
        data = _read_json(f)
        node = f.name.split(".")[0]
        events = data.get("intrusions") or []
        if events:
            report["by_process"][node] = events
        foreign = data.get("foreign_per_link", data.get("foreign"))
        if foreign:
            report["foreign_samples"][node] = foreign
    seen = {(e.get("topic"), e.get("gid")) for events in report["by_process"].values()
            for e in events}
    report["total"] = len(seen)
    return report


#: Runner exit status when the hub stopped the run for an intrusion (``--strict-graph``).
EXIT_INTRUSION = 3


def plan_roles(names: list[str], only: list[str] | None, external: list[str] | None,
               ) -> tuple[list[str], list[str]]:
    """(processes to start here, in start order; nodes that are external). ConfigError
    for a name that is not a process of the run."""
    processes = [RECORDER, RELAY, *names, HUB]
    for option, given, allowed in (("--only", only, processes), ("--external", external, names)):
        for name in given or []:
            if name not in allowed:
                raise ConfigError(option, "process names of this run: " + ", ".join(allowed),
                                  name)
    external = list(external or [])
    here = [p for p in processes if p not in external and (only is None or p in only)]
    return here, external


def _process_env(env: dict, node: str, rt_priority: int) -> dict:
    penv = dict(env)
    prio = rt_priority_for(node, rt_priority)
    if prio:
        penv["TCOPC_RT_PRIORITY"] = str(prio)
    return penv


def _udp_env(env: dict, rt_priority: int = DEFAULT_RT_PRIORITY) -> dict:
    """The environment of a run over a network (emulated hosts, or several machines):
    subnet discovery, UDP only."""
    env = dict(env)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    profile = fastdds_profile("fastdds_udp.xml", rt_priority)
    if profile is not None and env.get("TCOPC_FASTDDS_PROFILE", "1") != "0":
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = \
            str(profile)
    return env


def run(args, argv0: str = "run_network") -> int:
    out = Path(args.out)
    hosts = None
    try:
        sc = prepare_scenario(args.scenario, args.controller, args.q, args.duration, args.rate)
        here, external = plan_roles(sc.node_names, args.only, args.external)
        overrides = parse_param_overrides(args.set)
        if args.strict_graph:
            overrides.setdefault(HUB, {})["strict_graph"] = True
        if args.transport == "shm" and (args.hosts == "netns" or args.discovery == "subnet"):
            raise ConfigError("--transport", "udp with --hosts netns or --discovery subnet "
                              "(shared memory does not cross hosts)", "shm")
        if args.discovery == "subnet":
            if args.hosts == "netns":
                raise ConfigError("--discovery", "localhost with --hosts netns (the emulated "
                                  "hosts use their own subnet)", "subnet")
            if not os.environ.get("ROS_DOMAIN_ID", "").isdigit():
                raise ConfigError("ROS_DOMAIN_ID", "a domain id set in the environment (the "
                                  "same on every machine of the deployment) with --discovery "
                                  "subnet", os.environ.get("ROS_DOMAIN_ID") or "nothing")
        if args.hosts == "netns":
            from .hosts import EmulatedHosts, check_supported, clean_stale

            check_supported()      # before anything is written
        paths = prepare_run(out, sc, record_links=args.record_links, overrides=overrides,
                            external=external, fanout=not args.no_fanout)
        if args.hosts == "netns":
            stale = clean_stale()
            if stale:
                print(f"{argv0}: removed {len(stale)} namespaces left by a runner that died",
                      flush=True)
            hosts = EmulatedHosts([*here, "runner"])
            hosts.create()
    except TcopcError as exc:
        print(f"{argv0}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    try:
        return _run(args, argv0, out, sc, paths, here, external, hosts)
    finally:
        if hosts is not None:
            hosts.destroy()


def _run(args, argv0, out, sc, paths, here, external, hosts) -> int:
    env = ros_env(transport=args.transport, rt_priority=args.rt_priority)
    if hosts is not None or args.discovery == "subnet":
        env = _udp_env(env, args.rt_priority)
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "RMW_FASTRTPS_PUBLICATION_MODE",
                "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        if key in env:
            os.environ[key] = env[key]     # the runner's own monitor node
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    names = sc.node_names
    procs: dict[str, subprocess.Popen] = {}
    log_files = {}
    interrupted = {"sig": None}

    def on_signal(signum, _frame):
        interrupted["sig"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    codes: dict[str, int] = {}
    stopped_how: dict[str, str] = {}
    reason = ""
    monitor = None
    cpu_window = None
    shm_removed: list[str] = []
    connect_s = None
    own_netns = None
    hub_status = None
    shm = ShmTracker()
    udp = UdpWatch()
    t_start = time.monotonic()
    try:
        for node in here:
            exe = EXECUTABLES.get(node, "remote_node")
            cmd = [sys.executable, "-m", MODULES[exe], "--ros-args",
                   "-r", f"__ns:={args.namespace}", "-r", f"__node:={node}",
                   "--params-file", str(paths[node])]
            if hosts is not None:
                cmd = hosts.prefix(node) + cmd
            log_files[node] = open(out / "logs" / f"{node}.log", "wb")  # noqa: SIM115
            procs[node] = subprocess.Popen(cmd, stdout=log_files[node], stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL,
                                           env=_process_env(env, node, args.rt_priority),
                                           start_new_session=True)
        if hosts is not None:
            own_netns = os.open("/proc/self/ns/net", os.O_RDONLY)
            hosts.enter("runner")          # this thread's monitor node joins the runner host
        from .graph import Monitor  # rclpy only now (after the environment is set)

        monitor = Monitor(args.namespace)

        last_track = [0.0]

        def alive() -> str | None:
            now = time.monotonic()
            if now - last_track[0] >= 0.5:
                # learn each process's /dev/shm files while it starts: one that dies during
                # start-up leaves them behind, and the clean-up removes only known files
                last_track[0] = now
                shm.track(p.pid for p in procs.values() if p.poll() is None)
            if interrupted["sig"]:
                return "interrupted"
            if HUB in procs and procs[HUB].poll() == 0:
                # the hub runs only after its own endpoint check: a hub that already ended
                # well had a connected network (a short run on a loaded machine can finish
                # before this monitor has discovered everyone)
                return HUB_FINISHED
            for node, proc in procs.items():
                if proc.poll() is not None:
                    log = out / "logs" / (node + ".log")
                    said = last_error_line(log)
                    return f"{node} exited with status {proc.returncode} during start-up" \
                           + (f": {said}" if said else "") + f" (see {log})"
            return None

        if external:
            print(f"{argv0}: waiting for the external node(s) {', '.join(external)} "
                  f"(up to {args.connect_timeout:g} s; see docs/contract.md)", flush=True)
        why = monitor.wait_connected([RECORDER, RELAY, *names, HUB], args.connect_timeout,
                                     alive)
        connect_s = time.monotonic() - t_start
        if why == HUB_FINISHED:
            why = None
        shm.track(p.pid for p in procs.values())
        (out / "logs" / "graph.log").write_text(f"graph: {why}\n" if why else "graph: connected\n",
                                                encoding="utf-8")
        if why:
            reason = why
            print(f"{argv0}: network did not connect: {why}", file=sys.stderr)
        else:
            print(f"{argv0}: network connected ({len(procs)} processes here"
                  + (f" on {len(procs)} emulated hosts" if hosts is not None else "")
                  + f", domain {env['ROS_DOMAIN_ID']}, {connect_s:.1f} s); running "
                  f"{sc.name} with {sc.controller.kind} for {sc.duration:g} s at "
                  f"{1 / sc.dt:g} Hz", flush=True)
            t0 = float((monitor.info or {}).get("t0_monotonic") or time.monotonic())
            cpu_window = CpuWindow({n: p.pid for n, p in procs.items()})
            cpu_window.schedule(t0, t0 + sc.duration)
            reason = _follow(args, sc, procs, monitor, interrupted, shm, udp)
            hub_status = monitor.hub.get("status")
    finally:
        # the files of every process still running: a process that must be killed below
        # leaves them behind
        shm.track(p.pid for p in procs.values() if p.poll() is None)
        udp.track({n: p.pid for n, p in procs.items() if p.poll() is None})
        for node in [HUB, *names, RELAY, RECORDER]:
            if node in procs:
                codes[node], stopped_how[node] = stop_process(procs[node], args.stop_timeout)
        for f in log_files.values():
            f.close()
        if monitor is not None:
            monitor.close()
        shm_removed = shm.cleanup()     # what processes that were killed left in /dev/shm
        if own_netns is not None:
            import ctypes

            ctypes.CDLL(None).setns(own_netns, 0x40000000)   # back to where we came from
            os.close(own_netns)
        if cpu_window is not None:
            cpu_window.stop()
        for s, h in old.items():
            signal.signal(s, h)
    extra = {"connect_s": connect_s, "started_here": here, "external": external,
             "cpu_window": cpu_window.report(1.0 / sc.dt, len(names)) if cpu_window else None,
             "hosts": hosts_report(hosts, args.transport),
             "intrusions": intrusion_report(out), "hub_status": hub_status,
             "shm_files_owned": len(shm.seen), "shm_files_removed": shm_removed,
             "shm_files_left": shm.leftovers(), "udp_sockets": udp.report()}
    return finish(out, sc, codes, stopped_how, reason, bool(interrupted["sig"]),
                  int(env["ROS_DOMAIN_ID"]), args.namespace, argv0, extra)


def hosts_report(hosts, transport: str = DEFAULT_TRANSPORT) -> dict:
    """run.json's ``hosts``: where each process ran, the transport, the traffic per host."""
    if hosts is None:
        what = {"udp": "UDP on 127.0.0.1 only",
                "shm": "Fast DDS shared memory (and UDP on 127.0.0.1)"}[transport]
        return {"mode": "single", "host": socket.gethostname(), "transport_option": transport,
                "transport": f"{what}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"}
    return hosts.describe()


def _follow(args, sc, procs, monitor, interrupted, shm: ShmTracker,
            udp: UdpWatch | None = None) -> str:
    """Show progress until the run ends; the reason it ended early ('' if it did not)."""
    deadline = time.monotonic() + sc.duration + 30.0 + args.connect_timeout
    last_print = last_track = 0.0
    tty = sys.stdout.isatty()
    reason = ""
    hub_here = HUB in procs
    while True:
        if hub_here and procs[HUB].poll() is not None:
            break
        if not hub_here and monitor.hub.get("status") in T.FINAL_HUB_STATUSES:
            break
        if interrupted["sig"]:
            reason = "interrupted"
            break
        if time.monotonic() > deadline:
            reason = "hub did not finish in time"
            break
        monitor.spin(0.2)
        other_dead = [n for n, p in procs.items() if n != HUB and p.poll() is not None]
        if other_dead:
            reason = f"{other_dead[0]} exited early with status " \
                     f"{procs[other_dead[0]].returncode}"
            break
        now = time.monotonic()
        if now - last_track >= 1.0:
            last_track = now
            shm.track(p.pid for p in procs.values() if p.poll() is None)
            if udp is not None:
                udp.track({n: p.pid for n, p in procs.items() if p.poll() is None})
        if not args.quiet and now - last_print >= (0.5 if tty else 2.0):
            last_print = now
            h = monitor.hub
            intr = h.get("intrusions_per_link", "[]")
            line = (f"  step {h.get('step', '0')}/{sc.steps}  energy "
                    f"{h.get('energy', '-')} J  min {h.get('min_energy', '-')} J  "
                    f"[{h.get('status', 'starting')}]"
                    + (f"  INTRUSIONS {intr}" if intr not in ("[]", "[0]") and
                       any(c not in "[]0., " for c in intr) else ""))
            print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", flush=True)
    if tty and not args.quiet:
        print()
    return reason


def finish(out: Path, sc, codes: dict, stopped_how: dict, reason: str, interrupted: bool,
           domain_id: int, namespace: str, argv0: str, extra: dict | None = None) -> int:
    """Write ``run.json``, print the result, return the runner's exit status.

    ``extra`` adds keys to ``run.json`` (the Python runner's ``connect_s``, ``cpu_window``,
    ``hosts``, ``intrusions``); ``extra["hub_status"]`` is the hub's final status as seen on
    ``/diagnostics`` when the hub ran on another machine (``--only``).
    """
    names = sc.node_names
    extra = dict(extra or {})
    hub_sum = _read_json(out / "logs" / f"{HUB}.summary.json") or \
        {"status": extra.pop("hub_status", None) or "failed"}
    extra.pop("hub_status", None)
    failed = {n: c for n, c in codes.items() if c != 0}
    if interrupted:
        status = "interrupted"
    elif reason:
        status = "failed"
    elif failed:
        status = "failed"
        reason = ", ".join(f"{n} exited {c}" for n, c in failed.items())
    else:
        status = hub_sum.get("status", "failed")
        if status == "intrusion":
            reason = hub_sum.get("intrusion_stop") or "an unexpected publisher on a link topic"
        elif status not in ("completed", "diverged"):
            reason = reason or f"hub status {status!r}"
            status = "failed"
    figures = network_figures(out, names)
    run_info = {"status": status, "reason": reason, "scenario": sc.name,
                "controller": sc.controller.kind, "q": sc.controller.q.diagonal().tolist(),
                "duration": sc.duration, "rate": 1 / sc.dt, "namespace": namespace,
                "domain_id": domain_id, "runner": argv0,
                "exit_codes": codes, "stopped_by": stopped_how,
                "diverged": bool(hub_sum.get("diverged")),
                "diverged_step": hub_sum.get("diverged_step"),
                "energy_min": hub_sum.get("energy_min"), "steps": hub_sum.get("steps"),
                "network": figures, "bag": str(out / "bag"), **extra}
    (out / "run.json").write_text(json.dumps(run_info, indent=2), encoding="utf-8")
    if status == "diverged":
        print(f"{argv0}: run DIVERGED at step {hub_sum.get('diverged_step')} (controller "
              f"{sc.controller.kind}); all processes stopped cleanly")
    elif status == "completed" and "steps" not in hub_sum:
        print(f"{argv0}: completed (the hub ran elsewhere; its figures are in its run folder)")
    elif status == "completed":
        print(f"{argv0}: completed {hub_sum.get('steps')} steps, min energy "
              f"{hub_sum.get('energy_min'):.4g} J, hub {figures['hub_ticks_per_s']:.1f} ticks/s, "
              f"{loss_text(figures)}")
    elif status == "intrusion":
        print(f"{argv0}: run STOPPED for an intrusion (--strict-graph): {reason}; the hub was "
              "held (y = 0)", file=sys.stderr)
    else:
        print(f"{argv0}: run {status}: {reason}", file=sys.stderr)
    dropped = {n: r["drops"] for n, r in (extra.get("udp_sockets") or {}).items()
               if r.get("drops")}
    if dropped:
        print(f"{argv0}: WARNING: UDP receive queues overflowed (datagrams dropped by the "
              "kernel: " + ", ".join(f"{n} {d}" for n, d in dropped.items()) + "): a "
              "receive thread got no CPU for too long (see run.json 'udp_sockets')",
              file=sys.stderr)
    intrusions = (extra.get("intrusions") or {}).get("total")
    if intrusions:
        print(f"{argv0}: WARNING: {intrusions} unexpected publisher(s) on link topics "
              "(see run.json 'intrusions')", file=sys.stderr)
    print(f"{argv0}: output in {out}")
    if status == "interrupted":
        return 130
    if status == "intrusion":
        return EXIT_INTRUSION
    return 0 if status in ("completed", "diverged") else 1


def report_main(argv: list[str] | None = None) -> int:
    """``python -m tcopc_ros.ros.runner report --out DIR --codes hub=0,...`` (shell runner)."""
    ap = argparse.ArgumentParser(prog="python -m tcopc_ros.ros.runner report")
    ap.add_argument("--out", required=True)
    ap.add_argument("--codes", default="", help="node=code[:how],...")
    ap.add_argument("--reason", default="")
    ap.add_argument("--interrupted", action="store_true")
    ap.add_argument("--domain-id", type=int, default=0)
    ap.add_argument("--namespace", default=T.DEFAULT_NAMESPACE)
    ap.add_argument("--runner", default="run_network.sh")
    ap.add_argument("--hosts-token", default="", help="the emulated hosts of the run (netns)")
    ap.add_argument("--started", default="", help="processes started here, comma-separated")
    ap.add_argument("--external", default="", help="external nodes, comma-separated")
    ap.add_argument("--transport", choices=tuple(TRANSPORT_PROFILES), default=DEFAULT_TRANSPORT)
    a = ap.parse_args(argv)
    out = Path(a.out)
    from ..scenario import load_scenario

    try:
        sc = load_scenario(str(out / "scenario.yaml"))
    except TcopcError as exc:
        print(f"{a.runner}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    codes, how = {}, {}
    for item in filter(None, a.codes.split(",")):
        node, _, rest = item.partition("=")
        code, _, h = rest.partition(":")
        codes[node] = int(code)
        how[node] = h or "exited"
    hosts = None
    if a.hosts_token:
        from .hosts import EmulatedHosts

        hosts = EmulatedHosts.from_token(a.hosts_token)
    extra = {"started_here": [n for n in a.started.split(",") if n],
             "external": [n for n in a.external.split(",") if n],
             "hosts": hosts_report(hosts, a.transport), "intrusions": intrusion_report(out)}
    return finish(out, sc, codes, how, a.reason, a.interrupted, a.domain_id, a.namespace,
                  a.runner, extra)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["report"]:
        return report_main(argv[1:])
    args = build_parser().parse_args(argv)
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
