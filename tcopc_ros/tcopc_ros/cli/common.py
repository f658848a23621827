"""Shared command-line plumbing: one-line errors, exit codes, progress, output folders."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from ..errors import ConfigError

__all__ = ["OneLineParser", "fail", "make_output_dir", "Progress", "positive_float"]

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a single line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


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

    def __init__(self, label: str, stream=sys.stderr) -> None:
        self.label = label
        self.stream = stream
        self.tty = stream.isatty()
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
