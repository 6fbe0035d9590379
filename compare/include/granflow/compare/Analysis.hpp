// `granflow compare`: every statistic of paper sections III-V for each input file by one code path, into the
// tables of stats.h5 (data-schemas/stats.md). The configuration (YAML, every key optional) holds the time
// window, regions, layers, bin sizes and options, with the paper's values as defaults; `describe()` writes
// the complete configuration back (stored in stats.h5, and read again it gives the same analysis).
#pragma once

#include <array>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Layer.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Region.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct CompareConfig {
  // Analysis window, tau (paper: steady drainage 300 <= t <= 900 tau).
  Interval window{300, 900};
  BootstrapOptions bootstrap;  // blocks 20, resamples 200

  // The test region (paper: 80d < x < 100d, 20d < z < 40d) and the continuing region R_c of trajectory
  // ensembles (paper V A, simulation: 70d < x < 100d, 15d < z < 45d). R_s = region within each layer.
  Region region = make_region({80, 100}, {}, {20, 40});
  Region continuing = make_region({70, 100}, {}, {15, 45});
  // Fig. 3a's profile spans the whole width: only x is restricted by default.
  Region profile_region = make_region({80, 100}, {}, {});

  // Layers: fitted from n(y) when `fit_layers` and the file measures y; otherwise `layers` (paper's flowing
  // positions by default).
  bool fit_layers = true;
  std::vector<double> layers{1.41, 2.30, 3.18, 4.03};
  double layer_half_width = 0.3;

  // Profiles (Figs. 3, 4, 6).
  double profile_bin = 0.25;           // d, v_x(y)
  double profile_z_bin = 0.5;          // d, v_z(z), v_x(z) in a layer
  std::string normalisation = "none";  // none | bulk | max | value
  Interval bulk{6, 10};                // y range of the bulk velocity (paper III D)
  double normalisation_value = 1;
  double density_bin = 0.02;  // d
  Interval density_range{0, 6};
  std::string weighting = "auto";  // auto (volume when diameters differ) | number | volume
  // Shear rate per layer: local linear regression over y +- 1 d (simulation), or an 8th-order polynomial.
  // auto: local for simulations, polynomial for experiments and renders (paper V A: sparse measured profiles)
  std::string shear_method = "auto";  // auto | local | polynomial
  double shear_half_range = 1.0;
  int polynomial_degree = 8;

  // Background velocities and spectra (Figs. 5, 8, 9).
  double strip_width = 10;
  Interval strip_range{0, 100};
  int strip_layer = 3;
  Interval strip_z{20, 40};
  int spectrum_modes = 400;
  int spectrum_segments = 8;
  // Wave band and noise reference band of the spectra, in 1/tau (paper Fig. 9: modes 10-50 of 10,000 frames
  // at 0.01 tau are periods of 2-10 tau; modes >= 150 are noise alike in x, y and z).
  Interval wave_band{0.1, 0.5};
  Interval noise_band{1.5, 4.0};

  // Fluctuations (Figs. 11-16).
  MeanFlowKind mean_flow = MeanFlowKind::Spatial;  // none | homogeneous | spatial (paper V A)
  double box_x = 5, box_z = 3;                     // d
  std::vector<double> pdf_drops{1, 8};             // d of mean drop
  double pdf_bin = 0.05;                           // d
  double msd_max_drop = 10;                        // d
  double diffusion_from = 2;                       // d: the diffusive part starts here
  // Autocorrelation velocities are displacements over `velocity_drop` of mean drop (paper: 0.1 d, ten frames
  // of 0.01 d), i.e. over round(velocity_drop / (|V| dt)) frames of each input (at least 1), so inputs with
  // different frame rates use the same physical scale; `velocity_frames` > 0 fixes the frame count instead.
  double velocity_drop = 0.1;  // d
  int velocity_frames = 0;
  double autocorrelation_max_drop = 3;  // d
  // Frames a trajectory may miss and continue (the missing samples are in no pair). 3 = the tracker's default
  // linking memory: its ids are kept across such gaps. Cutting runs at every gap instead shortens them and
  // biases long-lag statistics (a tracked sequence with two frames missing: D_x 0.021 instead of 0.033
  // d^2/tau).
  int max_gap = 3;
  // Resampling unit of PDFs, MSD and autocorrelations: "time" (blocks of the pair's start time), "particle"
  // (groups of particles), or "auto": particles when the longest lag exceeds a quarter of a time block (a
  // pair then spans several blocks, which are no longer independent, and time blocks underestimate the
  // error).
  std::string ensemble_bootstrap = "auto";

  // Rows loaded into memory (~65 bytes each): "auto" keeps the bounding box of every region the statistics
  // use, 1 d wider (everything when the top surface is computed: it needs the whole packing); a region given
  // here keeps only its rows (for long runs of many particles: 10^4 snapshots of 147,000 would need ~95 GB).
  bool load_auto = true;
  Region load_region;

  // Which statistics to compute (leave out what a scene does not need); all by default.
  bool profiles = true, background = true, spectra = true, strips = true, top_surface = true;
  bool fluctuations = true;

  static Region make_region(Interval x, Interval y, Interval z) {
    Region r;
    r.axis = {x, y, z};
    return r;
  }
  std::string describe() const;  // YAML, every key
};

// Parses YAML text (from `file`, named in errors); unknown keys, wrong types and impossible values
// (window t0 >= t1, bins <= 0, ...) are InputErrors naming the file, line, key and what is allowed.
CompareConfig parse_compare_config(const std::string& yaml_text, const std::string& file);

struct CompareInput {
  std::string path;
  // Default: the file's stem. Unique, except that several xz laser-sheet files at different sheet positions
  // may share one: they are then one input, each sheet giving the statistics of the layers it cuts.
  std::string label;
};

// Progress and timing lines ("sim: density 0.4 s"), for the CLI's log.
using CompareLog = std::function<void(const std::string&)>;

// Loads each input and computes its tables. Throws InputError for unreadable inputs, a label shared by files
// that are not xz sheets at distinct positions, or
// a window that holds no frame of an input.
struct CompareResult {
  std::vector<std::string> labels;  // one per input (a file, or a group of sheet files), in order
  std::vector<std::string> inputs;  // the input's file, or its group's files joined by "; "
  std::vector<schema::StatsTable> tables;
};
CompareResult run_compare(const std::vector<CompareInput>& inputs, const CompareConfig& config,
                          const CompareLog& log = {});

}  // namespace granflow::compare
