// Calibration (pixels/frames -> d/tau) and the import of trackpy-style CSV trajectories.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "TestSupport.hpp"
#include "granflow/tracking/Calibration.hpp"
#include "granflow/tracking/TrackedCsv.hpp"

using namespace granflow;
using namespace granflow::tracking;
using granflow::test::expect_input_error;
using granflow::test::ScratchDir;

TEST(Calibration, PaperTimeUnitWithBuoyancy) {
  // Paper II A: d = 1 mm glass (2500 kg/m^3) in a 1000 kg/m^3 fluid: g_eff = 0.6 g.
  const double tau = tau_seconds(1e-3, 9.81, 1000, 2500);
  EXPECT_NEAR(tau, std::sqrt(1e-3 / (9.81 * 0.6)), 1e-15);
  EXPECT_NEAR(tau, 0.013034, 1e-6);
  // 60 Hz camera: 1 / (60 Hz * 0.0130344 s) = 1.278671 tau per frame.
  EXPECT_NEAR(Calibration::interval_from_fps(60, tau), 1.278671, 1e-6);
  expect_input_error([] { tau_seconds(1e-3, 9.81, 2500, 1000); }, {"rho_fluid", "grains must sink"});
}

TEST(Calibration, PixelsToPhysicalAxes) {
  Calibration c;
  c.px_per_d = 20;
  c.frame_interval_tau = 0.5;
  c.sheet = {2.3, 0.1};
  c.tau_seconds = 0.013;
  c.origin_row = 100, c.origin_col = 40;
  c.x_at_origin = 90, c.h_at_origin = 25;
  auto p = c.to_physical(80, 60);  // 20 px above and 20 px right of the origin
  EXPECT_DOUBLE_EQ(p[0], 91.0);
  EXPECT_DOUBLE_EQ(p[1], 26.0);
  c.rows_downward = false;
  c.columns_reversed = true;
  p = c.to_physical(80, 60);
  EXPECT_DOUBLE_EQ(p[0], 89.0);
  EXPECT_DOUBLE_EQ(p[1], 24.0);
  EXPECT_DOUBLE_EQ(c.time_of_frame(6), 3.0);
  c.px_per_d = 0;
  expect_input_error([&] { c.check("cal"); }, {"px_per_d", "> 0"});
}

TEST(TrackedCsv, ImportsTrackpyColumns) {
  ScratchDir d;
  // pandas to_csv of a trackpy table: unnamed index first, rows in arbitrary order.
  std::ofstream(d.file("t.csv")) << ",y,x,mass,size,ecc,signal,raw_mass,ep,frame,particle\n"
                                    "0,100.0,40.0,500,2.1,0.1,30,900,0.05,0,5\n"
                                    "1,120.0,80.0,450,2.0,0.1,29,880,0.10,0,2\n"
                                    "2,101.0,40.5,510,2.1,0.1,31,905,0.04,2,5\n";
  Calibration c;
  c.px_per_d = 20;
  c.frame_interval_tau = 0.25;
  c.sheet = {1.41, 0.1};
  c.tau_seconds = 0.013;
  c.origin_row = 100, c.origin_col = 40;
  c.x_at_origin = 90, c.h_at_origin = 30;
  auto t = read_tracked_csv(d.file("t.csv"), c);
  EXPECT_EQ(t.metadata.source, schema::Source::Experiment);
  EXPECT_EQ(t.metadata.axes, schema::Axes::XZ);
  EXPECT_TRUE(t.metadata.fields.uncertainty);
  EXPECT_TRUE(t.metadata.fields.quality);
  ASSERT_EQ(t.frames.size(), 2u);  // frame 1 missing: a gap, not an empty frame
  EXPECT_EQ(t.frames[0].index, 0);
  EXPECT_EQ(t.frames[1].index, 2);
  EXPECT_DOUBLE_EQ(t.frames[1].time, 0.5);
  ASSERT_EQ(t.frames[0].id, (std::vector<std::int64_t>{2, 5}));
  EXPECT_DOUBLE_EQ(t.frames[0].position[0], 89.0);  // particle 2: row 120 -> 1 d below
  EXPECT_DOUBLE_EQ(t.frames[0].position[1], 32.0);  // column 80 -> 2 d along z
  EXPECT_FLOAT_EQ(t.frames[0].uncertainty[0], 0.10f / 20);
  EXPECT_FLOAT_EQ(t.frames[0].quality[1], 500.0f);
  EXPECT_NE(std::find(t.ignored_columns.begin(), t.ignored_columns.end(), "(unnamed index)"),
            t.ignored_columns.end());
}

TEST(TrackedCsv, RefusesMalformedRows) {
  ScratchDir d;
  Calibration c;
  c.frame_interval_tau = 1;
  c.sheet = {1, 0.1};
  c.tau_seconds = 0.013;
  std::ofstream(d.file("a.csv")) << "frame,particle,x\n0,1,2\n";
  expect_input_error([&] { read_tracked_csv(d.file("a.csv"), c); }, {"a.csv", "line 1", "no 'y' column"});
  std::ofstream(d.file("b.csv")) << "frame,particle,x,y\n0,1,2,3\n0,1,nan,3\n";
  expect_input_error([&] { read_tracked_csv(d.file("b.csv"), c); },
                     {"b.csv", "line 3", "column x", "finite"});
  std::ofstream(d.file("c.csv")) << "frame,particle,x,y\n0,1,2,3\n0,1,4,3\n";
  expect_input_error([&] { read_tracked_csv(d.file("c.csv"), c); }, {"c.csv", "particle 1 twice in frame 0"});
  std::ofstream(d.file("e.csv")) << "frame,particle,x,y\n1.5,1,2,3\n";
  expect_input_error([&] { read_tracked_csv(d.file("e.csv"), c); }, {"e.csv", "column frame", "an integer"});
  std::ofstream(d.file("f.csv")) << "frame,particle,x,y\n0,1,2\n";
  expect_input_error([&] { read_tracked_csv(d.file("f.csv"), c); }, {"f.csv", "line 2", "3 values"});
  expect_input_error([&] { read_tracked_csv(d.file("none.csv"), c); }, {"none.csv", "cannot be opened"});
}
