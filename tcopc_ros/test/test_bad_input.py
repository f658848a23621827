"""Bad input to every user-facing entry point: one line, non-zero exit, no traceback, no result.

The matrix is :data:`CASES`: each bad input (malformed YAML, a bad Q, bad transfer-function
text, zero/negative rates, dt and durations, unknown scenarios, duplicate or unsafe node
names, unwritable output folders, bad ``--set`` overrides, bad ROS arguments) crossed with
every entry point that accepts it:

* ``tcopc_sim`` (the console script when it is on PATH, else ``python -m tcopc_ros.cli.sim``),
* ``scripts/run_network.py`` and ``scripts/run_network.sh``,
* ``python -m tcopc_ros.ros.params``,
* the node parameters of ``hub_node``, ``remote_node``, ``delay_relay`` and ``recorder``
  (``python -m tcopc_ros.ros.<node> --ros-args ...``: the node exits at start-up, no network).

Each case asserts the rule of docs/bad_input.md:

1. exit status 2;
2. exactly one line on stderr apart from ROS's own log lines (``[ERROR] [...] [rcl]: ...``),
   of the form ``PROG: error: FIELD: expected X, got Y`` with the case's FIELD;
3. no ``Traceback`` anywhere, nothing on stdout;
4. no result: the output folder the case names (``--out``, a bag path) does not exist
   afterwards or is empty — nothing was created or written (not even parameter files).

The shell runner and the nodes always run as subprocesses (three at a time); the Python
CLIs run in-process through their ``main(argv)`` — the same code without ~2 s of
interpreter and python-control start-up each — except a few cases per CLI that also run
as real processes (:func:`in_subprocess`). ``scripts/bad_input_table.py`` runs the whole
list as subprocesses and writes the table of docs/bad_input.md. Processes that could
touch ROS get loopback-only discovery and a domain id of their own (102..109).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import signal
import subprocess
import sys
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from rosenv import ros_env

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"
RUN_SH = ROOT / "scripts" / "run_network.sh"
BUILTIN = ROOT / "tcopc_ros" / "tcopc_ros" / "scenarios" / "paper-impulse.yaml"

#: A log line printed by ROS itself (rcutils), not by tcopc_ros.
ROS_LOG_LINE = re.compile(r"^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] \[")
#: A folder that cannot be created, even by root: /proc accepts no new entries.
PROC_OUT = "/proc/tcopc_bad_input/out"


# ---------------------------------------------------------------------------- bad files
def _edit(old: str, new: str):
    def make(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return make


#: Bad scenario / parameter files: name -> (edit of the built-in paper-impulse, description).
BAD_FILES = {
    "malformed.yaml": (lambda _t: "dt: 0.001\nduration: [1, 2\nhub: {model: x}\n",
                       "an unclosed '[' (not YAML)"),
    "q_asym.yaml": (_edit("q: [1, 1, 1]", "q: [[1, 2, 0], [0, 1, 0], [0, 0, 1]]"),
                    "controller.q is a non-symmetric 3x3 matrix"),
    "tf_parse.yaml": (_edit('impedance: "10*s + 5 + 400/s"', 'impedance: "10*s + * 5"'),
                      "nodes[0].impedance does not parse"),
    "tf_improper.yaml": (_edit('impedance: "10*s + 5 + 400/s"', 'impedance: "s^3 + 1"'),
                         "nodes[0].impedance has relative degree -3"),
    "hub_model.yaml": (_edit('model: "s/(0.5*s^2 + 15*s + 1)"', 'model: "s^2/(s + 1)"'),
                       "hub.model is not a mass-spring-damper admittance"),
    "dt_zero.yaml": (_edit("dt: 0.001", "dt: 0"), "dt is 0"),
    "dt_negative.yaml": (_edit("dt: 0.001", "dt: -0.001"), "dt is negative"),
    "duration_zero.yaml": (_edit("duration: 20.0", "duration: 0"), "duration is 0"),
    "duplicate.yaml": (_edit("name: node3", "name: node1"), "two nodes are named node1"),
    "evil_name.yaml": (_edit("name: node3", 'name: "../evil"'),
                       "a node is named ../evil (would escape folders and topic names)"),
    "alias_bomb.yaml": (lambda t: t.replace("q: [1, 1, 1]", "q: *l9").replace(
        "controller:", "\n".join(
            ["x0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
            + [f"x{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 10) + "]" for i in range(1, 10)])
        + "\ncontroller:", 1), "a YAML alias bomb (10^10 values once expanded)"),
    "bad_params.yaml": (lambda _t: "/**/hub:\n  ros__parameters:\n    q: [1, 2\n",
                        "a ROS parameter file that is not YAML"),
    "trace_passwd.yaml": (_edit("input:\n  type: impulse\n  magnitude: 1.0   # N*s\n"
                                "  time: 0.0        # s",
                                "input: {type: trace, file: /etc/passwd}"),
                          "the operator input is a trace file that is not CSV (/etc/passwd)"),
    "unknown_key.yaml": (_edit("  xi: auto", "  xi: auto\n  max_force: 100"),
                         "hub has a key it does not know (max_force)"),
}


def write_bad_files(folder: Path) -> Path:
    """Write :data:`BAD_FILES` (and ``a_file``, a regular file) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    text = BUILTIN.read_text(encoding="utf-8")
    for name, (make, _desc) in BAD_FILES.items():
        (folder / name).write_text(make(text), encoding="utf-8")
    (folder / "a_file").write_text("a regular file, not a folder\n", encoding="utf-8")
    return folder


# -------------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One bad input given to one entry point.

    ``args`` may contain ``{d}`` (the folder of the bad files) and ``{out}`` (a fresh
    output path); CLI entry points get ``--out {out}`` appended unless ``out`` is given.
    """

    bad: str                 # which bad input (a row group of the table)
    entry: str               # tcopc_sim | run_network.py | run_network.sh | params | <node>
    args: tuple[str, ...]
    field: str               # the FIELD the error line must name
    out: str | None = None   # the output path to check (default: {out})
    xfail: str = ""          # reason, when the fix is in a file owned elsewhere


CLI = ("tcopc_sim", "run_network.py", "run_network.sh", "params")
NETWORK_CLI = ("run_network.py", "run_network.sh", "params")
NODES = ("hub_node", "remote_node", "delay_relay", "recorder")
HUB2 = ("-p", "node_names:=[a,b]")


def _cli(bad: str, args: tuple[str, ...], field: str, entries=CLI, out: str | None = None):
    return [Case(bad, e, args, field, out) for e in entries]


CASES: list[Case] = [
    # malformed YAML
    *_cli("malformed YAML", ("--scenario", "{d}/malformed.yaml"), "scenario"),
    Case("malformed YAML", "hub_node", ("--params-file", "{d}/bad_params.yaml"),
         "--params-file"),
    Case("malformed YAML", "remote_node", ("--params-file", "{d}/bad_params.yaml"),
         "--params-file"),
    Case("malformed YAML", "hub_node", ("-p", "q:=[1.0,"), "-p q"),
    Case("YAML alias bomb", "tcopc_sim", ("--scenario", "{d}/alias_bomb.yaml"), "scenario"),
    Case("YAML alias bomb", "params", ("--scenario", "{d}/alias_bomb.yaml"), "scenario"),
    Case("missing parameter file", "delay_relay", ("--params-file", "{d}/no_such.yaml"),
         "--params-file"),
    # Q
    *_cli("Q not symmetric", ("--scenario", "{d}/q_asym.yaml"), "controller.q"),
    *_cli("Q not symmetric", ("--set", "hub.q=[1, 2, 0, 0, 1, 0, 0, 0, 1]"), "--set hub.q",
          NETWORK_CLI),
    Case("Q not symmetric", "hub_node", (*HUB2, "-p", "q:=[1.0, 2.0, 0.0, 1.0]"),
         "parameter q"),
    *_cli("Q not positive definite", ("--q", "1,-1,1"), "controller.q"),
    Case("Q not positive definite", "hub_node", (*HUB2, "-p", "q:=[1.0, -1.0]"),
         "parameter q"),
    *_cli("Q of the wrong size", ("--q", "1,2"), "controller.q"),
    Case("Q of the wrong size", "hub_node", (*HUB2, "-p", "q:=[1.0]"), "parameter q"),
    *_cli("Q not numbers", ("--q", "a,b,c"), "--q"),
    # transfer functions
    *_cli("transfer function does not parse", ("--scenario", "{d}/tf_parse.yaml"),
          "nodes[0].impedance"),
    Case("transfer function does not parse", "remote_node", ("-p", "impedance:='10*s + * 5'"),
         "parameter impedance"),
    Case("transfer function does not parse", "remote_node",
         ("-p", "impedance:='__import__(\"os\").system(\"true\")'"), "parameter impedance"),
    Case("transfer function does not parse", "remote_node", ("-p", "impedance:=2s"),
         "parameter impedance"),   # Python warns "invalid decimal literal" before failing
    *_cli("transfer function too improper", ("--scenario", "{d}/tf_improper.yaml"),
          "nodes[0].impedance"),
    *_cli("transfer function too improper", ("--set", "node1.impedance=s^3 + 1"),
          "--set node1.impedance", NETWORK_CLI),
    Case("transfer function too improper", "remote_node", ("-p", "impedance:='s^3 + 1'"),
         "parameter impedance"),
    *_cli("hub model not a mass-spring-damper", ("--scenario", "{d}/hub_model.yaml"),
          "hub.model"),
    # rates, dt, durations
    *_cli("rate zero", ("--rate", "0"), "--rate", NETWORK_CLI),
    *_cli("rate zero", ("--set", "hub.rate=0"), "--set hub.rate", NETWORK_CLI),
    Case("rate zero", "hub_node", (*HUB2, "-p", "q:=[1.0, 1.0]", "-p", "rate:=0.0"),
         "parameter rate"),
    Case("rate zero", "remote_node", ("-p", "impedance:=s", "-p", "rate:=0.0"),
         "parameter rate"),
    *_cli("rate negative", ("--rate", "-5"), "--rate", NETWORK_CLI),
    Case("rate negative", "hub_node", (*HUB2, "-p", "q:=[1.0, 1.0]", "-p", "rate:=-5.0"),
         "parameter rate"),
    Case("rate negative", "remote_node", ("-p", "impedance:=s", "-p", "rate:=-5"),
         "parameter rate"),
    *_cli("rate not a number", ("--rate", "fast"), "--rate", NETWORK_CLI),
    Case("dt zero", "tcopc_sim", ("--dt", "0"), "--dt"),
    *_cli("dt zero", ("--scenario", "{d}/dt_zero.yaml"), "dt"),
    Case("dt negative", "tcopc_sim", ("--dt", "-0.001"), "--dt"),
    *_cli("dt negative", ("--scenario", "{d}/dt_negative.yaml"), "dt"),
    *_cli("duration zero", ("--duration", "0"), "--duration"),
    *_cli("duration zero", ("--scenario", "{d}/duration_zero.yaml"), "duration"),
    *_cli("duration negative", ("--duration", "-1"), "--duration"),
    Case("duration negative", "hub_node", (*HUB2, "-p", "q:=[1.0, 1.0]", "-p", "duration:=-1.0"),
         "parameter duration"),
    Case("delay negative", "delay_relay", ("-p", "node_names:=[a]", "-p", "delay.a.type:=constant",
                                           "-p", "delay.a.round_trip:=-0.1"),
         "parameter delay.a.round_trip"),
    Case("duration too long for memory", "tcopc_sim", ("--duration", "86400", "--dt", "1e-5"),
         "--duration"),
    # names
    *_cli("unknown scenario", ("--scenario", "no-such-scenario"), "scenario"),
    *_cli("unknown scenario", ("--scenario", "{d}/no_such_file.yaml"), "scenario"),
    *_cli("unknown controller", ("--controller", "pid"), "--controller"),
    *_cli("duplicate node names", ("--scenario", "{d}/duplicate.yaml"), "nodes[2].name"),
    Case("duplicate node names", "hub_node", ("-p", "node_names:=[a,a]", "-p", "q:=[1.0, 1.0]"),
         "parameter node_names"),
    Case("duplicate node names", "delay_relay", ("-p", "node_names:=[a,a]",),
         "parameter node_names"),
    Case("duplicate node names", "recorder", ("-p", "node_names:=[a,a]", "-p",
                                              "bag_path:={out}"), "parameter node_names"),
    *_cli("unsafe node name", ("--scenario", "{d}/evil_name.yaml"), "nodes[2].name"),
    Case("unsafe node name", "hub_node", ("-p", "node_names:=['../evil',b]", "-p",
                                          "q:=[1.0, 1.0]"), "parameter node_names"),
    Case("unsafe node name", "delay_relay", ("-p", "node_names:=['../evil']",),
         "parameter node_names"),
    Case("unsafe node name", "recorder", ("-p", "node_names:=[a/b]", "-p", "bag_path:={out}"),
         "parameter node_names"),
    Case("unsafe node name", "remote_node", ("-p", "impedance:=s", "-p", "link_name:=a/b"),
         "parameter link_name"),
    # output folders
    *_cli("output folder under a regular file", (), "--out", out="{d}/a_file/sub"),
    *_cli("output folder in /proc", (), "--out", out=PROC_OUT),
    *_cli("output path outside --out", ("--set", "recorder.bag_path=/tmp/tcopc_elsewhere"),
          "--set recorder.bag_path", NETWORK_CLI),
    *_cli("output path outside --out", ("--set", "hub.summary_file=../escaped.json"),
          "--set hub.summary_file", NETWORK_CLI),
    Case("output folder under a regular file", "recorder",
         ("-p", "node_names:=[a]", "-p", "bag_path:={d}/a_file/bag"), "parameter bag_path",
         out="{d}/a_file/bag"),
    Case("output folder in /proc", "recorder", ("-p", "node_names:=[a]", "-p",
                                                "bag_path:=/proc/tcopc_bad_input"),
         "parameter bag_path", out="/proc/tcopc_bad_input"),
    # overrides and ROS arguments
    *_cli("unknown process in --set", ("--set", "nosuch.rate=1"), "--set", NETWORK_CLI),
    *_cli("unknown parameter in --set", ("--set", "hub.nonexistent=3"), "--set hub.nonexistent",
          NETWORK_CLI),
    *_cli("trace file not CSV", ("--scenario", "{d}/trace_passwd.yaml"), "input.file"),
    *_cli("xi above the hub's index", ("--set", "hub.xi=100"), "--set hub.xi", NETWORK_CLI),
    Case("xi above the hub's index", "hub_node", (*HUB2, "-p", "q:=[1.0, 1.0]", "-p",
                                                  "xi:=100.0"), "parameter xi"),
    Case("bad ROS arguments", "hub_node", ("--bogus",), "--ros-args"),
    Case("bad ROS arguments", "hub_node", ("-r", "__node:=a/b"), "--ros-args"),
    Case("wrong parameter type", "remote_node", ("-p", "impedance:=s", "-p", "dof:=two"),
         "parameter dof"),
    # issue 19: an unknown key names the key; tcopc_sim has --set PATH=VALUE
    *_cli("unknown scenario key", ("--scenario", "{d}/unknown_key.yaml"), "hub.max_force"),
    Case("unknown scenario key", "tcopc_sim", ("--set", "hub.max_force=100"),
         "--set hub.max_force"),
    Case("bad --set item", "tcopc_sim", ("--set", "hub"), "--set"),
    Case("bad --set item", "tcopc_sim", ("--set", "nodes[x].delay.a=1"), "--set nodes[x].delay.a"),
    Case("bad --set item", "tcopc_sim", ("--set", "nodes[0].delay.a=[1,"),
         "--set nodes[0].delay.a"),
]


def case_id(case: Case) -> str:
    slug = re.sub(r"[^a-z0-9]+", "_", case.bad.lower()).strip("_")
    return f"{slug}-{case.entry}-{CASES.index(case)}"


# ------------------------------------------------------------------------------ running
def case_env() -> dict:
    """Loopback-only discovery, no ROS_LOCALHOST_ONLY, a fresh domain id, no tracebacks."""
    env = ros_env()
    env.pop("TCOPC_TRACEBACK", None)
    return env


def sim_command() -> list[str]:
    exe = shutil.which("tcopc_sim")
    return [exe] if exe else [sys.executable, "-m", "tcopc_ros.cli.sim"]


def command(case: Case, d: Path, out: str, display: bool = False) -> list[str]:
    """The argv of ``case`` (``display``: the short form shown in docs/bad_input.md)."""
    args = [a.format(d=d, out=out) for a in case.args]
    if case.entry in NODES:
        base = ["python" if display else sys.executable, "-m", f"tcopc_ros.ros.{case.entry}"]
        return [*base, "--ros-args", *args]
    base = {
        "tcopc_sim": ["tcopc_sim"] if display else sim_command(),
        "run_network.py": ["scripts/run_network.py"] if display else [sys.executable,
                                                                       str(RUN_PY)],
        "run_network.sh": ["scripts/run_network.sh"] if display else ["bash", str(RUN_SH)],
        "params": ["python", "-m", "tcopc_ros.ros.params"] if display else [
            sys.executable, "-m", "tcopc_ros.ros.params"],
    }[case.entry]
    if case.entry != "tcopc_sim" and "--scenario" not in args:
        args = ["--scenario", "paper-impulse", *args]
    if case.entry == "tcopc_sim" and "--scenario" not in args:
        args = ["--scenario", "paper-impulse", *args]
    return [*base, *args, "--out", case.out.format(d=d) if case.out else out]


@dataclass
class Outcome:
    case: Case
    argv: list[str]
    returncode: int
    stdout: str
    stderr: str
    out: Path

    @property
    def error_lines(self) -> list[str]:
        """stderr without blank lines and without ROS's own log lines."""
        return [ln for ln in self.stderr.splitlines()
                if ln.strip() and not ROS_LOG_LINE.match(ln)]


def run_case(case: Case, d: Path, work: Path, index: int) -> Outcome:
    """Run ``case`` as a subprocess (exactly what a user types)."""
    out = str(work / f"out{index}")
    argv = command(case, d, out)
    # its own process group: should a regression ever start a network, a timeout stops
    # the whole group (SIGINT first: the runners then stop the nodes they started)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=case_env(), cwd=work, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        for sig, wait in ((signal.SIGINT, 30), (signal.SIGKILL, 10)):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
            try:
                stdout, stderr = proc.communicate(timeout=wait)
                break
            except subprocess.TimeoutExpired:
                continue
        else:  # pragma: no cover
            stdout, stderr = "", ""
        stderr += "\n(timed out: stopped)"
    checked = Path(case.out.format(d=d) if case.out else out)
    return Outcome(case, argv, proc.returncode, stdout, stderr, checked)


def _entry_main(entry: str):
    if entry == "tcopc_sim":
        from tcopc_ros.cli.sim import main
    elif entry == "run_network.py":
        from tcopc_ros.ros.runner import main
    else:
        from tcopc_ros.ros.params import main
    return main


def run_case_in_process(case: Case, d: Path, work: Path, index: int) -> Outcome:
    """Run a Python CLI case by calling its ``main(argv)`` (the console script's target).

    The same code as the subprocess minus interpreter start-up (python-control's import
    alone costs ~2 s of CPU per process); stdout/stderr are captured, ``SystemExit`` gives
    the exit status, and an escaping exception is recorded as a traceback on stderr.
    """
    out = str(work / f"out{index}")
    argv = command(case, d, out)
    skip = {"tcopc_sim": len(sim_command()), "run_network.py": 2, "params": 3}[case.entry]
    args = argv[skip:]
    main = _entry_main(case.entry)
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        try:
            code = main(args)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # noqa: BLE001 - recorded as the traceback a user would see
            traceback.print_exc(file=err)
            code = 1
    checked = Path(case.out.format(d=d) if case.out else out)
    return Outcome(case, argv, int(code or 0), std.getvalue(), err.getvalue(), checked)


#: Cases of the Python CLIs also run as real processes in the test (the rest in-process).
def in_subprocess(case: Case) -> bool:
    return case.entry not in ("tcopc_sim", "run_network.py", "params") or case.bad in (
        "malformed YAML", "output folder in /proc", "Q not symmetric", "unknown controller")


def run_all(cases: list[Case], d: Path, work: Path, workers: int = 3,
            everything_in_subprocesses: bool = False) -> dict[int, Outcome]:
    """Run ``cases``: subprocess cases three at a time, in-process cases meanwhile."""
    results: dict[int, Outcome] = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {CASES.index(c): pool.submit(run_case, c, d, work, CASES.index(c))
                   for c in cases if everything_in_subprocesses or in_subprocess(c)}
        for c in cases:
            i = CASES.index(c)
            if i not in futures:
                results[i] = run_case_in_process(c, d, work, i)
        results.update({i: f.result() for i, f in futures.items()})
    return results


def problems(res: Outcome) -> list[str]:
    """What is wrong with an outcome under the rule of docs/bad_input.md ([] if nothing)."""
    bad = []
    if res.returncode != 2:
        bad.append(f"exit status {res.returncode}, expected 2")
    if "Traceback" in res.stderr or "Traceback" in res.stdout:
        bad.append("a traceback")
    lines = res.error_lines
    if len(lines) != 1:
        bad.append(f"{len(lines)} error lines, expected 1")
    elif not any(f"{res.case.field}: {form}expected " in lines[0]
                 for form in ("", "unknown key; ")) or ", got " not in lines[0]:
        bad.append(f"the line does not read '{res.case.field}: expected ..., got ...'")
    if [ln for ln in res.stdout.splitlines() if ln.strip() and not ROS_LOG_LINE.match(ln)]:
        bad.append("output on stdout")
    if res.out.is_dir() and any(res.out.iterdir()) or res.out.is_file():
        bad.append(f"{res.out} was written")
    return bad


# -------------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory) -> dict[int, Outcome]:
    """Run every case this session selected (all of them by default), three at a time."""
    wanted = {item.callspec.params["case"] for item in request.session.items
              if item.module is request.module and hasattr(item, "callspec")
              and "case" in item.callspec.params}
    base = tmp_path_factory.mktemp("bad_input")
    d = write_bad_files(base / "bad")
    work = base / "work"
    work.mkdir()
    return run_all([c for c in CASES if c in wanted], d, work)


def _marks(case: Case) -> list:
    marks = [pytest.mark.ros] if case.entry in NODES else []  # starts a ROS node process
    if case.xfail:
        marks.append(pytest.mark.xfail(reason=case.xfail, strict=False))
    return marks


@pytest.mark.parametrize("case", [pytest.param(c, id=case_id(c), marks=_marks(c))
                                  for c in CASES])
def test_bad_input_one_line_exit_2_no_result(case, outcomes):
    res = outcomes[CASES.index(case)]
    assert not problems(res), (problems(res), res.argv, res.stderr[-2000:], res.stdout[-500:])


def test_every_kind_of_bad_input_reaches_every_entry_point_that_accepts_it():
    """The matrix is complete: the issue's bad inputs x the entry points that accept them."""
    def entries(bad: str) -> set[str]:
        return {c.entry for c in CASES if c.bad == bad}

    for bad in ("malformed YAML", "Q not symmetric", "Q not positive definite",
                "Q of the wrong size", "transfer function does not parse",
                "transfer function too improper", "dt zero", "dt negative", "duration zero",
                "duration negative", "unknown scenario", "duplicate node names",
                "output folder under a regular file", "output folder in /proc"):
        assert set(CLI) <= entries(bad), bad
    for bad in ("rate zero", "rate negative"):
        assert set(NETWORK_CLI) | {"hub_node", "remote_node"} <= entries(bad), bad
    assert {"hub_node", "delay_relay", "recorder"} <= entries("duplicate node names")
    assert {"hub_node", "delay_relay", "recorder", "remote_node"} <= entries("unsafe node name")
    assert "remote_node" in entries("transfer function too improper")
    assert len(set(CASES)) == len(CASES)


def test_bad_files_differ_from_the_builtin_only_where_described(tmp_path):
    d = write_bad_files(tmp_path)
    builtin = BUILTIN.read_text(encoding="utf-8").splitlines()
    for name in ("q_asym.yaml", "tf_parse.yaml", "dt_zero.yaml", "duplicate.yaml"):
        changed = [a for a, b in zip(builtin, (d / name).read_text().splitlines()) if a != b]
        assert len(changed) == 1, (name, changed)
