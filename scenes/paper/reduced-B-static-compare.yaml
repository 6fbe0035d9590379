# compare configuration for the static packing of the reduced model B: the last snapshot of reduced-B-fill.yaml
# (at rest, before the rough wall is frozen and the orifice opened; with the one before it), for the static layer positions (paper:
# 1.35, 2.18, 3.00, 3.80 d). One snapshot: n(y) and the layer fits, resampled over strips along z; the
# velocity statistics are unavailable (and reported so).
window: [34, 61]   # the last two snapshots (35 tau and the stop at rest, 36.6 tau)
bootstrap: {blocks: 10, resamples: 200}
region: {x: [5, 60], z: [1, 19]}   # the whole packing below its top, away from the base and the z walls:
                                   # a single snapshot of the test region holds too few centres per 0.02 d bin
continuing_region: {x: [20, 38], z: [2, 18]}
profile_region: {x: [25, 35]}
density: {range: [1, 7]}   # beyond the wall-contact layer at y = 0.5 d (in the drainage it is the frozen rough wall); the first four layers
top_surface: false
# Two layers: the settled random packing is layered less than the paper's poured one; n(y) has clear peaks at
# ~1.37 and ~2.2 d beyond the wall-contact layer and none the Gaussian fit can hold further out (measured: asked
# for four, the fit finds two). Asking for two keeps those two fitted instead of falling back to the defaults.
layers: {positions: [1.35, 2.18]}
