// TruthScorer's link score counts every detection: a link whose end is a duplicate or false detection
// (matched to no truth particle) is an incorrect link, so double detections linked into tracks of their own
// lower it.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "granflow/tracking/TruthScore.hpp"

using namespace granflow::tracking;

namespace {

// Two particles of radius 0.5 d (10 px at 20 px per d) drifting 1 px per frame along the rows, in a 100 x 100
// image: well inside, well separated.
std::vector<SheetTruth> truth_at(int k) {
  return {{7, 30.0 + k, 30.0, 0.5, 0.5}, {9, 30.0 + k, 70.0, 0.5, 0.5}};
}

}  // namespace

TEST(TruthScore, DoubleDetectionsLinkedIntoTracksOfTheirOwnAreIncorrectLinks) {
  // Each particle detected twice, the twin 0.3 px away; the tracker links the four detections into four
  // tracks (ids 1, 2 on the particles, 3, 4 on their twins) over 4 frames.
  TruthScorer scorer(20, 100, 100);
  for (int k = 0; k < 4; ++k) {
    const auto t = truth_at(k);
    const Detections det = {{t[0].row, t[0].col, 10, 0.01, 0.01, 20},
                            {t[1].row, t[1].col, 10, 0.01, 0.01, 20},
                            {t[0].row + 0.3, t[0].col, 10, 0.01, 0.01, 20},
                            {t[1].row, t[1].col - 0.3, 10, 0.01, 0.01, 20}};
    const std::vector<std::int64_t> ids = {1, 2, 3, 4};
    scorer.add(k, t, det, ids);
  }
  const TruthScore s = scorer.score();
  EXPECT_EQ(s.detections, 16);
  EXPECT_EQ(s.true_detections, 8);  // the twins are matched to nothing: precision 0.5
  EXPECT_DOUBLE_EQ(s.precision(), 0.5);
  // 3 frame pairs x 4 tracks = 12 links, of which the 6 between the particles' own detections are correct.
  // The old scorer counted only the links between matched detections: 6 of 6, link accuracy 1.
  EXPECT_EQ(s.links, 12);
  EXPECT_EQ(s.correct_links, 6);
  EXPECT_DOUBLE_EQ(s.link_accuracy(), 0.5);
  EXPECT_EQ(s.unmatched_links, 6);
  // Every true link is found.
  EXPECT_EQ(s.truth_links, 6);
  EXPECT_EQ(s.found_links, 6);
}

TEST(TruthScore, ALinkFromAParticleToAFalseDetectionIsIncorrect) {
  // One particle; in frame 1 the tracker's track 1 jumps to a false detection 8 px away (beyond the match
  // radius of 0.25 d = 5 px) and the particle starts track 2.
  TruthScorer scorer(20, 100, 100);
  const std::vector<SheetTruth> t0 = {{7, 50, 50, 0.5, 0.5}}, t1 = {{7, 50, 50, 0.5, 0.5}};
  scorer.add(0, t0, Detections{{50, 50, 10, 0.01, 0.01, 20}}, std::vector<std::int64_t>{1});
  scorer.add(1, t1, Detections{{50, 50, 10, 0.01, 0.01, 20}, {50, 58, 10, 0.01, 0.01, 20}},
             std::vector<std::int64_t>{2, 1});
  const TruthScore s = scorer.score();
  EXPECT_EQ(s.links, 1);  // track 1: particle -> false detection
  EXPECT_EQ(s.correct_links, 0);
  EXPECT_EQ(s.unmatched_links, 1);
  EXPECT_EQ(s.truth_links, 1);
  EXPECT_EQ(s.found_links, 0);  // the particle changed track
}

TEST(TruthScore, LinksAcrossAGapInFrameNumbersAreNotCounted) {
  TruthScorer scorer(20, 100, 100);
  const std::vector<SheetTruth> t = {{7, 50, 50, 0.5, 0.5}};
  scorer.add(0, t, Detections{{50, 50, 10, 0.01, 0.01, 20}, {50, 58, 10, 0.01, 0.01, 20}},
             std::vector<std::int64_t>{1, 2});
  scorer.add(2, t, Detections{{50, 50, 10, 0.01, 0.01, 20}, {50, 58, 10, 0.01, 0.01, 20}},
             std::vector<std::int64_t>{1, 2});
  EXPECT_EQ(scorer.score().links, 0);
}
