// Frame-to-frame linking of detections into trajectories (Crocker & Grier 1996, J. Colloid Interface Sci.
// 179, 298, section 4, with a motion predictor and optimal assignment).
//
// Each frame's detections are matched to the trajectories alive in the previous frames by minimising the sum
// of link costs -- the squared distance between a trajectory's *predicted* position and the detection, plus
// radius_weight x the squared change of the particle image's radius (below) -- over all one-to-one
// assignments in which no matched pair is farther apart than `search_range` (unmatched trajectories and
// detections cost search_range^2 each, so a link is made only when it is cheaper than leaving both alone).
// Candidate pairs form a bipartite graph; each connected component ("ambiguous group") is solved exactly by
// a min-cost assignment on its sparse edges. There is no group-size limit: a search range larger than the
// particle spacing makes big groups, which cost time, never an abort.
//
// (unlinked_penalty can make leaving things unmatched cheaper; see it.)
// Prediction: a trajectory with at least two points moves with its own last velocity (px/frame); a new one
// with the mean velocity of recently linked trajectories near it (a field on square cells of `flow_cell` px,
// updated every frame); before any link exists, with `initial_velocity`, or, if `estimate_initial_drift`,
// with the most common displacement between the first two frames' detections (a vote over all pairs closer
// than search_range), which finds a mean flow of several px per frame without help.
//
// Second pass: a particle-image-velocimetry estimate of this frame's local displacement field -- per cell of
// flow_cell px, the most common velocity among all candidate pairs of the trajectories within flow_cell of
// the cell's centre (the velocity with most votes within L/2, refined by their mean; >= 5 votes), whatever
// the assignment chose. A trajectory whose prediction differs from its cell's estimate by more than the
// unlinked distance L (below) is re-predicted with it and the frame is assigned again, up to three times. It
// follows flows that change faster than the trajectories' own velocities (above an orifice, sparse frames).
//
// Third pass, neighbour consensus: each trajectory is re-predicted with the median displacement that the
// assignment just made gives its 6 nearest linked neighbours (within flow_cell; at least 4), where that
// differs from its prediction by more than L/2, and the frame is assigned again (up to three times). Where
// the displacement field varies on the scale of a few spacings (a converging flow), this follows it more
// closely than the cell field. On the DEM above an orifice at 0.8 tau per image it links as well as a perfect
// local field of the neighbours' true displacements would more than 4 d above the slit, not in the jet just
// above it, where particles move more than a spacing per image (bench/README.md "Tracking").
//
// Radius term: in a laser sheet a particle's image radius sqrt(r^2 - h^2) changes only as fast as the
// particle moves across the sheet, while a different particle near the predicted position has an unrelated
// radius (measured above an orifice: median |dR| 0.3 px for the same particle, 1.5 px for the nearest other
// one). With comparable in-plane and out-of-plane velocity fluctuations the two terms scale alike with the
// frame interval, so one dimensionless weight serves every frame rate; 4 was best on that benchmark and
// changes nothing measurable in slow flows (where both terms are tiny).
//
// Memory: a trajectory not matched in a frame stays alive, predicted forward, for `memory` frames; frame
// numbers may skip (missing images): the prediction scales with the number of frames elapsed, and a skipped
// frame counts towards the memory.
// Ids are assigned in order of creation, from 0, and never reused.
//
// Motion models (LinkerOptions::motion). Everything above is the `flow` model, the paper's: particles carried
// by a flow whose velocity persists from frame to frame, so a predictor helps. `brownian` is for particles
// that diffuse (colloids in a microscope), whose steps are independent and isotropic Gaussians: a velocity
// predictor only adds the last step's noise to the prediction (the error dr_t - dr_{t-1} has twice the
// variance of dr_t), so there is none, nor field pass, consensus or drift vote; each trajectory is predicted
// at its last position. For isotropic 2-D diffusion a link over g frames has the density
//   p(dr | g) = exp(-|dr|^2 / s_g^2) / (pi s_g^2),   s_g^2 = 4 D g + 4 sigma^2   (px^2)
// (D = diffusion_px2 in px^2 per frame, sigma = localisation_px per axis, which adds 2 sigma^2 per axis to
// every step, independent of g), so the maximum-likelihood assignment minimises the sum over links of
//   -s_1^2 ln(p(dr | g) pi s_1^2) = s_1^2 |dr|^2 / s_g^2 + s_1^2 ln(s_g^2 / s_1^2)   (px^2),
// which for g = 1 is the plain squared displacement (Crocker & Grier 1996, section 4). The search range
// is k s_1 with k = sqrt(ln(1 / 1e-4)) = 3.035: the step length r is Rayleigh distributed,
// P(r > R) = exp(-R^2 / s^2), so a true step is outside the search range with probability 1e-4 (and it
// carries 1 - (1 + k^2) e^{-k^2} = 99.9 % of the mean squared step); a trajectory missed for g - 1 frames is
// searched within k s_g. Leaving a trajectory and a detection unmatched costs as much as a link at the
// search range (2 L^2 = R^2, L = R / sqrt(2), unless unlinked_penalty is set), so every candidate within
// range is worth linking. With diffusion_px2 = 0, s_1 = search_range / k and s_g^2 = g s_1^2.
// Why flow linking biases D low: it links only steps shorter than R_c = min(search_range, sqrt(2) L) from
// the prediction; for Brownian steps without a predictor the mean squared step of the steps kept is
// s^2 (1 - x e^{-x} / (1 - e^{-x})), x = R_c^2 / s^2: 16 % low at x = 3, 7.5 % at x = 4, under 3 % only
// for x > 5.2 (R_c > 2.3 s); the own-velocity predictor halves x. Steps cut start new trajectories, so long
// lags see only trajectories that never made a large step (lower still), and cut steps near a neighbour
// become swaps.
// What brownian leaves: a link across a gap of g frames has g times the variance, so an MSD must be taken at
// the lag in frame numbers (compare/'s Msd uses the frames' times), never in points along a trajectory. And
// where neighbours come within a step of each other (a dilute gas at rms step ~0.3 spacings) a few % of the
// links are swaps, which the most likely assignment -- the smaller sum of squared steps -- biases low: D
// 1.5-3 % low there (tests/unit/test_linker.cpp, LinkerBrownian), < 0.5 % below 0.15 spacings. That is no
// fault of the search or the costs (the search misses 1e-4 of the steps; the bias is the same with memory 0,
// without noise and without missed detections): Brownian steps are independent, so no later frame tells a
// swap from the truth, and any rule that picks the likeliest assignment keeps the smaller sum of squared
// steps whenever the two are close. For point particles (nothing keeps neighbours apart) at the same density
// and steps it is 7-10 % low, with 13 % of the links swapped.
// Sampled assignment (sample_assignment, brownian only): each frame's assignment is drawn from its posterior
// P(M) ~ exp(-E(M) / s_1^2) (E = the sum of the costs above: -s_1^2 ln of the steps' likelihood under M) by
// Metropolis-Hastings from the most likely one, 20 moves per linked trajectory, among the matchings that link
// the same trajectories as the most likely one (which particles were missed is not sampled: only later frames
// could tell a missed particle from a neighbour's, and a frame-by-frame sampler never sees them); draws seeded
// by the frame number (the same input gives the same output). Under the Gaussian step model the sampled
// trajectories are distributed as the true ones given the detections, so MSDs and D are unbiased whatever the
// swap rate: for point particles (an ideal gas) D within 2.5 % at every lag where the likeliest links are 7-11 %
// low. Hard discs whose steps are about their diameter are not that model: they cannot pass through each
// other, which makes swaps rarer than free steps say, and the free posterior reads D 3-8 % high there (phi
// 0.05, steps 0.3 spacings = 1.2 diameters), where the likeliest links are 0.5-3.6 % low.
// Hard-disc exclusion (exclusion_diameter_px = d > 0, with sample_assignment; the tracking configuration's
// default for brownian, d = the particle's image diameter): the posterior of two hard discs i, k is the free
// one times their pair's transition density over the free one, w = p_hd(r0 -> r1) / p_free(r0 -> r1), r0 and
// r1 their relative positions before and after the links (the centre of mass moves freely; the relative
// position r diffuses with twice a particle's D, per-axis variance v = 2 D (g_i + g_k) over gaps g, and is
// reflected at |r| = d). E gains -s_1^2 ln w for every pair of linked trajectories (the pair approximation:
// three-body terms are left out). w > 1 in front of the disc (the pair is
// pushed apart), w << 1 behind it (a swap that would need the discs to pass through each other), w = 1 for
// pairs whose straight relative path keeps d + 2.5 sqrt(v) away. p_hd is computed by Chapman-Kolmogorov at
// the link's midpoint with detailed balance (the exterior's uniform density is stationary):
//   p_hd(r0 -> r1; v) = integral dm p_hd(r0 -> m; v/2) p_hd(r1 -> m; v/2),
// two clouds of 64 walkers from r0 and from r1, each moved for v/2 by 32 Gaussian sub-steps, a sub-step into
// the disc refused (the hard discs' Monte Carlo Brownian dynamics, reflecting in the small-step limit), their
// overlap a Gaussian kernel of 0.3 sqrt(v) rms per axis; the same walkers without the disc give the free
// overlap, and w is the ratio (smoothing and sampling error largely cancel; fixed walkers: w is a
// deterministic function, as Metropolis-Hastings needs). Against simulated pairs (d = 8 px, v = 90 px^2) w is
// within 35 % where the density is not small and small (< 0.2) where it is (tests/unit/test_linker.cpp,
// HardDiscPairWeightAgainstSimulatedPairs); end points closer than d (localisation noise) shrink d to them.
// With it, D of hard discs is within 1.3 % at every lag on the whole grid (area fraction 0.05-0.4, steps
// 0.05-0.3 spacings, clean and with 0.2 px noise and 5 % missed), and within 1 % for tracers of 2 px linked
// with their diameter (LinkerBrownian.ExclusionSampled*). Cost: a pair weight is ~10^4 operations, computed
// once per pair and link combination per frame, only for pairs near contact; where steps are much smaller
// than the spacing no move is possible and the sampler costs little.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "granflow/tracking/Detection.hpp"

namespace granflow::tracking {

enum class Motion { Flow, Brownian };
std::string to_string(Motion m);                               // "flow", "brownian"
std::optional<Motion> motion_from_string(std::string_view s);  // inverse of to_string

// Probability that a Brownian step falls outside the search range derived from diffusion_px2, and the
// search range in units of the rms step s_1: k = sqrt(ln(1 / p)) (Rayleigh tail, Linker.hpp's header).
inline constexpr double kBrownianMissProbability = 1e-4;
double brownian_range_factor();  // sqrt(ln(1 / kBrownianMissProbability)) = 3.035

struct LinkerOptions {
  Motion motion = Motion::Flow;
  double search_range = 10;                      // px, > 0 (brownian with diffusion_px2 > 0: derived)
  int memory = 3;                                // frames, >= 0
  double flow_cell = 40;                         // px, > 0
  std::array<double, 2> initial_velocity{0, 0};  // px/frame (row, col)
  bool estimate_initial_drift = true;
  bool predict = true;  // false: plain nearest-neighbour linking (no predictor)
  // A trajectory or a detection left unmatched costs L^2 with L = unlinked_penalty (px; 0: search_range,
  // Crocker & Grier's rule), at most search_range. With L = search_range and a search range larger than
  // ~0.7 particle spacings (fast flows, where the search must reach far to find the first displacement), a
  // chain of links each shifted by one spacing can cost less than leaving a particle that leaves the image
  // and one that enters unmatched (three shifted links ~ 3 x 400 px^2 < 2 x 625 px^2 at 20 px spacing, R = 25
  // px): set L below half the spacing there. Links longer than sqrt(2) L (after prediction) are then never
  // made; search_range still bounds the initial drift vote.
  double unlinked_penalty = 0;
  // Weight of the squared radius change in a link's cost (px^2 per px^2; 0: positions only). Detections of
  // radius 0 (not estimated) add no radius term.
  double radius_weight = 4;
  bool consensus = true;  // the neighbour-consensus pass (with predict)
  // Brownian motion only (ignored by flow): the diffusion constant D (px^2 per frame, >= 0) and the
  // localisation error sigma (px per axis, >= 0). D > 0 sets search_range = k sqrt(4 D + 4 sigma^2) (k =
  // brownian_range_factor()); D = 0 keeps search_range as given. unlinked_penalty 0 means search_range /
  // sqrt(2) here. radius_weight applies as in flow: set it 0 for Brownian images whose radius is not a
  // particle's signature (brownian_options() does; so does the tracking configuration).
  double diffusion_px2 = 0;
  double localisation_px = 0;
  // Brownian motion only: each frame's assignment drawn from its posterior (Linker.hpp's header, "Sampled
  // assignment") instead of taking the most likely one. true: MSDs and D unbiased (hard discs: with
  // exclusion_diameter_px); false: the most likely trajectories (fewer wrong links, D biased low where
  // neighbours come within a step).
  bool sample_assignment = false;
  // Brownian with sample_assignment: the particles' hard-core diameter d (px, >= 0; 0: point particles, the
  // free posterior). d > 0 puts the pair exclusion into the sampled posterior (header, "Hard-disc exclusion").
  double exclusion_diameter_px = 0;
  // Brownian with diffusion_px2 = 0 only: the search range follows the measured steps (the tracking
  // configuration's default when neither diffusion_px2 nor search_range is given). Over the links of one
  // frame to the next made at the current range R, the mean squared step m is that of a Rayleigh
  // distribution cut at R: m = s^2 (1 - x e^-x / (1 - e^-x)), x = R^2 / s^2 (Linker.hpp's header); s^2 is
  // solved from it (fixed point), and once kAdaptSteps such links are in, R becomes k s (k =
  // brownian_range_factor(): one true step in 10^4 outside), at most twice and at least half the current R
  // per update, never above adapt_max_px; a change under 3 % keeps R, and the sums restart at each change.
  // search_range is the starting R; s_1 = R / k sets the costs and the sampler's temperature as without it.
  bool adapt_search = false;
  double adapt_max_px = 0;  // px, the largest R (0: 8 x the starting search_range)
};
// Links of one frame to the next that an adaptive search range (LinkerOptions::adapt_search) waits for
// before each update.
inline constexpr int kAdaptSteps = 50;

// Hard-disc exclusion (Linker.hpp's header): for two hard discs of diameter d (px) whose relative position
// (px) goes from r0 to r1 over one link, with the relative displacement's free variance v per axis (px^2; 4 D
// g for two particles of D over g frames), the pair's transition density over the free one's, p_hd / p_free
// (>= 0; 1 for d = 0 or pairs far apart). Deterministic (a fixed set of bridges).
double hard_disc_pair_weight(std::array<double, 2> r0, std::array<double, 2> r1, double v, double d);

// Options for Brownian linking: no predictor, radius term off, D in px^2 per frame (> 0), sigma in px.
LinkerOptions brownian_options(double diffusion_px2, double localisation_px = 0, int memory = 3);

struct LinkStats {
  std::int64_t frames = 0;
  std::int64_t detections = 0;
  std::int64_t links = 0;            // detections continued from an existing trajectory
  std::int64_t links_after_gap = 0;  // ... of which across one or more frames without a detection
  std::int64_t new_trajectories = 0;
  std::int64_t groups = 0;         // connected components with more than one candidate edge
  std::int64_t largest_group = 0;  // detections + trajectories in the largest component
  // Sum over links of |dr|^2 / g (px^2; g = frames elapsed): step2_sum / links is the mean squared step per
  // frame, 4 D + 4 sigma^2 for Brownian steps without gaps. A search range below brownian_range_factor() x
  // its square root cuts steps off and biases D low (Linker.hpp's header).
  double step2_sum = 0;
};

class Linker {
 public:
  // Throws InputError("linker", field, value, allowed) for impossible options.
  explicit Linker(LinkerOptions options);

  // Links one frame. frame_number must increase from call to call (gaps allowed). Returns one trajectory id
  // per detection, in the order given.
  std::vector<std::int64_t> push(std::int64_t frame_number, std::span<const Detection> detections);

  ~Linker();
  Linker(Linker&&) noexcept;
  Linker& operator=(Linker&&) noexcept;

  const LinkStats& stats() const;
  const LinkerOptions& options() const;

 private:
  struct State;  // Linker.cpp
  std::unique_ptr<State> state_;
};

}  // namespace granflow::tracking
