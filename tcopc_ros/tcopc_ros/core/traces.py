"""Trace files: ``time,value`` CSV rows, read safely, and where a scenario's traces come from.

Delay traces (``nodes[i].delay.file``) and force traces (``input.file``) are read by
:func:`parse_trace_text`: only numbers are read (``float`` of each cell), ``#`` lines
are comments and a non-numeric first row is a header. An error names the file, the
line and what was wrong::

    input.file: expected rows of 'time,force' numbers in f.csv, got <line 3: 1 column,
    expected 2 (time,force): '1.0'>

It quotes a line only when it looks like a row of numbers (digits, signs, dots,
exponents, commas, quotes, blanks), and then at most :data:`EXCERPT_CHARS` characters
of it, marked when cut — never a line of an arbitrary file (a scenario pointing at
``/etc/passwd`` must not print it).

:class:`TraceFiles` is where a scenario's trace files are looked up: contents
embedded in the scenario (its ``files:`` mapping, which the runners put into a bag's
``run/info`` so that a bag carries its traces) first, else the file system (relative
names against the scenario's folder). It keeps the text of every file it read, so a
run folder can be given exact copies.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping
from pathlib import Path

from ..errors import ConfigError

__all__ = ["MAX_TRACE_BYTES", "EXCERPT_CHARS", "TraceFiles", "parse_trace_text",
           "read_trace_text", "read_trace_csv", "read_bounded_text"]

#: Largest trace file read (bytes); a recorded trace is far smaller.
MAX_TRACE_BYTES = 64 << 20
#: Longest excerpt of a line quoted in an error message (characters).
EXCERPT_CHARS = 24
#: A line that looks like a CSV row of numbers: only these characters.
_CSV_LIKE = re.compile(r'[0-9eE+\-.,;"\s]*')
def _excerpt(line: str) -> str:
    """``: '<line>'`` for a line that looks like CSV numbers (cut and marked), else ``''``."""
    if not _CSV_LIKE.fullmatch(line):
        return ""
    if len(line) <= EXCERPT_CHARS:
        return f": '{line}'"
    return f": '{line[:EXCERPT_CHARS]}…' (cut)"


def _bad_row(field: str, columns: str, shown: str, lineno: int, problem: str,
             line: str) -> ConfigError:
    return ConfigError(field, f"rows of '{columns}' numbers in {shown}",
                       f"<line {lineno}: {problem}{_excerpt(line)}>")


def parse_trace_text(text: str, shown: str, field: str,
                     columns: str) -> tuple[list[float], list[float]]:
    """The ``time,value`` rows of a trace file's text.

    Parameters
    ----------
    text : str
        The file's content.
    shown : str
        The file's name as the user wrote it (for errors).
    field : str
        The scenario field or parameter that names the file (for errors).
    columns : str
        The two columns, e.g. ``"time,delay"`` (for errors).

    Returns
    -------
    times, values : list of float
        In file order (the trace classes check that times increase).

    Raises
    ------
    ConfigError
        Naming ``field``, the file, the line and what was wrong: fewer than two
        columns, a cell that is not a number, or no data row at all.
    """
    times: list[float] = []
    values: list[float] = []
    first = True
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            cells = next(csv.reader([stripped]))
        except csv.Error:
            raise _bad_row(field, columns, shown, lineno, "not a CSV row", "") from None
        numbers = []
        for k, cell in enumerate(cells[:2]):
            try:
                numbers.append(float(cell.strip()))
            except ValueError:
                if first and len(cells) >= 2:
                    break  # a header row such as "time,delay"
                raise _bad_row(field, columns, shown, lineno,
                               f"column {k + 1} is not a number", stripped) from None
        else:
            if len(numbers) < 2:
                raise _bad_row(field, columns, shown, lineno,
                               f"{len(cells)} column, expected 2 ({columns})", stripped)
            times.append(numbers[0])
            values.append(numbers[1])
        first = False
    if not times:
        raise ConfigError(field, f"at least one '{columns}' row in {shown}", "<no data rows>")
    return times, values


def read_trace_text(full: str | Path, shown: str, field: str, columns: str) -> str:
    """The text of a trace file (at most :data:`MAX_TRACE_BYTES`, UTF-8).

    Raises
    ------
    ConfigError
        Naming ``field`` and the file: missing, unreadable, too large or not UTF-8
        (the content is never shown).
    """
    return read_bounded_text(full, shown, field, MAX_TRACE_BYTES, "CSV file",
                             f"a readable UTF-8 CSV of '{columns}' numbers")


def read_bounded_text(path: str | Path, shown: str, field: str, max_bytes: int, kind: str,
                      expected: str) -> str:
    """The UTF-8 text of a file of at most ``max_bytes`` bytes (a user's file, any path).

    Raises
    ------
    ConfigError
        Naming ``field`` and the file (``shown``): ``a <kind> of at most N bytes`` when
        larger, ``expected`` when missing, unreadable or not UTF-8 (the content is never
        shown).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        text = None if size > max_bytes else path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(field, expected,
                          f"{shown} ({exc.strerror or type(exc).__name__})") from None
    except (UnicodeDecodeError, ValueError):  # ValueError: e.g. a NUL in the path
        raise ConfigError(field, expected, f"{shown} (not UTF-8 text)") from None
    if text is None:
        raise ConfigError(field, f"a {kind} of at most {max_bytes} bytes",
                          f"{shown} ({size} bytes)")
    return text


def read_trace_csv(full: str | Path, shown: str, field: str,
                   columns: str) -> tuple[list[float], list[float]]:
    """:func:`read_trace_text` then :func:`parse_trace_text`."""
    return parse_trace_text(read_trace_text(full, shown, field, columns), shown, field, columns)


class TraceFiles:
    """Where a scenario's trace files come from, and the text of each one that was read.

    Parameters
    ----------
    base_dir : path, optional
        Folder that relative file names are relative to (the scenario file's folder).
    embedded : mapping, optional
        File name (as written in the scenario) → content. Looked up first: a name
        found here is never read from disk.

    Attributes
    ----------
    texts : dict
        File name → content of every file :meth:`read` returned rows of.
    """

    def __init__(self, base_dir: str | Path | None = None,
                 embedded: Mapping[str, str] | None = None) -> None:
        self.base_dir = Path(base_dir) if base_dir is not None else None
        self.embedded = dict(embedded or {})
        self.texts: dict[str, str] = {}

    def path(self, name: str) -> Path:
        """Where ``name`` is on disk (relative names against ``base_dir``)."""
        path = Path(name)
        return path if self.base_dir is None or path.is_absolute() else self.base_dir / path

    def read(self, name: str, field: str, columns: str) -> tuple[list[float], list[float]]:
        """The rows of trace file ``name`` (embedded content first, else the file)."""
        if name in self.texts:
            text = self.texts[name]
        elif name in self.embedded:
            text = self.embedded[name]
        else:
            text = read_trace_text(self.path(name), name, field, columns)
        rows = parse_trace_text(text, name, field, columns)
        self.texts[name] = text
        return rows
