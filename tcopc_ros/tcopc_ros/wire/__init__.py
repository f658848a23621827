"""What crosses a process boundary, without rclpy: topics, message layouts, codecs, node contracts.

Modules: :mod:`.topics` (topic names, the ``hub/state`` and ``relay/log`` layouts,
QoS settings), :mod:`.cdr` (Float64MultiArray CDR codec), :mod:`.node_params`
(the parameters of every process of a run, from a scenario), :mod:`.hub_driver`
(the hub's per-step record: validate, step the core, pack ``hub/state``),
:mod:`.samples` (a received message → a validated sample; a remote node's reply).

The layering: :mod:`tcopc_ros.core` ← ``wire`` ← the nodes (:mod:`tcopc_ros.ros`),
the analysis (:mod:`tcopc_ros.analysis`) and the simulator (:mod:`tcopc_ros.sim`).
"""
