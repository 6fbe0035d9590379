# Reduced paper model B, stage 1 of 2: the packing (a trial of the reduction; scenes/paper/README.md).
# The paper's y cross-section (0 < y < 14 d, rough wall frozen at y < 1 d in stage 2) and its 6 d slit, in a silo
# 20 d wide along z (paper: 60 d) filled to ~70 d (paper: ~163 d): ~22,000 spheres placed at random without
# overlap in 0 < x < 220 d (packing fraction ~0.24) and left to fall and settle on the closed base, instead of the
# paper's 147,000 poured over 730 tau (this fill takes ~1/30 of the time; the packing is random like a poured one,
# its bottom less compacted by the fall). Ends at rest (kinetic energy per particle < 1e-5 m g d) or at 60 tau.
scene: reduced-B-fill
seed: 202
timestep: 1.0e-4
duration: 60.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  random:
    region: {x: [0.5, 220], y: [0.5, 13.5], z: [0.5, 19.5]}
    count: 22000
    diameter: 1.0
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 20, side: below}
blocks:
  - {x: [-5, 0], y: [0, 14], z: [0, 20]}   # the closed base
stop_when: {kinetic_energy_per_particle: 1.0e-5}
output:
  every: 50000   # 5 tau
  fields: [velocity, angular_velocity, diameter, flags]
