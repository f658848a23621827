"""Several emulated hosts (issue 8, part 1): ``run_network --hosts netns``.

Each process of a short run gets its own network namespace, joined by a bridge that lives in
a namespace of its own; the test checks that the run's results are those of one host, that
the samples crossed the virtual wire as UDP (packet counters of every host's eth0, no
shared-memory files), and that the namespaces are gone afterwards — also those of a runner
killed with SIGKILL, at the next start. Needs root (CI is root); skipped otherwise.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rosenv import ros_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
root_only = pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")


def _namespaces() -> set[str]:
    res = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=30)
    return {line.split()[0] for line in res.stdout.splitlines() if line.strip()}


@root_only
def test_multihost_run_crosses_the_virtual_wire_and_cleans_up(tmp_path):
    from tcopc_ros.analysis import analyze

    out = tmp_path / "multi"
    before = _namespaces()
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "run_network.py"),
                          "--scenario", "paper-impulse", "--duration", "3", "--hosts", "netns",
                          "--out", str(out), "--quiet"], capture_output=True, text=True,
                         timeout=240, env=ros_env(), cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed" and run["network"]["loss_percent"] == 0.0
    hosts = run["hosts"]
    assert hosts["mode"] == "netns"
    roles = ["hub", "delay_relay", "recorder", "node1", "node2", "node3", "runner"]
    assert sorted(hosts["hosts"]) == sorted(roles)
    assert len({h["address"] for h in hosts["hosts"].values()}) == len(roles)
    # every sample crossed the wire: ~3000 commands and forces per node at 1 kHz
    for node in ("node1", "node2", "node3"):
        traffic = hosts["traffic"][node]
        assert traffic["rx_packets"] > 2500 and traffic["tx_packets"] > 2500, traffic
    # the relay: every node's force and (command fan-out) one hub/cmd_out per step,
    # ~3000 each at 1 kHz, besides discovery and acknowledgements
    assert hosts["traffic"]["delay_relay"]["rx_packets"] > 4 * 2500, hosts["traffic"]
    assert run["shm_files_owned"] == 0          # UDP only: no shared-memory transport
    assert _namespaces() == before              # nothing left behind
    code = analyze([out], tmp_path / "analysis", figures=False, quiet=True)
    assert code == 0


_KILLED_RUNNER = """
import sys, time
from tcopc_ros.ros.hosts import EmulatedHosts
hosts = EmulatedHosts(["a", "b"])
hosts.create()
print(" ".join(hosts.namespaces), flush=True)
time.sleep(600)
"""


@root_only
def test_namespaces_of_a_killed_runner_are_removed_at_the_next_start(tmp_path):
    from tcopc_ros.ros.hosts import EmulatedHosts, clean_stale

    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUNNER], stdout=subprocess.PIPE,
                            text=True, env=ros_env())
    try:
        names = proc.stdout.readline().split()
        assert len(names) == 3 and set(names) <= _namespaces()
        mine = EmulatedHosts(["c"])       # a live runner's hosts must survive the clean-up
        mine.create()
        try:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            removed = clean_stale()
            assert set(names) <= set(removed)
            assert not set(names) & _namespaces()
            assert set(mine.namespaces) <= _namespaces()
        finally:
            mine.destroy()
        assert not set(mine.namespaces) & _namespaces()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def test_netns_without_root_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    from tcopc_ros.ros import runner

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    code = runner.main(["--scenario", "paper-impulse", "--duration", "1", "--hosts", "netns",
                        "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "expected root" in err[0], err
    assert not (tmp_path / "x").exists()            # nothing written
