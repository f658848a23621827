"""Graph check and progress monitor used by the runners (rclpy, in the runner's own process).

``wait_connected`` returns once every expected node is in the ROS graph *and*
the hub has announced the run on ``run/info`` — the hub publishes it only after
its own endpoint check (every cmd/force topic has its publisher and subscriber,
and the recorder is subscribed), so "connected" means the whole chain is.

As a module (used by ``scripts/run_network.sh``)::

    python -m tcopc_ros.ros.graph --namespace /tcopc --nodes hub,delay_relay,... --timeout 60
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from ..wire import topics as T
from .qos import qos

__all__ = ["Monitor", "main"]


class Monitor:
    """A small rclpy node in the runner: graph queries, run/info and hub diagnostics."""

    def __init__(self, namespace: str) -> None:
        self.ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("tcopc_runner_monitor", namespace=self.ns,
                                      context=self.context, start_parameter_services=False,
                                      enable_rosout=False)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.info: dict | None = None
        self.hub: dict = {}
        self.node.create_subscription(String, T.RUN_INFO, self._on_info, qos("latched"))
        self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._on_diag,
                                      qos("diagnostics"))

    def _on_info(self, msg) -> None:
        try:
            self.info = json.loads(msg.data)
        except ValueError:
            pass

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith("tcopc: hub") and st.hardware_id.startswith(self.ns.rstrip("/")):
                self.hub = {kv.key: kv.value for kv in st.values}
                self.hub["_message"] = st.message

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def present(self, names: list[str]) -> list[str]:
        """Expected node names not (yet) in the graph under the namespace."""
        have = {(ns, n) for n, ns in self.node.get_node_names_and_namespaces()}
        return [n for n in names if (self.ns, n) not in have]

    def wait_connected(self, names: list[str], timeout: float,
                       alive: Callable[[], str | None] | None = None) -> str | None:
        """None when connected; otherwise the reason (timeout or a process that died)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if alive is not None:
                dead = alive()
                if dead:
                    return dead
            missing = self.present(names)
            if not missing and self.info is not None:
                return None
            self.spin(0.05)
        missing = self.present(names)
        return ("nodes not in the graph: " + ", ".join(missing)) if missing else \
            "the hub did not announce the run (its endpoint check did not complete)"

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            rclpy.shutdown(context=self.context)
        except Exception:  # noqa: BLE001
            pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tcopc_ros.ros.graph")
    parser.add_argument("--namespace", default=T.DEFAULT_NAMESPACE)
    parser.add_argument("--nodes", required=True, help="comma-separated node names")
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--until-done", type=float, default=0.0, metavar="S",
                        help="once connected, also wait (up to S s) until the hub reports its "
                        "final status (a hub that runs on another machine)")
    args = parser.parse_args(argv)
    # started by run_network.sh (TCOPC_EXIT_WITH_PARENT=1): stop when the script is gone, as
    # the nodes do — a script killed with SIGKILL left this check running for its --until-done
    parent = os.getppid() if os.environ.get("TCOPC_EXIT_WITH_PARENT") == "1" else None

    def runner_gone() -> str | None:
        return "the runner is gone" if parent is not None and os.getppid() != parent else None

    mon = Monitor(args.namespace)
    try:
        why = mon.wait_connected([n for n in args.nodes.split(",") if n], args.timeout,
                                 runner_gone)
        if not why:
            print("graph: connected", flush=True)
        if not why and args.until_done > 0:
            end = time.monotonic() + args.until_done
            while mon.hub.get("status") not in T.FINAL_HUB_STATUSES and time.monotonic() < end:
                why = runner_gone()
                if why:
                    break
                mon.spin(0.2)
            print(f"graph: hub {mon.hub.get('status', 'unknown')}", flush=True)
    except KeyboardInterrupt:
        why = "interrupted"
    finally:
        mon.close()
    if why:
        print(f"graph: {why}", file=sys.stderr)
        return 1
    return 0



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
