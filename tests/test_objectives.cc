// The objectives (gradients and Hessians against finite differences of their own costs),
// Levenberg-Marquardt on both, the 95 % error radius and the single-point locators.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include "block_system.h"
#include "levenberg_marquardt.h"
#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/solve.h"
#include "multilateration.h"
#include "objectives.h"
#include "problem.h"
#include "support/small_problem.h"
#include "uncertainty.h"

namespace lprcal::internal {
namespace {

using namespace test_problems;  // NOLINT: the shared small problems

// One estimated coordinate: a transponder's (position == false) or a cycle's position's.
struct Coordinate {
  bool position = false;
  int index = 0;
  int axis = 0;
};

std::vector<Coordinate> free_coordinates(const Problem& problem, const ActiveSet& active) {
  std::vector<Coordinate> out;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (active.transponder_free[2 * t + c] != 0) {
        out.push_back({false, t, c});
      }
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] != 0) {
      out.push_back({true, k, 0});
      out.push_back({true, k, 1});
    }
  }
  return out;
}

double& coordinate_of(State& state, const Coordinate& x) {
  return x.position ? state.position[x.index](x.axis) : state.transponder[x.index](x.axis);
}

// The gradient of a BlockSystem over the free coordinates, in free_coordinates() order.
Eigen::VectorXd gradient_vector(const BlockSystem& system, const std::vector<Coordinate>& xs) {
  Eigen::VectorXd g(xs.size());
  for (std::size_t i = 0; i < xs.size(); ++i) {
    g(i) = xs[i].position ? system.gb[xs[i].index](xs[i].axis) : system.gt[xs[i].index](xs[i].axis);
  }
  return g;
}

// The Hessian the blocks describe, over the free coordinates. Pairs without a block (two
// transponders, two positions, or a transponder and a position no observation couples) are
// zero: the structure claim is part of what the finite differences check.
Eigen::MatrixXd hessian_matrix(const Problem& problem, const ActiveSet& active,
                               const BlockSystem& system, const std::vector<Coordinate>& xs) {
  const int size = static_cast<int>(xs.size());
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(size, size);
  for (int i = 0; i < size; ++i) {
    for (int j = 0; j < size; ++j) {
      const Coordinate& a = xs[i];
      const Coordinate& b = xs[j];
      if (!a.position && !b.position && a.index == b.index) {
        h(i, j) = system.tt[a.index](a.axis, b.axis);
      } else if (a.position && b.position && a.index == b.index) {
        h(i, j) = system.bb[a.index](a.axis, b.axis);
      } else if (a.position != b.position) {
        const Coordinate& t = a.position ? b : a;
        const Coordinate& k = a.position ? a : b;
        for (int o = problem.cycle_begin[k.index]; o < problem.cycle_begin[k.index + 1]; ++o) {
          if (active.obs_used[o] != 0 && problem.obs[o].transponder == t.index) {
            h(i, j) += system.tb[o](t.axis, k.axis);
          }
        }
      }
    }
  }
  return h;
}

// Five-point central difference: exact for polynomials up to degree four (the seed
// objective's cost in any one coordinate), O(h^4) otherwise.
template <typename Function>
auto five_point(const Function& f, double h) {
  // Evaluated into the function's own type: an Eigen expression would outlive its operands.
  using Value = std::decay_t<decltype(f(h))>;
  return Value((8.0 * (f(h) - f(-h)) - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h));
}

Eigen::VectorXd numeric_gradient(const Objective& objective, const State& state,
                                 const ActiveSet& active, const std::vector<Coordinate>& xs,
                                 double h) {
  Eigen::VectorXd g(xs.size());
  for (std::size_t i = 0; i < xs.size(); ++i) {
    g(i) = five_point(
        [&](double step) {
          State moved = state;
          coordinate_of(moved, xs[i]) += step;
          return objective.cost(moved, active);
        },
        h);
  }
  return g;
}

Eigen::MatrixXd numeric_hessian(const Objective& objective, const State& state,
                                const ActiveSet& active, const std::vector<Coordinate>& xs,
                                double h) {
  Eigen::MatrixXd hessian(xs.size(), xs.size());
  for (std::size_t j = 0; j < xs.size(); ++j) {
    hessian.col(j) = five_point(
        [&](double step) {
          State moved = state;
          coordinate_of(moved, xs[j]) += step;
          BlockSystem system;
          objective.linearize(moved, active, &system);
          return Eigen::VectorXd(gradient_vector(system, xs));
        },
        h);
  }
  return hessian;
}

// Componentwise relative agreement; components far below the largest (where a relative test
// would only measure cancellation) are held to the same absolute error as one at 1e-3 of it.
// Coordinates flagged in `skip` are not compared.
void expect_gradient_near(const Eigen::VectorXd& value, const Eigen::VectorXd& reference,
                          const std::vector<Coordinate>& xs, double tolerance,
                          const std::vector<char>& skip = {}) {
  const double floor = 1e-3 * reference.cwiseAbs().maxCoeff();
  ASSERT_GT(floor, 0.0);
  for (int i = 0; i < reference.size(); ++i) {
    if (!skip.empty() && skip[i] != 0) {
      continue;
    }
    const double scale = std::max(std::abs(reference(i)), floor);
    EXPECT_LE(std::abs(value(i) - reference(i)), tolerance * scale)
        << (xs[i].position ? "position " : "transponder ") << xs[i].index << " axis " << xs[i].axis
        << ": " << value(i) << " vs " << reference(i);
  }
}

// Every column against its largest entry, so that the structural zeros are tested too.
void expect_hessian_near(const Eigen::MatrixXd& value, const Eigen::MatrixXd& reference,
                         const std::vector<Coordinate>& xs, double tolerance) {
  for (int j = 0; j < reference.cols(); ++j) {
    const double scale = reference.col(j).cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 0.0);
    for (int i = 0; i < reference.rows(); ++i) {
      EXPECT_LE(std::abs(value(i, j) - reference(i, j)), tolerance * scale)
          << "d2/d(" << (xs[i].position ? "B" : "T") << xs[i].index << "," << xs[i].axis << ") d("
          << (xs[j].position ? "B" : "T") << xs[j].index << "," << xs[j].axis
          << "): " << value(i, j) << " vs " << reference(i, j);
    }
  }
}

// A small problem away from its minimum: noisy ranges, a perturbed state, one position
// inactive and two ranges not allowed (they must drop out of cost and derivatives alike), and
// some cycles ranging one transponder twice.
struct Linearisation {
  TestProblem test;
  State state;
  ActiveSet active;
};

Linearisation make_linearisation(double noise_m, double perturbation, bool fix_known,
                                 std::uint64_t seed) {
  Linearisation l;
  l.test = make_problem({.transponders = 6,
                         .cycles = 30,
                         .visible = 4,
                         .noise_m = noise_m,
                         .seed = seed,
                         .duplicate_every = 5});
  const Problem& problem = l.test.problem;
  l.state = perturbed(problem, l.test.truth, perturbation, /*keep_known=*/fix_known, seed + 1);
  l.state.position_active[7] = 0;
  std::vector<char> allowed(problem.num_obs(), 1);
  allowed[problem.cycle_begin[3]] = 0;
  allowed[problem.cycle_begin[12] + 1] = 0;
  l.active = ActiveSet::from_state(problem, l.state, allowed, fix_known);
  return l;
}

TEST(SeedObjectiveTest, GradientMatchesFiniteDifferences) {
  Linearisation l = make_linearisation(0.05, 0.5, /*fix_known=*/false, 41);
  const Problem& problem = l.test.problem;
  // The known coordinates sit off their values, so the quartic penalty has a gradient.
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem.fixed[t][c]) {
        l.state.transponder[t](c) = problem.known[t](c) + (c == 0 ? 0.3 : -0.2);
      }
    }
  }
  const SeedObjective objective(problem, 1e3);
  const std::vector<Coordinate> xs = free_coordinates(problem, l.active);
  ASSERT_EQ(xs.size(), 12u + 2u * 29u);  // known coordinates are free under the seed objective
  BlockSystem system;
  objective.linearize(l.state, l.active, &system);
  // The cost is a quartic polynomial in every coordinate, so the five-point rule is exact and
  // only rounding remains: h = 1e-3 m keeps it far below the tolerance.
  expect_gradient_near(gradient_vector(system, xs),
                       numeric_gradient(objective, l.state, l.active, xs, 1e-3), xs, 1e-6);
}

TEST(SeedObjectiveTest, PenaltyGradientIsFourGammaDeltaCubed) {
  // The penalty alone, in closed form: the finite differences above would not notice a
  // penalty missing from both cost and gradient.
  Linearisation l = make_linearisation(0.0, 0.0, /*fix_known=*/false, 42);
  const Problem& problem = l.test.problem;
  const double gamma = 1e3;
  const double delta = 0.3;
  l.state.transponder[0].x() = problem.known[0].x() + delta;
  const SeedObjective objective(problem, gamma);
  BlockSystem system;
  objective.linearize(l.state, l.active, &system);
  const double range_part = [&] {
    // The range terms' share of d/dx T_0, from the same state with the penalty switched off.
    const SeedObjective no_penalty(problem, 0.0);
    BlockSystem s;
    no_penalty.linearize(l.state, l.active, &s);
    return s.gt[0].x();
  }();
  EXPECT_NEAR(system.gt[0].x() - range_part, 4.0 * gamma * delta * delta * delta, 1e-9);
  EXPECT_NEAR(
      objective.cost(l.state, l.active) - SeedObjective(problem, 0.0).cost(l.state, l.active),
      gamma * std::pow(delta, 4), 1e-9);
}

TEST(SeedObjectiveTest, HessianMatchesFiniteDifferencesOfGradient) {
  Linearisation l = make_linearisation(0.05, 0.5, /*fix_known=*/false, 43);
  const Problem& problem = l.test.problem;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem.fixed[t][c]) {
        l.state.transponder[t](c) = problem.known[t](c) - 0.25;
      }
    }
  }
  const SeedObjective objective(problem, 1e3);
  const std::vector<Coordinate> xs = free_coordinates(problem, l.active);
  BlockSystem system;
  objective.linearize(l.state, l.active, &system);
  // The gradient is cubic in every coordinate: five-point differences are exact again.
  expect_hessian_near(hessian_matrix(problem, l.active, system, xs),
                      numeric_hessian(objective, l.state, l.active, xs, 1e-3), xs, 1e-6);
}

// The range objective's residuals straddle the loss scale (0.1 m): noise 0.05 m and a 0.15 m
// perturbation put some well inside the quadratic zone and some well beyond it.
TEST(RangeObjectiveTest, GradientMatchesFiniteDifferencesForEveryLoss) {
  const Linearisation l = make_linearisation(0.05, 0.15, /*fix_known=*/true, 44);
  const Problem& problem = l.test.problem;
  int inside = 0;
  int beyond = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (l.active.obs_used[o] != 0) {
        const double e =
            std::abs(predicted_range(problem, l.state, problem.obs[o], k) - problem.obs[o].range_m);
        inside += e < 0.05 ? 1 : 0;
        beyond += e > 0.2 ? 1 : 0;
      }
    }
  }
  ASSERT_GE(inside, 10);
  ASSERT_GE(beyond, 10);
  const std::vector<Coordinate> xs = free_coordinates(problem, l.active);
  ASSERT_EQ(xs.size(), 8u + 2u * 29u);  // known coordinates held
  // h = 1e-4 m: O(h^4) truncation against a loss that bends on a 0.1 m scale, and rounding of
  // eps * cost / h, both near 1e-12.
  constexpr double kStep = 1e-4;
  constexpr double kScale = 0.1;
  // Huber's rho(e^2) has a jump in its second derivative at |e| = scale, and a stencil across
  // it is only O(h) accurate. A residual moves by at most the step when one coordinate does,
  // so coordinates with a residual within the stencil's reach (2h) of the kink are left out.
  std::vector<char> near_kink(xs.size(), 0);
  for (std::size_t i = 0; i < xs.size(); ++i) {
    for (int k = 0; k < problem.num_cycles(); ++k) {
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        const bool involved =
            xs[i].position ? xs[i].index == k : xs[i].index == problem.obs[o].transponder;
        if (!involved || l.active.obs_used[o] == 0) {
          continue;
        }
        const double e =
            std::abs(predicted_range(problem, l.state, problem.obs[o], k) - problem.obs[o].range_m);
        if (std::abs(e - kScale) <= 3.0 * kStep) {
          near_kink[i] = 1;
        }
      }
    }
  }
  ASSERT_LE(std::count(near_kink.begin(), near_kink.end(), 1), 3);
  for (Loss loss : {Loss::kCauchy, Loss::kHuber, Loss::kNone}) {
    SCOPED_TRACE(to_string(loss));
    const RangeObjective objective(problem, RobustLoss{loss, kScale});
    BlockSystem system;
    objective.linearize(l.state, l.active, &system);
    expect_gradient_near(gradient_vector(system, xs),
                         numeric_gradient(objective, l.state, l.active, xs, kStep), xs, 1e-6,
                         loss == Loss::kHuber ? near_kink : std::vector<char>{});
  }
  // The one-sided Cauchy (its cost through RhoSum's two products, its weights per side).
  RobustLoss one_sided{Loss::kCauchy, kScale};
  one_sided.shorter_scale = 4.0 * kScale;
  const RangeObjective objective(problem, one_sided);
  BlockSystem system;
  objective.linearize(l.state, l.active, &system);
  expect_gradient_near(gradient_vector(system, xs),
                       numeric_gradient(objective, l.state, l.active, xs, kStep), xs, 1e-6, {});
}

TEST(RangeObjectiveTest, GaussNewtonIsTheExactHessianAtZeroResidual) {
  // With every residual zero the neglected second-order terms vanish and the IRLS weights are
  // one, so the blocks must be the exact Hessian of the cost, whatever the loss.
  const Linearisation l = make_linearisation(0.0, 0.0, /*fix_known=*/true, 45);
  const Problem& problem = l.test.problem;
  const std::vector<Coordinate> xs = free_coordinates(problem, l.active);
  for (Loss loss : {Loss::kCauchy, Loss::kNone}) {
    SCOPED_TRACE(to_string(loss));
    const RangeObjective objective(problem, RobustLoss{loss, 0.1});
    BlockSystem system;
    objective.linearize(l.state, l.active, &system);
    ASSERT_LT(gradient_vector(system, xs).cwiseAbs().maxCoeff(), 1e-12);
    expect_hessian_near(hessian_matrix(problem, l.active, system, xs),
                        numeric_hessian(objective, l.state, l.active, xs, 1e-4), xs, 1e-6);
  }
}

TEST(RangeObjectiveTest, LossWeightIsTheDerivativeOfRho) {
  for (Loss loss : {Loss::kCauchy, Loss::kHuber, Loss::kNone}) {
    SCOPED_TRACE(to_string(loss));
    const RobustLoss rho{loss, 0.1};
    EXPECT_EQ(rho.rho(0.0), 0.0);
    EXPECT_EQ(rho.weight(0.0), 1.0);
    for (double s : {1e-4, 0.003, 0.02, 0.5, 30.0}) {
      const double h = 1e-6 * s;
      const double derivative = (rho.rho(s + h) - rho.rho(s - h)) / (2.0 * h);
      EXPECT_NEAR(rho.weight(s), derivative, 1e-6 * rho.weight(s)) << "s = " << s;
    }
  }
  // Huber joins its two pieces continuously at s = scale^2.
  const RobustLoss huber{Loss::kHuber, 0.1};
  EXPECT_NEAR(huber.rho(0.01 * (1.0 - 1e-12)), huber.rho(0.01 * (1.0 + 1e-12)), 1e-12);
  // Cauchy: c^2 log(1 + s / c^2).
  EXPECT_NEAR(RobustLoss({Loss::kCauchy, 0.1}).rho(0.01), 0.01 * std::log(2.0), 1e-15);
}

// Residuals are predicted - measured: a reflected range, measured longer than
// predicted, is negative and gets the loss at its scale; a range measured
// shorter gets the wide scale, so it pulls harder than a long one as far off.
TEST(RobustLossTest, OneSidedLossIsWideWhereTheMeasuredRangeIsShorter) {
  for (Loss loss : {Loss::kCauchy, Loss::kHuber}) {
    SCOPED_TRACE(to_string(loss));
    RobustLoss one_sided{loss, 0.1};
    one_sided.shorter_scale = 0.4;
    const RobustLoss longer{loss, 0.1};
    const RobustLoss shorter{loss, 0.4};
    for (double e : {1e-3, 0.05, 0.1, 0.3, 2.0}) {
      EXPECT_EQ(one_sided.residual_rho(-e), longer.rho(e * e)) << "e = " << e;
      EXPECT_EQ(one_sided.residual_rho(e), shorter.rho(e * e)) << "e = " << e;
      EXPECT_EQ(one_sided.residual_weight(-e), longer.weight(e * e)) << "e = " << e;
      EXPECT_EQ(one_sided.residual_weight(e), shorter.weight(e * e)) << "e = " << e;
      EXPECT_GE(one_sided.residual_rho(e), one_sided.residual_rho(-e)) << "e = " << e;
    }
    EXPECT_GT(one_sided.residual_rho(0.3), 1.5 * one_sided.residual_rho(-0.3));
    // The weight is d(rho / 2)/de / e on either side: the IRLS Hessian matches the cost.
    for (double e : {-2.0, -0.3, -0.05, 0.05, 0.3, 2.0}) {
      const double h = 1e-6;
      const double derivative =
          (one_sided.residual_rho(e + h) - one_sided.residual_rho(e - h)) / (2.0 * h);
      EXPECT_NEAR(one_sided.residual_weight(e), 0.5 * derivative / e, 1e-6) << "e = " << e;
    }
    // Smooth across zero: both sides start as e^2.
    EXPECT_EQ(one_sided.residual_rho(0.0), 0.0);
    EXPECT_EQ(one_sided.residual_weight(0.0), 1.0);
    EXPECT_NEAR(one_sided.residual_rho(1e-3), one_sided.residual_rho(-1e-3), 1e-9);
  }
  // A symmetric loss is one-sided in nothing: the same scale on both sides.
  const RobustLoss symmetric{Loss::kCauchy, 0.1};
  EXPECT_FALSE(symmetric.one_sided());
  EXPECT_EQ(symmetric.residual_rho(0.3), symmetric.residual_rho(-0.3));
}

// The one-sided Cauchy's sum keeps each side's own product: the cost over
// mixed residuals is the sum of each residual's rho.
TEST(RobustLossTest, OneSidedSumIsTheSumOfEachResidualsRho) {
  RobustLoss one_sided{Loss::kCauchy, 0.1};
  one_sided.shorter_scale = 0.4;
  RhoSum sum(one_sided);
  double expected = 0.0;
  for (double e : {-3.0, -0.2, -0.01, 0.0, 0.02, 0.15, 1.0, 50.0}) {
    sum.add_residual(e);
    expected += one_sided.residual_rho(e);
  }
  EXPECT_NEAR(sum.total(), expected, 1e-12 * expected);
}

double max_error(const Problem& problem, const State& state, const State& truth) {
  double error = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    error = std::max(error, (state.transponder[t] - truth.transponder[t]).norm());
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] != 0) {
      error = std::max(error, (state.position[k] - truth.position[k]).norm());
    }
  }
  return error;
}

// The second-order weight is the curvature of rho(e^2) / 2 in e wherever that
// is at least the floor's share of the IRLS weight, and that share beyond
// (Cauchy past e = c: the loss bends down there).
TEST(RobustLossTest, SecondOrderWeightIsTheLossCurvatureAboveItsFloor) {
  constexpr double kScale = 0.1;
  for (Loss loss : {Loss::kCauchy, Loss::kHuber, Loss::kNone}) {
    SCOPED_TRACE(to_string(loss));
    const RobustLoss rho{loss, kScale};
    int floored = 0;
    for (double e : {1e-3, 0.02, 0.05, 0.08, 0.099, 0.101, 0.15, 0.3, 2.0}) {
      const double h = 1e-5;
      const double half_rho = 0.5 * rho.rho(e * e);
      const double curvature =
          (0.5 * rho.rho((e + h) * (e + h)) - 2.0 * half_rho + 0.5 * rho.rho((e - h) * (e - h))) /
          (h * h);
      const double floor = RobustLoss::kSecondOrderFloor * rho.weight(e * e);
      const double expected = loss == Loss::kNone ? 1.0 : std::max(curvature, floor);
      floored += expected == floor && loss != Loss::kNone ? 1 : 0;
      EXPECT_NEAR(rho.second_order_weight(e * e), expected, 1e-4) << "e = " << e;
      EXPECT_GT(rho.second_order_weight(e * e), 0.0) << "e = " << e;
      // Never stiffer than IRLS: the loss never curves up faster than e^2.
      EXPECT_LE(rho.second_order_weight(e * e), rho.weight(e * e) + 1e-15) << "e = " << e;
    }
    if (loss != Loss::kNone) {
      EXPECT_GE(floored, 3);
    }
  }
  // A one-sided loss curves with its shorter side's scale where e > 0.
  RobustLoss one_sided{Loss::kCauchy, kScale};
  one_sided.shorter_scale = 4.0 * kScale;
  const RobustLoss shorter{Loss::kCauchy, 4.0 * kScale};
  const RobustLoss longer{Loss::kCauchy, kScale};
  for (double e : {0.05, 0.2, 1.0}) {
    EXPECT_EQ(one_sided.residual_second_order_weight(e), shorter.second_order_weight(e * e));
    EXPECT_EQ(one_sided.residual_second_order_weight(-e), longer.second_order_weight(e * e));
  }
}

// The loss's own curvature changes the Hessian blocks only, so the minimum is
// IRLS's; started near it, as the final refinement is, it gets there in fewer
// iterations (a residual at half the loss scale, the noise here, curves 40 %
// less than IRLS assumes, and IRLS steps fall short by about that).
TEST(RangeObjectiveTest, SecondOrderCurvatureReachesTheSameMinimumSooner) {
  const TestProblem test =
      make_problem({.transponders = 8, .cycles = 300, .visible = 5, .noise_m = 0.05, .seed = 71});
  const Problem& problem = test.problem;
  const State start = perturbed(problem, test.truth, 0.03, /*keep_known=*/true, 72);
  const ActiveSet active = ActiveSet::from_state(problem, start, {}, /*fix_known=*/true);
  const RobustLoss loss{Loss::kCauchy, 0.1};
  const RangeObjective irls(problem, loss);
  const RangeObjective second_order(problem, loss, nullptr, LossCurvature::kSecondOrder);
  BlockSystem irls_system;
  BlockSystem second_order_system;
  irls.linearize(start, active, &irls_system);
  second_order.linearize(start, active, &second_order_system);
  for (int t = 0; t < problem.num_transponders(); ++t) {
    EXPECT_EQ(irls_system.gt[t], second_order_system.gt[t]) << "transponder " << t;
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    ASSERT_EQ(irls_system.gb[k], second_order_system.gb[k]) << "cycle " << k;
  }
  EXPECT_EQ(irls.cost(start, active), second_order.cost(start, active));
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  LmOptions options;
  options.function_tolerance = 1e-12;
  State by_irls = start;
  State by_second_order = start;
  const LmResult a = levenberg_marquardt(problem, active, irls, solver, options, &by_irls);
  const LmResult b =
      levenberg_marquardt(problem, active, second_order, solver, options, &by_second_order);
  ASSERT_EQ(a.termination, TerminationType::kConvergence) << a.message;
  ASSERT_EQ(b.termination, TerminationType::kConvergence) << b.message;
  EXPECT_NEAR(b.final_cost, a.final_cost, 1e-9 * a.final_cost);
  EXPECT_LT(max_error(problem, by_second_order, by_irls), 1e-5);
  EXPECT_LT(b.iterations, a.iterations);
  // From a screened start, as the final refinement's, the second-order model
  // holds from the first step, and its IRLS fallback is not taken.
  State screened = start;
  LmOptions screening = options;
  screening.function_tolerance = 1e-4;
  levenberg_marquardt(problem, active, irls, solver, screening, &screened);
  State irls_from_screened = screened;
  State with_fallback = screened;
  const LmResult d =
      levenberg_marquardt(problem, active, irls, solver, options, &irls_from_screened);
  const LmResult c =
      levenberg_marquardt(problem, active, second_order, solver, options, &with_fallback, &irls);
  ASSERT_EQ(c.termination, TerminationType::kConvergence) << c.message;
  EXPECT_EQ(c.fallback_iteration, 0);
  EXPECT_NEAR(c.final_cost, a.final_cost, 1e-9 * a.final_cost);
  EXPECT_LT(max_error(problem, with_fallback, by_irls), 1e-5);
  EXPECT_LT(c.iterations, d.iterations);
  std::printf(
      "[figures] LM iterations from 3 cm off: IRLS %d, second order %d; from the screened "
      "survey: IRLS %d, second order with its fallback %d\n",
      a.iterations, b.iterations, d.iterations, c.iterations);
}

// Far from the minimum most ranges sit in the loss's tail, where the
// second-order model overstates what a step gains; with IRLS as its fallback
// the run hands over at the first step that fails and ends at IRLS's
// minimum, in about IRLS's iterations. (The second-order run alone took 66
// before the cycles a step made worse were held back, 54 since, fewer than
// with the fallback: the fallback stays for the steps that holding back
// cycles does not mend.)
TEST(RangeObjectiveTest, SecondOrderHandsOverToItsIrlsFallbackFarFromTheMinimum) {
  const TestProblem test =
      make_problem({.transponders = 8, .cycles = 300, .visible = 5, .noise_m = 0.05, .seed = 71});
  const Problem& problem = test.problem;
  const State start = perturbed(problem, test.truth, 0.4, /*keep_known=*/true, 73);
  const ActiveSet active = ActiveSet::from_state(problem, start, {}, /*fix_known=*/true);
  const RobustLoss loss{Loss::kCauchy, 0.1};
  const RangeObjective irls(problem, loss);
  const RangeObjective second_order(problem, loss, nullptr, LossCurvature::kSecondOrder);
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  LmOptions options;
  options.function_tolerance = 1e-12;
  State by_irls = start;
  State alone = start;
  State with_fallback = start;
  const LmResult a = levenberg_marquardt(problem, active, irls, solver, options, &by_irls);
  const LmResult b = levenberg_marquardt(problem, active, second_order, solver, options, &alone);
  const LmResult c =
      levenberg_marquardt(problem, active, second_order, solver, options, &with_fallback, &irls);
  ASSERT_EQ(a.termination, TerminationType::kConvergence) << a.message;
  ASSERT_EQ(c.termination, TerminationType::kConvergence) << c.message;
  EXPECT_EQ(a.fallback_iteration, 0);
  EXPECT_EQ(b.fallback_iteration, 0);
  EXPECT_GT(c.fallback_iteration, 0);
  EXPECT_NEAR(c.final_cost, a.final_cost, 1e-9 * a.final_cost);
  EXPECT_LT(max_error(problem, with_fallback, by_irls), 1e-5);
  EXPECT_LE(c.iterations, a.iterations + 2);
  std::printf(
      "[figures] LM iterations from 40 cm off: IRLS %d, second order %d, second order with the "
      "IRLS fallback %d (handed over at %d)\n",
      a.iterations, b.iterations, c.iterations, c.fallback_iteration);
}

// A step that raises the cost is judged again, before the damping rises,
// with each cycle it made worse held back to a fraction of its step or to
// where it was: from 40 cm off, where the second-order model overstates many
// cycles' steps, the run reaches the same minimum in fewer iterations with the
// held-back steps than without them. (Held only where they were, with no
// fractions, the run ended in another minimum, 1 m away.)
TEST(RangeObjectiveTest, HoldingBackTheCyclesAStepMadeWorseSavesDampedSteps) {
  const TestProblem test =
      make_problem({.transponders = 8, .cycles = 300, .visible = 5, .noise_m = 0.05, .seed = 71});
  const Problem& problem = test.problem;
  const State start = perturbed(problem, test.truth, 0.4, /*keep_known=*/true, 73);
  const ActiveSet active = ActiveSet::from_state(problem, start, {}, /*fix_known=*/true);
  const RangeObjective second_order(problem, RobustLoss{Loss::kCauchy, 0.1}, nullptr,
                                    LossCurvature::kSecondOrder);
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  LmOptions options;
  options.function_tolerance = 1e-12;
  State held = start;
  const LmResult with = levenberg_marquardt(problem, active, second_order, solver, options, &held);
  options.hold_back_worse_cycles = false;
  State plain = start;
  const LmResult without =
      levenberg_marquardt(problem, active, second_order, solver, options, &plain);
  ASSERT_EQ(with.termination, TerminationType::kConvergence) << with.message;
  ASSERT_EQ(without.termination, TerminationType::kConvergence) << without.message;
  EXPECT_GT(with.held_back_steps, 0);
  EXPECT_EQ(without.held_back_steps, 0);
  EXPECT_NEAR(with.final_cost, without.final_cost, 1e-9 * without.final_cost);
  EXPECT_LT(max_error(problem, held, plain), 1e-5);
  EXPECT_LT(with.iterations, without.iterations);
  std::printf("[figures] LM iterations from 40 cm off: %d with %d held-back steps, %d without\n",
              with.iterations, with.held_back_steps, without.iterations);
}

// A cycle alone, the transponders held, is iterated to its own minimum:
// on noise-free ranges the true position, from 1 m off.
TEST(RangeObjectiveTest, SettlingACycleReachesItsOwnMinimumWithTheTranspondersHeld) {
  const TestProblem test =
      make_problem({.transponders = 6, .cycles = 40, .visible = 4, .seed = 51});
  const Problem& problem = test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, test.truth, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  for (int k : {0, 17, 39}) {
    Vec2 position = test.truth.position[k] + Vec2(0.8, -0.6);
    const double before = objective.cycle_cost(test.truth, active, k, position);
    const double gain = objective.settle_position(test.truth, active, k, &position);
    ASSERT_GT(gain, 0.0) << "cycle " << k;
    EXPECT_LT((position - test.truth.position[k]).norm(), 1e-6) << "cycle " << k;
    const double after = objective.cycle_cost(test.truth, active, k, position);
    EXPECT_LT(after, 1e-9 * before);
    EXPECT_DOUBLE_EQ(gain, before - after) << "the gain is the share's fall";
  }
  // With noise, from its minimum a cycle stays where it is.
  const TestProblem noisy =
      make_problem({.transponders = 6, .cycles = 40, .visible = 4, .noise_m = 0.03, .seed = 53});
  const ActiveSet noisy_active =
      ActiveSet::from_state(noisy.problem, noisy.truth, {}, /*fix_known=*/true);
  const RangeObjective noisy_objective(noisy.problem, RobustLoss{Loss::kCauchy, 0.1});
  Vec2 position = noisy.truth.position[5] + Vec2(-0.5, 0.4);
  ASSERT_GT(noisy_objective.settle_position(noisy.truth, noisy_active, 5, &position), 0.0);
  EXPECT_LT((position - noisy.truth.position[5]).norm(), 0.1);
  const Vec2 settled = position;
  noisy_objective.settle_position(noisy.truth, noisy_active, 5, &position);
  EXPECT_LT((position - settled).norm(), 1e-6);
  // The paper's F is not settled by cycles.
  const SeedObjective seed(problem, 1.0);
  Vec2 untouched = test.truth.position[0] + Vec2(0.8, -0.6);
  EXPECT_EQ(seed.settle_position(test.truth, active, 0, &untouched), 0.0);
}

// One cycle 4 m off at an otherwise converged survey: its own descent is
// nonlinear, and the whole-drive steps take it there a few metres at a
// time. Settled alone after the first step, the run reaches the same minimum
// in fewer iterations.
TEST(RangeObjectiveTest, SettlingTheOutlyingCyclesReachesTheSameMinimumInFewerIterations) {
  const TestProblem test =
      make_problem({.transponders = 8, .cycles = 300, .visible = 5, .noise_m = 0.03, .seed = 71});
  const Problem& problem = test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, test.truth, {}, /*fix_known=*/true);
  const RangeObjective second_order(problem, RobustLoss{Loss::kCauchy, 0.1}, nullptr,
                                    LossCurvature::kSecondOrder);
  const RangeObjective irls(problem, RobustLoss{Loss::kCauchy, 0.1});
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  LmOptions options;
  options.function_tolerance = 1e-12;
  // The truth is near the minimum; from there the survey converges first.
  State start = test.truth;
  levenberg_marquardt(problem, active, second_order, solver, options, &start, &irls);
  for (int k : {40, 41, 200}) {
    start.position[k] += Vec2(3.0, -2.6);
  }
  options.settle_outlying_cycles = true;
  State settled = start;
  const LmResult with =
      levenberg_marquardt(problem, active, second_order, solver, options, &settled, &irls);
  options.settle_outlying_cycles = false;
  State plain = start;
  const LmResult without =
      levenberg_marquardt(problem, active, second_order, solver, options, &plain, &irls);
  ASSERT_EQ(with.termination, TerminationType::kConvergence) << with.message;
  ASSERT_EQ(without.termination, TerminationType::kConvergence) << without.message;
  EXPECT_NEAR(with.final_cost, without.final_cost, 1e-9 * without.final_cost);
  EXPECT_LT(max_error(problem, settled, plain), 1e-5);
  EXPECT_LT(with.iterations, without.iterations);
  std::printf("[figures] LM iterations with three cycles 4 m off: %d settling them, %d without\n",
              with.iterations, without.iterations);
}

TEST(RangeObjectiveTest, LevenbergMarquardtConvergesToTruthOnNoiseFreeProblem) {
  const TestProblem test =
      make_problem({.transponders = 6, .cycles = 40, .visible = 4, .seed = 51});
  const Problem& problem = test.problem;
  State state = perturbed(problem, test.truth, 0.5, /*keep_known=*/true, 52);
  ASSERT_GT(max_error(problem, state, test.truth), 0.5);
  const ActiveSet active = ActiveSet::from_state(problem, state, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  const LmResult result =
      levenberg_marquardt(problem, active, objective, solver, LmOptions{}, &state);
  EXPECT_EQ(result.termination, TerminationType::kConvergence) << result.message;
  EXPECT_LT(result.final_cost, 1e-12 * result.initial_cost);
  EXPECT_LT(max_error(problem, state, test.truth), 1e-6);
  // The known coordinates were held exactly.
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem.fixed[t][c]) {
        EXPECT_EQ(state.transponder[t](c), problem.known[t](c));
      }
    }
  }
}

// With noise the cost stops decreasing at its own rounding. Asked for no
// tolerance at all, the refinement must still end converged there, not run
// on until the damping is exhausted (a failure) or the iterations run out.
TEST(RangeObjectiveTest, LevenbergMarquardtEndsConvergedAtTheCostsRounding) {
  const TestProblem test =
      make_problem({.transponders = 6, .cycles = 40, .visible = 4, .noise_m = 0.03, .seed = 57});
  const Problem& problem = test.problem;
  State state = perturbed(problem, test.truth, 0.5, /*keep_known=*/true, 58);
  const ActiveSet active = ActiveSet::from_state(problem, state, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  LmOptions options;
  options.function_tolerance = 0.0;
  options.parameter_tolerance = 0.0;
  options.gradient_tolerance = 0.0;
  options.max_iterations = 500;
  const LmResult result = levenberg_marquardt(problem, active, objective, solver, options, &state);
  EXPECT_EQ(result.termination, TerminationType::kConvergence) << result.message;
  EXPECT_EQ(result.message, "function tolerance reached");
  EXPECT_LT(result.iterations, 100);
  // Where it stopped is the minimum: the default tolerances from there gain nothing.
  State again = state;
  const LmResult polish =
      levenberg_marquardt(problem, active, objective, solver, LmOptions{}, &again);
  EXPECT_LE(result.final_cost - polish.final_cost, 1e-12 * result.final_cost);
  EXPECT_LT(max_error(problem, again, state), 1e-6);
}

// On a long drive the linearisation and the cost are split over the Schur
// solver's threads: per-thread transponder blocks and cost, summed after. The
// result must be the serial one (to rounding), with some cycles inactive and
// some ranges unused, a prior in the sum, and the pool reused.
TEST(RangeObjectiveTest, ThreadedLinearisationAndCostMatchSerial) {
  TestProblem test =
      make_problem({.transponders = 7, .cycles = 300, .visible = 4, .noise_m = 0.02, .seed = 61});
  Problem& problem = test.problem;
  problem.fixed[3][1] = true;  // a prior on y of transponder 4
  problem.prior_weight[3][1] = 1.0 / 0.05;
  problem.known[3](1) = test.truth.transponder[3].y() + 0.03;
  State state = perturbed(problem, test.truth, 0.2, /*keep_known=*/true, 62);
  for (int k = 0; k < problem.num_cycles(); k += 7) {
    state.position_active[k] = 0;
  }
  std::vector<char> allowed(problem.num_obs(), 1);
  for (int o = 0; o < problem.num_obs(); o += 5) {
    allowed[o] = 0;
  }
  const ActiveSet active = ActiveSet::from_state(problem, state, allowed, /*fix_known=*/true);
  const RobustLoss loss{Loss::kCauchy, 0.05};
  const RangeObjective serial(problem, loss);
  BlockSystem expected;
  serial.linearize(state, active, &expected);
  const double expected_cost = serial.cost(state, active);
  for (int threads : {2, 3}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    WorkerPool pool(threads);
    const RangeObjective split(problem, loss, &pool);
    for (int repeat = 0; repeat < 2; ++repeat) {
      BlockSystem system;
      split.linearize(state, active, &system);
      EXPECT_NEAR(split.cost(state, active), expected_cost, 1e-13 * expected_cost);
      for (int t = 0; t < problem.num_transponders(); ++t) {
        EXPECT_LT((system.tt[t] - expected.tt[t]).norm(), 1e-12 * expected.tt[t].norm()) << t;
        EXPECT_LT((system.gt[t] - expected.gt[t]).norm(), 1e-12 * (1.0 + expected.gt[t].norm()))
            << t;
      }
      for (int k = 0; k < problem.num_cycles(); ++k) {
        if (active.position_active[k] == 0) {
          continue;
        }
        EXPECT_EQ(system.bb[k], expected.bb[k]) << k;
        EXPECT_EQ(system.gb[k], expected.gb[k]) << k;
        for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
          if (active.obs_used[o] != 0) {
            EXPECT_EQ(system.tb[o], expected.tb[o]) << o;
          }
        }
      }
    }
  }
}

TEST(SeedObjectiveTest, LevenbergMarquardtConvergesToTruthOnNoiseFreeProblem) {
  // Under the seed objective the known coordinates are free and only the quartic penalty ties
  // the frame (two translations and a rotation, along which every range term is constant) to
  // them. Its curvature 12 gamma delta^2 vanishes at its minimum, so the Hessian is singular
  // there in those three directions and Newton's step on gamma delta^4 only takes delta to
  // 2/3 delta: convergence in the frame directions is linear, not quadratic. Hence the looser
  // 1e-3 m, and the gradient test relative to the start.
  const TestProblem test =
      make_problem({.transponders = 6, .cycles = 40, .visible = 4, .seed = 53});
  const Problem& problem = test.problem;
  State state = perturbed(problem, test.truth, 0.3, /*keep_known=*/false, 54);
  const ActiveSet active = ActiveSet::from_state(problem, state, {}, /*fix_known=*/false);
  const SeedObjective objective(problem, 1e3);
  BlockSystem system;
  objective.linearize(state, active, &system);
  const double initial_gradient = max_abs_gradient(system, active);
  ASSERT_GT(initial_gradient, 1.0);
  SchurSolver solver(problem, active, LinearSolverType::kDense, 600, 1);
  const LmResult result =
      levenberg_marquardt(problem, active, objective, solver, LmOptions{}, &state);
  EXPECT_EQ(result.termination, TerminationType::kConvergence) << result.message;
  EXPECT_LT(max_error(problem, state, test.truth), 1e-3);
  objective.linearize(state, active, &system);
  EXPECT_LT(max_abs_gradient(system, active), 1e-6 * initial_gradient);
}

// ---------------------------------------------------------------------------------------------
// error_radius

constexpr double kChi2Radius95 = 2.4477468306808161;  // sqrt(-2 ln 0.05)
constexpr double kNormal975 = 1.9599639845400540;     // the two-sided 95 % point of N(0, 1)

Mat2 rotated(const Mat2& covariance, double angle) {
  Mat2 r;
  r << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  return r * covariance * r.transpose();
}

// P(|e| <= r) for e ~ N(0, diag(l1, l2)), l1 > 0, computed independently of uncertainty.cc: the
// integral over x of phi(x) P(|y| <= sqrt((r^2 - l1 x^2) / l2)), with x = r / sqrt(l1) sin(theta)
// so that the integrand is smooth, by Simpson's rule.
double coverage_reference(double l1, double l2, double r) {
  constexpr int kIntervals = 4000;
  const double a = r / std::sqrt(l1);
  auto integrand = [&](double theta) {
    const double x = a * std::sin(theta);
    const double phi = std::exp(-0.5 * x * x) / std::sqrt(2.0 * kPi);
    return phi * std::erf(r * std::cos(theta) / std::sqrt(2.0 * l2)) * a * std::cos(theta);
  };
  const double h = kPi / kIntervals;
  double sum = integrand(-0.5 * kPi) + integrand(0.5 * kPi);
  for (int i = 1; i < kIntervals; ++i) {
    sum += (i % 2 == 1 ? 4.0 : 2.0) * integrand(-0.5 * kPi + i * h);
  }
  return sum * h / 3.0;
}

TEST(ErrorRadiusTest, IsotropicIsTheRayleighQuantile) {
  for (double sigma : {0.01, 0.7, 30.0}) {
    const Mat2 covariance = sigma * sigma * Mat2::Identity();
    EXPECT_NEAR(error_radius(covariance, 0.95), kChi2Radius95 * sigma, 1e-6 * kChi2Radius95 * sigma)
        << "sigma " << sigma;
    for (double p : {0.3, 0.5, 0.99}) {
      const double expected = sigma * std::sqrt(-2.0 * std::log(1.0 - p));
      EXPECT_NEAR(error_radius(covariance, p), expected, 1e-6 * expected) << "p " << p;
    }
  }
}

TEST(ErrorRadiusTest, DegenerateIsTheOneDimensionalQuantile) {
  EXPECT_NEAR(error_radius(Mat2(Eigen::Vector2d(1.0, 0.0).asDiagonal()), 0.95), kNormal975,
              1e-4 * kNormal975);
  EXPECT_NEAR(error_radius(Mat2(Eigen::Vector2d(0.0, 4.0).asDiagonal()), 0.95), 2.0 * kNormal975,
              1e-4 * 2.0 * kNormal975);
  EXPECT_EQ(error_radius(Mat2::Zero(), 0.95), 0.0);
}

TEST(ErrorRadiusTest, AnisotropicMatchesIndependentCoverage) {
  for (const auto& [l1, l2] : {std::array<double, 2>{4.0, 1.0}, std::array<double, 2>{1.0, 0.01},
                               std::array<double, 2>{0.3, 0.2}}) {
    const double r = error_radius(Mat2(Eigen::Vector2d(l1, l2).asDiagonal()), 0.95);
    EXPECT_NEAR(coverage_reference(l1, l2, r), 0.95, 1e-6) << l1 << ", " << l2;
    // Between the radii of the two one-dimensional extremes.
    EXPECT_GT(r, kNormal975 * std::sqrt(std::max(l1, l2)));
    EXPECT_LT(r, kChi2Radius95 * std::sqrt(std::max(l1, l2)));
  }
}

TEST(ErrorRadiusTest, RotationInvariant) {
  const Mat2 covariance = Mat2(Eigen::Vector2d(0.09, 0.01).asDiagonal());
  const double expected = error_radius(covariance, 0.95);
  for (double angle : {0.3, 1.0, 0.5 * kPi, 2.5, -0.7}) {
    const Mat2 c = rotated(covariance, angle);
    EXPECT_NEAR(error_radius(c, 0.95), expected, 1e-9 * expected) << "angle " << angle;
  }
}

TEST(ErrorRadiusTest, MonotoneInProbability) {
  const Mat2 covariance = rotated(Mat2(Eigen::Vector2d(0.04, 0.0025).asDiagonal()), 0.4);
  double previous = 0.0;
  for (double p = 0.05; p < 0.999; p += 0.05) {
    const double r = error_radius(covariance, p);
    EXPECT_GT(r, previous) << "p " << p;
    previous = r;
  }
}

TEST(ErrorRadiusTest, ScalesWithSigma) {
  const Mat2 covariance = rotated(Mat2(Eigen::Vector2d(0.04, 0.0025).asDiagonal()), 1.1);
  const double r = error_radius(covariance, 0.95);
  EXPECT_NEAR(error_radius(9.0 * covariance, 0.95), 3.0 * r, 1e-8 * r);
}

// ---------------------------------------------------------------------------------------------
// Multilateration

std::vector<Anchor> anchors_for(const Vec2& point, const std::vector<Vec2>& points,
                                const std::vector<double>& dz) {
  std::vector<Anchor> anchors;
  for (std::size_t j = 0; j < points.size(); ++j) {
    const double h = dz[j % dz.size()];
    anchors.push_back({points[j], std::sqrt((point - points[j]).squaredNorm() + h * h), h});
  }
  return anchors;
}

// A cycle ranging a row of transponders from nearly in line with it is not
// fixed across the row; one whose lines of sight cross is. Only the allowed
// ranges to located transponders count.
TEST(MultilaterationTest, LinesOfSightCrossOnlyWhereTheyFixTheCycle) {
  Problem problem;
  problem.transponder_ids = {1, 2, 3, 4};
  problem.height_difference = {0.5, 0.5, 0.5, 0.5};
  problem.fixed.assign(4, {false, false});
  problem.known.assign(4, Vec2::Zero());
  problem.prior_weight.assign(4, {0.0, 0.0});
  problem.cycle_ids = {0};
  problem.cycle_time = {0.0};
  problem.cycle_begin = {0, 4};
  for (int t = 0; t < 4; ++t) {
    problem.obs.push_back(Observation{t, 10.0, t});
    problem.obs_cycle.push_back(0);
  }
  problem.multipath.assign(4, 0);
  State state;
  state.resize(problem);
  state.position[0] = Vec2(0.0, 0.0);
  // A row along x, 0.1 m off the cycle's line, and one transponder across.
  state.transponder = {Vec2(20.0, 0.1), Vec2(40.0, 0.1), Vec2(60.0, 0.1), Vec2(0.0, 30.0)};
  state.transponder_active = {1, 1, 1, 1};
  const std::vector<char> row_only = {1, 1, 1, 0};
  EXPECT_FALSE(lines_of_sight_cross(problem, row_only, state, 0));
  const std::vector<char> all = {1, 1, 1, 1};
  EXPECT_TRUE(lines_of_sight_cross(problem, all, state, 0));
  state.transponder_active[3] = 0;
  EXPECT_FALSE(lines_of_sight_cross(problem, all, state, 0)) << "an unlocated transponder";
  // The row seen from 10 m beside it: the lines of sight fan out.
  state.transponder_active[3] = 1;
  state.position[0] = Vec2(40.0, -10.0);
  EXPECT_TRUE(lines_of_sight_cross(problem, row_only, state, 0));
  // Three lines of sight fanned by +-a: the weaker eigenvalue is about
  // 2 sin^2 a. At 3e-3 the cycle is not fixed (the container terminal's
  // cycle 542679 slid along such a valley, between 7e-5 and 4e-3); at 8e-3 it is.
  state.position[0] = Vec2::Zero();
  for (double eigenvalue : {3e-3, 8e-3}) {
    const double a = std::asin(std::sqrt(0.5 * eigenvalue));
    for (int t = 0; t < 3; ++t) {
      const double angle = (t - 1) * a;
      state.transponder[t] = 30.0 * Vec2(std::cos(angle), std::sin(angle));
    }
    EXPECT_EQ(lines_of_sight_cross(problem, row_only, state, 0), eigenvalue > 5e-3)
        << "weaker eigenvalue " << eigenvalue;
  }
}

TEST(MultilaterationTest, LinearFixIsExactForNoiseFreeAnchors) {
  const Vec2 truth(12.3, -4.5);
  const std::vector<Anchor> anchors = anchors_for(
      truth, {{0, 0}, {30, 2}, {25, -20}, {-5, -15}, {10, 10}}, {1.5, -2.0, 0.7, 1.1, 2.4});
  const LinearFix fix = linear_multilateration(anchors);
  ASSERT_EQ(fix.count, 1);
  EXPECT_LT((fix.candidates[0] - truth).norm(), 1e-9);
}

TEST(MultilaterationTest, CollinearAnchorsGiveMirrorCandidates) {
  // Anchors on y = 2 + 0.5 x: the ranges cannot tell the two sides of the line apart.
  const Vec2 truth(8.0, 14.0);
  std::vector<Vec2> points;
  for (double x : {-10.0, 0.0, 7.0, 20.0, 35.0}) {
    points.push_back({x, 2.0 + 0.5 * x});
  }
  const std::vector<Anchor> anchors = anchors_for(truth, points, {1.5, 1.5, 1.6, 1.4});
  const Line line = principal_line(anchors);
  EXPECT_LT(line.across_spread, 1e-9);
  const Vec2 image = mirror(line, truth);
  ASSERT_GT((image - truth).norm(), 1.0);
  EXPECT_LT(std::abs((image - truth).dot(line.direction)), 1e-9);  // across the line
  const LinearFix fix = linear_multilateration(anchors);
  ASSERT_EQ(fix.count, 2);
  const bool first_is_truth =
      (fix.candidates[0] - truth).norm() < (fix.candidates[1] - truth).norm();
  const Vec2& found = fix.candidates[first_is_truth ? 0 : 1];
  const Vec2& other = fix.candidates[first_is_truth ? 1 : 0];
  EXPECT_LT((found - truth).norm(), 1e-8);
  EXPECT_LT((other - image).norm(), 1e-8);
}

TEST(MultilaterationTest, FitPointConvergesFromNearbyStart) {
  const Vec2 truth(12.3, -4.5);
  const std::vector<Anchor> anchors = anchors_for(
      truth, {{0, 0}, {30, 2}, {25, -20}, {-5, -15}, {10, 10}}, {1.5, -2.0, 0.7, 1.1, 2.4});
  const PointFit fit = fit_point(anchors, truth + Vec2(0.8, -0.6), RobustLoss{Loss::kCauchy, 0.1});
  EXPECT_TRUE(fit.converged);
  EXPECT_LT((fit.point - truth).norm(), 1e-8);
  EXPECT_LT(fit.cost, 1e-16);
  EXPECT_LT(fit.median_abs_residual, 1e-8);
  // The information of five well-spread lines of sight: positive definite.
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Mat2>(fit.information).eigenvalues().minCoeff(), 0.5);
}

TEST(MultilaterationTest, LocatePointRejectsGrossOutlier) {
  const Vec2 truth(3.0, 7.0);
  std::vector<Vec2> points;
  for (int j = 0; j < 8; ++j) {
    const double angle = 2.0 * kPi * j / 8.0 + 0.2 * j * j;
    points.push_back(truth + (15.0 + 3.0 * j) * Vec2(std::cos(angle), std::sin(angle)));
  }
  std::vector<Anchor> anchors = anchors_for(truth, points, {1.2, -0.8, 2.0});
  constexpr int kOutlier = 5;
  constexpr double kGross = 30.0;
  anchors[kOutlier].range_m += kGross;
  const RobustLoss loss{Loss::kCauchy, 0.1};
  const LocatedPoint located = locate_point(anchors, loss);
  ASSERT_TRUE(located.ok);
  // The outlier keeps its whole error: it was not fitted.
  const Vec2 d = located.best.point - anchors[kOutlier].point;
  EXPECT_NEAR(std::sqrt(d.squaredNorm() + anchors[kOutlier].dz * anchors[kOutlier].dz) -
                  anchors[kOutlier].range_m,
              -kGross, 1e-3);
  // locate_point picks its start from the agreeing anchors but fits all eight with the robust
  // loss, and the Cauchy influence of a 30 m residual, e / (1 + e^2 / c^2) ~ c^2 / e = 3.3e-4,
  // is small but not zero. So the result is the robust minimum next to the truth (found from
  // the truth itself), and its distance from the truth is bounded by that influence over the
  // smallest curvature of the seven good lines of sight, about 1e-4 m here: not 1e-6 m.
  const PointFit from_truth = fit_point(anchors, truth, loss);
  ASSERT_TRUE(from_truth.converged);
  EXPECT_LT((located.best.point - from_truth.point).norm(), 1e-8);
  const double influence = kGross / (1.0 + kGross * kGross / (loss.scale * loss.scale));
  const double weakest =
      Eigen::SelfAdjointEigenSolver<Mat2>(located.best.information).eigenvalues().minCoeff();
  ASSERT_GT(weakest, 1.0);
  EXPECT_LT((located.best.point - truth).norm(), 1.01 * influence / weakest);
  // Without the outlier the same call is exact.
  std::vector<Anchor> clean = anchors;
  clean[kOutlier].range_m -= kGross;
  const LocatedPoint exact = locate_point(clean, loss);
  ASSERT_TRUE(exact.ok);
  EXPECT_LT((exact.best.point - truth).norm(), 1e-6);
}

}  // namespace
}  // namespace lprcal::internal
