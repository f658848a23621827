# Table I of "Tunable Passivity Control for Centralized Multiport Networked
# Systems": unit impulse (1 N*s) into the hub, three remote nodes of which two
# are non-passive, sinusoidal round-trip delays split 50/50.
name: paper-impulse
dt: 0.001          # s
duration: 20.0     # s
dof: 1
hub:
  model: "s/(0.5*s^2 + 15*s + 1)"   # admittance: force in (N), velocity out (m/s)
  xi: auto                          # computed from the model (15 N*s/m)
input:
  type: impulse
  magnitude: 1.0   # N*s
  time: 0.0        # s
controller:
  kind: tcopc
  solver: exact
  q: [1, 1, 1]
nodes:
  - name: node1
    impedance: "10*s + 5 + 400/s"
    delay: {type: sinusoid, a: 0.05, amplitude: 0.25, omega: 20.0, split: 0.5}
  - name: node2
    impedance: "-10*s - 5 - 400/s"
    delay: {type: sinusoid, a: 0.10, amplitude: 0.25, omega: 20.0, split: 0.5}
  - name: node3
    impedance: "-20*s - 10 - 800/s"
    delay: {type: sinusoid, a: 0.15, amplitude: 0.25, omega: 20.0, split: 0.5}
