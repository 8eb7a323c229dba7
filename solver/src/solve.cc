// The solver pipeline: build the problem, start values, robust refinement,
// residual test, final refinement, covariance and status per transponder.

#include "lprcal/solve.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "block_system.h"
#include "continuous_trajectory.h"
#include "levenberg_marquardt.h"
#include "lprcal/error.h"
#include "multilateration.h"
#include "objectives.h"
#include "problem.h"
#include "start_values.h"
#include "uncertainty.h"

namespace lprcal {

std::string SolveOptions::validate() const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(loss_scale_sigmas)) {
    return "loss_scale_sigmas: must be a positive number";
  }
  if (!positive(reject_sigmas) || reject_sigmas < 2.0) {
    return "reject_sigmas: must be at least 2";
  }
  if (max_iterations < 1 || max_iterations > 100000) {
    return "max_iterations: must be between 1 and 100000";
  }
  if (!(function_tolerance >= 0.0 && function_tolerance < 1.0)) {
    return "function_tolerance: must be in [0, 1)";
  }
  if (!(parameter_tolerance >= 0.0 && parameter_tolerance < 1.0)) {
    return "parameter_tolerance: must be in [0, 1)";
  }
  if (!positive(seed_gamma)) {
    return "seed_gamma: must be a positive number";
  }
  if (dense_limit < 2) {
    return "dense_limit: must be at least 2";
  }
  if (threads < 0 || threads > 64) {
    return "threads: must be between 0 (all cores) and 64";
  }
  return "";
}

namespace {

using internal::ActiveSet;
using internal::BlockSystem;
using internal::Mat2;
using internal::Problem;
using internal::State;
using internal::Vec2;

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Refines with `objective` over the allowed ranges. The screening passes use
// the robust range objective whatever the user chose; the final pass uses the
// chosen objective and loss.
internal::LmResult run_refinement(const Problem& problem, const SolveOptions& options,
                                  Objective objective, Loss loss, const std::vector<char>& allowed,
                                  double sigma, State* state, std::string* solver_name) {
  internal::LmOptions lm;
  lm.max_iterations = options.max_iterations;
  lm.function_tolerance = options.function_tolerance;
  lm.parameter_tolerance = options.parameter_tolerance;
  const bool seed = objective == Objective::kSeed;
  // The seed objective holds the known coordinates by its quartic penalty, not by elimination.
  const ActiveSet active = ActiveSet::from_state(problem, *state, allowed, /*fix_known=*/!seed);
  internal::SchurSolver solver(problem, active, options.linear_solver, options.dense_limit,
                               options.threads);
  *solver_name = solver.linear_solver_name();
  if (seed) {
    const internal::SeedObjective seed_objective(problem, options.seed_gamma);
    return internal::levenberg_marquardt(problem, active, seed_objective, solver, lm, state);
  }
  const internal::RangeObjective range_objective(
      problem, internal::RobustLoss{loss, options.loss_scale_sigmas * sigma});
  return internal::levenberg_marquardt(problem, active, range_objective, solver, lm, state);
}

// Residual test: ranges far from the fitted geometry (multipath, gross errors)
// are rejected. The scale is the larger of the stated sigma and a robust
// estimate, so a site with a pessimistic sigma is not over-pruned either.
int reject_outliers(const Problem& problem, const State& state, double sigma, double reject_sigmas,
                    std::vector<char>* allowed) {
  std::vector<double> residuals;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if ((*allowed)[o] != 0 && state.transponder_active[problem.obs[o].transponder] != 0) {
        residuals.push_back(std::abs(internal::predicted_range(problem, state, problem.obs[o], k) -
                                     problem.obs[o].range_m));
      }
    }
  }
  if (residuals.empty()) {
    return 0;
  }
  std::vector<double> sorted = residuals;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double robust_sigma = 1.4826 * sorted[sorted.size() / 2];
  const double limit = reject_sigmas * std::max(sigma, robust_sigma);
  int rejected = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if ((*allowed)[o] == 0 || state.transponder_active[problem.obs[o].transponder] == 0) {
        continue;
      }
      const double e =
          internal::predicted_range(problem, state, problem.obs[o], k) - problem.obs[o].range_m;
      if (std::abs(e) > limit) {
        (*allowed)[o] = 0;
        ++rejected;
      }
    }
  }
  return rejected;
}

// Unknowns left with too few ranges are taken out. A position needs three: with
// two it has two mirror solutions and, exactly determined, says nothing about
// the transponders. A free transponder needs three (fewer determine nothing
// and make the system singular).
void deactivate_underdetermined(const Problem& problem, const std::vector<char>& allowed,
                                State* state) {
  for (int pass = 0; pass < 3; ++pass) {
    std::vector<int> per_transponder(problem.num_transponders(), 0);
    for (int k = 0; k < problem.num_cycles(); ++k) {
      if (state->position_active[k] == 0) {
        continue;
      }
      int count = 0;
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        if (allowed[o] != 0 && state->transponder_active[problem.obs[o].transponder] != 0) {
          ++count;
        }
      }
      if (count < 3) {
        state->position_active[k] = 0;
        continue;
      }
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        if (allowed[o] != 0) {
          ++per_transponder[problem.obs[o].transponder];
        }
      }
    }
    for (int t = 0; t < problem.num_transponders(); ++t) {
      if (state->transponder_active[t] != 0 && !problem.fully_known(t) && per_transponder[t] < 3) {
        state->transponder_active[t] = 0;
      }
    }
  }
}

// Consistency with all the data, not just the ranges kept: a reconstruction
// in a wrong local minimum fits its own ranges (the residual test removed the
// rest) but leaves many cycles that no position explains. Returns the share
// of cycles with three or more ranges to located transponders that neither
// their located position nor a fresh multilateration explains.
double unexplained_cycle_share(const Problem& problem, const State& state, double sigma) {
  const double limit = std::max(4.0 * sigma, 0.1);
  const internal::RobustLoss loss{Loss::kCauchy, limit};
  int eligible = 0;
  int unexplained = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    const std::vector<internal::Anchor> anchors =
        internal::anchors_from_transponders(problem, state, k);
    if (anchors.size() < 3) {
      continue;
    }
    ++eligible;
    Vec2 point = state.position[k];
    if (state.position_active[k] == 0) {
      const internal::LocatedPoint located = internal::locate_point(anchors, loss);
      if (!located.ok) {
        ++unexplained;
        continue;
      }
      point = located.best.point;
    }
    // Explained: at least three ranges, and most of them, agree with the position.
    int agreeing = 0;
    for (const internal::Anchor& a : anchors) {
      const Vec2 d = point - a.point;
      agreeing += std::abs(std::sqrt(d.squaredNorm() + a.dz * a.dz) - a.range_m) <= limit;
    }
    if (agreeing < 3 || 2 * agreeing < static_cast<int>(anchors.size())) {
      ++unexplained;
    }
  }
  return eligible > 0 ? static_cast<double>(unexplained) / eligible : 0.0;
}

}  // namespace

namespace {

// One pass of the pipeline from the start values of `attempt` on.
struct Attempt {
  State state;
  std::vector<char> allowed;
  Summary summary;
  bool start_exhausted = false;  // no further seed block: stop retrying
};

Attempt run_attempt(const Problem& problem, const Site& site, const SolveOptions& options,
                    int attempt, internal::BlockCachePtr* cache,
                    const std::function<void(const char*, double)>& report) {
  const double sigma = site.range_sigma_m;
  Attempt result;
  Summary& summary = result.summary;
  State& state = result.state;
  std::vector<char>& allowed = result.allowed;
  allowed.assign(problem.num_obs(), 1);
  const auto started = std::chrono::steady_clock::now();
  report("start values", 0.0);
  internal::StartOptions start_options;
  start_options.range_sigma_m = sigma;
  start_options.threads = options.threads;
  start_options.attempt = attempt;
  const internal::StartResult start =
      internal::compute_start_values(problem, allowed, start_options, &state, cache);
  summary.start_seconds = seconds_since(started);
  result.start_exhausted = start.no_further_seed;

  const double frame_limit = 3.0 * site.tolerance_m;
  // Ambiguous when the other handedness fits the known values about as well as
  // the chosen one, relative to how well the start values fit at all.
  if (start.ok && start.alignment.rms_m <= frame_limit &&
      start.alignment.other_mirror_rms_m <= 3.0 * start.alignment.rms_m + 0.05) {
    char detail[160];
    std::snprintf(detail, sizeof detail,
                  "the known coordinates fit the survey and its mirror image alike (rms %.3f m "
                  "and %.3f m): add a known coordinate off the line of the others",
                  start.alignment.rms_m, start.alignment.other_mirror_rms_m);
    throw InputError(site.source.empty() ? "site" : site.source, 0, "transponder", detail);
  }
  internal::StartResult checked = start;
  if (checked.ok && checked.alignment.rms_m > frame_limit) {
    // The start values disagree with the known coordinates: either the start
    // pipeline went wrong on this drive or a known coordinate is wrong. Neither
    // may be hidden by forcing the coordinates and refining.
    char detail[200];
    std::snprintf(detail, sizeof detail,
                  "the start values do not fit the known coordinates (rms misfit %.3f m after the "
                  "best rigid motion): the drive could not be reconstructed reliably",
                  checked.alignment.rms_m);
    checked.ok = false;
    checked.message = detail;
  }
  if (checked.ok) {
    for (int t = 0; t < problem.num_transponders(); ++t) {
      for (int c = 0; c < 2; ++c) {
        if (problem.fixed[t][c]) {
          state.transponder[t](c) = problem.known[t](c);
        }
      }
    }
    deactivate_underdetermined(problem, allowed, &state);
    const State start_state = state;
    report("screening", 0.3);
    const auto refine_started = std::chrono::steady_clock::now();
    auto screen = [&]() {
      return run_refinement(problem, options, Objective::kRange, Loss::kCauchy, allowed, sigma,
                            &state, &summary.linear_solver);
    };
    internal::LmResult lm = screen();
    // A transponder trapped in its mirror image is a local minimum no descent leaves.
    const double flip_scale = options.loss_scale_sigmas * sigma;
    if (lm.termination != TerminationType::kFailure &&
        internal::flip_mirrored_transponders(problem, allowed, flip_scale, &state) > 0) {
      screen();
    }
    report("residual test", 0.6);
    summary.ranges_rejected =
        reject_outliers(problem, state, sigma, options.reject_sigmas, &allowed);
    // Multipath takes a few per cent of a transponder's ranges; losing a quarter
    // means the transponder itself is misplaced. Place it afresh and test again.
    constexpr double kMisplacedShare = 0.25;
    if (internal::relocate_mostly_rejected(problem, allowed, kMisplacedShare, flip_scale, &state) >
        0) {
      std::fill(allowed.begin(), allowed.end(), 1);
      screen();
      summary.ranges_rejected =
          reject_outliers(problem, state, sigma, options.reject_sigmas, &allowed);
    }
    // A cycle that lost a quarter of its ranges sits in a wrong local minimum
    // that its remaining ranges happen to fit; place it by consensus.
    constexpr double kMisplacedCycleShare = 0.25;
    if (internal::relocate_mostly_rejected_positions(problem, &allowed, kMisplacedCycleShare,
                                                     flip_scale, &state) > 0) {
      screen();
      summary.ranges_rejected =
          reject_outliers(problem, state, sigma, options.reject_sigmas, &allowed);
    }
    deactivate_underdetermined(problem, allowed, &state);
    report("final refine", 0.75);
    if (options.objective == Objective::kSeed) {
      // The paper's F is minimised from the start values, on the ranges the
      // screening kept (the paper smoothed multipath away before its Newton).
      state.transponder = start_state.transponder;
      state.position = start_state.position;
    }
    lm = run_refinement(problem, options, options.objective, options.loss, allowed, sigma, &state,
                        &summary.linear_solver);
    summary.initial_cost = lm.initial_cost;
    summary.iterations = lm.iterations;
    summary.final_cost = lm.final_cost;
    summary.termination = lm.termination;
    summary.message = lm.message;
    summary.refine_seconds = seconds_since(refine_started);
  } else {
    summary.termination = TerminationType::kNoConvergence;
    summary.message = checked.message;
    std::fill(state.transponder_active.begin(), state.transponder_active.end(), 0);
    std::fill(state.position_active.begin(), state.position_active.end(), 0);
  }

  if (summary.termination == TerminationType::kConvergence) {
    summary.unexplained_cycle_share = unexplained_cycle_share(problem, state, sigma);
    constexpr double kMaxUnexplained = 0.015;
    if (summary.unexplained_cycle_share > kMaxUnexplained) {
      char detail[200];
      std::snprintf(detail, sizeof detail,
                    "%.0f %% of the cycles with three or more ranges fit no position of the "
                    "reconstruction: it is not a consistent survey of this drive",
                    100.0 * summary.unexplained_cycle_share);
      summary.termination = TerminationType::kNoConvergence;
      summary.message = detail;
    }
  }

  return result;
}

}  // namespace

Survey solve(const Drive& drive, const Site& site, const SolveOptions& options,
             const ProgressCallback& progress) {
  return solve(drive, site, nullptr, options, progress);
}

Survey solve(const Drive& drive, const Site& site, const Odometry* odometry,
             const SolveOptions& options, const ProgressCallback& progress) {
  const std::string invalid = options.validate();
  if (!invalid.empty()) {
    throw InputError("options", 0, invalid.substr(0, invalid.find(':')),
                     invalid.substr(invalid.find(':') + 2));
  }
  if (internal::use_continuous_solver(drive, odometry)) {
    return internal::solve_continuous(drive, site, odometry, options, progress);
  }
  const auto started = std::chrono::steady_clock::now();
  const Problem problem = internal::build_problem(drive, site);

  // A start grown from the wrong corner of the drive can settle in a wrong but
  // self-consistent reconstruction, which the consistency test refuses; the
  // next attempt grows from a seed block elsewhere. The first attempt's
  // reason is kept if none succeeds.
  constexpr int kAttempts = 3;
  internal::BlockCachePtr cache;
  Attempt chosen;
  double start_seconds = 0.0;
  for (int attempt = 0; attempt < kAttempts; ++attempt) {
    auto report = [&](const char* stage, double fraction) {
      if (progress) {
        progress(attempt == 0
                     ? std::string(stage)
                     : std::string(stage) + " (attempt " + std::to_string(attempt + 1) + ")",
                 0.9 * fraction);
      }
    };
    Attempt result = run_attempt(problem, site, options, attempt, &cache, report);
    start_seconds += result.summary.start_seconds;
    if (result.start_exhausted) {
      break;
    }
    const bool converged = result.summary.termination == TerminationType::kConvergence;
    if (attempt == 0 || converged) {
      result.summary.attempts = attempt + 1;
      chosen = std::move(result);
    }
    if (converged) {
      break;
    }
  }

  Survey survey;
  survey.summary = chosen.summary;
  Summary& summary = survey.summary;
  summary.start_seconds = start_seconds;
  summary.objective = to_string(options.objective);
  summary.ranges_total = static_cast<int>(drive.ranges.size());
  summary.cycles_total = problem.num_cycles();
  if (progress) {
    progress("covariance", 0.9);
  }
  internal::fill_results(problem, site, chosen.state, chosen.allowed, options, &survey);
  internal::fill_range_results(problem, drive, chosen.state, chosen.allowed, &survey);
  // Every pass of the residual test counted only what it removed itself; the
  // summary counts every range rejected in the end, as the table's rows do.
  summary.ranges_rejected = 0;
  for (const RangeResult& range : survey.ranges) {
    summary.ranges_rejected +=
        range.use == RangeUse::kOutlier || range.use == RangeUse::kUnitError ? 1 : 0;
  }
  if (summary.termination != TerminationType::kConvergence) {
    // A refused survey reports no positions: a caller reading the rows alone
    // must not find a transponder marked ok that the solve itself disowned.
    for (TransponderResult& row : survey.transponders) {
      if (row.status == TransponderStatus::kOk || row.status == TransponderStatus::kPoor) {
        row.x_m = row.y_m = row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = kNotGiven;
        row.error_radius95_m = kNotGiven;
        row.status = TransponderStatus::kUnobservable;
      }
    }
    summary.transponders_unobservable += summary.transponders_ok + summary.transponders_poor;
    summary.transponders_ok = summary.transponders_poor = 0;
  }
  summary.total_seconds = seconds_since(started);
  if (progress) {
    progress("done", 1.0);
  }
  return survey;
}

}  // namespace lprcal
