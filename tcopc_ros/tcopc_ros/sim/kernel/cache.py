"""Where the compiled kernel is cached on disk, keyed by the source it was compiled from.

numba's own cache (``cache=True``) is invalidated only by the modification time
of the file that defines the jitted function, not by the files it calls into.
The kernel compiles functions of :mod:`tcopc_ros.core.damping` and
:mod:`tcopc_ros.core.weights` too, so the cache lives in a folder named after a
hash of every source file the kernel is built from and of the numba version:
change any of them and the next run compiles afresh (and says so).

The folder is ``$TCOPC_KERNEL_CACHE`` if set, else ``$NUMBA_CACHE_DIR/tcopc_ros``,
else ``$XDG_CACHE_HOME/tcopc_ros/kernel`` (``~/.cache/tcopc_ros/kernel``).
This module must be imported before any jitted function is defined
(:mod:`.loop` imports it first).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

__all__ = ["KERNEL_SOURCES", "source_hash", "cache_root", "cache_dir", "is_compiled"]

_PACKAGE = Path(__file__).resolve().parents[2]
#: The source files the compiled code is built from (relative to the package).
KERNEL_SOURCES = ("sim/kernel/loop.py", "sim/kernel/schedule.py", "core/damping.py",
                  "core/weights.py", "core/ports.py", "core/robust.py",
                  "core/sensing.py")


def source_hash() -> str:
    """Hash of the kernel's source files and the numba version (16 hex digits)."""
    digest = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_SOURCES:
        digest.update(name.encode())
        digest.update((_PACKAGE / name).read_bytes())
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    """The folder holding one sub-folder per kernel source hash."""
    explicit = os.environ.get("TCOPC_KERNEL_CACHE")
    if explicit:
        return Path(explicit)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "tcopc_ros"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tcopc_ros" / "kernel"


_HASH = source_hash()
_DIR = cache_root() / _HASH


def cache_dir() -> Path:
    """This kernel's cache folder (created on first use by numba)."""
    return _DIR


def is_compiled() -> bool:
    """Whether this kernel's cache holds the compiled main loop (else the next run compiles).

    The loop (``loop.network_loop``) is the long compile; the schedule's function is
    compiled (and cached) first, so its files alone do not count."""
    try:
        return any(_DIR.rglob("loop.network_loop-*.nbc"))
    except OSError:
        return False


# numba reads its cache folder when a jitted function is defined: set it before that.
numba.config.CACHE_DIR = str(_DIR)
