# Family "passive": every node passive, the conventional assumption of the decentralized schemes;
# only the delays make the network active.
base: paper-sine
set:
  duration: 10.0
runs: 500
seed: 20261220
vary:
  nodes: {integer: [2, 8]}
  nodes[*].impedance.m: {loguniform: [5, 40]}
  nodes[*].impedance.b: {loguniform: [2.5, 20]}
  nodes[*].impedance.k: {loguniform: [200, 1600]}
  nodes[*].impedance.sign: {choice: [1]}
  nodes[*].delay.a: {uniform: [0.01, 0.30]}
  nodes[*].delay.split: {uniform: [0.2, 0.8]}
  controller.q[*]: {loguniform: [1.0e-3, 1.0e3]}
