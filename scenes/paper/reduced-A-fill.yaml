# Reduced paper model A (Hookean, mu = 0.2), stage 1 of 2: reduced-B-fill.yaml with
# model A's parameters (Table I); everything else, and what the reduction changes, as for model B (README.md).
scene: reduced-A-fill
seed: 202
timestep: 1.0e-4
duration: 60.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.2}
particles:
  random:
    region: {x: [0.5, 220], y: [0.5, 13.5], z: [0.5, 19.5]}
    count: 22000
    diameter: 1.0
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 20, side: below}
blocks:
  - {x: [-5, 0], y: [0, 14], z: [0, 20]}   # the closed base
stop_when: {kinetic_energy_per_particle: 1.0e-5}
output:
  every: 50000   # 5 tau
  fields: [velocity, angular_velocity, diameter, flags]
