#!/usr/bin/env bash
# trackpy on the independent generator's images, scored against their truth the way TruthScore scores
# granflow (bench only; nothing in the build or the tests uses it).
#
#   bench/trackpy_independent.sh IMAGES_DIR [TRACKPY_SRC]
#
# IMAGES_DIR: what `bench_tracking_independent --write IMAGES_DIR` wrote (one folder per noise level and
# drift, each with frame_00000.png ... and truth.csv: frame,id,row,col,radius_px,x,y).
# TRACKPY_SRC: a trackpy source tree (e.g. `git clone https://github.com/soft-matter/trackpy`), put on
# PYTHONPATH; without it an installed trackpy is used. Needs Debian's python3-numpy, python3-scipy,
# python3-pandas and python3-pil (installed with apt-get when missing and run as root); trackpy's one other
# dependency, looseversion, is shimmed with distutils' LooseVersion when absent.
#
# trackpy settings (its documented usage for features this size; nothing tuned per image): locate with
# diameter 21 (odd, >= the 20 px particles), invert=True (dark on bright), separation SEPARATION px (default
# 15: trackpy's own default, diameter + 1 = 22 px, is more than the packing's centre distances of 18.5-22 px
# and drops ~43 % of the particles; SEPARATION=22 shows that), minmass = half the median mass of the first
# frame's features found with minmass 0 (the histogram recipe of trackpy's walkthrough); link with
# search_range 10 px (0.5 d, granflow's default) and memory 3. Scoring (TruthScore.hpp): per frame, detections
# matched one to one to the nearest truth within 5 px (0.25 d), nearest pairs first; position errors and
# recall over well-cut truth (radius >= 8 px, disc inside the image); precision over all detections; a link
# is a trajectory id in consecutive frames, correct only when both ends match the same truth particle.
set -euo pipefail
dir=${1:?usage: trackpy_independent.sh IMAGES_DIR [TRACKPY_SRC]}
src=${2:-}
source "$(dirname "${BASH_SOURCE[0]}")/trackpy_env.sh" trackpy_independent.sh "$src"  # sets py, PYTHONPATH

"$py" - "$dir" "${SEPARATION:-15}" <<'EOF'
import glob, os, sys, time, warnings
import numpy as np, pandas as pd
from PIL import Image
from scipy.spatial import cKDTree
warnings.filterwarnings("ignore")
import trackpy as tp
tp.quiet()

root, separation = sys.argv[1], float(sys.argv[2])
MATCH, MIN_R = 5.0, 8.0

def match(det, tru):
    """One-to-one, nearest pairs first, within MATCH px: det index -> truth index (or -1)."""
    out = -np.ones(len(det), int)
    if len(det) == 0 or len(tru) == 0:
        return out
    tree = cKDTree(tru)
    pairs = []
    for k, near in enumerate(tree.query_ball_point(det, MATCH)):
        for t in near:
            pairs.append((np.sum((det[k] - tru[t]) ** 2), k, t))
    pairs.sort()
    used = set()
    for _, k, t in pairs:
        if out[k] < 0 and t not in used:
            out[k] = t
            used.add(t)
    return out

print("| sequence | frames | RMS px (row, col) | p99 px | recall | precision | false det. / frame | links correct | ms / frame (locate) |")
print("|---|---|---|---|---|---|---|---|---|")
for seq in sorted(glob.glob(os.path.join(root, "*"))):
    files = sorted(glob.glob(os.path.join(seq, "frame_*.png")))
    if not files or not os.path.exists(os.path.join(seq, "truth.csv")):
        continue
    truth = pd.read_csv(os.path.join(seq, "truth.csv"))
    frames = [np.asarray(Image.open(f)) for f in files]
    rows, cols = frames[0].shape
    probe = tp.locate(frames[0], 21, invert=True, minmass=0, separation=separation)
    minmass = 0.5 * float(np.median(probe["mass"])) if len(probe) else 0.0
    t0 = time.perf_counter()
    feats = [tp.locate(f, 21, invert=True, minmass=minmass, separation=separation).assign(frame=k) for k, f in enumerate(frames)]
    ms = 1e3 * (time.perf_counter() - t0) / len(frames)
    feats = pd.concat(feats, ignore_index=True)
    linked = tp.link(feats, 10, memory=3)
    err, n_det, n_true, well, found = [], 0, 0, 0, 0
    links = correct = 0
    prev = {}  # particle id -> truth id (or None)
    for k in range(len(frames)):
        t = truth[truth.frame == k]
        f = linked[linked.frame == k]
        det = f[["y", "x"]].to_numpy()
        tru = t[["row", "col"]].to_numpy()
        m = match(det, tru)
        n_det += len(det)
        n_true += int(np.sum(m >= 0))
        r = t.radius_px.to_numpy()
        inside = (t.row - r >= -0.5) & (t.row + r <= rows - 0.5) & (t.col - r >= -0.5) & (t.col + r <= cols - 0.5)
        ok = (r >= MIN_R) & inside.to_numpy()
        truth_det = -np.ones(len(tru), int)
        truth_det[m[m >= 0]] = np.nonzero(m >= 0)[0]
        for i in np.nonzero(ok)[0]:
            well += 1
            if truth_det[i] >= 0:
                found += 1
                err.append(det[truth_det[i]] - tru[i])
        cur = {}
        for j, pid in enumerate(f.particle.to_numpy()):
            cur[pid] = int(t.id.iloc[m[j]]) if m[j] >= 0 else None
        for pid, tid in cur.items():
            if pid in prev:
                links += 1
                correct += tid is not None and prev[pid] == tid
        prev = cur
    e = np.array(err)
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    p99 = np.percentile(np.hypot(e[:, 0], e[:, 1]), 99)
    print(f"| trackpy (separation {separation:g}) {os.path.basename(seq)} | {len(frames)} | {np.hypot(*rms):.4f} ({rms[0]:.4f}, {rms[1]:.4f}) | "
          f"{p99:.3f} | {found / well:.4f} | {n_true / n_det:.4f} | {(n_det - n_true) / len(frames):.2f} | "
          f"{correct / max(links, 1):.4f} | {ms:.1f} |", flush=True)
EOF
