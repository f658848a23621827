"""``tcopc_monitor --foxglove``: the live viewer channels.

Without ROS processes: a recorded bag's messages are handed to the monitor's
:class:`~tcopc_ros.ros.monitor.RunView` with a :class:`~tcopc_ros.ros.foxglove_live.LiveViewer`
listening; what the server logs (captured by a foxglove-sdk MCAP sink on the same
context, and by a WebSocket client) must equal the ``viewer.mcap`` export of the same bag.

On the node network (marker ``ros``): a short run watched by ``tcopc_monitor --foxglove
PORT`` (loopback, its own domain id); a WebSocket client speaking the Foxglove protocol
subscribes to every advertised channel and the values it receives must be the recording's.
"""

from __future__ import annotations

import json
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosenv import ros_env
from test_viewer_export import TOPICS, read_viewer

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.synthetic import synthesize
from tcopc_ros.cli import sim as sim_cli
from tcopc_ros.ros.foxglove_live import LiveViewer
from tcopc_ros.ros.monitor import RunView
from tcopc_ros.wire import topics as T
from tcopc_ros.wire.bag.reader import read_bag
from tcopc_ros.wire.cdr import decode_f64
from tcopc_ros.wire.cdr_bulk import decode_json_string

ROOT = Path(__file__).resolve().parents[2]
#: The Foxglove WebSocket subprotocols a client offers (foxglove-sdk 0.30 speaks the first).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A Foxglove WebSocket client in a thread: subscribes to every advertised channel.

    ``messages``: topic → list of (log time ns, decoded JSON message).
    """

    def __init__(self, port: int, timeout: float = 180.0) -> None:
        self.port, self.timeout = port, timeout
        self.server_info: dict | None = None
        self.advertised: dict[int, dict] = {}
        #: channels subscribed to so far
        self.subscribed = 0
        self.messages: dict[str, list] = {}
        self.error: BaseException | None = None
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _connect(self):
        from websockets.sync.client import connect

        deadline = time.monotonic() + self.timeout
        while True:
            try:
                return connect(f"ws://127.0.0.1:{self.port}", subprotocols=SUBPROTOCOLS,
                               open_timeout=5, max_size=None)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        subs: dict[int, str] = {}
        try:
            with self._connect() as ws:
                end = time.monotonic() + self.timeout
                while time.monotonic() < end:
                    try:
                        frame = ws.recv(timeout=1.0)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg["op"] == "serverInfo":
                            self.server_info = msg
                        elif msg["op"] == "advertise":
                            req = []
                            for ch in msg["channels"]:
                                self.advertised[ch["id"]] = ch
                                sid = len(subs) + 1
                                subs[sid] = ch["topic"]
                                req.append({"id": sid, "channelId": ch["id"]})
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                            self.subscribed += len(req)
                    elif frame[0] == 0x01:                  # message data
                        sid, log_time = struct.unpack_from("<IQ", frame, 1)
                        self.messages.setdefault(subs[sid], []).append(
                            (log_time, json.loads(frame[13:])))
        except ConnectionClosed:
            pass
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
        finally:
            self.closed.set()

    def wait_for(self, predicate, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.05)
        return predicate()


def feed(view: RunView, bag: Path, on_info=None) -> None:
    """Hand a bag's run/info, relay/log, follower_state and hub/state to ``view`` (in that
    order: every step is covered by the relay's and followers' rows when it arrives);
    ``on_info()`` is called after run/info."""
    raw = read_bag(bag)
    view.on_info(decode_json_string(raw.topics[T.RUN_INFO].payload(-1)))
    if on_info is not None:
        on_info()
    for name in (T.RELAY_LOG, *(T.follower_state(n) for n in view.names), T.HUB_STATE):
        td = raw.topics.get(name)
        for k in range(td.count if td is not None else 0):
            values = decode_f64(bytes(td.payload(k)))
            if name == T.RELAY_LOG:
                view.on_relay_log(values)
            elif name == T.HUB_STATE:
                view.on_state(values)
            else:
                view.on_follower_state(name.split("/")[1], values)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    base = tmp_path_factory.mktemp("live")
    synthesize(base / "synthetic" / "bag", "paper-sine", duration=0.3, lateness=0.002)
    assert sim_cli.main(["--out", str(base / "offline"), "--no-figures", "--scenario",
                         "paper-impulse", "--duration", "0.3", "--bag"]) == 0
    return {"synthetic": base / "synthetic", "offline": base / "offline"}


@pytest.mark.parametrize("which", ["synthetic", "offline"])
def test_live_channels_equal_the_export(bags, which, tmp_path):
    import foxglove

    run = bags[which]
    assert analyze([run], tmp_path / "a", figures=False, quiet=True, export="foxglove") == 0
    _schemas, counts, exported = read_viewer(tmp_path / "a" / "viewer.mcap")
    live = LiveViewer(port=0)
    client = Client(live.port, timeout=60)
    sink = foxglove.open_mcap(tmp_path / "live.mcap", context=live.context)
    try:
        view = RunView("/tcopc")
        view.listeners.append(live)

        def subscribed():
            # run/info creates the channels: the client sees them advertised and subscribes
            assert client.wait_for(lambda: client.subscribed == len(TOPICS)), client.error
            time.sleep(0.5)                  # the server handles the subscribe message

        feed(view, run / "bag", on_info=subscribed)
        live.flush(everything=True)
        assert live.sent == counts["/tcopc/hub"]
        assert client.wait_for(lambda: len(client.messages) == len(TOPICS) and all(
            len(v) == counts[t] for t, v in client.messages.items())), \
            str({t: len(v) for t, v in client.messages.items()})
    finally:
        sink.close()
        live.close()
    assert client.closed.wait(30) and client.error is None, client.error
    assert client.server_info["capabilities"] == [], client.server_info   # read-only
    schemas, live_counts, logged = read_viewer(tmp_path / "live.mcap")
    assert live_counts == counts
    for topic in TOPICS:
        assert schemas[topic].name == _schemas[topic].name
        assert json.loads(schemas[topic].data) == json.loads(_schemas[topic].data)
        assert logged[topic] == exported[topic], topic          # log times and every value
    # what reached the WebSocket client is the same data
    for topic in TOPICS:
        assert client.messages[topic] == exported[topic], topic
    assert {ch["topic"]: ch["schemaName"] for ch in client.advertised.values()} == \
        {t: _schemas[t].name for t in TOPICS}


def _steps(walls, dof: int = 1, m: int = 1) -> dict[str, np.ndarray]:
    """``hub/state`` rows with the given wall times (1 s steps)."""
    n = len(walls)
    rows = {name: np.zeros((n, m)) for name in ("forces_received", "forces_modified", "alpha",
                                                 "dissipated")}
    rows.update(step=np.arange(n, dtype=float)[:, None], wall_time=np.array(walls)[:, None],
                output=np.zeros((n, dof)), position=np.zeros((n, dof)), energy=np.zeros((n, 1)),
                operator_force=np.zeros((n, dof)), braked=np.zeros((n, 1)))
    return rows


def _relay(live: LiveViewer, t: float, delay: float) -> None:
    """One forwarded sample per direction of link 0, released at ``t`` after ``delay``."""
    live.on_relay(np.array([0, 0]), np.array([0, 1]), np.array([t - delay] * 2),
                  np.array([delay] * 2), np.array([t, t]))


def test_steps_wait_for_every_source_and_late_ones_are_counted():
    live = LiveViewer(port=0, hold=2.5)
    try:
        live.on_info({"node_names": ["a"], "dof": 1, "dt": 1.0, "t0_epoch": 0.0})
        # nothing from the follower yet: no step is covered, none goes out before the hold
        _relay(live, 0.5, 0.1)
        live.on_state(_steps([0.0, 1.0, 2.0]))
        assert (live.sent, live.pending) == (0, 3)
        live.on_follower(0, np.array([0.2]), np.array([[1.5]]))
        live.flush()
        assert (live.sent, live.sent_uncovered, live.pending) == (1, 0, 2)   # step 0 only
        # the hold sends steps 1 and 2 without the rows covering them (step 4 at 4.6 s)
        state = _steps([0.0, 1.0, 2.0, 3.0, 4.6])
        live.on_state({k: v[3:] for k, v in state.items()})
        assert (live.sent, live.sent_uncovered) == (3, 2)
        # rows for 3 s arrive late: steps 1-2 showed the stale 0.1 s delay; step 3 is covered
        _relay(live, 2.9, 0.3)
        live.on_follower(0, np.array([3.5]), np.array([[2.0]]))
        _relay(live, 4.7, 0.4)
        live.flush()
        assert (live.sent, live.sent_uncovered, live.pending) == (4, 2, 1)
        live.flush(everything=True)               # step 4: after the follower's last row
        assert (live.sent, live.sent_uncovered, live.pending) == (5, 3, 0)
    finally:
        live.close()


def test_a_source_that_never_sends_stops_holding_steps_after_the_hold():
    live = LiveViewer(port=0, hold=0.25)
    try:
        live.on_info({"node_names": ["a"], "dof": 1, "dt": 0.1, "t0_epoch": 0.0})
        walls = np.arange(10) * 0.1
        sent = []
        for k, t in enumerate(walls):            # the relay keeps up; the follower is silent
            _relay(live, t + 0.05, 0.02)
            live.on_state({name: v[k:k + 1] for name, v in _steps(walls).items()})
            sent.append(live.sent)
        # the first steps wait for the follower; once the hub is the hold past its first
        # step, the follower counts as one that does not publish: the relay's rows alone
        # release a step from then on, and every step is counted (the follower's first rows
        # could still come: its positions may differ from the recording's)
        assert sent == [0, 0, 0, 4, 5, 6, 7, 8, 9, 10]
        assert live.sent_uncovered == 10
        live.on_follower(0, np.array([1.05]), np.array([[0.5]]))
        _relay(live, 1.1, 0.02)
        live.on_state({name: v[-1:] for name, v in _steps(np.append(walls, 1.0)).items()})
        assert (live.sent, live.sent_uncovered) == (11, 10)        # covered by both again
    finally:
        live.close()


def test_a_busy_port_is_a_one_line_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = subprocess.run([sys.executable, "-m", "tcopc_ros.ros.monitor", "--foxglove",
                              str(port), "--connect-timeout", "1"], capture_output=True,
                             text=True, timeout=120, env=ros_env())
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcopc_monitor: error: --foxglove: "), lines


# ------------------------------------------------------------------ on the node network
@pytest.mark.ros
def test_live_view_of_a_network_run(tmp_path):
    env = ros_env()
    port = free_port()
    out = tmp_path / "run"
    monitor = subprocess.Popen([sys.executable, "-m", "tcopc_ros.ros.monitor", "--foxglove",
                                str(port), "--domain", env["ROS_DOMAIN_ID"],
                                "--connect-timeout", "180", "--json", "--refresh", "1"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               env=env)
    client = Client(port, timeout=240)
    try:
        res = subprocess.run([sys.executable, str(ROOT / "scripts" / "run_network.py"),
                              "--scenario", "paper-impulse", "--rate", "500", "--duration",
                              "4", "--out", str(out), "--quiet"], capture_output=True,
                             text=True, timeout=300, env=env)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
        _out, err = monitor.communicate(timeout=120)
    finally:
        if monitor.poll() is None:
            monitor.kill()
            monitor.wait(timeout=30)
    assert monitor.returncode == 0, err[-3000:]
    assert "Traceback" not in err
    assert f"ws://127.0.0.1:{port}" in err
    assert client.closed.wait(60) and client.error is None, client.error
    assert client.server_info is not None and client.server_info["capabilities"] == []
    assert {ch["topic"] for ch in client.advertised.values()} == set(TOPICS)

    assert analyze([out], tmp_path / "a", figures=False, quiet=True, export="foxglove") == 0
    _schemas, _counts, exported = read_viewer(tmp_path / "a" / "viewer.mcap")
    by_step = {m["step"]: k for k, (_t, m) in enumerate(exported["/tcopc/hub"])}
    hub = client.messages.get("/tcopc/hub", [])
    # best effort and attached while the run goes: at least a second of the 4 s run
    assert len(hub) >= 500, len(hub)
    rows = [by_step[m["step"]] for _t, m in hub]
    for _t, m in hub:
        assert (_t, m) == exported["/tcopc/hub"][by_step[m["step"]]]   # log time and values
    differ: set[int] = set()            # steps whose delays or follower positions differ
    for topic in TOPICS[1:]:
        got = client.messages.get(topic, [])
        assert len(got) == len(hub), topic
        for k, (t, m) in zip(rows, got):
            t_ref, ref = exported[topic][k]
            assert t == t_ref, topic
            if "/link/" in topic:
                for key in ("time", "force_received", "force_used", "alpha",
                            "dissipated_share"):
                    assert m[key] == ref[key], (topic, key, k)
            else:
                assert m["time"] == ref["time"]
            if m != ref:
                differ.add(k)
    # delays and follower positions: equal at every step the monitor sent once the rows
    # covering it had arrived; delivery to the monitor (a normal-priority process beside the
    # run's real-time loops) stalled for up to 3.8 s on a loaded machine, and the steps sent
    # by the hold meanwhile are counted, and only those may differ
    found = re.search(r"(\d+) steps sent, (\d+) of them before", err)
    assert found, err[-2000:]
    sent, uncovered = int(found.group(1)), int(found.group(2))
    assert sent >= len(hub)
    assert len(differ) <= uncovered, (len(differ), uncovered, sorted(differ)[:20])


def test_foxglove_option_defaults_to_8765_on_loopback(capsys):
    from tcopc_ros.ros.monitor import build_parser

    parse = build_parser().parse_args
    args = parse([])
    assert args.foxglove is None                          # off unless asked for
    args = parse(["--foxglove"])
    assert (args.foxglove, args.foxglove_host) == (8765, "127.0.0.1")
    assert parse(["--foxglove", "9000"]).foxglove == 9000
    with pytest.raises(SystemExit) as info:
        parse(["--foxglove", "http"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--foxglove: expected an integer 0..65535, got 'http'" in err[0]
