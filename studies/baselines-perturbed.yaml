# studies/baselines.yaml with two reruns of every network, the operator's force amplitude changed
# by a relative 1e-12 (docs/sensitivity.md), and paired verdicts TCoPC against each baseline.
# Run:  tcopc_study --study studies/baselines-perturbed.yaml --runs 100 --out out/baselines-pert
# Results and discussion: docs/baselines.md. Schema: docs/study.md ("Families").
name: baselines-perturbed
description: >
  Five families of random centralized multiport networks (mixed nodes as in the robustness study;
  all nodes passive; an active channel only: passive nodes behind long, strongly varying, lossy
  delays; a strong hub index; many nodes), each run under TCoPC (unbounded and bounded), the
  one-port TDPA (without and with the hub's index), the two-port TDPA (tdpn), wave variables and
  no stabilizer. Every family file names its networks; the variants and the report are shared.
families:
  mixed: baselines/mixed.yaml
  passive: baselines/passive.yaml
  channel: baselines/channel.yaml
  hub-index: baselines/hub_index.yaml
  many: baselines/many.yaml
# wave_impedance = 100 N*s/m: within the nodes' own damping-to-stiffness scale (sqrt(k*m) of
# 200-1600 N/m and 5-40 kg is 32-253 N*s/m); alpha_max = 1000 N*s/m as in studies/robustness.yaml.
variants:
  tcopc: {controller.kind: tcopc, controller.solver: exact}
  tcopc-bounded: {controller.kind: tcopc, controller.alpha_max: 1000,
                  controller.bound_policy: redistribute}
  tdpa: {controller.kind: tdpa, controller.solver: exact}
  tdpa-hub-index: {controller.kind: tdpa, controller.solver: exact, controller.hub_index: share}
  tdpn: {controller.kind: tdpn, controller.solver: exact}     # tdpn_reserve: 0.01 J (default)
  wave: {controller.kind: wave, controller.solver: exact, controller.wave_impedance: 100}
  none: {controller.kind: none}
perturb: {repeats: 2, paths: [input.gain]}
report:
  paired: [[tcopc, tdpa], [tcopc, tdpa-hub-index], [tcopc, tdpn], [tcopc, wave]]
  metrics: [braked_fraction, sync_error_worst, transparency_error_rms, dissipated_total,
            channel_energy_min.max, hub_speed_peak, min_energy]
