// The simulator's real-world effects: named effect sets, range offset and
// scale, and polling within the cycle.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <map>
#include <stdexcept>

#include "lprcal/simulate.h"

namespace lprcal {
namespace {

TEST(SimulateEffects, NamedSetsSetTheErrorFields) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 9;
  options.range_sigma_m = 0.05;
  ASSERT_TRUE(apply_effects("real", &options));
  EXPECT_DOUBLE_EQ(options.range_offset_m, 0.2);
  EXPECT_DOUBLE_EQ(options.range_scale, 1.002);
  EXPECT_DOUBLE_EQ(options.poll_share, 0.8);
  EXPECT_DOUBLE_EQ(options.multipath_fraction, 0.10);
  EXPECT_DOUBLE_EQ(options.gross_outlier_probability, 0.005);
  // Kind, seed and sigma are the caller's.
  EXPECT_EQ(options.kind, SiteKind::kHall);
  EXPECT_EQ(options.seed, 9u);
  EXPECT_DOUBLE_EQ(options.range_sigma_m, 0.05);
  ASSERT_TRUE(apply_effects("clean", &options));
  EXPECT_DOUBLE_EQ(options.range_offset_m, 0.0);
  EXPECT_DOUBLE_EQ(options.poll_share, 0.0);
  EXPECT_DOUBLE_EQ(options.multipath_fraction, 0.0);
  EXPECT_DOUBLE_EQ(options.gross_outlier_probability, 0.0);
  ASSERT_TRUE(apply_effects("default", &options));
  EXPECT_DOUBLE_EQ(options.multipath_fraction, SimulationOptions{}.multipath_fraction);
  EXPECT_FALSE(apply_effects("realistic", &options));
}

// Another noise draw of the same survey: the site, the truth, the cycles and
// which transponders answer in each stay; the ranges change.
TEST(SimulateEffects, ANoiseSeedRedrawsOnlyTheRanges) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 3;
  ASSERT_TRUE(apply_effects("real", &options));
  const Simulation own = simulate(options);
  options.noise_seed = options.seed;
  const Simulation same = simulate(options);
  options.noise_seed = 77;
  const Simulation other = simulate(options);
  ASSERT_EQ(own.drive.ranges.size(), same.drive.ranges.size());
  ASSERT_EQ(own.drive.ranges.size(), other.drive.ranges.size());
  ASSERT_EQ(own.truth.size(), other.truth.size());
  for (std::size_t i = 0; i < own.truth.size(); ++i) {
    EXPECT_EQ(own.truth[i].x_m, other.truth[i].x_m);
    EXPECT_EQ(own.truth[i].y_m, other.truth[i].y_m);
  }
  std::size_t differing = 0;
  for (std::size_t i = 0; i < own.drive.ranges.size(); ++i) {
    EXPECT_EQ(own.drive.ranges[i].range_m, same.drive.ranges[i].range_m);
    EXPECT_EQ(own.drive.ranges[i].cycle, other.drive.ranges[i].cycle);
    EXPECT_EQ(own.drive.ranges[i].transponder, other.drive.ranges[i].transponder);
    differing += own.drive.ranges[i].range_m != other.drive.ranges[i].range_m ? 1 : 0;
  }
  EXPECT_GT(differing, own.drive.ranges.size() * 9 / 10);
}

TEST(SimulateEffects, RefusesNonsenseOptions) {
  SimulationOptions options;
  options.range_scale = 1.5;
  EXPECT_THROW(simulate(options), std::invalid_argument);
  options = SimulationOptions{};
  options.poll_share = 1.0;
  EXPECT_THROW(simulate(options), std::invalid_argument);
  options = SimulationOptions{};
  options.range_offset_m = std::nan("");
  EXPECT_THROW(simulate(options), std::invalid_argument);
}

// Same seed with and without offset and scale: the same draws, so every range
// that is not a gross error becomes scale * range + offset (to the rounding).
TEST(SimulateEffects, OffsetAndScaleApplyToEveryNonGrossRange) {
  SimulationOptions plain;
  plain.kind = SiteKind::kSeed;
  plain.seed = 4;
  SimulationOptions biased = plain;
  biased.range_offset_m = 0.2;
  biased.range_scale = 1.002;
  const Simulation a = simulate(plain);
  const Simulation b = simulate(biased);
  ASSERT_EQ(a.drive.ranges.size(), b.drive.ranges.size());
  EXPECT_EQ(a.site.range_offset, RangeOffsetModel::kNone);
  EXPECT_FALSE(a.site.range_scale);
  EXPECT_EQ(b.site.range_offset, RangeOffsetModel::kGlobal);
  EXPECT_TRUE(b.site.range_scale);
  int shifted = 0;
  int unchanged = 0;
  for (std::size_t i = 0; i < a.drive.ranges.size(); ++i) {
    const double before = a.drive.ranges[i].range_m;
    const double after = b.drive.ranges[i].range_m;
    if (before == after) {
      ++unchanged;  // a gross error or a unit error: drawn, not measured
      continue;
    }
    // Multipath (up to 4 m) is added after the scale: 0.002 * 4 m of slack.
    EXPECT_NEAR(after - before, 0.2 + 0.002 * before, 0.0101) << "range " << i;
    ++shifted;
  }
  EXPECT_GT(shifted, 99 * static_cast<int>(a.drive.ranges.size()) / 100);
  EXPECT_LT(unchanged, static_cast<int>(a.drive.ranges.size()) / 100);
}

// Polled one after another: each range of a cycle has its own instant, later
// in id order, within the cycle's period; the first is at the cycle's instant
// and measured from the same place as without polling, the others from where
// the antenna has moved to.
TEST(SimulateEffects, PollingGivesEachRangeItsOwnInstantAndPlace) {
  SimulationOptions at_once;
  at_once.kind = SiteKind::kLoop;
  at_once.seed = 2;
  SimulationOptions polled = at_once;
  polled.poll_share = 0.8;
  const Simulation a = simulate(at_once);
  const Simulation b = simulate(polled);
  ASSERT_EQ(a.drive.ranges.size(), b.drive.ranges.size());
  constexpr double kPeriod = 0.2;  // loop: 5 Hz
  std::map<std::int64_t, double> first_time;
  std::map<std::int64_t, double> last_time;
  int first_equal = 0;
  int firsts = 0;
  int moved = 0;
  int later = 0;
  for (std::size_t i = 0; i < b.drive.ranges.size(); ++i) {
    const RangeMeasurement& r = b.drive.ranges[i];
    const RangeMeasurement& q = a.drive.ranges[i];
    ASSERT_EQ(r.cycle, q.cycle);
    ASSERT_EQ(r.transponder, q.transponder);
    const bool first = first_time.count(r.cycle) == 0;
    if (first) {
      first_time[r.cycle] = r.time_s;
      EXPECT_DOUBLE_EQ(r.time_s, q.time_s);
      ++firsts;
      first_equal += r.range_m == q.range_m ? 1 : 0;
    } else {
      EXPECT_GT(r.time_s, last_time[r.cycle]) << "range " << i;
      EXPECT_LT(r.time_s - first_time[r.cycle], kPeriod);
      ++later;
      // At about 5 m/s the antenna moves decimetres between polls.
      moved += std::abs(r.range_m - q.range_m) > 0.01 ? 1 : 0;
    }
    last_time[r.cycle] = r.time_s;
  }
  EXPECT_EQ(first_equal, firsts);
  EXPECT_GT(moved, later / 2);
}

}  // namespace
}  // namespace lprcal
