#include "ceres_refine.h"

#include <ceres/ceres.h>

#include <chrono>
#include <cmath>
#include <memory>
#include <vector>

namespace lprcal::bench {

namespace {

using internal::Observation;
using internal::Problem;
using internal::State;

// e = sqrt(|T - B|^2 + dz^2) - r with its analytic Jacobian, as lprcal linearises it.
class RangeResidual final : public ceres::SizedCostFunction<1, 2, 2> {
 public:
  RangeResidual(double range_m, double dz_m) : range_m_(range_m), dz_squared_(dz_m * dz_m) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const double dx = parameters[0][0] - parameters[1][0];
    const double dy = parameters[0][1] - parameters[1][1];
    const double range = std::sqrt(dx * dx + dy * dy + dz_squared_);
    residuals[0] = range - range_m_;
    if (jacobians != nullptr) {
      const double inverse = 1.0 / std::max(range, 1e-9);
      if (jacobians[0] != nullptr) {
        jacobians[0][0] = dx * inverse;
        jacobians[0][1] = dy * inverse;
      }
      if (jacobians[1] != nullptr) {
        jacobians[1][0] = -dx * inverse;
        jacobians[1][1] = -dy * inverse;
      }
    }
    return true;
  }

 private:
  double range_m_;
  double dz_squared_;
};

}  // namespace

CeresRefineResult ceres_refine(const Problem& problem, const internal::ActiveSet& active,
                               double cauchy_scale_m, bool sparse, State* state) {
  CeresRefineResult result;
  const auto build_started = std::chrono::steady_clock::now();
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem ceres_problem(problem_options);
  ceres::CauchyLoss loss(cauchy_scale_m);
  // Transponders are stored in the state as Eigen 2-vectors: contiguous x, y.
  std::vector<char> transponder_used(problem.num_transponders(), 0);
  std::vector<char> position_used(problem.num_cycles(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] == 0) {
        continue;
      }
      const Observation& obs = problem.obs[o];
      ceres_problem.AddResidualBlock(
          new RangeResidual(obs.range_m, problem.height_difference[obs.transponder]), &loss,
          state->transponder[obs.transponder].data(), state->position[k].data());
      transponder_used[obs.transponder] = 1;
      position_used[k] = 1;
    }
  }
  auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (position_used[k] != 0) {
      ordering->AddElementToGroup(state->position[k].data(), 0);
    }
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (transponder_used[t] == 0) {
      continue;
    }
    double* values = state->transponder[t].data();
    ordering->AddElementToGroup(values, 1);
    const bool free_x = active.transponder_free[2 * t] != 0;
    const bool free_y = active.transponder_free[2 * t + 1] != 0;
    if (!free_x && !free_y) {
      ceres_problem.SetParameterBlockConstant(values);
    } else if (!free_x || !free_y) {
      // The problem takes ownership of the manifold.
      ceres_problem.SetManifold(values, new ceres::SubsetManifold(2, {free_x ? 1 : 0}));
    }
  }
  ceres::Solver::Options options;
  options.linear_solver_type = sparse ? ceres::SPARSE_SCHUR : ceres::DENSE_SCHUR;
  options.linear_solver_ordering = ordering;
  options.num_threads = 1;
  // Ceres' default tolerances; the iteration limit is lprcal's, so that neither stops early.
  options.max_num_iterations = 200;
  options.logging_type = ceres::SILENT;
  result.build_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - build_started).count();
  ceres::Solver::Summary summary;
  const auto solve_started = std::chrono::steady_clock::now();
  ceres::Solve(options, &ceres_problem, &summary);
  result.solve_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - solve_started).count();
  result.iterations = static_cast<int>(summary.iterations.size()) - 1;
  result.converged = summary.termination_type == ceres::CONVERGENCE;
  result.linear_solver = ceres::LinearSolverTypeToString(summary.linear_solver_type_used);
  result.report = summary.BriefReport();
  return result;
}

}  // namespace lprcal::bench
