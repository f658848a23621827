# TCoPC a real device can run (issue 17): the families of studies/baselines.yaml under a damping
# force limit per link. Run:  tcopc_study --study studies/usable.yaml --out out/usable
# Results and discussion: docs/usable.md. Schema: docs/study.md ("Families").
#
# The limits: 40 N per link is the operator's own peak force in these networks
# (|20 (sin(pi t) + sin(pi t / 2))| <= 38 N): a link may push back on the operator's hand as hard
# as the operator pushes, which a desktop haptic device of tens of newtons can render. 1e3, 1e4
# and 1e5 N (no device) find the force each scheme needs. The device: hub.force_max 40 N is the
# most the hub renders of what the nodes and the controller ask (a desktop haptic device renders
# peak forces of the order of 10-40 N); the operator's hand is not limited.
name: usable
description: >
  The five families of the baselines study (mixed nodes, all passive, an active channel only, a
  strong hub index, many nodes) with the controller's damping force limited per link
  (controller.force_max): the one-port TDPA unlimited (the reference: first variant) and at 40,
  1e3 and 1e4 N; TCoPC unlimited and at 40, 1e3, 1e4 and 1e5 N; TCoPC with an energy reserve
  (dissipation ahead of a deficit) unlimited and at 40, 1e3 and 1e4 N; the two-port TDPA at
  40 N; no stabilizer; TCoPC's robust solve (hub.model_error_bound 0.2, no model error)
  unlimited and at 40, 1e3 and 1e4 N; the robust solve with the reserve unlimited and at
  1e4 N; the energy tank (TCoPC 10 J, TDPA 1 J) unlimited and at
  40 N; and each scheme on a device that renders at most 40 N (hub.force_max).
families:
  mixed: baselines/mixed.yaml
  passive: baselines/passive.yaml
  channel: baselines/channel.yaml
  hub-index: baselines/hub_index.yaml
  many: baselines/many.yaml
variants:
  tdpa: {controller.kind: tdpa, controller.solver: exact}
  tdpa-40N: {controller.kind: tdpa, controller.solver: exact, controller.force_max: 40}
  tdpa-1kN: {controller.kind: tdpa, controller.solver: exact, controller.force_max: 1000}
  tdpa-10kN: {controller.kind: tdpa, controller.solver: exact, controller.force_max: 10000}
  tcopc: {controller.kind: tcopc, controller.solver: exact}
  tcopc-40N: {controller.kind: tcopc, controller.solver: exact, controller.force_max: 40}
  tcopc-1kN: {controller.kind: tcopc, controller.solver: exact, controller.force_max: 1000}
  tcopc-10kN: {controller.kind: tcopc, controller.solver: exact, controller.force_max: 10000}
  tcopc-100kN: {controller.kind: tcopc, controller.solver: exact, controller.force_max: 100000}
  # dissipation ahead of a deficit (docs/method.md 7.1): a 1 J reserve rebuilt at up to 10 W,
  # chosen from 10 settings (0.05-50 J, 1-5000 W) on the first 100 mixed and passive networks
  # (the best median sync error; docs/usable.md)
  tcopc-reserve: {controller.kind: tcopc, controller.solver: exact, controller.energy_reserve: 1,
                  controller.reserve_power: 10}
  tcopc-reserve-40N: {controller.kind: tcopc, controller.solver: exact,
                      controller.energy_reserve: 1, controller.reserve_power: 10,
                      controller.force_max: 40}
  tcopc-reserve-1kN: {controller.kind: tcopc, controller.solver: exact,
                      controller.energy_reserve: 1, controller.reserve_power: 10,
                      controller.force_max: 1000}
  tcopc-reserve-10kN: {controller.kind: tcopc, controller.solver: exact,
                       controller.energy_reserve: 1, controller.reserve_power: 10,
                       controller.force_max: 10000}
  tdpn-40N: {controller.kind: tdpn, controller.solver: exact, controller.force_max: 40}
  none: {controller.kind: none}
  # the robust exact solve for a 20 % error box, the model exact (docs/method.md 7.2)
  tcopc-robust: {controller.kind: tcopc, controller.solver: exact, hub.model_error_bound: 0.2}
  tcopc-robust-40N: {controller.kind: tcopc, controller.solver: exact,
                     hub.model_error_bound: 0.2, controller.force_max: 40}
  tcopc-robust-1kN: {controller.kind: tcopc, controller.solver: exact,
                     hub.model_error_bound: 0.2, controller.force_max: 1000}
  tcopc-robust-10kN: {controller.kind: tcopc, controller.solver: exact,
                      hub.model_error_bound: 0.2, controller.force_max: 10000}
  # the robust solve starting from the reserve's damping: both settings as above, not retuned
  tcopc-robust-reserve: {controller.kind: tcopc, controller.solver: exact,
                         hub.model_error_bound: 0.2, controller.energy_reserve: 1,
                         controller.reserve_power: 10}
  tcopc-robust-reserve-10kN: {controller.kind: tcopc, controller.solver: exact,
                              hub.model_error_bound: 0.2, controller.energy_reserve: 1,
                              controller.reserve_power: 10, controller.force_max: 10000}
  # the energy tank (docs/method.md 7.4): capacities chosen from 0.01-10 J on the first 100
  # mixed and passive networks (docs/usable.md)
  tcopc-tank: {controller.kind: tcopc, controller.solver: exact, controller.tank_capacity: 10}
  tcopc-tank-40N: {controller.kind: tcopc, controller.solver: exact,
                   controller.tank_capacity: 10, controller.force_max: 40}
  tdpa-tank: {controller.kind: tdpa, controller.solver: exact, controller.tank_capacity: 1}
  tdpa-tank-40N: {controller.kind: tdpa, controller.solver: exact, controller.tank_capacity: 1,
                  controller.force_max: 40}
  # a device that renders at most 40 N of what the nodes and the controller ask (method 7.5)
  tdpa-dev40: {controller.kind: tdpa, controller.solver: exact, hub.force_max: 40}
  tcopc-dev40: {controller.kind: tcopc, controller.solver: exact, hub.force_max: 40}
  tcopc-robust-dev40: {controller.kind: tcopc, controller.solver: exact, hub.force_max: 40,
                       hub.model_error_bound: 0.2}
  tcopc-reserve-dev40: {controller.kind: tcopc, controller.solver: exact, hub.force_max: 40,
                        controller.energy_reserve: 1, controller.reserve_power: 10}
  tcopc-robust-reserve-dev40: {controller.kind: tcopc, controller.solver: exact,
                               hub.force_max: 40, hub.model_error_bound: 0.2,
                               controller.energy_reserve: 1, controller.reserve_power: 10}
  tcopc-tank-dev40: {controller.kind: tcopc, controller.solver: exact, hub.force_max: 40,
                     controller.tank_capacity: 10}
  tdpa-tank-dev40: {controller.kind: tdpa, controller.solver: exact, hub.force_max: 40,
                    controller.tank_capacity: 1}
  tdpn-dev40: {controller.kind: tdpn, controller.solver: exact, hub.force_max: 40}
  none-dev40: {controller.kind: none, hub.force_max: 40}
report:
  metrics: [braked_fraction, sync_error_worst, transparency_error_rms, dissipated_total,
            deficit_relative, peak_force_modification, channel_energy_min.max, hub_speed_peak,
            min_energy, device_saturated_fraction, tank_vented]
