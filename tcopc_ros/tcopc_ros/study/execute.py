"""Running a study's groups: in this process, on every local core, or on a Dask cluster.

The unit of work is a **group**: consecutive concrete scenarios (the variants of
a few networks), evaluated by :func:`evaluate_group` into their ``summary.json``
dicts with the compiled kernel (:func:`tcopc_ros.sim.kernel.stats_compiled`) —
the summaries ``tcopc_sim`` writes. A network's variants stay in one group, so
its nodes are discretized once (the model memo, :mod:`tcopc_ros.core.model_cache`).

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
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError, TcopcError

__all__ = ["Task", "GroupResult", "evaluate_group", "ENGINE", "run_groups", "make_groups",
           "default_workers", "RunFailed", "DEFAULT_GROUP_SIZE"]

#: ``(run id, variant name, concrete scenario mapping[, perturbation index])``: plain data,
#: cheap to send to a worker. The perturbation index (default 0, the network as drawn) names
#: a perturbed rerun (``perturb:`` of the study file).
Task = tuple
#: The engine every study run goes through (``study.json`` ``run.engine``).
ENGINE = "compiled"
#: Runs per group by default: large enough that a worker's dispatch costs nothing, small
#: enough for a progress line every few per cent of a 1000-network study.
DEFAULT_GROUP_SIZE = 40


def _label(variant: str, perturbation: int) -> str:
    return f"{variant}, perturbation {perturbation}" if perturbation else variant


class RunFailed(TcopcError):
    """A run of a study could not be evaluated (``config``: its scenario is invalid)."""

    def __init__(self, run: int, variant: str, message: str, config: bool,
                 perturbation: int = 0) -> None:
        self.run, self.variant, self.config = run, variant, config
        self.perturbation = perturbation
        super().__init__(f"run {run} ({_label(variant, perturbation)}): {message}")


@dataclass
class GroupResult:
    """What a worker returns for one group (``run_times_s``: one per summary, s).

    ``summaries``: ``(run, variant, summary, perturbation)`` per task; ``error``: ``(run,
    variant, message, config, perturbation)``.
    """

    index: int
    summaries: list[tuple[int, str, dict, int]]
    wall_time_s: float
    engine: str
    error: tuple[int, str, str, bool, int] | None = None
    run_times_s: list[float] = field(default_factory=list)


def evaluate_group(tasks: Sequence[Task],
                   times: list[float] | None = None) -> list[dict]:
    """Evaluate a group of concrete scenarios into their summary dicts.

    Parameters
    ----------
    tasks : sequence of (run, variant, scenario mapping[, perturbation index])
        Every scenario is validated by :func:`~tcopc_ros.scenario.parse_scenario`.
    times : list, optional
        Receives each run's time (parsing and running), s.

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
    from ..sim.blas import single_threaded_blas
    from ..sim.kernel import stats_compiled
    from ..sim.summary import summary_from_stats

    with single_threaded_blas():
        return _evaluate(tasks, times, parse_scenario, stats_compiled, summary_from_stats)


def _evaluate(tasks, times, parse_scenario, stats_compiled, summary_from_stats) -> list[dict]:
    out = []
    for task in tasks:
        run, variant, raw = task[:3]
        perturbation = _perturbation(task)
        start = time.perf_counter()
        try:
            scenario = parse_scenario(raw)
            stats = stats_compiled(scenario)      # may still reject a model (ConfigError)
        except ConfigError as exc:
            raise RunFailed(run, variant, str(exc), config=True,
                            perturbation=perturbation) from None
        except Exception as exc:  # a bug or a numerical failure, named by its own run
            raise RunFailed(run, variant, f"{type(exc).__name__}: {exc}", config=False,
                            perturbation=perturbation) from None
        out.append(summary_from_stats(scenario, stats))
        if times is not None:
            times.append(time.perf_counter() - start)
    return out


def _perturbation(task: Task) -> int:
    return task[3] if len(task) > 3 else 0


def _evaluate_indexed(item: tuple[int, Sequence[Task]]) -> GroupResult:
    """Worker entry: evaluate one group, timing it; failures come back as data."""
    index, tasks = item
    start = time.perf_counter()
    times: list[float] = []
    try:
        summaries = evaluate_group(tasks, times)
    except RunFailed as exc:
        return GroupResult(index, [], time.perf_counter() - start, ENGINE,
                           (exc.run, exc.variant, str(exc).split("): ", 1)[1], exc.config,
                            exc.perturbation))
    except Exception as exc:  # a bug or a numerical failure: reported, not a traceback
        run, variant = tasks[0][:2]
        return GroupResult(index, [], time.perf_counter() - start, ENGINE,
                           (run, variant, f"{type(exc).__name__}: {exc}", False,
                            _perturbation(tasks[0])))
    rows = [(task[0], task[1], summary, _perturbation(task))
            for task, summary in zip(tasks, summaries)]
    return GroupResult(index, rows, time.perf_counter() - start, ENGINE, run_times_s=times)


def make_groups(tasks: Sequence[Task], group_size: int) -> list[list[Task]]:
    """Split tasks, in order, into groups of about ``group_size``, a network's tasks together.

    A group ends at the first network boundary at or past ``group_size`` tasks (a network
    with more variants than that is a group of its own).
    """
    groups: list[list[Task]] = []
    current: list[Task] = []
    for task in tasks:
        if current and len(current) >= group_size and task[0] != current[-1][0]:
            groups.append(current)
            current = []
        current.append(task)
    if current:
        groups.append(current)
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
                run, variant, message, config, perturbation = result.error
                raise RunFailed(run, variant, message, config, perturbation)
            results[result.index] = result
            if on_group is not None:
                on_group(result)
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    return [r for r in results if r is not None]


def stats_by_variant(results: list[GroupResult]) -> dict[str, dict[str, Any]]:
    """Per variant: runs and the worker time spent on them (parsing and running), s."""
    stats: dict[str, dict[str, Any]] = {}
    for result in results:
        for (_, variant, _, _), seconds in zip(result.summaries, result.run_times_s):
            entry = stats.setdefault(variant, {"runs": 0, "compute_time_s": 0.0})
            entry["runs"] += 1
            entry["compute_time_s"] += seconds
    return stats
