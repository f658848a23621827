"""One BLAS thread for the simulators' tiny matrices."""

from __future__ import annotations

from contextlib import contextmanager

__all__ = ["single_threaded_blas"]

_BLAS = None


@contextmanager
def single_threaded_blas():
    """Limit BLAS to one thread inside (restored on exit).

    The simulators' matrices are tiny (a node model, a 3x3 Q, the 6x6 matrix
    exponential of a node's discretization): with OpenBLAS' threads each product
    wakes a thread pool, which on a busy machine costs milliseconds of spinning per
    call (measured: a node's discretization 2.9 ms of CPU with one thread, 9 ms with
    two). threadpoolctl's controller is built once per process.
    """
    global _BLAS
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        yield
        return
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    with _BLAS.limit(limits=1, user_api="blas"):
        yield
