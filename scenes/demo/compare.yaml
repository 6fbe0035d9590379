# granflow compare configuration for the demo silo (scenes/demo/small-silo.yaml, 20 d x 8 d x 20 d, 6 tau) and
# its laser sheet at y = 4 d (scripts/demo.sh): the paper's statistics with regions scaled to this small silo.
# Every key is optional; the paper's values are the defaults (README "granflow compare").
window: [3, 6]                                  # tau: after the start-up of the drainage
bootstrap: {blocks: 6, resamples: 200}
region: {x: [6, 16], z: [3, 17]}                # test region (paper: 80 < x < 100, 20 < z < 40)
continuing_region: {x: [3, 18], z: [1, 19]}     # R_c (paper: 70 < x < 100, 15 < z < 45)
profile_region: {x: [6, 16]}
density: {range: [0, 8]}
profiles: {bulk: [3, 6]}
background: {strip_range: [0, 20], strip_width: 4, strip_z: [3, 17]}
fluctuations: {pdf_drops: [0.2, 0.5], msd_max_drop: 1, diffusion_from: 0.3, autocorrelation_max_drop: 0.5,
               velocity_frames: 2}
