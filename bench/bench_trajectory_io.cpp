// Throughput of the trajectory schema's writer and reader: what a streaming simulation or tracker pays per
// snapshot, and what the statistics layer pays to load a frame or one particle's trajectory.
// Run: build/bench/bench_trajectory_io [--benchmark_filter=...]
// Reports rows/s (items_per_second) and bytes/s of raw row data (8 x (1 + 3 + 3) bytes per row: id, position,
// velocity) and the file size per row after compression.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <random>

#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"

using namespace granflow::schema;

namespace {

Metadata meta() {
  Metadata m;
  m.fields.velocity = true;
  m.tau_seconds = 0.0101;
  m.producer = "bench_trajectory_io";
  return m;
}

// A dense packing-like frame: ids 0..n-1, positions on a jittered lattice (realistic entropy for gzip).
Frame frame(std::size_t n, int k) {
  std::mt19937_64 rng(static_cast<unsigned>(k));
  std::normal_distribution<double> g(0, 0.05);
  Frame f;
  f.time = k * 0.01;
  f.index = k * 100;
  for (std::size_t i = 0; i < n; ++i) {
    f.id.push_back(static_cast<std::int64_t>(i));
    f.position.insert(f.position.end(),
                      {double(i % 100) + g(rng), double(i / 100 % 14) + g(rng), double(i / 1400) + g(rng)});
    f.velocity.insert(f.velocity.end(), {-0.06 + g(rng), g(rng), g(rng)});
  }
  return f;
}

std::string scratch(const char* name) {
  return (std::filesystem::temp_directory_path() / (std::string(name) + std::to_string(::getpid()) + ".h5"))
      .string();
}

void BM_WriteFrames(benchmark::State& st) {
  const auto n = static_cast<std::size_t>(st.range(0));
  const int deflate = static_cast<int>(st.range(1));
  const auto chunk = static_cast<std::size_t>(st.range(2));
  const int frames = 20;
  std::vector<Frame> fs;
  for (int k = 0; k < frames; ++k) fs.push_back(frame(n, k));
  const auto path = scratch("bench-write-");
  std::uintmax_t size = 0;
  for (auto _ : st) {
    WriterOptions o;
    o.deflate_level = deflate;
    o.row_chunk = chunk;
    TrajectoryWriter w(path, meta(), o);
    for (const auto& f : fs) w.append_frame(f);
    w.finish();
    size = std::filesystem::file_size(path);
  }
  const auto rows = static_cast<std::int64_t>(n) * frames;
  st.SetItemsProcessed(st.iterations() * rows);
  st.SetBytesProcessed(st.iterations() * rows * 56);
  st.counters["file_bytes_per_row"] = double(size) / double(rows);
  std::filesystem::remove(path);
}
BENCHMARK(BM_WriteFrames)
    ->ArgsProduct({{17000, 147000}, {0, 1, 4}, {4096, 32768}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// A simulation with periodic checkpoints: the crash-safe writer (uncompressed, metadata only at flush()),
// with a flush every 5 frames as a checkpoint does.
void BM_WriteFramesCrashSafe(benchmark::State& st) {
  const auto n = static_cast<std::size_t>(st.range(0));
  const int frames = 20;
  std::vector<Frame> fs;
  for (int k = 0; k < frames; ++k) fs.push_back(frame(n, k));
  const auto path = scratch("bench-write-safe-");
  for (auto _ : st) {
    WriterOptions o;
    o.crash_safe = true;
    TrajectoryWriter w(path, meta(), o);
    for (int k = 0; k < frames; ++k) {
      w.append_frame(fs[static_cast<std::size_t>(k)]);
      if (k % 5 == 4) w.flush();
    }
    w.finish();
  }
  const auto rows = static_cast<std::int64_t>(n) * frames;
  st.SetItemsProcessed(st.iterations() * rows);
  st.SetBytesProcessed(st.iterations() * rows * 56);
  std::filesystem::remove(path);
}
BENCHMARK(BM_WriteFramesCrashSafe)->Arg(17000)->Arg(147000)->Unit(benchmark::kMillisecond)->UseRealTime();

struct ReadFixture {
  std::string path = scratch("bench-read-");
  ReadFixture(std::size_t n, int frames, std::size_t chunk) {
    WriterOptions o;
    o.row_chunk = chunk;
    TrajectoryWriter w(path, meta(), o);
    for (int k = 0; k < frames; ++k) w.append_frame(frame(n, k));
    w.finish();
  }
  ~ReadFixture() { std::filesystem::remove(path); }
};

void BM_ReadFrame(benchmark::State& st) {
  const auto n = static_cast<std::size_t>(st.range(0));
  ReadFixture fx(n, 20, static_cast<std::size_t>(st.range(1)));
  TrajectoryReader r(fx.path);
  std::size_t k = 0;
  for (auto _ : st) benchmark::DoNotOptimize(r.read_frame(k++ % 20));
  st.SetItemsProcessed(st.iterations() * static_cast<std::int64_t>(n));
}
BENCHMARK(BM_ReadFrame)
    ->ArgsProduct({{17000, 147000}, {4096, 32768}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_ReadParticle(benchmark::State& st) {
  const int frames = static_cast<int>(st.range(0));
  ReadFixture fx(17000, frames, static_cast<std::size_t>(st.range(1)));
  TrajectoryReader r(fx.path);
  std::int64_t id = 0;
  for (auto _ : st) benchmark::DoNotOptimize(r.read_particle(id++ % 17000));
  st.SetItemsProcessed(st.iterations() * frames);
}
BENCHMARK(BM_ReadParticle)
    ->ArgsProduct({{20, 200}, {4096, 32768}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
