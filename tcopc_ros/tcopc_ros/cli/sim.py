"""``tcopc_sim``: run a scenario offline; write ``summary.json``, the paper's figures and, on
request, the time series (``--trajectories``) and the run as a network run's bag (``--bag``).

The output folder also gets the scenario that ran (``scenario.yaml``, overrides applied)
and copies of its trace files (``traces/``), so it can be moved and re-run anywhere.

Exit codes: 0 written; 2 bad arguments or configuration (one-line error, nothing
written); 1 the run could not complete (out of memory, a write failed: one line;
``summary.json``, written last and atomically, is then absent).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..console import OneLineParser, Progress, fail, make_output_dir, positive_float
from ..core.controller import CONTROLLERS, SOLVERS
from ..errors import ConfigError
from ..scenario import BUILTIN_SCENARIOS, load_scenario, parse_q_text, save_scenario_folder
from .scenario_set import add_scenario_set, apply_scenario_set

PROG = "tcopc_sim"


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG,
                           description="Run a TCoPC scenario offline (pure core, no ROS).")
    parser.add_argument("--scenario", required=True,
                        help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) "
                             "or a scenario YAML file")
    parser.add_argument("--controller", choices=CONTROLLERS, help="override the stabilizer")
    parser.add_argument("--solver", choices=SOLVERS, help="override the damping solver")
    parser.add_argument("--q", help="diagonal of Q, comma-separated (e.g. 1,1e-4,1)")
    parser.add_argument("--duration", type=positive_float("--duration"), help="run length, s")
    parser.add_argument("--dt", type=positive_float("--dt"), help="sampling period, s")
    parser.add_argument("--engine", choices=("compiled", "reference"), default="compiled",
                        help="simulation engine (the same results to round-off): 'compiled' "
                             "(numba, milliseconds per run) or 'reference' (the core objects "
                             "stepped one sample at a time in Python)")
    parser.add_argument("--no-figures", action="store_true", help="write no figures")
    parser.add_argument("--trajectories", nargs="?", const="parquet", choices=("parquet", "csv"),
                        help="also write the time series, one column per signal, to "
                             "trajectories.parquet (default) or trajectories.csv")
    parser.add_argument("--bag", nargs="?", const="mcap", choices=("mcap", "sqlite3"),
                        help="also write the run as the rosbag2 bag a network run leaves (same "
                             "topics, types and layouts) to OUT/bag (MCAP by default): "
                             "tcopc_analyze OUT reads it")
    add_scenario_set(parser)
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    return parser


#: Memory the offline engines need per step and per (node x dof) signal, bytes (measured:
#: about 2 kB per step for the paper's three nodes; the recorded history stays in memory).
_BYTES_PER_STEP_SIGNAL = 600


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), if known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_fits_in_memory(scenario, field: str = "--duration") -> None:
    """ConfigError when the run's recorded history would not fit in the available memory."""
    need = scenario.steps * (1 + len(scenario.nodes) * scenario.dof) * _BYTES_PER_STEP_SIGNAL
    avail = _available_memory()
    if avail is not None and need > 0.8 * avail:
        raise ConfigError(field, f"a run that fits in memory (about {need / 1e9:.1f} GB for "
                          f"{scenario.steps} steps, {avail / 1e9:.1f} GB available); shorten "
                          "--duration or raise --dt", scenario.duration)


def _load(args) -> object:
    """The scenario with the command-line overrides; errors name the option that was wrong."""
    q = parse_q_text(args.q) if args.q is not None else None
    # --set first: the dedicated options (--q, --duration, ...) win over a --set of theirs
    scenario = apply_scenario_set(load_scenario(args.scenario), args.set)
    try:
        return scenario.with_overrides(controller=args.controller, solver=args.solver, q=q,
                                       duration=args.duration, dt=args.dt)
    except ConfigError as exc:
        option = {"dt": ("--dt", args.dt), "duration": ("--duration", args.duration)}.get(
            exc.field)
        if option is None or option[1] is None:
            raise
        raise ConfigError(option[0], exc.expected, option[1]) from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = _load(args)
        check_fits_in_memory(scenario)
        out = make_output_dir(args.out)
        if args.bag and (out / "bag").exists():
            raise ConfigError("--bag", f"no bag folder in --out yet (it writes {out / 'bag'})",
                              "<it exists>")
    except ConfigError as exc:
        fail(PROG, exc)
    try:
        return _run(args, scenario, out)
    except MemoryError:
        fail(PROG, ConfigError("--duration", "a run that fits in memory",
                               f"{scenario.duration:g} s ({scenario.steps} steps)"), code=1)
    except OSError as exc:  # e.g. the disk filled up while writing figures
        fail(PROG, ConfigError("--out", "a folder the results can be written to",
                               f"{args.out} ({exc.strerror or exc})"), code=1)


def _run(args, scenario, out: Path) -> int:
    # Imported late: the CLI answers --help and argument errors without numpy/matplotlib start-up.
    from ..sim.engine import run
    from ..sim.faults import describe_faults
    from ..sim.summary import summarize, write_json

    scenario = save_scenario_folder(scenario, out)   # scenario.yaml and traces/: what runs
    if args.engine == "compiled":
        from ..sim.kernel import announce_compile

        announce_compile(PROG)
    start = time.perf_counter()
    result = run(scenario, engine=args.engine,
                 progress=Progress(f"{PROG} {scenario.name}/{scenario.controller.kind}"))
    elapsed = time.perf_counter() - start
    summary = summarize(result)
    summary["engine"] = args.engine
    summary["wall_time_s"] = elapsed
    if not args.no_figures:
        from ..sim.figures import write_figures

        write_figures(result, out)
    if args.trajectories:
        from ..sim.trajectories import FORMATS, trajectory_columns, write_trajectories

        write_trajectories(trajectory_columns(result),
                           out / f"trajectories{FORMATS[args.trajectories]}", args.trajectories)
    if args.bag:
        from ..sim.bag import write_offline_bag

        write_offline_bag(result, out / "bag", storage=args.bag)
    tmp = out / ".summary.json.tmp"
    write_json(tmp, summary)
    os.replace(tmp, out / "summary.json")
    verdict = "DIVERGED" if summary["diverged"] else "stable"
    print(f"{PROG}: {scenario.name} {summary['controller']}/{summary['solver']}: {verdict}, "
          f"min energy {summary['min_energy']:.3g} J, {summary['steps']} steps in {elapsed:.2f} s "
          f"-> {Path(out) / 'summary.json'}")
    faults = describe_faults(summary)
    if faults:
        print(f"{PROG}: {faults}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
