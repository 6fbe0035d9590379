# The tracking benchmark's dense flowing packing (bench/README.md "Tracking"): a silo 28 d wide (z) and 8 d deep
# (y) with a frozen rough wall at y < 1 d, a 6 d slit orifice and removal, draining from a lattice that settles
# to ~45 d. Wide enough for the paper's 512 x 480 px window at 20 px per d (25.6 d x 24 d); snapshots every
# 0.05 tau so that rendered frames at the experiment's drift (~0.01 d per frame) interpolate between close
# snapshots. Paper model B contact law.
scene: bench-flow-silo
seed: 5
timestep: 1.0e-4
duration: 14.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 66], y: [0, 8], z: [0, 28]}
    spacing: 1.08
    jitter: 0.03
    diameter: {uniform: [0.95, 1.0]}
freeze: {region: {x: [0, 66], y: [0, 1], z: [0, 28]}}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 8, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 28, side: below}
orifice: {x: [-5, 0], y: [0, 8], z: [0, 28], slit_center: 14, slit_width: 6}
removal: {below_x: -10}
output:
  every: 500
  fields: [diameter]
