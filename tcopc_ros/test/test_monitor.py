"""``tcopc_monitor``'s view of a run from the messages it receives (no ROS processes).

:class:`tcopc_ros.ros.monitor.RunView` gets ``run/info``, ``hub/state`` (one row per
message, or several rows), ``relay/log`` (with or without extra value columns) and
``/diagnostics`` as the network sends them; its snapshot must say what they say. The
network tests are in test_ros_trace_run.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tcopc_ros.analysis.synthetic import run_info
from tcopc_ros.ros.monitor import RunView, json_safe, render
from tcopc_ros.wire import topics as T

NAMES = ["node1", "node2"]
DT = 1e-3


def _info(relay_fields=None, q=(1.0, 3.0)) -> dict:
    info = run_info(NAMES, 1, DT, 5000, "tcopc", "exact", list(q), 15.0, scenario_name="t")
    info = json.loads(json.dumps(info))               # as received: JSON lists, not tuples
    if relay_fields is not None:
        info["relay_log_fields"] = relay_fields
    return info


def _rows(n: int, start: int = 0, period: float = DT) -> np.ndarray:
    """``n`` hub/state rows: energy dips to -1e-13 at step 500, α = (2, 6), dissipated 1:3."""
    m, dof = len(NAMES), 1
    sl = T.state_slices(m, dof)
    rows = np.zeros((n, T.state_size(m, dof)))
    k = np.arange(start, start + n)
    rows[:, sl["step"]] = k[:, None]
    rows[:, sl["time"]] = k[:, None] * DT
    rows[:, sl["wall_time"]] = k[:, None] * period
    rows[:, sl["energy"]] = (0.5 + 1e-3 * k)[:, None]
    rows[k == 500, sl["energy"]] = -1e-13
    rows[:, sl["alpha"]] = [2.0, 6.0]
    rows[:, sl["dissipated"]] = np.outer(1e-3 * k, [1.0, 3.0])
    rows[:, sl["fresh"]] = [1.0, 0.0]
    rows[k % 2 == 0, sl["fresh"].start + 1] = 1.0        # node2 fresh every other step
    rows[:, sl["rejected"]] = [0.0, 4.0]
    return rows


def _view(rows_per_message: int = 1, n: int = 1000) -> RunView:
    view = RunView("/tcopc")
    view.on_info(_info())
    rows = _rows(n)
    for k in range(0, n, rows_per_message):
        view.on_state(rows[k:k + rows_per_message].reshape(-1))
    return view


def test_single_and_multi_row_hub_state_give_the_same_snapshot():
    one, many = _view(1).snapshot(now=0.0), _view(25).snapshot(now=0.0)
    assert one["hub"] == many["hub"] and one["links"] == many["links"]
    hub = one["hub"]
    assert hub["step"] == 1000 and hub["time"] == pytest.approx(0.999)
    assert hub["energy"] == pytest.approx(0.5 + 0.999)
    assert hub["min_energy_observed"] == -1e-13 == hub["min_energy"]   # no hub diagnostics yet
    assert hub["rate_hz"] == pytest.approx(1000.0)
    assert hub["period_p99_ms"] == pytest.approx(1.0)
    link1, link2 = one["links"]["node1"], one["links"]["node2"]
    assert (link1["alpha"], link2["alpha"]) == (2.0, 6.0)
    assert link1["dissipated_share"] == pytest.approx(0.25)
    assert link2["share_prescribed"] == pytest.approx(0.25)     # Q = diag(1, 3): w = (3, 1)/4
    assert link1["share_prescribed"] == pytest.approx(0.75)
    assert link1["fresh_fraction"] == 1.0 and link2["fresh_fraction"] == pytest.approx(0.5)
    assert (link1["rejected"], link2["rejected"]) == (0, 4)
    assert one["messages"]["hub_state_rows"] == 1000 and one["status"] == "running"


def test_rate_and_period_over_the_window_only():
    view = RunView("/tcopc", window=0.5)
    view.on_info(_info())
    view.on_state(_rows(500, 0, period=2e-3).reshape(-1))          # 500 Hz for 1 s
    view.on_state(_rows(500, 500, period=1e-3).reshape(-1)[:0])   # an empty message: malformed
    hub = view.snapshot()["hub"]
    assert hub["rate_hz"] == pytest.approx(500.0) and hub["period_p99_ms"] == pytest.approx(2.0)
    assert view.counts["malformed"] == 1


def test_malformed_state_is_counted_not_used():
    view = _view(1, 10)
    view.on_state(np.zeros(7))
    assert view.counts["malformed"] == 1 and view.snapshot()["hub"]["step"] == 10


def _relay_rows(extra: int = 0) -> np.ndarray:
    """Link 0 forward: 3 forwarded (10 ms late by 0.5 ms), 1 stale, 1 injected loss."""
    rows = []
    for seq, status in enumerate([1, 1, 0, 1, 2]):
        t = 0.1 * seq
        release = t + 0.0105 if status == 1 else (t + 0.02 if status == 0 else math.nan)
        rows.append([0, 0, seq, t, 0.010, release, status] + [9.0] * extra)
    rows.append([1, 1, 0, 0.05, 0.030, 0.08, 1] + [9.0] * extra)
    return np.asarray(rows, dtype=float)


@pytest.mark.parametrize("extra", [0, 2])
def test_relay_log_read_by_field_name(extra):
    """relay/log rows may carry value columns after the fields (read from run/info)."""
    fields = list(T.RELAY_LOG_FIELDS) + [f"value{k}" for k in range(extra)]
    view = RunView("/tcopc")
    view.on_info(_info(relay_fields=fields))
    view.on_relay_log(_relay_rows(extra).reshape(-1))
    links = view.snapshot()["links"]
    fwd = links["node1"]["forward"]
    assert (fwd["logged"], fwd["forwarded"], fwd["stale"], fwd["lost"]) == (5, 3, 1, 1)
    assert fwd["loss"] == pytest.approx(2 / 5)
    assert fwd["delay_ms"] == pytest.approx(10.5) and fwd["target_ms"] == pytest.approx(10.0)
    assert fwd["delay_error_p99_ms"] == pytest.approx(0.5)
    bwd = links["node2"]["backward"]
    assert bwd["forwarded"] == 1 and bwd["delay_ms"] == pytest.approx(30.0)
    assert links["node1"]["backward"]["logged"] == 0 and links["node1"]["backward"]["loss"] is None


def test_diagnostics_status_intrusions_and_other_namespaces():
    view = _view(10, 100)
    view.on_diagnostic("tcopc: hub (tcopc)", "/tcopc/hub", 0, "running",
                       {"status": "running", "step": "100", "energy": "0.6",
                        "min_energy": "-2e-13", "rejected_per_link": "[0, 4]",
                        "lateness_p99_ms": "nan", "intrusion_publishers": "1"}, now=10.0)
    view.on_diagnostic("tcopc: delay_relay", "/tcopc/delay_relay", 1, "running",
                       {"forwarded": "[1, 2]"}, now=10.0)
    view.on_diagnostic("tcopc: hub (tcopc)", "/other/hub", 0, "completed",
                       {"status": "completed"}, now=10.0)          # another run: ignored
    snap = view.snapshot(now=11.0)
    assert snap["status"] == "running" and not view.finished
    assert snap["hub"]["min_energy"] == -2e-13          # the hub's own minimum wins
    assert snap["intrusions"] == {"/tcopc/hub": {"intrusion_publishers": 1}}
    assert set(snap["nodes"]) == {"/tcopc/hub", "/tcopc/delay_relay"}
    assert snap["nodes"]["/tcopc/delay_relay"]["level"] == "WARN"
    assert snap["nodes"]["/tcopc/hub"]["age_s"] == 1.0
    text = "\n".join(render(snap))
    assert "INTRUSION /tcopc/hub: intrusion_publishers=1" in text
    assert "status: RUNNING" in text and "node1" in text and "25.0 %" in text
    # the hub's final status ends the view
    view.on_diagnostic("tcopc: hub (tcopc)", "/tcopc/hub", 0, "run completed",
                       {"status": "completed", "step": "100"}, now=12.0)
    assert view.status == "completed" and view.finished
    # strict JSON: NaN becomes null
    dumped = json.dumps(json_safe(view.snapshot()), allow_nan=False)
    assert json.loads(dumped)["nodes"]["/tcopc/hub"]["values"]["status"] == "completed"


def test_waiting_starting_and_hub_gone():
    view = RunView("/tcopc")
    assert view.status == "waiting" and render(view.snapshot())[0].endswith("WAITING")
    view.on_info(_info())
    assert view.status == "starting"
    view.hub_gone = True
    assert view.status == "hub gone" and view.finished


def test_publishers_of_link_topics_are_shown_when_more_than_one():
    view = _view(10, 100)
    view.publishers[T.cmd_in("node1")] = ["/tcopc/delay_relay", "/intruder/x"]
    view.publishers[T.cmd_in("node2")] = ["/tcopc/delay_relay"]
    snap = view.snapshot()
    assert snap["links"]["node1"]["publishers"]["cmd_in"] == ["/tcopc/delay_relay",
                                                               "/intruder/x"]
    text = "\n".join(render(snap))
    assert "cmd_in publishers: 2 (/tcopc/delay_relay, /intruder/x)" in text


def test_a_new_run_in_the_namespace_resets_the_view():
    view = _view(10, 100)
    info = _info()
    info["t0_epoch"] += 100.0
    view.on_info(info)
    assert view.last_row is None and view.rows_seen == 0 and view.status == "starting"
