// Issue 3's acceptance: simulated sites with every real-world effect on
// (range offset and scale, polling within the cycle, multipath in 10 % of the
// ranges, 0.5 % gross outliers), solved from no start values, against the
// truth and the Cramer-Rao bound with the calibration as nuisance unknowns.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "problem.h"
#include "range_calibration.h"
#include "range_series.h"
#include "support/refusal.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

using Case = std::tuple<SiteKind, int>;

class RealWorldTest : public ::testing::TestWithParam<Case> {};

const RangeCalibrationResult* find_result(const Survey& survey, const std::string& name) {
  for (const RangeCalibrationResult& r : survey.range_calibration) {
    if (r.name == name) {
      return &r;
    }
  }
  return nullptr;
}

TEST_P(RealWorldTest, WithinTheBoundAndThreeCentimetresAndTheCalibrationRecovered) {
  SimulationOptions options;
  options.kind = std::get<0>(GetParam());
  options.seed = static_cast<std::uint64_t>(std::get<1>(GetParam()));
  ASSERT_TRUE(apply_effects("real", &options));
  ASSERT_DOUBLE_EQ(options.range_offset_m, 0.2);
  ASSERT_DOUBLE_EQ(options.range_scale, 1.002);
  const Simulation simulation = simulate(options);
  ASSERT_EQ(simulation.site.range_offset, RangeOffsetModel::kGlobal);
  ASSERT_TRUE(simulation.site.range_scale);

  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_EQ(survey.summary.termination, TerminationType::kConvergence) << survey.summary.one_line();
  EXPECT_EQ(testing::rows_neither_ok_nor_known(survey), "");
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  const testing::CramerRaoBound bound = testing::cramer_rao_bound_calibrated(options);
  ASSERT_TRUE(std::isfinite(bound.rms_m));
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LE(errors.rms_m, 1.3 * bound.rms_m)
      << "rms " << errors.rms_m << " m, Cramer-Rao bound " << bound.rms_m << " m";
  EXPECT_LE(errors.max_m, 0.03);

  const RangeCalibrationResult* offset = find_result(survey, "range offset");
  const RangeCalibrationResult* scale = find_result(survey, "range scale");
  ASSERT_NE(offset, nullptr);
  ASSERT_NE(scale, nullptr);
  EXPECT_EQ(offset->unit, "m");
  EXPECT_EQ(offset->scope, "all transponders");
  EXPECT_GT(offset->sigma, 0.0);
  EXPECT_GT(scale->sigma, 0.0);
  EXPECT_LE(std::abs(offset->value - 0.2), 3.0 * offset->sigma)
      << "offset " << offset->value << " +- " << offset->sigma;
  EXPECT_LE(std::abs(scale->value - 1.002), 3.0 * scale->sigma)
      << "scale " << scale->value << " +- " << scale->sigma;
  EXPECT_NE(survey.summary.one_line().find("range offset"), std::string::npos);
  // The figures of docs/solver.md, with what the best estimator reaches on this noise draw.
  const testing::SurveyErrors oracle = testing::clean_range_oracle(options);
  std::printf(
      "[figures] %s seed %d: rms %.4f m, bound %.4f m, ratio %.2f, max %.4f m; offset "
      "%.4f +- %.4f m, scale %.6f +- %.6f; multipath before the solve %d, rejected %d of "
      "%d ranges; clean-range oracle rms %.4f m (ratio %.2f), max %.4f m\n",
      to_string(options.kind), std::get<1>(GetParam()), errors.rms_m, bound.rms_m,
      errors.rms_m / bound.rms_m, errors.max_m, offset->value, offset->sigma, scale->value,
      scale->sigma, survey.summary.ranges_multipath, survey.summary.ranges_rejected,
      survey.summary.ranges_total, oracle.rms_m, oracle.rms_m / bound.rms_m, oracle.max_m);
  RecordProperty("rms_over_bound", std::to_string(errors.rms_m / bound.rms_m));
}

std::string case_name(const ::testing::TestParamInfo<Case>& info) {
  return std::string(to_string(std::get<0>(info.param))) + "_seed" +
         std::to_string(std::get<1>(info.param));
}

// The cases that meet issue 3's bound. The others do not yet, and are
// registered disabled rather than held to a looser bound: their measured
// figures are in docs/solver.md ("Real-world ranges"). Run them with
// --gtest_also_run_disabled_tests. The simulated sites give five known values
// where they simulate a range scale (docs/simulator.md), so the ranges check
// the known coordinates and the bound is that of a site whose scale they fix
// with one value to spare.
INSTANTIATE_TEST_SUITE_P(Hall, RealWorldTest,
                         ::testing::Combine(::testing::Values(SiteKind::kHall),
                                            ::testing::Values(2, 3, 4, 5)),
                         case_name);
// Seed 2 since a warm start places the cycles its reconstruction left out and
// polled ranges move along a reconstruction refused for its unexplained
// cycles (solve.cc; before, refused at 3 %). Seed 5: 80 of the 191 ranges of
// transponder 18 are two reflection bursts over its closest pass; with a
// symmetric loss in the screening the cycles there settled where the
// reflections fit and the scale went to a wrong minimum (0.9934, refused by
// the residuals' structure); with the one-sided loss (solve.cc) it converges.
INSTANTIATE_TEST_SUITE_P(Seed, RealWorldTest,
                         ::testing::Combine(::testing::Values(SiteKind::kSeed),
                                            ::testing::Values(1, 2, 3, 4, 5)),
                         case_name);
INSTANTIATE_TEST_SUITE_P(Loop, RealWorldTest,
                         ::testing::Combine(::testing::Values(SiteKind::kLoop),
                                            ::testing::Values(2, 3, 4)),
                         case_name);
// hall 1: 1.42x the bound, where the clean-range oracle itself is 1.42x; loop
// 1: 1.38x (the oracle 1.35x); loop 5: 1.46x (the oracle 1.56x). Every max is
// under 3 cm. CleanRangeOracleTest holds these to the oracle.
INSTANTIATE_TEST_SUITE_P(DISABLED_OutOfReach, RealWorldTest,
                         ::testing::Values(Case{SiteKind::kHall, 1}, Case{SiteKind::kLoop, 1},
                                           Case{SiteKind::kLoop, 5}),
                         case_name);

// The bound the cases above are held to is an expectation over noise draws,
// and the clean-range oracle is the best estimator on one: over many draws of
// the same site and drive (SimulationOptions::noise_seed) its mean square
// error must come to the bound's square. These are the sites whose registered
// draws put the oracle at 1.35-1.56x the bound. Measured over 64 draws each:
// 0.97x (hall 1), 0.97x (loop 1), 1.00x (loop 5), with 3, 5 and 7 of the 64
// draws above 1.3x: issue 3's 1.3x per draw fails one draw in ten or so for
// the best estimator.
class BoundOverDrawsTest : public ::testing::TestWithParam<Case> {};

TEST_P(BoundOverDrawsTest, TheCleanRangeOracleMeetsTheBoundOnAverage) {
  constexpr int kDraws = 64;
  double oracle_square = 0.0;
  double bound_square = 0.0;
  int above = 0;
  for (int draw = 1; draw <= kDraws; ++draw) {
    SimulationOptions options;
    options.kind = std::get<0>(GetParam());
    options.seed = static_cast<std::uint64_t>(std::get<1>(GetParam()));
    ASSERT_TRUE(apply_effects("real", &options));
    options.noise_seed = 1000 + static_cast<std::uint64_t>(draw);
    const testing::CramerRaoBound bound = testing::cramer_rao_bound_calibrated(options);
    const testing::SurveyErrors oracle = testing::clean_range_oracle(options);
    ASSERT_TRUE(std::isfinite(bound.rms_m));
    ASSERT_GT(oracle.compared, 0);
    oracle_square += oracle.rms_m * oracle.rms_m;
    bound_square += bound.rms_m * bound.rms_m;
    above += oracle.rms_m > 1.3 * bound.rms_m ? 1 : 0;
  }
  const double ratio = std::sqrt(oracle_square / bound_square);
  std::printf(
      "[figures] %s seed %d over %d noise draws: oracle rms / bound %.3f, %d draws above "
      "1.3x\n",
      to_string(std::get<0>(GetParam())), std::get<1>(GetParam()), kDraws, ratio, above);
  EXPECT_GT(ratio, 0.85);
  EXPECT_LT(ratio, 1.15);
}

INSTANTIATE_TEST_SUITE_P(OutOfReachSites, BoundOverDrawsTest,
                         ::testing::Values(Case{SiteKind::kHall, 1}, Case{SiteKind::kLoop, 1},
                                           Case{SiteKind::kLoop, 5}),
                         case_name);

// The start values on the loops the bound is out of reach on (the
// oracle's max above 3 cm): loop seed 2 with every effect has a transponder
// with a known y grown on the wrong side of a straight road, left undecided;
// the known coordinates choose its side (start_values.cc) and the survey
// converges with every transponder ok and within the site's tolerance, where
// every attempt used to misfit the known coordinates by 3 m. Loop seed 1 goes
// through the calibration passes on a refined attempt the offset pass refused.
// Loop seed 5: every blind start of the offset pass misfit the known
// coordinates; the first pass's reconstruction, refused for 5 % unexplained
// cycles, refined on the offset-corrected ranges, carries the passes (max
// 3.25 cm, where the clean-range oracle's is 3.09 cm).
class RealWorldLoopStartTest : public ::testing::TestWithParam<int> {};

TEST_P(RealWorldLoopStartTest, ConvergesWithEveryTransponderOkWithinTheTolerance) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  options.seed = static_cast<std::uint64_t>(GetParam());
  ASSERT_TRUE(apply_effects("real", &options));
  const Simulation simulation = simulate(options);
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_EQ(survey.summary.termination, TerminationType::kConvergence) << survey.summary.one_line();
  EXPECT_EQ(testing::rows_neither_ok_nor_known(survey), "");
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LE(errors.max_m, simulation.site.tolerance_m);
  std::printf("[figures] loop seed %d start: rms %.4f m, max %.4f m\n", GetParam(), errors.rms_m,
              errors.max_m);
}

INSTANTIATE_TEST_SUITE_P(Loop, RealWorldLoopStartTest, ::testing::Values(1, 2, 5));

// What the multipath filtering must earn, measured where the bound cannot
// be: on hall seed 1 and loop seeds 1, 3 and 5 even the joint least-squares
// estimate on exactly the clean ranges, from the truth, is 1.35-1.56x the
// bound, so issue 3's 1.3x is out of any estimator's reach on these noise
// draws. The solve from no start values, through multipath, gross errors,
// polling and the calibration, comes within 10 % of that estimate, and within
// the 3 cm.
class CleanRangeOracleTest : public ::testing::TestWithParam<Case> {};

TEST_P(CleanRangeOracleTest, TheSolveIsWithinTenPercentOfTheCleanRangeEstimate) {
  SimulationOptions options;
  options.kind = std::get<0>(GetParam());
  options.seed = static_cast<std::uint64_t>(std::get<1>(GetParam()));
  ASSERT_TRUE(apply_effects("real", &options));
  const Simulation simulation = simulate(options);
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_EQ(survey.summary.termination, TerminationType::kConvergence) << survey.summary.one_line();
  EXPECT_EQ(testing::rows_neither_ok_nor_known(survey), "");
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  const testing::SurveyErrors oracle = testing::clean_range_oracle(options);
  ASSERT_GT(oracle.compared, 0);
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LE(errors.rms_m, 1.1 * oracle.rms_m)
      << "rms " << errors.rms_m << " m, clean-range estimate " << oracle.rms_m << " m";
  EXPECT_LE(errors.max_m, 0.03) << "max " << errors.max_m << " m, clean-range estimate "
                                << oracle.max_m << " m";
  std::printf(
      "[figures] %s seed %d: solve rms %.4f m max %.4f m; clean-range estimate rms "
      "%.4f m max %.4f m\n",
      to_string(options.kind), std::get<1>(GetParam()), errors.rms_m, errors.max_m, oracle.rms_m,
      oracle.max_m);
}

INSTANTIATE_TEST_SUITE_P(OutOfTheBoundsReach, CleanRangeOracleTest,
                         ::testing::Values(Case{SiteKind::kHall, 1}, Case{SiteKind::kLoop, 1},
                                           Case{SiteKind::kLoop, 3}, Case{SiteKind::kLoop, 5}),
                         case_name);

}  // namespace
}  // namespace lprcal

namespace lprcal {
namespace {

// Ranges polled during the cycle, moved to its instant along the drive: with
// the true positions at the cycles' instants the moved ranges are those the
// same drive measures unpolled (the same draws of noise), to the motion
// model's error. The loop's corners turn on a radius of about 10 m at
// 5.3 m/s: the weighted cubic through eight neighbours each side comes to
// 1.0 mm rms (2.4 cm at worst), where a straight line through three each
// side, the model before, was 1.9 mm (3.9 cm) and an unweighted quadratic
// through eight 6.5 mm.
TEST(MotionCorrection, PolledRangesMoveToTheCycleInstantAlongTheTurns) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  options.seed = 4;
  ASSERT_TRUE(apply_effects("clean", &options));
  options.poll_share = 0.8;
  const Simulation polled = simulate(options);
  options.poll_share = 0.0;
  const Simulation unpolled = simulate(options);
  const internal::Problem measured = internal::build_problem(polled.drive, polled.site);
  const internal::Problem at_instant = internal::build_problem(unpolled.drive, unpolled.site);
  ASSERT_EQ(measured.num_obs(), at_instant.num_obs());
  const internal::State truth = testing::true_state(measured, polled);
  const internal::Problem moved =
      internal::motion_corrected_problem(measured, measured, polled.drive, truth);
  double sum = 0.0;
  double sum_measured = 0.0;
  double worst = 0.0;
  // The simulated route ends at its last cycle's instant: the antenna stands
  // still for the ranges polled after it, which no motion model follows.
  const int last = measured.cycle_begin[measured.num_cycles() - 1];
  for (int o = 0; o < last; ++o) {
    ASSERT_EQ(measured.obs[o].transponder, at_instant.obs[o].transponder);
    const double error = moved.obs[o].range_m - at_instant.obs[o].range_m;
    const double polling = measured.obs[o].range_m - at_instant.obs[o].range_m;
    sum += error * error;
    sum_measured += polling * polling;
    worst = std::max(worst, std::abs(error));
  }
  const double rms = std::sqrt(sum / last);
  const double polling_rms = std::sqrt(sum_measured / last);
  std::printf("[figures] polling %.4f m rms; moved to the instant: %.5f m rms, %.5f m max\n",
              polling_rms, rms, worst);
  EXPECT_GT(polling_rms, 0.1);
  EXPECT_LT(rms, 0.0015);
  EXPECT_LT(worst, 0.03);
}

// The range-series filter before the solve: what it flags is multipath (or a
// gross error), hardly ever a clean range; and what the whole solve uses in
// the end is clean.
TEST(RangeSeriesFilter, FlagsMultipathAndHardlyAnyCleanRange) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 3;
  ASSERT_TRUE(apply_effects("real", &options));
  options.poll_share = 0.0;  // so the truth at the cycle's position says which ranges are clean
  const Simulation simulation = simulate(options);
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  const internal::State truth = testing::true_state(problem, simulation);
  std::vector<char> biased(simulation.drive.ranges.size(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const double model =
          options.range_scale * internal::predicted_range(problem, truth, problem.obs[o], k) +
          options.range_offset_m;
      biased[static_cast<std::size_t>(problem.obs[o].drive_index)] =
          std::abs(problem.obs[o].range_m - model) > 5.0 * options.range_sigma_m;
    }
  }
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  int flagged = 0;
  int flagged_clean = 0;
  int biased_total = 0;
  int used_biased = 0;
  for (std::size_t i = 0; i < survey.ranges.size(); ++i) {
    if (simulation.drive.ranges[i].error_code != 0) {
      continue;
    }
    biased_total += biased[i];
    if (survey.ranges[i].use == RangeUse::kMultipath) {
      ++flagged;
      flagged_clean += biased[i] ? 0 : 1;
    }
    if (survey.ranges[i].use == RangeUse::kUsed && biased[i]) {
      ++used_biased;
    }
  }
  std::printf(
      "[figures] hall seed 3 series filter: %d flagged, %d of them clean; %d biased "
      "ranges in the drive, %d of them used in the end\n",
      flagged, flagged_clean, biased_total, used_biased);
  // The series filter catches the reflections a curve can see (short
  // bursts, burst edges); most of a long burst follows a smooth curve of its
  // own and is left to the residual test after the solve (docs/solver.md).
  EXPECT_GT(flagged, biased_total / 20);
  EXPECT_LE(flagged_clean, flagged / 10);
  EXPECT_LE(used_biased, biased_total / 100);
}

// The local fits refuse a normal matrix whose reciprocal condition is below
// 1e-10; it is the exact 1-norm one, which Eigen's LDLT estimates from below
// in the norm of the inverse (so its rcond is at least the exact one).
TEST(RangeSeriesFilter, ReciprocalConditionIsTheExactOneNormOne) {
  EXPECT_DOUBLE_EQ(internal::reciprocal_condition(Eigen::Matrix3d::Identity()), 1.0);
  EXPECT_DOUBLE_EQ(internal::reciprocal_condition(Eigen::Vector3d(4.0, 2.0, 1.0).asDiagonal()),
                   0.25);
  EXPECT_EQ(internal::reciprocal_condition(Eigen::Matrix3d::Zero()), 0.0);
  Eigen::Matrix3d rank_two = Eigen::Matrix3d::Zero();
  const Eigen::Vector3d a(1.0, 0.5, 0.25);
  const Eigen::Vector3d b(1.0, -0.5, 0.25);
  rank_two = a * a.transpose() + b * b.transpose();
  EXPECT_LT(internal::reciprocal_condition(rank_two), 1e-10);
  rank_two(2, 2) += 1e-3;
  EXPECT_GT(internal::reciprocal_condition(rank_two), 1e-10);
  // Local-regression normal matrices, sum w (1, u, u^2)(1, u, u^2)^T, against Eigen's estimate.
  std::uint64_t state = 12345;
  auto uniform = [&state]() {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) * 0x1.0p-53;
  };
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
    const int points = 3 + trial % 8;
    for (int j = 0; j < points; ++j) {
      const double u = 1.8 * uniform() - 0.9;
      const Eigen::Vector3d basis(1.0, u, u * u);
      normal += uniform() * basis * basis.transpose();
    }
    const double exact = internal::reciprocal_condition(normal);
    const double estimate = Eigen::LDLT<Eigen::Matrix3d>(normal).rcond();
    ASSERT_GT(exact, 0.0) << "trial " << trial;
    EXPECT_LE(exact, estimate * (1.0 + 1e-9)) << "trial " << trial;
    EXPECT_GE(exact, estimate / 3.0) << "trial " << trial;
  }
}

// The series are filtered split over the solve's threads: what is flagged and
// how each polled range is moved must not depend on how many there are.
TEST(RangeSeriesFilter, TheResultDoesNotDependOnTheThreads) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 2;
  ASSERT_TRUE(apply_effects("real", &options));
  const Simulation simulation = simulate(options);
  internal::RangeSeriesOptions series_options;
  series_options.range_sigma_m = simulation.site.range_sigma_m;
  series_options.threads = 1;
  const internal::RangeSeries one = internal::filter_range_series(simulation.drive, series_options);
  ASSERT_TRUE(one.polled_within_cycle);
  ASSERT_GT(one.multipath_count, 0);
  ASSERT_GT(one.aligned_count, 0);
  for (int threads : {2, 3, 0}) {
    series_options.threads = threads;
    const internal::RangeSeries split =
        internal::filter_range_series(simulation.drive, series_options);
    EXPECT_EQ(split.multipath_count, one.multipath_count) << threads << " threads";
    EXPECT_EQ(split.aligned_count, one.aligned_count) << threads << " threads";
    EXPECT_EQ(split.multipath, one.multipath) << threads << " threads";
    EXPECT_EQ(split.aligned_range_m, one.aligned_range_m) << threads << " threads";
  }
}

}  // namespace
}  // namespace lprcal

namespace lprcal {
namespace {

// A transponder heard only along a few metres of the drive: its distance and
// its own offset cannot be told apart, and the solve says so instead of
// reporting an offset it cannot know.
TEST(RangeCalibrationRefusal, AnOffsetTheDriveCannotObserveIsRefusedByName) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 3;
  options.range_offset_m = 0.2;
  Simulation simulation = simulate(options);
  simulation.site.range_offset = RangeOffsetModel::kPerTransponder;
  simulation.site.source = "site.toml";
  // The transponder without a known coordinate heard most: keep its ranges of
  // kCycles consecutive cycles only.
  std::map<int, int> heard;
  for (const RangeMeasurement& r : simulation.drive.ranges) {
    ++heard[r.transponder];
  }
  int chosen = 0;
  for (const auto& [id, count] : heard) {
    if (simulation.site.find(id) == nullptr && (chosen == 0 || count > heard[chosen])) {
      chosen = id;
    }
  }
  ASSERT_NE(chosen, 0);
  // Twenty seconds of the drive: the transponder is located, its own offset is not.
  constexpr int kCycles = 40;
  std::int64_t first_cycle = -1;
  std::vector<RangeMeasurement> kept;
  for (const RangeMeasurement& r : simulation.drive.ranges) {
    if (r.transponder == chosen) {
      if (first_cycle < 0 && r.error_code == 0) {
        first_cycle = r.cycle + 100;
      }
      if (r.cycle < first_cycle || r.cycle >= first_cycle + kCycles) {
        continue;
      }
    }
    kept.push_back(r);
  }
  simulation.drive.ranges = kept;
  try {
    const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
    FAIL() << "solved although one offset is not observable: " << survey.summary.one_line();
  } catch (const InputError& e) {
    std::printf("[message] %s\n", e.what());
    EXPECT_EQ(e.file(), "site.toml");
    EXPECT_EQ(e.field(), "calibration.range_offset");
    EXPECT_NE(std::string(e.what()).find("cannot observe"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("transponder " + std::to_string(chosen)),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace lprcal

namespace lprcal {
namespace {

// A known coordinate 1 m off (a typo, a moved transponder) is not absorbed
// into everyone's error: the solve refuses and names it, with its site line.
TEST(WrongKnownCoordinate, OneMetreOffIsNamed) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 3;
  Simulation simulation = simulate(options);
  const TransponderSpec* moved = testing::move_known_x(&simulation, 1.0, 17);
  ASSERT_NE(moved, nullptr);
  // The site as given is consistent: it solves.
  Simulation right = simulate(options);
  ASSERT_TRUE(solve(right.drive, right.site, SolveOptions{}).summary.usable());
  const std::string what =
      testing::wrong_known_coordinate_refusal(simulation, *moved, "a 1 m wrong known coordinate");
  ASSERT_FALSE(what.empty());
  EXPECT_NE(what.find("1.0"), std::string::npos) << what;
}

// With the range scale estimated and four known values a wrong one was
// absorbed into the scale (seed 5 with 18's y 1 m low: scale 0.9804, 14
// transponders ok up to 5.3 m off). With the fifth value the simulator now
// gives, the ranges check them, and a known x 1 m off is refused as a wrong or
// moved known coordinate. One value beyond the similarity's four cannot tell
// which is wrong: the moved transponder is named, first or among the others.
TEST(WrongKnownCoordinate, OneMetreOffIsNamedWhereTheRangeScaleIsEstimated) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 5;
  ASSERT_TRUE(apply_effects("real", &options));
  Simulation right = simulate(options);
  ASSERT_TRUE(right.site.range_scale);
  ASSERT_TRUE(solve(right.drive, right.site, SolveOptions{}).summary.usable());
  Simulation simulation = simulate(options);
  const TransponderSpec* moved = testing::move_known_x(&simulation, 1.0, 30);
  ASSERT_NE(moved, nullptr);
  EXPECT_FALSE(
      testing::wrong_known_coordinate_refusal(simulation, *moved, "a 1 m wrong known coordinate")
          .empty());
}

// Each freed known coordinate is first refined for a few iterations only; a
// coordinate only a little beyond the limit (0.45 m against 0.3 m here) must
// still be refined on and named, with its converged figure.
TEST(WrongKnownCoordinate, JustBeyondTheLimitIsNamed) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 3;
  Simulation simulation = simulate(options);
  const TransponderSpec* moved = testing::move_known_x(&simulation, 0.45, 17);
  ASSERT_NE(moved, nullptr);
  const std::string what = testing::wrong_known_coordinate_refusal(
      simulation, *moved, "a 0.45 m wrong known coordinate");
  ASSERT_FALSE(what.empty());
  EXPECT_NE(what.find("limit 0.300 m"), std::string::npos) << what;
}

// With the range scale estimated, four known values fix the frame and the
// scale and nothing is left to check them with: a wrong one would scale the
// survey unseen (seed 5 with 18's y 1 m low converged so, 14 transponders ok
// up to 5.3 m off). The summary says so. The simulator therefore gives a
// fifth value where it simulates a scale; with it the ranges check them and
// the note goes, and with one of them taken away it is back.
TEST(UncheckedKnownCoordinates, AScaleFixedByTheKnownValuesAloneIsSaid) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 1;
  ASSERT_TRUE(apply_effects("real", &options));
  Simulation simulation = simulate(options);
  ASSERT_TRUE(simulation.site.range_scale);
  int known_values = 0;
  TransponderSpec* fully_known = nullptr;
  for (TransponderSpec& spec : simulation.site.transponders) {
    known_values += (spec.x_m ? 1 : 0) + (spec.y_m ? 1 : 0);
    if (spec.x_m && spec.y_m) {
      fully_known = &spec;  // the last one by id
    }
  }
  ASSERT_EQ(known_values, 5);
  ASSERT_NE(fully_known, nullptr);
  const Survey checked = solve(simulation.drive, simulation.site, SolveOptions{});
  std::printf("[five known values] %s\n", checked.summary.one_line().c_str());
  ASSERT_EQ(checked.summary.termination, TerminationType::kConvergence)
      << checked.summary.one_line();
  EXPECT_EQ(checked.summary.calibration.find("not checked"), std::string::npos)
      << checked.summary.calibration;

  fully_known->x_m.reset();
  const Survey bare = solve(simulation.drive, simulation.site, SolveOptions{});
  std::printf("[four known values, %d's x taken away] %s\n", fully_known->id,
              bare.summary.one_line().c_str());
  ASSERT_EQ(bare.summary.termination, TerminationType::kConvergence) << bare.summary.one_line();
  EXPECT_NE(bare.summary.calibration.find("known coordinates not checked: the range scale needs "
                                          "the known"),
            std::string::npos)
      << bare.summary.calibration;
  EXPECT_NE(bare.summary.one_line().find("known coordinates not checked"), std::string::npos);
}

}  // namespace
}  // namespace lprcal
