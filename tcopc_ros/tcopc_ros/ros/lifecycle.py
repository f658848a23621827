"""A node process's life: rclpy start-up, one-line errors, signals, exit with the runner.

:func:`run_node` is the ``main`` of every node: it checks the command line, starts rclpy
without its signal handlers, runs the node's body with a :class:`StopFlag` and turns every
failure into one line and an exit status (2 for configuration errors, 1 otherwise) —
never a traceback (``TCOPC_TRACEBACK=1`` shows them while debugging).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from ..errors import ConfigError, TcopcError
from .scheduling import leave_realtime

__all__ = ["StopFlag", "run_node", "check_ros_args", "short_reason"]


class StopFlag:
    """SIGINT/SIGTERM → a flag the node loops poll (no KeyboardInterrupt traceback).

    With ``TCOPC_EXIT_WITH_PARENT=1`` (set by the runners) the flag also turns true when
    the process that started the node is gone (its parent PID changes), so a runner
    killed with SIGKILL leaves no orphaned nodes behind.
    """

    def __init__(self) -> None:
        self.stop = False
        self.signal: int | None = None
        self.reason = ""
        self._parent = os.getppid() if os.environ.get("TCOPC_EXIT_WITH_PARENT") == "1" else None
        self._next_parent_check = 0.0
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        self.stop = True
        self.signal = signum
        self.reason = signal.Signals(signum).name
        leave_realtime()  # shutdown work must not compete with DDS threads at RT priority

    def __bool__(self) -> bool:
        # The loops ask thousands of times a second: look at the parent at most every
        # 50 ms (a getppid() system call per question cost ~6 % of the hub's CPU).
        if not self.stop and self._parent is not None:
            now = time.monotonic()
            if now >= self._next_parent_check:
                self._next_parent_check = now + 0.05
                if os.getppid() != self._parent:
                    self.stop = True
                    self.reason = "parent process exited"
                    leave_realtime()
        return self.stop


def run_node(name: str, body: Callable[[Any, StopFlag], int], argv: list[str] | None = None) -> int:
    """Init rclpy (no rclpy signal handlers), create the node, run ``body(node, stop)``.

    Config errors → one line on stderr, exit 2; any other error → one line, exit 1;
    never a traceback. Set ``TCOPC_TRACEBACK=1`` to see tracebacks while debugging.
    """
    args = sys.argv if argv is None else argv
    # tiny matrices only: no BLAS worker threads (they spin, and would compete with the loop)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    stop = StopFlag()
    node = None
    code = 1
    try:
        check_ros_args(args)
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node(name)
        except (_rclpy.RCLError, _rclpy.UnknownROSArgsError, _rclpy.RCLInvalidROSArgsError,
                ValueError) as exc:
            # rcl refused the command line (a remap, a parameter rule or file, a node name)
            raise ConfigError("--ros-args", "valid ROS arguments",
                              short_reason(_rcl_reason(exc))) from None
        code = body(node, stop)
    except TcopcError as exc:
        print(f"{name}: error: {_one_line(str(exc))}", file=sys.stderr, flush=True)
        code = 2
    except KeyboardInterrupt:
        code = 0
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, no traceback
        if os.environ.get("TCOPC_TRACEBACK"):
            raise
        print(f"{name}: internal error: {type(exc).__name__}: {_one_line(str(exc))[:300]}",
              file=sys.stderr, flush=True)
        code = 1
    finally:
        leave_realtime()
        try:
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
        except Exception:  # noqa: BLE001
            pass
    return code


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _rcl_reason(exc: Exception) -> str:
    """rcl's message without its source locations (``, at /project/src/...``)."""
    text = _one_line(str(exc)).removeprefix("failed to initialize rcl: ")
    return text.split(", at /")[0]


def check_ros_args(args: Sequence[str]) -> None:
    """Check the ``-p`` rules and ``--params-file`` files of a command line before rcl does.

    rcl would refuse them too, but with a log line and a message of its own; this names
    the argument, what was expected and what was given, on one line.

    Raises
    ------
    ConfigError
        A parameter file that is missing, unreadable, not YAML or not shaped like
        ``{node: {ros__parameters: {...}}}``; a ``-p`` rule that is not ``NAME:=VALUE``
        with a YAML value.
    """
    import yaml

    in_ros = False
    items = list(args)
    for i, arg in enumerate(items):
        if arg == "--ros-args":
            in_ros = True
            continue
        if arg == "--":
            in_ros = False
            continue
        if not in_ros or i + 1 >= len(items):
            continue
        value = items[i + 1]
        if arg in ("-p", "--param"):
            pname, sep, text = value.partition(":=")
            if not sep or not pname:
                raise ConfigError(f"{arg} {value}", "NAME:=VALUE", value)
            try:
                yaml.safe_load(text)
            except yaml.YAMLError:
                raise ConfigError(f"{arg} {pname}", "a YAML value", text) from None
        elif arg == "--params-file":
            path = Path(value)
            try:
                doc = yaml.safe_load(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError) as exc:
                reason = getattr(exc, "strerror", None) or "not UTF-8 text"
                raise ConfigError("--params-file", "a readable parameter file",
                                  f"{value} ({reason})") from None
            except yaml.YAMLError as exc:
                mark = getattr(exc, "problem_mark", None)
                where = f" at line {mark.line + 1}" if mark else ""
                raise ConfigError("--params-file", "a well-formed YAML parameter file",
                                  f"{value} (malformed YAML{where})") from None
            except RecursionError:
                raise ConfigError("--params-file", "a YAML parameter file nested at most a "
                                  "few levels deep", value) from None
            if not isinstance(doc, dict) or not all(
                    isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict)
                    for v in doc.values()):
                raise ConfigError("--params-file", "a parameter file shaped "
                                  "'NODE: {ros__parameters: {NAME: VALUE}}'", value)


def short_reason(exc: Exception | str) -> str:
    """An exception's message on one line, at most 100 characters, in angle brackets."""
    text = " ".join(str(exc).split())
    return "<" + (text[:100] + "..." if len(text) > 100 else text) + ">"
