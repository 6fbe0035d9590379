# A second realisation of the reduced model B drainage (reduced-B-drain.yaml): the same settled packing turned by
# 180 degrees about the line y = 7, z = 10 d along x before the rough wall (y < 1 d) is frozen, so other particles
# form the wall and every particle starts elsewhere: the paper's own device for a second data set (Sec. V C).
# 25 tau (~12 min on 2 cores); with reduced-B-drain.yaml and the LAMMPS runs of both packings it makes the
# ensemble whose scatter the report compares with the one-run bootstrap errors (docs/reproduction.md).
scene: reduced-B-turned
seed: 202
timestep: 1.0e-4
duration: 25.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  from: reduced-B-fill.h5
  rotate_about_x: {y: 7, z: 10}   # 180 degrees about the silo's axis: other particles make the rough wall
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
