// The compare configuration: YAML in, YAML out (CompareConfig::describe), with the paper's values as
// defaults.
#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <sstream>

#include "granflow/compare/Analysis.hpp"
#include "granflow/schema/YamlMap.hpp"

namespace granflow::compare {
namespace {

using schema::YamlMap;

Interval read_interval(YamlMap& m, const char* key, Interval fallback, const char* allowed) {
  if (!m.has(key)) {
    m.get(key);
    return fallback;
  }
  YAML::Node n = m.get(key);
  if (!n.IsSequence() || n.size() != 2) m.fail(m.full(key), n, fmt::format("'{}'", YAML::Dump(n)), allowed);
  Interval iv;
  try {
    iv = {n[0].as<double>(), n[1].as<double>()};
  } catch (const YAML::Exception&) {
    m.fail(m.full(key), n, fmt::format("'{}' is not two numbers", YAML::Dump(n)), allowed);
  }
  if (std::isnan(iv.lo) || std::isnan(iv.hi) || !(iv.lo < iv.hi))
    m.fail(m.full(key), n, fmt::format("[{}, {}]", iv.lo, iv.hi),
           "[lo, hi] with lo < hi (.inf for no bound)");
  return iv;
}

Region read_region(YamlMap& parent, const char* key, const Region& fallback) {
  if (!parent.has(key)) {
    parent.get(key);
    return fallback;
  }
  YamlMap m = parent.child(key);
  Region r;  // a region given replaces the default entirely (unlisted axes unbounded)
  const char* allowed = "[lo, hi] in d, e.g. [80, 100]; .inf / -.inf for an open side";
  r.axis[0] = read_interval(m, "x", {}, allowed);
  r.axis[1] = read_interval(m, "y", {}, allowed);
  r.axis[2] = read_interval(m, "z", {}, allowed);
  m.finish();
  return r;
}

double positive(YamlMap& m, const char* key, double fallback, const char* allowed) {
  const double v = m.optional<double>(key, fallback, allowed);
  if (!(v > 0) || !std::isfinite(v)) m.fail(m.full(key), m.node()[key], fmt::format("{}", v), allowed);
  return v;
}

int positive_int(YamlMap& m, const char* key, int fallback, const char* allowed, int minimum = 1) {
  const int v = m.optional<int>(key, fallback, allowed);
  if (v < minimum) m.fail(m.full(key), m.node()[key], fmt::format("{}", v), allowed);
  return v;
}

std::string choice(YamlMap& m, const char* key, const std::string& fallback,
                   std::initializer_list<const char*> ok) {
  std::string allowed;
  for (const char* o : ok) allowed += (allowed.empty() ? "" : " | ") + std::string(o);
  const std::string v = m.optional<std::string>(key, fallback, allowed.c_str());
  for (const char* o : ok)
    if (v == o) return v;
  m.fail(m.full(key), m.node()[key], fmt::format("'{}'", v), allowed);
}

const char* kind_name(MeanFlowKind k) {
  switch (k) {
    case MeanFlowKind::None:
      return "none";
    case MeanFlowKind::Homogeneous:
      return "homogeneous";
    case MeanFlowKind::Spatial:
      return "spatial";
  }
  return "spatial";
}

std::string num(double v) {
  if (std::isinf(v)) return v > 0 ? ".inf" : "-.inf";
  return fmt::format("{:g}", v);
}
std::string iv(const Interval& i) {
  return fmt::format("[{}, {}]", num(i.lo), num(i.hi));
}
std::string region_yaml(const Region& r) {
  std::string s;
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(r.axis[a].lo) && !std::isfinite(r.axis[a].hi)) continue;
    s += fmt::format("{}{}: {}", s.empty() ? "" : ", ", "xyz"[a], iv(r.axis[a]));
  }
  return "{" + s + "}";
}
std::string list(const std::vector<double>& v) {
  std::string s;
  for (double x : v) s += (s.empty() ? "" : ", ") + num(x);
  return "[" + s + "]";
}

}  // namespace

CompareConfig parse_compare_config(const std::string& yaml_text, const std::string& file) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw InputError(file, fmt::format("line {}", e.mark.line + 1), e.msg,
                     "a YAML mapping (README: granflow compare)");
  }
  CompareConfig c;
  if (!root.IsDefined() || root.IsNull()) return c;
  YamlMap m(root, "", file);
  c.window = read_interval(m, "window", c.window, "[t0, t1] in tau, e.g. [300, 900]");
  if (m.has("bootstrap")) {
    YamlMap b = m.child("bootstrap");
    c.bootstrap.blocks = positive_int(b, "blocks", c.bootstrap.blocks, "an integer >= 2 (time blocks)", 2);
    c.bootstrap.resamples = positive_int(b, "resamples", c.bootstrap.resamples, "an integer >= 2", 2);
    c.bootstrap.seed = b.optional<std::uint64_t>("seed", c.bootstrap.seed, "a non-negative integer");
    b.finish();
  } else {
    m.get("bootstrap");
  }
  c.region = read_region(m, "region", c.region);
  c.continuing = read_region(m, "continuing_region", c.continuing);
  c.profile_region = read_region(m, "profile_region", c.profile_region);
  if (m.has("layers")) {
    YamlMap l = m.child("layers");
    c.fit_layers = l.optional<bool>("fit", c.fit_layers, "true (fit n(y) when the file measures y) or false");
    if (l.has("positions")) {
      c.layers = l.required<std::vector<double>>("positions", "a list of layer centres y_i in d");
      if (c.layers.empty()) l.fail(l.full("positions"), l.node()["positions"], "[]", "at least one layer");
      for (std::size_t i = 0; i < c.layers.size(); ++i)
        if (!std::isfinite(c.layers[i]) || (i > 0 && !(c.layers[i] > c.layers[i - 1])))
          l.fail(l.full("positions"), l.node()["positions"], list(c.layers), "finite, increasing positions");
    } else {
      l.get("positions");
    }
    c.layer_half_width = positive(l, "half_width", c.layer_half_width, "a half width > 0 in d (paper: 0.3)");
    l.finish();
  } else {
    m.get("layers");
  }
  if (m.has("profiles")) {
    YamlMap p = m.child("profiles");
    c.profiles = p.optional<bool>("enabled", c.profiles, "true or false");
    c.profile_bin = positive(p, "bin", c.profile_bin, "a bin width > 0 in d");
    c.profile_z_bin = positive(p, "z_bin", c.profile_z_bin, "a bin width > 0 in d");
    c.normalisation = choice(p, "normalisation", c.normalisation, {"none", "bulk", "max", "value"});
    c.bulk = read_interval(p, "bulk", c.bulk, "[y0, y1] in d, the bulk of the profile");
    c.normalisation_value = p.optional<double>("value", c.normalisation_value, "a velocity in d/tau");
    if (!(c.normalisation_value != 0) || !std::isfinite(c.normalisation_value))
      p.fail(p.full("value"), p.node()["value"], num(c.normalisation_value), "a finite non-zero velocity");
    p.finish();
  } else {
    m.get("profiles");
  }
  if (m.has("density")) {
    YamlMap d = m.child("density");
    c.density_bin =
        positive(d, "bin", c.density_bin, "a bin width > 0 in d (paper: 0.02 flowing, 0.08 static)");
    c.density_range = read_interval(d, "range", c.density_range, "[y0, y1] in d");
    c.weighting = choice(d, "weighting", c.weighting, {"auto", "number", "volume"});
    d.finish();
  } else {
    m.get("density");
  }
  if (m.has("shear")) {
    YamlMap s = m.child("shear");
    c.shear_method = choice(s, "method", c.shear_method, {"auto", "local", "polynomial"});
    c.shear_half_range = positive(s, "half_range", c.shear_half_range, "a half range > 0 in d (paper: 1)");
    c.polynomial_degree = positive_int(s, "degree", c.polynomial_degree, "a degree >= 1 (paper: 8)");
    s.finish();
  } else {
    m.get("shear");
  }
  if (m.has("background")) {
    YamlMap b = m.child("background");
    c.background = b.optional<bool>("enabled", c.background, "true or false");
    c.spectra = b.optional<bool>("spectra", c.spectra, "true or false");
    c.strips = b.optional<bool>("strips", c.strips, "true or false");
    c.strip_width = positive(b, "strip_width", c.strip_width, "a width > 0 in d (paper: 10)");
    c.strip_range = read_interval(b, "strip_range", c.strip_range, "[x0, x1] in d (paper: [0, 100])");
    c.strip_layer = positive_int(b, "strip_layer", c.strip_layer, "a layer number >= 1 (paper: 3)");
    c.strip_z = read_interval(b, "strip_z", c.strip_z, "[z0, z1] in d (paper: [20, 40])");
    c.spectrum_modes = positive_int(b, "modes", c.spectrum_modes, "a number of modes >= 1 (paper: 400)");
    c.spectrum_segments =
        positive_int(b, "segments", c.spectrum_segments, "segments >= 2 for the averaged spectrum", 2);
    c.wave_band = read_interval(b, "wave_band", c.wave_band, "[f0, f1] in 1/tau (paper: [0.1, 0.5])");
    c.noise_band = read_interval(b, "noise_band", c.noise_band, "[f0, f1] in 1/tau (paper: [1.5, 4])");
    b.finish();
  } else {
    m.get("background");
  }
  c.top_surface = m.optional<bool>("top_surface", c.top_surface, "true or false");
  if (m.has("load_region") && m.node()["load_region"].IsScalar()) {
    const std::string v = m.required<std::string>("load_region", "auto, or a region {x: [lo, hi], ...}");
    if (v != "auto")
      m.fail("load_region", m.node()["load_region"], "'" + v + "'", "auto, or a region {x: [lo, hi], ...}");
  } else if (m.has("load_region")) {
    c.load_auto = false;
    c.load_region = read_region(m, "load_region", c.load_region);
  } else {
    m.get("load_region");
  }
  if (m.has("fluctuations")) {
    YamlMap f = m.child("fluctuations");
    c.fluctuations = f.optional<bool>("enabled", c.fluctuations, "true or false");
    const std::string k = choice(f, "mean_flow", kind_name(c.mean_flow), {"none", "homogeneous", "spatial"});
    c.mean_flow = k == "none"          ? MeanFlowKind::None
                  : k == "homogeneous" ? MeanFlowKind::Homogeneous
                                       : MeanFlowKind::Spatial;
    if (f.has("box")) {
      const auto box = f.required<std::vector<double>>("box", "[box_x, box_z] in d (paper: [5, 3])");
      if (box.size() != 2 || !(box[0] > 0) || !(box[1] > 0) || !std::isfinite(box[0]) ||
          !std::isfinite(box[1]))
        f.fail(f.full("box"), f.node()["box"], list(box),
               "[box_x, box_z]: two sizes > 0 in d (paper: [5, 3])");
      c.box_x = box[0];
      c.box_z = box[1];
    } else {
      f.get("box");
    }
    if (f.has("pdf_drops")) {
      c.pdf_drops = f.required<std::vector<double>>("pdf_drops", "a list of mean drops in d, e.g. [1, 8]");
      for (double v : c.pdf_drops)
        if (!(v > 0)) f.fail(f.full("pdf_drops"), f.node()["pdf_drops"], list(c.pdf_drops), "drops > 0 in d");
    } else {
      f.get("pdf_drops");
    }
    c.pdf_bin = positive(f, "pdf_bin", c.pdf_bin, "a bin width > 0 in d");
    c.msd_max_drop = positive(f, "msd_max_drop", c.msd_max_drop, "a drop > 0 in d");
    c.diffusion_from = positive(f, "diffusion_from", c.diffusion_from, "a drop > 0 in d");
    c.velocity_drop = positive(f, "velocity_drop", c.velocity_drop, "a drop > 0 in d (paper: 0.1)");
    c.velocity_frames =
        positive_int(f, "velocity_frames", c.velocity_frames, "frames >= 1, or 0 to use velocity_drop", 0);
    c.autocorrelation_max_drop =
        positive(f, "autocorrelation_max_drop", c.autocorrelation_max_drop, "a drop > 0 in d");
    c.max_gap = positive_int(f, "max_gap", c.max_gap, "frames >= 0", 0);
    c.ensemble_bootstrap = choice(f, "bootstrap", c.ensemble_bootstrap, {"auto", "time", "particle"});
    f.finish();
  } else {
    m.get("fluctuations");
  }
  m.finish();
  return c;
}

std::string CompareConfig::describe() const {
  std::ostringstream o;
  o << "# granflow compare configuration (every key; README 'granflow compare')\n";
  o << "window: " << iv(window) << "  # tau\n";
  o << fmt::format("bootstrap: {{blocks: {}, resamples: {}, seed: {}}}\n", bootstrap.blocks,
                   bootstrap.resamples, bootstrap.seed);
  o << "region: " << region_yaml(region) << "\n";
  o << "continuing_region: " << region_yaml(continuing) << "\n";
  o << "profile_region: " << region_yaml(profile_region) << "\n";
  o << fmt::format("layers: {{fit: {}, positions: {}, half_width: {}}}\n", fit_layers, list(layers),
                   num(layer_half_width));
  o << fmt::format("profiles: {{enabled: {}, bin: {}, z_bin: {}, normalisation: {}, bulk: {}, value: {}}}\n",
                   profiles, num(profile_bin), num(profile_z_bin), normalisation, iv(bulk),
                   num(normalisation_value));
  o << fmt::format("density: {{bin: {}, range: {}, weighting: {}}}\n", num(density_bin), iv(density_range),
                   weighting);
  o << fmt::format("shear: {{method: {}, half_range: {}, degree: {}}}\n", shear_method, num(shear_half_range),
                   polynomial_degree);
  o << fmt::format(
      "background: {{enabled: {}, spectra: {}, strips: {}, strip_width: {}, strip_range: {}, strip_layer: "
      "{}, "
      "strip_z: {}, modes: {}, segments: {}, wave_band: {}, noise_band: {}}}\n",
      background, spectra, strips, num(strip_width), iv(strip_range), strip_layer, iv(strip_z),
      spectrum_modes, spectrum_segments, iv(wave_band), iv(noise_band));
  o << fmt::format("top_surface: {}\n", top_surface);
  o << "load_region: " << (load_auto ? std::string("auto") : region_yaml(load_region)) << "\n";
  o << fmt::format(
      "fluctuations: {{enabled: {}, mean_flow: {}, box: [{}, {}], pdf_drops: {}, pdf_bin: {}, msd_max_drop: "
      "{}, "
      "diffusion_from: {}, velocity_drop: {}, velocity_frames: {}, autocorrelation_max_drop: {}, max_gap: "
      "{}, bootstrap: {}}}\n",
      fluctuations, kind_name(mean_flow), num(box_x), num(box_z), list(pdf_drops), num(pdf_bin),
      num(msd_max_drop), num(diffusion_from), num(velocity_drop), velocity_frames,
      num(autocorrelation_max_drop), max_gap, ensemble_bootstrap);
  return o.str();
}

}  // namespace granflow::compare
