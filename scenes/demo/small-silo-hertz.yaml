# The demo's second contact model: the small silo of small-silo.yaml with Hertzian contacts (paper model E:
# F = sqrt(delta/d) (k_n delta n - m_eff gamma_n v_n), tangential likewise with gamma_t = gamma_n), everything
# else identical (same lattice, seed, walls, orifice), so the demo compares Hooke and Hertz side by side.
scene: demo-small-silo-hertz
seed: 11
timestep: 1.0e-4
duration: 6.0
contact: {law: hertz, kn: 2.0e5, gamma_n: 50, mu: 0.3}   # gamma_t = gamma_n (the default for hertz), as model E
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
