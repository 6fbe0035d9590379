// One force evaluation of the whole system (Forces.hpp): the contact law's instantiation of the kernels.
#include "Forces.hpp"

#include "ForceKernels.hpp"

namespace granflow::simulation::engine {

namespace {

// The paper's law (ContactLaw.hpp) in the kernels' model interface (ForceKernels.hpp).
template <class Normal, bool kFriction>
struct LawModel {
  static constexpr bool kHistory = kFriction;
  static constexpr bool kScale = Normal::kHertz;
  ContactParameters p;
  void evaluate(const ContactInput& in, double* shear, ContactOutput& out) const {
    evaluate_contact<Normal, kFriction>(p, in, shear, out);
  }
};

template <class Model>
std::size_t all_forces(const Model& model, const EngineConfig& c, State& s, NeighborList& list,
                       BodyHistories& bodies, bool update_history) {
  const ParticleView v = view(s);
  clear_forces(v);
  std::size_t touching2 = pair_forces(model, v, list.view(), c.dt, update_history);
  for (std::size_t w = 0; w < c.walls.size(); ++w)
    touching2 += wall_forces(model, v, c.walls[w], Model::kHistory ? bodies.wall_shear[w].data() : nullptr,
                             c.dt, update_history);
  for (std::size_t b = 0; b < c.blocks.size(); ++b)
    touching2 += block_forces(model, v, c.blocks[b], Model::kHistory ? bodies.block_shear[b].data() : nullptr,
                              c.dt, update_history);
  gravity_forces(v, c.gravity);
  return touching2;
}

}  // namespace

std::size_t compute_forces(const EngineConfig& c, State& s, NeighborList& list, BodyHistories& bodies,
                           bool update_history) {
  const bool friction = c.contact.mu > 0 && c.contact.kt > 0;
  if (c.law == NormalLaw::Hooke) {
    return friction ? all_forces(LawModel<HookeNormal, true>{c.contact}, c, s, list, bodies, update_history)
                    : all_forces(LawModel<HookeNormal, false>{c.contact}, c, s, list, bodies, update_history);
  }
  return friction ? all_forces(LawModel<HertzNormal, true>{c.contact}, c, s, list, bodies, update_history)
                  : all_forces(LawModel<HertzNormal, false>{c.contact}, c, s, list, bodies, update_history);
}

}  // namespace granflow::simulation::engine
