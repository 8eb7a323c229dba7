#include "support/test_support.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "block_system.h"
#include "objectives.h"
#include "problem.h"
#include "range_calibration.h"

namespace lprcal::testing {

internal::State true_state(const internal::Problem& problem, const Simulation& simulation) {
  using internal::Vec2;
  internal::State truth;
  truth.resize(problem);
  std::map<long long, Vec2> transponders;
  for (const TruePosition& t : simulation.truth) {
    transponders[t.key] = Vec2(t.x_m, t.y_m);
  }
  std::map<long long, Vec2> positions;
  for (const TruePosition& b : simulation.truth_trajectory) {
    positions[b.key] = Vec2(b.x_m, b.y_m);
  }
  for (int t = 0; t < problem.num_transponders(); ++t) {
    truth.transponder[t] = transponders.at(problem.transponder_ids[t]);
    truth.transponder_active[t] = 1;
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    truth.position[k] = positions.at(problem.cycle_ids[k]);
    truth.position_active[k] = 1;
  }
  return truth;
}

CramerRaoBound cramer_rao_bound(const Simulation& simulation) {
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  const internal::State truth = true_state(problem, simulation);
  const double sigma = simulation.site.range_sigma_m;
  std::vector<char> clean(problem.num_obs(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const double error =
          problem.obs[o].range_m - internal::predicted_range(problem, truth, problem.obs[o], k);
      clean[o] = std::abs(error) <= 5.0 * sigma ? 1 : 0;
    }
  }
  const internal::ActiveSet active =
      internal::ActiveSet::from_state(problem, truth, clean, /*fix_known=*/true);
  const internal::RangeObjective objective(problem, internal::RobustLoss{Loss::kNone, 1.0});
  internal::BlockSystem system;
  objective.linearize(truth, active, &system);
  internal::SchurSolver solver(problem, active, LinearSolverType::kAutomatic, 600, 1);
  std::vector<internal::Mat2> covariance;
  CramerRaoBound bound;
  if (!solver.transponder_covariance(system, &covariance)) {
    bound.rms_m = std::nan("");
    return bound;
  }
  double sum = 0.0;
  int count = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    const double trace = sigma * sigma * covariance[t].trace();
    bound.per_transponder_m.push_back(std::sqrt(trace));
    if (!problem.fully_known(t)) {
      sum += trace;
      ++count;
    }
  }
  bound.rms_m = count > 0 ? std::sqrt(sum / count) : 0.0;
  return bound;
}

CramerRaoBound cramer_rao_bound_calibrated(const SimulationOptions& options) {
  SimulationOptions at_instant = options;
  at_instant.poll_share = 0.0;
  const Simulation simulation = simulate(at_instant);
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  internal::State truth = true_state(problem, simulation);
  const double sigma = simulation.site.range_sigma_m;
  std::vector<char> clean(problem.num_obs(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const double model =
          options.range_scale * internal::predicted_range(problem, truth, problem.obs[o], k) +
          options.range_offset_m;
      clean[o] = std::abs(problem.obs[o].range_m - model) <= 5.0 * sigma ? 1 : 0;
    }
  }
  // Positions with fewer than three clean ranges carry no information on the transponders.
  for (int k = 0; k < problem.num_cycles(); ++k) {
    int count = 0;
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      count += clean[o];
    }
    truth.position_active[k] = count >= 3 ? 1 : 0;
  }
  internal::RangeCalibration calibration = internal::RangeCalibration::identity(problem);
  for (double& offset : calibration.offset_m) {
    offset = options.range_offset_m;
  }
  calibration.scale = options.range_scale;
  const internal::RangeCalibrationEstimate estimate = internal::estimate_range_calibration(
      problem, simulation.site, clean, internal::RobustLoss{Loss::kNone, 1.0}, &truth,
      &calibration);
  CramerRaoBound bound;
  if (!estimate.ok) {
    bound.rms_m = std::nan("");
    return bound;
  }
  double sum = 0.0;
  int count = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    const double trace = sigma * sigma * estimate.transponder_covariance[t].trace();
    bound.per_transponder_m.push_back(std::sqrt(trace));
    if (!problem.fully_known(t)) {
      sum += trace;
      ++count;
    }
  }
  bound.rms_m = count > 0 ? std::sqrt(sum / count) : 0.0;
  return bound;
}

SurveyErrors clean_range_oracle(const SimulationOptions& options) {
  SimulationOptions at_instant = options;
  at_instant.poll_share = 0.0;
  const Simulation simulation = simulate(at_instant);
  const internal::Problem problem = internal::build_problem(simulation.drive, simulation.site);
  const internal::State truth = true_state(problem, simulation);
  internal::State state = truth;
  std::vector<char> clean(problem.num_obs(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    int count = 0;
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const double model =
          options.range_scale * internal::predicted_range(problem, truth, problem.obs[o], k) +
          options.range_offset_m;
      clean[o] = std::abs(problem.obs[o].range_m - model) <= 5.0 * options.range_sigma_m ? 1 : 0;
      count += clean[o];
    }
    state.position_active[k] = count >= 3 ? 1 : 0;
  }
  internal::RangeCalibration calibration = internal::RangeCalibration::identity(problem);
  for (double& offset : calibration.offset_m) {
    offset = options.range_offset_m;
  }
  calibration.scale = options.range_scale;
  internal::estimate_range_calibration(problem, simulation.site, clean,
                                       internal::RobustLoss{Loss::kNone, 1.0}, &state,
                                       &calibration);
  SurveyErrors errors;
  double sum = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (problem.fully_known(t)) {
      continue;
    }
    const double e = (state.transponder[t] - truth.transponder[t]).norm();
    sum += e * e;
    errors.max_m = std::max(errors.max_m, e);
    ++errors.compared;
  }
  errors.rms_m = errors.compared > 0 ? std::sqrt(sum / errors.compared) : 0.0;
  return errors;
}

std::string rows_neither_ok_nor_known(const Survey& survey) {
  std::string rows;
  for (const TransponderResult& row : survey.transponders) {
    if (row.status != TransponderStatus::kOk && row.status != TransponderStatus::kKnown) {
      rows += (rows.empty() ? "" : ", ") + std::to_string(row.id) + " " + to_string(row.status);
    }
  }
  return rows;
}

SurveyErrors survey_errors(const Survey& survey, const Simulation& simulation) {
  std::map<long long, const TruePosition*> truth;
  for (const TruePosition& t : simulation.truth) {
    truth[t.key] = &t;
  }
  SurveyErrors errors;
  double sum = 0.0;
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kKnown) {
      continue;
    }
    if (!std::isfinite(row.x_m) || truth.count(row.id) == 0) {
      ++errors.missing;
      continue;
    }
    const double e = std::hypot(row.x_m - truth[row.id]->x_m, row.y_m - truth[row.id]->y_m);
    sum += e * e;
    errors.max_m = std::max(errors.max_m, e);
    ++errors.compared;
  }
  errors.rms_m = errors.compared > 0 ? std::sqrt(sum / errors.compared) : 0.0;
  return errors;
}

TransponderSpec* move_known_x(Simulation* simulation, double metres, int line) {
  simulation->site.source = "site.toml";
  TransponderSpec* moved = nullptr;
  for (TransponderSpec& spec : simulation->site.transponders) {
    if (spec.x_m && spec.y_m) {
      moved = &spec;
    }
  }
  if (moved != nullptr) {
    moved->source_line = line;
    *moved->x_m += metres;
  }
  return moved;
}

}  // namespace lprcal::testing
