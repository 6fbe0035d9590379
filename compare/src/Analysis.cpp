// run_compare: one code path for every input (experiment, simulation, rendered). Each statistic decides for
// itself whether the input can provide it (measured axes, sheet position, frames) and says why not.
#include "granflow/compare/Analysis.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <set>

#include "granflow/compare/Autocorrelation.hpp"
#include "granflow/compare/Background.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Ensemble.hpp"
#include "granflow/compare/Layers.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Msd.hpp"
#include "granflow/compare/Profiles.hpp"
#include "granflow/compare/Spectrum.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::compare {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Stopwatch {
  Clock::time_point t = Clock::now();
  double lap() {
    const auto now = Clock::now();
    const double s = std::chrono::duration<double>(now - t).count();
    t = now;
    return s;
  }
};

schema::StatsTable summary_table(const Dataset& d, const std::string& path, double load_seconds) {
  schema::StatsTable t;
  t.path = path;
  t.description =
      "what the input is: file, source, measured axes, laser sheet, the frames in the analysis window";
  t.text["path"] = d.path;
  t.text["source"] = schema::to_string(d.metadata.source);
  t.text["measured_axes"] = schema::to_string(d.metadata.axes);
  t.text["producer"] = d.metadata.producer;
  if (d.metadata.sheet) {
    t.text["sheet_axis"] = std::string(1, schema::unmeasured_axis(d.metadata.axes));
    t.numbers["sheet_position"] = d.metadata.sheet->position;
    t.numbers["sheet_thickness"] = d.metadata.sheet->thickness;
  }
  t.numbers["frames"] = static_cast<double>(d.frames());
  t.numbers["t0"] = d.time.front();
  t.numbers["t1"] = d.time.back();
  t.numbers["frame_interval"] = d.frame_interval();
  t.numbers["rows"] = static_cast<double>(d.rows());
  t.numbers["particles"] = static_cast<double>(d.particles());
  t.numbers["d_in_metres"] = d.metadata.d_metres;
  t.numbers["tau_in_seconds"] = d.metadata.tau_seconds;
  t.numbers["load_seconds"] = load_seconds;
  return t;
}

bool polydisperse(const Dataset& d) {
  if (d.diameter.empty()) return false;
  const auto [lo, hi] = std::minmax_element(d.diameter.begin(), d.diameter.end());
  return *hi - *lo > 1e-6;
}

ProfileNormalisation normalisation_of(const std::string& s) {
  if (s == "bulk") return ProfileNormalisation::Bulk;
  if (s == "max") return ProfileNormalisation::Max;
  if (s == "value") return ProfileNormalisation::Value;
  return ProfileNormalisation::None;
}

// One row per layer: the headline numbers (data-schemas/stats.md "layers").
struct LayerRow {
  Layer layer;
  Estimate y{kNaN, kNaN}, sigma{kNaN, kNaN}, vx{kNaN, kNaN}, shear{kNaN, kNaN};
  std::array<Estimate, 3> D{Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}};
  std::array<Estimate, 3> D_per_drop{Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}};
  std::array<Estimate, 3> decay{Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}};
  std::array<Estimate, 3> band_ratio{Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}, Estimate{kNaN, kNaN}};
};

schema::StatsTable layers_table(const Dataset& d, const std::vector<LayerRow>& rows, const std::string& path,
                                bool fitted, bool have_shear) {
  schema::StatsTable t;
  t.path = path;
  t.description =
      "headline numbers per layer: position and width (Gaussian fit to n(y)), mean x velocity over the "
      "window, "
      "shear rate, diffusion constants (MSD), autocorrelation decay lengths, wave band ratios of the spectra";
  auto col = [&](const std::string& name, const std::string& unit, auto get) {
    std::vector<double> v, e;
    for (const auto& r : rows) {
      const Estimate x = get(r);
      v.push_back(x.value);
      e.push_back(x.error);
    }
    t.columns.push_back({name, unit, v});
    t.columns.push_back({name + "_err", unit, e});
  };
  std::vector<double> number, centre;
  for (const auto& r : rows) {
    number.push_back(r.layer.number);
    centre.push_back(r.layer.centre);
  }
  t.columns.push_back({"layer", "1", number});
  t.columns.push_back({"centre", "d", centre});
  std::string missing;
  if (d.measured[1] && fitted) {
    col("y", "d", [](const LayerRow& r) { return r.y; });
    col("sigma", "d", [](const LayerRow& r) { return r.sigma; });
  }
  if (d.measured[0]) col("vx", "d/tau", [](const LayerRow& r) { return r.vx; });
  if (have_shear) col("shear_rate", "1/tau", [](const LayerRow& r) { return r.shear; });
  for (int a = 0; a < 3; ++a) {
    if (!d.measured[a]) {
      missing += (missing.empty() ? "" : "; ") + d.unavailable_reason(a);
      continue;
    }
    const std::string ax(1, "xyz"[a]);
    col("D" + ax, "d^2/tau", [a](const LayerRow& r) { return r.D[a]; });
    col("D" + ax + "_per_drop", "d", [a](const LayerRow& r) { return r.D_per_drop[a]; });
    col("decay_" + ax, "d", [a](const LayerRow& r) { return r.decay[a]; });
    col("band_ratio_" + ax, "1", [a](const LayerRow& r) { return r.band_ratio[a]; });
  }
  if (!missing.empty()) t.text["unavailable_axes"] = missing;
  t.numbers["half_width"] = rows.empty() ? 0.3 : rows.front().layer.half_width;
  return t;
}

// The rows the statistics can use: the bounding box of their regions, 1 d wider (a displacement's midpoint
// inside a region may have an end just outside), or everything for the top surface.
Region load_region(const CompareConfig& c, bool simulation) {
  if (!c.load_auto) return c.load_region;
  if (c.top_surface && simulation) return {};
  Region strips = CompareConfig::make_region(c.strip_range, {}, c.strip_z);
  std::vector<const Region*> used;
  if (c.profiles) used.push_back(&c.profile_region);
  used.push_back(&c.region);
  if (c.fluctuations) used.push_back(&c.continuing);
  if (c.strips && c.background) used.push_back(&strips);
  Region box;
  for (int a = 0; a < 3; ++a) {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const Region* r : used) {
      lo = std::min(lo, r->axis[a].lo);
      hi = std::max(hi, r->axis[a].hi);
    }
    box.axis[a] = {lo - 1.0, hi + 1.0};
  }
  return box;
}

}  // namespace

CompareResult run_compare(const std::vector<CompareInput>& inputs, const CompareConfig& config,
                          const CompareLog& log) {
  auto say = [&](const std::string& s) {
    if (log) log(s);
  };
  CompareResult result;
  // One label per file; files given the same label form one input: laser sheets in the xz plane at different
  // layers (the paper's experiment: one image sequence per layer), each contributing the layers its sheet
  // cuts.
  struct Group {
    std::string label;
    std::vector<std::size_t> files;
  };
  std::vector<Group> groups;
  std::vector<std::optional<schema::Metadata>> metas(inputs.size());
  for (std::size_t n = 0; n < inputs.size(); ++n) {
    const auto& in = inputs[n];
    std::string label = in.label;
    if (label.empty()) {
      const auto slash = in.path.find_last_of('/');
      label = in.path.substr(slash == std::string::npos ? 0 : slash + 1);
      if (const auto dot = label.rfind('.'); dot != std::string::npos && dot > 0) label.resize(dot);
    }
    if (label.empty() || label.find('/') != std::string::npos)
      throw InputError(in.path, "--label", "'" + label + "'", "a non-empty label without '/'");
    metas[n] = schema::TrajectoryReader(in.path).metadata();
    auto g = std::find_if(groups.begin(), groups.end(), [&](const Group& x) { return x.label == label; });
    if (g == groups.end()) {
      groups.push_back({label, {n}});
      continue;
    }
    // A second file under a label: allowed for xz laser sheets at distinct positions only.
    const std::string allowed =
        "distinct labels, or one label for several xz laser-sheet files at different sheet positions (one "
        "input measured layer by layer)";
    for (std::size_t m : {g->files.front(), n}) {
      const auto& md = *metas[m];
      if (md.axes != schema::Axes::XZ || !md.sheet)
        throw InputError(inputs[m].path, "--label",
                         fmt::format("'{}' is used for several files and this one measures {}{}", label,
                                     schema::to_string(md.axes), md.sheet ? "" : " without a laser sheet"),
                         allowed);
    }
    for (std::size_t m : g->files) {
      const double a = metas[m]->sheet->position, b = metas[n]->sheet->position;
      if (std::abs(a - b) <= 0.5 * (metas[m]->sheet->thickness + metas[n]->sheet->thickness) + 1e-9)
        throw InputError(in.path, "--label",
                         fmt::format("'{}': its sheet at y = {} d overlaps that of {} (y = {} d)", label, b,
                                     inputs[m].path, a),
                         allowed);
    }
    g->files.push_back(n);
  }

  // Inputs that measure y fit their own layers; the others (laser sheets in the xz plane) use the layers of
  // the first input that fitted them (so "layer i" means the same y_i for all inputs, as the paper placed its
  // sheets at the simulation's layers), else the configured positions. Inputs measuring y go first.
  std::vector<std::size_t> order;
  for (std::size_t n = 0; n < groups.size(); ++n)
    if (metas[groups[n].files.front()]->axes != schema::Axes::XZ) order.push_back(n);
  for (std::size_t n = 0; n < groups.size(); ++n)
    if (metas[groups[n].files.front()]->axes == schema::Axes::XZ) order.push_back(n);
  std::optional<std::vector<Layer>> shared_layers;
  std::string shared_from;
  result.labels.resize(groups.size());
  result.inputs.resize(groups.size());

  for (std::size_t n : order) {
    const Group& group = groups[n];
    const std::string& label = group.label;
    const std::string base = "inputs/" + label;
    Stopwatch watch, total;
    LoadOptions lo;
    lo.t0 = config.window.lo;
    lo.t1 = config.window.hi;
    lo.label = label;
    std::vector<Dataset> datasets;
    std::vector<std::string> paths;
    for (std::size_t m : group.files) {
      lo.keep = load_region(config, metas[m]->source == schema::Source::Simulation);
      datasets.push_back(load_dataset(inputs[m].path, lo));
      paths.push_back(inputs[m].path);
      const Dataset& d = datasets.back();
      say(fmt::format(
          "{}: loaded {}{} frames, {} rows ({}, measures {}) in {:.1f} s", label,
          group.files.size() > 1
              ? fmt::format("{} (sheet at y = {} d): ", inputs[m].path, d.metadata.sheet->position)
              : "",
          d.frames(), d.rows(), schema::to_string(d.metadata.source), d.measured_axes(), watch.lap()));
    }
    result.labels[n] = label;
    result.inputs[n] = fmt::format("{}", fmt::join(paths, "; "));
    const Dataset& data = datasets.front();
    // The file that measures at height y: the input itself, or the sheet of the group that cuts y.
    auto data_at = [&](const Interval& y) -> const Dataset& {
      for (const auto& d : datasets)
        if (d.sheet_within(1, y)) return d;
      return data;
    };
    result.tables.push_back(summary_table(data, base + "/summary", 0));
    if (datasets.size() > 1) {
      auto& t = result.tables.back();
      std::vector<std::string> ys;
      double rows_total = 0;
      for (const auto& d : datasets) {
        ys.push_back(fmt::format("{:g}", d.metadata.sheet->position));
        rows_total += static_cast<double>(d.rows());
      }
      t.text["path"] = result.inputs[n];
      t.text["sheet_positions"] = fmt::format("{}", fmt::join(ys, ", "));
      t.numbers["rows"] = rows_total;
      t.numbers["sheets"] = static_cast<double>(datasets.size());
      t.description +=
          "; a group of laser sheets: path and sheet_positions list them all, the other numbers "
          "are the first sheet's (rows: all sheets')";
    }
    auto step = [&](const std::string& what) {
      say(fmt::format("{}: {} in {:.1f} s", label, what, watch.lap()));
    };

    // Layers: fitted to this input's n(y) when it measures y, otherwise the configured positions.
    std::vector<Layer> layers;
    for (std::size_t i = 0; i < config.layers.size(); ++i)
      layers.push_back({static_cast<int>(i + 1), config.layers[i], config.layer_half_width});
    std::string layer_source = "given (configuration; the paper's flowing layers by default)";
    if (!data.measured[1] && shared_layers) {
      layers = *shared_layers;
      layer_source = "fitted to n(y) of " + shared_from;
    }
    std::vector<LayerRow> rows(layers.size());
    bool fitted = false, have_shear = false;

    if (config.profiles) {
      ProfileOptions po;
      po.region = config.profile_region;
      po.coordinate = 1;
      po.component = 0;
      po.bin = config.profile_bin;
      po.normalisation = normalisation_of(config.normalisation);
      po.bulk = config.bulk;
      po.value = config.normalisation_value;
      result.tables.push_back(
          to_table(velocity_profile(data, po, config.bootstrap), base + "/velocity_profile"));

      DensityOptions dop;
      dop.region = config.region;
      dop.bin = config.density_bin;
      dop.range = config.density_range;
      dop.volume_weighted =
          config.weighting == "volume" || (config.weighting == "auto" && polydisperse(data));
      const DensityProfile density = number_density(data, dop, config.bootstrap);
      result.tables.push_back(to_table(density, base + "/density"));
      if (density.available && config.fit_layers) {
        LayerFitOptions fo;
        fo.count = static_cast<int>(config.layers.size());
        fo.half_width = config.layer_half_width;
        const LayerFit fit = fit_layers(density, fo);
        // The fit itself, resolved or not ("no layer resolved: ..." on a flat n(y)).
        result.tables.push_back(to_table(fit, base + "/layer_fit"));
        const std::string why = fit.available ? fit.note : fit.unavailable_reason;
        if (fit.available && fit.layers.size() == layers.size()) {
          fitted = true;
          layer_source = "fitted to this input's n(y)";
          for (std::size_t i = 0; i < layers.size(); ++i) {
            layers[i] = fit.layers[i].layer;
            rows[i].y = fit.layers[i].centre;
            rows[i].sigma = fit.layers[i].width;
          }
          if (!shared_layers) {
            shared_layers = layers;
            shared_from = label;
          }
        } else if (shared_layers) {  // the same y_i as the inputs before, rather than the configured ones
          layers = *shared_layers;
          layer_source = "fitted to n(y) of " + shared_from + " (this input's own fit failed: " + why + ")";
          say(fmt::format("{}: layer fit found {} of {} layers ({}); using those fitted to {}", label,
                          fit.layers.size(), layers.size(), fit.available ? fit.note : fit.unavailable_reason,
                          shared_from));
        } else {
          say(fmt::format("{}: layer fit found {} of {} layers ({}); using the configured positions", label,
                          fit.layers.size(), layers.size(), why));
          layer_source += "; this input's own fit: " + why;
        }
      }
      if (data.measured[1] && data.measured[0]) {
        ShearOptions so;
        so.method = config.shear_method == "polynomial" ? ShearMethod::Polynomial
                    : config.shear_method == "local"    ? ShearMethod::LocalLinear
                                                        : ShearMethod::Auto;
        so.region = config.profile_region;
        so.half_range = config.shear_half_range;
        so.order = config.polynomial_degree;
        const ShearRates rates = shear_rates(data, layers, so, config.bootstrap);
        for (auto& t : to_tables(rates, base + "/shear")) result.tables.push_back(std::move(t));
        if (rates.available) {
          have_shear = true;
          for (std::size_t i = 0; i < layers.size() && i < rates.layers.size(); ++i)
            rows[i].shear = rates.layers[i].shear_rate;
        }
      }
      step("profiles, density, layers, shear rates");
    }
    for (std::size_t i = 0; i < layers.size(); ++i) rows[i].layer = layers[i];

    if (config.top_surface && data.metadata.source == schema::Source::Simulation && data.measured[0]) {
      SurfaceOptions so;
      so.fit = config.window;
      result.tables.push_back(to_table(top_surface(data, so, config.bootstrap), base + "/top_surface"));
      step("top surface");
    }

    for (std::size_t i = 0; i < layers.size(); ++i) {
      const Layer& layer = layers[i];
      const Dataset& data = data_at(layer.y());  // in a sheet group, the sheet that cuts this layer
      const std::string lb = fmt::format("{}/layer{}", base, layer.number);
      const Region start = config.region.with_layer(layer.centre, layer.half_width);
      if (config.profiles) {
        for (int component : {2, 0}) {
          ProfileOptions po;
          po.region = start;
          po.coordinate = 2;
          po.component = component;
          po.bin = config.profile_z_bin;
          if (data.sheet_within(1, layer.y()))
            result.tables.push_back(to_table(velocity_profile(data, po, config.bootstrap),
                                             lb + (component == 2 ? "/velocity_z" : "/velocity_x")));
        }
      }
      BackgroundOptions bo;
      bo.region = config.region;
      bo.bootstrap = config.bootstrap;
      // Unavailable with a reason (one frame: no velocity; background_velocity says so).
      const BackgroundSeries series = background_velocity(data, layer, bo);
      if (config.background || config.spectra || config.fluctuations)
        result.tables.push_back(to_table(series, lb + "/background"));
      // Tables asked for that the input cannot give: present, unavailable, with the reason.
      auto unavailable = [&](const std::string& name, const std::string& why) {
        schema::StatsTable t;
        t.path = lb + name;
        t.available = false;
        t.unavailable_reason = why;
        result.tables.push_back(std::move(t));
      };
      auto unavailable_fluctuations = [&](const std::string& why) {
        for (double drop : config.pdf_drops) unavailable(fmt::format("/pdf_drop{:g}", drop), why);
        unavailable("/msd", why);
        unavailable("/autocorrelation", why);
      };
      if (!series.available) {
        // A file with fewer than two frames: every time statistic is unavailable, said so table by table
        // (a laser sheet in another layer has nothing here at all).
        if (data.frames() < 2) {
          if (config.spectra) unavailable("/spectrum", series.unavailable_reason);
          if (config.fluctuations) unavailable_fluctuations(series.unavailable_reason);
        }
        continue;
      }
      if (data.measured[0]) rows[i].vx = series.mean[0];

      if (config.spectra) {
        SpectrumOptions so;
        so.modes = config.spectrum_modes;
        so.segments = config.spectrum_segments;
        so.band_lo = config.wave_band.lo;
        so.band_hi = config.wave_band.hi;
        so.noise_lo = config.noise_band.lo;
        so.noise_hi = config.noise_band.hi;
        so.bootstrap = config.bootstrap;
        const Spectrum sp = velocity_spectrum(series, so);
        result.tables.push_back(to_table(sp, lb + "/spectrum"));
        if (sp.available) {
          result.tables.push_back(to_segmented_table(sp, lb + "/spectrum_averaged"));
          for (int a = 0; a < 3; ++a)
            if (data.measured[a]) rows[i].band_ratio[a] = sp.band_ratio[a];
        }
      }

      if (config.fluctuations && data.frames() < 3)
        unavailable_fluctuations(fmt::format(
            "{} has {} frames in the window: trajectory statistics need at least 3", label, data.frames()));
      if (config.fluctuations && data.frames() >= 3) {
        MeanFlowOptions mo;
        mo.kind = config.mean_flow;
        mo.region = config.continuing.with_layer(layer.centre, layer.half_width);
        mo.a1 = 2;
        mo.box0 = config.box_x;
        mo.box1 = config.box_z;
        const MeanFlow flow = estimate_mean_flow(data, mo);
        EnsembleOptions eo;
        eo.start = start;
        eo.continuing = config.continuing.with_layer(layer.centre, layer.half_width);
        eo.max_gap = config.max_gap;
        eo.bootstrap = config.bootstrap;
        if (data.measured[0] && std::isfinite(series.mean[0].value)) eo.mean_velocity = series.mean[0].value;
        // Resampling unit: a pair longer than a quarter of a time block spans blocks that are then not
        // independent (the test of test_compare_diffusion: errors 5x too small); resample particles then.
        const double block_tau =
            (data.time.back() - data.time.front()) / std::max(1, config.bootstrap.blocks);
        const double drop_rate = std::abs(eo.mean_velocity);
        const double longest_lag =
            std::isfinite(drop_rate) && drop_rate > 0
                ? std::max(config.msd_max_drop, config.autocorrelation_max_drop) / drop_rate
                : data.time.back() - data.time.front();
        const bool by_particle = config.ensemble_bootstrap == "particle" ||
                                 (config.ensemble_bootstrap == "auto" && longest_lag > 0.25 * block_tau);
        eo.bootstrap_unit = by_particle ? BootstrapUnit::Particle : BootstrapUnit::StartTime;
        const Ensemble ensemble(data, flow, eo);
        const std::vector<Run> runs = ensemble.runs(data);

        DisplacementPdfOptions pdo;
        pdo.drops = config.pdf_drops;
        for (const auto& pdf : displacement_pdfs(ensemble, runs, pdo))
          result.tables.push_back(to_table(pdf, fmt::format("{}/pdf_drop{:g}", lb, pdf.drop_requested)));

        MsdOptions mso;
        mso.max_drop = config.msd_max_drop;
        mso.fit_from = config.diffusion_from;
        if (ensemble.usable()) {
          MsdSums sums(ensemble, msd_max_lag(ensemble, mso));
          for (const auto& r : runs) sums.add(r);
          const MsdResult msd = msd_result(sums, mso);
          result.tables.push_back(to_table(msd, lb + "/msd"));
          for (const auto& ax : msd.axes) {
            rows[i].D[ax.axis] = ax.diffusion;
            rows[i].D_per_drop[ax.axis] = ax.diffusion_per_drop;
          }
          AutocorrelationOptions ao;
          ao.scale_frames = config.velocity_frames;
          if (ao.scale_frames <= 0) {
            const double per_frame = ensemble.drop_per_frame();
            ao.scale_frames =
                per_frame > 0 ? std::max(1, static_cast<int>(std::lround(config.velocity_drop / per_frame)))
                              : 1;
          }
          ao.max_drop = config.autocorrelation_max_drop;
          AutocorrelationSums acs(ensemble, ao.scale_frames, autocorrelation_max_lag(ensemble, ao));
          for (const auto& r : runs) acs.add(r);
          const AutocorrelationResult acf = autocorrelation_result(acs, ao);
          result.tables.push_back(to_table(acf, lb + "/autocorrelation"));
          for (const auto& ax : acf.axes) rows[i].decay[ax.axis] = ax.length;
        } else {
          for (const char* name : {"/msd", "/autocorrelation"}) {
            schema::StatsTable t;
            t.path = lb + name;
            t.available = false;
            t.unavailable_reason = ensemble.info().unusable;
            result.tables.push_back(std::move(t));
          }
        }
      }
      step(fmt::format("layer {} (y = {:.2f} d)", layer.number, layer.centre));
    }

    if (config.strips && config.background && data.measured[0]) {
      const int li = config.strip_layer - 1;
      const Dataset& sdata = li >= 0 && li < static_cast<int>(layers.size()) ? data_at(layers[li].y()) : data;
      if (li >= 0 && li < static_cast<int>(layers.size()) && sdata.sheet_within(1, layers[li].y())) {
        BackgroundOptions bo;
        bo.region = config.region;
        bo.region.axis[0] = {};
        bo.region.axis[2] = config.strip_z;
        bo.bootstrap = config.bootstrap;
        StripOptions so;
        so.lo = config.strip_range.lo;
        so.hi = config.strip_range.hi;
        so.width = config.strip_width;
        for (auto& t : to_tables(strip_background_velocity(sdata, layers[li], bo, so), base + "/strips"))
          result.tables.push_back(std::move(t));
        step("strips");
      }
    }
    result.tables.push_back(layers_table(data, rows, base + "/layers", fitted, have_shear));
    result.tables.back().text["positions"] = layer_source;
    say(fmt::format("{}: done in {:.1f} s", label, total.lap()));
  }
  return result;
}

}  // namespace granflow::compare
