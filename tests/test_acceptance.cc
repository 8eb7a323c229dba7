// The solver issue's acceptance: simulated sites, five seeds each, solved from
// no start values, against the truth and the drive's Cramer-Rao bound.

#include <gtest/gtest.h>

#include <string>
#include <tuple>

#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

using Case = std::tuple<SiteKind, int>;

class AcceptanceTest : public ::testing::TestWithParam<Case> {};

TEST_P(AcceptanceTest, EveryTransponderOkWithinTheBoundAndThreeCentimetres) {
  SimulationOptions options;
  options.kind = std::get<0>(GetParam());
  options.seed = static_cast<std::uint64_t>(std::get<1>(GetParam()));
  // The defaults are the conditions: sigma 3 cm, multipath bursts in
  // 5 % of the ranges, rare gross outliers and unit-flagged ranges.
  ASSERT_DOUBLE_EQ(options.range_sigma_m, 0.03);
  ASSERT_DOUBLE_EQ(options.multipath_fraction, 0.05);
  const Simulation simulation = simulate(options);

  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_EQ(survey.summary.termination, TerminationType::kConvergence) << survey.summary.one_line();
  EXPECT_EQ(testing::rows_neither_ok_nor_known(survey), "");
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  const testing::CramerRaoBound bound = testing::cramer_rao_bound(simulation);
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LE(errors.rms_m, 1.5 * bound.rms_m)
      << "rms " << errors.rms_m << " m, Cramer-Rao bound " << bound.rms_m << " m";
  EXPECT_LE(errors.max_m, 0.03);
  // A transponder in its mirror image is metres off, far beyond the bound.
  EXPECT_LT(errors.max_m, 1.0);
  RecordProperty("rms_over_bound", std::to_string(errors.rms_m / bound.rms_m));
}

std::string case_name(const ::testing::TestParamInfo<Case>& info) {
  return std::string(to_string(std::get<0>(info.param))) + "_seed" +
         std::to_string(std::get<1>(info.param));
}

INSTANTIATE_TEST_SUITE_P(Hall, AcceptanceTest,
                         ::testing::Combine(::testing::Values(SiteKind::kHall),
                                            ::testing::Range(1, 6)),
                         case_name);
INSTANTIATE_TEST_SUITE_P(Loop, AcceptanceTest,
                         ::testing::Combine(::testing::Values(SiteKind::kLoop),
                                            ::testing::Range(1, 6)),
                         case_name);
INSTANTIATE_TEST_SUITE_P(Seed, AcceptanceTest,
                         ::testing::Combine(::testing::Values(SiteKind::kSeed),
                                            ::testing::Range(1, 6)),
                         case_name);

// From 20 000 cycles on, the solve's per-cycle stages (the residual test,
// the underdetermined cycles, the mirror test's rows) and its refinements
// split the drive over the threads: one thread and two must give the same
// survey, up to the rounding of sums taken in two parts.
TEST(ThreadsTest, ALongDriveIsSurveyedAlikeOnOneThreadAndOnTwo) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 2;
  options.cycles = 24000;
  const Simulation simulation = simulate(options);
  SolveOptions one_thread;
  one_thread.threads = 1;
  SolveOptions two_threads;
  two_threads.threads = 2;
  const Survey one = solve(simulation.drive, simulation.site, one_thread);
  const Survey two = solve(simulation.drive, simulation.site, two_threads);
  ASSERT_EQ(one.summary.termination, TerminationType::kConvergence) << one.summary.one_line();
  ASSERT_EQ(two.summary.termination, TerminationType::kConvergence) << two.summary.one_line();
  EXPECT_EQ(one.summary.ranges_rejected, two.summary.ranges_rejected);
  EXPECT_EQ(one.summary.ranges_used, two.summary.ranges_used);
  ASSERT_EQ(one.transponders.size(), two.transponders.size());
  for (std::size_t t = 0; t < one.transponders.size(); ++t) {
    SCOPED_TRACE("transponder " + std::to_string(one.transponders[t].id));
    EXPECT_EQ(one.transponders[t].status, two.transponders[t].status);
    EXPECT_NEAR(one.transponders[t].x_m, two.transponders[t].x_m, 1e-6);
    EXPECT_NEAR(one.transponders[t].y_m, two.transponders[t].y_m, 1e-6);
    EXPECT_EQ(one.transponders[t].ranges_rejected, two.transponders[t].ranges_rejected);
  }
  EXPECT_EQ(testing::rows_neither_ok_nor_known(two), "");
}

// Beyond the five acceptance seeds, what must hold on every seed is honesty:
// either the survey is right, or the solve says it did not converge. Never a
// wrong table marked ok. (The loop's straight roads make its start values the
// hardest; the first attempt fails on about a third of the seeds.)
class LoopHonestyTest : public ::testing::TestWithParam<int> {};

TEST_P(LoopHonestyTest, RightOrRefusedNeverWrongAndOk) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  options.seed = static_cast<std::uint64_t>(GetParam());
  const Simulation simulation = simulate(options);
  Survey survey;
  try {
    survey = solve(simulation.drive, simulation.site, SolveOptions{});
  } catch (const std::exception& e) {
    FAIL() << "solve threw on good input: " << e.what();
  }
  if (survey.summary.termination != TerminationType::kConvergence) {
    EXPECT_FALSE(survey.summary.message.empty());
    return;
  }
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kOk) {
      EXPECT_LT(errors.max_m, 0.15) << "a converged loop survey is off by " << errors.max_m;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Loop, LoopHonestyTest, ::testing::Range(6, 11));

}  // namespace
}  // namespace lprcal
