// The LAMMPS text-dump reader on hand-written dumps: column layouts, unit scaling, and malformed input.
#include <gtest/gtest.h>

#include <fstream>

#include "TestSupport.hpp"
#include "granflow/schema/LammpsDump.hpp"

using namespace granflow;
using namespace granflow::schema;
using granflow::test::expect_input_error;
using granflow::test::ScratchDir;

namespace {
std::string write(const ScratchDir& d, const std::string& name, const std::string& text) {
  std::ofstream(d.file(name)) << text;
  return d.file(name);
}

const char* kTwoFrames =
    "ITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n0 10\n-1 1\n0 4\n"
    "ITEM: ATOMS id type xs ys zs vx vy vz radius\n"
    "7 1 0.5 0.5 0.25 1 2 3 0.5\n"
    "3 1 0.1 0.0 1.0 -1 0 0 0.6\n"
    "ITEM: TIMESTEP\n200\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n0 10\n-1 1\n0 4\n"
    "ITEM: ATOMS id type xs ys zs vx vy vz radius\n"
    "3 1 0.2 0.5 0.5 0 0 0 0.6\n";
}  // namespace

TEST(LammpsDump, ScaledCoordinatesUnitsAndSorting) {
  ScratchDir d;
  auto f = write(d, "dump.txt", kTwoFrames);
  LammpsDumpOptions o;
  o.dt_tau = 1e-4;
  o.length_per_d = 2.0;  // LAMMPS lengths are half-diameters here
  o.time_per_tau = 4.0;
  Fields fields;
  LammpsDumpColumns cols;
  auto frames = read_lammps_dumps({f}, o, fields, cols);
  EXPECT_EQ(cols.position_kind, "xs ys zs");
  EXPECT_TRUE(fields.velocity);
  EXPECT_TRUE(fields.diameter);
  EXPECT_FALSE(fields.angular_velocity);
  EXPECT_EQ(cols.ignored, std::vector<std::string>{"type"});
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].index, 100);
  EXPECT_DOUBLE_EQ(frames[0].time, 100 * 1e-4);
  EXPECT_DOUBLE_EQ(frames[1].time, 200 * 1e-4);
  ASSERT_EQ(frames[0].id, (std::vector<std::int64_t>{3, 7}));  // sorted by id
  // id 3: xs 0.1 of [0,10] = 1, ys 0 of [-1,1] = -1, zs 1 of [0,4] = 4; /2 for d
  EXPECT_DOUBLE_EQ(frames[0].position[0], 0.5);
  EXPECT_DOUBLE_EQ(frames[0].position[1], -0.5);
  EXPECT_DOUBLE_EQ(frames[0].position[2], 2.0);
  // velocity (L/T) -> d/tau: * time_per_tau / length_per_d = * 2
  EXPECT_DOUBLE_EQ(frames[0].velocity[0], -2.0);
  EXPECT_DOUBLE_EQ(frames[0].velocity[3 + 2], 6.0);
  EXPECT_DOUBLE_EQ(frames[0].diameter[0], 0.6);  // 2 r / length_per_d
}

TEST(LammpsDump, FrozenTypesBecomeFrozenFlags) {
  ScratchDir d;
  auto f = write(d, "frozen.txt",
                 "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS ff ff ff\n0 10\n0 10\n0 10\n"
                 "ITEM: ATOMS id type x y z\n5 2 1 0.5 1\n4 1 2 3 4\n9 3 1 0.4 2\n");
  LammpsDumpOptions o;
  o.dt_tau = 1e-4;
  o.frozen_types = {2, 3};
  Fields fields;
  LammpsDumpColumns cols;
  auto frames = read_lammps_dumps({f}, o, fields, cols);
  EXPECT_TRUE(fields.flags);
  EXPECT_TRUE(cols.frozen_from_type);
  EXPECT_TRUE(cols.ignored.empty());
  ASSERT_EQ(frames.size(), 1u);
  ASSERT_EQ(frames[0].id, (std::vector<std::int64_t>{4, 5, 9}));
  EXPECT_EQ(frames[0].flags, (std::vector<std::uint8_t>{0, kFrozen, kFrozen}));

  // Without frozen types: no flags field, the type column ignored.
  Fields plain;
  LammpsDumpOptions no_types;
  no_types.dt_tau = 1e-4;
  auto unflagged = read_lammps_dumps({f}, no_types, plain, cols);
  EXPECT_FALSE(plain.flags);
  EXPECT_TRUE(unflagged[0].flags.empty());

  // Frozen types asked for, but the dump has no type column: an error naming the file and what is needed.
  auto g = write(d, "notype.txt",
                 "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n0 10\n0 10\n0 10\n"
                 "ITEM: ATOMS id x y z\n1 1 2 3\n");
  expect_input_error([&] { read_lammps_dumps({g}, o, fields, cols); }, {"notype.txt", "type column"});
}

TEST(LammpsDump, TimeItemAndUnitsItem) {
  ScratchDir d;
  auto f = write(d, "t.txt",
                 "ITEM: UNITS\nlj\nITEM: TIME\n0.25\nITEM: TIMESTEP\n2500\nITEM: NUMBER OF ATOMS\n1\n"
                 "ITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ATOMS id x y z omegax omegay omegaz\n1 0.5 "
                 "0.5 0.5 1 2 3\n");
  Fields fields;
  LammpsDumpColumns cols;
  auto frames = read_lammps_dumps({f}, {}, fields, cols);  // no dt needed: ITEM: TIME
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_DOUBLE_EQ(frames[0].time, 0.25);
  EXPECT_TRUE(fields.angular_velocity);
  EXPECT_EQ(frames[0].angular_velocity, (std::vector<double>{1, 2, 3}));
}

TEST(LammpsDump, MalformedInputNamesFileAndLine) {
  ScratchDir d;
  Fields fields;
  LammpsDumpColumns cols;
  LammpsDumpOptions o;
  o.dt_tau = 1e-4;
  std::string s = kTwoFrames;
  auto truncated = write(d, "trunc.txt", s.substr(0, s.rfind('\n', s.size() - 2) + 1));  // last line cut
  expect_input_error([&] { read_lammps_dumps({truncated}, o, fields, cols); },
                     {"trunc.txt", "line 20", "0 of 1 atoms", "truncated"});
  auto bad_number = write(d, "num.txt", std::string(kTwoFrames).replace(s.find("0.25"), 4, "zz.z"));
  expect_input_error([&] { read_lammps_dumps({bad_number}, o, fields, cols); },
                     {"num.txt", "line 10", "'zz.z' in column zs", "a finite number"});
  auto no_id = write(d, "noid.txt",
                     "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n0\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
                     "ITEM: ATOMS type x y z\n");
  expect_input_error([&] { read_lammps_dumps({no_id}, o, fields, cols); }, {"noid.txt", "no 'id' column"});
  auto not_dump = write(d, "x.txt", "hello\n");
  expect_input_error([&] { read_lammps_dumps({not_dump}, o, fields, cols); },
                     {"x.txt", "line 1", "ITEM: TIMESTEP"});
  auto empty = write(d, "empty.txt", "");
  expect_input_error([&] { read_lammps_dumps({empty}, o, fields, cols); }, {"empty.txt", "is empty"});
  auto good = write(d, "good.txt", kTwoFrames);
  expect_input_error([&] { read_lammps_dumps({good}, {}, fields, cols); }, {"no ITEM: TIME", "--dt"});
  // The same file twice: timesteps do not increase.
  expect_input_error(
      [&] {
        read_lammps_dumps({good, good}, o, fields, cols);
      },
      {"timestep 100", "increasing timesteps"});
  expect_input_error([&] { read_lammps_dumps({d.file("missing.txt")}, o, fields, cols); },
                     {"missing.txt", "cannot be opened"});
}
