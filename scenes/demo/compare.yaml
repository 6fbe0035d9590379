# granflow compare configuration for the demo silo (scenes/demo/small-silo.yaml, 20 d x 8 d x 20 d, 6 tau) and
# its laser sheet at y = 4 d (scripts/demo.sh): the paper's statistics with regions scaled to this small silo.
# Every key is optional; the paper's values are the defaults (README "granflow compare").
window: [3, 5]                                  # tau: after the start-up, while the top stays above 12 d
bootstrap: {blocks: 5, resamples: 200}
region: {x: [3, 10], z: [3, 17]}                # test region (paper: 80 < x < 100, 20 < z < 40)
continuing_region: {x: [1, 12], z: [1, 19]}     # R_c (paper: 70 < x < 100, 15 < z < 45)
profile_region: {x: [3, 10]}
# Layers fitted to n(y) of the simulation; if the fit fails (few snapshots), the lattice's planes (spacing 1.08 d).
layers: {fit: true, positions: [1.62, 2.70, 3.78, 4.86]}
density: {range: [0, 8]}
profiles: {bulk: [3, 6]}
background: {strip_range: [0, 20], strip_width: 4, strip_z: [3, 17]}
fluctuations: {pdf_drops: [0.2, 0.5], msd_max_drop: 1.5, diffusion_from: 0.4, autocorrelation_max_drop: 0.8,
               velocity_drop: 0.1}
