// Counting MPI traffic without touching the code that communicates: an MPI profiling-interface (PMPI)
// interposition library. Linked into an executable (before libmpi), its definitions of MPI_Send, MPI_Isend,
// MPI_Allreduce, MPI_Alltoallv, ... replace the library's; each counts the call on this rank and forwards to
// the PMPI_ entry point, so the program's behaviour is unchanged. snapshot() reads this rank's counters;
// differences of snapshots give the traffic of a stretch of code (one time step, say).
//
// What is counted, per calling rank and function (the standard's semantics, not an implementation's
// algorithm, so the numbers are the same with any MPI library and any network):
// - calls: number of calls (on any communicator).
// - messages: point-to-point sends (Send, Isend, Sendrecv): 1 per call. Receives count calls only (their
//   message is the sender's). Collectives: the number of other ranks that this rank's data must reach
//   directly: Alltoall and Allgather(v): P - 1; Alltoallv: the ranks other than itself with a non-zero send
//   count; Allreduce, Reduce, Bcast, Barrier, Gather(v): P - 1 too (every rank takes part: a tree or
//   recursive-doubling implementation turns this into ~log2(P) rounds of latency, a synchronisation of all P
//   ranks either way); neighbourhood collectives: the out-degree of the communicator's topology (the
//   non-zero counts for the v variants).
// - bytes: the payload this rank contributes, count x type size: for Alltoall(v) and the neighbourhood
//   collectives the sum over the destinations other than itself, for Allgather(v) and Gather(v) the send
//   buffer, for Allreduce and Reduce the vector reduced, for Bcast the buffer on the root (0 elsewhere), for
//   sends the message.
// Not thread-safe (the counters are plain integers): for programs that call MPI from one thread per rank.
#pragma once

#include <array>
#include <cstdint>

namespace granflow::mpicount {

enum Function : int {
  kSend,
  kIsend,
  kSendrecv,
  kRecv,
  kIrecv,
  kAllreduce,
  kIallreduce,
  kReduce,
  kBcast,
  kBarrier,
  kAllgather,
  kAllgatherv,
  kGather,
  kGatherv,
  kAlltoall,
  kAlltoallv,
  kIalltoall,
  kIalltoallv,
  kNeighborAlltoall,
  kNeighborAlltoallv,
  kIneighborAlltoall,
  kIneighborAlltoallv,
  kNeighborAllgather,
  kFunctions
};

struct Counter {
  std::uint64_t calls = 0, messages = 0, bytes = 0;
};
using Counters = std::array<Counter, kFunctions>;

// The MPI name of a function ("MPI_Alltoallv").
const char* name(Function f);
// Point-to-point (Send ... Irecv) or collective.
bool point_to_point(Function f);
// This rank's counters since the program started.
Counters snapshot();
// a - b, function by function.
Counters difference(const Counters& a, const Counters& b);

}  // namespace granflow::mpicount
