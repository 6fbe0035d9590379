// The YAML configurations besides scenes (tracking, render, compare) read through the same schema::YamlMap:
// a duplicate key, a key that is not a name or a value of the wrong type is refused naming the file, the
// line, the key, the value and what is allowed (issue 16; the scene's own cases are in test_scene.cpp).
#include <gtest/gtest.h>

#include "TestSupport.hpp"
#include "granflow/compare/Analysis.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow;
using granflow::test::expect_input_error;

namespace {
const std::string kCalibration =
    "calibration:\n"
    "  px_per_d: 20\n"
    "  frame_interval_tau: 0.25\n"
    "  sheet_y: 1.4\n"
    "  sheet_thickness: 0.1\n"
    "  tau_seconds: 0.0129\n";
}  // namespace

TEST(ConfigYaml, TrackingConfigurationRefusesDuplicatesAndOddKeys) {
  EXPECT_EQ(tracking::parse_tracking_config(kCalibration, "t.yaml").calibration.px_per_d, 20);
  // Before: the first px_per_d (20) was silently kept.
  expect_input_error(
      [] { tracking::parse_tracking_config(kCalibration + "  px_per_d: 40\n", "t.yaml"); },
      {"t.yaml: line 7, calibration.px_per_d", "is given twice, on line 2 ('20') and on line 7 ('40')"});
  expect_input_error(
      [] { tracking::parse_tracking_config(kCalibration + "link: {memory: 2, memory: 3}\n", "t.yaml"); },
      {"t.yaml: line 7, link.memory", "given twice, on line 7 column 8 ('2') and on line 7 column 19 ('3')"});
  // Before: yaml-cpp's "bad conversion" escaped (exit 1, no file named).
  expect_input_error([] { tracking::parse_tracking_config(kCalibration + "{a: 1}: 2\n", "t.yaml"); },
                     {"t.yaml: line 7, (top level): has a key that is not a name: '{a: 1}'"});
  expect_input_error(
      [] { tracking::parse_tracking_config(kCalibration + "link: {memory: [1, 2]}\n", "t.yaml"); },
      {"t.yaml: line 7, link.memory", "'[1, 2]' is not a whole number"});
}

TEST(ConfigYaml, RenderConfigurationRefusesDuplicatesAndOddKeys) {
  EXPECT_EQ(tracking::parse_render_config("imaging: {rows: 10}\n", "r.yaml").imaging.rows, 10);
  expect_input_error([] { tracking::parse_render_config("imaging:\n  rows: 10\n  rows: 20\n", "r.yaml"); },
                     {"r.yaml: line 3, imaging.rows", "on line 2 ('10') and on line 3 ('20')"});
  expect_input_error([] { tracking::parse_render_config("imaging: {rows: 10}\n[x]: 1\n", "r.yaml"); },
                     {"r.yaml: line 2", "has a key that is not a name: '[x]'"});
}

TEST(ConfigYaml, CompareConfigurationRefusesDuplicatesAndOddKeys) {
  EXPECT_EQ(compare::parse_compare_config("window: [100, 200]\n", "c.yaml").window.lo, 100);
  expect_input_error(
      [] { compare::parse_compare_config("window: [100, 200]\nwindow: [300, 900]\n", "c.yaml"); },
      {"c.yaml: line 2, window", "on line 1 ('[100, 200]') and on line 2 ('[300, 900]')"});
  expect_input_error(
      [] { compare::parse_compare_config("bootstrap:\n  blocks: 10\n  blocks: 30\n", "c.yaml"); },
      {"c.yaml: line 3, bootstrap.blocks", "on line 2 ('10') and on line 3 ('30')"});
  expect_input_error([] { compare::parse_compare_config("[1, 2]: 3\n", "c.yaml"); },
                     {"c.yaml: line 1, (top level): has a key that is not a name: '[1, 2]'"});
  expect_input_error([] { compare::parse_compare_config("bootstrap: {blocks: many}\n", "c.yaml"); },
                     {"c.yaml: line 1, bootstrap.blocks", "'many' is not a whole number"});
}
