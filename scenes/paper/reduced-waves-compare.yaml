# granflow compare configuration for the velocity-wave runs (reduced-{B,D,E}-waves.yaml; paper Sec. IV, Figs. 8-9):
# the regions of reduced-B-compare.yaml, window 10-30 tau (400 snapshots 0.05 tau apart), spectra averaged over
# 4 segments of 5 tau (frequency resolution 0.2 /tau: modes at 0.2 and 0.4 /tau in the wave band 0.1-0.5 /tau,
# the noise band 1.5-4 /tau well below the Nyquist frequency 10 /tau), strips of 5 d over the written slab
# 15 < x < 45 d (Fig. 8b). The top surface lies above the written slab, so it is not measured.
window: [10, 30]
bootstrap: {blocks: 10, resamples: 200}
region: {x: [25, 35], z: [5, 15]}
continuing_region: {x: [20, 38], z: [2, 18]}
profile_region: {x: [25, 35]}
density: {range: [0, 14]}
profiles: {bulk: [6, 10]}
background: {strip_range: [15, 45], strip_width: 5, strip_z: [5, 15], segments: 4, wave_band: [0.1, 0.5],
             noise_band: [1.5, 4]}
top_surface: false
fluctuations: {pdf_drops: [1, 4], msd_max_drop: 6, diffusion_from: 2, autocorrelation_max_drop: 2}
