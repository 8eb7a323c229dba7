// Inputs that each file accepts but that contradict each other.

#include <gtest/gtest.h>

#include "lprcal/error.h"
#include "problem.h"

namespace lprcal::internal {
namespace {

Site site_fixing_the_frame() {
  Site site;
  site.source = "site.toml";
  site.antenna_height_m = 2.0;
  site.transponder_height_m = 4.0;
  site.transponders = {{1, 0.0, 0.0, {}, 3}, {2, 50.0, {}, {}, 7}, {3, {}, 40.0, {}, 10}};
  return site;
}

TEST(ProblemTest, RefusesMoreTransponderIdsThanTheStartValuesCanIndex) {
  Drive drive;
  drive.source = "drive.csv";
  for (int id = 1; id <= 65536; ++id) {
    drive.ranges.push_back(RangeMeasurement{id, 10.0, id});
  }
  try {
    build_problem(drive, site_fixing_the_frame());
    FAIL() << "65536 transponders accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "drive.csv");
    EXPECT_EQ(e.field(), "transponder");
  }
}

TEST(ProblemTest, FlaggedRangesAreKeptOutAndCountedPerTransponder) {
  Drive drive;
  drive.source = "drive.csv";
  for (int cycle = 1; cycle <= 3; ++cycle) {
    for (int id = 1; id <= 3; ++id) {
      RangeMeasurement r{id, 20.0, cycle};
      r.error_code = (id == 2 && cycle == 2) ? 4 : 0;
      drive.ranges.push_back(r);
    }
  }
  const Problem problem = build_problem(drive, site_fixing_the_frame());
  EXPECT_EQ(problem.num_obs(), 8);
  EXPECT_EQ(problem.flagged_by_unit, (std::vector<int>{0, 1, 0}));
  EXPECT_DOUBLE_EQ(problem.height_difference[0], 2.0);
}

}  // namespace
}  // namespace lprcal::internal
