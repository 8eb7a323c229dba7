#include "uncertainty.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>

#include "block_system.h"
#include "objectives.h"

namespace lprcal::internal {

namespace {
constexpr double kPi = 3.14159265358979323846;
}

void drop_short_track_pieces(std::vector<PositionResult>* trajectory) {
  // The vehicle moves a bounded distance per cycle; a position that jumps
  // far from the last one starts a new piece of track. A mirror solution
  // (transponders of one wall, all on a line) fits its ranges as well as the
  // truth, but no continuous drive leads into it and out again: the pieces
  // it forms are short. Only pieces of kMinPieceCycles or more are reported.
  constexpr int kMinPieceCycles = 10;
  std::vector<double> steps;
  int previous = -1;
  for (int k = 0; k < static_cast<int>(trajectory->size()); ++k) {
    const PositionResult& p = (*trajectory)[k];
    if (!p.located) {
      continue;
    }
    if (previous >= 0 && k == previous + 1) {
      const PositionResult& q = (*trajectory)[previous];
      steps.push_back(std::hypot(p.x_m - q.x_m, p.y_m - q.y_m));
    }
    previous = k;
  }
  if (steps.size() < 2 * kMinPieceCycles) {
    return;
  }
  std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
  const double typical_step = std::max(steps[steps.size() / 2], 0.01);
  std::vector<int> piece_start;
  std::vector<int> piece_of(trajectory->size(), -1);
  previous = -1;
  for (int k = 0; k < static_cast<int>(trajectory->size()); ++k) {
    const PositionResult& p = (*trajectory)[k];
    if (!p.located) {
      continue;
    }
    bool jump = previous < 0;
    if (!jump) {
      const PositionResult& q = (*trajectory)[previous];
      const double allowed = 1.0 + 5.0 * typical_step * (k - previous);
      jump = std::hypot(p.x_m - q.x_m, p.y_m - q.y_m) > allowed;
    }
    if (jump) {
      piece_start.push_back(k);
    }
    piece_of[k] = static_cast<int>(piece_start.size()) - 1;
    previous = k;
  }
  std::vector<int> piece_size(piece_start.size(), 0);
  for (int piece : piece_of) {
    if (piece >= 0) {
      ++piece_size[piece];
    }
  }
  for (std::size_t k = 0; k < trajectory->size(); ++k) {
    if (piece_of[k] >= 0 && piece_size[piece_of[k]] < kMinPieceCycles) {
      PositionResult& p = (*trajectory)[k];
      p.located = false;
      p.x_m = p.y_m = kNotGiven;
    }
  }
}

double error_radius(const Mat2& covariance, double probability) {
  Eigen::SelfAdjointEigenSolver<Mat2> eigen(covariance);
  const double l1 = std::max(eigen.eigenvalues()(0), 0.0);
  const double l2 = std::max(eigen.eigenvalues()(1), 0.0);
  if (l2 <= 0.0) {
    return 0.0;
  }
  // P(|e| <= r) = 1/(2 pi) \int (1 - exp(-r^2 / (2 (l1 cos^2 + l2 sin^2)))) dphi,
  // by the midpoint rule at 256 angles. The integrand has period pi and is
  // even about pi / 2, so the first quarter's 64 angles sum to a quarter of
  // it; their variances are taken once, not in every bisection step (the
  // sines, cosines and exponentials of 256 angles in each of its 35 steps
  // were 0.18 s of a port-sized survey's 604 transponders).
  constexpr int kSteps = 256;
  constexpr int kQuarterSteps = kSteps / 4;
  std::array<double, kQuarterSteps> variance_at{};
  for (int i = 0; i < kQuarterSteps; ++i) {
    const double phi = (i + 0.5) * 2.0 * kPi / kSteps;
    variance_at[i] = l1 * std::cos(phi) * std::cos(phi) + l2 * std::sin(phi) * std::sin(phi);
  }
  auto coverage = [&](double r) {
    double sum = 0.0;
    for (const double q : variance_at) {
      sum += q > 0.0 ? 1.0 - std::exp(-r * r / (2.0 * q)) : 1.0;
    }
    return sum / kQuarterSteps;
  };
  double lo = 0.0;
  double hi = 3.0 * std::sqrt(l2) * std::sqrt(-2.0 * std::log(1.0 - probability));
  for (int i = 0; i < 100 && hi - lo > 1e-9 * hi; ++i) {
    const double mid = 0.5 * (lo + hi);
    (coverage(mid) < probability ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

void count_status(TransponderStatus status, Summary* summary) {
  switch (status) {
    case TransponderStatus::kKnown:
      ++summary->transponders_known;
      break;
    case TransponderStatus::kOk:
      ++summary->transponders_ok;
      break;
    case TransponderStatus::kPoor:
      ++summary->transponders_poor;
      break;
    case TransponderStatus::kUnobservable:
      ++summary->transponders_unobservable;
      break;
    case TransponderStatus::kAmbiguous:
      ++summary->transponders_ambiguous;
      break;
    case TransponderStatus::kConflicting:
      ++summary->transponders_conflicting;
      break;
  }
}

void recount_statuses(Survey* survey) {
  Summary& summary = survey->summary;
  summary.transponders_known = summary.transponders_ok = summary.transponders_poor = 0;
  summary.transponders_unobservable = summary.transponders_ambiguous = 0;
  summary.transponders_conflicting = 0;
  for (const TransponderResult& row : survey->transponders) {
    count_status(row.status, &summary);
  }
}

void fill_results(const Problem& problem, const Site& site, const State& state,
                  const std::vector<char>& allowed, const SolveOptions& options, Survey* survey,
                  const std::vector<Mat2>* joint_covariance) {
  const int p = problem.num_transponders();
  Summary& summary = survey->summary;
  const double sigma = site.range_sigma_m;

  // Residual statistics over the ranges used.
  std::vector<int> used(p, 0);
  std::vector<int> rejected(p, 0);
  std::vector<double> sum_squares(p, 0.0);
  double total_squares = 0.0;
  int total_used = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const int t = problem.obs[o].transponder;
      const bool active = state.position_active[k] != 0 && state.transponder_active[t] != 0;
      if (active && allowed[o] != 0) {
        const double e =
            predicted_range(problem, state, problem.obs[o], k) - problem.obs[o].range_m;
        ++used[t];
        sum_squares[t] += e * e;
        total_squares += e * e;
        ++total_used;
      } else if (allowed[o] == 0) {
        ++rejected[t];
      }
    }
  }
  // Ranges the unit itself flagged count as rejected for their transponder.
  for (int t = 0; t < p; ++t) {
    rejected[t] += problem.flagged_by_unit[t];
  }

  // Covariance from the Gauss-Newton information of the range residuals, with
  // the known coordinates held (for both objectives: it is the survey's
  // uncertainty, not a property of the objective that found the point).
  std::vector<Mat2> covariance(p, Mat2::Zero());
  bool covariance_ok = false;
  int unknowns = 0;
  {
    const ActiveSet active = ActiveSet::from_state(problem, state, allowed, /*fix_known=*/true);
    for (char f : active.transponder_free) {
      unknowns += f != 0 ? 1 : 0;
    }
    for (char a : active.position_active) {
      unknowns += a != 0 ? 2 : 0;
    }
    SchurSolver solver(problem, active, options.linear_solver, options.dense_limit,
                       options.threads);
    const RangeObjective objective(problem, RobustLoss{Loss::kNone, 1.0}, solver.workers());
    BlockSystem system;
    objective.linearize(state, active, &system);
    covariance_ok = solver.transponder_covariance(system, &covariance);
    if (covariance_ok && joint_covariance != nullptr) {
      covariance = *joint_covariance;
    }
  }
  // Each prior coordinate of an estimated transponder is one more observation.
  int prior_residuals = 0;
  double prior_squares = 0.0;
  for (int t = 0; t < p; ++t) {
    for (int c = 0; c < 2; ++c) {
      if (problem.has_prior(t, c) && state.transponder_active[t] != 0) {
        const double e =
            problem.prior_weight[t][c] * (state.transponder[t](c) - problem.known[t](c));
        ++prior_residuals;
        prior_squares += e * e;
      }
    }
  }
  const int redundancy = total_used + prior_residuals - unknowns;
  const double sigma0_squared =
      redundancy > 0 ? (total_squares + prior_squares) / redundancy : sigma * sigma;
  summary.variance_factor = sigma0_squared / (sigma * sigma);
  // Never claim better than the stated range noise; scale up when the residuals say worse.
  const double variance = sigma * sigma * std::max(1.0, summary.variance_factor);
  summary.residual_rms_m = total_used > 0 ? std::sqrt(total_squares / total_used) : 0.0;
  summary.ranges_used = total_used;

  survey->transponders.clear();
  for (int t = 0; t < p; ++t) {
    TransponderResult row;
    row.id = problem.transponder_ids[t];
    row.z_m = site.height_of(row.id);
    row.ranges_used = used[t];
    row.ranges_rejected = rejected[t];
    if (used[t] > 0) {
      row.rms_residual_m = std::sqrt(sum_squares[t] / used[t]);
    }
    const bool active = state.transponder_active[t] != 0;
    if (problem.fully_known(t)) {
      row.status = TransponderStatus::kKnown;
      row.x_m = problem.known[t].x();
      row.y_m = problem.known[t].y();
      row.sigma_x_m = 0.0;
      row.sigma_y_m = 0.0;
      row.cov_xy_m2 = 0.0;
      row.error_radius95_m = 0.0;
    } else if (active && covariance_ok && state.transponder[t].allFinite()) {
      const Mat2 c = variance * covariance[t];
      row.x_m = state.transponder[t].x();
      row.y_m = state.transponder[t].y();
      row.sigma_x_m = std::sqrt(std::max(c(0, 0), 0.0));
      row.sigma_y_m = std::sqrt(std::max(c(1, 1), 0.0));
      row.cov_xy_m2 = c(0, 1);
      row.error_radius95_m = error_radius(c, 0.95);
      row.status = row.error_radius95_m <= site.tolerance_m ? TransponderStatus::kOk
                                                            : TransponderStatus::kPoor;
      // A radius this large means the drive does not determine the transponder.
      if (!std::isfinite(row.error_radius95_m) || row.error_radius95_m > 1e3) {
        row.x_m = row.y_m = row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = kNotGiven;
        row.error_radius95_m = kNotGiven;
        row.status = TransponderStatus::kUnobservable;
      }
    } else {
      row.status = TransponderStatus::kUnobservable;
    }
    count_status(row.status, &summary);
    survey->transponders.push_back(row);
  }

  survey->trajectory.clear();
  // A position is reported where its own ranges fix it: lines of sight that
  // nearly coincide (three transponders almost on a line through it) leave
  // it, or its mirror image, metres off while fitting every range.
  constexpr double kMaxPositionSigma = 0.5;  // metres, weakest direction
  for (int k = 0; k < problem.num_cycles(); ++k) {
    PositionResult position;
    position.cycle = problem.cycle_ids[k];
    position.time_s = problem.cycle_time[k];
    position.located = state.position_active[k] != 0;
    if (position.located) {
      Mat2 information = Mat2::Zero();
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        const int t = problem.obs[o].transponder;
        if (allowed[o] != 0 && state.transponder_active[t] != 0) {
          const Vec2 d = state.transponder[t] - state.position[k];
          const double range = predicted_range(problem, state, problem.obs[o], k);
          const Vec2 u = d / std::max(range, 1e-9);
          information += u * u.transpose();
        }
      }
      const double weakest = Eigen::SelfAdjointEigenSolver<Mat2>(information).eigenvalues()(0);
      position.located = weakest > 0.0 && sigma / std::sqrt(weakest) <= kMaxPositionSigma;
    }
    if (position.located) {
      position.x_m = state.position[k].x();
      position.y_m = state.position[k].y();
    }
    survey->trajectory.push_back(position);
  }
  drop_short_track_pieces(&survey->trajectory);
  summary.cycles_located = 0;
  for (const PositionResult& position : survey->trajectory) {
    summary.cycles_located += position.located ? 1 : 0;
  }
}

void fill_range_results(const Problem& problem, const Drive& drive, const State& state,
                        const std::vector<char>& allowed, Survey* survey) {
  std::vector<RangeResult>& ranges = survey->ranges;
  ranges.assign(drive.ranges.size(), RangeResult{});
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    const RangeMeasurement& r = drive.ranges[i];
    RangeResult& result = ranges[i];
    result.drive_index = static_cast<int>(i);
    result.cycle = r.cycle;
    result.transponder = r.transponder;
    // The problem holds only the ranges the unit accepted; the rest stay unit errors.
    result.use = r.error_code != 0 ? RangeUse::kUnitError : RangeUse::kNotLocated;
  }
  if (allowed.size() != problem.obs.size() ||
      state.position_active.size() != problem.cycle_ids.size() ||
      state.transponder_active.size() != problem.transponder_ids.size()) {
    return;  // no attempt got as far as a state: nothing was located
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const Observation& observation = problem.obs[o];
      RangeResult& result = ranges[static_cast<std::size_t>(observation.drive_index)];
      const bool located =
          state.position_active[k] != 0 && state.transponder_active[observation.transponder] != 0;
      if (located) {
        result.residual_m = observation.range_m - predicted_range(problem, state, observation, k);
      }
      // As in fill_results: a range the residual test removed counts as
      // rejected whether or not its ends were located in the end.
      if (allowed[o] == 0) {
        result.use = problem.multipath[o] != 0 ? RangeUse::kMultipath : RangeUse::kOutlier;
      } else if (located) {
        result.use = RangeUse::kUsed;
      }
    }
  }
}

}  // namespace lprcal::internal
