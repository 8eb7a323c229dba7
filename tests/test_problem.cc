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

// A range's transponder index comes from a table over the ids' span where it
// is small and by bisection where it is not (ids up to 2^31 - 1): both must
// give the sorted id's index, whichever order the drive lists them in, and a
// negative id too.
TEST(ProblemTest, TransponderIdsOfAWideSpanAreIndexedAsANarrowOne) {
  for (const int far_id : {90, 2000000000}) {
    SCOPED_TRACE("largest id " + std::to_string(far_id));
    Drive drive;
    drive.source = "drive.csv";
    const std::vector<int> ids = {far_id, 3, 1, -4, 2, 3};
    for (int cycle = 1; cycle <= 2; ++cycle) {
      for (int id : ids) {
        drive.ranges.push_back(RangeMeasurement{id, 10.0 + id % 7, cycle});
      }
    }
    const Problem problem = build_problem(drive, site_fixing_the_frame());
    ASSERT_EQ(problem.transponder_ids, (std::vector<int>{-4, 1, 2, 3, far_id}));
    ASSERT_EQ(problem.num_obs(), 12);
    for (const Observation& obs : problem.obs) {
      EXPECT_EQ(problem.transponder_ids[obs.transponder],
                drive.ranges[obs.drive_index].transponder);
    }
  }
}

// The problem indexes cycles and transponders by sorted id, whatever order
// the drive lists its ranges in: a drive whose cycles come out of order and
// whose first range of a cycle has no time gives each cycle its own ranges
// (in drive order) and the first time it has. A lookup that assumed drive
// order, or kept a cycle's first (missing) time, would differ.
TEST(ProblemTest, RangesOutOfCycleOrderLandInTheirCyclesWithTheFirstTimeGiven) {
  Drive drive;
  drive.source = "drive.csv";
  // (transponder, cycle, time): cycle 7 before 5, cycle 5 split in two runs.
  const struct {
    int transponder;
    std::int64_t cycle;
    double time_s;
  } rows[] = {{3, 7, 0.7}, {1, 7, 0.7},  {2, 5, kNotGiven}, {1, 5, 0.5},
              {3, 9, 0.9}, {3, 5, 0.55}, {2, 9, 0.9},       {1, 9, 0.9}};
  for (const auto& row : rows) {
    RangeMeasurement r{row.transponder, 20.0 + row.transponder, row.cycle};
    r.time_s = row.time_s;
    drive.ranges.push_back(r);
  }
  const Problem problem = build_problem(drive, site_fixing_the_frame());
  EXPECT_EQ(problem.transponder_ids, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(problem.cycle_ids, (std::vector<std::int64_t>{5, 7, 9}));
  EXPECT_EQ(problem.cycle_time, (std::vector<double>{0.5, 0.7, 0.9}));
  EXPECT_EQ(problem.cycle_begin, (std::vector<int>{0, 3, 5, 8}));
  // Cycle 5: drive rows 2, 3 and 5, transponders 2, 1, 3 (indices 1, 0, 2).
  const int expected_row[] = {2, 3, 5, 0, 1, 4, 6, 7};
  const int expected_transponder[] = {1, 0, 2, 2, 0, 2, 1, 0};
  ASSERT_EQ(problem.num_obs(), 8);
  for (int o = 0; o < 8; ++o) {
    EXPECT_EQ(problem.obs[o].drive_index, expected_row[o]) << "observation " << o;
    EXPECT_EQ(problem.obs[o].transponder, expected_transponder[o]) << "observation " << o;
    EXPECT_DOUBLE_EQ(problem.obs[o].range_m,
                     20.0 + problem.transponder_ids[expected_transponder[o]]);
  }
}

}  // namespace
}  // namespace lprcal::internal
