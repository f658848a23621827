# The robustness claim of "Tunable Passivity Control for Centralized Multiport Networked Systems"
# ("significantly improves stability and synchronization ... even in the presence of substantial
# uncertainties, losses, and nonpassive node dynamics") put to the test on random networks.
# Run:  tcopc_study --study studies/robustness.yaml --out out/robustness
# Results and discussion: docs/robustness.md. Schema: docs/study.md.
name: robustness
description: >
  1000 random centralized multiport networks around Table I of the paper: 2 to 8 remote nodes,
  each an impedance sign*(m s + b + k/s), passive (sign +1) or active (sign -1), at least one
  active node per network; sinusoidally varying round-trip delays (the paper's 25 % at 20 rad/s)
  with means from 10 to 300 ms, split asymmetrically; a diagonal Q log-uniform over [1e-3, 1e3].
  The operator drives the hub with the paper's sine input for 10 s. Every network runs under
  TCoPC (exact, unbounded), TCoPC with a per-link damping bound under both bound policies,
  the decentralized TDPA and no stabilizer.
base: paper-sine
set:
  duration: 10.0                 # s: five periods of sin(pi t), 2.5 of sin(pi t / 2)
runs: 1000
seed: 20261215
# alpha_max = 1000 N*s/m per link: about twice the largest delay-induced negative damping a node
# of these ranges can present (a spring k delayed by T acts like a damper -k*T at low frequency:
# 1600 N/m x 0.3 s = 480 N*s/m), and the bound at which the two policies differ most: in the
# sweep of studies/bounds.yaml (docs/robustness.md) bounds of 100-316 N*s/m stabilized no
# network under either policy and 1e4 N*s/m every one.
variants:
  tcopc: {controller.kind: tcopc, controller.solver: exact}
  tcopc-carry: {controller.kind: tcopc, controller.alpha_max: 1000,
                controller.bound_policy: carry}
  tcopc-redistribute: {controller.kind: tcopc, controller.alpha_max: 1000,
                       controller.bound_policy: redistribute}
  tdpa: {controller.kind: tdpa, controller.solver: exact}
  none: {controller.kind: none}
vary:
  nodes: {integer: [2, 8]}                            # M remote nodes
  nodes[*].impedance.m: {loguniform: [5, 40]}         # kg      Table I: 10, 10, 20
  nodes[*].impedance.b: {loguniform: [2.5, 20]}       # N*s/m   Table I: 5, 5, 10
  nodes[*].impedance.k: {loguniform: [200, 1600]}     # N/m     Table I: 400, 400, 800
  nodes[*].impedance.sign: {choice: [1, -1]}          # passive or active (non-passive) node
  nodes[*].delay.a: {uniform: [0.01, 0.30]}           # s, mean round trip (Table I: 0.05-0.15)
  nodes[*].delay.split: {uniform: [0.2, 0.8]}         # forward share of the round trip
  controller.q[*]: {loguniform: [1.0e-3, 1.0e3]}      # diagonal of Q
require:
  min_active_nodes: 1
report:
  metrics: [dissipated_total, braked_fraction, sync_error_worst, force_distortion.max,
            transparency_error_rms, hub_speed_peak, min_energy]
