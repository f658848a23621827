# Family "hub-index": a strongly dissipative hub, xi = 300 N*s/m, at least 15x every node's
# damping (2.5-20 N*s/m): the hub's excess of passivity TCoPC can spend and TDPA cannot see.
base: paper-sine
set:
  duration: 10.0
  hub.model: "s/(0.5*s^2 + 300*s + 1)"
runs: 500
seed: 20261221
vary:
  nodes: {integer: [2, 8]}
  nodes[*].impedance.m: {loguniform: [5, 40]}
  nodes[*].impedance.b: {loguniform: [2.5, 20]}
  nodes[*].impedance.k: {loguniform: [200, 1600]}
  nodes[*].impedance.sign: {choice: [1, -1]}
  nodes[*].delay.a: {uniform: [0.01, 0.30]}
  nodes[*].delay.split: {uniform: [0.2, 0.8]}
  controller.q[*]: {loguniform: [1.0e-3, 1.0e3]}
require:
  min_active_nodes: 1
