"""Analysis of recorded network runs (``tcopc_analyze``): read, recompute, check, report.

Bags are read by the wire layer's bag reader (:mod:`tcopc_ros.wire.bag.reader`:
rosbags validates, one MCAP scanner extracts, cut files are salvaged) and decoded
with :mod:`tcopc_ros.wire.cdr_bulk`. Modules: :mod:`.recording` (signals on the
hub's time base), :mod:`.accounting` (energy recomputation), :mod:`.invariants`,
:mod:`.network` (rates, delays, loss), :mod:`.faults`, :mod:`.runsummary`
(``summary.json`` keys), :mod:`.compare` (``--compare-sim``, ``--compare-bag``),
:mod:`.figures`, :mod:`.report`, :mod:`.api` (also ``--export``: the time series
with :mod:`tcopc_ros.sim.trajectories`), :mod:`.synthetic` (synthetic bags for
tests and the benchmark).

The entry point for scripts is :func:`analyze`; see docs/analyze.md.
"""

from .api import EXIT_BAD_INPUT, EXIT_INVARIANT, EXIT_OK, analyze

__all__ = ["analyze", "EXIT_OK", "EXIT_INVARIANT", "EXIT_BAD_INPUT"]
