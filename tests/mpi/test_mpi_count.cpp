// The PMPI counting library behind bench/comm_scaling.sh (bench/mpicount): each interposed call is counted
// with the calls, messages and bytes MpiCount.hpp defines, and still does what MPI does. Run under
// mpiexec -n 3 (any count >= 3: the ring's two neighbours are then distinct).
#include <gtest/gtest.h>
#include <mpi.h>

#include <array>
#include <cstring>
#include <numeric>
#include <vector>

#include "mpicount/MpiCount.hpp"

namespace mc = granflow::mpicount;

namespace {

int rank_of() {
  int r = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &r);
  return r;
}
int size_of() {
  int s = 1;
  MPI_Comm_size(MPI_COMM_WORLD, &s);
  return s;
}

// What one block of code added to function f's counter.
struct Added {
  std::uint64_t calls, messages, bytes;
};
template <class Fn>
Added count(mc::Function f, Fn&& body) {
  const mc::Counters before = mc::snapshot();
  body();
  const mc::Counters d = mc::difference(mc::snapshot(), before);
  const auto& k = d[static_cast<std::size_t>(f)];
  return {k.calls, k.messages, k.bytes};
}

}  // namespace

TEST(MpiCount, NamesAndKinds) {
  EXPECT_STREQ(mc::name(mc::kAlltoallv), "MPI_Alltoallv");
  EXPECT_STREQ(mc::name(mc::kNeighborAllgather), "MPI_Neighbor_allgather");
  EXPECT_TRUE(mc::point_to_point(mc::kIsend));
  EXPECT_TRUE(mc::point_to_point(mc::kIrecv));
  EXPECT_FALSE(mc::point_to_point(mc::kAllreduce));
}

// Allreduce of 5 doubles: one call, P - 1 ranks reached, 40 bytes contributed; the sum is still right.
TEST(MpiCount, Allreduce) {
  const int p = size_of();
  std::array<double, 5> v{1, 2, 3, 4, static_cast<double>(rank_of())};
  const Added a = count(
      mc::kAllreduce, [&] { MPI_Allreduce(MPI_IN_PLACE, v.data(), 5, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD); });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, static_cast<std::uint64_t>(p - 1));
  EXPECT_EQ(a.bytes, 40u);
  EXPECT_EQ(v[0], p);
  EXPECT_EQ(v[4], p * (p - 1) / 2);
}

// Alltoall of 2 ints per rank: P - 1 messages of 8 bytes (the rank's own block is not traffic).
TEST(MpiCount, Alltoall) {
  const int p = size_of(), me = rank_of();
  std::vector<int> out(2 * static_cast<std::size_t>(p)), in(out.size());
  for (int r = 0; r < p; ++r) out[2 * r] = me, out[2 * r + 1] = r;
  const Added a = count(mc::kAlltoall,
                        [&] { MPI_Alltoall(out.data(), 2, MPI_INT, in.data(), 2, MPI_INT, MPI_COMM_WORLD); });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, static_cast<std::uint64_t>(p - 1));
  EXPECT_EQ(a.bytes, static_cast<std::uint64_t>(8 * (p - 1)));
  for (int r = 0; r < p; ++r) {
    EXPECT_EQ(in[2 * r], r);
    EXPECT_EQ(in[2 * r + 1], me);
  }
}

// Alltoallv: 3 doubles to the next rank, 4 to itself, nothing to the others: one message of 24 bytes.
TEST(MpiCount, AlltoallvCountsOnlyNonEmptyOthers) {
  const int p = size_of(), me = rank_of(), next = (me + 1) % p, prev = (me + p - 1) % p;
  std::vector<int> sc(static_cast<std::size_t>(p), 0), rc(sc.size(), 0), sd(sc.size(), 0), rd(sc.size(), 0);
  sc[static_cast<std::size_t>(next)] = 3, sc[static_cast<std::size_t>(me)] = 4;
  rc[static_cast<std::size_t>(prev)] = 3, rc[static_cast<std::size_t>(me)] = 4;
  int s = 0, r = 0;
  for (int k = 0; k < p; ++k) sd[k] = s, s += sc[k], rd[k] = r, r += rc[k];
  std::vector<double> out(static_cast<std::size_t>(s), me), in(static_cast<std::size_t>(r), -1);
  const Added a = count(mc::kAlltoallv, [&] {
    MPI_Alltoallv(out.data(), sc.data(), sd.data(), MPI_DOUBLE, in.data(), rc.data(), rd.data(), MPI_DOUBLE,
                  MPI_COMM_WORLD);
  });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, 1u);
  EXPECT_EQ(a.bytes, 24u);
  EXPECT_EQ(in[static_cast<std::size_t>(rd[static_cast<std::size_t>(prev)])], prev);
}

// A ring of Isend/Irecv of 7 ints: the send is a message of 28 bytes, the receive a call.
TEST(MpiCount, IsendIrecv) {
  const int p = size_of(), me = rank_of();
  std::array<int, 7> out{}, in{};
  out.fill(me);
  MPI_Request req[2];
  const mc::Counters before = mc::snapshot();
  MPI_Irecv(in.data(), 7, MPI_INT, (me + p - 1) % p, 5, MPI_COMM_WORLD, &req[0]);
  MPI_Isend(out.data(), 7, MPI_INT, (me + 1) % p, 5, MPI_COMM_WORLD, &req[1]);
  MPI_Waitall(2, req, MPI_STATUSES_IGNORE);
  const mc::Counters d = mc::difference(mc::snapshot(), before);
  EXPECT_EQ(d[mc::kIsend].calls, 1u);
  EXPECT_EQ(d[mc::kIsend].messages, 1u);
  EXPECT_EQ(d[mc::kIsend].bytes, 28u);
  EXPECT_EQ(d[mc::kIrecv].calls, 1u);
  EXPECT_EQ(d[mc::kIrecv].messages, 0u);
  EXPECT_EQ(d[mc::kIrecv].bytes, 0u);
  EXPECT_EQ(in[6], (me + p - 1) % p);
}

// Bcast of 10 chars: the root contributes 10 bytes, the others none; every rank takes part.
TEST(MpiCount, Bcast) {
  const int p = size_of(), me = rank_of();
  char text[10];
  std::memcpy(text, me == 0 ? "broadcast" : "?????????", 10);
  const Added a = count(mc::kBcast, [&] { MPI_Bcast(text, 10, MPI_CHAR, 0, MPI_COMM_WORLD); });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, static_cast<std::uint64_t>(p - 1));
  EXPECT_EQ(a.bytes, me == 0 ? 10u : 0u);
  EXPECT_STREQ(text, "broadcast");
}

// Neighbourhood collectives on a ring (distributed graph, out-neighbours next and previous): 2 messages of a
// double each; the v variant with counts {2, 0}: one message of 16 bytes. A periodic 1-D Cartesian
// communicator has out-degree 2 as well.
TEST(MpiCount, NeighborhoodCollectives) {
  const int p = size_of(), me = rank_of();
  ASSERT_GE(p, 3) << "run under mpiexec -n 3 or more";
  const int nb[2] = {(me + 1) % p, (me + p - 1) % p};
  MPI_Comm ring;
  MPI_Dist_graph_create_adjacent(MPI_COMM_WORLD, 2, nb, MPI_UNWEIGHTED, 2, nb, MPI_UNWEIGHTED, MPI_INFO_NULL,
                                 0, &ring);
  std::array<double, 2> out{static_cast<double>(me), static_cast<double>(me)}, in{-1, -1};
  Added a = count(mc::kNeighborAlltoall,
                  [&] { MPI_Neighbor_alltoall(out.data(), 1, MPI_DOUBLE, in.data(), 1, MPI_DOUBLE, ring); });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, 2u);
  EXPECT_EQ(a.bytes, 16u);
  EXPECT_EQ(in[0], nb[0]);
  EXPECT_EQ(in[1], nb[1]);
  // v: 2 doubles to the next rank, none to the previous; so each receives 2 from its previous rank.
  const int sc[2] = {2, 0}, sd[2] = {0, 2}, rc[2] = {0, 2}, rd[2] = {0, 0};
  a = count(mc::kNeighborAlltoallv, [&] {
    MPI_Neighbor_alltoallv(out.data(), sc, sd, MPI_DOUBLE, in.data(), rc, rd, MPI_DOUBLE, ring);
  });
  EXPECT_EQ(a.calls, 1u);
  EXPECT_EQ(a.messages, 1u);
  EXPECT_EQ(a.bytes, 16u);
  EXPECT_EQ(in[0], nb[1]);
  MPI_Comm_free(&ring);
  MPI_Comm cart;
  const int dims[1] = {p}, periodic[1] = {1};
  MPI_Cart_create(MPI_COMM_WORLD, 1, dims, periodic, 0, &cart);
  a = count(mc::kNeighborAllgather,
            [&] { MPI_Neighbor_allgather(out.data(), 1, MPI_DOUBLE, in.data(), 1, MPI_DOUBLE, cart); });
  EXPECT_EQ(a.messages, 2u);
  EXPECT_EQ(a.bytes, 16u);
  MPI_Comm_free(&cart);
}

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  if (rank_of() != 0) {  // one report, from rank 0
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  int rc = RUN_ALL_TESTS();
  int worst = 0;
  MPI_Allreduce(&rc, &worst, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  MPI_Finalize();
  return worst;
}
