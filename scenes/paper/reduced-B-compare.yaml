# granflow compare configuration for the reduced model B (reduced-B-drain.yaml): test region 25-35 d above the slit,
# 5 < z < 15 d; window 15-60 tau (the flow is steady after ~10 tau; the run ends at 60).
window: [15, 60]
bootstrap: {blocks: 10, resamples: 200}
region: {x: [25, 35], z: [5, 15]}
continuing_region: {x: [20, 38], z: [2, 18]}
profile_region: {x: [25, 35]}
density: {range: [0, 14]}
profiles: {bulk: [6, 10]}
background: {strip_range: [0, 50], strip_width: 5, strip_z: [5, 15]}
top_surface: true
fluctuations: {pdf_drops: [1, 4], msd_max_drop: 6, diffusion_from: 2, autocorrelation_max_drop: 2}
