# Test scene for the MPI command-line tests: a small silo with a frozen rough wall, a slit orifice and removal
# below it, a lattice packing and particles poured on top during the run (every component that crosses rank
# boundaries). 3 tau.
scene: mpi-pour-silo
seed: 3
timestep: 1.0e-4
duration: 3.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 7], y: [0, 6], z: [0, 8]}
    spacing: 1.05
    jitter: 0.02
    diameter: {uniform: [0.95, 1.0]}
freeze: {region: {x: [0, 7], y: [0, 1], z: [0, 8]}}
pour:
  region: {x: [9, 12], y: [0, 6], z: [0, 8]}
  rate: 300
  count: 200
  diameter: {uniform: [0.95, 1.0]}
  velocity: [-1, 0, 0]
  interval: 0.1
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 6, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 8, side: below}
orifice: {x: [-3, 0], y: [0, 6], z: [0, 8], slit_center: 4, slit_width: 4.5}
removal: {below_x: -4}
output:
  every: 1000
  fields: [velocity, angular_velocity, diameter, flags]
