"""A memo of the models' derived numbers, in memory and on disk.

Parsing a hub admittance, computing its passivity index and discretizing a
remote node each need python-control, whose import alone costs ~1–2 s of CPU,
and a node's ``c2d`` a few ms more. The results are pure functions of a few
inputs (model text, bandwidth, ΔT), so they are kept:

- in memory for the process (a study discretizes the same node for every
  variant of a network), and
- on disk, one small JSON file per result, so that a fresh process whose models
  were seen before does not import python-control at all.

Floats are written with ``repr`` (JSON), which round-trips every float64
exactly: a cached result equals the computed one to the bit. The key includes
this module's format, the versions of python-control, cvxopt, NumPy and SciPy and
a hash of the modules that compute the results (``core/hub.py``, ``core/remote.py``,
``core/tf_parse.py``); an unreadable or malformed file is ignored (and recomputed).
``TCOPC_MODEL_CACHE`` sets the folder (default ``$XDG_CACHE_HOME/tcopc_ros/models``,
i.e. ``~/.cache/...``); ``TCOPC_MODEL_CACHE=off`` keeps the memo in memory only.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["cached", "cache_folder", "clear_memory"]

_FORMAT = 1
_memory: dict[str, Any] = {}


#: Packages whose numbers the memoized results are made of.
_PACKAGES = ("control", "cvxopt", "numpy", "scipy")
#: The project's modules that compute them (their source is part of the key).
_SOURCES = ("core/hub.py", "core/remote.py", "core/tf_parse.py")


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def _key_version() -> str:
    """The memo's format, the packages' versions and a hash of the computing source."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for name in _SOURCES:
        try:
            digest.update((package / name).read_bytes())
        except OSError:  # pragma: no cover - installed without sources
            digest.update(name.encode())
    versions = ",".join(f"{name}={_version(name)}" for name in _PACKAGES)
    return f"{_FORMAT}/{versions}/{digest.hexdigest()[:16]}"


_VERSION = _key_version()


def cache_folder() -> Path | None:
    """The on-disk folder, or None when disabled (``TCOPC_MODEL_CACHE=off``)."""
    setting = os.environ.get("TCOPC_MODEL_CACHE", "")
    if setting.lower() in ("off", "0", "no", "false"):
        return None
    if setting:
        return Path(setting)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tcopc_ros" / "models"


def clear_memory() -> None:
    """Forget the in-memory memo (tests)."""
    _memory.clear()


def cached(kind: str, key: list, compute: Callable[[], Any]) -> Any:
    """``compute()``, or its memo for ``(kind, key)``.

    Parameters
    ----------
    kind : str
        What is computed (part of the key and of the file name).
    key : list
        JSON-serializable inputs that determine the result completely.
    compute : callable
        Returns a JSON-serializable value (floats, lists, dicts of them).

    Returns
    -------
    The value, as computed or as read back (lists stay lists).
    """
    text = json.dumps([kind, _VERSION, key], sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:32]
    if digest in _memory:
        return _memory[digest]
    folder = cache_folder()
    path = folder / f"{kind}-{digest}.json" if folder is not None else None
    value = _read(path, text) if path is not None else None
    if value is None:
        value = compute()
        if path is not None:
            _write(path, text, value)
    _memory[digest] = value
    return value


def _read(path: Path, text: str) -> Any:
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("key") != text or "value" not in record:
        return None
    return record["value"]


def _write(path: Path, text: str, value: Any) -> None:
    """Write atomically (a temporary file renamed over); a read-only cache is no error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump({"key": text, "value": value}, fh, allow_nan=False)
        os.replace(tmp, path)
    except (OSError, ValueError):
        try:
            os.unlink(tmp)  # type: ignore[possibly-undefined]
        except (OSError, NameError):
            pass
