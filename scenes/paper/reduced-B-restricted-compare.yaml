# granflow compare configuration for the reduced model B with restricted outflow (reduced-B-restricted.yaml): the
# regions of reduced-B-compare.yaml; the window starts once the restricted flow is steady and the drops are
# shorter, as the flow is several times slower than the unrestricted one.
window: [20, 80]
bootstrap: {blocks: 10, resamples: 200}
region: {x: [25, 35], z: [5, 15]}
continuing_region: {x: [20, 38], z: [2, 18]}
profile_region: {x: [25, 35]}
density: {range: [0, 14]}
profiles: {bulk: [6, 10]}
background: {strip_range: [0, 50], strip_width: 5, strip_z: [5, 15]}
top_surface: true
fluctuations: {pdf_drops: [0.5, 2], msd_max_drop: 3, diffusion_from: 1, autocorrelation_max_drop: 1}
