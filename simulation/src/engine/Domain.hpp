// The domain decomposition over MPI ranks: a grid of dims[0] x dims[1] x dims[2] boxes, box (a, b, c)
// spanning [cuts[0][a], cuts[0][a+1]) x ..., slabs along x by default. Which rank owns a point, load balance
// (cuts at the quantiles of the particle distribution), migration of particles with their histories to their
// owners at rebuilds, ghost copies of other ranks' particles within reach (exchanged at rebuilds, forwarded
// every step), and the collective agreement on failures and worst cases. Serial (one rank): every call is a
// no-op or the identity. Every member that communicates is collective.
//
// Who talks to whom: every rank knows every box (the cuts are the same everywhere), so each rank computes
// without communication its partners, the ranks whose box comes within the ghost cutoff of its own (a
// symmetric relation: the box-to-box distance). Ghost exchange, ghost forwarding and migration are
// point-to-point messages to the partners only (and, with newton on, the ghost forces sent back): up to 26 on a 3-D grid, 2 on slabs, when every box is at
// least a cutoff wide; a box thinner than the cutoff (or empty, between equal cuts) makes the boxes beyond it
// partners too, so a ghost that reaches past the nearest box is still sent, directly. Migration uses the
// partners of the last ghost exchange: a particle moves less than a skin between rebuilds (half a skin
// before the rebuild, less than half a skin in the step that triggers it, Safeguards.hpp), and the cutoff is
// more than a skin, so its new owner is a partner while the cuts stay. After the cuts move (a rebalance, a
// set-up, a restore) the next migration goes to every rank (MPI_Alltoall of counts and MPI_Alltoallv): rare.
#pragma once

#include <mpi.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "ContactHistory.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

class Domain {
 public:
  static constexpr double kInf = std::numeric_limits<double>::infinity();

  MPI_Comm comm = MPI_COMM_NULL;
  int rank = 0, size = 1;
  std::array<int, 3> dims{1, 1, 1}, coord{0, 0, 0};
  std::array<std::vector<double>, 3> cuts{std::vector<double>{-kInf, kInf}, std::vector<double>{-kInf, kInf},
                                          std::vector<double>{-kInf, kInf}};
  std::size_t rebalances = 0;

  bool parallel() const { return size > 1; }

  // Reads the communicator and the grid (InputError for a grid that does not match the rank count).
  void setup(const DomainConfig& config);
  int owner_of(double x, double y, double z) const;
  void box_of(int r, double lo[3], double hi[3]) const;
  // Cuts at the quantiles of the particle distribution along each decomposed axis (a histogram of 4096 bins
  // between the extreme coordinates, interpolated within the bin): equal counts per slab. On a grid the axes
  // are balanced independently (marginal quantiles). `everyone_has_everything`: every rank holds every
  // particle (set-up), no reduction needed.
  void balance_cuts(const State& s, bool everyone_has_everything);
  // The cuts were set from outside (a checkpoint): the next migration goes to every rank.
  void cuts_changed() { global_migration_ = true; }
  // Rebalances when the largest local count exceeds `threshold` times the mean.
  void maybe_balance(const State& s, double threshold);
  // Sends every local particle outside this rank's box to its owner, with its pair and body histories:
  // to the partners of the last ghost exchange, or to every rank after the cuts moved. Ghosts must have been
  // stripped.
  void migrate(State& s, Histories& h, unsigned hw);
  // Ghosts: every local particle within `cutoff` of another rank's box is sent there (id, position,
  // velocity, spin, radius, inverse mass) and appended after that rank's local particles, in rank order.
  // Sets the partners (the ranks whose box is within `cutoff` of this one) and messages only them.
  void exchange_ghosts(State& s, double cutoff);
  // Every step between rebuilds: the same ghosts get their owners' new positions, velocities and spins.
  void forward_ghosts(State& s);
  // Newton on (DomainConfig::newton): after the force loops, each ghost's force and torque (what this rank's
  // pairs added to its slot) go back to its owner, who adds them to the particle: the reverse of
  // forward_ghosts, to the same partners (6 doubles a ghost). Per particle, the contributions from other
  // ranks come after its own rank's, in partner order, then in the order the particle was sent.
  void reverse_forces(State& s);

  // Every rank learns the first failing rank's message and throws it (RuntimeFailure), so no rank waits in a
  // collective for a rank that has given up. Serial: throws `mine`.
  [[noreturn]] void fail_collectively(const std::string& mine) const;
  // The largest `mine` over the ranks and the message of the rank that has it (the lowest such rank), on
  // every rank. Serial: the arguments.
  std::pair<double, std::string> agree_worst(double mine, const std::string& message) const;
  std::size_t bytes() const;
  // The partners of the last ghost exchange, ascending.
  const std::vector<int>& partners() const { return partners_; }

 private:
  // One message to each partner (empty ones too) with `tag`, `out[k]` to partners_[k]; returns what each
  // partner sent, in the same order. The receiver learns the length from the message (MPI_Probe).
  std::vector<std::vector<double>> exchange_with_partners(const std::vector<std::vector<double>>& out,
                                                          int tag) const;

  bool global_migration_ = true;  // the cuts moved since the last ghost exchange: migrate to every rank
  std::vector<int> partners_;
  // Ghost plan from the last exchange, per partner: local indices sent, ghosts received.
  std::vector<std::vector<std::uint32_t>> send_idx_;
  std::vector<std::size_t> recv_first_, recv_count_;
  std::vector<std::vector<double>> send_buf_, recv_buf_;
  std::vector<MPI_Request> requests_;
};

}  // namespace granflow::simulation::engine
