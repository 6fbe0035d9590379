# Paper model A (Table I: Hookean, mu = 0.2), stage 2 of 2: drainage.
# Starts from the rested packing of stage 1 (run it first; `from` is relative to the working directory):
# particles with y < 1 d are frozen (the rough wall), the base becomes the slit orifice body (-5 < x < 0,
# |z - 30| > 3 d: faces, side walls and edges), particles below x = -10 d are removed. 2000 tau of drainage
# (the paper analyses 300-900 tau and fits the top surface over 300-2000 tau); a snapshot every 2 tau.
scene: paper-A-drain
seed: 65
timestep: 1.0e-4
duration: 2000.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.2}
particles:
  from: paper-A-pour.h5
freeze: {region: {x: [-5, 220], y: [0, 1], z: [0, 60]}}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 60, side: below}
orifice: {x: [-5, 0], y: [0, 14], z: [0, 60], slit_center: 30, slit_width: 6}
removal: {below_x: -10}
output:
  every: 20000   # 2 tau
  fields: [velocity, angular_velocity, diameter, flags]
