"""Network faults the node network must survive (issue 5): short TCoPC paper-impulse runs.

Each test checks, on the recording: the closed-loop energy is >= 0 at every hub step
(TCoPC's guarantee); the hub's discrete time never skips a step; no process crashed
(exit codes, no traceback in any log); the bag reads; and the fault is visible in
the recording (relay/log status codes, ``fresh`` flags, held forces, hub summary).
Then ``tcopc_analyze`` (:func:`tcopc_ros.analysis.analyze`) must hold every invariant
(exit 0: it recomputes the energy and checks E >= 0 at every step) and its report's
``faults`` section must show the fault with the figures the test measured itself.

Five network runs, one at a time: loss (runner, ``--set`` faults), timing faults
(jitter, delay spike, silence; runner), a remote node SIGKILLed and restarted, the
relay SIGKILLed and restarted plus a second recorder SIGKILLed (processes started
here), CPU starvation (runner + two busy-loop processes). Every process gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no ROS_LOCALHOST_ONLY and a run-specific
ROS_DOMAIN_ID in 1..100.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosenv import next_domain_id
from rosenv import ros_env as ros_test_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"
NS = "/tcopc"

#: SCHED_FIFO base priority of the runs (the runners' --rt-priority). Default 0: normal
#: scheduling — the faults are about the guarantee, not timing, and on a shared 2-core
#: machine the real-time processes of concurrent runs starve each other's start-up.
RT_PRIORITY = int(os.environ.get("TCOPC_TEST_RT_PRIORITY", "0"))

#: nice value of the two CPU burners and of their scheduling (auto)groups (negative needs
#: root; ignored otherwise): -10 gives each burner ~9x the CPU weight of a normal process,
#: so the hub's ticks are late for the 3 s of the run.
BURNER_NICE = int(os.environ.get("TCOPC_TEST_BURNER_NICE", "-10"))

SEED = 42
LOSS_SETS = {  # (link index, direction) -> relay parameter overrides
    (0, 0): ["fault.node1.forward.loss=0.1"],
    (0, 1): ["fault.node1.backward.loss=0.5"],
    (1, 1): ["fault.node2.backward.loss=0.9"],
    (2, 1): ["fault.node3.backward.ge=[0.05, 0.2]"],     # mean loss 0.2, bursts of 5
}
JITTER = 0.005                     # node1, both directions: uniform in [0, 5 ms]
SPIKE = (1.6, 2.2, 2.0)            # node2 backward: +2 s for samples sent in [1.6, 2.2) s
#: Slack for "nothing arrived since" checks: the hub takes a sample at its first tick after
#: the relay published it, but under CPU load relay releases and DDS delivery come late.
SLACK = 0.2
SILENCE = (1.5, 2.5)               # node3 backward: link down in [1.5, 2.5) s
#: The paper-impulse hub is braked (held, y = 0) once the impulse response has been
#: stopped (~0.2 s): a fault later than that meets a hub at rest. The timing and kill runs
#: therefore move the operator's impulse into the fault (hub.input_time), so the hub is
#: moving while it holds the missing forces (spike and silence both cover 1.9-2.1 s; the
#: kills happen at KILL_AT and the node/relay is started again at RESTART_AT, run time, so
#: that the outage covers the impulse however fast the restart is).
IMPULSE_AT = 1.9
KILL_AT, RESTART_AT = IMPULSE_AT - 0.5, IMPULSE_AT + 0.4


# ------------------------------------------------------------------ helpers
def _env() -> dict:
    return ros_test_env(RCUTILS_LOGGING_BUFFERED_STREAM="0")


def _run_network(out: Path, duration: float, sets: list[str], extra: tuple = (),
                 timeout: float = 300.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(RUN_PY), "--scenario", "paper-impulse", "--controller", "tcopc",
           "--duration", str(duration), "--out", str(out), "--quiet", "--stop-timeout", "15",
           "--rt-priority", str(RT_PRIORITY), "--record-links", *extra]
    # the fault runs record the link topics too (the full recording, one option away):
    # the recorder's own counts prove it lost nothing, independently of the relay's log
    for s in sets:
        cmd += ["--set", s]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_env(),
                          cwd=ROOT)


def _no_traceback(out: Path) -> None:
    for log in (out / "logs").glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}:\n{text[-2000:]}"
        assert "internal error" not in text, f"{log.name}:\n{text[-2000:]}"


def _summary(out: Path, node: str) -> dict:
    return json.loads((out / "logs" / f"{node}.summary.json").read_text())


def _check_guarantee(st: dict, steps: int | None = None) -> None:
    """Energy >= 0 at every recorded hub step; the steps are 0..N-1 without a gap."""
    n = st["step"][:, 0]
    np.testing.assert_array_equal(n, np.arange(n.size))
    if steps is not None:
        assert n.size == steps, (n.size, steps)
    energy = st["energy"][:, 0]
    assert np.all(np.isfinite(energy))
    assert energy.min() >= -1e-9, energy.min()
    assert not np.any(st["diverged"])
    assert np.all(st["alpha"] >= 0)


_RECORDINGS: dict = {}


def _read(bag: Path):
    """read_recording, once per bag (several tests check the same run)."""
    from tcopc_ros.wire.bag.recording import read_recording

    key = str(bag)
    if key not in _RECORDINGS:
        _RECORDINGS[key] = read_recording(bag)
    return _RECORDINGS[key]


def _commands_recorded(rec, name: str) -> int:
    """Commands of link ``name`` in the bag: its cmd_out, or hub/cmd_out (command fan-out:
    one message for every link)."""
    return rec.counts.get(f"{NS}/link/{name}/cmd_out", rec.counts.get(f"{NS}/hub/cmd_out", 0))


def _check_runner_run(out: Path, res: subprocess.CompletedProcess):
    """A runner run: completed, every exit code 0, no traceback, the bag complete."""
    assert res.returncode == 0, res.stdout + res.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed", run
    assert all(c == 0 for c in run["exit_codes"].values()), run["exit_codes"]
    _no_traceback(out)
    rec = _read(out / "bag")
    _check_guarantee(rec.state, run["steps"])
    # the recorder was stopped with SIGINT: it lost nothing
    for name in rec.info["node_names"]:
        assert _commands_recorded(rec, name) == run["steps"]
    return run, rec


_ANALYSES: dict = {}


def _analysis(bag: Path, key: str | None = None, complete: bool = True) -> dict:
    """``tcopc_analyze`` on a run folder or bag (once per ``key``): its report.

    Exit 0 (3 for a recording that does not cover the whole run: ``complete=False``).
    """
    from tcopc_ros.analysis import analyze

    key = f"{bag}#{key}"   # per bag: a repeated test (pytest-repeat, reruns) analyses anew
    if key not in _ANALYSES:
        dest = bag.parent / f"{bag.name}.analysis{len(_ANALYSES)}"
        code = analyze([bag], dest, quiet=True, figures=False)
        report = json.loads((dest / "report.json").read_text())
        assert code == (0 if complete else 3), (report["invariants"]["failed"],
                                                report["faults"]["summary"],
                                                report["completion"])
        assert report["complete"] is complete
        assert report["invariants"]["hold"]
        _ANALYSES[key] = report
    return _ANALYSES[key]


def _outage_covers(g: dict, wall: np.ndarray, mask: np.ndarray) -> None:
    """The reported outage ``g`` spans every hub step the test found without fresh samples."""
    assert g is not None and mask.any()
    assert g["start_wall"] <= wall[mask].min() + 1e-9, (g, wall[mask].min())
    assert g["end_wall"] >= wall[mask].max() - 1e-9, (g, wall[mask].max())
    assert g["wall_duration"] >= _span(wall, mask) - 1e-9
    assert g["force_held"] and g["resumed"], g


def _stream(relay: np.ndarray, link: int, direction: int) -> np.ndarray:
    """relay/log rows of one link direction, by seq; the seq must run 0, 1, ... without gap."""
    rows = relay[(relay[:, 0] == link) & (relay[:, 1] == direction)]
    rows = rows[np.argsort(rows[:, 2], kind="stable")]
    np.testing.assert_array_equal(rows[:, 2], np.arange(rows.shape[0]))
    return rows


def _span(wall: np.ndarray, mask: np.ndarray) -> float:
    """Wall-clock span (s) of the hub steps selected by ``mask`` (0 if none)."""
    return float(np.ptp(wall[mask])) if mask.any() else 0.0


def _drained_after(wall: np.ndarray, t: float) -> np.ndarray:
    """Hub steps after the first one later than ``t`` (which took what was still queued).

    A hub descheduled across ``t`` takes the samples that arrived meanwhile at its next
    step, however late that is; from the step after it, only new samples can be fresh.
    """
    return np.concatenate([[False], wall[:-1] > t])


def _stream_any(relay: np.ndarray, link: int, direction: int) -> np.ndarray:
    """relay/log rows of one link direction (possibly from several relay instances)."""
    return relay[(relay[:, 0] == link) & (relay[:, 1] == direction)]


def _runs(mask: np.ndarray) -> np.ndarray:
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges[1::2] - edges[::2]


def _profiles(out: Path):
    from tcopc_ros.scenario import load_scenario

    sc = load_scenario(str(out / "scenario.yaml"))
    return [(spec.forward, spec.backward) for spec in sc.nodes]


def _relay_info(bag: Path) -> list[dict]:
    from rosbags.rosbag2 import Reader

    out = []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == f"{NS}/relay/info"]
        for _c, _t, data in reader.messages(connections=conns):
            n = int.from_bytes(data[4:8], "little")
            out.append(json.loads(bytes(data[8:8 + n - 1]).decode("utf-8")))
    return out


def _wait_for(path: Path, text: str, timeout: float, procs: list | None = None) -> float:
    """Wait until ``text`` appears in the file; return time.monotonic() when seen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return time.monotonic()
        for p in procs or []:
            assert p.poll() is None or p.returncode == 0, f"{p.args} exited {p.returncode}"
        time.sleep(0.02)
    raise AssertionError(f"'{text}' not in {path} after {timeout:g} s")


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    from tcopc_ros.ros.runner import stop_process

    return stop_process(proc, timeout)[0]


class Network:
    """The processes of one run, started here so they can be killed and restarted by PID."""

    def __init__(self, out: Path, duration: float, sets: list[str] = ()) -> None:
        from tcopc_ros.ros.params import parse_param_overrides, prepare_run, prepare_scenario
        from tcopc_ros.ros.runner import ros_env

        self.out = out
        sc = prepare_scenario("paper-impulse", "tcopc", None, duration, None)
        self.names = sc.node_names
        self.paths = prepare_run(out, sc, overrides=parse_param_overrides(list(sets)),
                                 record_links=True)
        # the runners' default transport (UDP on 127.0.0.1): killed and restarted processes
        # need no special profile (no shared-memory port to block on or to fail to open)
        self.env = ros_env(next_domain_id(), rt_priority=RT_PRIORITY)
        self.env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
        self.procs: dict[str, list[subprocess.Popen]] = {}
        self.logs: list = []
        from tcopc_ros.ros.shmclean import ShmTracker

        #: the shared-memory files of processes this network killed, removed by close()
        self.shm = ShmTracker()
        self.shm_left: list[str] = []

    def add_recorder(self, name: str, bag: str) -> None:
        """A second recorder process ``name`` writing ``bag`` (its own params file).

        The hub then waits for two recorders (``recorders``), both receiving from step 0.
        """
        from tcopc_ros.ros.params import HUB, RECORDER

        hub = yaml.safe_load(self.paths[HUB].read_text())
        next(iter(hub.values()))["ros__parameters"]["recorders"] = 2
        self.paths[HUB].write_text(yaml.safe_dump(hub))

        data = yaml.safe_load(self.paths[RECORDER].read_text())
        params = dict(next(iter(data.values()))["ros__parameters"])
        params["bag_path"] = str((self.out / bag).resolve())
        params["summary_file"] = str((self.out / "logs" / f"{name}.summary.json").resolve())
        path = self.out / "params" / f"{name}.yaml"
        path.write_text(yaml.safe_dump({f"/**/{name}": {"ros__parameters": params}}))
        self.paths[name] = path

    def log(self, node: str) -> Path:
        k = len(self.procs.get(node, []))
        return self.out / "logs" / (f"{node}.log" if k <= 1 else f"{node}.restart{k - 1}.log")

    def start(self, node: str) -> subprocess.Popen:
        from tcopc_ros.ros import runner
        from tcopc_ros.ros.params import HUB, RECORDER, RELAY

        exe = {HUB: "hub_node", RELAY: "delay_relay"}.get(node)
        if exe is None:
            exe = "recorder" if node.startswith(RECORDER) else "remote_node"
        env = dict(self.env)
        rt = getattr(runner, "rt_priority_for", None)
        prio = rt(node, RT_PRIORITY) if rt is not None else \
            (0 if exe == "recorder" else RT_PRIORITY)
        if prio:
            env["TCOPC_RT_PRIORITY"] = str(prio)
        k = len(self.procs.get(node, []))
        log_path = self.out / "logs" / (f"{node}.log" if k == 0 else f"{node}.restart{k}.log")
        fh = open(log_path, "wb")  # noqa: SIM115 - closed in close()
        self.logs.append(fh)
        cmd = [sys.executable, "-m", runner.MODULES[exe], "--ros-args", "-r", f"__ns:={NS}",
               "-r", f"__node:={node}", "--params-file", str(self.paths[node])]
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, cwd=ROOT,
                                start_new_session=True)
        self.procs.setdefault(node, []).append(proc)
        return proc

    def current(self, node: str) -> subprocess.Popen:
        return self.procs[node][-1]

    def kill(self, node: str) -> float:
        """SIGKILL the current instance of ``node``; time.monotonic() of the kill.

        What it had in /dev/shm (the segment rmw_fastrtps's shared-memory transport creates
        even though the profile never uses it) is left in place, as a crash leaves it;
        :meth:`close` removes it as the runner does, and the tests assert nothing is left.
        """
        proc = self.current(node)
        self.shm.track([proc.pid])
        t = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        return t

    def wait_running(self, timeout: float = 180.0) -> float:
        """Wait for the hub's first step; its monotonic start time (approximate)."""
        procs = [p for ps in self.procs.values() for p in ps]
        seen = _wait_for(self.out / "logs" / "hub.log", "running tcopc", timeout, procs)
        return seen + 0.3      # start_delay

    def close(self, sigterm: tuple[str, ...] = ()) -> dict[str, list[int]]:
        """Stop every process still running (hub, nodes, relay, recorders); their exit codes.

        Processes are stopped with SIGINT (then SIGTERM, SIGKILL after 10 s each); those
        named in ``sigterm`` get SIGTERM first.
        """
        order = ["hub", *self.names, "delay_relay"] + \
            sorted(n for n in self.procs if n.startswith("recorder"))
        codes: dict[str, list[int]] = {}
        self.shm.track(p.pid for ps in self.procs.values() for p in ps if p.poll() is None)
        for node in order:
            for proc in self.procs.get(node, []):
                if node in sigterm and proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
                    try:
                        proc.wait(timeout=10.0)
                    except subprocess.TimeoutExpired:
                        pass
                code = _stop(proc)
                codes.setdefault(node, []).append(code)
        for fh in self.logs:
            fh.close()
        # every process is gone: what the killed ones left in /dev/shm can go (only files
        # they owned whose lock nobody holds, and port segments nobody maps), as the runner
        # does
        self.shm.cleanup()
        self.shm_left = self.shm.leftovers()
        return codes


class LiveHub:
    """Follow ``hub/state`` in a recording while it is written (the recorder flushes a chunk
    every 0.25 s; :class:`tcopc_ros.wire.bag.mcap_scan.McapTail` reads the complete ones)."""

    def __init__(self, mcap: Path, m: int = 3, dof: int = 1) -> None:
        from tcopc_ros.wire.bag.mcap_scan import McapTail
        from tcopc_ros.wire.topics import state_size, state_slices

        self.tail = McapTail(mcap)
        self.sl = state_slices(m, dof)
        self.size = state_size(m, dof)
        self.t0: float | None = None
        self.wall: list[float] = []
        self.fresh: list[np.ndarray] = []

    def update(self) -> None:
        from tcopc_ros.wire.cdr import decode_f64

        for topic, _stamp, data in self.tail.poll():
            if topic == f"{NS}/hub/state":
                # one message holds the steps of ~10 ms as rows
                for row in decode_f64(data).reshape(-1, self.size):
                    self.wall.append(float(row[self.sl["wall_time"]][0]))
                    self.fresh.append(row[self.sl["fresh"]])
            elif topic == f"{NS}/run/info":
                n = int.from_bytes(data[4:8], "little")
                self.t0 = json.loads(bytes(data[8:8 + n - 1]))["t0_monotonic"]

    def wait_fresh(self, since: float, links: list[int], count: int, timeout: float) -> float:
        """Until each link has ``count`` fresh hub steps after monotonic time ``since``."""
        deadline = time.monotonic() + timeout
        got = None
        while time.monotonic() < deadline:
            self.update()
            if self.t0 is not None and self.wall:
                wall, fresh = np.asarray(self.wall), np.asarray(self.fresh)
                got = fresh[wall > since - self.t0][:, links].sum(axis=0)
                if np.all(got >= count):
                    return time.monotonic()
            time.sleep(0.25)
        raise AssertionError(f"links {links}: fresh steps {got} after {timeout:g} s")


def _t0(rec) -> float:
    return float(rec.info["t0_monotonic"])


# ------------------------------------------------------------- the runs
@pytest.fixture(scope="module")
def loss_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults") / "loss"
    sets = [f"delay_relay.{s}" for v in LOSS_SETS.values() for s in v]
    sets.append(f"delay_relay.fault.seed={SEED}")
    res = _run_network(out, 3.0, sets)
    return out, res


@pytest.fixture(scope="module")
def timing_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults") / "timing"
    sets = [f"delay_relay.fault.node1.forward.jitter={JITTER}",
            f"delay_relay.fault.node1.backward.jitter={JITTER}",
            f"delay_relay.fault.node2.backward.spikes=[{SPIKE[0]}, {SPIKE[1]}, {SPIKE[2]}]",
            f"delay_relay.fault.node3.backward.silence=[{SILENCE[0]}, {SILENCE[1]}]",
            f"hub.input_time={IMPULSE_AT}"]
    res = _run_network(out, 4.0, sets)
    return out, res


# ------------------------------------------------------------- packet loss
def test_bernoulli_loss_10_50_90_percent(loss_run):
    from tcopc_ros.core.faults import LOST, BernoulliLoss, FaultConfig, StreamFaults, stream_rng

    out, res = loss_run
    run, rec = _check_runner_run(out, res)
    relay = _summary(out, "delay_relay")
    for (i, d), p in (((0, 0), 0.1), ((0, 1), 0.5), ((1, 1), 0.9)):
        rows = _stream(rec.relay, i, d)
        lost = rows[:, 6] == 2.0
        n = rows.shape[0]
        assert n > 500, n
        rate = lost.mean()
        assert abs(rate - p) < 5 * np.sqrt(p * (1 - p) / n), (i, d, rate, p)
        # exactly the seeded model's sequence: replay it sample by sample
        replay = StreamFaults(FaultConfig(loss=BernoulliLoss(p)), stream_rng(SEED, i, d))
        expect = np.array([replay.apply(t, tg).status == LOST for t, tg in rows[:, 3:5]])
        np.testing.assert_array_equal(lost, expect)
        assert np.all(np.isnan(rows[lost, 5]))              # lost: never released
        assert relay["fault_lost"][2 * i + d] >= lost.sum()
    # the hub got exactly what the relay forwarded: no loss beyond the injected one
    hub = _summary(out, "hub")
    for i in range(3):
        got = hub["received_per_link"][i] + hub["received_after_end"][i]
        assert got == relay["forwarded"][2 * i + 1], (i, got, relay["forwarded"])
    # 90 % backward loss on node2: the hub got ~10 % of node2's forces (``fresh`` is per
    # tick, several samples can arrive in one tick, so it is counted from the summaries)
    sent2 = _summary(out, "node2")["published"]
    got2 = hub["received_per_link"][1] + hub["received_after_end"][1]
    assert 0.07 < got2 / sent2 < 0.13, (got2, sent2)
    # the recording names the faults it was made with
    info = _relay_info(out / "bag")
    assert info and info[0]["faults"]["node2/backward"]["loss"]["p"] == 0.9
    assert info[0]["fault_seed"] == SEED
    # ... and so does tcopc_analyze: injected faults, measured rates, no network loss
    r = _analysis(out)
    f = r["faults"]
    assert f["injected"]["source"] == "relay/info" and f["injected"]["fault_seed"] == SEED
    assert f["injected"]["faults"] == info[0]["faults"]
    names = rec.info["node_names"]
    for (i, d), p in (((0, 0), 0.1), ((0, 1), 0.5), ((1, 1), 0.9)):
        rows = _stream(rec.relay, i, d)
        lost = rows[:, 6] == 2.0
        e = f["streams"][names[i]][("forward", "backward")[d]]
        assert e["rows"] == rows.shape[0] and e["lost_injected"] == lost.sum()
        ls = e["loss"]
        assert (ls["configured_model"], ls["configured_rate"]) == ("bernoulli", p)
        assert ls["measured_rate"] == pytest.approx(lost.mean(), abs=1e-12)
        assert abs(ls["measured_rate"] - p) < 5 * ls["std_error"]
        assert ls["burst_max"] == _runs(lost).max()
        assert ls["burst_mean"] == pytest.approx(_runs(lost).mean())
        assert ls["expected_burst_mean"] == pytest.approx(1 / (1 - p))
        assert f"{names[i]} {('forward', 'backward')[d]} {100 * lost.mean():.1f} % injected " \
            "loss" in f["summary"]
    net = r["network"]
    assert net["messages_lost"] == 0 and net["loss_fraction"] == 0.0   # injected != network
    assert net["messages_lost_injected"] == int(np.isin(rec.relay[:, 6], (2.0, 3.0)).sum())
    assert net["loss"]["node2"]["backward"]["lost_by_injected_fault"] == \
        f["streams"]["node2"]["backward"]["lost_injected"]
    assert f["relay"]["restarts"] == 0 and not f["bag"]["recovered"]


def test_gilbert_elliott_bursty_loss(loss_run):
    from tcopc_ros.core.faults import (
        LOST,
        FaultConfig,
        GilbertElliottLoss,
        StreamFaults,
        stream_rng,
    )

    out, res = loss_run
    _run, rec = _check_runner_run(out, res)
    rows = _stream(rec.relay, 2, 1)
    lost = rows[:, 6] == 2.0
    replay = StreamFaults(FaultConfig(loss=GilbertElliottLoss(0.05, 0.2)), stream_rng(SEED, 2, 1))
    expect = np.array([replay.apply(t, tg).status == LOST for t, tg in rows[:, 3:5]])
    np.testing.assert_array_equal(lost, expect)
    assert 0.12 < lost.mean() < 0.28, lost.mean()          # stationary 0.2
    bursts = _runs(lost)
    assert 3.5 < bursts.mean() < 7.0, bursts.mean()        # mean burst 1/p_bg = 5 samples
    assert bursts.max() >= 10
    # while a burst lasts the hub holds node3's last force (fresh 0, force constant)
    st = rec.state
    f3, fr3 = st["forces_received"][:, 2], st["fresh"][:, 2]
    stale_steps = np.flatnonzero(fr3[1:] == 0) + 1
    np.testing.assert_array_equal(f3[stale_steps], f3[stale_steps - 1])
    # tcopc_analyze: the configured chain, the measured rate and the bursts
    ls = _analysis(out)["faults"]["streams"]["node3"]["backward"]["loss"]
    assert ls["configured_model"] == "gilbert_elliott"
    assert ls["configured_rate"] == pytest.approx(0.2) and ls["expected_burst_mean"] == 5.0
    assert ls["measured_rate"] == pytest.approx(lost.mean(), abs=1e-12)
    assert ls["bursts"] == bursts.size and ls["burst_max"] == bursts.max()
    assert ls["burst_mean"] == pytest.approx(bursts.mean())


# ------------------------------------------------ jitter, spike, silence
def test_jitter_reorders_and_newest_wins_drops_stale(timing_run):
    out, res = timing_run
    _run, rec = _check_runner_run(out, res)
    prof = _profiles(out)[0]
    for d in (0, 1):
        rows = _stream(rec.relay, 0, d)
        extra = rows[:, 4] - prof[d].delays(rows[:, 3])
        assert extra.min() >= -1e-9 and extra.max() <= JITTER + 1e-9
        assert extra.mean() == pytest.approx(JITTER / 2, rel=0.15)
        stale = rows[:, 6] == 0.0
        assert stale.sum() > 50, stale.sum()               # reordered: many overtaken
        fwd = rows[rows[:, 6] == 1.0]
        fwd = fwd[np.argsort(fwd[:, 5], kind="stable")]
        assert np.all(np.diff(fwd[:, 3]) > 0)              # delivered newest-first only
    relay = _summary(out, "delay_relay")
    assert relay["stale_dropped"][0] > 50 and relay["stale_dropped"][1] > 50
    # tcopc_analyze: the injected extra delay and the stale samples, no network loss
    r = _analysis(out)
    for d, direction in enumerate(("forward", "backward")):
        rows = _stream(rec.relay, 0, d)
        e = r["faults"]["streams"]["node1"][direction]
        assert e["stale"] == (rows[:, 6] == 0.0).sum() and e["lost_injected"] == 0
        xd = e["extra_delay"]
        assert xd["profile_from"] == "relay/info" and 0 < xd["max"] <= JITTER + 1e-9
        assert xd["mean_all"] == pytest.approx((rows[:, 4] - prof[d].delays(rows[:, 3])).mean(),
                                               abs=1e-9)
        assert r["network"]["loss"]["node1"][direction]["lost"] == 0
    assert "node1 forward extra delay" in r["faults"]["summary"]


def test_delay_spike_of_two_seconds(timing_run):
    out, res = timing_run
    _run, rec = _check_runner_run(out, res)
    t1, t2, extra = SPIKE
    prof = _profiles(out)[1][1]
    rows = _stream(rec.relay, 1, 1)
    inside = (rows[:, 3] >= t1) & (rows[:, 3] < t2)
    assert inside.sum() > 200
    np.testing.assert_allclose(rows[inside, 4] - prof.delays(rows[inside, 3]), extra, atol=1e-9)
    # every spiked sample was overtaken by newer ones: stale (status 0), never applied
    assert np.all(rows[inside, 6] == 0.0)
    assert np.all(rows[inside, 5] >= rows[inside, 3] + rows[inside, 4] - 1e-6)
    # the hub saw no fresh node2 force while the spiked samples were due: from the last
    # release before the spike (+ slack) until the first sample sent after it can arrive
    st = rec.state
    wall, fresh = st["wall_time"][:, 0], st["fresh"][:, 1]
    d_min = float(prof.delays(np.linspace(0, 5, 5001)).min())
    last = rows[(rows[:, 3] < t1) & (rows[:, 6] == 1.0), 5].max()
    gap = (wall > last + SLACK) & (wall < t2 + d_min)
    assert _span(wall, gap) > 0.25 and np.all(fresh[gap] == 0), (_span(wall, gap),
                                                                  fresh[gap].sum())
    f2 = st["forces_received"][:, 1]
    assert np.ptp(f2[gap]) == 0.0                          # the last force is held
    assert np.abs(st["output"][gap, 0]).max() > 0.1         # ... while the hub moved
    assert fresh[wall > t2 + SLACK].sum() > 50             # and it resumed
    # tcopc_analyze: the spiked samples (+2 s, all stale) and node2's outage, caused by them
    f = _analysis(out)["faults"]
    xd = f["streams"]["node2"]["backward"]["extra_delay"]
    assert xd["delayed"] == xd["delayed_stale"] == inside.sum()
    assert xd["min"] == pytest.approx(extra, abs=1e-9) and xd["max"] == pytest.approx(extra,
                                                                                     abs=1e-9)
    g = f["outages"]["per_link"]["node2"]["longest"]
    _outage_covers(g, wall, gap)
    assert g["cause"] == "delayed" and g["due"]["stale"] > 200, g
    assert g["output_max_abs"] > 0.1
    assert "node2 outage" in f["summary"] and "delayed samples stale" in f["summary"]


def test_link_silent_then_back(timing_run):
    out, res = timing_run
    _run, rec = _check_runner_run(out, res)
    t1, t2 = SILENCE
    rows = _stream(rec.relay, 2, 1)
    silenced = rows[:, 6] == 3.0
    in_window = (rows[:, 3] < t2) & (rows[:, 3] + rows[:, 4] >= t1)
    np.testing.assert_array_equal(silenced, in_window)
    assert silenced.sum() > 300            # ~1 s of samples (the hub ticks at <= 1 kHz)
    fwd = rows[rows[:, 6] == 1.0]
    due = fwd[:, 3] + fwd[:, 4]
    assert not np.any((due >= t1) & (due < t2))            # nothing was due in the window
    st = rec.state
    wall, fresh, f3 = st["wall_time"][:, 0], st["fresh"][:, 2], st["forces_received"][:, 2]
    last = fwd[due < t1, 5].max()                          # actual release of the last one
    quiet = (wall > last + SLACK) & (wall < t2)
    assert _span(wall, quiet) > 0.5 and np.all(fresh[quiet] == 0), (_span(wall, quiet),
                                                                     fresh[quiet].sum())
    assert np.ptp(f3[quiet]) == 0.0                        # the last force is held
    assert np.abs(st["output"][quiet, 0]).max() > 0.1       # ... while the hub moved
    assert fresh[wall > t2 + SLACK].sum() > 50             # back after the window
    relay = _summary(out, "delay_relay")
    assert relay["fault_silenced"][5] == silenced.sum()
    # tcopc_analyze: the silenced samples and node3's outage over the window, then back
    f = _analysis(out)["faults"]
    assert f["streams"]["node3"]["backward"]["silenced"] == silenced.sum()
    assert f["injected"]["faults"]["node3/backward"]["silence"] == [{"start": t1, "end": t2}]
    g = f["outages"]["per_link"]["node3"]["longest"]
    _outage_covers(g, wall, quiet)
    assert g["cause"] == "silence" and g["due"]["silenced"] > 300, g
    assert t1 - 0.02 < g["start_wall"] < t1 + SLACK and t2 < g["end_wall"] < t2 + 0.2 + SLACK
    assert "node3 outage" in f["summary"] and "silence window" in f["summary"]


# ------------------------------------------ a remote node killed, restarted
def test_remote_node_sigkill_and_restart(tmp_path):
    from tcopc_ros.wire.bag.recording import read_recording

    out = tmp_path / "nodekill"
    net = Network(out, 60.0, [f"hub.input_time={IMPULSE_AT}"])
    try:
        for node in ["recorder", "delay_relay", *net.names, "hub"]:
            net.start(node)
        t_run = net.wait_running()
        time.sleep(max(0.0, t_run + KILL_AT - time.monotonic()))
        t_kill = net.kill("node2")
        time.sleep(max(0.0, t_run + RESTART_AT - time.monotonic()))
        net.start("node2")
        t_back = _wait_for(net.log("node2"), "remote node 'node2'", 120.0)
        # run on until the hub has had forces from the new node2 for a while
        live = LiveHub(out / "bag" / "bag.mcap")
        live.wait_fresh(max(t_back, t_kill + 1.0), [1], 30, 120.0)
        time.sleep(0.5)
        hub_code = _stop(net.current("hub"))
    finally:
        codes = net.close(sigterm=("recorder",))
    assert hub_code == 0
    assert codes["node2"][0] == -signal.SIGKILL and codes["node2"][1] == 0, codes
    assert all(c == [0] for n, c in codes.items() if n != "node2"), codes
    # nothing left in /dev/shm by the killed node or anyone else; no shared-memory port
    assert net.shm.seen and not net.shm.ports and not net.shm_left, net.shm_left
    _no_traceback(out)
    hub = _summary(out, "hub")
    assert hub["status"] == "stopped"
    rec = read_recording(out / "bag")
    st = rec.state
    _check_guarantee(st, hub["steps"])
    # the recorder was stopped with SIGTERM: every hub step and every command is in the bag
    for name in net.names:
        assert _commands_recorded(rec, name) == hub["steps"]
    t0 = _t0(rec)
    wall, fresh, f2 = st["wall_time"][:, 0], st["fresh"], st["forces_received"][:, 1]
    # from the kill (+ the node's last samples still in the relay) until the new node is
    # up: nothing from node2, its last force held; the other links unaffected
    rows = _stream_any(rec.relay, 1, 1)
    before = rows[(rows[:, 3] < t_kill - t0) & (rows[:, 6] == 1.0)]
    gone = _drained_after(wall, max(t_kill - t0, before[:, 5].max()) + SLACK) & \
        (wall < t_back - t0)
    # a restarted node is back within ~0.5 s (it builds its model from its parameters): the
    # outage is short, but it is there
    assert _span(wall, gone) > 0.05, _span(wall, gone)
    assert np.all(fresh[gone, 1] == 0)
    assert np.ptp(f2[gone]) == 0.0
    assert np.abs(st["output"][gone, 0]).max() > 0.1        # the hub moved meanwhile
    assert fresh[gone, 0].sum() > 20 and fresh[gone, 2].sum() > 20
    # the hub resumed with the restarted node: fresh node2 forces again
    after = wall > t_back - t0
    assert fresh[after, 1].sum() >= 30, fresh[after, 1].sum()
    # tcopc_analyze: node2's outage (nothing from the node; held; resumed), nothing else;
    # the hub of this 60 s run was stopped early: an incomplete run (exit 3)
    f = _analysis(out, complete=False)["faults"]
    g = f["outages"]["per_link"]["node2"]["longest"]
    _outage_covers(g, wall, gone)
    assert g["cause"] == "node_silent", g
    for other in ("node1", "node3"):
        assert f["outages"]["per_link"][other]["longest"]["duration"] < 0.5 * g["duration"]
    # ... and the relay kept its schedule on them: over UDP a dead reader holds up no writer
    # (over shared memory, --transport shm, the writers that served a killed reader block in
    # Fast DDS's port health check: the relay stalled ~2 s, every link late, in half the runs)
    r = rec.relay
    others = (r[:, 0] != 1) & (r[:, 6] == 1.0)
    late = r[others, 5] - (r[others, 3] + r[others, 4])
    # (over the whole run: 0.83 s once in a full suite at load average 5-7, the VM stopped by
    # its host for 100 ms at a time; ≤ 0.19 s per kill in scripts/bench_kills.py)
    assert np.nanmax(late) < 1.5, np.nanmax(late)
    assert f["relay"]["restarts"] == 0 and f["injected"]["none_injected"]
    assert "node2 outage" in f["summary"] and "node silent" in f["summary"]
    (out / "nodekill_faults.json").write_text(json.dumps(f["outages"]["per_link"]["node2"]))


# --------------------------- the relay killed, restarted; a recorder killed
def test_relay_and_recorder_sigkill(tmp_path):
    from tcopc_ros.wire.bag.recording import read_recording
    from tcopc_ros.wire.bag.recover import bag_is_readable, recover_bag

    out = tmp_path / "relaykill"
    net = Network(out, 60.0, [f"hub.input_time={IMPULSE_AT}"])
    net.add_recorder("recorder_b", "bag_b")
    try:
        for node in ["recorder", "recorder_b"]:
            net.start(node)
        for node in ["recorder", "recorder_b"]:
            _wait_for(net.log(node), "recording", 120.0)
        for node in ["delay_relay", *net.names, "hub"]:
            net.start(node)
        t_run = net.wait_running()
        time.sleep(max(0.0, t_run + KILL_AT - time.monotonic()))
        t_kill = net.kill("delay_relay")
        time.sleep(max(0.0, t_run + RESTART_AT - time.monotonic()))
        net.start("delay_relay")
        t_back = _wait_for(net.log("delay_relay"), "run start received", 120.0)
        live = LiveHub(out / "bag" / "bag.mcap")
        live.wait_fresh(t_back, [0, 1, 2], 30, 120.0)   # forces flow again on every link
        time.sleep(0.5)
        t_kill_rec = net.kill("recorder_b")
        time.sleep(1.0)
        hub_code = _stop(net.current("hub"))
    finally:
        codes = net.close()
    assert hub_code == 0
    assert codes["delay_relay"][0] == -signal.SIGKILL and codes["delay_relay"][1] == 0, codes
    assert codes["recorder_b"] == [-signal.SIGKILL], codes
    # nothing left in /dev/shm: the killed processes' files were seen and removed, and over
    # UDP nobody opened a shared-memory port
    assert net.shm.seen and not net.shm.ports and not net.shm_left, net.shm_left
    assert all(c == [0] for n, c in codes.items() if n not in ("delay_relay", "recorder_b"))
    _no_traceback(out)
    hub = _summary(out, "hub")

    # ---- recorder A (stopped by SIGINT at the end): lost nothing
    rec = read_recording(out / "bag")
    st = rec.state
    _check_guarantee(st, hub["steps"])
    for name in net.names:
        assert _commands_recorded(rec, name) == hub["steps"]
    t0 = _t0(rec)
    wall, fresh = st["wall_time"][:, 0], st["fresh"]
    # ---- relay gone: no fresh force from any link, all held; the hub kept stepping
    gone = _drained_after(wall, t_kill - t0 + SLACK) & (wall < t_back - t0)
    # (over UDP the hub's publishes to the killed relay do not block; over shared memory,
    # --transport shm, they could for ~2 s, see docs/ros.md "Timing and performance")
    assert _span(wall, gone) > 0.05, _span(wall, gone)
    assert np.all(fresh[gone] == 0)
    assert np.all(np.ptp(st["forces_received"][gone], axis=0) == 0.0)
    assert np.abs(st["output"][gone, 0]).max() > 0.1        # the hub moved meanwhile
    after = wall > t_back - t0
    assert np.all(fresh[after].sum(axis=0) >= 30), fresh[after].sum(axis=0)
    # two relay instances in relay/log (the new one starts its seq at 0 again) and relay/info
    rows = _stream_any(rec.relay, 0, 1)
    seq = rows[np.argsort(rows[:, 5], kind="stable"), 2]
    drop = np.flatnonzero(np.diff(seq) < 0)
    assert drop.size == 1 and seq[drop[0] + 1:].min() == 0, drop
    assert len(_relay_info(out / "bag")) == 2
    # tcopc_analyze: one relay restart (seq and relay/info) and the outage of every link
    # (the hub was stopped early: an incomplete run)
    f = _analysis(out, complete=False)["faults"]
    rel = f["relay"]
    assert rel["restarts"] == 1 and rel["instances"] == 2, rel
    assert set(rel["detected_by"]) == {"relay/log seq", "relay/info"}
    assert len(f["injected"]["relays"]) == 2 and f["injected"]["none_injected"]
    h = rel["restart_list"][0]["hub_outage"]
    assert h is not None and h["start_wall"] <= wall[gone].min() + 1e-9
    assert h["end_wall"] >= wall[gone].max() - 1e-9 and h["resumed"]
    for name in net.names:
        g = f["outages"]["per_link"][name]["longest"]
        _outage_covers(g, wall, gone)
        assert g["cause"] == "relay_restart", (name, g)
    assert "relay restarted 1x" in f["summary"]

    # ---- recorder B, SIGKILLed: not readable as is; recovered, it lost at most ~1 s
    ok, _why = bag_is_readable(out / "bag_b")
    assert not ok
    # tcopc_analyze reads the cut file as it is (its complete chunks) ...
    cut = _analysis(out / "bag_b", "bag_b cut", complete=False)["faults"]["bag"]
    assert cut["recovered"] and cut["truncated"] and cut["recovered_by"] == "tcopc_analyze"
    assert 0 < cut["bytes_used"] <= cut["file_size"]
    report = recover_bag(out / "bag_b")
    assert report.status == "recovered", report
    assert bag_is_readable(out / "bag_b")[0]
    rec_b = read_recording(out / "bag_b")
    steps_b = rec_b.state["step"][:, 0]
    np.testing.assert_array_equal(steps_b, np.arange(steps_b.size))   # no hole
    at_kill = int(np.searchsorted(wall, t_kill_rec - t0))            # steps done at the kill
    lost_s = (at_kill - steps_b.size) * float(rec.info["dt"])
    assert lost_s <= 1.0, lost_s
    # what it kept is the same data as the complete bag
    np.testing.assert_array_equal(rec_b.state["energy"], st["energy"][:steps_b.size])
    # ... and the rebuilt bag is reported as recovered, with the same steps
    fixed = _analysis(out / "bag_b", "bag_b recovered", complete=False)["faults"]["bag"]
    assert fixed["recovered"] and fixed["recovered_by"] == "bagrecover"
    assert fixed["truncated_file"] is not None and fixed["last_step"] == steps_b.size - 1
    assert cut["last_step"] == fixed["last_step"] and cut["messages"] == report.messages
    (out / "recorder_b_loss.json").write_text(json.dumps({"lost_s": lost_s,
                                                          "report": str(report),
                                                          "relay": rel, "cut": cut}))


# ------------------------------------------------------------ CPU starvation
def test_cpu_starvation_late_ticks_guarantee_holds(tmp_path):
    from tcopc_ros.wire.bag.recording import read_recording

    out = tmp_path / "starved"
    cmd = [sys.executable, str(RUN_PY), "--scenario", "paper-impulse", "--controller", "tcopc",
           "--duration", "3", "--out", str(out), "--quiet", "--rt-priority", "0",
           "--stop-timeout", "15"]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env=_env(), cwd=ROOT)
    burners: list[subprocess.Popen] = []
    lines = []
    try:
        for line in runner.stdout:
            lines.append(line)
            if "network connected" in line:
                break
        # two busy loops (both cores) while the hub steps, stopped by PID once its steps are
        # done. Each process of the run is in its own session, hence (sched_autogroup) its
        # own scheduling group: the burners raise their group's weight (nice BURNER_NICE)
        # so that the hub's group really is starved.
        code = ("import os\n"
                f"for f in (lambda: os.nice({BURNER_NICE}),\n"
                f"          lambda: open('/proc/self/autogroup', 'w').write('{BURNER_NICE}')):\n"
                "    try:\n        f()\n    except OSError:\n        pass\n"
                "try:\n    while True:\n        pass\nexcept KeyboardInterrupt:\n    pass\n")
        burners = [subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
                   for _ in range(2)]
        deadline = time.monotonic() + 120.0
        hub_log = out / "logs" / "hub.log"
        while runner.poll() is None and time.monotonic() < deadline:
            text = hub_log.read_text(errors="replace") if hub_log.exists() else ""
            if "completed:" in text or "stopped:" in text or "DIVERGED" in text:
                break
            time.sleep(0.1)
    finally:
        for b in burners:
            _stop(b, timeout=2.0)
        try:
            rest, _ = runner.communicate(timeout=300)
            lines.append(rest or "")
        finally:
            if runner.poll() is None:
                _stop(runner)
    assert burners, "".join(lines)
    assert runner.returncode == 0, "".join(lines)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed" and all(c == 0 for c in run["exit_codes"].values())
    _no_traceback(out)
    rec = read_recording(out / "bag")
    _check_guarantee(rec.state, run["steps"])      # every step, in the hub's own time
    hub = _summary(out, "hub")
    assert hub["overruns"] + hub["slips"] > 0, hub  # late ticks are visible
    late = rec.state["wall_time"][:, 0] - rec.state["time"][:, 0]
    # tcopc_analyze: the late ticks, replaying the hub's own overrun/slip rule exactly
    f = _analysis(out)["faults"]
    t = f["hub_timing"]
    assert t["detected"] and t["max_lag"] == 0.02               # the hub's default
    assert (t["overruns"], t["slips"]) == (hub["overruns"], hub["slips"]), (t, hub)
    assert t["slipped"] == pytest.approx(hub["slipped_s"], abs=1e-6)
    assert t["late_max"] == pytest.approx(float(late.max()), abs=1e-12)
    assert t["period_max"] == pytest.approx(hub["period_max"], abs=1e-9)
    assert "hub late up to" in f["summary"]
    (out / "starvation.json").write_text(json.dumps({
        "overruns": hub["overruns"], "slips": hub["slips"], "slipped_s": hub["slipped_s"],
        "period_p99": hub["period_p99"], "period_max": hub["period_max"],
        "late_max_s": float(late.max()), "energy_min": float(rec.state["energy"].min()),
        "faults": f}))
