// The post-solve consistency test (solver/src/consistency.h): the truth passes,
// a geometry that is wrong by a little everywhere or bent around one
// transponder is refused by name, a straight track's truth is not refused
// (its open sides are the ambiguity classification's, tests/test_ambiguity.cc);
// and end to end, the reconstructions that used to be reported ok while
// metres off are right or refused.

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "consistency.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "multilateration.h"
#include "objectives.h"
#include "problem.h"
#include "support/test_support.h"

namespace lprcal {
namespace {

using internal::Vec2;

struct Case {
  Simulation simulation;
  internal::Problem problem;
  internal::State state;
  std::vector<char> allowed;
};

Case truth_case(SiteKind kind, int seed) {
  SimulationOptions options;
  options.kind = kind;
  options.seed = static_cast<std::uint64_t>(seed);
  Case c{simulate(options), {}, {}, {}};
  c.problem = internal::build_problem(c.simulation.drive, c.simulation.site);
  c.state = testing::true_state(c.problem, c.simulation);
  return c;
}

// What the residual test leaves: ranges within four sigma of `state`.
void allow_within_four_sigma(Case* c) {
  const double limit = 4.0 * c->simulation.site.range_sigma_m;
  c->allowed.assign(c->problem.num_obs(), 0);
  for (int k = 0; k < c->problem.num_cycles(); ++k) {
    for (int o = c->problem.cycle_begin[k]; o < c->problem.cycle_begin[k + 1]; ++o) {
      const double e = c->problem.obs[o].range_m -
                       internal::predicted_range(c->problem, c->state, c->problem.obs[o], k);
      c->allowed[o] = std::abs(e) <= limit ? 1 : 0;
    }
  }
}

// Each position re-fitted to the transponders as they are in the state: a
// wrong geometry's positions follow it, as a solve's would.
void refit_positions(Case* c) {
  const internal::RobustLoss loss{Loss::kCauchy, 3.0 * c->simulation.site.range_sigma_m};
  for (int k = 0; k < c->problem.num_cycles(); ++k) {
    const std::vector<internal::Anchor> anchors =
        internal::anchors_from_transponders(c->problem, c->state, k);
    if (anchors.size() >= 3) {
      c->state.position[k] = internal::fit_point(anchors, c->state.position[k], loss).point;
    }
  }
}

internal::ConsistencyReport check(const Case& c) {
  internal::ConsistencyOptions options;
  options.range_sigma_m = c.simulation.site.range_sigma_m;
  return internal::check_consistency(c.problem, c.state, c.allowed, options);
}

class TruthIsConsistent : public ::testing::TestWithParam<SiteKind> {};

TEST_P(TruthIsConsistent, NoTransponderNamed) {
  Case c = truth_case(GetParam(), 1);
  allow_within_four_sigma(&c);
  const internal::ConsistencyReport report = check(c);
  EXPECT_TRUE(report.consistent()) << report.reason;
  EXPECT_GT(report.residuals, 1000);
  EXPECT_LT(std::abs(report.runs_z), 4.0);
  for (const internal::TransponderConsistency& row : report.per_transponder) {
    EXPECT_LT(row.misfit_z, 6.0) << "transponder " << c.problem.transponder_ids[row.transponder];
  }
}

INSTANTIATE_TEST_SUITE_P(Sites, TruthIsConsistent,
                         ::testing::Values(SiteKind::kSeed, SiteKind::kHall, SiteKind::kLoop));

// A geometry 0.5 % too large with its positions re-fitted: each range is
// off by a few centimetres, within the residual test, and the misfit
// follows the drive smoothly.
TEST(Consistency, AGeometryWrongByALittleEverywhereIsRefused) {
  Case c = truth_case(SiteKind::kSeed, 1);
  Vec2 centre = Vec2::Zero();
  for (const Vec2& t : c.state.transponder) {
    centre += t;
  }
  centre /= static_cast<double>(c.state.transponder.size());
  for (Vec2& t : c.state.transponder) {
    t = centre + 1.005 * (t - centre);
  }
  refit_positions(&c);
  allow_within_four_sigma(&c);
  const internal::ConsistencyReport report = check(c);
  EXPECT_FALSE(report.consistent());
  EXPECT_LT(report.runs_z, -4.5);
  EXPECT_NE(report.reason.find("runs test"), std::string::npos) << report.reason;
}

// One transponder 12 cm off (four sigma), the rest right: its ranges stay
// mostly within the residual test, but they fit far worse than the others'.
TEST(Consistency, ATransponderTheGeometryBendsAroundIsNamed) {
  Case c = truth_case(SiteKind::kHall, 2);
  int moved = -1;
  for (int t = 0; t < c.problem.num_transponders(); ++t) {
    if (!c.problem.fixed[t][0] && !c.problem.fixed[t][1]) {
      moved = t;
      break;
    }
  }
  ASSERT_GE(moved, 0);
  c.state.transponder[moved] += Vec2(0.12, 0.0);
  allow_within_four_sigma(&c);
  const internal::ConsistencyReport report = check(c);
  ASSERT_FALSE(report.consistent());
  EXPECT_EQ(report.inconsistent.front(), moved);
  const std::string id = std::to_string(c.problem.transponder_ids[moved]);
  EXPECT_EQ(report.reason.rfind("transponder " + id + " fits the reconstruction", 0), 0u)
      << report.reason;
}

// Every position on one line: the mirror images fit as well, but the truth
// is no wrong basin and is not refused.
TEST(Consistency, AStraightTracksTruthIsNotRefused) {
  Case c = truth_case(SiteKind::kStraight, 1);
  allow_within_four_sigma(&c);
  const internal::ConsistencyReport report = check(c);
  EXPECT_TRUE(report.consistent()) << report.reason;
  EXPECT_GT(report.residuals, 1000);
}

// End to end: a survey is right, or it is refused, or the transponders it
// cannot place are not ok. Never metres off and ok.
Survey expect_right_or_not_ok(const Simulation& simulation, const std::string& name) {
  Survey survey;
  try {
    survey = solve(simulation.drive, simulation.site, SolveOptions{});
  } catch (const std::exception& e) {
    ADD_FAILURE() << name << ": solve threw on good input: " << e.what();
    return survey;
  }
  if (!survey.summary.usable()) {
    EXPECT_FALSE(survey.summary.message.empty()) << name;
    return survey;
  }
  for (const TransponderResult& row : survey.transponders) {
    if (row.status != TransponderStatus::kOk) {
      continue;
    }
    for (const TruePosition& truth : simulation.truth) {
      if (truth.key == row.id) {
        EXPECT_LT(std::hypot(row.x_m - truth.x_m, row.y_m - truth.y_m), 0.15)
            << name << ": transponder " << row.id << " is ok; " << survey.summary.one_line();
      }
    }
  }
  return survey;
}

// With every real-world effect, seed 5 of the seed site converged with a
// range scale 0.7 % off and every transponder 0.3-1.8 m off, 16 of them ok.
TEST(ConsistencyEndToEnd, RealWorldSeedSiteSeedFiveIsRightOrRefused) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 5;
  ASSERT_TRUE(apply_effects("real", &options));
  const Survey survey = expect_right_or_not_ok(simulate(options), "seed 5, real-world effects");
  // Refused, the survey names the transponder the geometry bends around: 18
  // (y known), whose whole closest pass is two reflection bursts, 80 of its
  // 191 ranges 0.6-0.94 m long. Refused by the residuals' structure (20.2
  // standard errors) since the polled ranges move along a reconstruction
  // refused for its unexplained cycles too; named on that refusal before.
  // Since the screening's loss is one-sided (solve.cc) it converges right
  // (Seed/RealWorldTest seed_seed5 in tests/test_real_world.cc).
  if (survey.summary.termination != TerminationType::kConvergence) {
    EXPECT_NE(survey.summary.message.find("transponder 18 fits the reconstruction"),
              std::string::npos)
        << survey.summary.one_line();
  }
}

class StraightHonesty : public ::testing::TestWithParam<int> {};

// A straight track decides no side: a transponder of it is never ok unless
// a known coordinate decides it (the simulated frame is turned, so either one
// does) (on main, seeds 2 and 3
// converged with ten and eight transponders in their mirror images, 11-33 m
// off, all ok; with branch 4's faster start values seed 1 did).
TEST_P(StraightHonesty, NoUndecidedTransponderIsOk) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.seed = static_cast<std::uint64_t>(GetParam());
  const Simulation simulation = simulate(options);
  const Survey survey =
      expect_right_or_not_ok(simulation, "straight, seed " + std::to_string(GetParam()));
  int undecided = 0;
  for (const TransponderResult& row : survey.transponders) {
    const TransponderSpec* spec = simulation.site.find(row.id);
    if (spec == nullptr || (!spec->x_m && !spec->y_m)) {
      ++undecided;
      EXPECT_NE(row.status, TransponderStatus::kOk)
          << "transponder " << row.id << "; " << survey.summary.one_line();
    }
  }
  EXPECT_GE(undecided, 10);
  // Ambiguous (with both images) by the status decision, or poor by the
  // consistency test's second opinion: never surveyed.
  if (survey.summary.usable()) {
    EXPECT_GE(survey.summary.transponders_poor + survey.summary.transponders_ambiguous, undecided)
        << survey.summary.one_line();
  }
}

INSTANTIATE_TEST_SUITE_P(Seeds, StraightHonesty, ::testing::Range(1, 4));

// The seed site is cheap to solve: twenty seeds beyond the acceptance five.
class SeedSiteHonesty : public ::testing::TestWithParam<int> {};

TEST_P(SeedSiteHonesty, RightOrRefused) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = static_cast<std::uint64_t>(GetParam());
  expect_right_or_not_ok(simulate(options), "seed site, seed " + std::to_string(GetParam()));
}

INSTANTIATE_TEST_SUITE_P(Seeds, SeedSiteHonesty, ::testing::Range(6, 26));

}  // namespace
}  // namespace lprcal
