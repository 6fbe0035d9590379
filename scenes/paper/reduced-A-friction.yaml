# Model A (Hookean, mu = 0.2) drains the settled packing of reduced-B-fill.yaml for 25 tau: reduced-B-drain.yaml
# with only the friction changed, so that beside model B's runs it isolates friction (the paper's Fig. 3a: the
# shear zone at the rough wall barely changes with mu, the smooth wall's boundary layer grows with it). The
# paper poured each model; here the packing is B's (reduction-notes.md). ~12 min on 2 cores.
scene: reduced-A-friction
seed: 202
timestep: 1.0e-4
duration: 25.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.2}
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
