// Parallel HDF5 collective writes from several MPI ranks into one trajectory file: the result must equal the
// serially written file row for row (per frame, after ordering by id) and pass validation.
#include <gtest/gtest.h>
#include <mpi.h>

#include <algorithm>
#include <filesystem>
#include <numeric>

#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"

using namespace granflow;
using namespace granflow::schema;

namespace {

Frame by_id(const Frame& f, int A) {
  std::vector<std::size_t> o(f.size());
  std::iota(o.begin(), o.end(), 0);
  std::sort(o.begin(), o.end(), [&](auto a, auto b) { return f.id[a] < f.id[b]; });
  Frame s;
  for (auto k : o) s.push_row(f, k, A);
  return s;
}

}  // namespace

TEST(ParallelWrite, TwoRanksEqualSerial) {
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  ASSERT_GE(size, 2) << "run under mpiexec -n 2";

  // Rank 0 picks the scratch directory and tells the others.
  std::string dir;
  if (rank == 0) {
    dir = (std::filesystem::temp_directory_path() / ("granflow-mpi-" + std::to_string(::getpid()))).string();
    std::filesystem::create_directories(dir);
  }
  int len = static_cast<int>(dir.size());
  MPI_Bcast(&len, 1, MPI_INT, 0, MPI_COMM_WORLD);
  dir.resize(static_cast<std::size_t>(len));
  MPI_Bcast(dir.data(), len, MPI_CHAR, 0, MPI_COMM_WORLD);

  Metadata m = test::simulation_metadata();
  auto frames = test::sample_frames(m, 6, 40);
  // Rank r owns particles with (id / 3) % size == r, except frame 2 where rank 0 owns nothing (empty ranks
  // are allowed).
  WriterOptions opt;
  opt.comm = MPI_COMM_WORLD;
  opt.row_chunk = 16;
  {
    TrajectoryWriter w(dir + "/par.h5", m, opt);
    for (std::size_t k = 0; k < frames.size(); ++k) {
      Frame mine;
      mine.time = frames[k].time;
      mine.index = frames[k].index;
      for (std::size_t i = 0; i < frames[k].size(); ++i) {
        int owner = static_cast<int>((frames[k].id[i] / 3) % size);
        if (k == 2) owner = 1 + static_cast<int>(i % static_cast<std::size_t>(size - 1));
        if (owner == rank) mine.push_row(frames[k], i, 3);
      }
      w.append_frame(mine);
      if (k == 3) w.flush();
    }
    w.finish();
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank == 0) {
    validate_trajectories(dir + "/par.h5");
    TrajectoryReader r(dir + "/par.h5");
    ASSERT_EQ(r.frame_count(), frames.size());
    for (std::size_t k = 0; k < frames.size(); ++k) {
      Frame got = by_id(r.read_frame(k), 3), want = by_id(frames[k], 3);
      EXPECT_EQ(r.times()[k], frames[k].time);
      test::expect_same_rows(got, want);
    }
    Track t = r.read_particle(1003);
    EXPECT_EQ(t.frame.size(), 5u);  // (1 + k) % 5 == 4 drops k = 3
    EXPECT_FALSE(std::filesystem::exists(dir + "/par.h5.partial"));
    std::filesystem::remove_all(dir);
  }
}

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  if (rank != 0) {  // one report, from rank 0
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  int rc = RUN_ALL_TESTS();
  int worst = 0;
  MPI_Allreduce(&rc, &worst, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  MPI_Finalize();
  return worst;
}
