# A small draining slit silo (560 spheres, 1.6 tau, ~1 s to simulate) for bench/track_io.sh: images of it
# measure what decoding and writing add to the tracking of each frame.
scene: track-io-bench
seed: 3
timestep: 1.0e-4
duration: 1.6
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 16], y: [0, 5], z: [0, 11]}
    spacing: 1.1
    jitter: 0.03
    diameter: {uniform: [0.95, 1.0]}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 5, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 11, side: below}
orifice: {x: [-3, 0], y: [0, 5], z: [0, 11], slit_center: 5.5, slit_width: 4}
removal: {below_x: -6}
output: {every: 100, fields: [diameter]}
