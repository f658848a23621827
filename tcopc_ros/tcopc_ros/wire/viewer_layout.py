"""A Foxglove layout for the viewer channels (:mod:`.viewer`): the plots to look at first.

    python -m tcopc_ros.wire.viewer_layout [--nodes node1,node2,node3] [--dof 1] [--out FILE]

Five plots, built with foxglove-sdk's ``foxglove.layouts`` (its JSON is what Foxglove's
"Import layout" reads): the observed energy; α per link; each link's share of the
dissipated energy; the hub's position against every follower's; the delays of every link
in both directions. ``docs/foxglove/tcopc_layout.json`` is this for the paper's three
nodes and one DOF (a test keeps the two equal).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import viewer as V

__all__ = ["plot_paths", "layout_json", "main"]


def plot_paths(names: list[str], dof: int = 1) -> dict[str, list[tuple[str, str]]]:
    """Panel title → [(message path, legend label)] of every plot of the layout."""
    hub = V.HUB_TOPIC
    positions = [(f"{hub}.position[{k}]", f"hub x[{k}]") for k in range(dof)]
    positions += [(f"{V.follower_topic(n)}.position[{k}]", f"{n} x[{k}]")
                  for n in names for k in range(dof)]
    delays = [(f"{V.link_topic(n)}.delay_{d}", f"{n} {d}") for n in names
              for d in ("forward", "backward")]
    return {
        "Observed energy E [J] (>= 0 under TCoPC)": [(f"{hub}.energy", "energy")],
        "Injected damping alpha per link [N*s/m]": [(f"{V.link_topic(n)}.alpha", n)
                                                     for n in names],
        "Share of the dissipated energy per link": [(f"{V.link_topic(n)}.dissipated_share", n)
                                                     for n in names],
        "Hub and follower positions [m]": positions,
        "Delays, actual [s]": delays,
    }


def layout_json(names: list[str], dof: int = 1) -> str:
    """The layout as Foxglove layout JSON (indented, stable key order)."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]]):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
            show_legend=True, legend_display="top", is_synced=True, x_axis_val="timestamp"))

    panels = [plot(title, series) for title, series in plot_paths(names, dof).items()]

    def column(items):
        return fl.SplitContainer(direction="column",
                                 items=[fl.SplitItem(content=p) for p in items])

    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=column(panels[:3])), fl.SplitItem(content=column(panels[3:]))]))
    return json.dumps(json.loads(layout.to_json()), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tcopc_ros.wire.viewer_layout",
                                 description="Write a Foxglove layout for a run's channels.")
    ap.add_argument("--nodes", default="node1,node2,node3",
                    help="remote node names, comma-separated (default node1,node2,node3)")
    ap.add_argument("--dof", type=int, default=1, help="degrees of freedom (default 1)")
    ap.add_argument("--out", help="layout file to write (default: stdout)")
    args = ap.parse_args(argv)
    names = [n for n in args.nodes.split(",") if n]
    if not names or args.dof < 1:
        ap.error("--nodes: expected at least one name and --dof >= 1")
    text = layout_json(names, args.dof)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
