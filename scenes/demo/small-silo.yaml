# The demo's silo: a reduced version of the paper's geometry (rough wall, smooth walls, slit orifice body,
# removal below the base), filled from a jittered lattice instead of pouring so it runs in seconds.
# 20 d x 8 d x 20 d, a 4 d slit at z = 10 in a 5 d thick base, rough wall = particles with y < 1 d frozen,
# paper model B contact law. 6 tau of drainage.
scene: demo-small-silo
seed: 11
timestep: 1.0e-4
duration: 6.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 20], y: [0, 8], z: [0, 20]}
    spacing: 1.08
    jitter: 0.03
    diameter: {uniform: [0.95, 1.0]}
freeze: {region: {x: [0, 20], y: [0, 1], z: [0, 20]}}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 8, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 20, side: below}
orifice: {x: [-5, 0], y: [0, 8], z: [0, 20], slit_center: 10, slit_width: 4}
removal: {below_x: -10}
output:
  every: 500     # 0.05 tau: the laser sheets are rendered at this interval, and n(y) has frames enough for the layer fit
  fields: [velocity, angular_velocity, diameter, flags]
