"""``tcopc_study``: Monte Carlo studies and sweeps of scenarios, and replaying one of their runs.

    tcopc_study --study FILE --out DIR [--workers N | --scheduler tcp://HOST:PORT]
                [--set PATH=VALUE ...] [--perturb R [--perturb-relative X]
                [--perturb-path PATH ...]] [--paired A,B ...]
    tcopc_study --replay DIR RUN_ID [--variant NAME] [--perturbation P] --out FILE.yaml

Exit codes: 0 written; 2 bad arguments, study file or sampled scenario (one line,
nothing written); 1 a run failed or the results could not be written (one line);
130 interrupted (Ctrl-C or SIGTERM: the workers are stopped, nothing is written).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from ..console import OneLineParser, fail, make_output_dir
from ..errors import ConfigError
from .scenario_set import add_scenario_set, scenario_set_items

PROG = "tcopc_study"


def _count(field: str, upper: int = 4096):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if not 1 <= value <= upper:
            import argparse

            raise argparse.ArgumentTypeError(f"{field}: expected an integer from 1 to {upper}, "
                                             f"got {text!r}")
        return value

    return parse


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description="Run a study (Monte Carlo draws and sweeps of "
                           "a scenario, several variants on each network) or replay one run.")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--study", help="study YAML file (docs/study.md)")
    what.add_argument("--replay", nargs=2, metavar=("DIR", "RUN_ID"),
                      help="write the concrete scenario of run RUN_ID of the study in DIR")
    parser.add_argument("--out", required=True,
                        help="output folder (--study) or scenario YAML file (--replay)")
    parser.add_argument("--workers", type=_count("--workers"),
                        help="local worker processes (default: every core)")
    parser.add_argument("--scheduler", help="address of a running Dask scheduler, "
                        "e.g. tcp://10.0.0.5:8786 (its workers need tcopc_ros installed)")
    parser.add_argument("--group-size", type=_count("--group-size"),
                        help="runs per work unit (default: 40; a network's variants stay together)")
    parser.add_argument("--runs", type=_count("--runs", 1_000_000),
                        help="random draws per grid point, instead of the study file's 'runs' "
                             "(the first N networks of the full study: same seed, same draws)")
    parser.add_argument("--variant", help="variant to replay (needed when the study has several)")
    parser.add_argument("--no-figures", action="store_true", help="no report figures")
    parser.add_argument("--perturb", type=int, metavar="R",
                        help="rerun every network R more times with a round-off-size "
                             "perturbation (the study file's perturb.repeats; 0: none)")
    parser.add_argument("--perturb-relative", type=float, metavar="X",
                        help="relative size of the perturbation (perturb.relative, "
                             "default 1e-12)")
    parser.add_argument("--perturb-path", action="append", metavar="PATH",
                        help="a scenario field to perturb (repeatable; perturb.paths, "
                             "default controller.q[*])")
    parser.add_argument("--paired", action="append", metavar="A,B",
                        help="a pair of variants the report compares network by network "
                             "(repeatable; report.paired)")
    parser.add_argument("--perturbation", type=int, metavar="P",
                        help="with --replay: the perturbed rerun P of the run (0: as drawn)")
    add_scenario_set(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.replay:
            return _replay(args)
        return _study(args)
    except ConfigError as exc:
        fail(PROG, exc)
    except KeyboardInterrupt:
        sys.stderr.write(f"\n{PROG}: interrupted: the workers were stopped, nothing was "
                         "written\n")
        return 130


def _replay(args) -> int:
    from ..study.run import replay

    folder, run_text = args.replay
    try:
        run = int(run_text)
    except ValueError:
        raise ConfigError("RUN_ID", "a run id (an integer, the 'run' column)", run_text) from None
    if args.set:
        raise ConfigError("--set", "nothing with --replay (the study's own set: is replayed)",
                          args.set[0])
    for option in ("workers", "scheduler", "group_size", "runs", "perturb", "perturb_relative",
                   "perturb_path", "paired"):
        if getattr(args, option) is not None:
            raise ConfigError(f"--{option.replace('_', '-')}", "nothing with --replay",
                              getattr(args, option))
    _, text = replay(Path(folder), run, args.variant, args.perturbation or 0)
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        fail(PROG, ConfigError("--out", "a writable file path", f"{out} ({exc.strerror})"),
             code=1)
    print(f"{PROG}: run {run} -> {out}")
    return 0


def _command_line_study(args):
    """The study file with the command line's additions: ``--set`` items in its ``set:``
    (they win over its own), ``--perturb*`` in its ``perturb:``, ``--paired`` in its
    ``report.paired`` (they replace the file's)."""
    from ..scenario import load_yaml_file
    from ..study.spec import load_study, parse_study
    from ..wire.set_items import parse_set_items
    from .scenario_set import FORM

    items = args.set or []
    scenario_set_items(items)                    # one-line errors naming --set first
    perturb = {}
    if args.perturb is not None:
        if not 0 <= args.perturb <= 100:
            raise ConfigError("--perturb", "an integer from 0 to 100", args.perturb)
        perturb["repeats"] = args.perturb
    if args.perturb_relative is not None:
        perturb["relative"] = args.perturb_relative
    if args.perturb_path:
        perturb["paths"] = list(args.perturb_path)
    pairs = []
    for text in args.paired or []:
        pair = [p.strip() for p in text.split(",")]
        if len(pair) != 2 or not all(pair):
            raise ConfigError("--paired", "two variant names A,B", text)
        pairs.append(pair)
    path = Path(args.study)
    if not (items or perturb or pairs) or not path.is_file():
        return load_study(path)                  # its own error about the file
    raw = load_yaml_file(path, "--study")
    if isinstance(raw, dict):
        if items and isinstance(raw.get("set") or {}, dict):
            raw["set"] = {**(raw.get("set") or {}), **dict(parse_set_items(items, FORM))}
        if perturb and isinstance(raw.get("perturb") or {}, dict):
            raw["perturb"] = {**(raw.get("perturb") or {}), **perturb}
        if pairs and isinstance(raw.get("report") or {}, dict):
            raw["report"] = {**(raw.get("report") or {}), "paired": pairs}
    return parse_study(raw, base_dir=path.parent, default_name=path.stem)


def _is_family_file(path_text: str) -> bool:
    """Whether ``--study`` names a family study (``families:``, studies/baselines.yaml)."""
    from ..scenario import load_yaml_file
    from ..study.families import is_family_study

    path = Path(path_text)
    return path.is_file() and is_family_study(load_yaml_file(path, "--study"))


def _families(args) -> int:
    """``tcopc_study --study FAMILIES.yaml``: every family as a study, then side by side."""
    from ..study.execute import RunFailed
    from ..study.families import load_family_study, markdown_table, run_family_study
    from ..study.progress import RunProgress
    from ..study.run import run_study
    from ..wire.set_items import parse_set_items
    from .scenario_set import FORM

    for option, value in (("--perturb", args.perturb), ("--perturb-relative",
                                                         args.perturb_relative),
                          ("--perturb-path", args.perturb_path), ("--paired", args.paired)):
        if value:
            raise ConfigError(option, "nothing with a family study (its file's perturb: and "
                              "report.paired: apply to every family)", value)
    scenario_set_items(args.set)                 # one-line errors naming --set first
    items = dict(parse_set_items(args.set, FORM)) if args.set else None
    fs = load_family_study(args.study, items, args.runs)
    out = make_output_dir(args.out)
    if not args.scheduler:
        from ..sim.kernel import announce_compile, warm_up

        announce_compile(PROG)
        warm_up()
    progress = RunProgress(f"{PROG} {fs.name}", fs.total_rows)

    def run_one(spec, folder):
        return run_study(spec, folder, workers=args.workers, scheduler=args.scheduler,
                         group_size=args.group_size, on_runs=progress.advance,
                         figures=not args.no_figures)

    try:
        result = run_family_study(fs, out, run_one, figures=not args.no_figures)
    except RunFailed as exc:
        fail(PROG, exc, code=2 if exc.config else 1)
    except OSError as exc:
        fail(PROG, ConfigError("--out", "a folder the results can be written to",
                               f"{out} ({exc.strerror or exc})"), code=1)
    print(f"{PROG}: {fs.name}: {result['rows']} runs in {len(fs.families)} families in "
          f"{result['wall_time_s']:.1f} s -> {out / 'report.md'}")
    print(markdown_table(result), end="")
    return 0


def _stop(signum, frame) -> None:
    raise KeyboardInterrupt


def _study(args) -> int:
    if args.scheduler is not None and args.workers is not None:
        raise ConfigError("--workers", "nothing with --scheduler (the cluster has its workers)",
                          args.workers)
    if args.variant is not None:
        raise ConfigError("--variant", "nothing with --study (it is for --replay)", args.variant)
    if args.perturbation is not None:
        raise ConfigError("--perturbation", "nothing with --study (it is for --replay; "
                          "--perturb R reruns a study's networks)", args.perturbation)
    from ..study.execute import RunFailed
    from ..study.progress import RunProgress
    from ..study.run import run_study
    from ..study.spec import with_runs

    signal.signal(signal.SIGTERM, _stop)  # a kill stops the workers like Ctrl-C does
    if _is_family_file(args.study):
        return _families(args)
    spec = _command_line_study(args)
    if args.runs is not None:
        spec = with_runs(spec, args.runs)
    out = make_output_dir(args.out)
    rows = spec.total_runs * len(spec.variants) * (spec.repeats + 1)
    if not args.scheduler:
        # compile (or load) the kernel once here: the forked workers inherit it instead of
        # each compiling its own copy on a cold cache
        from ..sim.kernel import announce_compile, warm_up

        announce_compile(PROG)
        warm_up()
    progress = RunProgress(f"{PROG} {spec.name}", rows)
    try:
        study = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                          group_size=args.group_size, on_runs=progress.advance,
                          figures=not args.no_figures)
    except RunFailed as exc:
        fail(PROG, exc, code=2 if exc.config else 1)
    except OSError as exc:
        fail(PROG, ConfigError("--out", "a folder the results can be written to",
                               f"{out} ({exc.strerror or exc})"), code=1)
    info = study["run"]
    reruns = f" x {spec.repeats + 1} reruns" if spec.repeats else ""
    print(f"{PROG}: {spec.name}: {rows} runs ({spec.total_runs} networks x "
          f"{len(spec.variants)} variants{reruns}) in {info['wall_time_s']:.1f} s "
          f"({info['runs_per_s']:.2f} runs/s, engine {info['engine']}) -> {out / 'report.md'}")
    for name, entry in study["variants"].items():
        stable = entry["stable_fraction"]
        passive = entry["passive_fraction"]
        print(f"  {name:<24} stable {100 * stable:5.1f} %   passive {100 * passive:5.1f} %"
              if stable is not None and passive is not None else f"  {name}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
