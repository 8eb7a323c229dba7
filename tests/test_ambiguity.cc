// Issue 3, degenerate geometry: a transponder seen only from a straight
// stretch has a mirror image about it that fits its ranges as well. It is
// reported `ambiguous` with both candidates, never `ok` on the wrong side;
// curved drives, which decide the side, keep every transponder `ok`.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "ambiguity.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/trajectory.h"
#include "problem.h"
#include "support/refusal.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

std::map<int, TruePosition> truth_by_id(const Simulation& simulation) {
  std::map<int, TruePosition> truth;
  for (const TruePosition& t : simulation.truth) {
    truth[static_cast<int>(t.key)] = t;
  }
  return truth;
}

bool has_known_coordinate(const Site& site, int id) {
  const TransponderSpec* spec = site.find(id);
  return spec != nullptr && (spec->x_m.has_value() || spec->y_m.has_value());
}

// Every transponder without a known coordinate has an undecidable side on
// the straight crane rail. Each of them is ambiguous with the truth among its
// two candidates; none is ok (or poor) away from the truth. A refused solve
// reports no position at all, which is never silent either.
void expect_undecidable_sides_ambiguous(const Simulation& simulation, const Survey& survey) {
  const std::map<int, TruePosition> truth = truth_by_id(simulation);
  const double tolerance = simulation.site.tolerance_m;
  int ambiguous = 0;
  for (const TransponderResult& row : survey.transponders) {
    const TruePosition& t = truth.at(row.id);
    if (row.status == TransponderStatus::kOk || row.status == TransponderStatus::kPoor) {
      const double error = std::hypot(row.x_m - t.x_m, row.y_m - t.y_m);
      std::printf("  %s %d: %.3f m from the truth\n", to_string(row.status), row.id, error);
      EXPECT_LE(error, tolerance) << "transponder " << row.id << " is " << to_string(row.status)
                                  << " on the wrong side";
    }
    if (row.status == TransponderStatus::kAmbiguous) {
      ++ambiguous;
      ASSERT_TRUE(std::isfinite(row.x_alt_m) && std::isfinite(row.y_alt_m)) << row.id;
      const double first = std::hypot(row.x_m - t.x_m, row.y_m - t.y_m);
      const double second = std::hypot(row.x_alt_m - t.x_m, row.y_alt_m - t.y_m);
      std::printf("  ambiguous %d: candidates %.3f m and %.3f m from the truth\n", row.id, first,
                  second);
      EXPECT_LE(std::min(first, second), tolerance)
          << "transponder " << row.id << ": neither candidate is the truth (" << first << ", "
          << second << " m)";
      // Mirror images about the track: metres apart, not two copies of one point.
      EXPECT_GT(std::hypot(row.x_m - row.x_alt_m, row.y_m - row.y_alt_m), 2.0) << row.id;
    } else {
      EXPECT_TRUE(std::isnan(row.x_alt_m) && std::isnan(row.y_alt_m)) << row.id;
    }
    if (survey.summary.usable() && !has_known_coordinate(simulation.site, row.id)) {
      EXPECT_TRUE(row.status == TransponderStatus::kAmbiguous ||
                  row.status == TransponderStatus::kUnobservable)
          << "transponder " << row.id << " has no known coordinate, its side is undecidable, "
          << "yet it is " << to_string(row.status);
    }
  }
  EXPECT_EQ(survey.summary.transponders_ambiguous, ambiguous);
  if (survey.summary.usable()) {
    EXPECT_GE(ambiguous, 10);
    EXPECT_NE(survey.summary.one_line().find(std::to_string(ambiguous) + " ambiguous"),
              std::string::npos);
  }
}

class StraightTrack : public ::testing::TestWithParam<int> {};

// A refused solve would be never silent either, but a crane rail is the
// site this is for: seeds 1-5 are held to a survey.
TEST_P(StraightTrack, UndecidableSidesAreAmbiguousNeverOk) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.seed = static_cast<std::uint64_t>(GetParam());
  const Simulation simulation = simulate(options);
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  std::printf("[straight %d] %s\n", GetParam(), survey.summary.one_line().c_str());
  EXPECT_TRUE(survey.summary.usable()) << survey.summary.message;
  expect_undecidable_sides_ambiguous(simulation, survey);
}

INSTANTIATE_TEST_SUITE_P(Seeds, StraightTrack, ::testing::Values(1, 2, 3, 4, 5));

struct CurvedCase {
  SiteKind kind;
  int seed;
};

class CurvedDrive : public ::testing::TestWithParam<CurvedCase> {};

// Drives that turn decide every side: no false ambiguous.
TEST_P(CurvedDrive, EveryTransponderStaysOk) {
  SimulationOptions options;
  options.kind = GetParam().kind;
  options.seed = static_cast<std::uint64_t>(GetParam().seed);
  const Simulation simulation = simulate(options);
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_EQ(survey.summary.transponders_ambiguous, 0);
  EXPECT_EQ(testing::rows_neither_ok_nor_known(survey), "");
}

INSTANTIATE_TEST_SUITE_P(Sites, CurvedDrive,
                         ::testing::Values(CurvedCase{SiteKind::kHall, 1},
                                           CurvedCase{SiteKind::kLoop, 1},
                                           CurvedCase{SiteKind::kSeed, 1},
                                           CurvedCase{SiteKind::kSeed, 4}));

// The vehicle's odometry, here the simulated path's own steps with 1 % of
// distance and 1 mrad of heading noise per step. A reversal (the crane at the
// end of its rail) is a turn on the spot: a step moves along the mean of its
// start and end heading, so a half turn within a moving step would put the
// vehicle sideways.
Odometry odometry_of(const Simulation& simulation, std::uint64_t seed) {
  Odometry odometry;
  odometry.source = "odometry.csv";
  std::mt19937_64 random(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const std::vector<TruePosition>& path = simulation.truth_trajectory;
  double direction = 0.0;
  for (std::size_t i = 0; i < path.size(); ++i) {
    OdometryStep step;
    step.time_s = path[i].time_s;
    if (i > 0) {
      const TruePosition& from = path[i - 1];
      const double distance = std::hypot(path[i].x_m - from.x_m, path[i].y_m - from.y_m);
      if (distance > 1e-6) {
        const double to = std::atan2(path[i].y_m - from.y_m, path[i].x_m - from.x_m);
        const double turn = i > 1 ? std::remainder(to - direction, 2.0 * std::numbers::pi) : 0.0;
        if (std::abs(turn) > 0.5 * std::numbers::pi) {
          OdometryStep on_the_spot;
          on_the_spot.time_s = 0.5 * (from.time_s + path[i].time_s);
          on_the_spot.heading_change_rad = turn;
          odometry.steps.push_back(on_the_spot);
        } else {
          step.heading_change_rad = turn;
        }
        step.heading_change_rad += 0.001 * normal(random);
        direction = to;
      }
      step.distance_m = distance * (1.0 + 0.01 * normal(random));
    }
    odometry.steps.push_back(step);
  }
  return odometry;
}

struct ContinuousStraightCase {
  int seed;
  bool with_odometry;  // false: the asynchronous drive alone
};

class ContinuousStraightTrack : public ::testing::TestWithParam<ContinuousStraightCase> {};

// Solved in continuous time the straight rail leaves the same sides open:
// odometry fixes the path's handedness, not which side of a straight track a
// transponder is on. The binned start of an asynchronous drive may refuse;
// a refusal names its reason and reports no position.
TEST_P(ContinuousStraightTrack, UndecidableSidesAreAmbiguousNeverOk) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.seed = static_cast<std::uint64_t>(GetParam().seed);
  options.asynchronous = !GetParam().with_odometry;
  const Simulation simulation = simulate(options);
  Survey survey;
  if (GetParam().with_odometry) {
    const Odometry odometry = odometry_of(simulation, options.seed);
    survey = solve(simulation.drive, simulation.site, &odometry, SolveOptions{});
  } else {
    try {
      survey = solve(simulation.drive, simulation.site, SolveOptions{});
    } catch (const InputError& e) {
      std::printf("[continuous straight %d] refused: %s\n", GetParam().seed, e.what());
      EXPECT_NE(std::string(e.what()).find("no start values"), std::string::npos) << e.what();
      return;
    }
  }
  std::printf("[continuous straight %d%s] %s\n", GetParam().seed,
              GetParam().with_odometry ? ", odometry" : "", survey.summary.one_line().c_str());
  EXPECT_EQ(survey.summary.objective, "range, continuous time");
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  expect_undecidable_sides_ambiguous(simulation, survey);
}

// Seed 3 with odometry is left out: its start, the dead-reckoned path with
// 1 mrad of heading noise per step, leads the solve into a kinked path
// (docs/solver.md, "Limits known today"); with 0.3 mrad it passes. It has a
// test of its own below.
INSTANTIATE_TEST_SUITE_P(
    Seeds, ContinuousStraightTrack,
    ::testing::Values(ContinuousStraightCase{1, true}, ContinuousStraightCase{2, true},
                      ContinuousStraightCase{4, true}, ContinuousStraightCase{5, true},
                      ContinuousStraightCase{1, false}, ContinuousStraightCase{2, false}));

// The kinked path of seed 3 with odometry put three transponders ok 15-20 m
// off; the transponders around the kink lose a quarter and more of their
// ranges in the residual test (7: 48 %), which right surveys never do (at
// most 14 %). Refused, naming the worst; no row ok.
TEST(ContinuousStraightTrackKinked, AKinkedPathIsRefusedNeverOk) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.seed = 3;
  const Simulation simulation = simulate(options);
  const Odometry odometry = odometry_of(simulation, options.seed);
  const Survey survey = solve(simulation.drive, simulation.site, &odometry, SolveOptions{});
  std::printf("[continuous straight 3, odometry] %s\n", survey.summary.one_line().c_str());
  EXPECT_FALSE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_NE(survey.summary.message.find("of its ranges in the residual test (limit 25 %)"),
            std::string::npos)
      << survey.summary.message;
  for (const TransponderResult& row : survey.transponders) {
    EXPECT_NE(row.status, TransponderStatus::kOk) << "transponder " << row.id;
    EXPECT_NE(row.status, TransponderStatus::kPoor) << "transponder " << row.id;
  }
}

struct ContinuousCurvedCase {
  SiteKind kind;
  int seed;
  int ambiguous;  // transponders seen only from a straight side of the drive
};

class ContinuousCurvedDrive : public ::testing::TestWithParam<ContinuousCurvedCase> {};

// The curved drives with odometry decide the sides in continuous time too:
// every transponder ok where the truth is. The loop's long straight sides
// leave two transponders whose mirror image, with the path refined to it,
// fits as well (docs/solver.md): ambiguous, the better fit, first, the truth.
TEST_P(ContinuousCurvedDrive, EveryTransponderIsOkWhereTheTruthIs) {
  SimulationOptions options;
  options.kind = GetParam().kind;
  options.seed = static_cast<std::uint64_t>(GetParam().seed);
  const Simulation simulation = simulate(options);
  const Odometry odometry = odometry_of(simulation, options.seed);
  const Survey survey = solve(simulation.drive, simulation.site, &odometry, SolveOptions{});
  std::printf("[continuous %s %d] %s\n", to_string(GetParam().kind), GetParam().seed,
              survey.summary.one_line().c_str());
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_EQ(survey.summary.objective, "range, continuous time");
  const std::map<int, TruePosition> truth = truth_by_id(simulation);
  const double tolerance = simulation.site.tolerance_m;
  for (const TransponderResult& row : survey.transponders) {
    const TruePosition& t = truth.at(row.id);
    const double error = std::hypot(row.x_m - t.x_m, row.y_m - t.y_m);
    if (row.status == TransponderStatus::kAmbiguous) {
      const double other = std::hypot(row.x_alt_m - t.x_m, row.y_alt_m - t.y_m);
      std::printf("  ambiguous %d: candidates %.3f m and %.3f m from the truth\n", row.id, error,
                  other);
      EXPECT_LE(error, tolerance) << "transponder " << row.id
                                  << ": the better fit is not the truth";
    } else if (row.status != TransponderStatus::kKnown) {
      EXPECT_EQ(row.status, TransponderStatus::kOk) << row.id;
      EXPECT_LE(error, tolerance) << "transponder " << row.id << " is " << to_string(row.status)
                                  << " " << error << " m from the truth";
    }
  }
  EXPECT_EQ(survey.summary.transponders_ambiguous, GetParam().ambiguous);
}

INSTANTIATE_TEST_SUITE_P(Sites, ContinuousCurvedDrive,
                         ::testing::Values(ContinuousCurvedCase{SiteKind::kHall, 1, 0},
                                           ContinuousCurvedCase{SiteKind::kLoop, 1, 2}));

// A known coordinate 1 m off on the straight track is named, not absorbed
// into the ambiguous sides.
TEST(StraightTrackKnownCoordinate, OneMetreOffIsNamed) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.seed = 2;
  Simulation simulation = simulate(options);
  const TransponderSpec* moved = testing::move_known_x(&simulation, 1.0, 21);
  ASSERT_NE(moved, nullptr);
  EXPECT_FALSE(
      testing::wrong_known_coordinate_refusal(simulation, *moved, "a 1 m wrong known coordinate")
          .empty());
}

// One transponder at (40, 12) ranged from 60 antenna positions along x, on a
// line or on an arc, with about 1 cm of deterministic noise.
struct LineOrArc {
  internal::Problem problem;
  internal::State state;
  std::vector<char> allowed;
};

LineOrArc line_or_arc(bool arc) {
  LineOrArc c;
  internal::Problem& p = c.problem;
  p.transponder_ids = {1};
  p.height_difference = {-3.0};
  p.fixed = {{false, false}};
  p.known = {internal::Vec2::Zero()};
  const internal::Vec2 transponder(40.0, 12.0);
  const int n = 60;
  p.cycle_begin.push_back(0);
  for (int k = 0; k < n; ++k) {
    const double x = 2.0 * k;
    const double y = arc ? 0.01 * (x - 60.0) * (x - 60.0) : 0.0;
    const internal::Vec2 b(x, y);
    p.cycle_ids.push_back(k + 1);
    p.cycle_time.push_back(0.2 * k);
    const double noise = 0.01 * std::sin(1.7 * k + 0.3);
    const double range = std::sqrt((transponder - b).squaredNorm() + 9.0) + noise;
    p.obs.push_back(internal::Observation{0, range, k});
    p.obs_cycle.push_back(k);
    p.cycle_begin.push_back(k + 1);
    c.state.position.push_back(b);
    c.state.position_active.push_back(1);
  }
  p.flagged_by_unit = {0};
  p.multipath.assign(p.obs.size(), 0);
  c.state.transponder = {transponder};
  c.state.transponder_active = {1};
  c.allowed.assign(p.obs.size(), 1);
  return c;
}

// The mirror test on its own: antenna positions on a line cannot tell a
// transponder from its mirror image; positions on an arc can.
TEST(MirrorTest, LineCannotTellTheSidesAnArcCan) {
  const internal::Vec2 transponder(40.0, 12.0);
  const LineOrArc on_line = line_or_arc(false);
  const internal::MirrorTest line =
      internal::test_mirror_image(on_line.problem, on_line.state, on_line.allowed, 0, 0.01 * 0.01);
  ASSERT_TRUE(line.tested);
  EXPECT_NEAR(line.alternative.x(), 40.0, 0.05);
  EXPECT_NEAR(line.alternative.y(), -12.0, 0.05);
  EXPECT_LT(std::abs(line.cost_difference), 1.0);
  const LineOrArc on_arc = line_or_arc(true);
  const internal::MirrorTest arc =
      internal::test_mirror_image(on_arc.problem, on_arc.state, on_arc.allowed, 0, 0.01 * 0.01);
  ASSERT_TRUE(arc.tested);
  // Re-fitted from the mirror image, the arc's ranges lead back to the
  // transponder, or leave the other side far worse: decided either way.
  const bool fell_back = (arc.alternative - transponder).norm() < 0.05;
  EXPECT_TRUE(fell_back || arc.cost_difference > 1000.0)
      << arc.alternative.transpose() << ", cost difference " << arc.cost_difference;
}

// The status decision on one transponder: the covariance against the
// distances it was measured over, then the mirror image.
TEST(DegenerateGeometry, StatusFromTheCovarianceAndTheMirrorImage) {
  Site site;
  site.range_sigma_m = 0.01;
  site.tolerance_m = 0.15;
  auto classify = [&](bool arc, double radius95) {
    const LineOrArc c = line_or_arc(arc);
    Survey survey;
    TransponderResult row;
    row.id = 1;
    row.x_m = c.state.transponder[0].x();
    row.y_m = c.state.transponder[0].y();
    row.sigma_x_m = row.sigma_y_m = radius95 / 2.45;
    row.cov_xy_m2 = 0.0;
    row.error_radius95_m = radius95;
    row.status = radius95 <= site.tolerance_m ? TransponderStatus::kOk : TransponderStatus::kPoor;
    survey.transponders = {row};
    // Both states classify passes are fitted already (the solution by
    // construction, the mirror image re-fitted with the drive held, which is
    // all the drive of this survey): their cost 1/2 sum e^2 is the refinement's.
    const internal::JointRefinement refine = [&](internal::State* state) {
      double cost = 0.0;
      for (std::size_t o = 0; o < c.problem.obs.size(); ++o) {
        const double e =
            internal::predicted_range(c.problem, *state, c.problem.obs[o], static_cast<int>(o)) -
            c.problem.obs[o].range_m;
        cost += 0.5 * e * e;
      }
      return cost;
    };
    internal::classify_degenerate_geometry(c.problem, site, c.state, c.allowed, refine, &survey);
    return survey;
  };
  // A 95 % radius above a fifth of the median distance (about 40 m here) is no position.
  const Survey wide = classify(true, 9.0);
  EXPECT_EQ(wide.transponders[0].status, TransponderStatus::kUnobservable);
  EXPECT_TRUE(std::isnan(wide.transponders[0].x_m));
  EXPECT_EQ(wide.summary.transponders_unobservable, 1);
  // Well determined on the arc: stays ok.
  const Survey arc = classify(true, 0.05);
  EXPECT_EQ(arc.transponders[0].status, TransponderStatus::kOk);
  EXPECT_EQ(arc.summary.transponders_ok, 1);
  // Well determined on the line, but either side: ambiguous, the two mirror
  // images as candidates (the one that fits a little better first).
  const Survey line = classify(false, 0.05);
  const TransponderResult& both = line.transponders[0];
  EXPECT_EQ(both.status, TransponderStatus::kAmbiguous);
  EXPECT_NEAR(both.x_m, 40.0, 0.05);
  EXPECT_NEAR(both.x_alt_m, 40.0, 0.05);
  EXPECT_NEAR(std::abs(both.y_m), 12.0, 0.05);
  EXPECT_NEAR(both.y_m + both.y_alt_m, 0.0, 0.1);
  EXPECT_EQ(line.summary.transponders_ambiguous, 1);
}

// The rows' own looks run on the cores before the joint refinements, which
// run in row order: a survey of many rows on a line, on an arc and too wide
// to be a position is classified alike on one thread and on three.
TEST(DegenerateGeometry, ManyRowsAreClassifiedAlikeOnOneThreadAndOnThree) {
  Site site;
  site.range_sigma_m = 0.01;
  site.tolerance_m = 0.15;
  std::vector<internal::TransponderGeometry> geometry;
  Survey survey;
  for (int t = 0; t < 30; ++t) {
    const bool arc = t % 3 == 1;
    const double radius95 = t % 3 == 2 ? 9.0 : 0.05;
    const internal::Vec2 transponder(40.0 + t, 12.0 + 0.5 * t);
    internal::TransponderGeometry g;
    for (int k = 0; k < 60; ++k) {
      const double x = 2.0 * k;
      const internal::Vec2 b(x, arc ? 0.01 * (x - 60.0) * (x - 60.0) : 0.0);
      const double noise = 0.01 * std::sin(1.7 * k + 0.3 * t);
      g.anchors.push_back(
          internal::Anchor{b, std::sqrt((transponder - b).squaredNorm() + 9.0) + noise, 3.0});
    }
    g.solved = transponder;
    geometry.push_back(g);
    TransponderResult row;
    row.id = t + 1;
    row.x_m = transponder.x();
    row.y_m = transponder.y();
    row.sigma_x_m = row.sigma_y_m = radius95 / 2.45;
    row.cov_xy_m2 = 0.0;
    row.error_radius95_m = radius95;
    row.status = radius95 <= site.tolerance_m ? TransponderStatus::kOk : TransponderStatus::kPoor;
    survey.transponders.push_back(row);
  }
  // The drive held: the joint cost is every row's 1/2 sum e^2, row t at *position.
  const internal::RefinementFrom refine_from = [&](int moved, internal::Vec2* position) {
    double cost = 0.0;
    for (std::size_t t = 0; t < geometry.size(); ++t) {
      const internal::Vec2 at = static_cast<int>(t) == moved ? *position : geometry[t].solved;
      for (const internal::Anchor& a : geometry[t].anchors) {
        const double e = std::sqrt((at - a.point).squaredNorm() + a.dz * a.dz) - a.range_m;
        cost += 0.5 * e * e;
      }
    }
    return cost;
  };
  Survey one = survey;
  Survey three = survey;
  internal::classify_degenerate_geometry(geometry, site, refine_from, &one, 1);
  internal::classify_degenerate_geometry(geometry, site, refine_from, &three, 3);
  int ambiguous = 0;
  int unobservable = 0;
  for (std::size_t t = 0; t < geometry.size(); ++t) {
    SCOPED_TRACE("row " + std::to_string(t));
    const TransponderResult& a = one.transponders[t];
    const TransponderResult& b = three.transponders[t];
    EXPECT_EQ(a.status, b.status);
    EXPECT_EQ(std::isnan(a.x_m), std::isnan(b.x_m));
    if (!std::isnan(a.x_m)) {
      EXPECT_EQ(a.x_m, b.x_m);
      EXPECT_EQ(a.y_m, b.y_m);
    }
    ambiguous += a.status == TransponderStatus::kAmbiguous;
    unobservable += a.status == TransponderStatus::kUnobservable;
  }
  EXPECT_EQ(ambiguous, 10) << "the rows on the line";
  EXPECT_EQ(unobservable, 10) << "the rows too wide to be a position";
  EXPECT_EQ(three.summary.transponders_ok, 10) << "the rows on the arc";
}

// The table carries both candidates of an ambiguous row and reads tables
// written before the columns existed.
TEST(AmbiguousTable, BothCandidatesRoundTrip) {
  Survey survey;
  TransponderResult ambiguous;
  ambiguous.id = 4;
  ambiguous.x_m = 10.0;
  ambiguous.y_m = 5.0;
  ambiguous.x_alt_m = 10.5;
  ambiguous.y_alt_m = -5.25;
  ambiguous.status = TransponderStatus::kAmbiguous;
  TransponderResult ok;
  ok.id = 5;
  ok.x_m = 1.0;
  ok.y_m = 2.0;
  ok.status = TransponderStatus::kOk;
  survey.transponders = {ambiguous, ok};
  const std::string text = format_table_csv(survey);
  EXPECT_NE(text.find("status,x_alt_m,y_alt_m\n"), std::string::npos) << text;
  EXPECT_NE(text.find(",ambiguous,10.5000,-5.2500\n"), std::string::npos) << text;
  EXPECT_NE(text.find(",ok,,\n"), std::string::npos) << text;
  const std::vector<TransponderResult> rows = parse_table_csv(text, "t.csv");
  ASSERT_EQ(rows.size(), 2U);
  EXPECT_EQ(rows[0].status, TransponderStatus::kAmbiguous);
  EXPECT_DOUBLE_EQ(rows[0].x_alt_m, 10.5);
  EXPECT_DOUBLE_EQ(rows[0].y_alt_m, -5.25);
  EXPECT_TRUE(std::isnan(rows[1].x_alt_m));

  const std::vector<TransponderResult> old =
      parse_table_csv("transponder,x_m,y_m,status\n7,1.0,2.0,ok\n", "old.csv");
  ASSERT_EQ(old.size(), 1U);
  EXPECT_TRUE(std::isnan(old[0].x_alt_m));
}

void expect_table_error(const std::string& text, int line, const std::string& field,
                        const std::string& words) {
  try {
    parse_table_csv(text, "t.csv");
    FAIL() << "accepted: " << text;
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "t.csv");
    EXPECT_EQ(e.line(), line) << e.what();
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
  }
}

TEST(AmbiguousTable, BadRowsAreNamed) {
  const std::string header = "transponder,x_m,y_m,status,x_alt_m,y_alt_m\n";
  expect_table_error(header + "1,1,2,ok,,\n2,1,2,ambiguous,,\n", 3, "x_alt_m",
                     "gives both candidates");
  expect_table_error(header + "1,1,2,ok,3,4\n", 2, "x_alt_m",
                     "only an ambiguous or conflicting row");
  expect_table_error(header + "1,1,2,ambiguous,3,\n", 2, "y_alt_m", "given together");
  expect_table_error(header + "1,,,ambiguous,3,4\n", 2, "x_m", "gives both candidates");
  expect_table_error(header + "1,1,2,mirrored,3,4\n", 2, "status", "ambiguous or conflicting");
  expect_table_error(header + "1,1,2,conflicting,,\n", 2, "x_alt_m",
                     "a conflicting row gives both places");
}

TEST(ConflictingTable, ReadsBackWithBothPlaces) {
  const std::vector<TransponderResult> rows = parse_table_csv(
      "transponder,x_m,y_m,status,x_alt_m,y_alt_m\n3,17.8893,350.8416,conflicting,48.2404,"
      "264.1038\n",
      "t.csv");
  ASSERT_EQ(rows.size(), 1U);
  EXPECT_EQ(rows[0].status, TransponderStatus::kConflicting);
  EXPECT_DOUBLE_EQ(rows[0].x_alt_m, 48.2404);
  EXPECT_DOUBLE_EQ(rows[0].y_alt_m, 264.1038);
}

}  // namespace
}  // namespace lprcal
