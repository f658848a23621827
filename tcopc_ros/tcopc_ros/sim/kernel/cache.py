"""Where the compiled kernel is cached on disk, keyed by the sources it is compiled from.

The kernel compiles the core's step (:mod:`tcopc_ros.core.step.compiled`, whose cache
rules these are) together with its own loop, so its folder is named after a hash of both
sets of sources and the numba version: change any of them and the next run compiles afresh
(and says so). This module must be imported before the kernel's jitted functions are
defined (:mod:`.loop` and :mod:`.schedule` import it first).
"""

from __future__ import annotations

from pathlib import Path

from ...core.step import compiled
from ...core.step.compiled import CORE_SOURCES, PACKAGE, use_cache

__all__ = ["KERNEL_SOURCES", "PACKAGE", "cache_dir", "is_compiled", "source_hash"]

#: The source files the compiled kernel is built from (relative to the package).
KERNEL_SOURCES = CORE_SOURCES + ("sim/kernel/cache.py", "sim/kernel/loop.py",
                                 "sim/kernel/schedule.py")

_DIR = use_cache(KERNEL_SOURCES)


def source_hash() -> str:
    """Hash of the kernel's sources and the numba version (16 hex digits)."""
    return compiled.source_hash(KERNEL_SOURCES)


def cache_dir() -> Path:
    """This kernel's cache folder (created on first use by numba)."""
    return _DIR


def is_compiled() -> bool:
    """Whether the caches hold the compiled main loop and the core's compiled hub step (else
    the next run compiles them).

    These are the long compiles; the schedule's function is compiled (and cached) first,
    so its files alone do not count."""
    try:
        return any(_DIR.rglob("loop.network_loop-*.nbc")) and any(
            compiled.CACHE_DIR.rglob("compiled.hub_step_compiled-*.nbc"))
    except OSError:
        return False
