// Asynchronous drives, odometry, the free frame and its alignment: the
// readers' rules, the continuous-time solver on a drive whose truth is known,
// and the real Plaza1 drive (tests/data/plaza1).

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/trajectory.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

void ExpectInputError(const std::function<void()>& action, const std::string& file, int line,
                      const std::string& field, const std::string& message_part) {
  try {
    action();
  } catch (const InputError& error) {
    EXPECT_EQ(error.file(), file);
    EXPECT_EQ(error.line(), line);
    EXPECT_EQ(error.field(), field);
    EXPECT_NE(std::string(error.what()).find(message_part), std::string::npos) << error.what();
    return;
  }
  ADD_FAILURE() << "no InputError thrown, expected: " << message_part;
}

// ------------------------------------------------------------ drive readers

TEST(AsynchronousDrive, WithoutCycleEveryRangeIsItsOwnInstantSortedByTime) {
  const Drive drive = parse_drive_csv(
      "transponder,range_m,time_s\n1,10.5,3.0\n2,11.5,1.0\n1,10.0,2.0\n1,9.0,2.0\n", "a.csv");
  EXPECT_FALSE(drive.has_cycle);
  EXPECT_TRUE(drive.has_time);
  ASSERT_EQ(drive.ranges.size(), 4u);
  // Sorted by time; equal times keep their file order; the cycle is the rank.
  EXPECT_EQ(drive.ranges[0].source_line, 3);
  EXPECT_EQ(drive.ranges[1].source_line, 4);
  EXPECT_EQ(drive.ranges[2].source_line, 5);
  EXPECT_EQ(drive.ranges[3].source_line, 2);
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    EXPECT_EQ(drive.ranges[i].cycle, static_cast<std::int64_t>(i));
  }
  // The same transponder twice is allowed: no cycle to be unique in.
  EXPECT_EQ(drive.ranges[1].transponder, drive.ranges[2].transponder);
}

TEST(AsynchronousDrive, BadRowsAreNamedWithFileLineAndField) {
  ExpectInputError([] { parse_drive_csv("transponder,range_m,time_s\n1,10,\n", "a.csv"); }, "a.csv",
                   2, "time_s", "missing value");
  ExpectInputError([] { parse_drive_csv("transponder,range_m,time_s\n1,10,1\n1,10,x\n", "a.csv"); },
                   "a.csv", 3, "time_s", "expected a number");
  ExpectInputError([] { parse_drive_csv("transponder,range_m,time_s\n1,-1,1\n", "a.csv"); },
                   "a.csv", 2, "range_m", "must be > 0 m");
}

TEST(AsynchronousDrive, WrittenWithoutCycleColumnAndReadBackTheSame) {
  const Drive drive =
      parse_drive_csv("transponder,range_m,time_s\n1,10.5,3.0\n2,11.5,1.0\n", "a.csv");
  const std::string text = format_drive_csv(drive);
  EXPECT_EQ(text.substr(0, text.find('\n')), "transponder,range_m,time_s");
  const Drive again = parse_drive_csv(text, "b.csv");
  ASSERT_EQ(again.ranges.size(), 2u);
  EXPECT_FALSE(again.has_cycle);
  EXPECT_EQ(again.ranges[0].transponder, 2);
  EXPECT_DOUBLE_EQ(again.ranges[1].range_m, 10.5);
}

// --------------------------------------------------------- odometry reader

TEST(OdometryCsv, ReadsRowsAndSortsTimesThatJumpBack) {
  const Odometry odometry = parse_odometry_csv(
      "# wheel encoders\ntime_s,distance_m,heading_change_rad\n2.0,0.5,0.1\n1.0,0.25,-0.05\n"
      "3.0,0,0\n",
      "o.csv");
  ASSERT_EQ(odometry.steps.size(), 3u);
  EXPECT_DOUBLE_EQ(odometry.steps[0].time_s, 1.0);
  EXPECT_EQ(odometry.steps[0].source_line, 4);
  EXPECT_DOUBLE_EQ(odometry.steps[1].distance_m, 0.5);
  EXPECT_DOUBLE_EQ(odometry.steps[1].heading_change_rad, 0.1);
  EXPECT_DOUBLE_EQ(odometry.steps[2].time_s, 3.0);
}

TEST(OdometryCsv, BadRowsAreNamedWithFileLineAndField) {
  const std::string header = "time_s,distance_m,heading_change_rad\n";
  ExpectInputError([&] { parse_odometry_csv(header + "1,0.1,0\n2,-0.1,0\n", "o.csv"); }, "o.csv", 3,
                   "distance_m", "must be >= 0 m");
  ExpectInputError([&] { parse_odometry_csv(header + "1,0.1,4\n", "o.csv"); }, "o.csv", 2,
                   "heading_change_rad", "within +-pi");
  ExpectInputError([&] { parse_odometry_csv(header + "1,abc,0\n", "o.csv"); }, "o.csv", 2,
                   "distance_m", "expected a number");
  ExpectInputError([&] { parse_odometry_csv(header + "1,0.1\n", "o.csv"); }, "o.csv", 2, "",
                   "expected 3 fields");
  ExpectInputError([&] { parse_odometry_csv(header + "1,0.1,0\n1,0.2,0\n", "o.csv"); }, "o.csv", 3,
                   "time_s", "time appears twice (also on line 2)");
  ExpectInputError([] { parse_odometry_csv("time_s,distance_m\n1,0.1\n", "o.csv"); }, "o.csv", 1,
                   "heading_change_rad", "required column");
  ExpectInputError([&] { parse_odometry_csv(header, "o.csv"); }, "o.csv", 0, "",
                   "odometry has no rows");
}

TEST(AlignmentCsv, ReadsPointsAndRefusesATransponderTwice) {
  const auto points = parse_alignment_csv("transponder,x_m,y_m\n3,1.5,2\n4,-1,0\n", "p.csv");
  ASSERT_EQ(points.size(), 2u);
  EXPECT_EQ(points[1].id, 4);
  EXPECT_DOUBLE_EQ(points[0].x_m, 1.5);
  ExpectInputError([] { parse_alignment_csv("transponder,x_m,y_m\n3,1,2\n3,1,2\n", "p.csv"); },
                   "p.csv", 3, "transponder", "appears twice");
  ExpectInputError([] { parse_alignment_csv("transponder,x_m,y_m\n3,1,\n", "p.csv"); }, "p.csv", 2,
                   "y_m", "missing value");
}

// ---------------------------------------------------------------- alignment

Survey SurveyOf(const std::vector<std::array<double, 3>>& points) {
  Survey survey;
  for (const auto& p : points) {
    TransponderResult row;
    row.id = static_cast<int>(p[0]);
    row.x_m = p[1];
    row.y_m = p[2];
    row.sigma_x_m = 0.1;
    row.sigma_y_m = 0.05;
    row.cov_xy_m2 = 0.0;
    row.status = TransponderStatus::kOk;
    survey.transponders.push_back(row);
  }
  PositionResult position;
  position.x_m = 1.0;
  position.y_m = 0.0;
  position.located = true;
  survey.trajectory.push_back(position);
  return survey;
}

TEST(Alignment, RigidFitRecoversAKnownMotionAndMovesEverything) {
  Survey survey = SurveyOf({{{1, 0, 0}}, {{2, 10, 0}}, {{3, 3, 7}}});
  const double angle = 0.7;
  std::vector<AlignmentPoint> points;
  for (const TransponderResult& row : survey.transponders) {
    points.push_back({row.id, std::cos(angle) * row.x_m - std::sin(angle) * row.y_m + 5.0,
                      std::sin(angle) * row.x_m + std::cos(angle) * row.y_m - 2.0, 0});
  }
  const AlignmentResult result =
      align_survey(points, AlignmentModel::kRigid, /*handedness_free=*/false, "p.csv", &survey);
  EXPECT_NEAR(result.rotation_rad, angle, 1e-9);
  EXPECT_NEAR(result.tx_m, 5.0, 1e-9);
  EXPECT_NEAR(result.ty_m, -2.0, 1e-9);
  EXPECT_NEAR(result.rms_m, 0.0, 1e-9);
  EXPECT_FALSE(result.mirrored);
  EXPECT_NEAR(survey.transponders[2].x_m, points[2].x_m, 1e-9);
  EXPECT_NEAR(survey.trajectory[0].x_m, std::cos(angle) + 5.0, 1e-9);
  // The covariance turns with the frame: sigma_x^2 + sigma_y^2 is kept.
  const TransponderResult& row = survey.transponders[0];
  EXPECT_NEAR(row.sigma_x_m * row.sigma_x_m + row.sigma_y_m * row.sigma_y_m, 0.0125, 1e-12);
  EXPECT_NE(survey.free_frame.find("rigid"), std::string::npos);
}

TEST(Alignment, HelmertFitsTheScaleAndTheMirrorOnlyWhereTheHandednessIsFree) {
  const std::vector<AlignmentPoint> mirrored_points = {
      {1, 0, 0, 0}, {2, 20, 0, 0}, {3, 6, -14, 0}};  // y mirrored, scale 2
  Survey helmert = SurveyOf({{{1, 0, 0}}, {{2, 10, 0}}, {{3, 3, 7}}});
  const AlignmentResult free_result =
      align_survey(mirrored_points, AlignmentModel::kHelmert, true, "p.csv", &helmert);
  EXPECT_TRUE(free_result.mirrored);
  EXPECT_NEAR(free_result.scale, 2.0, 1e-9);
  EXPECT_NEAR(free_result.rms_m, 0.0, 1e-9);
  Survey fixed = SurveyOf({{{1, 0, 0}}, {{2, 10, 0}}, {{3, 3, 7}}});
  const AlignmentResult fixed_result =
      align_survey(mirrored_points, AlignmentModel::kHelmert, false, "p.csv", &fixed);
  EXPECT_FALSE(fixed_result.mirrored);
  EXPECT_GT(fixed_result.rms_m, 1.0);  // a handedness the data fixed is not overridden
}

TEST(Alignment, TooFewCommonPointsAreBadInput) {
  Survey survey = SurveyOf({{{1, 0, 0}}, {{2, 10, 0}}, {{3, 3, 7}}});
  ExpectInputError(
      [&] {
        align_survey({{1, 0, 0, 2}, {9, 1, 1, 3}}, AlignmentModel::kRigid, false, "p.csv", &survey);
      },
      "p.csv", 0, "transponder", "needs 2");
}

// ------------------------------------------------ continuous-time solver

struct Synthetic {
  Drive drive;
  Odometry odometry;
  Site site;
  std::vector<AlignmentPoint> truth;
};

// A figure-eight drive among five transponders: ranges polled one at a time
// at 5 Hz with the given scale and offset, odometry at 10 Hz with 1 % noise.
Synthetic MakeSynthetic(double scale, double offset, bool known_coordinates) {
  Synthetic s;
  const std::vector<std::array<double, 3>> tags = {
      {{1, -30, -20}}, {{2, 30, -18}}, {{3, 5, 25}}, {{4, -12, 6}}, {{5, 22, 11}}};
  for (const auto& t : tags) {
    s.truth.push_back({static_cast<int>(t[0]), t[1], t[2], 0});
  }
  auto path = [](double t) {
    return Eigen::Vector2d(25.0 * std::sin(0.05 * t), 15.0 * std::sin(0.1 * t));
  };
  std::mt19937_64 random(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  constexpr double kDuration = 130.0;  // a full figure eight
  s.drive.has_time = true;
  s.drive.has_cycle = false;
  int slot = 0;
  for (double t = 0.05; t < kDuration; t += 0.2, ++slot) {
    const auto& tag = tags[static_cast<std::size_t>(slot) % tags.size()];
    const double time = t + 0.01 * normal(random);
    const double d = (Eigen::Vector2d(tag[1], tag[2]) - path(time)).norm();
    RangeMeasurement m;
    m.transponder = static_cast<int>(tag[0]);
    m.time_s = time;
    m.range_m = scale * d + offset + 0.05 * normal(random);
    s.drive.ranges.push_back(m);
  }
  std::sort(
      s.drive.ranges.begin(), s.drive.ranges.end(),
      [](const RangeMeasurement& a, const RangeMeasurement& b) { return a.time_s < b.time_s; });
  for (std::size_t i = 0; i < s.drive.ranges.size(); ++i) {
    s.drive.ranges[i].cycle = static_cast<std::int64_t>(i);
  }
  auto tangent = [](double t) {
    return std::atan2(15.0 * 0.1 * std::cos(0.1 * t), 25.0 * 0.05 * std::cos(0.05 * t));
  };
  for (int i = 0; i <= static_cast<int>(kDuration * 10.0); ++i) {
    const double t = 0.1 * i;
    OdometryStep o;
    o.time_s = t;
    if (i > 0) {
      o.distance_m = (path(t) - path(t - 0.1)).norm() * (1.0 + 0.01 * normal(random));
      o.heading_change_rad = std::remainder(tangent(t) - tangent(t - 0.1), 2.0 * std::numbers::pi) +
                             0.001 * normal(random);
    }
    s.odometry.steps.push_back(o);
  }
  s.site.range_sigma_m = 0.05;
  s.site.tolerance_m = 0.3;
  if (known_coordinates) {
    s.site.transponders.push_back({1, tags[0][1], tags[0][2], std::nullopt, 1});
    s.site.transponders.push_back({2, tags[1][1], std::nullopt, std::nullopt, 2});
    s.site.transponders.push_back({3, std::nullopt, tags[2][2], std::nullopt, 3});
  }
  return s;
}

double RmsAgainstTruth(const Survey& survey, const std::vector<AlignmentPoint>& truth) {
  double sum = 0.0;
  int n = 0;
  for (const AlignmentPoint& p : truth) {
    for (const TransponderResult& row : survey.transponders) {
      if (row.id == p.id && row.status != TransponderStatus::kKnown) {
        EXPECT_TRUE(std::isfinite(row.x_m)) << row.id;
        sum += std::pow(row.x_m - p.x_m, 2) + std::pow(row.y_m - p.y_m, 2);
        ++n;
      }
    }
  }
  return n > 0 ? std::sqrt(sum / n) : INFINITY;
}

TEST(ContinuousSolve, FreeFrameWithOdometryRecoversScaleOffsetAndPositions) {
  Synthetic s = MakeSynthetic(1.002, 0.2, /*known_coordinates=*/false);
  s.site.range_scale = true;
  s.site.range_offset = RangeOffsetModel::kGlobal;
  // The odometry's sigmas as simulated: 1 % of the distance, 1 mrad per step
  // (two steps per knot interval).
  SolveOptions options;
  options.trajectory.odometry_distance_sigma_m = 0.002;
  options.trajectory.odometry_distance_sigma_fraction = 0.015;
  options.trajectory.odometry_heading_sigma_rad = 0.0015;
  options.trajectory.odometry_heading_sigma_per_m = 0.0;
  Survey survey = solve(s.drive, s.site, &s.odometry, options);
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  // The stated frame: first transponder at the origin, second on +x.
  EXPECT_EQ(survey.transponders[0].x_m, 0.0);
  EXPECT_EQ(survey.transponders[0].y_m, 0.0);
  EXPECT_EQ(survey.transponders[1].y_m, 0.0);
  EXPECT_GT(survey.transponders[1].x_m, 0.0);
  EXPECT_NE(survey.free_frame.find("transponder 1 at the origin"), std::string::npos);
  ASSERT_EQ(survey.range_calibration.size(), 2u);
  const RangeCalibrationResult& scale = survey.range_calibration[0];
  const RangeCalibrationResult& offset = survey.range_calibration[1];
  EXPECT_EQ(scale.name, "range scale");
  EXPECT_EQ(offset.name, "range offset");
  EXPECT_LT(std::abs(scale.value - 1.002), 3.0 * scale.sigma) << scale.value << " " << scale.sigma;
  EXPECT_LT(std::abs(offset.value - 0.2), 3.0 * offset.sigma)
      << offset.value << " " << offset.sigma;
  EXPECT_GT(scale.sigma, 0.0);
  const AlignmentResult alignment =
      align_survey(s.truth, AlignmentModel::kRigid, false, "truth", &survey);
  EXPECT_LT(alignment.rms_m, 0.05);
  // Each error within its stated 95 % radius, the frame's origin excepted (it has none).
  for (const AlignmentResidual& r : alignment.residuals) {
    const TransponderResult& row = survey.transponders[static_cast<std::size_t>(r.id - 1)];
    if (row.error_radius95_m > 0.0) {
      EXPECT_LT(std::hypot(r.dx_m, r.dy_m), 2.0 * row.error_radius95_m) << r.id;
    }
  }
  // Every range accounted for, with its time-interpolated residual.
  ASSERT_EQ(survey.ranges.size(), s.drive.ranges.size());
  EXPECT_EQ(survey.summary.ranges_used + survey.summary.ranges_rejected,
            static_cast<int>(s.drive.ranges.size()));
  ASSERT_FALSE(survey.trajectory.empty());
  EXPECT_TRUE(std::isfinite(survey.trajectory.front().time_s));
}

TEST(ContinuousSolve, PerTransponderOffsetsAreRecoveredWithinTheirUncertainty) {
  Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/true);
  const std::map<int, double> offsets = {{1, 0.3}, {2, -0.1}, {3, 0.0}, {4, 0.15}, {5, 0.5}};
  for (RangeMeasurement& m : s.drive.ranges) {
    m.range_m += offsets.at(m.transponder);
  }
  s.site.range_offset = RangeOffsetModel::kPerTransponder;
  const Survey survey = solve(s.drive, s.site, &s.odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_EQ(survey.range_calibration.size(), 5u);
  for (const RangeCalibrationResult& c : survey.range_calibration) {
    const int id = std::stoi(c.scope.substr(std::string("transponder ").size()));
    EXPECT_EQ(c.unit, "m");
    EXPECT_GT(c.sigma, 0.0);
    EXPECT_LT(std::abs(c.value - offsets.at(id)), 3.0 * c.sigma)
        << c.scope << ": " << c.value << " +- " << c.sigma;
  }
  // An offset per transponder trades with its distance, so the positions are
  // less sure than with none; each error stays within its stated 95 % radius.
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kKnown) {
      continue;
    }
    const AlignmentPoint& truth = s.truth[static_cast<std::size_t>(row.id - 1)];
    EXPECT_LT(std::hypot(row.x_m - truth.x_m, row.y_m - truth.y_m), row.error_radius95_m) << row.id;
  }
}

TEST(ContinuousSolve, KnownCoordinatesFixTheFrameWithoutAlignment) {
  const Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/true);
  const Survey survey = solve(s.drive, s.site, &s.odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_TRUE(survey.free_frame.empty());
  EXPECT_LT(RmsAgainstTruth(survey, s.truth), 0.05);
  EXPECT_EQ(survey.transponders[0].status, TransponderStatus::kKnown);
}

TEST(ContinuousSolve, ATransponderWithTwoRangesIsUnobservableNotAnError) {
  Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/false);
  for (int i = 0; i < 2; ++i) {
    RangeMeasurement m = s.drive.ranges[static_cast<std::size_t>(100 + i)];
    m.transponder = 9;
    m.time_s += 0.001;
    s.drive.ranges.insert(s.drive.ranges.begin() + 101 + i, m);
  }
  for (std::size_t i = 0; i < s.drive.ranges.size(); ++i) {
    s.drive.ranges[i].cycle = static_cast<std::int64_t>(i);
  }
  const Survey survey = solve(s.drive, s.site, &s.odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_EQ(survey.transponders.size(), 6u);
  EXPECT_EQ(survey.transponders[5].id, 9);
  EXPECT_EQ(survey.transponders[5].status, TransponderStatus::kUnobservable);
  EXPECT_TRUE(std::isnan(survey.transponders[5].x_m));
  EXPECT_EQ(survey.summary.transponders_unobservable, 1);
  int not_located = 0;
  for (const RangeResult& r : survey.ranges) {
    not_located += r.transponder == 9 && r.use == RangeUse::kNotLocated ? 1 : 0;
  }
  EXPECT_EQ(not_located, 2);
}

TEST(ContinuousSolve, ScaleInAFreeFrameWithoutOdometryIsRefused) {
  Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/false);
  s.site.range_scale = true;
  SolveOptions options;
  options.trajectory.odometry_residuals = false;
  ExpectInputError([&] { solve(s.drive, s.site, &s.odometry, options); }, "site", 0, "range_scale",
                   "cannot be observed in a free frame without odometry");
  ExpectInputError([&] { solve(s.drive, s.site, nullptr, SolveOptions{}); }, "site", 0,
                   "range_scale", "cannot be observed");
}

TEST(ContinuousSolve, OdometryWithADriveWithoutTimesIsRefused) {
  Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/true);
  s.drive.has_cycle = true;
  s.drive.has_time = false;
  s.drive.source = "d.csv";
  ExpectInputError([&] { solve(s.drive, s.site, &s.odometry, SolveOptions{}); }, "d.csv", 0,
                   "time_s", "needs the time_s column");
}

TEST(ContinuousSolve, PartlyKnownFrameIsRefusedButNoneIsAFreeFrame) {
  Synthetic s = MakeSynthetic(1.0, 0.0, /*known_coordinates=*/false);
  s.site.transponders.push_back({1, 0.0, 0.0, std::nullopt, 4});
  ExpectInputError([&] { solve(s.drive, s.site, &s.odometry, SolveOptions{}); }, "site", 0,
                   "transponder", "or none at all for a free frame");
}

TEST(ContinuousSolve, SimulatedAsynchronousHallWithoutOdometry) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  options.asynchronous = true;
  const Simulation simulation = simulate(options);
  ASSERT_FALSE(simulation.drive.has_cycle);
  // Every range of a cycle at its own instant.
  for (std::size_t i = 1; i < simulation.drive.ranges.size(); ++i) {
    ASSERT_LT(simulation.drive.ranges[i - 1].time_s, simulation.drive.ranges[i].time_s);
  }
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LT(errors.rms_m, 0.01);
  EXPECT_LT(errors.max_m, 0.03);
}

// A drive with cycles and odometry goes to the continuous solver too; the
// odometry here is the simulated path's own (exact) steps.
TEST(ContinuousSolve, SimulatedHallWithCyclesAndOdometry) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 2;
  const Simulation simulation = simulate(options);
  ASSERT_TRUE(simulation.drive.has_cycle);
  Odometry odometry;
  double previous_direction = 0.0;
  for (std::size_t i = 0; i < simulation.truth_trajectory.size(); ++i) {
    const TruePosition& p = simulation.truth_trajectory[i];
    OdometryStep step;
    step.time_s = p.time_s;
    if (i > 0) {
      const TruePosition& q = simulation.truth_trajectory[i - 1];
      step.distance_m = std::hypot(p.x_m - q.x_m, p.y_m - q.y_m);
      const double direction =
          step.distance_m > 1e-6 ? std::atan2(p.y_m - q.y_m, p.x_m - q.x_m) : previous_direction;
      step.heading_change_rad =
          i > 1 ? std::remainder(direction - previous_direction, 2.0 * std::numbers::pi) : 0.0;
      previous_direction = direction;
    }
    odometry.steps.push_back(step);
  }
  const Survey survey = solve(simulation.drive, simulation.site, &odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_EQ(survey.summary.objective, "range, continuous time");
  const testing::SurveyErrors errors = testing::survey_errors(survey, simulation);
  EXPECT_EQ(errors.missing, 0);
  EXPECT_LT(errors.rms_m, 0.01);
  EXPECT_LT(errors.max_m, 0.03);
  // One trajectory entry per cycle of the drive.
  EXPECT_EQ(survey.trajectory.size(), simulation.truth_trajectory.size());
}

// ------------------------------------------------------------------ Plaza1

struct Plaza1 {
  Drive drive = read_drive_csv(std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1/drive.csv");
  Site site = read_site_toml(std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1/site.toml");
  Odometry odometry =
      read_odometry_csv(std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1/odometry.csv");
  std::vector<AlignmentPoint> truth =
      read_alignment_csv(std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1/align.csv");
};

// From no start values (dead reckoning of the odometry), ranges + odometry +
// the scale term: within 0.20 m RMS of the surveyed tags after a rigid fit.
TEST(Plaza1, RangesOdometryAndScaleReachTwentyCentimetres) {
  Plaza1 data;
  EXPECT_FALSE(data.drive.has_cycle);
  EXPECT_EQ(data.drive.ranges.size(), 3529u);
  data.site.range_scale = true;
  Survey survey = solve(data.drive, data.site, &data.odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  ASSERT_EQ(survey.range_calibration.size(), 1u);
  EXPECT_NEAR(survey.range_calibration[0].value, 1.07, 0.01);
  const AlignmentResult alignment =
      align_survey(data.truth, AlignmentModel::kRigid, false, "align.csv", &survey);
  EXPECT_EQ(alignment.residuals.size(), 4u);
  EXPECT_LT(alignment.rms_m, 0.20);
}

// Without the scale term the same drive is metres off: the term is what fixes it.
TEST(Plaza1, WithoutTheScaleTermTheTagsAreMetresOff) {
  Plaza1 data;
  Survey survey = solve(data.drive, data.site, &data.odometry, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const AlignmentResult alignment =
      align_survey(data.truth, AlignmentModel::kRigid, false, "align.csv", &survey);
  EXPECT_GT(alignment.rms_m, 1.0);
}

}  // namespace
}  // namespace lprcal
