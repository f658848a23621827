"""colcon build of the ament_python package: executables where `ros2 run` finds them, and start."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosenv import ros_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "tcopc_ros"
NODES = {
    "hub_node": (["-p", "node_names:=[a]", "-p", "q:=[1.0]"], "waiting for the network"),
    "remote_node": (["-p", "impedance:=10*s + 5 + 400/s"], "remote node"),
    "delay_relay": (["-p", "node_names:=[a]"], "relaying 1 link"),
    "recorder": (["-p", "node_names:=[a]", "-p", "bag_path:={tmp}/bag"], "recording"),
}


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.skip("colcon not installed")
    tmp = tmp_path_factory.mktemp("colcon")
    res = subprocess.run(
        [colcon, "--log-base", str(tmp / "log"), "build", "--base-paths", str(PKG),
         "--build-base", str(tmp / "build"), "--install-base", str(tmp / "install")],
        capture_output=True, text=True, timeout=240, cwd=tmp)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return tmp / "install"


def test_executables_installed_where_ros2_run_looks(install):
    libdir = install / "tcopc_ros" / "lib" / "tcopc_ros"
    for exe in NODES:
        path = libdir / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    share = install / "tcopc_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "tcopc_ros").is_file()
    assert (share / "tcopc_ros" / "package.xml").is_file()
    assert (share / "tcopc_ros" / "config" / "fastdds_tcopc.xml").is_file()


def test_installed_executables_start_and_stop_cleanly(install, tmp_path):
    prefix = install / "tcopc_ros"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = ros_env()
    env["AMENT_PREFIX_PATH"] = f"{prefix}:{sys.prefix}"
    env["PYTHONPATH"] = f"{site}:{env.get('PYTHONPATH', '')}".rstrip(":")
    env["PYTHONUNBUFFERED"] = "1"
    procs = {}
    for exe, (args, _ready) in NODES.items():
        args = [a.replace("{tmp}", str(tmp_path)) for a in args]
        log = open(tmp_path / f"{exe}.log", "w")  # noqa: SIM115
        procs[exe] = (subprocess.Popen(
            [str(prefix / "lib" / "tcopc_ros" / exe), "--ros-args", "-r", "__ns:=/colcontest",
             *args], stdout=log, stderr=subprocess.STDOUT, env=env), log)
    try:
        deadline = time.time() + 90
        pending = set(NODES)
        while pending and time.time() < deadline:
            for exe in list(pending):
                text = (tmp_path / f"{exe}.log").read_text()
                if NODES[exe][1] in text:
                    pending.discard(exe)
                assert procs[exe][0].poll() is None, f"{exe} exited early:\n{text}"
            time.sleep(0.2)
        assert not pending, f"did not start: {pending}"
    finally:
        for proc, _log in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc, log in procs.values():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()
    for exe, (proc, _log) in procs.items():
        text = (tmp_path / f"{exe}.log").read_text()
        assert proc.returncode == 0, f"{exe}: {proc.returncode}\n{text}"
        assert "Traceback" not in text
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    # with this environment the package resolves to the colcon install, not the source tree
    where = subprocess.run([sys.executable, "-c", "import tcopc_ros; print(tcopc_ros.__file__)"],
                           capture_output=True, text=True, env=env, timeout=60, check=True)
    assert Path(where.stdout.strip()).resolve().is_relative_to(prefix.resolve()), where.stdout
