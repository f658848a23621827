#!/usr/bin/env python3
"""Regenerate the table of docs/bad_input.md by running every bad-input case as a process.

    scripts/bad_input_table.py [--files DIR] [--doc docs/bad_input.md] [--check]

The cases are :data:`CASES` of ``tcopc_ros/test/test_bad_input.py`` (the test runs the same
list). Every case runs as a subprocess exactly as shown in the table (``bad/`` is the folder
of the generated bad files, ``out/`` a fresh output folder); the table records the exit
status, the one error line and whether the case met the rule (exit 2, one line naming the
field, no traceback, nothing written). ``--files DIR`` keeps the bad files in DIR (default:
a temporary folder). ``--check`` writes nothing and exits 1 if any case breaks the rule.
Nodes run with loopback-only discovery and a domain id in 102..109.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shlex
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
START, END = "<!-- bad-input-table:start -->", "<!-- bad-input-table:end -->"


def _cases_module():
    path = ROOT / "tcopc_ros" / "test" / "test_bad_input.py"
    sys.path.insert(0, str(path.parent))   # its helper module (rosenv), as pytest does
    spec = importlib.util.spec_from_file_location("bad_input_cases", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ").strip()


def _code(text: str) -> str:
    return "`" + _cell(text).replace("`", "'") + "`"


def _shell(argv: list[str]) -> str:
    """A command line to copy into bash (double quotes where they suffice)."""
    words = []
    for arg in argv:
        if re.fullmatch(r"[\w@%+=:,./-]+", arg):
            words.append(arg)
        elif not re.search(r'["$`\\!]', arg):
            words.append(f'"{arg}"')
        else:
            words.append(shlex.quote(arg))
    return " ".join(words)


def build_table(files: Path, work: Path) -> tuple[str, int]:
    """The markdown table and the number of cases that break the rule."""
    t = _cases_module()
    d = t.write_bad_files(files)
    results = t.run_all(list(t.CASES), d, work, everything_in_subprocesses=True)
    rows = ["| # | bad input | entry point | command | exit | what happened | rule |",
            "|---|---|---|---|---|---|---|"]
    broken = 0
    for i, case in enumerate(t.CASES):
        res = results[i]
        shown = _shell(t.command(case, Path("bad"), "out", display=True))
        lines = res.error_lines
        said = lines[0] if len(lines) == 1 else " / ".join(lines) or "(nothing on stderr)"
        for real, short in ((str(d), "bad"), (str(work / f"out{i}"), "out"), (str(work), ".")):
            said = said.replace(real, short)
        bad = t.problems(res)
        broken += bool(bad) and not case.xfail
        verdict = "ok" if not bad else ("known gap: " if case.xfail else "BROKEN: ") \
            + "; ".join(bad)
        rows.append(f"| {i + 1} | {_cell(case.bad)} | {case.entry} | {_code(shown)} | "
                    f"{res.returncode} | {_code(said)} | {_cell(verdict)} |")
    return "\n".join(rows) + "\n", broken


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", help="folder for the generated bad files (default: temporary)")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "bad_input.md"))
    ap.add_argument("--check", action="store_true",
                    help="do not write; exit 1 if a case breaks the rule")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="tcopc_bad_input_") as tmp:
        files = Path(args.files) if args.files else Path(tmp) / "bad"
        work = Path(tmp) / "work"
        work.mkdir()
        table, broken = build_table(files, work)
    doc = Path(args.doc)
    text = doc.read_text(encoding="utf-8")
    if START not in text or END not in text:
        print(f"bad_input_table: error: --doc: expected a file with {START} and {END}, "
              f"got {doc}", file=sys.stderr)
        return 2
    head, rest = text.split(START, 1)
    _old, tail = rest.split(END, 1)
    new = head + START + "\n" + table + END + tail
    if args.check:
        print(f"bad_input_table: {broken} case(s) break the rule")
        return 0 if broken == 0 else 1
    doc.write_text(new, encoding="utf-8")
    print(f"bad_input_table: {table.count(chr(10)) - 2} cases, {broken} break the rule "
          f"-> {doc}")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
