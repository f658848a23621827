"""rclpy plumbing shared by the nodes: QoS, parameters, waits, signals, diagnostics, timing."""

from __future__ import annotations

import ctypes
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..errors import ConfigError, TcopcError
from ..wire.topics import QOS, QosSpec

__all__ = ["qos", "Params", "Waiter", "StopFlag", "run_node", "enter_realtime", "leave_realtime",
           "diag_status",
           "diag_array",
           "Throttle", "sleep_until", "set_timer_slack", "take_raw", "percentile", "write_summary"]


def qos(kind: str | QosSpec) -> QoSProfile:
    """rclpy QoS profile for one of :data:`topics.QOS`."""
    spec = QOS[kind] if isinstance(kind, str) else kind
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))


_TYPES = {
    bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
}


#: Parameters whose values become topic-name tokens and file names: each must be a ROS
#: name (``[A-Za-z][A-Za-z0-9_]*``), checked where they are declared, whichever node does.
NAME_PARAMETERS = ("node_names", "link_name")


class Params:
    """Declare parameters with descriptors and read them back validated.

    Every failure raises :class:`ConfigError` naming the parameter, what was expected
    and the value given (``parameter rate: expected a number >= 0.001 and <= 100000,
    got 0.0``). The names in :data:`NAME_PARAMETERS` are also checked to be ROS names
    (``node_names``: unique, not a process name; see
    :func:`tcopc_ros.scenario.validate_node_names`).
    """

    def __init__(self, node) -> None:
        self.node = node

    def _given(self, name: str) -> Any:
        """The value the user gave for ``name`` (``-p``/``--params-file``), or a description."""
        overrides = getattr(self.node, "_parameter_overrides", None) or {}
        given = overrides.get(name)
        return given.value if given is not None else None

    def get(self, name: str, default: Any, description: str, *, kind: type | str | None = None,
            lower: float | None = None, upper: float | None = None,
            choices: Sequence[str] | None = None, read_only: bool = True) -> Any:
        if kind is None:
            kind = type(default)
        if kind == "double_array":
            ptype = ParameterType.PARAMETER_DOUBLE_ARRAY
        elif kind == "string_array":
            ptype = ParameterType.PARAMETER_STRING_ARRAY
        else:
            ptype = _TYPES[kind]
        desc = ParameterDescriptor(name=name, type=ptype, description=description,
                                   read_only=read_only)
        if choices:
            desc.additional_constraints = "one of: " + ", ".join(choices)
        if kind in (float, "double_array"):
            # accept integers written in YAML (``rate: 500``) for double parameters; the
            # type is checked below instead of by rclpy
            desc.dynamic_typing = True
        if ptype == ParameterType.PARAMETER_DOUBLE and lower is not None and upper is not None \
                and math.isfinite(lower) and math.isfinite(upper):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lower),
                                                            to_value=float(upper), step=0.0)]
        if ptype == ParameterType.PARAMETER_INTEGER and lower is not None and upper is not None:
            desc.integer_range = [IntegerRange(from_value=int(lower), to_value=int(upper), step=1)]
        try:
            value0 = default
            if isinstance(default, list) and not default:
                # an empty list has no type: a dynamic double array starts unset (None)
                value0 = (None if kind == "double_array" else Parameter.Type.STRING_ARRAY)
            param = self.node.declare_parameter(name, value0, desc)
        except Exception as exc:  # InvalidParameterTypeException, InvalidParameterValueException
            given = self._given(name)
            raise ConfigError(f"parameter {name}", _article(_kind_name(kind))
                              + _bounds(lower, upper, choices),
                              _short(exc) if given is None else given) from None
        value = param.value
        if kind in (float, "double_array"):
            items = value if kind == "double_array" and isinstance(value, (list, tuple)) \
                else [value]
            if kind == "double_array" and value is None:
                items = []
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
                raise ConfigError(f"parameter {name}", _article(_kind_name(kind))
                                  + _bounds(lower, upper, choices), value)
        if ptype == ParameterType.PARAMETER_DOUBLE_ARRAY:
            value = [float(v) for v in (value or [])]
        elif ptype == ParameterType.PARAMETER_STRING_ARRAY:
            value = [str(v) for v in (value or [])]
        elif kind is float:
            value = float(value)
            if not math.isfinite(value) and not (lower is None and upper is None):
                raise ConfigError(f"parameter {name}", "a finite number", value)
        if kind in (int, float) and ((lower is not None and value < lower)
                                     or (upper is not None and value > upper)):
            raise ConfigError(f"parameter {name}", f"a number{_bounds(lower, upper, None)}", value)
        if choices and value not in choices:
            raise ConfigError(f"parameter {name}", "one of " + ", ".join(choices), value)
        if name in NAME_PARAMETERS:
            _check_names(name, value)
        return value


def _check_names(name: str, value: Any) -> None:
    from ..scenario import NODE_NAME_RE, validate_node_names

    if isinstance(value, list):
        validate_node_names(value, f"parameter {name}")
    elif value and not NODE_NAME_RE.fullmatch(str(value)):
        raise ConfigError(f"parameter {name}", "a ROS name (an ASCII letter, then up to 62 "
                          "letters, digits or underscores) or empty", value)


def _article(noun: str) -> str:
    return ("an " if noun[:1] in "aeiou" else "a ") + noun


def _kind_name(kind) -> str:
    return {bool: "bool", int: "integer", float: "number", str: "string",
            "double_array": "list of numbers",
            "string_array": "list of strings"}.get(kind, str(kind))


def _bounds(lower, upper, choices) -> str:
    if choices:
        return " (one of " + ", ".join(choices) + ")"
    parts = []
    if lower is not None:
        parts.append(f">= {lower:g}")
    if upper is not None:
        parts.append(f"<= {upper:g}")
    return (" " + " and ".join(parts)) if parts else ""


def _short(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return "<" + (text[:100] + "..." if len(text) > 100 else text) + ">"


class Waiter:
    """Block until one of a fixed set of subscriptions has data (a reusable wait set)."""

    def __init__(self, node, subscriptions: list) -> None:
        self.subs = list(subscriptions)
        self._ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s; True if any subscription is ready."""
        ws = self._ws
        ws.clear_entities()
        for sub in self.subs:
            ws.add_subscription(sub.handle)
        ws.wait(max(0, int(timeout * 1e9)))
        return bool(ws.get_ready_entities("subscription"))


def take_raw(sub):
    """Next raw message of a subscription (bytes) or None; never blocks."""
    res = sub.handle.take_message(sub.msg_type, True)
    return None if res is None else res[0]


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
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        self.stop = True
        self.signal = signum
        self.reason = signal.Signals(signum).name
        leave_realtime()  # shutdown work must not compete with DDS threads at RT priority

    def __bool__(self) -> bool:
        if not self.stop and self._parent is not None and os.getppid() != self._parent:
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
                              _short(_rcl_reason(exc))) from None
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


def enter_realtime(node) -> None:
    """Give the calling (main) thread the priority in ``TCOPC_RT_PRIORITY`` (if set).

    Call it after every publisher, subscription and model is set up, right before the
    node's loop: threads inherit the policy of the thread that creates them, so DDS and
    BLAS worker threads created later would otherwise run at real-time priority too
    (spinning OpenBLAS workers at SCHED_FIFO starved a whole network in an experiment).
    """
    note = apply_rt_priority(os.environ.get("TCOPC_RT_PRIORITY", ""))
    if note:
        node.get_logger().info(note)


def leave_realtime() -> None:
    """Return the calling thread to normal scheduling (no-op when it is not real-time).

    Called on stop and before shutdown: tearing down DDS waits for DDS threads at normal
    priority; a real-time thread spinning in that wait could starve them (a livelock that
    was observed with two such nodes on two cores).
    """
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def apply_rt_priority(text: str) -> str:
    """``TCOPC_RT_PRIORITY=N`` (1..99): SCHED_FIFO priority N for this process.

    Applied to the calling (main) thread only, after the DDS threads exist, so they keep
    normal priority (no priority inversion against them). Returns a note (empty if unset).
    """
    if not text or text == "0":
        return ""
    try:
        prio = int(text)
        if not 1 <= prio <= 99:
            raise ValueError
    except ValueError:
        return f"TCOPC_RT_PRIORITY: expected an integer 1..99, got {text!r}; ignored"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, AttributeError) as exc:
        return f"real-time priority {prio} not available ({exc}); running with normal scheduling"
    return f"main thread running with SCHED_FIFO priority {prio}"


def diag_status(name: str, hardware_id: str, level: int, message: str,
                values: dict[str, Any]) -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.level = bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return json.dumps([float(x) if isinstance(x, (float, np.floating)) else x for x in v])
    return str(v)


def diag_array(node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = statuses
    return arr


class Throttle:
    """At most one log line per ``period`` s per key; counts what was suppressed."""

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, key: str) -> int | None:
        """None if suppressed; else the number suppressed since the last line."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            return self.suppressed.pop(key, 0)
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return None


def sleep_until(deadline: float, margin: float = 0.0, clock=time.monotonic) -> float:
    """Sleep until ``deadline`` (monotonic s); return the time it woke (monotonic s).

    A coarse ``time.sleep`` to ``margin`` s before the deadline, then a busy wait for
    the rest (``margin = 0``: sleep only; the timer slack is tightened by
    :func:`set_timer_slack`). The hub's tick and the relay's releases both use it.
    """
    now = clock()
    remaining = deadline - now
    if remaining > margin:
        time.sleep(remaining - margin)
    now = clock()
    while now < deadline:
        now = clock()
    return now


def percentile(values, q: float) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.percentile(arr, q)) if arr.size else float("nan")


def write_summary(path: str, data: dict) -> None:
    """Write a JSON summary atomically (``path`` empty: nothing)."""
    if not path:
        return
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    data = {**data, "cpu_user_s": ru.ru_utime, "cpu_system_s": ru.ru_stime,
            "process_uptime_s": time.monotonic() - _START, "threads": _threads()}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default), encoding="utf-8")
    os.replace(tmp, p)


_START = time.monotonic()


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 0


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def set_timer_slack(ns: int = 1000) -> None:
    """Tighten the kernel's timer slack (default 50 µs) for accurate sleeps."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, int(ns), 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass
