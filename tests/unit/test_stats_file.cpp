// The statistics file (schema granflow.stats v1, data-schemas/stats.md): tables survive a round trip bit for
// bit, the writer refuses what the schema forbids and never leaves a half-written file at the final path, and
// the reader refuses other files with a message naming the file.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include "TestSupport.hpp"
#include "granflow/schema/StatsFile.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"
#include "granflow/schema/Version.hpp"

using namespace granflow;
using namespace granflow::schema;
using granflow::test::expect_input_error;
using granflow::test::ScratchDir;

namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

StatsMetadata metadata() {
  StatsMetadata m;
  m.configuration = "compare:\n  window: [300, 900]\n  blocks: 20\n";
  m.inputs = {"runs/sim.h5", "runs/exp-xz.h5"};
  m.labels = {"sim", "exp"};
  return m;
}

// A velocity profile with a NaN (an empty bin) and a NaN error (one block only).
StatsTable profile() {
  StatsTable t;
  t.path = "inputs/sim/velocity_profile";
  t.description = "v_x(y) in 80 d < x < 100 d, block bootstrap over time";
  t.add("y", "d", {0.25, 0.75, 1.25, 1.75});
  t.add("vx", "d/tau", {-0.01, -0.0372, kNaN, -0.0756});
  t.add("vx_err", "d/tau", {0.001, 0.002, kNaN, kNaN});
  t.add("count", "1", {10, 2000, 0, 1});
  t.text["region"] = "80 < x < 100, 0 < y < 14, 20 < z < 40";
  t.text["method"] = "block bootstrap over time: 20 blocks of 30 tau, 200 resamples";
  t.numbers["bin"] = 0.5;
  t.numbers["frames"] = 301;
  return t;
}

StatsTable unavailable() {
  StatsTable t;
  t.path = "inputs/exp/density";
  t.description = "number density n(y)";
  t.available = false;
  t.unavailable_reason = "the file measures x,z only (laser sheet at y = 3.5 d)";
  t.text["region"] = "80 < x < 100";
  return t;
}

void expect_same(const StatsTable& a, const StatsTable& b) {
  EXPECT_EQ(a.path, b.path);
  EXPECT_EQ(a.description, b.description);
  EXPECT_EQ(a.available, b.available);
  EXPECT_EQ(a.unavailable_reason, b.unavailable_reason);
  EXPECT_EQ(a.text, b.text);
  ASSERT_EQ(a.numbers.size(), b.numbers.size());
  for (const auto& [k, v] : a.numbers) {
    ASSERT_TRUE(b.numbers.count(k)) << k;
    if (std::isnan(v))
      EXPECT_TRUE(std::isnan(b.numbers.at(k))) << k;
    else
      EXPECT_EQ(v, b.numbers.at(k)) << k;
  }
  ASSERT_EQ(a.columns.size(), b.columns.size()) << a.path;
  for (std::size_t i = 0; i < a.columns.size(); ++i) {
    const auto &ca = a.columns[i], &cb = b.columns[i];
    EXPECT_EQ(ca.name, cb.name);  // in the order written
    EXPECT_EQ(ca.unit, cb.unit);
    ASSERT_EQ(ca.values.size(), cb.values.size()) << ca.name;
    for (std::size_t k = 0; k < ca.values.size(); ++k) {
      if (std::isnan(ca.values[k]))
        EXPECT_TRUE(std::isnan(cb.values[k])) << ca.name << "[" << k << "]";
      else
        EXPECT_EQ(ca.values[k], cb.values[k]) << ca.name << "[" << k << "]";  // float64: bit-equal
    }
  }
}

void write_file(const std::string& path, const std::vector<StatsTable>& tables,
                StatsMetadata m = metadata()) {
  StatsWriter w(path, std::move(m));
  for (const auto& t : tables) w.write(t);
  w.finish();
}

std::vector<char> bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

void put_bytes(const std::string& path, const std::vector<char>& b, std::size_t n) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(b.data(), static_cast<std::streamsize>(n));
}

}  // namespace

TEST(StatsFile, RoundTripOfTablesValuesUnitsAndAttributes) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5");
  StatsTable summary;  // a table without columns: attributes only
  summary.path = "/inputs/sim/summary";
  summary.description = "what the input is";
  summary.text["source"] = "simulation";
  summary.text["measured_axes"] = "xyz";
  summary.numbers["t0"] = 300;
  summary.numbers["t1"] = 900;
  summary.numbers["decay_x"] = kNaN;  // an undefined fit parameter
  StatsTable pdf;
  pdf.path = "inputs/sim/layer1/pdf_drop1";
  pdf.description = "PDF of displacements after 1 d of drop";
  pdf.text["unavailable_axes"] = "";
  pdf.numbers["drop"] = 1;
  for (const char* c : {"displacement", "px", "px_err"}) pdf.add(c, "1/d", std::vector<double>(101, 0.5));
  pdf.columns[0].unit = "d";
  StatsTable empty_columns = profile();  // columns with zero rows (a region without data) stay columns
  empty_columns.path = "inputs/sim/strips/strip1";
  for (auto& c : empty_columns.columns) c.values.clear();
  const std::vector<StatsTable> tables = {profile(), unavailable(), summary, pdf, empty_columns};
  write_file(path, tables);

  const StatsContent s = read_stats(path);
  EXPECT_EQ(s.schema_version, 1);
  EXPECT_EQ(s.metadata.configuration, metadata().configuration);
  EXPECT_EQ(s.metadata.inputs, metadata().inputs);
  EXPECT_EQ(s.metadata.labels, metadata().labels);
  EXPECT_EQ(s.metadata.software_version, std::string(granflow::version()));
  const std::string& c = s.metadata.created_utc;  // ISO 8601 UTC: YYYY-MM-DDTHH:MM:SSZ
  ASSERT_EQ(c.size(), 20u) << c;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const char want = i == 4 || i == 7 ? '-' : i == 10 ? 'T' : i == 13 || i == 16 ? ':' : i == 19 ? 'Z' : '0';
    if (want == '0')
      EXPECT_TRUE(c[i] >= '0' && c[i] <= '9') << c;
    else
      EXPECT_EQ(c[i], want) << c;
  }
  ASSERT_EQ(s.tables.size(), tables.size());
  for (std::size_t i = 1; i < s.tables.size(); ++i) EXPECT_LT(s.tables[i - 1].path, s.tables[i].path);
  for (StatsTable t : tables) {
    if (t.path.front() == '/') t.path.erase(0, 1);  // stored without the leading '/'
    const StatsTable* r = s.find(t.path);
    ASSERT_NE(r, nullptr) << t.path;
    expect_same(t, *r);
  }
  EXPECT_NE(s.find("/inputs/sim/summary"), nullptr);  // either spelling finds it
  EXPECT_EQ(s.find("inputs/sim"), nullptr);           // a parent group is not a table
  const StatsTable* u = s.find("inputs/exp/density");
  ASSERT_NE(u, nullptr);
  EXPECT_FALSE(u->available);
  EXPECT_TRUE(u->columns.empty());  // unavailable: no numbers at all, never zeros
  EXPECT_EQ(s.find("inputs/sim/velocity_profile")->find("vx")->values[1], -0.0372);
}

TEST(StatsFile, TablesNestInsideOtherTablesGroups) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5");
  StatsTable child = profile(), parent = profile();
  child.path = "inputs/sim/layer1/msd";
  parent.path = "inputs/sim/layer1";  // the parent group already exists when this table arrives
  write_file(path, {child, parent});
  const StatsContent s = read_stats(path);
  ASSERT_EQ(s.tables.size(), 2u);
  expect_same(parent, *s.find("inputs/sim/layer1"));
  expect_same(child, *s.find("inputs/sim/layer1/msd"));
}

TEST(StatsFile, ColumnsOfATableHaveEqualLengths) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5");
  StatsTable t = profile();
  t.columns[2].values.pop_back();
  {
    StatsWriter w(path, metadata());
    expect_input_error([&] { w.write(t); },
                       {path, "inputs/sim/velocity_profile", "vx_err", "3 values", "4 values", "column y"});
    w.write(profile());  // the writer stays usable after a refused table
    w.finish();
  }
  const StatsContent s = read_stats(path);
  ASSERT_EQ(s.tables.size(), 1u);
  expect_same(profile(), s.tables[0]);
}

TEST(StatsFile, RefusesDuplicatePathsAndCollisions) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5");
  StatsWriter w(path, metadata());
  w.write(profile());
  StatsTable again = profile();
  expect_input_error([&] { w.write(again); }, {path, "inputs/sim/velocity_profile", "written twice"});
  again.path = "/inputs/sim/velocity_profile/";  // same path, other spelling: refused as a bad path
  expect_input_error([&] { w.write(again); }, {path, "table path"});
  again.path = "/inputs/sim/velocity_profile";
  expect_input_error([&] { w.write(again); }, {"written twice"});
  again.path = "inputs/sim/velocity_profile/vx/deeper";  // inside a column dataset
  expect_input_error([&] { w.write(again); }, {"inside column dataset inputs/sim/velocity_profile/vx"});
  StatsTable clash = profile();  // a column where a table's group is
  clash.path = "inputs";
  clash.columns[0].name = "sim";
  expect_input_error([&] { w.write(clash); }, {"column sim", "collides with the group of table"});
  StatsTable twice = profile();
  twice.path = "inputs/other";
  twice.columns[1].name = "y";
  expect_input_error([&] { w.write(twice); }, {"column y", "appears twice"});
  StatsTable bad = profile();
  bad.path = "inputs/other";
  bad.columns[1].unit = "";
  expect_input_error([&] { w.write(bad); }, {"unit", "empty"});
  bad = profile();
  bad.path = "inputs/other";
  bad.text["available"] = "yes";
  expect_input_error([&] { w.write(bad); }, {"available", "reserved"});
  bad = unavailable();
  bad.add("y", "d", {0.0});  // an unavailable statistic never carries numbers
  expect_input_error([&] { w.write(bad); }, {"inputs/exp/density", "in an unavailable table"});
  bad = unavailable();
  bad.unavailable_reason.clear();
  expect_input_error([&] { w.write(bad); }, {"unavailable_reason", "empty"});
  for (const char* p : {"", "/", "a//b", "a/../b", "a/./b"}) {
    bad = profile();
    bad.path = p;
    expect_input_error([&] { w.write(bad); }, {path, "table path"});
  }
  StatsMetadata m = metadata();
  m.labels.pop_back();
  expect_input_error([&] { StatsWriter x(dir.file("other.h5"), m); }, {"1 labels for 2 inputs"});
  m.labels = {"sim", "sim"};
  expect_input_error([&] { StatsWriter x(dir.file("other.h5"), m); }, {"'sim' given twice"});
  EXPECT_FALSE(std::filesystem::exists(dir.file("other.h5.partial")));
  expect_input_error([&] { StatsWriter x(dir.file("no/such/dir/stats.h5"), metadata()); },
                     {"no/such/dir", "does not exist"});
}

TEST(StatsFile, WritesAtomically) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5"), partial = path + ".partial";
  {
    StatsWriter w(path, metadata());
    w.write(profile());
    EXPECT_FALSE(std::filesystem::exists(path));  // nothing at the final path until finish()
    EXPECT_TRUE(std::filesystem::exists(partial));
  }  // destroyed unfinished
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(partial));

  write_file(path, {profile()});
  const auto old_bytes = bytes_of(path);
  {
    StatsWriter w(path, metadata());  // a second run over the same output
    w.write(unavailable());
    EXPECT_EQ(bytes_of(path), old_bytes);  // the previous file stays intact meanwhile
    w.finish();
    EXPECT_FALSE(std::filesystem::exists(partial));
    EXPECT_THROW(w.write(profile()), RuntimeFailure);  // nothing after finish
  }
  const StatsContent s = read_stats(path);  // replaced by the new one
  ASSERT_EQ(s.tables.size(), 1u);
  EXPECT_EQ(s.tables[0].path, "inputs/exp/density");
}

TEST(StatsFile, LongStringsRoundTrip) {
  ScratchDir dir;
  const std::string path = dir.file("stats.h5");
  StatsMetadata m = metadata();
  std::string config;
  for (int i = 0; config.size() < 10000; ++i)
    config += "key_" + std::to_string(i) + ": [1.0, 2.0, 3.0]  # é\n";
  m.configuration = config;  // 10 kB of YAML with UTF-8
  m.inputs = {std::string(300, 'p') + ".h5", "b.h5"};
  StatsTable t = profile();
  t.text["method"] = std::string(100000, 'm');  // over HDF5's 64 KiB compact-attribute limit
  write_file(path, {t}, m);
  const StatsContent s = read_stats(path);
  EXPECT_EQ(s.metadata.configuration.size(), config.size());
  EXPECT_EQ(s.metadata.configuration, config);
  EXPECT_EQ(s.metadata.inputs, m.inputs);
  EXPECT_EQ(s.tables.at(0).text.at("method").size(), 100000u);
}

TEST(StatsFile, WorksWithoutMpi) {
  // gtest_main never initialises MPI: every test here writes and reads through the serial driver.
  int initialised = 1;
  MPI_Initialized(&initialised);
  EXPECT_EQ(initialised, 0);
}

TEST(StatsFile, RefusesOtherFiles) {
  ScratchDir dir;
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  expect_input_error([&] { read_stats(dir.file("missing.h5")); }, {"missing.h5", "does not exist"});
  expect_input_error([&] { read_stats(dir.path().string()); }, {"is a directory"});

  const std::string text = dir.file("text.h5");
  put_bytes(text, std::vector<char>(2000, 'x'), 2000);
  expect_input_error([&] { read_stats(text); }, {text, "not an HDF5 file", "granflow.stats"});

  // A granflow trajectory file: HDF5, but another schema.
  const std::string traj = dir.file("trajectories.h5");
  Metadata tm = test::simulation_metadata();
  write_trajectories(traj, tm, test::sample_frames(tm, 2, 3));
  expect_input_error([&] { read_stats(traj); },
                     {traj, "attribute schema", "'granflow.trajectories'", "granflow.stats"});

  // An HDF5 file without any schema attribute.
  const std::string plain = dir.file("plain.h5");
  H5Fclose(H5Fcreate(plain.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
  expect_input_error([&] { read_stats(plain); }, {plain, "attribute schema", "missing"});

  // A newer schema version.
  const std::string newer = dir.file("newer.h5");
  write_file(newer, {profile()});
  {
    hid_t f = H5Fopen(newer.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    hid_t a = H5Aopen(f, "schema_version", H5P_DEFAULT);
    const std::int64_t two = 2;
    H5Awrite(a, H5T_NATIVE_INT64, &two);
    H5Aclose(a);
    H5Fclose(f);
  }
  expect_input_error([&] { read_stats(newer); }, {newer, "schema_version", "2", "upgrade granflow"});
}

TEST(StatsFile, RefusesTruncatedAndDamagedFiles) {
  ScratchDir dir;
  const std::string good = dir.file("good.h5");
  write_file(good, {profile(), unavailable()});
  const auto b = bytes_of(good);
  ASSERT_GT(b.size(), 2000u);
  // Truncated at several lengths: every one refused with an InputError naming the file, none crashes.
  for (double frac : {0.1, 0.5, 0.9, 0.99}) {
    const std::string cut = dir.file("cut.h5");
    put_bytes(cut, b, static_cast<std::size_t>(frac * static_cast<double>(b.size())));
    expect_input_error([&] { read_stats(cut); }, {cut});
  }
  const std::string cut = dir.file("half.h5");
  put_bytes(cut, b, b.size() / 2);
  expect_input_error([&] { read_stats(cut); }, {cut, "truncated"});

  // A column listed but gone, and a table whose `available` is not 0/1 (damaged by another tool).
  const std::string damaged = dir.file("damaged.h5");
  write_file(damaged, {profile()});
  {
    hid_t f = H5Fopen(damaged.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    H5Ldelete(f, "inputs/sim/velocity_profile/vx_err", H5P_DEFAULT);
    H5Fclose(f);
  }
  expect_input_error([&] { read_stats(damaged); }, {damaged, "column vx_err", "missing"});
  write_file(damaged, {profile()});
  {
    hid_t f = H5Fopen(damaged.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    hid_t g = H5Gopen2(f, "inputs/sim/velocity_profile", H5P_DEFAULT);
    hid_t a = H5Aopen(g, "available", H5P_DEFAULT);
    const std::int64_t seven = 7;
    H5Awrite(a, H5T_NATIVE_INT64, &seven);
    H5Aclose(a), H5Gclose(g), H5Fclose(f);
  }
  expect_input_error([&] { read_stats(damaged); }, {damaged, "attribute available", "7", "0 or 1"});
}
