#!/usr/bin/env bash
# trackpy on bench_tracking_brownian's movies, its diffusion constants by the estimator granflow's rows use,
# printed next to granflow's (bench only; nothing in the build or the tests uses it).
#
#   bench/trackpy_brownian.sh MOVIES_DIR [TRACKPY_SRC]
#
# MOVIES_DIR: what `bench_tracking_brownian --write MOVIES_DIR` wrote (one folder per movie,
# GEN_phiX_stepX_snrX, each with frame_00000.png ..., truth.csv: frame,id,row,col,radius_px,x,y, and
# granflow.tsv: granflow's D / D_truth at lags 1, 2, 5, 10 on that movie).
# TRACKPY_SRC: a trackpy source tree (e.g. `git clone https://github.com/soft-matter/trackpy`), put on
# PYTHONPATH; without it an installed trackpy is used. Needs Debian's python3-numpy, python3-scipy,
# python3-pandas and python3-pil (installed with apt-get when missing and run as root); trackpy's one other
# dependency, looseversion, is shimmed with distutils' LooseVersion when absent.
#
# trackpy settings (its documented usage for bright spots; nothing tuned per movie): locate with diameter 13
# (odd, >= the largest particle image, 12.1 px), invert=True for the render's dark discs, separation 10 px
# (trackpy's default, diameter + 1 = 14 px, is more than the hard cores' closest centre distances of ~10.4
# px at phi 0.3 and would drop one of each close pair), minmass = half the median mass of the particles
# among the first frame's features found with minmass 0, the particles being the upper class of Otsu's split
# of log mass (trackpy's walkthrough reads a threshold between noise features and particles off the mass
# histogram by eye; half the median of all features, trackpy_independent.sh's rule for a packing, keeps ~5
# noise features per particle on these dilute movies, and the split itself, on a dense clean movie with no
# noise features, cuts the particles in two); link with search_range
# 3 x the movie's rms 2-D step s (the expected displacement: a 2-D Gaussian step exceeds 3 s with
# probability exp(-9) = 1.2e-4), at least 2 px (localisation noise at slow steps), and memory 3.
#
# Estimator (tests/support/BrownianTracking.hpp, the same for trackpy's tracks and the truth's, so the ratio
# shares the finite sample's noise): MSD(m) over every pair of one trajectory's positions m frames apart whose
# first position lies at least 2 diameters (22 px) inside the image; C = <dr_n . dr_{n+1}> over consecutive
# one-frame steps from such a position; D(m) = (MSD(m) + 2 C) / (4 m) (Vestergaard, Blainey & Flyvbjerg 2014:
# the localisation noise subtracted by the steps' covariance). The truth: the exact positions inside the
# image, by particle id.
set -euo pipefail
dir=${1:?usage: trackpy_brownian.sh MOVIES_DIR [TRACKPY_SRC]}
src=${2:-}
source "$(dirname "${BASH_SOURCE[0]}")/trackpy_env.sh" trackpy_brownian.sh "$src"  # sets py, PYTHONPATH

"$py" - "$dir" <<'EOF'
import glob, os, sys, time, warnings
import numpy as np, pandas as pd
from PIL import Image
warnings.filterwarnings("ignore")
import trackpy as tp
tp.quiet()

root = sys.argv[1]
DIAMETER, SEPARATION, MEMORY, LAGS, MAX_LAG, MARGIN = 13, 10, 3, (1, 2, 5, 10), 10, 2 * 11.0

def min_mass(mass):
    """Half the median mass of the particles among the first frame's features (trackpy's walkthrough reads a
    threshold between the noise features and the particles off the mass histogram by eye): the particles are
    the upper class of Otsu's split of log mass (the split of largest between-class variance)."""
    x = np.sort(np.log(mass[mass > 0]))
    if len(x) < 2:
        return 0.0
    n = np.arange(1, len(x))
    w0, w1 = n / len(x), 1 - n / len(x)
    c = np.cumsum(x)[:-1]
    m0, m1 = c / n, (x.sum() - c) / (len(x) - n)
    k = int(np.argmax(w0 * w1 * (m0 - m1) ** 2))
    return 0.5 * float(np.exp(np.median(x[k + 1:])))

def d_per_lag(tracks, rows, cols):
    """D(m) = (MSD(m) + 2 C) / (4 m) at LAGS; tracks: DataFrame id, frame, row, col."""
    t = tracks[["id", "frame", "row", "col"]]
    inside = np.minimum.reduce([t.row, t.col, rows - 1 - t.row, cols - 1 - t.col]) >= MARGIN
    first = t[np.asarray(inside)]
    msd = {}
    for m in range(1, MAX_LAG + 1):
        later = t.assign(frame=t.frame - m)
        p = first.merge(later, on=["id", "frame"], suffixes=("", "_b"))
        msd[m] = float(np.mean((p.row_b - p.row) ** 2 + (p.col_b - p.col) ** 2))
    a = first.merge(t.assign(frame=t.frame - 1), on=["id", "frame"], suffixes=("", "_1"))
    b = a.merge(t.assign(frame=t.frame - 2), on=["id", "frame"], suffixes=("", "_2"))
    cov = float(np.mean((b.row_1 - b.row) * (b.row_2 - b.row_1) + (b.col_1 - b.col) * (b.col_2 - b.col_1)))
    return [(msd[m] + 2 * cov) / (4 * m) for m in LAGS]

print("| movie | visible / frame | trackpy: detections / frame | trackpy: lag 1 | lag 2 | lag 5 | lag 10 | worst | "
      "granflow: detections / frame | granflow: lag 1 | lag 2 | lag 5 | lag 10 | worst | trackpy ms / frame (locate + link) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for movie in sorted(glob.glob(os.path.join(root, "*"))):
    files = sorted(glob.glob(os.path.join(movie, "frame_*.png")))
    if not files or not os.path.exists(os.path.join(movie, "truth.csv")):
        continue
    name = os.path.basename(movie)
    step = float(name.split("_step")[1].split("_")[0])
    invert = name.startswith("render")
    truth = pd.read_csv(os.path.join(movie, "truth.csv"))
    gf = pd.read_csv(os.path.join(movie, "granflow.tsv"), sep="\t").iloc[0]
    frames = [np.asarray(Image.open(f)) for f in files]
    rows, cols = frames[0].shape
    probe = tp.locate(frames[0], DIAMETER, invert=invert, minmass=0, separation=SEPARATION)
    minmass = min_mass(probe["mass"].to_numpy())
    t0 = time.perf_counter()
    feats = pd.concat([tp.locate(f, DIAMETER, invert=invert, minmass=minmass, separation=SEPARATION).assign(frame=k)
                       for k, f in enumerate(frames)], ignore_index=True)
    linked = tp.link(feats, max(2.0, 3 * step), memory=MEMORY)
    ms = 1e3 * (time.perf_counter() - t0) / len(frames)
    tracked = pd.DataFrame({"id": linked.particle, "frame": linked.frame, "row": linked.y, "col": linked.x})
    seen = truth[(truth.row >= -0.5) & (truth.col >= -0.5) & (truth.row <= rows - 0.5) & (truth.col <= cols - 0.5)]
    d_tp = d_per_lag(tracked, rows, cols)
    d_true = d_per_lag(seen, rows, cols)
    r_tp = [a / b for a, b in zip(d_tp, d_true)]
    # The truth's D here and in granflow's run (granflow.tsv) are one statistic of the same positions.
    off = max(abs(a / gf[f"truth{m}"] - 1) for a, m in zip(d_true, LAGS))
    if off > 1e-6:
        print(f"trackpy_brownian.sh: {name}: the truth's D differs from granflow's by {off:.2e}", file=sys.stderr)
    r_gf = [gf[f"lag{m}"] for m in LAGS]
    worst = lambda r: max(abs(x - 1) for x in r)
    print(f"| {name} | {len(seen) / len(frames):.1f} | {len(feats) / len(frames):.1f} | "
          + " | ".join(f"{x:.4f}" for x in r_tp) + f" | {worst(r_tp):.4f} | {gf.detections:.1f} | "
          + " | ".join(f"{x:.4f}" for x in r_gf) + f" | {worst(r_gf):.4f} | {ms:.1f} |", flush=True)
EOF
