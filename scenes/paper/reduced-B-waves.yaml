# The velocity waves of the paper's section IV (Figs. 5, 8, 9) in the reduced silo, model B (Hookean, k_n = 2e5, dt = 1e-4 tau).
# The drainage of reduced-B-drain.yaml for 30 tau with a snapshot every 0.05 tau (0.01 tau in the paper) of the
# slab 15 < x < 45 d that holds the test region, so the spectra reach the paper's noise band (1.5-4 /tau).
# Models B, D and E all start from the settled packing of reduced-B-fill.yaml: only the contact law differs
# between the three runs (the paper poured each model; reduction-notes.md, "Waves"). The packing relaxes to the
# new law in the first tau (D: the overlaps shrink tenfold; E: they grow), well before the window (10-30 tau).
# ~15 min on 2 cores. Statistics: reduced-waves-compare.yaml.
scene: reduced-B-waves
seed: 202
timestep: 1.0e-4
duration: 30.0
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
  every: 500   # 0.05 tau
  fields: [diameter, flags]
  region: {x: [15, 45], y: [-1, 15], z: [-1, 21]}
