"""Command-line plumbing shared by every front end: one-line errors, progress, folders."""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from .errors import ConfigError

__all__ = ["OneLineParser", "argparse_message", "fail", "make_output_dir", "Progress",
           "positive_float", "int_range"]

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a single line and exit code 2.

    argparse's own messages are rephrased as ``OPTION: expected X, got Y`` (the form
    of every other error of the package, see :class:`~tcopc_ros.errors.ConfigError`).
    """

    def error(self, message: str) -> NoReturn:
        text = " ".join(argparse_message(message).split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {text} (see --help)\n")


_ARGPARSE_FORMS = (
    (re.compile(r"argument (?P<opt>[^:]+): invalid choice: (?P<got>.+?) "
                r"\(choose from (?P<choices>.+)\)$"),
     lambda m: f"{m['opt']}: expected one of {m['choices'].replace(chr(39), '')}, "
               f"got {m['got']}"),
    (re.compile(r"argument (?P<opt>[^:]+): invalid (?P<kind>\w+) value: (?P<got>.+)$"),
     lambda m: f"{m['opt']}: expected {'an integer' if m['kind'] == 'int' else 'a number'}, "
               f"got {m['got']}"),
    (re.compile(r"argument (?P<opt>[^:]+): expected (?P<what>one argument|at least one "
                r"argument|\d+ arguments?)$"),
     lambda m: f"{m['opt']}: expected a value, got nothing"),
    (re.compile(r"the following arguments are required: (?P<opts>.+)$"),
     lambda m: f"{m['opts'].split(', ')[0]}: expected a value (required), got nothing"),
    (re.compile(r"unrecognized arguments: (?P<got>.+)$"),
     lambda m: f"arguments: expected the options listed by --help, got {m['got']!r}"),
    (re.compile(r"argument (?P<opt>[^:]+): (?P=opt): (?P<rest>.+)$"),
     lambda m: f"{m['opt']}: {m['rest']}"),
)


def argparse_message(message: str) -> str:
    """An argparse error message in the ``OPTION: expected X, got Y`` form (when known)."""
    for pattern, render in _ARGPARSE_FORMS:
        match = pattern.match(message)
        if match:
            return render(match)
    return message


def fail(prog: str, exc: Exception, code: int = EXIT_USAGE) -> NoReturn:
    """Print ``prog: error: <exc>`` on one line and exit."""
    text = " ".join(str(exc).split())
    sys.stderr.write(f"{prog}: error: {text}\n")
    raise SystemExit(code)


def positive_float(field: str) -> Callable[[str], float]:
    """argparse type: a finite number > 0, with an error naming ``field``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{field}: expected a number > 0, got {text!r}") from None
        if not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(f"{field}: expected a number > 0, got {text!r}")
        return value

    return parse


def int_range(field: str, lower: int, upper: int) -> Callable[[str], int]:
    """argparse type: an integer ``lower..upper``, with an error naming ``field``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = lower - 1
        if not lower <= value <= upper:
            raise argparse.ArgumentTypeError(
                f"{field}: expected an integer {lower}..{upper}, got {text!r}")
        return value

    return parse


def make_output_dir(path: str | Path, field: str = "--out") -> Path:
    """Create (if needed) and check an output folder; ConfigError if it is unusable."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(field, "a folder that can be created",
                          f"{path} ({exc.strerror})") from None
    if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(field, "a writable folder", str(path))
    return out.resolve()


class Progress:
    """A progress line on stderr: rewritten in place on a terminal, every 10 % otherwise."""

    def __init__(self, label: str, stream=None) -> None:
        self.label = label
        # sys.stderr as it is now (a default bound at import would keep a replaced stream)
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.monotonic()
        self.last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        frac = done / total if total else 1.0
        if self.tty:
            self.stream.write(f"\r{self.label}: {100 * frac:5.1f} % ({done}/{total} steps)")
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()
            return
        decile = int(frac * 10)
        if decile != self.last_decile:
            self.last_decile = decile
            self.stream.write(f"{self.label}: {100 * frac:.0f} % ({done}/{total} steps, "
                              f"{time.monotonic() - self.start:.1f} s)\n")
            self.stream.flush()
