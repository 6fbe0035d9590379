// The contact table: maps a scene's contact keys to the one contact-model instantiation the engine's kernels
// (pairs, walls, blocks), its energies, its history storage and its checkpoint fingerprint use for a run.
//
// Scene keys (scenes/README.md; parsed in Scene.cpp into EngineConfig):
//   contact.law       hooke | hertz      -> EngineConfig::law (NormalLaw)      -> the row
//   contact.mu, .kt   mu > 0 and kt > 0  -> tangential history spring with Coulomb cap (TangentialHistory);
//                     otherwise           -> no tangential force and no history storage (NoTangential)
//   contact.kn, .gamma_n, .gamma_t       -> ContactParameters, read by the sub-models
//   contact.law       hertz_material     -> HertzMindlinMaterialModel (contact/HertzMindlinMaterial.hpp), from
//                                           EngineConfig::material; history when material.mu > 0
//   contact.rolling   {model: sds, k_roll, gamma_roll, mu_roll}, law hertz_material only -> the same law
//                     with RollingSds.hpp (EngineConfig::rolling): 6 doubles of history per contact
//
// HOW TO ADD A LAW (one file plus one row):
//   1. One header in this directory with the law's formula, units and source next to the code, offering the
//      model interface of ContactModel.hpp:
//        static constexpr const char* kKey;   // the scene's contact.law value (also in the fingerprint)
//        static constexpr bool kHistory;      // kHistoryWidth doubles of history per contact
//        static constexpr unsigned kHistoryWidth;  // 3 (the spring), 6 (and a rolling displacement)
//        static constexpr bool kRolling;      // the kernels fill ContactInput::wrel (w_i - w_j) and add
//                                             // ContactOutput::rtor (plus on i, minus on j): RollingSds.hpp
//        static constexpr bool kScale;        // the kernels fill ContactInput::hertz_scale (R_eff / R_ref)
//        static constexpr bool kReff;         // the kernels fill ContactInput::reff (R_eff) and read
//                                             // ContactOutput::arm_shift for pair torques
//        void evaluate(const ContactInput&, double* shear, ContactOutput&) const;
//        void add_energy(double& elastic, double delta, double scale, const double* shear) const;
//                                             // scale: R_eff for a kReff model, else R_eff / R_ref
//      and optionally evaluate_along(del, r, in, shear, out) for plane walls (ContactModel.hpp; del a Vec3
//      with compile-time Zero components, bit for bit the full vector's result: test WallKernel.*).
//      Either compose sub-models (ContactModel<Elastic, Damping, Tangential, Rolling>, adding a sub-model
//      file where a new piece is needed) or write a self-contained struct (a law whose parameters come from
//      other EngineConfig fields, e.g. material constants, holds them as members).
//   2. Its NormalLaw value in Engine.hpp (and its key in Scene.cpp's contact.law parser, with any new keys).
//   3. One row in with_contact_model() below:
//        case NormalLaw::Name: return f(NameModel{/* parameters from c */});
//      (or, for a law that switches its tangential part off with mu = 0 or kt = 0 as the paper's laws do,
//      `return friction ? f(WithHistory{...}) : f(Without{...});`).
//   Kernels, energies, history storage (kHistory) and the checkpoint's fingerprint follow from the row.
#pragma once

#include <string>

#include "granflow/schema/Error.hpp"
#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/Engine.hpp"
#include "granflow/simulation/contact/HertzMindlinMaterial.hpp"

namespace granflow::simulation {

// Calls f(model) with the run's contact model and returns what f returns (the same type for every row).
template <class F>
decltype(auto) with_contact_model(const EngineConfig& c, F&& f) {
  const bool friction = c.contact.mu > 0 && c.contact.kt > 0;
  switch (c.law) {
    // NormalLaw         model (sub-models; parameters from c)
    case NormalLaw::Hooke:
      return friction ? f(PaperContact<HookeNormal, true>{c.contact})
                      : f(PaperContact<HookeNormal, false>{c.contact});
    case NormalLaw::Hertz:
      return friction ? f(PaperContact<HertzNormal, true>{c.contact})
                      : f(PaperContact<HertzNormal, false>{c.contact});
    case NormalLaw::HertzMaterial: {
      HertzMindlinCoefficients k = hertz_mindlin_pair(c.material);
      k.roll = c.rolling;  // contact.rolling (RollingSds.hpp): 3 more doubles of history per contact
      if (c.rolling.on)
        return c.material.mu > 0 ? f(HertzMindlinMaterialModel<true, true>{k})
                                 : f(HertzMindlinMaterialModel<false, true>{k});
      return c.material.mu > 0 ? f(HertzMindlinMaterialModel<true>{k})
                               : f(HertzMindlinMaterialModel<false>{k});
    }
  }
  throw InputError("engine configuration", "contact.law", std::to_string(static_cast<int>(c.law)),
                   "a law of the contact table (contact/ContactTable.hpp)");
}

// Whether the run's contacts carry a history (3 doubles per touching pair and per particle and body, 6 with
// a rolling model).
inline bool contact_has_history(const EngineConfig& c) {
  return with_contact_model(c, [](const auto& m) { return m.kHistory; });
}
// Doubles of history per contact: 0 (none), 3 (the tangential spring), 6 (spring and rolling displacement).
inline unsigned contact_history_width(const EngineConfig& c) {
  return with_contact_model(c, [](const auto& m) { return m.kHistory ? m.kHistoryWidth : 0u; });
}
// The scene key of the run's law (contact.law), as the checkpoint fingerprint names it.
inline std::string contact_law_key(const EngineConfig& c) {
  return with_contact_model(c, [](const auto& m) { return std::string(m.kKey); });
}

}  // namespace granflow::simulation
