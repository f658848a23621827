"""Studies: Monte Carlo draws and sweeps of scenarios, run on every core or a Dask cluster.

``tcopc_study --study FILE --out DIR`` (see ``docs/study.md``): a study file
names a base scenario, the variants to compare and ``vary:`` (scenario field
paths mapped to grids or distributions); every sampled scenario is validated
like a scenario file and run offline; the results are one row per run x variant.

Modules: :mod:`.paths` (field paths), :mod:`.distributions`, :mod:`.spec` (the
study file), :mod:`.sampling`, :mod:`.execute` (groups, process pool, Dask),
:mod:`.results` (rows, tables, statistics), :mod:`.report`, :mod:`.run`.
"""
