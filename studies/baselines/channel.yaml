# Family "channel": an active channel only. Every node passive; long, strongly varying delays
# (mean round trip 0.1-1 s, +-50 % at 2-20 rad/s) and lossy links (Bernoulli loss up to 20 % per
# direction, jitter up to 20 ms), drawn per network and seeded (fault_seed = the run's seed).
base: paper-sine
set:
  duration: 10.0
runs: 500
seed: 20261223
vary:
  nodes: {integer: [2, 8]}
  nodes[*].impedance.m: {loguniform: [5, 40]}
  nodes[*].impedance.b: {loguniform: [2.5, 20]}
  nodes[*].impedance.k: {loguniform: [200, 1600]}
  nodes[*].impedance.sign: {choice: [1]}
  nodes[*].delay.a: {uniform: [0.1, 1.0]}
  nodes[*].delay.amplitude: {uniform: [0.25, 0.5]}
  nodes[*].delay.omega: {loguniform: [2, 20]}
  nodes[*].delay.split: {uniform: [0.2, 0.8]}
  controller.q[*]: {loguniform: [1.0e-3, 1.0e3]}
  nodes[*].faults.forward.loss: {uniform: [0.0, 0.2]}
  nodes[*].faults.backward.loss: {uniform: [0.0, 0.2]}
  nodes[*].faults.forward.jitter.max: {uniform: [0.0, 0.02]}
  nodes[*].faults.backward.jitter.max: {uniform: [0.0, 0.02]}
  fault_seed: {integer: [0, 2147483647]}
