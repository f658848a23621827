"""Analysis of recorded network runs (``tcopc_analyze``): read, recompute, check, report.

Modules: :mod:`.bagio` (open bags with rosbags), :mod:`.mcapscan` (fast and
cut-tolerant MCAP message scan), :mod:`.decode` (bulk CDR decoding),
:mod:`.recording` (signals on the hub's time base), :mod:`.accounting`
(energy recomputation), :mod:`.invariants`, :mod:`.network` (rates, delays,
loss), :mod:`.runsummary` (``summary.json`` keys), :mod:`.compare`
(``--compare-sim``), :mod:`.figures`, :mod:`.report`, :mod:`.api`,
:mod:`.synthetic` (synthetic bags for tests and the benchmark).

The entry point for scripts is :func:`analyze`; see docs/analyze.md.
"""

from .api import EXIT_BAD_INPUT, EXIT_INVARIANT, EXIT_OK, analyze

__all__ = ["analyze", "EXIT_OK", "EXIT_INVARIANT", "EXIT_BAD_INPUT"]
