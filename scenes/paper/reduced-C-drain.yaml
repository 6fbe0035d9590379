# Reduced paper model C (Hookean, mu = 0.4), stage 2 of 2: reduced-B-drain.yaml with
# model C's parameters (Table I); everything else, and what the reduction changes, as for model B (README.md).
scene: reduced-C-drain
seed: 202
timestep: 1.0e-4
duration: 60.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.4}
particles:
  from: reduced-C-fill.h5
freeze: {region: {x: [-5, 220], y: [0, 1], z: [0, 20]}}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 20, side: below}
orifice: {x: [-5, 0], y: [0, 14], z: [0, 20], slit_center: 10, slit_width: 6}
removal: {below_x: -10}
output:
  every: 5000   # 0.5 tau
  fields: [diameter, flags]
