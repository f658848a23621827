# Bounded damping: how large must the per-link bound alpha_max be, and which bound policy
# keeps more networks stable? A sweep (a grid over alpha_max) on the first 100 networks of
# studies/robustness.yaml (the same ranges and seed, so the same networks).
# Run:  tcopc_study --study studies/bounds.yaml --out out/bounds
name: bounds
description: >
  TCoPC with a per-link damping bound alpha_max from 100 to 1e5 N*s/m under the two bound
  policies (carry: keep the Q-split and carry the deficit once the first link saturates;
  redistribute: hand what a saturated link cannot take to the others, Q-optimally), on 100
  random networks of the robustness study.
base: paper-sine
set:
  duration: 10.0
runs: 100
seed: 20261215
variants:
  carry: {controller.kind: tcopc, controller.bound_policy: carry}
  redistribute: {controller.kind: tcopc, controller.bound_policy: redistribute}
vary:
  controller.alpha_max: {geomspace: [100, 100000, 7]}   # N*s/m, per link: a sweep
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
report:
  metrics: [dissipated_total, braked_fraction, sync_error_worst, uncompensated_deficit,
            hub_speed_peak]
