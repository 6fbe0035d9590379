# A lattice of 1,800 spheres released into a 14 d x 10 d box with a floor at x = 0 settles under gravity
# with the paper's Hookean contact law (model B parameters). 2 tau; a snapshot every 0.1 tau.
scene: settle-box
seed: 7
timestep: 1.0e-4
duration: 2.0
gravity: 1.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 20], y: [0, 14], z: [0, 10]}
    spacing: 1.1
    jitter: 0.04
    velocity_rms: 0.1
walls:
  - {axis: x, position: 0, side: above}
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 10, side: below}
output:
  every: 1000
  fields: [velocity, angular_velocity, diameter]
