"""Running a study's groups: in this process, on every local core, or on a Dask cluster.

The unit of work is a **group**: concrete scenarios of one variant and one
structure (node count, DOF, ΔT, duration), evaluated by :func:`evaluate_group`
into their ``summary.json`` dicts. A group is the batch the vectorized engine
steps together (``tcopc_ros.sim.batch.run_batch``); where that engine is absent
the runs of a group go one by one through ``sim.engine.run`` and
``sim.summary.summarize`` — the same summaries ``tcopc_sim`` writes.

Local runs use a standard-library process pool (``multiprocessing``, one worker
per core by default); ``--scheduler`` submits the same groups to an existing
``dask.distributed`` cluster. Either way the groups are the same, so the
results are identical.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import re
import signal
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError, TcopcError

__all__ = ["Task", "GroupResult", "evaluate_group", "engine_name", "run_groups", "make_groups",
           "default_workers", "RunFailed"]

#: ``(run id, variant name, concrete scenario mapping)``: plain data, cheap to send to a worker.
Task = tuple[int, str, dict]
#: Smallest group the batch engine steps; smaller groups run one by one, which is faster
#: below about 16 runs of Table I size (measured: 8 runs 560 vs 377 ms of CPU per run,
#: 16 runs 339 vs 353 ms, 40 runs 130 vs 294 ms).
BATCH_MIN_RUNS = 16


class RunFailed(TcopcError):
    """A run of a study could not be evaluated (``config``: its scenario is invalid)."""

    def __init__(self, run: int, variant: str, message: str, config: bool) -> None:
        self.run, self.variant, self.config = run, variant, config
        super().__init__(f"run {run} ({variant}): {message}")


@dataclass
class GroupResult:
    """What a worker returns for one group."""

    index: int
    summaries: list[tuple[int, str, dict]]
    wall_time_s: float
    engine: str
    error: tuple[int, str, str, bool] | None = None


def _batch_engine() -> Callable | None:
    """``run_batch`` of the vectorized batch engine, or None where it is not installed."""
    try:
        from ..sim.batch import run_batch
    except ImportError:
        return None
    return run_batch


def engine_name(runs: int | None = None) -> str:
    """``"batch"`` (vectorized over the runs of a group) or ``"single"`` (one run at a time)
    for a group of ``runs`` runs (None: the engine for large groups)."""
    if _batch_engine() is None or (runs is not None and runs < BATCH_MIN_RUNS):
        return "single"
    return "batch"


def evaluate_group(tasks: Sequence[Task]) -> list[dict]:
    """Evaluate a group of concrete scenarios into their summary dicts.

    Parameters
    ----------
    tasks : sequence of (run, variant, scenario mapping)
        Every scenario is validated by :func:`~tcopc_ros.scenario.parse_scenario`.

    Returns
    -------
    list of dict
        One ``summary.json`` dict per task, in order.

    Raises
    ------
    RunFailed
        For the first task whose scenario is invalid (``config=True``) or whose run failed.
    """
    from ..scenario import parse_scenario

    scenarios = []
    for run, variant, raw in tasks:
        try:
            scenarios.append(parse_scenario(raw))
        except ConfigError as exc:
            raise RunFailed(run, variant, str(exc), config=True) from None
    if engine_name(len(scenarios)) == "batch":
        return list(_batch_engine()(scenarios))
    from ..sim.engine import run as run_one
    from ..sim.summary import summarize

    return [summarize(run_one(scenario)) for scenario in scenarios]


def _evaluate_indexed(item: tuple[int, Sequence[Task]]) -> GroupResult:
    """Worker entry: evaluate one group, timing it; failures come back as data."""
    index, tasks = item
    engine = engine_name(len(tasks))
    start = time.perf_counter()
    try:
        summaries = evaluate_group(tasks)
    except RunFailed as exc:
        return GroupResult(index, [], time.perf_counter() - start, engine,
                           (exc.run, exc.variant, str(exc).split(": ", 1)[1], exc.config))
    except Exception as exc:  # a bug or a numerical failure: reported, not a traceback
        run, variant, _ = tasks[0]
        return GroupResult(index, [], time.perf_counter() - start, engine,
                           (run, variant, f"{type(exc).__name__}: {exc}", False))
    rows = [(run, variant, summary) for (run, variant, _), summary in zip(tasks, summaries)]
    return GroupResult(index, rows, time.perf_counter() - start, engine)


def make_groups(tasks: Sequence[Task], group_size: int) -> list[list[Task]]:
    """Split tasks into groups of one variant and one structure, at most ``group_size`` each.

    The structure is what a batch must share: node count, DOF, ΔT and duration.
    Groups come out in the order of their first task.
    """
    by_key: dict[tuple, list[Task]] = {}
    for task in tasks:
        _, variant, raw = task
        key = (variant, len(raw["nodes"]), raw.get("dof", 1), raw["dt"], raw["duration"])
        by_key.setdefault(key, []).append(task)
    groups = []
    for members in by_key.values():
        groups.extend(members[i:i + group_size] for i in range(0, len(members), group_size))
    groups.sort(key=lambda g: g[0][0])
    return groups


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_signals() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them with SIGTERM (the default
    action: no traceback per worker, whatever handler the parent had)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _local(groups: list[list[Task]], workers: int) -> Iterator[GroupResult]:
    items = list(enumerate(groups))
    if workers <= 1 or len(groups) <= 1:
        yield from map(_evaluate_indexed, items)
        return
    pool = multiprocessing.get_context("fork").Pool(min(workers, len(groups)),
                                                    initializer=_worker_signals)
    try:
        yield from pool.imap_unordered(_evaluate_indexed, items)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


_ADDRESS = re.compile(r"(?P<scheme>tcp|tls|ws|wss)://(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s/:]+)"
                      r":(?P<port>[0-9]{1,5})")


def _check_reachable(address: str) -> None:
    """ConfigError unless ``address`` is ``tcp://host:port`` (or tls/ws/wss) and accepts a
    connection: ``distributed.Client`` would otherwise retry until its timeout."""
    match = _ADDRESS.fullmatch(address)
    if match is None:
        raise ConfigError("--scheduler", "a Dask scheduler address such as tcp://127.0.0.1:8786",
                          address)
    try:
        with socket.create_connection((match["host"].strip("[]"), int(match["port"])),
                                      timeout=5):
            pass
    except OSError as exc:
        raise ConfigError("--scheduler", "a reachable Dask scheduler such as "
                          "tcp://127.0.0.1:8786", f"{address} ({exc.strerror or exc})") from None


def _dask(groups: list[list[Task]], address: str) -> Iterator[GroupResult]:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        raise ConfigError("--scheduler", "dask.distributed installed", "not importable") from None
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    _check_reachable(address)
    try:
        client = Client(address, timeout="10s", set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, ValueError for a malformed address
        reason = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise ConfigError("--scheduler", "a reachable Dask scheduler such as "
                          "tcp://127.0.0.1:8786", f"{address} ({reason})") from None
    futures = []
    try:
        futures = [client.submit(_evaluate_indexed, item, pure=False)
                   for item in enumerate(groups)]
        for future in as_completed(futures, loop=client.loop):
            yield future.result()
    finally:
        client.cancel(futures)
        client.close()


def run_groups(groups: list[list[Task]], workers: int = 1, scheduler: str | None = None,
               on_group: Callable[[GroupResult], None] | None = None) -> list[GroupResult]:
    """Evaluate every group; results in group order.

    Parameters
    ----------
    groups : list of list of Task
    workers : int
        Local worker processes (1: in this process). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``).
    on_group : callable, optional
        Called with each finished group (progress).

    Raises
    ------
    RunFailed
        At the first failed run; the remaining groups are cancelled.
    ConfigError
        The scheduler cannot be reached.
    KeyboardInterrupt
        Passed on after the workers were stopped.
    """
    results: list[GroupResult | None] = [None] * len(groups)
    source = _dask(groups, scheduler) if scheduler else _local(groups, workers)
    try:
        for result in source:
            if result.error is not None:
                run, variant, message, config = result.error
                raise RunFailed(run, variant, message, config)
            results[result.index] = result
            if on_group is not None:
                on_group(result)
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    return [r for r in results if r is not None]


def stats_by_variant(results: list[GroupResult]) -> dict[str, dict[str, Any]]:
    """Per variant: runs and the worker time spent on them, s."""
    stats: dict[str, dict[str, Any]] = {}
    for result in results:
        if not result.summaries:
            continue
        variant = result.summaries[0][1]
        entry = stats.setdefault(variant, {"runs": 0, "compute_time_s": 0.0})
        entry["runs"] += len(result.summaries)
        entry["compute_time_s"] += result.wall_time_s
    return stats
