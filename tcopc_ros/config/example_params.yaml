# Example parameters of every tcopc_ros node for the paper's impulse scenario, as written by
# tcopc_ros.ros.params.scenario_to_params (the runners write one such file per process into
# DIR/params/). Use with e.g.
#   ros2 run tcopc_ros hub_node --ros-args -r __ns:=/tcopc -r __node:=hub --params-file example_params.yaml
# Every parameter is described in docs/ros.md.
/**/hub:
  ros__parameters:
    node_names:
    - node1
    - node2
    - node3
    dof: 1
    rate: 1000.0
    duration: 20.0
    hub_mass: 0.5
    hub_damping: 15.0
    hub_stiffness: 1.0
    xi: 15.0
    controller: tcopc
    solver: exact
    q:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    alpha_max:
    - 0.0
    - 0.0
    - 0.0
    input_source: scenario
    input_type: impulse
    input_magnitude: 1.0
    input_time: 0.0
    speed_limit: 1000.0
    wait_for_graph: true
    wait_for_recorder: true
    wait_for_link_recorder: true
    graph_timeout: 60.0
    summary_file: ''
    drain_time: 1.1874999876130494
    scenario_name: paper-impulse
    scenario_json: '{"controller": {"kind": "tcopc", "q": [1, 1, 1], "solver": "exact"}, "dof": 1, "dt":
      0.001, "duration": 20.0, "hub": {"model": "s/(0.5*s^2 + 15*s + 1)", "xi": "auto"}, "input": {"magnitude":
      1.0, "time": 0.0, "type": "impulse"}, "name": "paper-impulse", "nodes": [{"delay": {"a": 0.05, "amplitude":
      0.25, "omega": 20.0, "split": 0.5, "type": "sinusoid"}, "impedance": "10*s + 5 + 400/s", "name":
      "node1"}, {"delay": {"a": 0.1, "amplitude": 0.25, "omega": 20.0, "split": 0.5, "type": "sinusoid"},
      "impedance": "-10*s - 5 - 400/s", "name": "node2"}, {"delay": {"a": 0.15, "amplitude": 0.25, "omega":
      20.0, "split": 0.5, "type": "sinusoid"}, "impedance": "-20*s - 10 - 800/s", "name": "node3"}]}'
/**/delay_relay:
  ros__parameters:
    node_names:
    - node1
    - node2
    - node3
    summary_file: ''
    delay:
      node1:
        type: sinusoid
        a: 0.05
        amplitude: 0.25
        omega: 20.0
        split: 0.5
      node2:
        type: sinusoid
        a: 0.1
        amplitude: 0.25
        omega: 20.0
        split: 0.5
      node3:
        type: sinusoid
        a: 0.15
        amplitude: 0.25
        omega: 20.0
        split: 0.5
/**/recorder:
  ros__parameters:
    node_names:
    - node1
    - node2
    - node3
    bag_path: bag
    record_links: true
    storage: mcap
    summary_file: ''
/**/node1:
  ros__parameters:
    dof: 1
    rate: 1000.0
    impedance: 10*s + 5 + 400/s
    follower_bandwidth: 100.0
    summary_file: ''
/**/node2:
  ros__parameters:
    dof: 1
    rate: 1000.0
    impedance: -10*s - 5 - 400/s
    follower_bandwidth: 100.0
    summary_file: ''
/**/node3:
  ros__parameters:
    dof: 1
    rate: 1000.0
    impedance: -20*s - 10 - 800/s
    follower_bandwidth: 100.0
    summary_file: ''
