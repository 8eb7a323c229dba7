// Survey::ranges, the per-range results the report draws: one per range of
// the drive, in drive order, counted exactly as the table's rows count them.

#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "lprcal/simulate.h"
#include "lprcal/solve.h"

namespace lprcal {
namespace {

struct Counts {
  int used = 0;
  int rejected = 0;
  double squares = 0.0;
};

TEST(RangeResults, OnePerRangeCountedAsTheTableCountsThem) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 4;
  options.unit_error_probability = 0.01;  // enough of them to count
  const Simulation simulation = simulate(options);
  SolveOptions solve_options;
  solve_options.threads = 2;
  const Survey survey = solve(simulation.drive, simulation.site, solve_options);
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();

  const std::vector<RangeMeasurement>& ranges = simulation.drive.ranges;
  ASSERT_EQ(survey.ranges.size(), ranges.size());
  std::map<int, Counts> per_transponder;
  int unit_errors = 0;
  int outliers = 0;
  int multipath = 0;
  int longer = 0;
  for (std::size_t i = 0; i < ranges.size(); ++i) {
    const RangeResult& r = survey.ranges[i];
    SCOPED_TRACE("range " + std::to_string(i));
    ASSERT_EQ(r.drive_index, static_cast<int>(i));
    ASSERT_EQ(r.cycle, ranges[i].cycle);
    ASSERT_EQ(r.transponder, ranges[i].transponder);
    ASSERT_EQ(r.use == RangeUse::kUnitError, ranges[i].error_code != 0);
    Counts& c = per_transponder[r.transponder];
    switch (r.use) {
      case RangeUse::kUsed:
        ASSERT_TRUE(std::isfinite(r.residual_m));
        ++c.used;
        c.squares += r.residual_m * r.residual_m;
        break;
      case RangeUse::kUnitError:
        EXPECT_TRUE(std::isnan(r.residual_m));
        ++c.rejected;
        ++unit_errors;
        break;
      case RangeUse::kOutlier:
        ++c.rejected;
        ++outliers;
        longer += r.residual_m > 0.0 ? 1 : 0;
        break;
      case RangeUse::kNotLocated:
        EXPECT_TRUE(std::isnan(r.residual_m));
        break;
      case RangeUse::kMultipath:
        // Far above its range series before the solve: rejected like an outlier.
        ++c.rejected;
        ++multipath;
        break;
    }
  }
  EXPECT_GT(unit_errors, 0);
  EXPECT_GT(outliers, 0);
  EXPECT_EQ(multipath, survey.summary.ranges_multipath);
  // Multipath lengthens the path: measured minus predicted is positive.
  EXPECT_GT(longer, outliers * 8 / 10) << longer << " of " << outliers;

  int used = 0;
  int rejected = 0;
  for (const TransponderResult& t : survey.transponders) {
    SCOPED_TRACE("transponder " + std::to_string(t.id));
    const Counts& c = per_transponder[t.id];
    EXPECT_EQ(c.used, t.ranges_used);
    EXPECT_EQ(c.rejected, t.ranges_rejected);
    if (c.used > 0) {
      EXPECT_NEAR(std::sqrt(c.squares / c.used), t.rms_residual_m, 1e-12);
    }
    used += c.used;
    rejected += c.rejected;
  }
  EXPECT_EQ(survey.summary.ranges_used, used);
  EXPECT_EQ(survey.summary.ranges_rejected, rejected);
}

}  // namespace
}  // namespace lprcal
