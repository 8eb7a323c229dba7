// The Schur-complement solver and the two reduced-system solvers. The reference for every step
// is the full (transponders + positions) normal system assembled from the same BlockSystem and
// solved without any elimination: a slip in the elimination, in the damping or in the handling
// of fixed and inactive unknowns shows up as a different step.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "block_system.h"
#include "lprcal/drive.h"
#include "lprcal/simulate.h"
#include "lprcal/site.h"
#include "lprcal/solve.h"
#include "objectives.h"
#include "problem.h"
#include "support/small_problem.h"

namespace lprcal::internal {
namespace {

using namespace test_problems;  // NOLINT: the shared small problems

// Columns of the full system: the free transponder coordinates, then the coordinates of the
// active positions; -1 for everything not estimated.
struct FullLayout {
  std::vector<std::array<int, 2>> transponder;
  std::vector<std::array<int, 2>> position;
  int size = 0;
};

FullLayout layout_of(const Problem& problem, const ActiveSet& active) {
  FullLayout layout;
  layout.transponder.assign(problem.num_transponders(), {-1, -1});
  layout.position.assign(problem.num_cycles(), {-1, -1});
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (active.transponder_free[2 * t + c] != 0) {
        layout.transponder[t][c] = layout.size++;
      }
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] != 0) {
      layout.position[k] = {layout.size, layout.size + 1};
      layout.size += 2;
    }
  }
  return layout;
}

// block_system.cc's damping scale, restated: |H_ii| clamped to [1e-6, 1e32].
double damping_scale(double diagonal) {
  return std::clamp(std::abs(diagonal), 1e-6, 1e32);
}

// H + lambda D over the estimated unknowns, assembled entry by entry from the blocks.
Eigen::SparseMatrix<double> full_matrix(const Problem& problem, const ActiveSet& active,
                                        const BlockSystem& system, const FullLayout& layout,
                                        double lambda) {
  std::vector<Eigen::Triplet<double>> entries;
  auto add_block = [&](const std::array<int, 2>& rows, const std::array<int, 2>& cols,
                       const Mat2& block, bool diagonal) {
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < 2; ++c) {
        if (rows[r] < 0 || cols[c] < 0) {
          continue;
        }
        double value = block(r, c);
        if (diagonal && r == c) {
          value += lambda * damping_scale(block(r, c));
        }
        entries.emplace_back(rows[r], cols[c], value);
      }
    }
  };
  for (int t = 0; t < problem.num_transponders(); ++t) {
    add_block(layout.transponder[t], layout.transponder[t], system.tt[t], true);
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      continue;
    }
    add_block(layout.position[k], layout.position[k], system.bb[k], true);
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] == 0) {
        continue;
      }
      const int t = problem.obs[o].transponder;
      add_block(layout.transponder[t], layout.position[k], system.tb[o], false);
      add_block(layout.position[k], layout.transponder[t], system.tb[o].transpose(), false);
    }
  }
  Eigen::SparseMatrix<double> matrix(layout.size, layout.size);
  matrix.setFromTriplets(entries.begin(), entries.end());  // sums repeated entries
  return matrix;
}

Eigen::VectorXd full_gradient(const Problem& problem, const BlockSystem& system,
                              const FullLayout& layout) {
  Eigen::VectorXd g = Eigen::VectorXd::Zero(layout.size);
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder[t][c] >= 0) {
        g(layout.transponder[t][c]) = system.gt[t](c);
      }
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int c = 0; c < 2; ++c) {
      if (layout.position[k][c] >= 0) {
        g(layout.position[k][c]) = system.gb[k](c);
      }
    }
  }
  return g;
}

// Every transponder and position coordinate in one vector, zero where not estimated.
Eigen::VectorXd expand(const Problem& problem, const FullLayout& layout, const Eigen::VectorXd& x) {
  const int p = problem.num_transponders();
  Eigen::VectorXd out = Eigen::VectorXd::Zero(2 * p + 2 * problem.num_cycles());
  for (int t = 0; t < p; ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder[t][c] >= 0) {
        out(2 * t + c) = x(layout.transponder[t][c]);
      }
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int c = 0; c < 2; ++c) {
      if (layout.position[k][c] >= 0) {
        out(2 * p + 2 * k + c) = x(layout.position[k][c]);
      }
    }
  }
  return out;
}

Eigen::VectorXd concatenate(const std::vector<Vec2>& dT, const std::vector<Vec2>& dB) {
  Eigen::VectorXd out(2 * (dT.size() + dB.size()));
  for (std::size_t t = 0; t < dT.size(); ++t) {
    out.segment<2>(2 * t) = dT[t];
  }
  for (std::size_t k = 0; k < dB.size(); ++k) {
    out.segment<2>(2 * (dT.size() + k)) = dB[k];
  }
  return out;
}

double smallest_eigenvalue(const Eigen::SparseMatrix<double>& matrix) {
  const Eigen::MatrixXd dense(matrix);
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(dense).eigenvalues().minCoeff();
}

// The reference step: the full system solved by sparse LDL^T without eliminating anything.
Eigen::VectorXd reference_step(const Problem& problem, const ActiveSet& active,
                               const BlockSystem& system, double lambda) {
  const FullLayout layout = layout_of(problem, active);
  const Eigen::SparseMatrix<double> matrix = full_matrix(problem, active, system, layout, lambda);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(matrix);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  const Eigen::VectorXd x = ldlt.solve(-full_gradient(problem, system, layout));
  return expand(problem, layout, x);
}

// The solver's step [dT; dB] at damping lambda; empty (and a failure) where it refuses.
Eigen::VectorXd step_of(SchurSolver* solver, const BlockSystem& system, double lambda) {
  std::vector<Vec2> dT;
  std::vector<Vec2> dB;
  if (!solver->solve(system, lambda, &dT, &dB)) {
    ADD_FAILURE() << solver->linear_solver_name() << " refused the system at lambda " << lambda;
    return {};
  }
  return concatenate(dT, dB);
}

double relative_error(const Eigen::VectorXd& value, const Eigen::VectorXd& reference) {
  return (value - reference).norm() / reference.norm();
}

const char* name_of(LinearSolverType type) {
  return type == LinearSolverType::kDense ? "dense" : "cholmod";
}

// The unknowns the solve must leave alone get exactly zero.
void expect_zero_where_not_estimated(const Problem& problem, const ActiveSet& active,
                                     const std::vector<Vec2>& dT, const std::vector<Vec2>& dB) {
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (active.transponder_free[2 * t + c] == 0) {
        EXPECT_EQ(dT[t](c), 0.0) << "transponder " << t << " coordinate " << c;
      }
    }
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      EXPECT_EQ(dB[k], Vec2::Zero()) << "position " << k;
    }
  }
}

// Seven transponders of which the last takes no part, two positions inactive, three single
// ranges not allowed: every way an unknown or an observation can drop out of a solve. Some
// cycles range one transponder twice, which puts two observations into one diagonal block.
struct PartialSystem {
  TestProblem test;
  State state;
  std::vector<char> allowed;
};

PartialSystem make_partial(double perturbation, bool keep_known, std::uint64_t seed) {
  PartialSystem s;
  s.test = make_problem(
      {.transponders = 7, .cycles = 40, .visible = 4, .seed = seed, .duplicate_every = 6});
  const Problem& problem = s.test.problem;
  s.state = perturbed(problem, s.test.truth, perturbation, keep_known, seed + 100);
  s.state.transponder_active[6] = 0;
  s.state.position_active[3] = 0;
  s.state.position_active[17] = 0;
  s.allowed.assign(problem.num_obs(), 1);
  for (int k : {5, 22, 31}) {
    s.allowed[problem.cycle_begin[k]] = 0;
  }
  return s;
}

TEST(SchurSolverTest, RangeObjectiveStepMatchesFullSparseSolve) {
  const PartialSystem s = make_partial(0.3, /*keep_known=*/true, 11);
  const Problem& problem = s.test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  const FullLayout layout = layout_of(problem, active);
  // 8 free transponder coordinates (6 active transponders, 4 coordinates known) and 38
  // active positions: the set-up itself must be what the test claims.
  ASSERT_EQ(layout.size, 8 + 2 * 38);
  // Gauss-Newton with fixed known coordinates: H is positive definite, so lambda = 0 is a
  // proper test of the undamped path.
  ASSERT_GT(smallest_eigenvalue(full_matrix(problem, active, system, layout, 0.0)), 1e-6);
  for (LinearSolverType type : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    SchurSolver solver(problem, active, type, 600, 1);
    ASSERT_STREQ(solver.linear_solver_name(), name_of(type));
    for (double lambda : {0.0, 1e-3}) {
      SCOPED_TRACE(std::string(name_of(type)) + ", lambda " + std::to_string(lambda));
      std::vector<Vec2> dT;
      std::vector<Vec2> dB;
      ASSERT_TRUE(solver.solve(system, lambda, &dT, &dB));
      const Eigen::VectorXd reference = reference_step(problem, active, system, lambda);
      EXPECT_LT(relative_error(concatenate(dT, dB), reference), 1e-9);
      expect_zero_where_not_estimated(problem, active, dT, dB);
    }
  }
}

// The known-coordinate check frees one known coordinate at a time in one
// active set and tells the solver. Each step must be the full system's
// reference and a freshly made solver's, for the dense reduced solver (made
// for its free set), CHOLMOD (kept) and the automatic choice crossing its
// dense limit both ways.
TEST(SchurSolverTest, AFreedCoordinateIsSolvedAsByAFreshSolver) {
  const PartialSystem s = make_partial(0.3, /*keep_known=*/true, 11);
  const Problem& problem = s.test.problem;
  ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  const int free_coordinates = static_cast<int>(
      std::count(active.transponder_free.begin(), active.transponder_free.end(), 1));
  ASSERT_EQ(active.transponder_free[0], 0);  // transponder 1's x is known
  struct Case {
    LinearSolverType type;
    const char* held;   // the solver's name with the coordinate held
    const char* freed;  // and freed
  };
  for (const Case& c : {Case{LinearSolverType::kDense, "dense", "dense"},
                        Case{LinearSolverType::kCholmod, "cholmod", "cholmod"},
                        Case{LinearSolverType::kAutomatic, "dense", "cholmod"}}) {
    SCOPED_TRACE(c.freed);
    active.transponder_free[0] = 0;
    // The automatic choice is dense up to the free coordinates held, CHOLMOD beyond.
    SchurSolver reused(problem, active, c.type, free_coordinates, 1);
    for (const int free : {1, 0, 1}) {
      active.transponder_free[0] = static_cast<char>(free);
      reused.free_coordinates_changed();
      EXPECT_STREQ(reused.linear_solver_name(), free != 0 ? c.freed : c.held);
      SchurSolver fresh(problem, active, c.type, free_coordinates, 1);
      std::vector<Vec2> dT;
      std::vector<Vec2> dB;
      std::vector<Vec2> fresh_dT;
      std::vector<Vec2> fresh_dB;
      ASSERT_TRUE(reused.solve(system, 1e-3, &dT, &dB));
      ASSERT_TRUE(fresh.solve(system, 1e-3, &fresh_dT, &fresh_dB));
      const Eigen::VectorXd step = concatenate(dT, dB);
      EXPECT_LT(relative_error(step, reference_step(problem, active, system, 1e-3)), 1e-9);
      EXPECT_LT(relative_error(step, concatenate(fresh_dT, fresh_dB)), 1e-14);
      EXPECT_EQ(dT[0](0) != 0.0, free != 0);
      expect_zero_where_not_estimated(problem, active, dT, dB);
    }
  }
}

// Every held known coordinate freed alone, by the bordered system on one
// factorisation of the held one: the same step as a solver made with that
// coordinate free, and as the dense reference, dense and CHOLMOD.
TEST(SchurSolverTest, EachHeldCoordinateFreedAloneIsSolvedAsByASolverWithItFree) {
  const PartialSystem s = make_partial(0.3, /*keep_known=*/true, 11);
  const Problem& problem = s.test.problem;
  const ActiveSet held = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  BlockSystem system;
  objective.linearize(s.state, held, &system);
  std::vector<int> coordinates;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (s.state.transponder_active[t] != 0 && held.transponder_free[2 * t + c] == 0) {
        coordinates.push_back(2 * t + c);
      }
    }
  }
  ASSERT_GE(coordinates.size(), 3u) << "the frame's known coordinates";
  for (const LinearSolverType type : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    SCOPED_TRACE(type == LinearSolverType::kDense ? "dense" : "cholmod");
    SchurSolver bordered(problem, held, type, 600, 1);
    std::vector<std::vector<Vec2>> dT;
    std::vector<std::vector<Vec2>> dB;
    ASSERT_TRUE(bordered.steps_freeing_each(system, 1e-3, coordinates, &dT, &dB));
    // A coordinate the solver does not hold has no row of its own to border with.
    int free_coordinate = 0;
    while (held.transponder_free[free_coordinate] == 0) {
      ++free_coordinate;
    }
    std::vector<std::vector<Vec2>> refused_dT;
    std::vector<std::vector<Vec2>> refused_dB;
    EXPECT_FALSE(
        bordered.steps_freeing_each(system, 1e-3, {free_coordinate}, &refused_dT, &refused_dB));
    ASSERT_EQ(dT.size(), coordinates.size());
    ASSERT_EQ(dB.size(), coordinates.size());
    for (std::size_t q = 0; q < coordinates.size(); ++q) {
      SCOPED_TRACE("coordinate " + std::to_string(coordinates[q]));
      ActiveSet freed = held;
      freed.transponder_free[coordinates[q]] = 1;
      SchurSolver fresh(problem, freed, type, 600, 1);
      std::vector<Vec2> fresh_dT;
      std::vector<Vec2> fresh_dB;
      ASSERT_TRUE(fresh.solve(system, 1e-3, &fresh_dT, &fresh_dB));
      const Eigen::VectorXd step = concatenate(dT[q], dB[q]);
      EXPECT_LT(relative_error(step, concatenate(fresh_dT, fresh_dB)), 1e-9);
      EXPECT_LT(relative_error(step, reference_step(problem, freed, system, 1e-3)), 1e-9);
      EXPECT_NE(dT[q][coordinates[q] / 2](coordinates[q] % 2), 0.0);
      expect_zero_where_not_estimated(problem, freed, dT[q], dB[q]);
    }
  }
}

TEST(SchurSolverTest, DampingChangesTheStep) {
  // Guards the comparison above: if lambda were ignored, the two steps would be equal and the
  // damped reference could not tell.
  const PartialSystem s = make_partial(0.3, /*keep_known=*/true, 11);
  const Problem& problem = s.test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.1});
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  EXPECT_GT(relative_error(reference_step(problem, active, system, 1e-3),
                           reference_step(problem, active, system, 0.0)),
            1e-6);
}

TEST(SchurSolverTest, SeedObjectiveStepMatchesFullSparseSolveOrBothFail) {
  // The exact Hessian of the seed objective is indefinite away from the minimum. Where the
  // damped full matrix is positive definite, both solvers must reproduce the reference step;
  // where it is not, a Cholesky-based step is meaningless and both must say so. At this state
  // the small lambdas leave some position blocks indefinite (caught by SchurSolver itself);
  // the case of definite position blocks and an indefinite reduced matrix is the next test's.
  const PartialSystem s = make_partial(1.0, /*keep_known=*/false, 13);
  const Problem& problem = s.test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/false);
  const SeedObjective objective(problem, 1e3);
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  const FullLayout layout = layout_of(problem, active);
  int definite = 0;
  int indefinite = 0;
  for (double lambda : {0.0, 1e-3, 1e-2, 0.1, 1.0, 10.0}) {
    const double lowest = smallest_eigenvalue(full_matrix(problem, active, system, layout, lambda));
    // Skip lambdas too near the boundary for either verdict to be required.
    if (std::abs(lowest) < 1e-6) {
      continue;
    }
    ++(lowest > 0.0 ? definite : indefinite);
    for (LinearSolverType type : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
      SCOPED_TRACE(std::string(name_of(type)) + ", lambda " + std::to_string(lambda) +
                   ", smallest eigenvalue " + std::to_string(lowest));
      SchurSolver solver(problem, active, type, 600, 1);
      std::vector<Vec2> dT;
      std::vector<Vec2> dB;
      const bool ok = solver.solve(system, lambda, &dT, &dB);
      if (lowest < 0.0) {
        EXPECT_FALSE(ok);
        continue;
      }
      ASSERT_TRUE(ok);
      EXPECT_LT(
          relative_error(concatenate(dT, dB), reference_step(problem, active, system, lambda)),
          1e-9);
      expect_zero_where_not_estimated(problem, active, dT, dB);
    }
  }
  // Both verdicts must have been exercised.
  EXPECT_GE(definite, 1);
  EXPECT_GE(indefinite, 1);
}

// A seed-objective state whose undamped Hessian is indefinite although every position block is
// positive definite: the indefiniteness is only in the reduced matrix, which is what the
// reduced solver must detect (the position blocks are checked by SchurSolver itself).
void expect_indefinite_reduced_system_rejected(LinearSolverType type) {
  const PartialSystem s = make_partial(0.5, /*keep_known=*/false, 13);
  const Problem& problem = s.test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/false);
  const SeedObjective objective(problem, 1e3);
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] != 0) {
      ASSERT_GT(Eigen::SelfAdjointEigenSolver<Mat2>(system.bb[k]).eigenvalues().minCoeff(), 1.0)
          << "position " << k;
    }
  }
  ASSERT_LT(
      smallest_eigenvalue(full_matrix(problem, active, system, layout_of(problem, active), 0.0)),
      -1.0);
  SchurSolver solver(problem, active, type, 600, 1);
  ASSERT_STREQ(solver.linear_solver_name(), name_of(type));
  std::vector<Vec2> dT;
  std::vector<Vec2> dB;
  EXPECT_FALSE(solver.solve(system, 0.0, &dT, &dB));
}

TEST(SchurSolverTest, DenseRejectsIndefiniteReducedSystem) {
  expect_indefinite_reduced_system_rejected(LinearSolverType::kDense);
}

// CHOLMOD's default simplicial factorisation is LDL^T, which succeeds on an indefinite
// matrix (negative D): factorize() must still refuse, as the damping relies on it
// (reduced_solver_cholmod.cc asks for LL^T, which reports CHOLMOD_NOT_POSDEF).
TEST(SchurSolverTest, CholmodRejectsIndefiniteReducedSystem) {
  expect_indefinite_reduced_system_rejected(LinearSolverType::kCholmod);
}

TEST(SchurSolverTest, CovarianceIsTheTransponderBlockOfTheFullInverse) {
  // Marginalising the positions is taking the transponder blocks of H^-1; the reference inverts
  // the full Gauss-Newton matrix densely.
  PartialSystem s = make_partial(0.0, /*keep_known=*/true, 13);
  const Problem& problem = s.test.problem;
  const ActiveSet active = ActiveSet::from_state(problem, s.state, s.allowed, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kNone, 1.0});
  BlockSystem system;
  objective.linearize(s.state, active, &system);
  const FullLayout layout = layout_of(problem, active);
  const Eigen::MatrixXd full(full_matrix(problem, active, system, layout, 0.0));
  const Eigen::LLT<Eigen::MatrixXd> llt(full);
  ASSERT_EQ(llt.info(), Eigen::Success);
  const Eigen::MatrixXd inverse = llt.solve(Eigen::MatrixXd::Identity(layout.size, layout.size));
  for (LinearSolverType type : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    SCOPED_TRACE(name_of(type));
    SchurSolver solver(problem, active, type, 600, 1);
    std::vector<Mat2> covariance;
    ASSERT_TRUE(solver.transponder_covariance(system, &covariance));
    ASSERT_EQ(covariance.size(), static_cast<std::size_t>(problem.num_transponders()));
    for (int t = 0; t < problem.num_transponders(); ++t) {
      Mat2 expected = Mat2::Zero();
      for (int r = 0; r < 2; ++r) {
        for (int c = 0; c < 2; ++c) {
          const int i = layout.transponder[t][r];
          const int j = layout.transponder[t][c];
          if (i >= 0 && j >= 0) {
            expected(r, c) = inverse(i, j);
          }
        }
      }
      if (expected.isZero(0.0)) {
        // Fully known or inactive: nothing estimated, exactly zero.
        EXPECT_TRUE(covariance[t].isZero(0.0)) << "transponder " << t << "\n" << covariance[t];
      } else {
        EXPECT_LT((covariance[t] - expected).norm(), 1e-9 * expected.norm())
            << "transponder " << t << "\n"
            << covariance[t] << "\nexpected\n"
            << expected;
      }
    }
  }
}

// A noise-free simulated seed site (20 transponders, 540 cycles) near its truth.
struct SeedSite {
  Problem problem;
  State state;
};

SeedSite make_seed_site(std::uint64_t seed) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = seed;
  options.range_sigma_m = 1e-4;
  options.multipath_fraction = 0.0;
  options.gross_outlier_probability = 0.0;
  options.unit_error_probability = 0.0;
  const Simulation sim = simulate(options);
  SeedSite site;
  site.problem = build_problem(sim.drive, sim.site);
  const Problem& problem = site.problem;
  site.state.resize(problem);
  std::map<long long, Vec2> truth;
  for (const TruePosition& t : sim.truth) {
    truth[t.key] = Vec2(t.x_m, t.y_m);
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    site.state.transponder[t] = truth.at(problem.transponder_ids[t]);
    site.state.transponder_active[t] = 1;
  }
  std::map<long long, Vec2> trajectory;
  for (const TruePosition& b : sim.truth_trajectory) {
    trajectory[b.key] = Vec2(b.x_m, b.y_m);
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    site.state.position[k] = trajectory.at(problem.cycle_ids[k]);
    // Fewer than three ranges leave a position (nearly) undetermined; the solve would not
    // activate it either.
    site.state.position_active[k] = problem.cycle_begin[k + 1] - problem.cycle_begin[k] >= 3;
  }
  site.state = perturbed(problem, site.state, 0.05, /*keep_known=*/true, seed + 7);
  return site;
}

TEST(ReducedSolverTest, DenseAndCholmodAgreeOnSimulatedSeedSite) {
  const SeedSite site = make_seed_site(3);
  const Problem& problem = site.problem;
  ASSERT_EQ(problem.num_transponders(), 20);
  const ActiveSet active = ActiveSet::from_state(problem, site.state, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.09});
  BlockSystem system;
  objective.linearize(site.state, active, &system);
  SchurSolver dense(problem, active, LinearSolverType::kDense, 600, 1);
  SchurSolver cholmod(problem, active, LinearSolverType::kCholmod, 600, 1);
  ASSERT_STREQ(dense.linear_solver_name(), "dense");
  ASSERT_STREQ(cholmod.linear_solver_name(), "cholmod");
  for (double lambda : {0.0, 1e-4, 1.0}) {
    SCOPED_TRACE("lambda " + std::to_string(lambda));
    std::vector<Vec2> dense_dT;
    std::vector<Vec2> dense_dB;
    std::vector<Vec2> cholmod_dT;
    std::vector<Vec2> cholmod_dB;
    ASSERT_TRUE(dense.solve(system, lambda, &dense_dT, &dense_dB));
    ASSERT_TRUE(cholmod.solve(system, lambda, &cholmod_dT, &cholmod_dB));
    const Eigen::VectorXd a = concatenate(dense_dT, dense_dB);
    ASSERT_GT(a.norm(), 1e-3);  // a real step, not two zeros agreeing
    EXPECT_LT(relative_error(concatenate(cholmod_dT, cholmod_dB), a), 1e-9);
  }
  std::vector<Mat2> dense_covariance;
  std::vector<Mat2> cholmod_covariance;
  ASSERT_TRUE(dense.transponder_covariance(system, &dense_covariance));
  ASSERT_TRUE(cholmod.transponder_covariance(system, &cholmod_covariance));
  // The reference: the columns of the full inverse that belong to transponder coordinates,
  // from a factorisation of the full system (1120 unknowns) without any elimination.
  const FullLayout layout = layout_of(problem, active);
  const Eigen::SparseMatrix<double> full = full_matrix(problem, active, system, layout, 0.0);
  const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(full);
  ASSERT_EQ(ldlt.info(), Eigen::Success);
  int estimated = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    SCOPED_TRACE("transponder " + std::to_string(t));
    const Mat2& a = dense_covariance[t];
    EXPECT_LE((cholmod_covariance[t] - a).norm(), 1e-9 * a.norm());
    if (problem.fully_known(t)) {
      EXPECT_TRUE(a.isZero(0.0));
      continue;
    }
    ++estimated;
    Mat2 expected = Mat2::Zero();
    for (int c = 0; c < 2; ++c) {
      const int column = layout.transponder[t][c];
      if (column < 0) {
        continue;
      }
      Eigen::VectorXd unit = Eigen::VectorXd::Zero(layout.size);
      unit(column) = 1.0;
      const Eigen::VectorXd x = ldlt.solve(unit);
      for (int r = 0; r < 2; ++r) {
        if (layout.transponder[t][r] >= 0) {
          expected(r, c) = x(layout.transponder[t][r]);
        }
      }
    }
    ASSERT_GT(expected.trace(), 0.0);
    EXPECT_LE((a - expected).norm(), 1e-9 * expected.norm()) << a << "\nexpected\n" << expected;
  }
  EXPECT_EQ(estimated, 19);
}

TEST(ReducedSolverTest, CholmodStepIsTheSameAfterItsWorkspaceWasReshaped) {
  // CHOLMOD's solution and workspaces are kept between solves (cholmod_solve2); the
  // covariance solves 2p columns at once and leaves them shaped for that. A step solved
  // after it must be the step solved before it.
  const SeedSite site = make_seed_site(3);
  const Problem& problem = site.problem;
  const ActiveSet active = ActiveSet::from_state(problem, site.state, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.09});
  BlockSystem system;
  objective.linearize(site.state, active, &system);
  SchurSolver cholmod(problem, active, LinearSolverType::kCholmod, 600, 1);
  ASSERT_STREQ(cholmod.linear_solver_name(), "cholmod");
  std::vector<Vec2> before_dT;
  std::vector<Vec2> before_dB;
  ASSERT_TRUE(cholmod.solve(system, 1e-4, &before_dT, &before_dB));
  std::vector<Mat2> covariance;
  ASSERT_TRUE(cholmod.transponder_covariance(system, &covariance));
  std::vector<Vec2> other_dT;
  std::vector<Vec2> other_dB;
  ASSERT_TRUE(cholmod.solve(system, 1.0, &other_dT, &other_dB));
  std::vector<Vec2> after_dT;
  std::vector<Vec2> after_dB;
  ASSERT_TRUE(cholmod.solve(system, 1e-4, &after_dT, &after_dB));
  const Eigen::VectorXd before = concatenate(before_dT, before_dB);
  ASSERT_GT(before.norm(), 1e-3);
  // The damping changes the step, so a solve that returned a stale solution would show.
  ASSERT_GT(relative_error(concatenate(other_dT, other_dB), before), 1e-6);
  EXPECT_LT(relative_error(concatenate(after_dT, after_dB), before), 1e-12);
  SchurSolver fresh(problem, active, LinearSolverType::kCholmod, 600, 1);
  std::vector<Vec2> fresh_dT;
  std::vector<Vec2> fresh_dB;
  ASSERT_TRUE(fresh.solve(system, 1.0, &fresh_dT, &fresh_dB));
  EXPECT_LT(relative_error(concatenate(other_dT, other_dB), concatenate(fresh_dT, fresh_dB)),
            1e-12);
}

// The threads for a count of pieces: the requested ones (0: every core,
// capped at 64), never more than the pieces, never fewer than one.
TEST(ThreadCount, NoMoreThanThePiecesAndAtLeastOne) {
  EXPECT_EQ(thread_count(2, 600), 2);
  EXPECT_EQ(thread_count(8, 3), 3);
  EXPECT_EQ(thread_count(2, 0), 1);
  EXPECT_EQ(thread_count(100, 1000), 64);
  EXPECT_EQ(thread_count(0, 1000), thread_count(0));
  // A light pass over the cycles: one thread per 10 000 of them.
  EXPECT_EQ(cycle_pass_threads(2, 19999), 1);
  EXPECT_EQ(cycle_pass_threads(2, 20000), 2);
  EXPECT_EQ(cycle_pass_threads(8, 35000), 3);
  EXPECT_EQ(cycle_pass_threads(1, 200000), 1);
}

TEST(SchurSolverTest, ThreadedReductionMatchesSerialAndReference) {
  // From 2000 active cycles on the reduction runs in per-thread partial sums on the solver's
  // worker pool (block_system.cc, kMinCyclesForThreads); the result must not depend on it
  // (beyond rounding), however often the pool is reused.
  const TestProblem test =
      make_problem({.transponders = 8, .cycles = 52000, .visible = 5, .noise_m = 0.02, .seed = 31});
  const Problem& problem = test.problem;
  const State state = perturbed(problem, test.truth, 0.2, /*keep_known=*/true, 32);
  const ActiveSet active = ActiveSet::from_state(problem, state, {}, /*fix_known=*/true);
  const RangeObjective objective(problem, RobustLoss{Loss::kHuber, 0.1});
  BlockSystem system;
  objective.linearize(state, active, &system);
  const double lambda = 1e-3;
  const Eigen::VectorXd reference = reference_step(problem, active, system, lambda);
  for (int threads : {1, 4}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    SchurSolver solver(problem, active, LinearSolverType::kDense, 600, threads);
    std::vector<Vec2> dT;
    std::vector<Vec2> dB;
    for (int repeat = 0; repeat < 3; ++repeat) {
      ASSERT_TRUE(solver.solve(system, lambda, &dT, &dB));
      EXPECT_LT(relative_error(concatenate(dT, dB), reference), 1e-9);
    }
  }
}

// The closed-form 2 x 2 solve against Eigen's LDLT with its condition
// estimate, the dense reference the point fits used before it.
TEST(SmallSystemTest, ClosedFormSolveMatchesLdltAndRefusesWhatLdltWould) {
  std::mt19937 random(7);
  std::uniform_real_distribution<double> entry(-3.0, 3.0);
  int solved = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const Eigen::Matrix2d a = Eigen::Matrix2d::NullaryExpr([&]() { return entry(random); });
    const Mat2 m = a * a.transpose() + Mat2::Identity() * 1e-6;
    const Vec2 b(entry(random), entry(random));
    const Eigen::LDLT<Mat2> ldlt(m);
    Vec2 x;
    const bool ok = solve_spd(m, b, &x, 1e-8);
    ASSERT_EQ(ok, ldlt.rcond() > 1e-8) << "trial " << trial << ": rcond " << ldlt.rcond();
    if (!ok) {
      continue;
    }
    ++solved;
    const Vec2 reference = ldlt.solve(b);
    EXPECT_LE((x - reference).norm(), 1e-9 * (1.0 + reference.norm())) << "trial " << trial;
    Mat2 inverse;
    ASSERT_TRUE(invert_spd(m, &inverse)) << "trial " << trial;
    EXPECT_LE((inverse * m - Mat2::Identity()).norm(), 1e-8) << "trial " << trial;
  }
  EXPECT_GT(solved, 1900);
  Vec2 untouched(5.0, 6.0);
  Mat2 indefinite;
  indefinite << 1.0, 2.0, 2.0, 1.0;
  EXPECT_FALSE(solve_spd(indefinite, Vec2(1.0, 1.0), &untouched));
  Mat2 negative = -Mat2::Identity();
  EXPECT_FALSE(solve_spd(negative, Vec2(1.0, 1.0), &untouched));
  Mat2 singular;
  singular << 1.0, 1.0, 1.0, 1.0;
  EXPECT_FALSE(solve_spd(singular, Vec2(1.0, 1.0), &untouched));
  Mat2 thin = Mat2::Identity();
  thin(1, 1) = 1e-9;
  EXPECT_FALSE(solve_spd(thin, Vec2(1.0, 1.0), &untouched, 1e-8));
  EXPECT_EQ(untouched, Vec2(5.0, 6.0));
  Vec2 x;
  ASSERT_TRUE(solve_spd(thin, Vec2(1.0, 1e-9), &x, 1e-10));
  EXPECT_NEAR(x(0), 1.0, 1e-12);
  EXPECT_NEAR(x(1), 1.0, 1e-6);
  Mat2 inverse;
  EXPECT_FALSE(invert_spd(singular, &inverse));
}

TEST(WorkerPoolTest, EveryIndexOnceOverManyRunsAndSizes) {
  for (int threads : {1, 2, 3}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    internal::WorkerPool pool(threads);
    EXPECT_EQ(pool.size(), threads);
    for (int count : {0, 1, 2, 7, 1000, 20011}) {
      std::vector<int> hits(static_cast<std::size_t>(count), 0);
      std::vector<int> chunk_of_worker(static_cast<std::size_t>(threads), 0);
      for (int run = 0; run < 20; ++run) {
        pool.run(count, [&](int worker, int begin, int end) {
          ++chunk_of_worker[static_cast<std::size_t>(worker)];
          for (int i = begin; i < end; ++i) {
            ++hits[static_cast<std::size_t>(i)];
          }
        });
      }
      for (int h : hits) {
        ASSERT_EQ(h, 20);
      }
      for (int c : chunk_of_worker) {
        EXPECT_EQ(c, 20);  // every worker took its chunk in every run
      }
    }
  }
}

// A SchurSolver over a window of the drive splits its cycles where its used
// ranges are shared equally: run() over that count must hand each worker
// exactly its chunk, any other count evenly, and bad boundaries are refused.
TEST(WorkerPoolTest, SetChunksSplitsTheirCountThereAndAnyOtherEvenly) {
  internal::WorkerPool pool(3);
  pool.set_chunks({0, 10, 11, 100});
  std::vector<std::array<int, 2>> chunk(3, {-1, -1});
  pool.run(100, [&](int worker, int begin, int end) {
    chunk[static_cast<std::size_t>(worker)] = {begin, end};
  });
  EXPECT_EQ(chunk, (std::vector<std::array<int, 2>>{{0, 10}, {10, 11}, {11, 100}}));
  pool.run(99, [&](int worker, int begin, int end) {
    chunk[static_cast<std::size_t>(worker)] = {begin, end};
  });
  EXPECT_EQ(chunk, (std::vector<std::array<int, 2>>{{0, 33}, {33, 66}, {66, 99}}));
  EXPECT_THROW(pool.set_chunks({0, 10, 100}), std::logic_error) << "one boundary short";
  EXPECT_THROW(pool.set_chunks({0, 50, 10, 100}), std::logic_error) << "not ascending";
  EXPECT_THROW(pool.set_chunks({1, 10, 11, 100}), std::logic_error) << "not from 0";
}

// The chunks a SchurSolver sets carry equal shares of the used ranges, so a
// window whose ranges lie in one part of the drive is split where they are,
// and the step is the one-thread step.
TEST(SchurSolverTest, AWindowOfTheDriveIsSplitByItsRangesAndSolvedAsOnOneThread) {
  const SeedSite site = make_seed_site(3);
  const Problem& problem = site.problem;
  ActiveSet window = ActiveSet::from_state(problem, site.state, {}, /*fix_known=*/true);
  // Only the last fifth of the drive: split by cycle numbers, one thread would get none of it.
  for (int k = 0; k < problem.num_cycles() * 4 / 5; ++k) {
    window.position_active[k] = 0;
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      window.obs_used[o] = 0;
    }
  }
  const RangeObjective objective(problem, RobustLoss{Loss::kCauchy, 0.09});
  BlockSystem system;
  objective.linearize(site.state, window, &system);
  SchurSolver one(problem, window, LinearSolverType::kDense, 600, 1);
  SchurSolver two(problem, window, LinearSolverType::kDense, 600, 2, /*min_cycles_for_threads=*/1);
  ASSERT_EQ(one.workers(), nullptr);
  ASSERT_NE(two.workers(), nullptr);
  std::vector<int> used_by(2, 0);
  int largest_cycle = 0;
  two.workers()->run(problem.num_cycles(), [&](int worker, int begin, int end) {
    for (int k = begin; k < end; ++k) {
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        used_by[static_cast<std::size_t>(worker)] += window.obs_used[o];
      }
    }
  });
  for (int k = 0; k < problem.num_cycles(); ++k) {
    largest_cycle = std::max(largest_cycle, problem.cycle_begin[k + 1] - problem.cycle_begin[k]);
  }
  ASSERT_GT(used_by[0] + used_by[1], 100);
  EXPECT_LE(std::abs(used_by[0] - used_by[1]), 2 * largest_cycle)
      << used_by[0] << " and " << used_by[1] << " used ranges";
  const Eigen::VectorXd a = step_of(&one, system, 1e-4);
  ASSERT_GT(a.norm(), 1e-3);
  EXPECT_LT(relative_error(step_of(&two, system, 1e-4), a), 1e-12);
}

// Reduced matrices built directly: slots for the diagonal and a band of neighbours, values
// diagonally dominant so that the matrix is positive definite.
struct BlockMatrix {
  int dimension = 0;
  std::vector<std::array<int, 2>> pair_of_slot;
  std::vector<Mat2> blocks;

  Eigen::MatrixXd dense() const {
    Eigen::MatrixXd m = Eigen::MatrixXd::Zero(dimension, dimension);
    for (std::size_t s = 0; s < pair_of_slot.size(); ++s) {
      const auto [i, j] = pair_of_slot[s];
      m.block<2, 2>(2 * i, 2 * j) = blocks[s];
      m.block<2, 2>(2 * j, 2 * i) = blocks[s].transpose();
    }
    return m;
  }
};

// Each transponder coupled to the next band - 1; diagonally dominant, so positive definite.
BlockMatrix make_block_matrix(int p, std::uint64_t seed, int band = 3) {
  Rng rng(seed);
  BlockMatrix m;
  m.dimension = 2 * p;
  const double diagonal = 10.0 + 4.0 * band;
  for (int i = 0; i < p; ++i) {
    for (int j = i + 1; j < std::min(p, i + band); ++j) {
      Mat2 block;
      block << rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0),
          rng.uniform(-1.0, 1.0);
      m.pair_of_slot.push_back({i, j});
      m.blocks.push_back(block);
    }
  }
  // Diagonal slots last, so that the solvers cannot rely on any slot order.
  for (int i = 0; i < p; ++i) {
    const double off = rng.uniform(-0.5, 0.5);
    Mat2 block;
    block << diagonal + rng.uniform(), off, off, diagonal + rng.uniform();
    m.pair_of_slot.push_back({i, i});
    m.blocks.push_back(block);
  }
  return m;
}

// Factorises m with the solver and solves rhs; the solution must be the reference's.
Eigen::MatrixXd expect_solution(ReducedSystemSolver* solver, const BlockMatrix& m,
                                const Eigen::MatrixXd& rhs, const Eigen::MatrixXd& reference) {
  SCOPED_TRACE(solver->name());
  Eigen::MatrixXd x;
  EXPECT_TRUE(solver->factorize(m.blocks));
  solver->solve(rhs, &x);
  EXPECT_EQ(x.rows(), rhs.rows());
  EXPECT_EQ(x.cols(), rhs.cols());
  if (x.rows() == rhs.rows() && x.cols() == rhs.cols()) {
    EXPECT_LT((x - reference).norm(), 1e-12 * reference.norm());
  }
  return x;
}

TEST(ReducedSolverTest, BothSolversMatchDenseReferenceAndRefactorize) {
  BlockMatrix m = make_block_matrix(9, 21);
  Rng rng(22);
  Eigen::MatrixXd rhs(m.dimension, 3);
  for (int r = 0; r < rhs.rows(); ++r) {
    for (int c = 0; c < rhs.cols(); ++c) {
      rhs(r, c) = rng.normal();
    }
  }
  auto dense =
      make_dense_reduced_solver(m.dimension, m.pair_of_slot, std::vector<char>(m.dimension, 1));
  auto cholmod = make_cholmod_reduced_solver(m.dimension, m.pair_of_slot);
  // Twice with different values: CHOLMOD analyses the pattern once and must use the new values.
  for (int round = 0; round < 2; ++round) {
    SCOPED_TRACE("round " + std::to_string(round));
    const Eigen::MatrixXd reference = m.dense().llt().solve(rhs);
    for (ReducedSystemSolver* solver : {dense.get(), cholmod.get()}) {
      expect_solution(solver, m, rhs, reference);
    }
    for (Mat2& block : m.blocks) {
      block *= 2.0;
      block(0, 1) += 0.25;  // breaks proportionality; the off-diagonal blocks need no symmetry
      block(1, 0) += 0.25;
    }
  }
}

// The covariance reads the 2 x 2 diagonal blocks of the inverse. CHOLMOD's
// come from forward solves alone (L^-1 P e_a . L^-1 P e_b), on a small band
// a simplicial factor and on a wide one a supernodal one; both, and the dense
// solver's unit-vector solves, must be the dense inverse's blocks.
TEST(ReducedSolverTest, InverseDiagonalBlocksAreTheDenseInversesOnANarrowAndAWideBand) {
  for (const auto& [p, band] : {std::pair<int, int>{9, 3}, std::pair<int, int>{300, 40}}) {
    SCOPED_TRACE("band " + std::to_string(band));
    const BlockMatrix m = make_block_matrix(p, 31, band);
    const Eigen::MatrixXd inverse = m.dense().inverse();
    auto dense =
        make_dense_reduced_solver(m.dimension, m.pair_of_slot, std::vector<char>(m.dimension, 1));
    auto cholmod = make_cholmod_reduced_solver(m.dimension, m.pair_of_slot);
    for (ReducedSystemSolver* solver : {dense.get(), cholmod.get()}) {
      SCOPED_TRACE(solver->name());
      ASSERT_TRUE(solver->factorize(m.blocks));
      std::vector<Mat2> blocks;
      solver->inverse_diagonal_blocks(m.dimension, &blocks);
      ASSERT_EQ(blocks.size(), static_cast<std::size_t>(p));
      for (int t = 0; t < p; ++t) {
        const Mat2 expected = inverse.block<2, 2>(2 * t, 2 * t);
        ASSERT_LE((blocks[t] - expected).norm(), 1e-12 * expected.norm())
            << "transponder " << t << "\n"
            << blocks[t] << "\nexpected\n"
            << expected;
      }
    }
  }
}

// The dense solver factorises only the free coordinates; the others are the
// reduced system's identity rows (as SchurSolver::reduce writes them), so its
// solution must be the whole matrix's, as CHOLMOD gives it, whose identity
// rows return their right-hand side. A compaction that mixed up the rows or
// dropped a coupling would differ.
TEST(ReducedSolverTest, TheDenseSolverOverTheFreeCoordinatesMatchesTheWholeMatrix) {
  BlockMatrix m = make_block_matrix(9, 24);
  std::vector<char> free_coordinate(m.dimension, 1);
  for (int c : {0, 1, 5, 12}) {  // transponder 0 fixed, 2 and 6 by one coordinate
    free_coordinate[c] = 0;
  }
  for (std::size_t s = 0; s < m.pair_of_slot.size(); ++s) {
    const auto [i, j] = m.pair_of_slot[s];
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < 2; ++c) {
        if (free_coordinate[2 * i + r] == 0 || free_coordinate[2 * j + c] == 0) {
          m.blocks[s](r, c) = i == j && r == c ? 1.0 : 0.0;
        }
      }
    }
  }
  Rng rng(25);
  Eigen::MatrixXd rhs(m.dimension, 2);
  for (int r = 0; r < rhs.rows(); ++r) {
    for (int c = 0; c < rhs.cols(); ++c) {
      rhs(r, c) = rng.normal();
    }
  }
  const Eigen::MatrixXd reference = m.dense().llt().solve(rhs);
  auto dense = make_dense_reduced_solver(m.dimension, m.pair_of_slot, free_coordinate);
  auto cholmod = make_cholmod_reduced_solver(m.dimension, m.pair_of_slot);
  for (ReducedSystemSolver* solver : {dense.get(), cholmod.get()}) {
    const Eigen::MatrixXd x = expect_solution(solver, m, rhs, reference);
    if (x.rows() == rhs.rows() && x.cols() == rhs.cols()) {
      EXPECT_EQ(x.row(0), rhs.row(0)) << solver->name() << ": an identity row";
    }
  }
}

// One negative pivot, far from the boundary: a Cholesky factorisation cannot exist.
void expect_indefinite_matrix_rejected(bool use_cholmod) {
  BlockMatrix m = make_block_matrix(9, 23);
  m.blocks.back()(1, 1) = -10.0;
  ASSERT_LT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(m.dense()).eigenvalues().minCoeff(),
            -1.0);
  auto solver = use_cholmod ? make_cholmod_reduced_solver(m.dimension, m.pair_of_slot)
                            : make_dense_reduced_solver(m.dimension, m.pair_of_slot,
                                                        std::vector<char>(m.dimension, 1));
  EXPECT_FALSE(solver->factorize(m.blocks)) << solver->name();
}

TEST(ReducedSolverTest, DenseRejectsIndefiniteMatrix) {
  expect_indefinite_matrix_rejected(false);
}

// See SchurSolverTest.CholmodRejectsIndefiniteReducedSystem.
TEST(ReducedSolverTest, CholmodRejectsIndefiniteMatrix) {
  expect_indefinite_matrix_rejected(true);
}

}  // namespace
}  // namespace lprcal::internal
