# TCoPC with a hub model it does not know exactly and a velocity it measures (issue 17, "an
# exact hub model", velocity sensing): the families
# of studies/baselines.yaml with the controller believing a hub model off by a relative error
# (hub.model_error: the believed parameter is the simulated one times 1 + error).
# Run:  tcopc_study --study studies/model_error.yaml --out out/model_error
# Results and discussion: docs/usable.md ("A model the controller does not know").
#
# The errors: 20 % is what an identified desktop haptic device's mass and viscous friction are
# typically known to (and friction drifts with temperature); 5 % a carefully identified one.
# "-robust": hub.model_error_bound 0.2: the observer credits the believed damping / 1.2 and
# TCoPC's exact solve keeps the energy for every hub within 20 % (docs/method.md 7.2).
name: model_error
description: >
  The five families of the baselines study (mixed nodes, all passive, an active channel only, a
  strong hub index, many nodes) with the hub model the controller believes off by a relative
  error: TCoPC (exact solve) and the one-port TDPA exact and at +-20 % on every parameter, TCoPC
  at +5 %, +-20 % on the mass alone and on the damping alone, and the robust TCoPC for a 20 %
  error bound (index and solve) with no error, +-20 % on every parameter, +20 % on the mass
  and +20 % on the damping; TDPA and TCoPC with a velocity measured with 5 mm/s of noise or
  to 10 mm/s, and the robust TCoPC with the noise.
families:
  mixed: baselines/mixed.yaml
  passive: baselines/passive.yaml
  channel: baselines/channel.yaml
  hub-index: baselines/hub_index.yaml
  many: baselines/many.yaml
variants:
  tdpa: {controller.kind: tdpa, controller.solver: exact}
  tdpa-err+20: {controller.kind: tdpa, controller.solver: exact, hub.model_error: 0.2}
  tdpa-err-20: {controller.kind: tdpa, controller.solver: exact, hub.model_error: -0.2}
  tcopc: {controller.kind: tcopc, controller.solver: exact}
  tcopc-err+5: {controller.kind: tcopc, controller.solver: exact, hub.model_error: 0.05}
  tcopc-err+20: {controller.kind: tcopc, controller.solver: exact, hub.model_error: 0.2}
  tcopc-err-20: {controller.kind: tcopc, controller.solver: exact, hub.model_error: -0.2}
  tcopc-mass+20: {controller.kind: tcopc, controller.solver: exact,
                  hub.model_error.mass: 0.2}
  tcopc-mass-20: {controller.kind: tcopc, controller.solver: exact,
                  hub.model_error.mass: -0.2}
  tcopc-damping+20: {controller.kind: tcopc, controller.solver: exact,
                     hub.model_error.damping: 0.2}
  tcopc-damping-20: {controller.kind: tcopc, controller.solver: exact,
                     hub.model_error.damping: -0.2}
  tcopc-robust: {controller.kind: tcopc, controller.solver: exact, hub.model_error_bound: 0.2}
  tcopc-err+20-robust: {controller.kind: tcopc, controller.solver: exact, hub.model_error: 0.2,
                        hub.model_error_bound: 0.2}
  tcopc-err-20-robust: {controller.kind: tcopc, controller.solver: exact, hub.model_error: -0.2,
                        hub.model_error_bound: 0.2}
  tcopc-mass+20-robust: {controller.kind: tcopc, controller.solver: exact,
                         hub.model_error.mass: 0.2, hub.model_error_bound: 0.2}
  tcopc-damping+20-robust: {controller.kind: tcopc, controller.solver: exact,
                            hub.model_error.damping: 0.2, hub.model_error_bound: 0.2}
  # velocity sensing: an encoder of 10 um read at 1 kHz gives velocity steps of 0.01 m/s;
  # 5 mm/s of white noise is a filtered differentiated encoder's order of magnitude
  tdpa-noise5mm: {controller.kind: tdpa, controller.solver: exact, hub.velocity_noise: 0.005}
  tdpa-res10mm: {controller.kind: tdpa, controller.solver: exact, hub.velocity_resolution: 0.01}
  tcopc-noise5mm: {controller.kind: tcopc, controller.solver: exact, hub.velocity_noise: 0.005}
  tcopc-res10mm: {controller.kind: tcopc, controller.solver: exact,
                  hub.velocity_resolution: 0.01}
  tcopc-robust-noise5mm: {controller.kind: tcopc, controller.solver: exact,
                          hub.model_error_bound: 0.2, hub.velocity_noise: 0.005}
report:
  metrics: [braked_fraction, sync_error_worst, deficit_relative, true_min_energy, min_energy,
            dissipated_total, hub_speed_peak, diverged]
