# Reduced paper model B with restricted outflow (scenes/paper/README.md): the drainage of reduced-B-drain.yaml
# from the same settled packing (reduced-B-fill.h5, relative to the working directory), but with velocities in
# -5 < x < -1 d inside the slit enforced to (-0.30, 0, 0) d/tau, as the paper's Sec. III D does (there -0.20 in
# a 60 d wide silo). Chosen so that the bulk velocity in the test region comes out near the paper's
# unrestricted 0.078 d/tau: the slit carries 14 x 6 d^2 of the 14 x 20 d^2 cross-section, and the paper's
# restricted run reached 0.82 of that geometric ratio (0.0164 d/tau from -0.20). 80 tau, a snapshot every 0.5 tau.
scene: reduced-B-restricted
seed: 203
timestep: 1.0e-4
duration: 80.0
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
restriction: {region: {x: [-5, -1], y: [0, 14], z: [7, 13]}, velocity: [-0.3, 0, 0]}
output:
  every: 5000   # 0.5 tau
  fields: [diameter, flags]
