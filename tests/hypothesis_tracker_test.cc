// The Localize session's belief over placements (core/pipeline/hypothesis_tracker.h).
#include "core/pipeline/hypothesis_tracker.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstddef>
#include <functional>
#include <vector>

namespace mapalign {
namespace {

Hypothesis At(double x, double probability) {
  Hypothesis h;
  h.T_map_submap = Eigen::Translation3d(x, 0.0, 0.0) * Eigen::Isometry3d::Identity();
  h.confidence = probability;
  return h;
}

HypothesisTrackerParams Independent() {
  HypothesisTrackerParams p;
  p.new_data_exponent = 0.0;  // every alignment counts fully
  return p;
}

TEST(HypothesisTracker, FirstUpdateIsTheAlignmentsAnswer) {
  HypothesisTracker t;
  EXPECT_DOUBLE_EQ(t.none(), 1.0);
  EXPECT_TRUE(t.Belief().empty());
  t.Update({At(0, 0.6), At(50, 0.1)}, 1.0);
  const auto b = t.Belief();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_NEAR(b[0].probability, 0.6, 1e-9);
  EXPECT_NEAR(b[1].probability, 0.1, 1e-9);
  EXPECT_NEAR(t.none(), 0.3, 1e-9);
}

TEST(HypothesisTracker, ConsistentAnswersReinforceEachOther) {
  HypothesisTracker t(Independent());
  t.Update({At(0, 0.6)}, 1.0);
  t.Update({At(0.5, 0.6)}, 0.5);  // the same placement, half a metre on (drift)
  auto b = t.Belief();
  ASSERT_EQ(b.size(), 1u);
  EXPECT_NEAR(b[0].probability, 0.36 / (0.36 + 0.16), 1e-9);
  EXPECT_EQ(b[0].updates, 2);
  EXPECT_NEAR(b[0].T_map_odom.translation().x(), 0.5, 1e-12) << "follows the latest pose";
  t.Update({At(1.0, 0.6)}, 0.33);
  EXPECT_GT(t.Belief()[0].probability, 0.75);
}

TEST(HypothesisTracker, ADependentAlignmentCountsLess) {
  HypothesisTrackerParams p;
  p.new_data_exponent = 1.0;
  HypothesisTracker t(p);
  t.Update({At(0, 0.6)}, 0.0);  // the first counts fully whatever it is told
  EXPECT_NEAR(t.Belief()[0].probability, 0.6, 1e-9);
  t.Update({At(0, 0.6)}, 0.0);  // nothing new: hardly any weight
  EXPECT_NEAR(t.Belief()[0].probability, 0.6, 1e-3);
  t.Update({At(0, 0.6)}, 0.5);  // half new: weight 0.5
  const double a = 0.6 * std::sqrt(0.6), n = 0.4 * std::sqrt(0.4);
  EXPECT_NEAR(t.Belief()[0].probability, a / (a + n), 1e-3);
}

TEST(HypothesisTracker, TwoEqualPlacementsStayHalfEach) {
  HypothesisTracker t(Independent());
  for (int i = 0; i < 5; ++i) t.Update({At(0, 0.5), At(200, 0.49)}, 1.0);
  const auto b = t.Belief();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_GT(b[1].probability, 0.3);
  EXPECT_LE(b[0].probability + b[1].probability, 1.0 + 1e-12);
  // The same leader five times running: repetition does not settle a tie.
  EXPECT_FALSE(b[0].stable);
  EXPECT_FALSE(b[1].stable);
}

TEST(HypothesisTracker, APlacementThatStaysPutIsShownSure) {
  // An airborne map's right answer: always first, but at 0.02 (the alignment is not sure); its
  // pose moves 0.3 m an update (drift, a growing sub-map). The Bayes belief stays low.
  HypothesisTracker t;  // the defaults: 4 alignments running, within 1.01 m / 2.39 deg
  for (int i = 0; i < 3; ++i) {
    t.Update({At(0.3 * i, 0.02), At(80, 0.005)}, 0.3);
    EXPECT_FALSE(t.Belief()[0].stable) << i;
    EXPECT_LT(t.Belief()[0].probability, 0.1) << i;
  }
  t.Update({At(0.9, 0.02), At(120, 0.008)}, 0.3);
  auto b = t.Belief();
  ASSERT_EQ(b.size(), 3u);
  EXPECT_TRUE(b[0].stable);
  EXPECT_NEAR(b[0].T_map_odom.translation().x(), 0.9, 1e-12);
  EXPECT_DOUBLE_EQ(b[0].probability, 0.97);
  double total = t.none();
  for (const auto& h : b) total += h.probability;
  EXPECT_NEAR(total, 1.0, 1e-9) << "the others and none make room";
  EXPECT_FALSE(b[1].stable);
  EXPECT_LT(b[1].probability, 0.03);

  // It moves 2 m: no longer within the gate of the earlier ones.
  t.Update({At(2.9, 0.02)}, 0.3);
  b = t.Belief();
  EXPECT_FALSE(b[0].stable);
  EXPECT_LT(b[0].probability, 0.5);

  // Off: the Bayes belief as it is.
  HypothesisTrackerParams off;
  off.stable_alignments = 0;
  HypothesisTracker u(off);
  for (int i = 0; i < 6; ++i) u.Update({At(0.3 * i, 0.02)}, 0.3);
  EXPECT_FALSE(u.Belief()[0].stable);
  EXPECT_LT(u.Belief()[0].probability, 0.1);
}

TEST(HypothesisTracker, AStablePlacementMustLeadEveryAlignmentByTheMargin) {
  HypothesisTracker t;
  t.Update({At(0, 0.02), At(80, 0.005)}, 0.3);
  t.Update({At(0, 0.02), At(80, 0.015)}, 0.3);  // the second is within 2x
  t.Update({At(0, 0.02), At(80, 0.005)}, 0.3);
  t.Update({At(0, 0.02), At(80, 0.005)}, 0.3);
  EXPECT_FALSE(t.Belief()[0].stable);
  t.Update({At(0, 0.02), At(80, 0.005)}, 0.3);  // the last four: the one within 2x among them
  EXPECT_FALSE(t.Belief()[0].stable);
  t.Update({At(0, 0.02), At(80, 0.005)}, 0.3);  // four leading alignments running
  EXPECT_TRUE(t.Belief()[0].stable);
  t.Update({}, 0.3);  // an alignment that finds nothing breaks the run
  EXPECT_FALSE(t.Belief()[0].stable);
}

TEST(HypothesisTracker, AWrongEarlyLeaderIsReplaced) {
  HypothesisTracker t(Independent());
  t.Update({At(40, 0.6)}, 1.0);  // wrong, and the only answer
  t.Update({At(0, 0.7)}, 1.0);   // the right one appears; the first is not listed again
  t.Update({At(0, 0.7)}, 1.0);
  const auto b = t.Belief();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_NEAR(b[0].T_map_odom.translation().x(), 0.0, 1e-12);
  EXPECT_GT(b[0].probability, 0.5);
  EXPECT_LT(b[1].probability, 0.2);
}

TEST(HypothesisTracker, AnAlignmentThatFindsNothingSaysNothing) {
  // Its "none of these" covers every placement it did not list, the tracked one too.
  HypothesisTracker t(Independent());
  t.Update({At(0, 0.6)}, 1.0);
  t.Update({}, 1.0);
  EXPECT_NEAR(t.Belief()[0].probability, 0.6, 1e-9);
  // One that lists another placement takes belief from the unlisted one.
  t.Update({At(30, 0.5)}, 1.0);
  const auto b = t.Belief();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_NEAR(b[0].probability, 0.6 * 0.5 / (0.6 * 0.5 + 0.4 * 0.5 + 0.4 * 0.5), 1e-9);
}

TEST(HypothesisTracker, KeepsAtMostMaxTracks) {
  HypothesisTrackerParams p = Independent();
  p.max_tracks = 2;
  HypothesisTracker t(p);
  t.Update({At(0, 0.3), At(10, 0.2), At(20, 0.1)}, 1.0);
  const auto b = t.Belief();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_NEAR(t.none(), 0.5, 1e-9) << "the dropped track's belief goes to none";
}

TEST(HypothesisTracker, ValidateRefusesBadParameters) {
  EXPECT_TRUE(HypothesisTracker::Validate({}).ok());
  // Each one bad parameter on the defaults.
  const std::vector<std::function<void(HypothesisTrackerParams&)>> bad = {
      [](HypothesisTrackerParams& p) { p.new_data_exponent = 1.5; },
      [](HypothesisTrackerParams& p) { p.match_translation = 0.0; },
      [](HypothesisTrackerParams& p) { p.max_tracks = 0; },
      [](HypothesisTrackerParams& p) { p.stable_alignments = -1; },
      [](HypothesisTrackerParams& p) { p.stable_probability = 1.0; },
      [](HypothesisTrackerParams& p) { p.stable_margin = 0.5; },
      [](HypothesisTrackerParams& p) { p.stable_translation = std::nan(""); },
  };
  for (std::size_t i = 0; i < bad.size(); ++i) {
    HypothesisTrackerParams p;
    bad[i](p);
    EXPECT_EQ(HypothesisTracker::Validate(p).code(), absl::StatusCode::kInvalidArgument) << i;
  }
  HypothesisTrackerParams off;
  off.stable_translation = std::nan("");
  off.stable_alignments = 0;  // off: the gate is not read
  EXPECT_TRUE(HypothesisTracker::Validate(off).ok());
}

}  // namespace
}  // namespace mapalign
