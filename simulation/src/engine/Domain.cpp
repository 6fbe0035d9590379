// The domain decomposition over MPI ranks (Domain.hpp): ownership, balance, migration, ghosts, agreement.
#include "Domain.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstdio>
#include <utility>

#include "granflow/schema/Error.hpp"

namespace granflow::simulation::engine {

namespace {
// Message tags: one per kind of point-to-point exchange.
constexpr int kTagForward = 17, kTagMigrate = 21, kTagGhosts = 22, kTagReverse = 23;
constexpr std::size_t kReverse = 6;  // doubles a ghost sends back: force and torque
}  // namespace

void Domain::setup(const DomainConfig& config) {
  comm = config.comm;
  if (comm == MPI_COMM_NULL) return;
  MPI_Comm_rank(comm, &rank);
  MPI_Comm_size(comm, &size);
  auto require = [](bool ok, double value, const char* allowed) {
    if (!ok) throw InputError("engine configuration", "domain.grid", fmt::format("{}", value), allowed);
  };
  auto g = config.grid;
  int fixed = 1, zeros = 0;
  for (int v : g) {
    if (v < 0) require(false, v, ">= 0 ranks per axis (0: the rest)");
    if (v > 0) fixed *= v;
    zeros += v == 0;
  }
  if (zeros > 0) {
    if (size % fixed != 0)
      require(false, fixed, "a product of fixed entries that divides the number of ranks");
    bool first = true;
    for (int& v : g)
      if (v == 0) v = first ? size / fixed : 1, first = false;
  }
  if (g[0] * g[1] * g[2] != size)
    throw InputError("engine configuration", "domain.grid", fmt::format("{} x {} x {}", g[0], g[1], g[2]),
                     fmt::format("a grid of {} ranks (the number of MPI ranks)", size));
  dims = g;
  coord = {rank / (dims[1] * dims[2]), (rank / dims[2]) % dims[1], rank % dims[2]};
  for (int a = 0; a < 3; ++a) {
    cuts[static_cast<std::size_t>(a)].assign(static_cast<std::size_t>(dims[static_cast<std::size_t>(a)]) + 1,
                                             0);
    cuts[static_cast<std::size_t>(a)].front() = -kInf, cuts[static_cast<std::size_t>(a)].back() = kInf;
  }
  global_migration_ = true;
}

int Domain::owner_of(double x, double y, double z) const {
  const double v[3] = {x, y, z};
  int cc[3];
  for (int a = 0; a < 3; ++a) {
    const auto& cu = cuts[static_cast<std::size_t>(a)];
    // Number of interior cuts <= v: box index along the axis.
    cc[a] = static_cast<int>(std::upper_bound(cu.begin() + 1, cu.end() - 1, v[a]) - (cu.begin() + 1));
  }
  return (cc[0] * dims[1] + cc[1]) * dims[2] + cc[2];
}

void Domain::box_of(int r, double lo[3], double hi[3]) const {
  const int cc[3] = {r / (dims[1] * dims[2]), (r / dims[2]) % dims[1], r % dims[2]};
  for (int a = 0; a < 3; ++a) {
    lo[a] = cuts[static_cast<std::size_t>(a)][static_cast<std::size_t>(cc[a])];
    hi[a] = cuts[static_cast<std::size_t>(a)][static_cast<std::size_t>(cc[a]) + 1];
  }
}

void Domain::balance_cuts(const State& s, bool everyone_has_everything) {
  constexpr int kBins = 4096;
  const Particles& p = s.p;
  const std::size_t nlocal = s.nlocal;
  global_migration_ = true;
  for (int a = 0; a < 3; ++a) {
    const auto A = static_cast<std::size_t>(a);
    const int D = dims[A];
    if (D == 1) continue;
    const std::vector<double>& v = a == 0 ? p.x : a == 1 ? p.y : p.z;
    double mm[2] = {kInf, -kInf};
    for (std::size_t i = 0; i < nlocal; ++i) mm[0] = std::min(mm[0], v[i]), mm[1] = std::max(mm[1], v[i]);
    double neg[2] = {-mm[0], mm[1]};
    if (!everyone_has_everything) MPI_Allreduce(MPI_IN_PLACE, neg, 2, MPI_DOUBLE, MPI_MAX, comm);
    const double lo = -neg[0], hi = neg[1];
    std::vector<double> hist(kBins, 0.0);
    const double width = hi > lo ? (hi - lo) / kBins : 1.0;
    for (std::size_t i = 0; i < nlocal; ++i)
      hist[static_cast<std::size_t>(std::clamp(static_cast<int>((v[i] - lo) / width), 0, kBins - 1))] += 1;
    if (!everyone_has_everything) MPI_Allreduce(MPI_IN_PLACE, hist.data(), kBins, MPI_DOUBLE, MPI_SUM, comm);
    double total = 0;
    for (double h : hist) total += h;
    auto& cu = cuts[A];
    if (total == 0) {  // nothing to balance: keep the cuts where they are
      continue;
    }
    double cum = 0;
    int b = 0;
    for (int k = 1; k < D; ++k) {
      const double target = total * k / D;
      while (b < kBins - 1 && cum + hist[static_cast<std::size_t>(b)] < target)
        cum += hist[static_cast<std::size_t>(b++)];
      const double in_bin = hist[static_cast<std::size_t>(b)];
      const double frac = in_bin > 0 ? std::clamp((target - cum) / in_bin, 0.0, 1.0) : 0.0;
      cu[static_cast<std::size_t>(k)] = lo + (b + frac) * width;
    }
    for (int k = 2; k < D; ++k)  // monotone (equal cuts make an empty box, which is allowed)
      cu[static_cast<std::size_t>(k)] =
          std::max(cu[static_cast<std::size_t>(k)], cu[static_cast<std::size_t>(k) - 1]);
  }
}

void Domain::maybe_balance(const State& s, double threshold) {
  double load[2] = {static_cast<double>(s.nlocal), static_cast<double>(s.nlocal)};  // max, sum
  MPI_Allreduce(MPI_IN_PLACE, &load[0], 1, MPI_DOUBLE, MPI_MAX, comm);
  MPI_Allreduce(MPI_IN_PLACE, &load[1], 1, MPI_DOUBLE, MPI_SUM, comm);
  const double mean = load[1] / size;
  if (load[1] == 0 || load[0] <= threshold * mean) return;
  balance_cuts(s, false);
  ++rebalances;
}

// Record: id, 15 dynamic doubles, radius, inverse mass (0: frozen), body history count, then per body history the body
// index and its hw history values, pair history count, then per pair history the partner id (and its hw
// history values: contact_history_width, 0, 3 or 6).
void Domain::migrate(State& s, Histories& h, unsigned hw) {
  s.drop_view();
  Particles& p = s.p;
  const bool global = global_migration_;
  global_migration_ = false;
  // Destinations: every rank after the cuts moved, else the partners (Domain.hpp: a particle's new owner is
  // one of them).
  std::vector<int> dest;
  if (global) {
    for (int r = 0; r < size; ++r) dest.push_back(r);
  } else {
    dest = partners_;
  }
  std::vector<std::vector<double>> out(dest.size());
  std::vector<std::uint32_t> keep;
  keep.reserve(s.nlocal);
  const auto dyn = dynamic_arrays(std::as_const(p));
  for (std::size_t i = 0; i < s.nlocal; ++i) {
    const int r = owner_of(p.x[i], p.y[i], p.z[i]);
    if (r == rank) {
      keep.push_back(static_cast<std::uint32_t>(i));
      continue;
    }
    const auto slot = std::lower_bound(dest.begin(), dest.end(), r);
    if (slot == dest.end() || *slot != r) {
      // Impossible while the drift checks hold (a particle moves less than the cutoff between rebuilds); the
      // owner expects no message from us, so no collective error can be agreed on: stop the job with the
      // cause.
      const std::string msg = fmt::format(
          "rank {} of {}: particle id {} at ({:.6g}, {:.6g}, {:.6g}) d moved into the box of rank {}, which "
          "is "
          "not within the ghost cutoff of this rank's box (internal error: more than a skin since the last "
          "neighbour rebuild)",
          rank, size, p.id[i], p.x[i], p.y[i], p.z[i], r);
      std::fprintf(stderr, "%s\n", msg.c_str());
      MPI_Abort(comm, 4);
    }
    auto& b = out[static_cast<std::size_t>(slot - dest.begin())];
    b.push_back(pack_id(p.id[i]));
    for (const auto* v : dyn) b.push_back((*v)[i]);
    b.insert(b.end(), {p.radius[i], s.inv_mass[i]});
    b.push_back(static_cast<double>(h.bodies_of(i)));
    for (std::uint32_t e = h.body_offset[i]; e < h.body_offset[i + 1]; ++e) {
      b.push_back(static_cast<double>(h.body[e]));
      b.insert(b.end(), &h.body_shear[hw * e], &h.body_shear[hw * e] + hw);
    }
    b.push_back(static_cast<double>(h.of(i)));
    for (std::uint32_t e = h.offset[i]; e < h.offset[i + 1]; ++e) {
      b.push_back(pack_id(h.partner[e]));
      if (hw) b.insert(b.end(), &h.shear[hw * e], &h.shear[hw * e] + hw);
    }
  }
  std::vector<double> rbuf;
  if (global) {  // after the cuts moved: to every rank (rare)
    const auto S = static_cast<std::size_t>(size);
    std::vector<int> scount(S), rcount(S), sdispl(S), rdispl(S);
    for (std::size_t r = 0; r < S; ++r) scount[r] = static_cast<int>(out[r].size());
    MPI_Alltoall(scount.data(), 1, MPI_INT, rcount.data(), 1, MPI_INT, comm);
    std::vector<double> sbuf;
    for (std::size_t r = 0; r < S; ++r) {
      sdispl[r] = static_cast<int>(sbuf.size());
      sbuf.insert(sbuf.end(), out[r].begin(), out[r].end());
    }
    int rtotal = 0;
    for (std::size_t r = 0; r < S; ++r) rdispl[r] = rtotal, rtotal += rcount[r];
    rbuf.resize(static_cast<std::size_t>(rtotal));
    MPI_Alltoallv(sbuf.data(), scount.data(), sdispl.data(), MPI_DOUBLE, rbuf.data(), rcount.data(),
                  rdispl.data(), MPI_DOUBLE, comm);
  } else {  // the partners, in rank order as the all-to-all would place them
    for (const auto& in : exchange_with_partners(out, kTagMigrate))
      rbuf.insert(rbuf.end(), in.begin(), in.end());
  }

  // Keep ours (in order), then append arrivals in rank order.
  if (keep.size() != s.nlocal) {
    keep_particles(s, h, keep, hw);
  }
  std::size_t pos = 0;
  const auto R = rbuf.size();
  auto dst = dynamic_arrays(p);
  while (pos < R) {
    p.id.push_back(unpack_id(rbuf[pos++]));
    for (auto* v : dst) v->push_back(rbuf[pos++]);
    p.radius.push_back(rbuf[pos++]), s.inv_mass.push_back(rbuf[pos++]);
    const auto mb = static_cast<std::size_t>(rbuf[pos++]);
    for (std::size_t e = 0; e < mb; ++e) {
      h.body.push_back(static_cast<std::uint32_t>(rbuf[pos++]));
      h.body_shear.insert(h.body_shear.end(), &rbuf[pos], &rbuf[pos] + hw), pos += hw;
    }
    h.body_offset.push_back(static_cast<std::uint32_t>(h.body.size()));
    const auto m = static_cast<std::size_t>(rbuf[pos++]);
    for (std::size_t e = 0; e < m; ++e) {
      h.partner.push_back(unpack_id(rbuf[pos++]));
      if (hw) h.shear.insert(h.shear.end(), &rbuf[pos], &rbuf[pos] + hw), pos += hw;
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
    ++s.nlocal;
  }
}

// The box-to-box distance along each axis is max(lo_r - hi_me, lo_me - hi_r, 0) (never inf - inf: a lower
// bound is finite or -inf, an upper one finite or +inf).
void Domain::exchange_ghosts(State& s, double cutoff) {
  Particles& p = s.p;
  const std::size_t nlocal = s.nlocal;
  const double cut2 = cutoff * cutoff;
  double mlo[3], mhi[3];
  box_of(rank, mlo, mhi);
  partners_.clear();
  std::vector<std::array<double, 6>> boxes;  // the partners' boxes
  for (int r = 0; r < size; ++r) {
    if (r == rank) continue;
    std::array<double, 6> b{};
    box_of(r, &b[0], &b[3]);
    double d2 = 0;
    for (int a = 0; a < 3; ++a) {
      const double d = std::max(
          {b[static_cast<std::size_t>(a)] - mhi[a], mlo[a] - b[3 + static_cast<std::size_t>(a)], 0.0});
      d2 += d * d;
    }
    if (d2 < cut2) partners_.push_back(r), boxes.push_back(b);
  }
  const std::size_t K = partners_.size();
  send_idx_.resize(K);
  for (auto& si : send_idx_) si.clear();
  for (std::size_t i = 0; i < nlocal; ++i) {
    const double v[3] = {p.x[i], p.y[i], p.z[i]};
    // Deep inside our own box: no other box is within reach.
    if (v[0] - mlo[0] > cutoff && mhi[0] - v[0] > cutoff && v[1] - mlo[1] > cutoff &&
        mhi[1] - v[1] > cutoff && v[2] - mlo[2] > cutoff && mhi[2] - v[2] > cutoff)
      continue;
    for (std::size_t k = 0; k < K; ++k) {
      double d2 = 0;
      for (std::size_t a = 0; a < 3; ++a) {
        const double d = std::max({boxes[k][a] - v[a], v[a] - boxes[k][3 + a], 0.0});
        d2 += d * d;
      }
      if (d2 < cut2) send_idx_[k].push_back(static_cast<std::uint32_t>(i));
    }
  }
  constexpr std::size_t kRecord = 12;
  std::vector<std::vector<double>> out(K);
  for (std::size_t k = 0; k < K; ++k)
    for (std::uint32_t i : send_idx_[k])
      out[k].insert(out[k].end(),
                    {pack_id(p.id[i]), p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i], p.wx[i], p.wy[i],
                     p.wz[i], p.radius[i], s.inv_mass[i]});
  const std::vector<std::vector<double>> in = exchange_with_partners(out, kTagGhosts);
  std::size_t ng = 0;
  recv_first_.assign(K, 0), recv_count_.assign(K, 0);
  for (std::size_t k = 0; k < K; ++k) {
    recv_first_[k] = nlocal + ng;
    recv_count_[k] = in[k].size() / kRecord;
    ng += recv_count_[k];
  }
  s.resize(nlocal + ng);
  for (std::size_t k = 0; k < K; ++k)
    for (std::size_t g = 0; g < recv_count_[k]; ++g) {
      const double* q = &in[k][kRecord * g];
      const std::size_t j = recv_first_[k] + g;
      p.id[j] = unpack_id(q[0]);
      p.x[j] = q[1], p.y[j] = q[2], p.z[j] = q[3], p.vx[j] = q[4], p.vy[j] = q[5], p.vz[j] = q[6];
      p.wx[j] = q[7], p.wy[j] = q[8], p.wz[j] = q[9], p.radius[j] = q[10], s.inv_mass[j] = q[11];
      p.fx[j] = p.fy[j] = p.fz[j] = p.tx[j] = p.ty[j] = p.tz[j] = 0;
    }
}

std::vector<std::vector<double>> Domain::exchange_with_partners(const std::vector<std::vector<double>>& out,
                                                                int tag) const {
  const std::size_t K = partners_.size();
  std::vector<MPI_Request> req(K);
  for (std::size_t k = 0; k < K; ++k)
    MPI_Isend(out[k].data(), static_cast<int>(out[k].size()), MPI_DOUBLE, partners_[k], tag, comm, &req[k]);
  std::vector<std::vector<double>> in(K);
  for (std::size_t k = 0; k < K; ++k) {
    MPI_Status st;
    MPI_Probe(partners_[k], tag, comm, &st);
    int n = 0;
    MPI_Get_count(&st, MPI_DOUBLE, &n);
    in[k].resize(static_cast<std::size_t>(n));
    MPI_Recv(in[k].data(), n, MPI_DOUBLE, partners_[k], tag, comm, MPI_STATUS_IGNORE);
  }
  MPI_Waitall(static_cast<int>(K), req.data(), MPI_STATUSES_IGNORE);
  return in;
}

void Domain::forward_ghosts(State& s) {
  Particles& p = s.p;
  const std::size_t K = partners_.size();
  send_buf_.resize(K), recv_buf_.resize(K);
  std::vector<MPI_Request> req;
  req.reserve(2 * K);
  for (std::size_t k = 0; k < K; ++k) {
    if (recv_count_[k] == 0) continue;
    recv_buf_[k].resize(9 * recv_count_[k]);
    req.emplace_back();
    MPI_Irecv(recv_buf_[k].data(), static_cast<int>(recv_buf_[k].size()), MPI_DOUBLE, partners_[k],
              kTagForward, comm, &req.back());
  }
  for (std::size_t k = 0; k < K; ++k) {
    if (send_idx_[k].empty()) continue;
    auto& b = send_buf_[k];
    b.resize(9 * send_idx_[k].size());
    double* q = b.data();
    for (std::uint32_t i : send_idx_[k]) {
      q[0] = p.x[i], q[1] = p.y[i], q[2] = p.z[i], q[3] = p.vx[i], q[4] = p.vy[i], q[5] = p.vz[i];
      q[6] = p.wx[i], q[7] = p.wy[i], q[8] = p.wz[i];
      q += 9;
    }
    req.emplace_back();
    MPI_Isend(b.data(), static_cast<int>(b.size()), MPI_DOUBLE, partners_[k], kTagForward, comm, &req.back());
  }
  MPI_Waitall(static_cast<int>(req.size()), req.data(), MPI_STATUSES_IGNORE);
  for (std::size_t k = 0; k < K; ++k) {
    if (recv_count_[k] == 0) continue;
    const double* q = recv_buf_[k].data();
    for (std::size_t g = 0; g < recv_count_[k]; ++g, q += 9) {
      const std::size_t j = recv_first_[k] + g;
      p.x[j] = q[0], p.y[j] = q[1], p.z[j] = q[2], p.vx[j] = q[3], p.vy[j] = q[4], p.vz[j] = q[5];
      p.wx[j] = q[6], p.wy[j] = q[7], p.wz[j] = q[8];
    }
  }
}

void Domain::reverse_forces(State& s) {
  Particles& p = s.p;
  const std::size_t K = partners_.size();
  send_buf_.resize(K), recv_buf_.resize(K);
  requests_.clear();
  // What comes back for the particles we sent (send_idx_), what goes back for the ghosts we hold.
  for (std::size_t k = 0; k < K; ++k) {
    if (send_idx_[k].empty()) continue;
    recv_buf_[k].resize(kReverse * send_idx_[k].size());
    requests_.emplace_back();
    MPI_Irecv(recv_buf_[k].data(), static_cast<int>(recv_buf_[k].size()), MPI_DOUBLE, partners_[k],
              kTagReverse, comm, &requests_.back());
  }
  for (std::size_t k = 0; k < K; ++k) {
    if (recv_count_[k] == 0) continue;
    auto& b = send_buf_[k];
    b.resize(kReverse * recv_count_[k]);
    double* q = b.data();
    for (std::size_t g = 0; g < recv_count_[k]; ++g, q += kReverse) {
      const std::size_t j = recv_first_[k] + g;
      q[0] = p.fx[j], q[1] = p.fy[j], q[2] = p.fz[j], q[3] = p.tx[j], q[4] = p.ty[j], q[5] = p.tz[j];
    }
    requests_.emplace_back();
    MPI_Isend(b.data(), static_cast<int>(b.size()), MPI_DOUBLE, partners_[k], kTagReverse, comm,
              &requests_.back());
  }
  MPI_Waitall(static_cast<int>(requests_.size()), requests_.data(), MPI_STATUSES_IGNORE);
  for (std::size_t k = 0; k < K; ++k) {
    const double* q = recv_buf_[k].data();
    for (std::uint32_t i : send_idx_[k]) {
      p.fx[i] += q[0], p.fy[i] += q[1], p.fz[i] += q[2], p.tx[i] += q[3], p.ty[i] += q[4], p.tz[i] += q[5];
      q += kReverse;
    }
  }
}

void Domain::fail_collectively(const std::string& mine) const {
  if (!parallel()) throw RuntimeFailure(mine);
  int who = mine.empty() ? size : rank;
  MPI_Allreduce(MPI_IN_PLACE, &who, 1, MPI_INT, MPI_MIN, comm);
  std::string msg = rank == who ? mine : std::string();
  int len = static_cast<int>(msg.size());
  MPI_Bcast(&len, 1, MPI_INT, who, comm);
  msg.resize(static_cast<std::size_t>(len));
  MPI_Bcast(msg.data(), len, MPI_CHAR, who, comm);
  throw RuntimeFailure(fmt::format("rank {} of {}: {}", who, size, msg));
}

std::pair<double, std::string> Domain::agree_worst(double mine, const std::string& message) const {
  if (!parallel()) return {mine, message};
  struct {
    double value;
    int rank;
  } in{mine, rank}, out{0, 0};
  MPI_Allreduce(&in, &out, 1, MPI_DOUBLE_INT, MPI_MAXLOC, comm);
  std::string msg = rank == out.rank ? message : std::string();
  int len = static_cast<int>(msg.size());
  MPI_Bcast(&len, 1, MPI_INT, out.rank, comm);
  msg.resize(static_cast<std::size_t>(len));
  MPI_Bcast(msg.data(), len, MPI_CHAR, out.rank, comm);
  return {out.value, msg};
}

std::size_t Domain::bytes() const {
  std::size_t b = 0;
  for (const auto& v : send_idx_) b += v.capacity() * sizeof(std::uint32_t);
  for (const auto& v : send_buf_) b += v.capacity() * sizeof(double);
  for (const auto& v : recv_buf_) b += v.capacity() * sizeof(double);
  return b;
}

}  // namespace granflow::simulation::engine
