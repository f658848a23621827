"""The bag layer (``tcopc_ros.wire.bag``) on its own, without ROS processes.

The one MCAP scanner and the one reader against two independent readers (rosbags and
the official ``mcap`` library), the salvage of cut and damaged files, the recovery of
a killed recording built on them, and the live tail of a file being written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from tcopc_ros.analysis.synthetic import synthesize
from tcopc_ros.wire import topics as T
from tcopc_ros.wire.bag.mcap_scan import McapScanError, McapTail, scan_mcap
from tcopc_ros.wire.bag.reader import BagError, read_bag, salvage_mcap
from tcopc_ros.wire.bag.recording import read_recording
from tcopc_ros.wire.bag.recover import bag_is_readable, recover_bag
from tcopc_ros.wire.bag.writer import BagWriter
from tcopc_ros.wire.cdr import encode_f64

STATE = "/t/hub/state"


def _flushed_bag(path: Path, flushed: int = 500, pending: int = 50) -> int:
    """A bag written as the recorder writes it: a chunk flushed every 100 messages.

    Returns the file size after the last flush (what a SIGKILL then would leave).
    """
    with BagWriter(path) as bag:
        conn = bag.add_topic(STATE, T.FLOAT64_MULTI_ARRAY, "analysis")
        assert bag.flusher.available and bag.flusher.flush(force=True)
        for i in range(flushed):
            bag.write(conn, 1_000 + i, encode_f64([float(i)] * 8))
            if i % 100 == 99:
                assert bag.flusher.flush()
        size = (path / f"{path.name}.mcap").stat().st_size
        for i in range(flushed, flushed + pending):
            bag.write(conn, 1_000 + i, encode_f64([float(i)] * 8))
    return size


def _by_topic_rosbags(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    from rosbags.rosbag2 import Reader

    out: dict = {}
    with Reader(bag) as reader:
        for conn, stamp, data in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return out


def _by_topic_mcap(mcap: Path) -> dict[str, list[tuple[int, bytes]]]:
    """The official MCAP reader (the ``mcap`` package): an independent parser."""
    from mcap.reader import make_reader

    out: dict = {}
    with open(mcap, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return out


def _by_topic_ours(bag: Path, **kw) -> dict[str, list[tuple[int, bytes]]]:
    raw = read_bag(bag, **kw)
    return {td.topic: [(int(s), td.payload(k)) for k, s in enumerate(td.stamps)]
            for td in raw.topics.values()}


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A 1 s synthetic run (every topic a network run records), MCAP."""
    base = tmp_path_factory.mktemp("bags")
    synthesize(base / "bag", "paper-sine", duration=1.0, drop_every={("node1", "forward"): 7})
    return base / "bag"


def test_fast_read_equals_rosbags_and_the_official_mcap_reader(synthetic):
    ours = _by_topic_ours(synthetic)
    assert not read_bag(synthetic).warnings          # the fast path was taken
    by_rosbags = _by_topic_rosbags(synthetic)
    by_mcap = _by_topic_mcap(synthetic / "bag.mcap")
    assert set(ours) == set(by_rosbags) == set(by_mcap)
    for topic, msgs in by_rosbags.items():
        assert sorted(ours[topic]) == sorted(msgs) == sorted(by_mcap[topic]), topic


def test_the_fast_path_falls_back_to_rosbags_when_counts_disagree(synthetic, tmp_path,
                                                                   monkeypatch):
    from tcopc_ros.wire.bag import reader

    real = reader._scan_files

    def drop_one(files, salvage=False):
        parts, channels, results = real(files, salvage)
        stamps, payloads = parts["/tcopc/hub/state"]
        parts["/tcopc/hub/state"] = (stamps[:-1], payloads[:-1])
        return parts, channels, results

    monkeypatch.setattr(reader, "_scan_files", drop_one)
    raw = read_bag(synthetic)
    assert any("disagrees with the bag's message counts" in w for w in raw.warnings)
    assert _by_topic_ours(synthetic) == {t: sorted(m) for t, m in
                                         _by_topic_rosbags(synthetic).items()}


def test_salvage_of_an_intact_bag_is_the_bag_itself(synthetic):
    salvaged = salvage_mcap(synthetic)
    assert salvaged.recovered is None
    raw = read_bag(synthetic)
    for rel, td in raw.topics.items():
        got = salvaged.topics[rel]
        assert got.topic == td.topic and got.msgtype == td.msgtype and got.count == td.count
        assert np.array_equal(got.stamps, td.stamps)
        assert "reliability" in got.qos          # the channel's offered QoS, as recorded


def test_killed_recording_scan_salvage_and_recovery(tmp_path):
    """A bag cut after its last flushed chunk (plus a torn record) is rebuilt exactly."""
    bag = tmp_path / "bag"
    flushed = _flushed_bag(bag)
    full = (bag / "bag.mcap").read_bytes()
    assert len(_by_topic_rosbags(bag)[STATE]) == 550   # the empty schema chunk is harmless
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / "killed.mcap").write_bytes(full[:flushed + 100])   # + a torn chunk
    scan = scan_mcap(killed / "killed.mcap")
    assert scan.chunks == 6 and scan.message_count == 500 and not scan.complete
    assert scan.stop_reason.startswith("the file ends inside a record")
    assert scan.bytes_used == flushed
    assert not bag_is_readable(killed)[0]
    raw = read_bag(killed)                   # the analysis reads the cut file as it is
    assert raw.recovered["messages"] == 500 and raw.recovered["bytes_used"] == flushed
    with pytest.raises(BagError, match="cannot open the bag"):
        read_bag(killed, recover=False)
    rep = recover_bag(killed)
    assert rep.status == "recovered" and rep.messages == 500, rep
    assert rep.kept_as is not None and rep.kept_as.exists()
    assert rep.bytes_used == flushed and rep.last_time_ns == 1_499
    got = _by_topic_rosbags(killed)[STATE]
    assert [t for t, _ in got] == list(range(1_000, 1_500))
    assert got[123][1] == encode_f64([123.0] * 8)
    assert _by_topic_mcap(killed / "killed.mcap")[STATE] == got
    assert recover_bag(killed).status == "intact"
    shutil.rmtree(killed)


def test_recover_command_line(tmp_path, capsys):
    from tcopc_ros.wire.bag.recover import main

    bag = tmp_path / "bag"
    flushed = _flushed_bag(bag)
    data = (bag / "bag.mcap").read_bytes()[:flushed + 10]
    (bag / "bag.mcap").write_bytes(data)
    (bag / "metadata.yaml").unlink()
    assert main([str(bag), "--out", str(tmp_path / "fixed")]) == 0
    out = capsys.readouterr().out
    assert "recovered 500 messages from 6 complete chunks" in out and f"{STATE}: 500" in out
    assert main([str(tmp_path / "fixed")]) == 0 and "is intact" in capsys.readouterr().out
    assert main([str(tmp_path / "nope")]) == 2
    assert main([str(bag), "--out", str(tmp_path / "fixed")]) == 1
    assert "exists" in capsys.readouterr().err


def test_a_damaged_chunk_ends_the_salvage_instead_of_failing_it(tmp_path):
    """Zeros where the last chunk should be (a power cut): everything before it is kept."""
    bag = tmp_path / "bag"
    flushed = _flushed_bag(bag, flushed=300, pending=0)
    data = bytearray((bag / "bag.mcap").read_bytes()[:flushed])
    scan = scan_mcap(bag / "bag.mcap")
    starts = sorted(o for o in _chunk_offsets(bytes(data)))
    last = starts[-1]
    data[last + 9 + 40:] = bytes(len(data) - last - 9 - 40)   # the chunk's records zeroed
    (bag / "bag.mcap").write_bytes(bytes(data))
    (bag / "metadata.yaml").unlink()
    with pytest.raises(McapScanError):
        scan_mcap(bag / "bag.mcap")
    scan = scan_mcap(bag / "bag.mcap", stop_at_damage=True)
    assert not scan.complete and scan.bytes_used == last
    assert "damaged record" in scan.stop_reason and scan.message_count == 200
    rep = recover_bag(bag)
    assert rep.status == "recovered" and rep.messages == 200


def _chunk_offsets(data: bytes):
    """Offsets of the top-level chunk records of an MCAP file."""
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        length = int.from_bytes(data[pos + 1:pos + 9], "little")
        if op == 6:
            yield pos
        pos += 9 + length


def test_a_file_that_is_not_mcap_is_refused(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(McapScanError, match="bad magic"):
        scan_mcap(tmp_path / "x.mcap")
    with pytest.raises(BagError):
        salvage_mcap(tmp_path / "x.mcap")
    assert recover_bag(tmp_path / "x.mcap").status == "failed"


def test_tail_follows_a_bag_while_it_is_written(tmp_path):
    bag = tmp_path / "bag"
    writer = BagWriter(bag)
    conn = writer.add_topic(STATE, T.FLOAT64_MULTI_ARRAY, "analysis")
    writer.flusher.flush(force=True)
    tail = McapTail(bag / "bag.mcap")
    assert tail.poll() == []
    seen = []
    for block in range(3):
        for i in range(block * 40, block * 40 + 40):
            writer.write(conn, 10 + i, encode_f64([float(i)]))
        assert tail.poll() == []                     # not flushed yet: nothing complete
        writer.flusher.flush()
        got = tail.poll()
        assert [t for t, _s, _d in got] == [STATE] * 40
        seen += [s for _t, s, _d in got]
    writer.close()
    assert seen == list(range(10, 130)) and tail.poll() == []
    assert tail.channels[1].topic == STATE and tail.channels[1].schema == T.FLOAT64_MULTI_ARRAY


def test_read_recording_gives_the_arrays_of_a_run(synthetic):
    rec = read_recording(synthetic, with_links=True)
    assert rec.steps == 1000 and rec.info["node_names"] == ["node1", "node2", "node3"]
    assert np.array_equal(rec.state["step"][:, 0], np.arange(1000))
    assert rec.relay.shape[1] == len(T.relay_log_fields(1)) and rec.relay.shape[0] > 5000
    # hub/state is batched (~10 ms per message), relay/log rows carry the samples' values
    assert rec.counts["/tcopc/hub/state"] == 100
    forward = rec.relay[(rec.relay[:, 0] == 1) & (rec.relay[:, 1] == 0)]     # node2: no drops
    assert np.array_equal(forward[np.argsort(forward[:, 2]), 7], rec.state["output"][:, 0])
    assert rec.counts["/tcopc/link/node1/cmd_out"] == 1000
    stamp, values = rec.links["link/node1/cmd_out"][5]
    assert values.shape == (1,) and stamp > 0


def test_reading_and_reconstructing_a_bag_does_not_load_python_control(synthetic):
    """The analysis evaluates the hub's model text with the core's parser, without its ~2 s
    python-control import (only --compare-sim builds the models)."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from tcopc_ros.wire.bag.reader import read_bag\n"
            "from tcopc_ros.analysis.recording import reconstruct\n"
            "from tcopc_ros.analysis.scenario_info import hub_parameters\n"
            f"rec = reconstruct(read_bag({str(synthetic)!r}), 'bag')\n"
            "assert hub_parameters(rec.scenario_source) is not None\n"
            "print('control' in sys.modules, rec.n)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.split() == ["False", "1000"]
