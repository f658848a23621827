"""``tcopc_analyze``: analyze recorded network runs (rosbag2, MCAP or sqlite3).

    tcopc_analyze BAG [BAG ...] --out DIR [--compare-sim | --compare-bag REF_BAG]
                  [--export parquet|csv|foxglove] [--no-figures] [--no-recover] [--quiet]

Exit codes: 0 report written, every invariant holds and the run is complete; 1 report
written and an invariant failed (each failure on one stderr line: the check, the first
failing step and time); 2 bad input (one-line error, nothing written) or an unexpected
error (one line; ``TCOPC_DEBUG=1`` shows the traceback); 3 report written, every
invariant holds, but the run is incomplete (cut short, stopped, or no final hub status).
See docs/analyze.md.
"""

from __future__ import annotations

import os
import sys

from ..console import OneLineParser

PROG = "tcopc_analyze"


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG,
        description="Analyze recorded TCoPC network runs: recompute the energy accounting, "
                    "check the invariants, measure rates, delays and loss, write "
                    "report.json, report.md and figures.",
        epilog="Exit codes: 0 invariants hold (complete run), 1 an invariant failed, 2 bad "
               "input, 3 invariants hold but the run is incomplete.")
    parser.add_argument("bags", nargs="+", metavar="BAG",
                        help="bag folder (with metadata.yaml), run folder holding bag/, or a "
                             ".mcap/.db3 file; several bags are analyzed one by one and "
                             "overlaid")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--compare-sim", action="store_true",
                        help="also run the offline simulator on each bag's scenario, overlay "
                             "and report the differences")
    parser.add_argument("--compare-bag", metavar="REF_BAG",
                        help="compare each bag with this recorded run instead of a fresh "
                             "simulation, e.g. the offline bag tcopc_sim --bag wrote for the "
                             "same scenario (a network run against its offline twin)")
    parser.add_argument("--export", choices=("parquet", "csv", "foxglove"),
                        help="also write each run's time series, one column per signal (the "
                             "columns of tcopc_sim --trajectories), to trajectories.parquet or "
                             "trajectories.csv; foxglove: named channels, one message per "
                             "hub step, to viewer.mcap (opens in Foxglove; docs/viewing.md)")
    parser.add_argument("--no-figures", action="store_true",
                        help="write report.json and report.md only")
    parser.add_argument("--no-recover", action="store_true",
                        help="treat a cut MCAP file as bad input (exit 2) instead of analyzing "
                             "its complete chunks")
    parser.add_argument("--quiet", action="store_true",
                        help="no summary line on stdout (errors and failed invariants still "
                             "go to stderr)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Imported late: --help and argument errors answer without numpy/matplotlib start-up.
    from ..analysis import analyze

    try:
        return analyze(args.bags, args.out, compare_sim=args.compare_sim,
                       figures=not args.no_figures, recover=not args.no_recover,
                       quiet=args.quiet, export=args.export, compare_bag=args.compare_bag)
    except Exception as exc:  # noqa: BLE001 - one line, not a traceback (TCOPC_DEBUG=1: raise)
        if os.environ.get("TCOPC_DEBUG"):
            raise
        text = " ".join(str(exc).split())
        sys.stderr.write(f"{PROG}: error: unexpected {type(exc).__name__} while analyzing "
                         f"{' '.join(args.bags)}: {text} (TCOPC_DEBUG=1 shows the traceback)\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
