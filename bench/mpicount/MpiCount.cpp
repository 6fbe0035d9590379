// The PMPI interposition behind MpiCount.hpp: each MPI_ function below counts and forwards to PMPI_.
#include "MpiCount.hpp"

#include <mpi.h>

namespace granflow::mpicount {

namespace {

Counters g_counters;

std::uint64_t type_bytes(MPI_Datatype t) {
  int s = 0;
  PMPI_Type_size(t, &s);
  return static_cast<std::uint64_t>(s);
}

int comm_size(MPI_Comm c) {
  int s = 1;
  PMPI_Comm_size(c, &s);
  return s;
}

int comm_rank(MPI_Comm c) {
  int r = 0;
  PMPI_Comm_rank(c, &r);
  return r;
}

// Other ranks a dense collective reaches.
std::uint64_t others(MPI_Comm c) {
  return static_cast<std::uint64_t>(comm_size(c) - 1);
}

// Out-degree of a communicator's topology (neighbourhood collectives).
int out_degree(MPI_Comm c) {
  int kind = MPI_UNDEFINED;
  PMPI_Topo_test(c, &kind);
  if (kind == MPI_DIST_GRAPH) {
    int in = 0, out = 0, weighted = 0;
    PMPI_Dist_graph_neighbors_count(c, &in, &out, &weighted);
    return out;
  }
  if (kind == MPI_CART) {
    int dims = 0;
    PMPI_Cartdim_get(c, &dims);
    return 2 * dims;
  }
  if (kind == MPI_GRAPH) {
    int n = 0;
    PMPI_Graph_neighbors_count(c, comm_rank(c), &n);
    return n;
  }
  return 0;
}

void add(Function f, std::uint64_t messages, std::uint64_t bytes) {
  auto& k = g_counters[static_cast<std::size_t>(f)];
  ++k.calls;
  k.messages += messages;
  k.bytes += bytes;
}

// Alltoallv-style counts: non-zero destinations other than `self` (-1: none is self) and their bytes.
void add_v(Function f, const int* counts, int n, int self, MPI_Datatype t) {
  std::uint64_t m = 0, b = 0;
  for (int r = 0; r < n; ++r)
    if (r != self && counts[r] > 0) ++m, b += static_cast<std::uint64_t>(counts[r]);
  add(f, m, b * type_bytes(t));
}

std::uint64_t bytes_of(int count, MPI_Datatype t) {
  return static_cast<std::uint64_t>(count) * type_bytes(t);
}

}  // namespace

const char* name(Function f) {
  static constexpr const char* kNames[kFunctions] = {"MPI_Send",
                                                     "MPI_Isend",
                                                     "MPI_Sendrecv",
                                                     "MPI_Recv",
                                                     "MPI_Irecv",
                                                     "MPI_Allreduce",
                                                     "MPI_Iallreduce",
                                                     "MPI_Reduce",
                                                     "MPI_Bcast",
                                                     "MPI_Barrier",
                                                     "MPI_Allgather",
                                                     "MPI_Allgatherv",
                                                     "MPI_Gather",
                                                     "MPI_Gatherv",
                                                     "MPI_Alltoall",
                                                     "MPI_Alltoallv",
                                                     "MPI_Ialltoall",
                                                     "MPI_Ialltoallv",
                                                     "MPI_Neighbor_alltoall",
                                                     "MPI_Neighbor_alltoallv",
                                                     "MPI_Ineighbor_alltoall",
                                                     "MPI_Ineighbor_alltoallv",
                                                     "MPI_Neighbor_allgather"};
  return f >= 0 && f < kFunctions ? kNames[f] : "?";
}

bool point_to_point(Function f) {
  return f <= kIrecv;
}

Counters snapshot() {
  return g_counters;
}

Counters difference(const Counters& a, const Counters& b) {
  Counters d;
  for (std::size_t k = 0; k < d.size(); ++k) {
    d[k].calls = a[k].calls - b[k].calls;
    d[k].messages = a[k].messages - b[k].messages;
    d[k].bytes = a[k].bytes - b[k].bytes;
  }
  return d;
}

}  // namespace granflow::mpicount

using namespace granflow::mpicount;

// The interposed entry points (C linkage, the signatures of Open MPI 4's and MPICH's mpi.h).
extern "C" {

int MPI_Send(const void* buf, int count, MPI_Datatype t, int dest, int tag, MPI_Comm comm) {
  add(kSend, 1, bytes_of(count, t));
  return PMPI_Send(buf, count, t, dest, tag, comm);
}

int MPI_Isend(const void* buf, int count, MPI_Datatype t, int dest, int tag, MPI_Comm comm,
              MPI_Request* req) {
  add(kIsend, 1, bytes_of(count, t));
  return PMPI_Isend(buf, count, t, dest, tag, comm, req);
}

int MPI_Sendrecv(const void* sbuf, int scount, MPI_Datatype st, int dest, int stag, void* rbuf, int rcount,
                 MPI_Datatype rt, int source, int rtag, MPI_Comm comm, MPI_Status* status) {
  add(kSendrecv, 1, bytes_of(scount, st));
  return PMPI_Sendrecv(sbuf, scount, st, dest, stag, rbuf, rcount, rt, source, rtag, comm, status);
}

int MPI_Recv(void* buf, int count, MPI_Datatype t, int source, int tag, MPI_Comm comm, MPI_Status* status) {
  add(kRecv, 0, 0);
  return PMPI_Recv(buf, count, t, source, tag, comm, status);
}

int MPI_Irecv(void* buf, int count, MPI_Datatype t, int source, int tag, MPI_Comm comm, MPI_Request* req) {
  add(kIrecv, 0, 0);
  return PMPI_Irecv(buf, count, t, source, tag, comm, req);
}

int MPI_Allreduce(const void* sbuf, void* rbuf, int count, MPI_Datatype t, MPI_Op op, MPI_Comm comm) {
  add(kAllreduce, others(comm), bytes_of(count, t));
  return PMPI_Allreduce(sbuf, rbuf, count, t, op, comm);
}

int MPI_Iallreduce(const void* sbuf, void* rbuf, int count, MPI_Datatype t, MPI_Op op, MPI_Comm comm,
                   MPI_Request* req) {
  add(kIallreduce, others(comm), bytes_of(count, t));
  return PMPI_Iallreduce(sbuf, rbuf, count, t, op, comm, req);
}

int MPI_Reduce(const void* sbuf, void* rbuf, int count, MPI_Datatype t, MPI_Op op, int root, MPI_Comm comm) {
  add(kReduce, others(comm), bytes_of(count, t));
  return PMPI_Reduce(sbuf, rbuf, count, t, op, root, comm);
}

int MPI_Bcast(void* buf, int count, MPI_Datatype t, int root, MPI_Comm comm) {
  add(kBcast, others(comm), comm_rank(comm) == root ? bytes_of(count, t) : 0);
  return PMPI_Bcast(buf, count, t, root, comm);
}

int MPI_Barrier(MPI_Comm comm) {
  add(kBarrier, others(comm), 0);
  return PMPI_Barrier(comm);
}

int MPI_Allgather(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount, MPI_Datatype rt,
                  MPI_Comm comm) {
  add(kAllgather, others(comm), bytes_of(scount, st));
  return PMPI_Allgather(sbuf, scount, st, rbuf, rcount, rt, comm);
}

int MPI_Allgatherv(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, const int rcounts[],
                   const int displs[], MPI_Datatype rt, MPI_Comm comm) {
  add(kAllgatherv, others(comm), bytes_of(scount, st));
  return PMPI_Allgatherv(sbuf, scount, st, rbuf, rcounts, displs, rt, comm);
}

int MPI_Gather(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount, MPI_Datatype rt,
               int root, MPI_Comm comm) {
  add(kGather, others(comm), bytes_of(scount, st));
  return PMPI_Gather(sbuf, scount, st, rbuf, rcount, rt, root, comm);
}

int MPI_Gatherv(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, const int rcounts[],
                const int displs[], MPI_Datatype rt, int root, MPI_Comm comm) {
  add(kGatherv, others(comm), bytes_of(scount, st));
  return PMPI_Gatherv(sbuf, scount, st, rbuf, rcounts, displs, rt, root, comm);
}

int MPI_Alltoall(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount, MPI_Datatype rt,
                 MPI_Comm comm) {
  add(kAlltoall, others(comm), others(comm) * bytes_of(scount, st));
  return PMPI_Alltoall(sbuf, scount, st, rbuf, rcount, rt, comm);
}

int MPI_Alltoallv(const void* sbuf, const int scounts[], const int sdispls[], MPI_Datatype st, void* rbuf,
                  const int rcounts[], const int rdispls[], MPI_Datatype rt, MPI_Comm comm) {
  add_v(kAlltoallv, scounts, comm_size(comm), comm_rank(comm), st);
  return PMPI_Alltoallv(sbuf, scounts, sdispls, st, rbuf, rcounts, rdispls, rt, comm);
}

int MPI_Ialltoall(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount, MPI_Datatype rt,
                  MPI_Comm comm, MPI_Request* req) {
  add(kIalltoall, others(comm), others(comm) * bytes_of(scount, st));
  return PMPI_Ialltoall(sbuf, scount, st, rbuf, rcount, rt, comm, req);
}

int MPI_Ialltoallv(const void* sbuf, const int scounts[], const int sdispls[], MPI_Datatype st, void* rbuf,
                   const int rcounts[], const int rdispls[], MPI_Datatype rt, MPI_Comm comm,
                   MPI_Request* req) {
  add_v(kIalltoallv, scounts, comm_size(comm), comm_rank(comm), st);
  return PMPI_Ialltoallv(sbuf, scounts, sdispls, st, rbuf, rcounts, rdispls, rt, comm, req);
}

int MPI_Neighbor_alltoall(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount,
                          MPI_Datatype rt, MPI_Comm comm) {
  const auto out = static_cast<std::uint64_t>(out_degree(comm));
  add(kNeighborAlltoall, out, out * bytes_of(scount, st));
  return PMPI_Neighbor_alltoall(sbuf, scount, st, rbuf, rcount, rt, comm);
}

int MPI_Neighbor_alltoallv(const void* sbuf, const int scounts[], const int sdispls[], MPI_Datatype st,
                           void* rbuf, const int rcounts[], const int rdispls[], MPI_Datatype rt,
                           MPI_Comm comm) {
  add_v(kNeighborAlltoallv, scounts, out_degree(comm), -1, st);
  return PMPI_Neighbor_alltoallv(sbuf, scounts, sdispls, st, rbuf, rcounts, rdispls, rt, comm);
}

int MPI_Ineighbor_alltoall(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount,
                           MPI_Datatype rt, MPI_Comm comm, MPI_Request* req) {
  const auto out = static_cast<std::uint64_t>(out_degree(comm));
  add(kIneighborAlltoall, out, out * bytes_of(scount, st));
  return PMPI_Ineighbor_alltoall(sbuf, scount, st, rbuf, rcount, rt, comm, req);
}

int MPI_Ineighbor_alltoallv(const void* sbuf, const int scounts[], const int sdispls[], MPI_Datatype st,
                            void* rbuf, const int rcounts[], const int rdispls[], MPI_Datatype rt,
                            MPI_Comm comm, MPI_Request* req) {
  add_v(kIneighborAlltoallv, scounts, out_degree(comm), -1, st);
  return PMPI_Ineighbor_alltoallv(sbuf, scounts, sdispls, st, rbuf, rcounts, rdispls, rt, comm, req);
}

int MPI_Neighbor_allgather(const void* sbuf, int scount, MPI_Datatype st, void* rbuf, int rcount,
                           MPI_Datatype rt, MPI_Comm comm) {
  const auto out = static_cast<std::uint64_t>(out_degree(comm));
  add(kNeighborAllgather, out, out * bytes_of(scount, st));
  return PMPI_Neighbor_allgather(sbuf, scount, st, rbuf, rcount, rt, comm);
}

}  // extern "C"
