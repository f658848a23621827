"""The hub step compiled: numba compiles the core's own functions, cached on disk by their source.

The core's numerical modules are written in the subset of Python numba compiles and do
not import numba. This module is the one place in the core that does:

- :func:`register_core` teaches numba every function of those modules
  (``register_jitable``: Python callers still get the plain function, compiled callers
  compile it; the step's stages inlined), so the offline kernel and
  :func:`hub_step_compiled` compile one source;
- the on-disk cache is a folder named after a hash of the sources the compiled code is
  built from and of the numba version (:func:`source_hash`): numba's own cache notices a
  change to the defining file only, not to the functions it calls. The root is
  ``$TCOPC_KERNEL_CACHE`` if set, else ``$NUMBA_CACHE_DIR/tcopc_ros``, else
  ``$XDG_CACHE_HOME/tcopc_ros/kernel`` (``~/.cache/tcopc_ros/kernel``);
- :func:`hub_step_compiled` is :func:`~.stages.hub_step` compiled for
  :class:`~tcopc_ros.core.hub_core.HubCore`, on records held by reference
  (:func:`hold_records`, :mod:`.byref`); :func:`entry` gives its compiled entry point for
  the arguments' types, which skips numba's per-call type resolution.

``error_model="numpy"``: a division by zero gives IEEE inf/NaN instead of a check and an
exception (the core's divisions are guarded; the checks cost ~20 % of a run).
"""

from __future__ import annotations

import hashlib
import inspect
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numba
from numba import njit
from numba.extending import register_jitable

from .. import damping, device, ports, robust, sensing, weights
from . import records, solve, stages
from .byref import hold, ref

__all__ = ["CORE_SOURCES", "source_hash", "cache_root", "use_cache", "register_core",
           "hold_records", "hub_step_compiled", "port_step_compiled", "entry"]

#: The package's folder (source paths below are relative to it).
PACKAGE = Path(__file__).resolve().parents[2]
#: The modules whose functions compiled code calls, and their sources.
COMPILED_MODULES = (damping, weights, ports, robust, sensing, device, records, solve, stages)
#: The step's stages are inlined into their caller (LLVM ``alwaysinline``): a call that is
#: not costs ~3 ns, and a step makes ~20 (measured: the kernel's loop 8.8 → 4.5 ms a run).
INLINED = (solve, stages)
CORE_SOURCES = tuple(str(Path(module.__file__).resolve().relative_to(PACKAGE))
                     for module in COMPILED_MODULES) + ("core/step/byref.py",
                                                        "core/step/compiled.py")


def source_hash(sources: Sequence[str]) -> str:
    """Hash of the given source files (relative to the package) and the numba version
    (16 hex digits)."""
    digest = hashlib.sha256(numba.__version__.encode())
    for name in sources:
        digest.update(name.encode())
        digest.update((PACKAGE / name).read_bytes())
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    """The folder holding one sub-folder per source hash."""
    explicit = os.environ.get("TCOPC_KERNEL_CACHE")
    if explicit:
        return Path(explicit)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "tcopc_ros"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tcopc_ros" / "kernel"


def use_cache(sources: Sequence[str]) -> Path:
    """Cache the jitted functions defined from now on in the folder of ``sources``' hash.

    numba reads its cache folder when a jitted function is defined, so each compiled part
    calls this right before defining its functions."""
    folder = cache_root() / source_hash(sources)
    numba.config.CACHE_DIR = str(folder)
    return folder


_registered = False


def register_core() -> None:
    """``register_jitable`` every function of :data:`COMPILED_MODULES` (once)."""
    global _registered
    if _registered:
        return
    for module in COMPILED_MODULES:
        for _, fn in inspect.getmembers(module, inspect.isfunction):
            if fn.__module__ == module.__name__:
                register_jitable(error_model="numpy", forceinline=module in INLINED)(fn)
    _registered = True


register_core()
CACHE_DIR = use_cache(CORE_SOURCES)


@njit(cache=True, nogil=True, error_model="numpy")
def hold_records(p, s, w):
    """The holders of a step's records (:func:`~.byref.hold`): keep them with the records."""
    return hold(p), hold(s), hold(w)


@njit(cache=True, nogil=True, error_model="numpy")
def hub_step_compiled(held_p, held_s, held_w, f_op, rows):
    """:func:`~.stages.hub_step`, compiled, on the records :func:`hold_records` holds."""
    stages.hub_step(ref(held_p), ref(held_s), ref(held_w), f_op, rows)


@njit(cache=True, nogil=True, error_model="numpy")
def hold_sample(d):
    """The holder of a device-port sample (:func:`~.byref.hold`)."""
    return hold(d)


@njit(cache=True, nogil=True, error_model="numpy")
def port_step_compiled(held_p, held_s, held_w, held_d, rows):
    """:func:`~.stages.port_step`, compiled, on held records."""
    stages.port_step(ref(held_p), ref(held_s), ref(held_w), ref(held_d), rows)


def entry(dispatcher, *args) -> Callable:
    """The compiled entry point of ``dispatcher`` for the types of ``args`` (compiled, or
    loaded from the cache, on first use; nothing is run): called with arguments of exactly
    these types it runs the machine code without numba's per-call type resolution (~3x less
    overhead for records of many fields)."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))
