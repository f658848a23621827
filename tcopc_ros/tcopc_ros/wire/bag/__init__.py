"""rosbag2 bags of a run, without rclpy: write them, read them fast, recover a torn one.

Modules, bottom up:

- :mod:`.mcap_scan` — the MCAP record scanner (vectorized through the chunks'
  message indexes; tolerant of a cut or damaged file; :class:`~.mcap_scan.McapTail`
  follows a file being written);
- :mod:`.reader` — the reader: :func:`~.reader.read_bag` (rosbags validates, the
  scanner or one sqlite query per topic extracts, counts cross-checked against
  rosbags with a fallback) and :func:`~.reader.salvage_mcap` (the complete chunks of
  a cut recording);
- :mod:`.writer` — :class:`~.writer.BagWriter`: what every bag of this package is
  written with (the recorder node, ``tcopc_sim --bag``, the synthetic bags, the
  recovery): format 9, Jazzy type store, each topic's QoS, the periodic chunk flush;
- :mod:`.recover` — :func:`~.recover.recover_bag`: salvage + writer, in place
  (``python -m tcopc_ros.wire.bag.recover``);
- :mod:`.recording` — :func:`~.recording.read_recording`: ``run/info``,
  ``hub/state`` and ``relay/log`` as arrays in a few lines (tests, benchmarks).
"""
