"""A run's time series as one table, one column per signal: Parquet or CSV (pyarrow).

``tcopc_sim --trajectories`` writes an offline run with it and ``tcopc_analyze
--export`` a recorded one (from the same :class:`~.simulator.SimResult` view the
summary is computed from), so the two tables have the same columns and load
side by side in pandas, polars or a spreadsheet. Column names (``k`` = DOF index
from 0, ``<node>`` = the node's name; units in docs/cli.md):

``step``, ``time``, ``operator_force[k]``, ``output[k]``, ``position[k]``,
``forces_received.<node>[k]``, ``forces_modified.<node>[k]``, ``alpha.<node>``,
``dissipated.<node>``, ``follower_velocity.<node>[k]``,
``follower_position.<node>[k]``, ``energy``, ``energy_uncontrolled``,
``hub_energy``, ``operator_work``, ``braked``.

A signal that is NaN at every step (the followers' states of a recording whose
followers do not publish ``follower_state``) is left out rather than written as a
column of NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulator import SimResult

__all__ = ["FORMATS", "trajectory_columns", "write_trajectories"]

#: File formats and their suffixes.
FORMATS = {"parquet": ".parquet", "csv": ".csv"}


def _per_dof(out: dict, name: str, values: np.ndarray) -> None:
    for k in range(values.shape[1]):
        out[f"{name}[{k}]"] = values[:, k]


def _per_node(out: dict, name: str, values: np.ndarray, nodes: list[str]) -> None:
    """(N, M) → ``name.<node>``; (N, M, dof) → ``name.<node>[k]``."""
    for i, node in enumerate(nodes):
        if values.ndim == 2:
            out[f"{name}.{node}"] = values[:, i]
        else:
            _per_dof(out, f"{name}.{node}", values[:, i, :])


def trajectory_columns(result: SimResult, extra: dict[str, np.ndarray] | None = None,
                       ) -> dict[str, np.ndarray]:
    """The table of a run: column name → (N,) array, in the documented order.

    Parameters
    ----------
    result : SimResult
        An offline run, or a recording's view of one
        (:func:`tcopc_ros.analysis.runsummary.as_sim_result`).
    extra : dict, optional
        More columns appended at the end (each (N,)).
    """
    nodes = list(result.scenario.node_names)
    dt = float(result.scenario.dt)
    out: dict[str, np.ndarray] = {
        "step": np.rint(np.asarray(result.time) / dt).astype(np.int64),
        "time": np.asarray(result.time, dtype=float),
    }
    _per_dof(out, "operator_force", result.operator_force)
    _per_dof(out, "output", result.output)
    _per_dof(out, "position", result.hub_position)
    _per_node(out, "forces_received", result.forces_received, nodes)
    _per_node(out, "forces_modified", result.forces_modified, nodes)
    _per_node(out, "alpha", result.alpha, nodes)
    _per_node(out, "dissipated", result.dissipated, nodes)
    _per_node(out, "follower_velocity", result.follower_velocity, nodes)
    _per_node(out, "follower_position", result.follower_position, nodes)
    for name in ("energy", "energy_uncontrolled", "hub_energy", "operator_work"):
        out[name] = np.asarray(getattr(result, name), dtype=float)
    out["braked"] = np.asarray(result.braked, dtype=bool)
    out.update(extra or {})
    return {name: col for name, col in out.items()
            if col.size == 0 or col.dtype.kind != "f" or not np.all(np.isnan(col))}


def write_trajectories(columns: dict[str, np.ndarray], path: str | Path,
                       fmt: str = "parquet") -> Path:
    """Write the table to ``path`` as Parquet (zstd) or CSV; return the path."""
    import pyarrow as pa

    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {sorted(FORMATS)}, got {fmt!r}")
    table = pa.table(columns)
    path = Path(path)
    if fmt == "parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, path, compression="zstd")
    else:
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, path)
    return path
