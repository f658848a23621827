"""What the node loops do before they start: warm-up, frozen heap, timed collections."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import textwrap

from tcopc_ros.ros.diagnostics import write_summary
from tcopc_ros.ros.memory import GcWatch


def _python(code: str, **env: str) -> dict:
    """Run ``code`` in a fresh interpreter (nothing imported yet); its last stdout line, JSON."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=120, env={**os.environ, **env}, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_gc_watch_times_collections_per_generation():
    watch = GcWatch()
    watch.install()
    try:
        gc.collect(0)
        gc.collect(2)
    finally:
        watch.uninstall()
    rep = watch.report()
    assert rep["collections"][0] >= 1 and rep["collections"][2] >= 1
    assert rep["max_s"][2] > 0.0 and rep["total_s"][2] >= rep["max_s"][2]
    assert rep["longest_generation"] in (0, 1, 2)
    assert watch._callback not in gc.callbacks
    before = list(watch.count)
    gc.collect(2)
    assert watch.count == before      # uninstalled: no longer counting


def test_settle_heap_freezes_the_start_up_heap_and_watches_the_loop():
    res = _python("""
        import gc, json
        from tcopc_ros.ros import memory
        note = memory.settle_heap()
        frozen = gc.get_freeze_count()
        gc.collect(2)           # a collection in "the loop": timed, and walks few objects
        rep = memory.gc_report()
        print(json.dumps({"note": note, "frozen": frozen, "rep": rep,
                          "tracked": len(gc.get_objects())}))
    """)
    assert res["note"] == ""
    assert res["frozen"] > 1000                       # the imports' objects
    assert res["tracked"] < res["frozen"] // 10      # what a collection still walks
    assert res["rep"]["collections"][2] == 1          # settle_heap's own collection not counted


def test_settle_heap_can_be_turned_off():
    res = _python("""
        import gc, json
        from tcopc_ros.ros import memory
        note = memory.settle_heap()
        print(json.dumps({"note": note, "frozen": gc.get_freeze_count(),
                          "watching": memory.WATCH.installed}))
    """, TCOPC_GC_FREEZE="0")
    assert res["frozen"] == 0 and res["watching"] and "TCOPC_GC_FREEZE=0" in res["note"]


def test_warm_up_leaves_no_import_for_the_loops_diagnostics():
    """np.percentile imports numpy.ma on its first call (18 ms here, the stall of issue 18):
    after warm_up() the diagnostics a loop computes import nothing."""
    res = _python("""
        import json, sys
        from tcopc_ros.ros import diagnostics as d
        first = "numpy.ma" in sys.modules
        d.warm_up()
        imported = []
        sys.addaudithook(lambda ev, args: imported.append(args[0]) if ev == "import" else None)
        d.percentile([0.001 * i for i in range(1000)], 99)
        d.diag_status("tcopc: hub", "/tcopc/hub", 0, "running",
                      {"energy": 1.0, "alpha": [0.0, 1.0], "step": 3})
        print(json.dumps({"before": first, "imported": imported}))
    """)
    assert res["before"] is False          # else the test would prove nothing
    assert res["imported"] == []


def test_summary_reports_the_collections(tmp_path):
    path = tmp_path / "x.summary.json"
    write_summary(str(path), {"node": "x"})
    data = json.loads(path.read_text())
    assert "gc" in data          # None in a process that never settled its heap


def test_loop_logger_writes_the_nodes_lines_at_its_level():
    """LoopLogger (the loops' logger without rclpy's caller lookup): the same console lines,
    the logger's level respected, and no source file read for a new call site."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import linecache, rclpy
        from rclpy.logging import LoggingSeverity
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("looplog_probe")
        from tcopc_ros.ros.diagnostics import LoopLogger
        log = LoopLogger(node.get_logger())
        linecache.clearcache()
        log.info("step 5000/20000")
        log.warning("link node2: rejected force: NaN")
        node.get_logger().set_level(LoggingSeverity.ERROR)
        log.warning("HIDDEN")
        log.error("DIVERGED at step 7")
        print("cached", len(linecache.cache), flush=True)
        node.destroy_node()
        rclpy.shutdown()
    """)], capture_output=True, text=True, timeout=120, env={**os.environ}, check=True)
    err = out.stderr
    assert "[INFO]" in err and "[looplog_probe]: step 5000/20000" in err
    assert "[WARN]" in err and "rejected force: NaN" in err
    assert "[ERROR]" in err and "DIVERGED at step 7" in err
    assert "HIDDEN" not in err
    assert "cached 0" in out.stdout
