# Reduced paper model B, stage 2 of 2: drainage (a trial of the reduction; scenes/paper/README.md).
# From the settled packing of reduced-B-fill.yaml (run it first; `from` is relative to the working directory):
# y < 1 d frozen (the rough wall), the base becomes the slit orifice body (-5 < x < 0, |z - 10| > 3 d), removal
# below x = -10 d; 60 tau of drainage (~25 min on 2 cores), a snapshot every 0.5 tau.
scene: reduced-B-drain
seed: 202
timestep: 1.0e-4
duration: 60.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  from: reduced-B-fill.h5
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
