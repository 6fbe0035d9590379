# Paper model D (Rycroft, Orpe & Kudrolli 2009, Table I: Hookean, k_n = 2e6 (fewer velocity waves); dt scaled
# by sqrt(10) to 3e-5 tau, as t_c is), stage 1 of 2: the packing.
# ~147,000 spheres poured at 201 per tau from x = 200-210 d into the closed silo (60 d along z, 14 d across y;
# the base, -5 < x < 0, is still whole), poured until ~730 tau and left to come to rest until t = 3000 tau.
# Then stage 2 (paper-D-drain.yaml) freezes y < 1 d and opens the slit. See scenes/paper/README.md for the
# cost (this full geometry is a long background job with checkpoints) and the reduced versions.
scene: paper-D-pour
seed: 68
timestep: 3.0e-5
duration: 3000.0
contact: {law: hooke, kn: 2.0e6, gamma_n: 50, mu: 0.3}
pour:
  region: {x: [200, 210], y: [0, 14], z: [0, 60]}
  rate: 201
  count: 147000
  diameter: 1.0
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 60, side: below}
blocks:
  - {x: [-5, 0], y: [0, 14], z: [0, 60]}   # the closed base
output:
  every: 3333333   # a snapshot every 100 tau (the last state is always written)
  fields: [velocity, angular_velocity, diameter, flags]
